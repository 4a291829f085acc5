"""Network building blocks of DreamerV3 (v1): Linear+LayerNorm+SiLU layers, MLPs, and the
CNN encoder/decoder (kernel 4, stride 2, LayerNorm over channels + SiLU).

Speed notes (CPU, oneDNN): convolutions run in channels_last memory layout, and the
channel LayerNorm works on the (N, H, W, C) view of that memory, so no layout copies are
made between layers. Initialisers follow DreamerV3: hidden layers truncated normal with
fan-avg variance scaling, output layers uniform fan-avg times an `outscale` (0 = zeros).
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


def _fans(weight: torch.Tensor, transposed: bool = False):
    if weight.dim() == 2:                                 # (out, in)
        return weight.shape[1], weight.shape[0]
    space = weight[0, 0].numel()
    fan_in, fan_out = weight.shape[1] * space, weight.shape[0] * space
    return (fan_out, fan_in) if transposed else (fan_in, fan_out)


@torch.no_grad()
def init_weight(weight: torch.Tensor, dist: str = "normal", scale: float = 1.0,
                transposed: bool = False) -> None:
    """DreamerV3 `Initializer` with fan='avg'."""
    if scale == 0.0:
        weight.zero_()
        return
    fan_in, fan_out = _fans(weight, transposed)
    var = scale / ((fan_in + fan_out) / 2)
    if dist == "normal":
        std = math.sqrt(var) / 0.87962566103423978
        nn.init.trunc_normal_(weight, 0.0, 1.0, -2.0, 2.0).mul_(std)
    elif dist == "uniform":
        limit = math.sqrt(3 * var)
        nn.init.uniform_(weight, -limit, limit)
    else:
        raise ValueError(dist)


def linear_out(din: int, dout: int, outscale: float = 1.0) -> nn.Linear:
    """Output layer (with bias, no norm): uniform init scaled by outscale."""
    layer = nn.Linear(din, dout)
    init_weight(layer.weight, "uniform", outscale)
    nn.init.zeros_(layer.bias)
    return layer


class NormLinear(nn.Module):
    """Linear (no bias) -> LayerNorm -> SiLU (act=False skips the SiLU)."""

    def __init__(self, din: int, dout: int, eps: float = 1e-3, act: bool = True):
        super().__init__()
        self.linear = nn.Linear(din, dout, bias=False)
        init_weight(self.linear.weight, "normal")
        self.norm = nn.LayerNorm(dout, eps=eps)
        self.act = act

    def forward(self, x):
        x = self.norm(self.linear(x))
        return F.silu(x) if self.act else x


class MLP(nn.Module):
    """`layers` NormLinear layers then an output layer; (..., din) -> (..., dout)."""

    def __init__(self, din: int, dout: int, units: int, layers: int, outscale: float = 1.0,
                 eps: float = 1e-3):
        super().__init__()
        dims = [din] + [units] * layers
        self.hidden = nn.Sequential(*[NormLinear(a, b, eps) for a, b in zip(dims, dims[1:])])
        self.out = linear_out(dims[-1], dout, outscale)

    def forward(self, x):
        return self.out(self.hidden(x))


class ChannelNormAct(nn.Module):
    """LayerNorm over channels of an (N, C, H, W) channels_last tensor, then SiLU."""

    def __init__(self, channels: int, eps: float):
        super().__init__()
        self.norm = nn.LayerNorm(channels, eps=eps)

    def forward(self, x):
        x = self.norm(x.permute(0, 2, 3, 1))             # (N, H, W, C) view, contiguous
        return F.silu(x).permute(0, 3, 1, 2)             # back to (N, C, H, W) logical


def _stages(image_size: int, minres: int) -> int:
    stages = int(round(math.log2(image_size // minres)))
    if minres * 2 ** stages != image_size:
        raise ValueError(f"image size {image_size} is not minres * 2^k")
    return stages


class Encoder(nn.Module):
    """(B, T, 3, H, W) float in [-0.5, 0.5] -> (B, T, E), E = depth * 2^(k-1) * minres^2."""

    def __init__(self, depth: int, image_size: int = 64, minres: int = 4, channels: int = 3,
                 eps: float = 1e-3):
        super().__init__()
        layers, cin = [], channels
        for i in range(_stages(image_size, minres)):
            cout = depth * 2 ** i
            conv = nn.Conv2d(cin, cout, 4, 2, 1, bias=False)
            init_weight(conv.weight, "normal")
            layers += [conv, ChannelNormAct(cout, eps)]
            cin = cout
        self.net = nn.Sequential(*layers)
        self.out_dim = cin * minres * minres
        self.to(memory_format=torch.channels_last)

    def forward(self, image):
        lead = image.shape[:-3]
        x = image.reshape(-1, *image.shape[-3:]).contiguous(memory_format=torch.channels_last)
        x = self.net(x)                                   # (N, C, 4, 4) channels_last
        x = x.permute(0, 2, 3, 1).reshape(*lead, -1)      # flatten in memory order: no copy
        return x


class Decoder(nn.Module):
    """(B, T, F) -> (B, T, out_channels, H, W): Linear to (minres, minres, C), then
    transposed convs (LayerNorm + SiLU) up to H; the last layer has no norm."""

    def __init__(self, feat_dim: int, depth: int, out_channels: int = 3, image_size: int = 64,
                 minres: int = 4, eps: float = 1e-3, outscale: float = 1.0):
        super().__init__()
        stages = _stages(image_size, minres)
        self.minres, self.cin = minres, depth * 2 ** (stages - 1)
        self.linear = nn.Linear(feat_dim, minres * minres * self.cin)
        init_weight(self.linear.weight, "uniform")
        nn.init.zeros_(self.linear.bias)
        layers, cin = [], self.cin
        for i in range(stages):
            last = i == stages - 1
            cout = out_channels if last else cin // 2
            conv = nn.ConvTranspose2d(cin, cout, 4, 2, 1, bias=last)
            init_weight(conv.weight, "uniform" if last else "normal", transposed=True)
            if last:
                nn.init.zeros_(conv.bias)
                layers.append(conv)
            else:
                layers += [conv, ChannelNormAct(cout, eps)]
            cin = cout
        self.net = nn.Sequential(*layers)
        self.to(memory_format=torch.channels_last)

    def forward(self, feat):
        lead = feat.shape[:-1]
        x = self.linear(feat.reshape(-1, feat.shape[-1]))
        x = x.reshape(-1, self.minres, self.minres, self.cin).permute(0, 3, 1, 2)  # NHWC memory
        x = self.net(x)                                   # (N, out, H, W) channels_last
        return x.reshape(*lead, *x.shape[1:])
