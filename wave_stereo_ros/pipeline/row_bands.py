"""Whole-frame image work done in bands of rows small enough to stay in a core's cache.

A 1280×720 float32 plane is 3.7 MB. An output built in several passes (a subtraction, a
range test and a fill; or, for the cloud, two multiplications, a colour conversion and an
interleave) writes each intermediate plane out to memory and reads it back, while the node's
other threads, Fast DDS's copies and the subscribers share the same memory bus. One band of
rows at a time, the intermediates stay in the core's L2 cache: the coloured 720p point cloud
took 1.9 ms that way against 2.5 ms and 5.1 ms whole-frame, in two measurements on a busy day
(Xeon, one thread).
"""

BAND_BYTES = 256 * 1024
"""Bytes of one float32 plane in a band: a few such planes fit a 2 MB L2 cache."""


def row_bands(rows: int, row_bytes: int) -> list:
    """Return slices that cut `rows` rows of `row_bytes` bytes each into bands of BAND_BYTES."""
    step = max(1, BAND_BYTES // max(row_bytes, 1))
    return [slice(start, min(start + step, rows)) for start in range(0, rows, step)]
