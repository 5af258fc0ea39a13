"""Whole-frame image work done in bands of rows small enough to stay in a core's cache.

Built one band at a time, a multi-pass output's intermediate planes stay in L2 instead of
going out to the memory bus that Fast DDS's copies share (see docs/performance.md).
"""

BAND_BYTES = 256 * 1024
"""Bytes of one float32 plane in a band: a few such planes fit a 2 MB L2 cache."""


def row_bands(rows: int, row_bytes: int) -> list:
    """Return slices that cut `rows` rows of `row_bytes` bytes each into bands of BAND_BYTES."""
    step = max(1, BAND_BYTES // max(row_bytes, 1))
    return [slice(start, min(start + step, rows)) for start in range(0, rows, step)]
