"""Seeded weights that any implementation with the released state_dict can regenerate.

This is the recipe of the parity fixture (docs/testing.md, "Parity with the authors'
implementation"): the authors' code filled with these weights produced
test/data/parity_motorcycle_160x320.npz, so equal outputs prove an equal network without
needing the released checkpoint. StereoEngine uses it too where ``allow_random_weights`` lets
it run without a weights file, so that such runs see realistic activations.
"""

import math

import torch
from torch import nn


@torch.no_grad()
def fill_deterministic(model: nn.Module, seed: int = 20261213) -> nn.Module:
    """Overwrite every state_dict entry, in order, by the parity recipe; returns ``model``."""
    g = torch.Generator().manual_seed(seed)
    for name, tensor in model.state_dict().items():
        shape = tensor.shape
        if not tensor.is_floating_point():
            value = torch.zeros(shape, dtype=tensor.dtype)
        elif name.endswith("tf_gate"):
            value = torch.full(shape, -0.1)
        elif name.endswith("running_var"):
            value = 0.5 + torch.rand(shape, generator=g)
        elif name.endswith("running_mean"):
            value = 0.1 * torch.randn(shape, generator=g)
        elif len(shape) == 1 and name.endswith("weight"):
            value = 1 + 0.1 * torch.randn(shape, generator=g)
        elif len(shape) == 1:
            value = 0.02 * torch.randn(shape, generator=g)
        else:
            value = torch.randn(shape, generator=g) / math.sqrt(math.prod(shape[1:]))
        tensor.copy_(value)
    return model
