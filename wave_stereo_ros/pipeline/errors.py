"""The kinds of reason a stereo set is skipped for, and the exception for bad sensor input.

Most kinds are input problems, carried by :class:`InputError`; the last two are failures of
the engine or of the output stage, which the node and replay count beside them.
"""

ENCODING = 'encoding'
"""An image encoding the pipeline cannot read, or left and right in different ones."""
IMAGE_LAYOUT = 'image_layout'
"""An image whose size, step and data length do not describe each other."""
PAYLOAD = 'payload'
"""A compressed image whose bytes do not decode (truncated or corrupt)."""
IMAGE_SIZE = 'image_size'
"""Left and right, or image and camera_info, of different sizes."""
CALIBRATION = 'calibration'
"""Missing, non-finite or inconsistent camera_info."""
STAMP = 'stamp'
"""A header stamp that is invalid, or too far ahead of the clock to be paired."""
MESSAGE = 'message'
"""A recorded or received message that does not decode as its type."""
INFERENCE = 'inference'
"""Not an input problem: the engine failed on a frame (CUDA out of memory, for example)."""
OUTPUT = 'output'
"""Not an input problem: the engine's result or the output messages could not be built."""

INPUT_KINDS = (ENCODING, IMAGE_LAYOUT, PAYLOAD, IMAGE_SIZE, CALIBRATION, STAMP, MESSAGE)
"""The kinds an InputError may carry."""


class InputError(ValueError):
    """A message the pipeline cannot use; the text names the problem and the fix.

    The node logs it and skips the frame, replay counts it as a skipped pair: bad input
    must never take either of them down. ``kind`` (one of the constants above) groups
    reasons whose texts differ only in sizes or values, so logs are throttled and
    diagnostics counted per kind rather than per text.
    """

    def __init__(self, message: str, kind: str):
        if kind not in INPUT_KINDS:
            raise ValueError(f"{kind!r} is not a kind of input problem: {', '.join(INPUT_KINDS)}")
        super().__init__(message)
        self.kind = kind
