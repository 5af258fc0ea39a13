"""Conv + norm + activation units, in the two naming layouts the released checkpoint uses."""

from torch import nn


class ConvBlock(nn.Module):
    """Conv (or transposed conv), optional norm and activation, kept in ``.block``.

    Used by the FPN and the hidden/context heads, whose checkpoint keys read
    ``...block.0.weight`` (conv) and ``...block.1.*`` (norm).
    """

    def __init__(self, in_ch, out_ch, kernel_size, stride=1, padding=0, norm=nn.BatchNorm2d,
                 act=None, transposed=False, padding_mode="zeros"):
        super().__init__()
        if transposed:
            conv = nn.ConvTranspose2d(in_ch, out_ch, kernel_size, stride, padding, bias=False)
        else:
            conv = nn.Conv2d(in_ch, out_ch, kernel_size, stride, padding, bias=False,
                             padding_mode=padding_mode)
        layers = [conv, norm(out_ch)]
        if act is not None:
            layers.append(act())
        self.block = nn.Sequential(*layers)

    def forward(self, x):
        """Apply conv, norm and activation."""
        return self.block(x)


class ConvAct(nn.Module):
    """Bias-free conv in ``.conv``, optional InstanceNorm, LeakyReLU(0.01) if ``act``.

    The layout of the full-resolution stems and the upsampling-mask decoder
    (checkpoint keys ``...conv.weight``); InstanceNorm has no affine parameters.
    """

    def __init__(self, in_ch, out_ch, kernel_size, stride=1, padding=0, instance_norm=False,
                 act=True, transposed=False):
        super().__init__()
        conv_type = nn.ConvTranspose2d if transposed else nn.Conv2d
        self.conv = conv_type(in_ch, out_ch, kernel_size, stride, padding, bias=False)
        self.norm = nn.InstanceNorm2d(out_ch) if instance_norm else nn.Identity()
        self.act = nn.LeakyReLU(0.01) if act else nn.Identity()

    def forward(self, x):
        """Apply conv, norm and activation."""
        return self.act(self.norm(self.conv(x)))
