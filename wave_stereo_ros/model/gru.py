"""Convolutional GRU that carries the hidden state across refinement iterations."""

import torch
import torch.nn.functional as F
from torch import nn


class ConvGRU(nn.Module):
    """3×3 ConvGRU whose gates also receive per-pixel context biases (cz, cr, cq)."""

    def __init__(self, hidden_dim, input_dim):
        super().__init__()
        self.convz = nn.Conv2d(hidden_dim + input_dim, hidden_dim, 3, padding=1)
        self.convr = nn.Conv2d(hidden_dim + input_dim, hidden_dim, 3, padding=1)
        self.convq = nn.Conv2d(hidden_dim + input_dim, hidden_dim, 3, padding=1)

    def forward(self, h, context, x):
        """One GRU step; ``context`` is the (cz, cr, cq) triple."""
        cz, cr, cq = context
        hx = torch.cat([h, x], 1)
        # z and r read the same input: one convolution with both filter banks.
        zr = F.conv2d(hx, torch.cat([self.convz.weight, self.convr.weight]),
                      torch.cat([self.convz.bias, self.convr.bias]), padding=1)
        z, r = zr.chunk(2, 1)
        z = torch.sigmoid(z + cz)
        r = torch.sigmoid(r + cr)
        q = torch.tanh(self.convq(torch.cat([r * h, x], 1)) + cq)
        return h + z * (q - h)
