"""Process settings for per-frame work on large images, applied by the node's entry points.

- **Freed buffers stay in the heap.** A 1280×720 frame allocates about 29 MB of outputs and
  as much again in temporaries. glibc gives blocks above its mmap threshold back to the
  kernel when they are freed, so the next frame faults every page in again, which made each
  copy of the 14.7 MB point cloud about four times slower (docs/performance.md). Raising the
  mmap and trim thresholds keeps that memory for reuse; the resident set then stays at its
  peak.
- **OpenCV runs each call on the calling thread.** The node's output thread works beside the
  inference thread and the DDS threads; OpenCV's own worker pool then waits for cores the
  others hold, and the disparity color map took about three times as long with it
  (docs/performance.md).
- **The collector leaves the start-up objects alone.** With torch and a model loaded, a
  process holds about 400,000 objects that live as long as it does, and each full
  collection walks them all while holding the interpreter lock, for about a quarter of a second
  (docs/performance.md). The messages of a 30 Hz stream set one off every few seconds, and
  every thread of the node stood still for it.
"""

import ctypes
import ctypes.util
import gc

import cv2

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD_BYTES = 32 * 2**20
"""glibc's largest allowed value on 64-bit: larger blocks are still mapped and unmapped."""
TRIM_THRESHOLD_BYTES = 512 * 2**20


def reuse_freed_memory() -> bool:
    """Tune glibc's malloc for per-frame buffers; return False (changing nothing) elsewhere."""
    try:
        mallopt = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6').mallopt
    except (OSError, AttributeError):  # not glibc (musl, macOS): keep the default
        return False
    return (mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES) == 1
            and mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES) == 1)


def freeze_startup_objects() -> int:
    """Collect once, then exclude every object alive now from later collections.

    Call it when start-up is over (the engine built); objects made later are collected as
    usual. Returns how many objects were frozen.
    """
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


def tune_for_frame_pipeline() -> bool:
    """Apply the allocator and OpenCV settings; return whether the allocator could be tuned.

    The freeze comes later, from :func:`freeze_startup_objects`, once start-up is over.
    """
    cv2.setNumThreads(1)
    return reuse_freed_memory()
