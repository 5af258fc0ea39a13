"""The engine's error for unusable weights."""

from ..model.checkpoint import CheckpointError


class WeightsError(CheckpointError):
    """No weights, or weights that cannot drive the network; the text says how to fix it."""
