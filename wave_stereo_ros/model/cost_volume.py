"""Left-right correlation volume over integer disparities at 1/4 resolution."""

import torch
import torch.nn.functional as F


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
    pairs = F.pad(pairs, (num_disp - 1, 0))  # x_right < 0 reads the zero pad
    x = torch.arange(w, device=left.device)
    d = torch.arange(num_disp, device=left.device)
    index = (x[:, None] - d[None, :] + num_disp - 1).expand(b * h, w, num_disp)
    volume = torch.gather(pairs, 2, index)  # [row, x, d]
    return volume.reshape(b, h, w, num_disp).permute(0, 3, 1, 2)
