"""Recurrent state-space model (DreamerV3 v1): GRU deterministic state h with LayerNorm,
categorical stochastic state z (stoch x classes, 1% unimix, straight-through samples).

    img_step:  x = SiLU(LN(W [z_flat; a]));  h' = GRU([h; x]);  prior = stats(SiLU(LN(W h')))
    obs_step:  post = stats(SiLU(LN(W [h'; embed])))

Speed: in `observe`, the parts of the first layers that do not depend on the recurrence
(the action half of img_in and the embed half of obs_out) are computed for all T in one
matmul before the loop, and the prior (a function of h only) after the loop, so the loop
holds only the truly sequential work.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from sd.agent.maths import mode_onehot, sample_onehot, unimix_logits
from sd.agent.nets import NormLinear, init_weight, linear_out


def _split_linear(din_a: int, din_b: int, dout: int):
    """Two bias-free Linear layers equal to one on the concatenated input [a; b]."""
    full = torch.empty(dout, din_a + din_b)
    init_weight(full, "normal")
    a, b = nn.Linear(din_a, dout, bias=False), nn.Linear(din_b, dout, bias=False)
    with torch.no_grad():
        a.weight.copy_(full[:, :din_a])
        b.weight.copy_(full[:, din_a:])
    return a, b


class RSSM(nn.Module):
    def __init__(self, deter: int, stoch: int, classes: int, units: int, embed_dim: int,
                 action_dim: int, unimix: float = 0.01, action_clip: float = 1.0,
                 eps: float = 1e-3):
        super().__init__()
        self.deter, self.stoch, self.classes = deter, stoch, classes
        self.unimix, self.action_clip, self.action_dim = unimix, action_clip, action_dim
        zdim = stoch * classes
        # img_in acts on [z; a] and obs_out on [h; embed]; each is stored as two bias-free
        # halves (one matrix on the concatenation, initialised as such) so that the halves
        # that do not depend on the recurrence run once for all T outside the loop.
        self.img_in_z, self.img_in_a = _split_linear(zdim, action_dim, units)
        self.img_in_norm = nn.LayerNorm(units, eps=eps)
        self.gru = NormLinear(deter + units, 3 * deter, eps, act=False)
        self.img_out = NormLinear(deter, units, eps)
        self.img_stats = linear_out(units, zdim)
        self.obs_out_h, self.obs_out_e = _split_linear(deter, embed_dim, units)
        self.obs_out_norm = nn.LayerNorm(units, eps=eps)
        self.obs_stats = linear_out(units, zdim)
        self.initial_deter = nn.Parameter(torch.zeros(deter))  # learned initial state

    # --- pieces -------------------------------------------------------------------------
    def _logits(self, stats_layer, x):
        logits = stats_layer(x).unflatten(-1, (self.stoch, self.classes))
        return unimix_logits(logits, self.unimix)             # (..., S, C) normalised

    def prior_logits(self, deter):
        return self._logits(self.img_stats, self.img_out(deter))

    def _gru(self, h, x):
        parts = self.gru(torch.cat([h, x], -1))
        reset, cand, update = parts.chunk(3, -1)
        reset = torch.sigmoid(reset)
        cand = torch.tanh(reset * cand)
        update = torch.sigmoid(update - 1.0)
        return update * cand + (1 - update) * h

    def _clip(self, action):
        if self.action_clip > 0:
            scale = self.action_clip / torch.clamp(action.abs(), min=self.action_clip)
            action = action * scale.detach()
        return action

    def initial(self, batch: int):
        """Learned initial state: h0 = tanh(param), z0 = mode of the prior at h0."""
        h = torch.tanh(self.initial_deter).expand(batch, -1)
        z = mode_onehot(self.prior_logits(h)).flatten(-2)
        return h, z

    def img_step(self, h, z, action, generator=None):
        """One imagined step: (N, D), (N, S*C), (N, A) -> h', z', prior logits."""
        x = F.silu(self.img_in_norm(self.img_in_z(z) + self.img_in_a(self._clip(action))))
        h = self._gru(h, x)
        logits = self.prior_logits(h)
        z = sample_onehot(logits, generator).flatten(-2)
        return h, z, logits

    def obs_step(self, h, z, prev_action, embed, is_first, generator=None, noise=None):
        """One filtering step for acting: (N, ...) tensors; is_first (N,) bool; `noise`
        (N, S, 1) uniform noise for the latent sample (else drawn from `generator`)."""
        if is_first.any():
            h0, z0 = self.initial(h.shape[0])
            keep = (~is_first).unsqueeze(-1).to(h.dtype)
            h = h * keep + h0 * (1 - keep)
            z = z * keep + z0 * (1 - keep)
            prev_action = prev_action * keep
        x = F.silu(self.img_in_norm(self.img_in_z(z) + self.img_in_a(self._clip(prev_action))))
        h = self._gru(h, x)
        x = F.silu(self.obs_out_norm(self.obs_out_h(h) + self.obs_out_e(embed)))
        logits = self._logits(self.obs_stats, x)
        z = sample_onehot(logits, generator, noise).flatten(-2)
        return h, z

    # --- sequences ------------------------------------------------------------------------
    def observe(self, embed, action, is_first, generator=None):
        """Filter a batch of sequences.

        embed (B, T, E); action (B, T, A) = action taken at step t (so step t consumes
        action[t-1]); is_first (B, T) bool (replay sets is_first[:, 0] = True).
        Returns h (B, T, D), z (B, T, S*C), post and prior logits (B, T, S, C)."""
        B, T = is_first.shape
        first = is_first.to(embed.dtype)
        prev_action = torch.cat([torch.zeros_like(action[:, :1]), action[:, :-1]], 1)
        prev_action = self._clip(prev_action) * (1 - first).unsqueeze(-1)
        act_part = self.img_in_a(prev_action)                   # (B, T, U), all T at once
        embed_part = self.obs_out_e(embed)                       # (B, T, U)
        h0, z0 = self.initial(B)
        h, z = h0, z0
        hs, zs, posts = [], [], []
        any_first = is_first[:, 1:].any(0).tolist()             # one host sync, not T
        for t in range(T):
            if t == 0:
                h, z = h0, z0                                   # is_first[:, 0] is True
            elif any_first[t - 1]:
                keep = (1 - first[:, t]).unsqueeze(-1)
                h = h * keep + h0 * (1 - keep)
                z = z * keep + z0 * (1 - keep)
            x = F.silu(self.img_in_norm(self.img_in_z(z) + act_part[:, t]))
            h = self._gru(h, x)
            x = F.silu(self.obs_out_norm(self.obs_out_h(h) + embed_part[:, t]))
            logits = self._logits(self.obs_stats, x)
            z = sample_onehot(logits, generator).flatten(-2)
            hs.append(h)
            zs.append(z)
            posts.append(logits)
        h = torch.stack(hs, 1)
        z = torch.stack(zs, 1)
        post = torch.stack(posts, 1)
        prior = self.prior_logits(h)                            # batched over all T
        return h, z, post, prior
