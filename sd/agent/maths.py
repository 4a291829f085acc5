"""DreamerV3's small pieces of maths: symlog, two-hot, categorical latents, the bounded
normal policy, lambda returns and percentile return normalisation.

All sampling takes an explicit torch.Generator so that acting, training and evaluation
draw from separate, checkpointed streams (determinism and exact resume)."""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F


def symlog(x: torch.Tensor) -> torch.Tensor:
    return torch.sign(x) * torch.log1p(x.abs())


def symexp(x: torch.Tensor) -> torch.Tensor:
    return torch.sign(x) * torch.expm1(x.abs())


# ----------------------------------------------------------------------------------------
# Two-hot symlog distribution (reward head, critic)
# ----------------------------------------------------------------------------------------

class TwoHot:
    """Categorical over `bins` (in symlog space); mean = symexp(E[bin]).

    log_prob(x) is the cross-entropy with the two-hot encoding of symlog(x), i.e. the
    weights of the two neighbouring bins by linear interpolation (DreamerV3 DiscDist)."""

    def __init__(self, logits: torch.Tensor, bins: torch.Tensor):
        self.logits = logits.float()                      # (..., K)
        self.bins = bins                                  # (K,)

    def mean(self) -> torch.Tensor:
        probs = torch.softmax(self.logits, -1)
        with torch.autocast(probs.device.type, enabled=False):   # E[bin] in fp32 under bf16 autocast too
            return symexp(probs @ self.bins)

    def log_prob(self, x: torch.Tensor) -> torch.Tensor:
        below, above, w_below, w_above = twohot_weights(symlog(x.float()), self.bins)
        logp = torch.log_softmax(self.logits, -1)
        return (logp.gather(-1, below.unsqueeze(-1)).squeeze(-1) * w_below
                + logp.gather(-1, above.unsqueeze(-1)).squeeze(-1) * w_above)


def twohot_weights(x: torch.Tensor, bins: torch.Tensor):
    """Indices of the bins just below/above x and their interpolation weights."""
    k = bins.numel()
    count_le = torch.bucketize(x, bins, right=True)       # number of bins <= x
    below = (count_le - 1).clamp(0, k - 1)
    above = count_le.clamp(0, k - 1)
    equal = below == above
    d_below = torch.where(equal, torch.ones_like(x), (bins[below] - x).abs())
    d_above = torch.where(equal, torch.ones_like(x), (bins[above] - x).abs())
    total = d_below + d_above
    return below, above, d_above / total, d_below / total


def twohot_encode(x: torch.Tensor, bins: torch.Tensor) -> torch.Tensor:
    """Dense two-hot vectors (..., K) of symlog(x); for tests and inspection."""
    below, above, w_below, w_above = twohot_weights(symlog(x.float()), bins)
    out = torch.zeros(*x.shape, bins.numel(), dtype=torch.float32, device=x.device)
    out.scatter_add_(-1, below.unsqueeze(-1), w_below.unsqueeze(-1))
    out.scatter_add_(-1, above.unsqueeze(-1), w_above.unsqueeze(-1))
    return out


def twohot_decode(vec: torch.Tensor, bins: torch.Tensor) -> torch.Tensor:
    return symexp(vec @ bins)


# ----------------------------------------------------------------------------------------
# Categorical latents
# ----------------------------------------------------------------------------------------

def unimix_logits(logits: torch.Tensor, unimix: float) -> torch.Tensor:
    """(..., S, C) logits -> log of (1 - unimix) * softmax + unimix / C."""
    probs = torch.softmax(logits.float(), -1)
    if unimix:
        probs = (1.0 - unimix) * probs + unimix / probs.shape[-1]
    return torch.log(probs)


def sample_onehot(logits: torch.Tensor, generator=None, u: torch.Tensor | None = None) -> torch.Tensor:
    """Straight-through one-hot sample of (..., S, C) normalised logits. `u` (..., S, 1):
    uniform noise drawn by the caller (e.g. one generator per row), else drawn here."""
    probs = logits.exp()
    if u is None:
        u = torch.rand(probs.shape[:-1] + (1,), generator=generator, device=probs.device)
    index = (probs.cumsum(-1) < u).sum(-1).clamp_(max=probs.shape[-1] - 1)
    sample = F.one_hot(index, probs.shape[-1]).to(probs.dtype)
    return sample + probs - probs.detach()


def mode_onehot(logits: torch.Tensor) -> torch.Tensor:
    return F.one_hot(logits.argmax(-1), logits.shape[-1]).to(torch.float32)


def categorical_kl(logits_p: torch.Tensor, logits_q: torch.Tensor) -> torch.Tensor:
    """KL(p || q) of (..., S, C) normalised logits, summed over the S latents -> (...)."""
    return (logits_p.exp() * (logits_p - logits_q)).sum((-2, -1))


def categorical_entropy(logits: torch.Tensor) -> torch.Tensor:
    return -(logits.exp() * logits).sum((-2, -1))


def kl_losses(post_logits, prior_logits, free_nats: float):
    """DreamerV3's two KL terms with free bits: each KL is clipped below at free_nats.
    dyn trains the prior towards sg(post); rep trains the posterior towards sg(prior)."""
    dyn = categorical_kl(post_logits.detach(), prior_logits)
    rep = categorical_kl(post_logits, prior_logits.detach())
    return dyn.clamp(min=free_nats), rep.clamp(min=free_nats), dyn.detach()


# ----------------------------------------------------------------------------------------
# Bounded normal policy (DreamerV3 v1 `normal` actor dist)
# ----------------------------------------------------------------------------------------

class BoundedNormal:
    """Normal(tanh(mean_raw), std) with std = (hi - lo) * sigmoid(std_raw + 2) + lo,
    independent over action dimensions. Samples are reparameterised."""

    def __init__(self, mean_raw, std_raw, minstd: float, maxstd: float):
        self.mean = torch.tanh(mean_raw.float())
        self.std = (maxstd - minstd) * torch.sigmoid(std_raw.float() + 2.0) + minstd

    def sample(self, generator=None, eps: torch.Tensor | None = None) -> torch.Tensor:
        """`eps`: standard normal noise of the mean's shape drawn by the caller, else here."""
        if eps is None:
            eps = torch.randn(self.mean.shape, generator=generator, device=self.mean.device)
        return self.mean + self.std * eps

    def mode(self) -> torch.Tensor:
        return self.mean

    def entropy(self) -> torch.Tensor:
        return (0.5 * math.log(2 * math.pi * math.e) + torch.log(self.std)).sum(-1)

    def log_prob(self, x) -> torch.Tensor:
        z = (x - self.mean) / self.std
        return (-0.5 * z.square() - torch.log(self.std) - 0.5 * math.log(2 * math.pi)).sum(-1)


# ----------------------------------------------------------------------------------------
# Returns
# ----------------------------------------------------------------------------------------

def lambda_returns(reward, value, disc, lam: float):
    """TD(lambda) returns over an imagined trajectory (time first).

    reward (H, N): reward on arriving at states 1..H; value (H+1, N): critic at states
    0..H; disc (H, N): discount * continue of states 1..H. Returns (H, N) for states 0..H-1:
    R_t = r_t + d_t * ((1 - lam) * v_{t+1} + lam * R_{t+1}), with R_H = v_H."""
    interm = reward + disc * value[1:] * (1 - lam)
    out = []
    last = value[-1]
    for t in reversed(range(reward.shape[0])):
        last = interm[t] + disc[t] * lam * last
        out.append(last)
    return torch.stack(out[::-1])


class ReturnNorm(torch.nn.Module):
    """EMA of the 5th and 95th return percentiles; returns scale = max(1/max, hi - lo)."""

    def __init__(self, decay=0.99, max_=1.0, low=5.0, high=95.0):
        super().__init__()
        self.decay, self.max, self.q = decay, max_, (low / 100.0, high / 100.0)
        self.register_buffer("low", torch.zeros(()))
        self.register_buffer("high", torch.zeros(()))
        self.register_buffer("quantiles", torch.tensor(self.q), persistent=False)

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        q = torch.quantile(x.detach().float().flatten(), self.quantiles)
        self.low.mul_(self.decay).add_((1 - self.decay) * q[0])
        self.high.mul_(self.decay).add_((1 - self.decay) * q[1])

    def scale(self) -> torch.Tensor:
        return torch.clamp(self.high - self.low, min=1.0 / self.max)
