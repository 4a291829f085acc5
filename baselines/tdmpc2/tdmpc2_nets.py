"""TD-MPC2's networks and the small maths they use (simnorm, mish, two-hot cross-entropy,
random shift): the encoder, latent dynamics, reward head, policy prior and Q ensemble of
the official architecture (layers.py, world_model.py at e9f5932; own code). The losses, the
update and acting are in tdmpc2.py, the planner in tdmpc2_plan.py.

Shapes: N rows (envs / batch), S samples, L latent dims, A action dims, E Q-functions,
C bins, F stacked frames.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from sd.agent.maths import TwoHot


# --------------------------------------------------------------------------------------
# Small maths
# --------------------------------------------------------------------------------------

def simnorm(x: torch.Tensor, group: int) -> torch.Tensor:
    """Simplicial normalisation: softmax within consecutive groups of `group` features;
    (..., L) -> (..., L), each group a point on the simplex.

    Speed (CPU): torch.softmax over a last dim of 8 is ~4x slower than exp of the row
    shifted by its (constant, detached) maximum and a grouped sum, which is the same
    function; only if a whole group's sum underflows to a subnormal (its values ~87 below the
    row's maximum, where the quotient would lose precision) does it fall back to the
    per-group softmax."""
    shape = x.shape
    grouped = (x - x.detach().amax(-1, keepdim=True)).exp().reshape(*shape[:-1], -1, group)
    total = grouped.sum(-1, keepdim=True)
    if bool((total < torch.finfo(total.dtype).tiny).any()):   # a group under- or subnormal-flowed
        return torch.softmax(x.reshape(*shape[:-1], -1, group), -1).reshape(shape)
    return (grouped / total).reshape(shape)


def mish(x: torch.Tensor) -> torch.Tensor:
    """x tanh(softplus(x)): the same function as F.mish, ~1.6x faster on this CPU build
    (whose aten mish kernel is not vectorised)."""
    return x * torch.tanh(F.softplus(x))


def soft_ce(logits: torch.Tensor, target: torch.Tensor, bins: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of (..., C) logits with the two-hot code of symlog(target) (...,)
    over `bins` (values beyond the range go to the end bin)."""
    return -TwoHot(logits, bins).log_prob(target)


def decode(logits: torch.Tensor, bins: torch.Tensor) -> torch.Tensor:
    """(..., C) logits -> (...,) scalars: symexp of the expected bin."""
    return TwoHot(logits, bins).mean()


def shift_crop(x: torch.Tensor, offsets: torch.Tensor, pad: int) -> torch.Tensor:
    """Random-shift augmentation with given offsets: (N, C, H, W) images (any dtype)
    replicate-padded by `pad` and cropped back at (dy, dx) = offsets (N, 2) in [0, 2 pad]:
    an integer shift, as the original's grid_sample of integer displacements. Done as one
    gather with clamped indices (no padded copy); the result is channels_last in memory."""
    if pad == 0:
        return x
    n, _, h, w = x.shape
    rows = (offsets[:, 0, None] + torch.arange(h, device=x.device) - pad).clamp(0, h - 1)   # (N, H)
    cols = (offsets[:, 1, None] + torch.arange(w, device=x.device) - pad).clamp(0, w - 1)   # (N, W)
    batch = torch.arange(n, device=x.device)[:, None, None]
    out = x.permute(0, 2, 3, 1)[batch, rows[:, :, None], cols[:, None, :]]               # (N, H, W, C)
    return out.permute(0, 3, 1, 2)


# --------------------------------------------------------------------------------------
# Networks (official layers.py / world_model.py architecture; own code)
# --------------------------------------------------------------------------------------

def _init_linear(layer: nn.Linear) -> nn.Linear:
    nn.init.trunc_normal_(layer.weight, std=0.02)          # official init.py weight_init
    if layer.bias is not None:
        nn.init.zeros_(layer.bias)
    return layer


class NormedLinear(nn.Module):
    """Linear -> LayerNorm -> Mish (or SimNorm for act='simnorm')."""

    def __init__(self, din: int, dout: int, act: str = "mish", group: int = 8):
        super().__init__()
        self.linear = _init_linear(nn.Linear(din, dout))
        self.norm = nn.LayerNorm(dout)
        self.act, self.group = act, group

    def forward(self, x):
        x = self.norm(self.linear(x))
        return simnorm(x, self.group) if self.act == "simnorm" else mish(x)


class MLP(nn.Module):
    """Two NormedLinear hidden layers, then a plain Linear output or (out_act='simnorm') a
    NormedLinear with SimNorm, as the original's `mlp(in, 2*[mlp_dim], out, act)`."""

    def __init__(self, din: int, hidden: int, dout: int, out_act: str | None = None, group: int = 8):
        super().__init__()
        self.hidden = nn.Sequential(NormedLinear(din, hidden), NormedLinear(hidden, hidden))
        self.out = (NormedLinear(hidden, dout, out_act, group) if out_act
                    else _init_linear(nn.Linear(hidden, dout)))

    def forward(self, x):
        return self.out(self.hidden(x))

    def forward_pair(self, z, a):
        """forward(cat([z, a], -1)) with z and a broadcast against each other, e.g. one
        latent (N, 1, L) for S action samples (N, S, A): the first layer's latent part is
        then computed once per latent, not once per sample."""
        first = self.hidden[0]
        w, n_z = first.linear.weight, z.shape[-1]
        h = F.linear(z, w[:, :n_z]) + F.linear(a, w[:, n_z:], first.linear.bias)
        return self.out(self.hidden[1](mish(first.norm(h))))


class Encoder(nn.Module):
    """Stacked frames (N, 3F, 64, 64) uint8 -> SimNorm latent (N, 16 x channels): random
    shift (when offsets are given), /255 - 0.5, four convs (7/2, 5/2, 3/2, 3/1) with ReLU
    between, flatten, SimNorm (official layers.py conv + enc)."""

    def __init__(self, in_channels: int, channels: int, group: int, pad: int):
        super().__init__()
        self.convs = nn.Sequential(
            nn.Conv2d(in_channels, channels, 7, stride=2), nn.ReLU(),
            nn.Conv2d(channels, channels, 5, stride=2), nn.ReLU(),
            nn.Conv2d(channels, channels, 3, stride=2), nn.ReLU(),
            nn.Conv2d(channels, channels, 3, stride=1))
        self.group, self.pad = group, pad

    def forward(self, obs: torch.Tensor, offsets: torch.Tensor | None = None) -> torch.Tensor:
        if obs.shape[-1] != 64 or obs.shape[-2] != 64:
            raise ValueError(f"TD-MPC2's pixel encoder expects 64x64 frames, got {tuple(obs.shape)}")
        x = shift_crop(obs, offsets, self.pad) if offsets is not None else obs   # uint8
        x = x.to(torch.float32, memory_format=torch.channels_last, copy=True).mul_(1 / 255.0).sub_(0.5)
        return simnorm(self.convs(x).flatten(1), self.group)                     # (N, L)


class QEnsemble(nn.Module):
    """E Q-functions (each Linear -> Dropout -> LN -> Mish, Linear -> LN -> Mish, Linear to
    C bins) evaluated together: the first layer, whose input all share, is one matmul with
    the E members side by side; the others are batched matmuls. Parameters can be swapped
    for detached or target copies (functional call)."""

    NAMES = ("w1", "b1", "g1", "c1", "w2", "b2", "g2", "c2", "w3", "b3")

    def __init__(self, din: int, hidden: int, bins: int, num_q: int, dropout: float):
        super().__init__()
        self.e, self.hidden, self.dropout = num_q, hidden, dropout

        def members(din_, dout_):            # (E, din, dout): each member a trunc-normal Linear
            return torch.stack([_init_linear(nn.Linear(din_, dout_)).weight.detach().T
                                for _ in range(num_q)])
        self.w1 = nn.Parameter(members(din, hidden).permute(1, 0, 2).reshape(din, num_q * hidden))
        self.b1 = nn.Parameter(torch.zeros(num_q * hidden))
        self.g1, self.c1 = nn.Parameter(torch.ones(num_q, hidden)), nn.Parameter(torch.zeros(num_q, hidden))
        self.w2 = nn.Parameter(members(hidden, hidden))
        self.b2 = nn.Parameter(torch.zeros(num_q, hidden))
        self.g2, self.c2 = nn.Parameter(torch.ones(num_q, hidden)), nn.Parameter(torch.zeros(num_q, hidden))
        self.w3 = nn.Parameter(torch.zeros(num_q, hidden, bins))   # output weights zero (world_model.py:32)
        self.b3 = nn.Parameter(torch.zeros(num_q, bins))
        for name in self.NAMES:                                    # Polyak-averaged copies
            self.register_buffer(f"target_{name}", getattr(self, name).detach().clone())

    def params(self, which: str) -> dict:
        if which == "target":
            return {n: getattr(self, f"target_{n}") for n in self.NAMES}
        p = {n: getattr(self, n) for n in self.NAMES}
        return {n: v.detach() for n, v in p.items()} if which == "detached" else p

    @torch.no_grad()
    def soft_update(self, tau: float) -> None:
        for name in self.NAMES:
            getattr(self, f"target_{name}").lerp_(getattr(self, name), tau)

    def forward(self, x: torch.Tensor, which: str = "online", generator=None,
                members: torch.Tensor | None = None) -> torch.Tensor:
        """x (M, din) -> logits (E, M, C), or (len(members), M, C) for a subset of members
        (planning needs two). Dropout only when a generator is given (training)."""
        p, e, hd = self.params(which), self.e, self.hidden
        if members is not None:
            din = p["w1"].shape[0]
            p = {n: v.view(din, e, hd)[:, members].reshape(din, -1) if n == "w1"
                 else v.view(e, -1)[members].reshape(-1) if n == "b1" else v[members]
                 for n, v in p.items()}
            e = len(members)
        m = x.shape[0]
        h = torch.addmm(p["b1"], x, p["w1"]).view(m, e, hd).transpose(0, 1)        # (E, M, hidden)
        if generator is not None and self.dropout > 0:
            keep = torch.rand(h.shape, generator=generator, device=h.device) >= self.dropout
            h = h * keep / (1.0 - self.dropout)
        h = mish(torch.addcmul(p["c1"][:, None], F.layer_norm(h, (hd,)), p["g1"][:, None]))
        h = torch.baddbmm(p["b2"][:, None], h, p["w2"])
        h = mish(torch.addcmul(p["c2"][:, None], F.layer_norm(h, (hd,)), p["g2"][:, None]))
        return torch.baddbmm(p["b3"][:, None], h, p["w3"])                         # (E, M, C)


class WorldModel(nn.Module):
    """Encoder, latent dynamics, reward, policy prior and Q ensemble (world_model.py)."""

    def __init__(self, h, action_dim: int):       # h: tdmpc2.Hyper
        super().__init__()
        L, A, D = h.latent_dim, action_dim, h.mlp_dim
        self.h, self.action_dim = h, action_dim
        self.encoder = Encoder(3 * h.frame_stack, h.num_channels, h.simnorm_dim, h.shift_pad)
        self.dynamics = MLP(L + A, D, L, out_act="simnorm", group=h.simnorm_dim)
        self.reward_head = MLP(L + A, D, h.num_bins)
        self.pi_head = MLP(L, D, 2 * A)
        self.q = QEnsemble(L + A, D, h.num_bins, h.num_q, h.dropout)
        nn.init.zeros_(self.reward_head.out.weight)                # world_model.py:32
        self.register_buffer("bins", torch.linspace(h.vmin, h.vmax, h.num_bins))
        self.num_q = h.num_q

    # the planner's interface (`mppi` reads only these). Latents (N, S or 1, L) broadcast
    # against actions (N, S, A): N envs, S samples sharing their env's latent at t = 0.
    def next(self, z, a):
        return self.dynamics.forward_pair(z, a)

    def reward(self, z, a):
        """-> (N, S) predicted reward."""
        return decode(self.reward_head.forward_pair(z, a), self.bins)

    def pi(self, z, eps):
        return self.policy(z, eps)[0]

    def q_avg(self, z, a, pairs):
        """Mean of the two Q-functions `pairs` (N, 2) picks for each env -> (N, S); only
        the members some env picks are evaluated."""
        n, s = a.shape[:2]
        x = torch.cat([z.expand(n, s, z.shape[-1]), a], -1).reshape(n * s, -1)
        members = torch.unique(pairs)                                               # sorted
        q = decode(self.q(x, members=members), self.bins).view(-1, n, s)           # (E', N, S)
        return q.gather(0, torch.searchsorted(members, pairs).T[:, :, None].expand(2, n, s)).mean(0)

    # ------------------------------------------------------------------------------------
    def policy(self, z, eps):
        """Squashed Gaussian policy prior with given standard-normal noise eps (..., A).
        -> (action, mean action, entropy, scaled entropy), the last two (..., 1)."""
        mean, log_std = self.pi_head(z).chunk(2, -1)
        h = self.h
        log_std = h.log_std_min + 0.5 * (h.log_std_max - h.log_std_min) * (torch.tanh(log_std) + 1)
        gauss_lp = (-0.5 * eps.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(-1, keepdim=True)
        action = torch.tanh(mean + eps * log_std.exp())
        log_prob = gauss_lp - torch.log(F.relu(1 - action.pow(2)) + 1e-6).sum(-1, keepdim=True)
        # the original's scaled entropy: -log_prob x (A x gaussian log-prob) / log_prob
        scaled = -log_prob * (gauss_lp * eps.shape[-1]) / (log_prob + 1e-8)
        return action, torch.tanh(mean), -log_prob, scaled

    def q_logits(self, z, a, which="online", generator=None):
        """(..., L), (..., A) -> (E, ..., C)."""
        x = torch.cat([z, a], -1)
        lead = x.shape[:-1]
        out = self.q(x.reshape(-1, x.shape[-1]), which, generator)
        return out.view(self.num_q, *lead, out.shape[-1])

    def q_pair(self, z, a, pair, reduce: str, which="online", generator=None):
        """min or mean of Q-functions `pair` (2,) -> (..., 1)."""
        q = decode(self.q_logits(z, a, which, generator)[pair], self.bins)           # (2, ...)
        q = q.min(0).values if reduce == "min" else q.mean(0)
        return q.unsqueeze(-1)
