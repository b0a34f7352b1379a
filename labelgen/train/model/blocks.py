"""Building blocks: conv+BN(+ReLU), RepVGG depthwise mixer, LS convolution, LSNet-style block."""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


class ConvBN(nn.Sequential):
    """k x k convolution, batch norm, optional ReLU; 'same' padding."""

    def __init__(self, c_in: int, c_out: int, k: int = 3, stride: int = 1, groups: int = 1, act: bool = True):
        layers = [nn.Conv2d(c_in, c_out, k, stride, k // 2, groups=groups, bias=False), nn.BatchNorm2d(c_out)]
        if act:
            layers.append(nn.ReLU(inplace=True))
        super().__init__(*layers)


class RepVGGDW(nn.Module):
    """RepVGG depthwise mixer (training form) BN(dw3x3 x) + BN(dw1x1 x); the block adds the identity branch."""

    def __init__(self, channels: int):
        super().__init__()
        self.dw3 = ConvBN(channels, channels, 3, groups=channels, act=False)
        self.dw1 = ConvBN(channels, channels, 1, groups=channels, act=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.dw3(x) + self.dw1(x)


class LSConv(nn.Module):
    """LS convolution ("see large, focus small", LSNet).

    A large-kernel perception branch (1x1 reduce, 7x7 depthwise, 1x1) predicts for every pixel and
    channel group a k x k kernel; the small-kernel aggregation applies it to the pixel's k x k
    neighbourhood: a weighted sum of k x k shifted views of the padded input. (B,C,H,W) -> (B,C,H,W).
    The shifted views share the padded input's memory, so backward keeps one copy of x, not the k^2 copies
    an unfold would (the largest activation of a training step).
    """

    def __init__(self, channels: int, groups: int = 8, kernel: int = 3, large_kernel: int = 7):
        super().__init__()
        self.groups = math.gcd(channels, groups)
        self.kernel = kernel
        hidden = max(channels // 2, 1)
        self.perceive = nn.Sequential(
            ConvBN(channels, hidden, 1),
            ConvBN(hidden, hidden, large_kernel, groups=hidden, act=False),
            ConvBN(hidden, hidden, 1),
            nn.Conv2d(hidden, self.groups * kernel * kernel, 1),
        )
        self.norm = nn.BatchNorm2d(channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, c, h, w = x.shape
        k, pad = self.kernel, self.kernel // 2
        weights = self.perceive(x).view(b, self.groups, 1, k * k, h, w)
        padded = F.pad(x, (pad, pad, pad, pad)).view(b, self.groups, c // self.groups, h + 2 * pad, w + 2 * pad)
        out = None
        for i in range(k * k):  # kernel tap i = (dy, dx) = divmod(i, k), unfold's order
            dy, dx = divmod(i, k)
            term = padded[..., dy:dy + h, dx:dx + w] * weights[:, :, :, i]
            out = term if out is None else out + term
        return self.norm(out.reshape(b, c, h, w))


class LSBlock(nn.Module):
    """Residual token mixer (LS conv or RepVGG DW) followed by a residual 1x1 feed-forward, (B,C,H,W)."""

    def __init__(self, channels: int, mixer: str):
        super().__init__()
        self.mixer = LSConv(channels) if mixer == "ls" else RepVGGDW(channels)
        self.ffn = nn.Sequential(ConvBN(channels, 2 * channels, 1), ConvBN(2 * channels, channels, 1, act=False))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.mixer(x)
        return x + self.ffn(x)
