"""The one exception type for bad sensor input."""


class InputError(ValueError):
    """A message the pipeline cannot use; the text names the problem and the fix.

    The node logs it and skips the frame, replay counts it as a skipped pair: bad input
    must never take either of them down.
    """
