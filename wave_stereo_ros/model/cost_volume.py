"""Left-right correlation volume over integer disparities at 1/4 resolution."""

import torch
import torch.nn.functional as F

from .export_ops import exporting


def correlation_volume(left: torch.Tensor, right: torch.Tensor, num_disp: int) -> torch.Tensor:
    """``C[d, y, x] = mean_c left[c, y, x] * right[c, y, x - d]``, zero where ``x < d``.

    Vectorised over all disparities: one batched row-by-row matrix product gives every
    left/right pixel pair of a scanline, and the ``num_disp`` diagonals below the main one
    are gathered from it. Returns B×num_disp×H×W.
    """
    b, c, h, w = left.shape
    rows_left = left.permute(0, 2, 3, 1).reshape(b * h, w, c)
    rows_right = right.permute(0, 2, 1, 3).reshape(b * h, c, w)
    pairs = torch.bmm(rows_left, rows_right) / c  # [row, x_left, x_right]
    volume = _diagonals_by_reshape(pairs, num_disp) if exporting() else _diagonals(pairs, num_disp)
    return volume.reshape(b, h, w, num_disp).permute(0, 3, 1, 2)


def _diagonals(pairs: torch.Tensor, num_disp: int) -> torch.Tensor:
    """``out[r, x, d] = pairs[r, x, x - d]`` (0 where ``x < d``), by an index gather."""
    rows, w, _ = pairs.shape
    pairs = F.pad(pairs, (num_disp - 1, 0))  # x_right < 0 reads the zero pad
    x = torch.arange(w, device=pairs.device)
    d = torch.arange(num_disp, device=pairs.device)
    index = (x[:, None] - d[None, :] + num_disp - 1).expand(rows, w, num_disp)
    return torch.gather(pairs, 2, index)  # [row, x, d]


def _diagonals_by_reshape(pairs: torch.Tensor, num_disp: int) -> torch.Tensor:
    """:func:`_diagonals` without indices, for export: pad, re-stride by a reshape, slice.

    With ``num_disp`` zero columns in front, row x of the padded matrix holds
    ``pairs[r, x, x - d]`` at column ``x + num_disp - d``; read row-major with one extra
    element per row, those columns line up as 1..num_disp of every row, in reverse d order.
    """
    rows, w, _ = pairs.shape
    stride = w + num_disp + 1
    padded = F.pad(pairs, (num_disp, 0)).reshape(rows, -1)
    skewed = F.pad(padded, (0, w)).reshape(rows, w, stride)
    return skewed[:, :, 1:num_disp + 1].flip(2)
