"""TD-MPC2's planner (Hansen, Su, Wang, ICLR 2024): MPPI over action sequences in the
world model's latent space, warm-started from the previous plan, with the policy prior's
trajectories among the samples; all rows (envs) and samples rolled out in one batch.

It needs of the model only `next(z, a)`, `reward(z, a)`, `pi(z, noise)`, `q_avg(z, a, pairs)`
and `num_q`, so tests drive it with hand-made models of known best action. Sources of the
values (num_samples, elites, temperature, ...) are in README.md; tdmpc2.py's agent builds
PlanSettings from its Hyper.

Shapes: N rows (envs), S samples, K elites, P policy trajectories, H horizon, A action dims,
L latent dims.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch


class RowNoise:
    """Random draws for N rows: row n from generators[n] (its own stream, so a row's plan
    does not depend on the other rows), or all rows from one generator."""

    def __init__(self, generators, n: int, device):
        if len(generators) not in (1, n):
            raise ValueError(f"{len(generators)} generators for {n} rows")
        self.gens, self.n, self.device = list(generators), n, device

    def _draw(self, fn, shape):
        if len(self.gens) == 1:
            return fn((self.n, *shape), self.gens[0])
        return torch.stack([fn(tuple(shape), g) for g in self.gens])

    def randn(self, *shape):
        return self._draw(lambda s, g: torch.randn(s, generator=g, device=self.device), shape)

    def rand(self, *shape):
        return self._draw(lambda s, g: torch.rand(s, generator=g, device=self.device), shape)

    def randint(self, high, *shape):
        return self._draw(lambda s, g: torch.randint(0, high, s, generator=g, device=self.device), shape)

    def pairs(self, num_q: int):
        """(N, 2): two distinct ensemble members per row."""
        gens = self.gens * self.n if len(self.gens) == 1 else self.gens
        return torch.stack([torch.randperm(num_q, generator=g, device=self.device)[:2] for g in gens])


@dataclass
class PlanSettings:
    horizon: int
    iterations: int
    num_samples: int
    num_elites: int
    num_pi_trajs: int
    min_std: float
    max_std: float
    temperature: float
    discount: float


def estimate_value(model, z, actions, noise: RowNoise, p: PlanSettings) -> torch.Tensor:
    """Discounted predicted rewards of each action sequence plus the discounted Q-value
    (mean of two random Qs) of the policy prior's action at the end: z (N, L), actions
    (N, H, S, A) -> (N, S). All N x S rollouts in one batch; at t = 0 the S samples share
    their env's latent (N, 1, L)."""
    n, hzn, s, a_dim = actions.shape
    zs = z[:, None]
    ret, disc = 0.0, 1.0
    for t in range(hzn):
        ret = ret + disc * model.reward(zs, actions[:, t])
        zs = model.next(zs, actions[:, t])                                         # (N, S, L)
        disc *= p.discount
    a_end = model.pi(zs, noise.randn(s, a_dim))
    return ret + disc * model.q_avg(zs, a_end, noise.pairs(model.num_q))


def mppi(model, z, prev_mean, t0, eval_mode: bool, noise: RowNoise, p: PlanSettings):
    """MPPI over action sequences from latents z (N, L), warm-started from the previous
    plan's mean (N, H, A) shifted by one step unless t0 (N,) bool (a new episode). Samples:
    P policy-prior trajectories + S - P Gaussian ones; each iteration refits mean/std to the
    K elites weighted by exp(temperature x (value - best)). The action: one elite's first
    action, drawn by weight, plus (training) noise of the final std.
    -> (actions (N, A) in [-1, 1], new mean (N, H, A) to warm-start the next step)."""
    n, hzn, a_dim = prev_mean.shape
    s, k, pn = p.num_samples, p.num_elites, p.num_pi_trajs
    dev = z.device
    pi_actions = None
    if pn > 0:                                      # policy-prior trajectories, all at once
        zp, steps = z[:, None], []
        for t in range(hzn):
            a = model.pi(zp, noise.randn(pn, a_dim))                                # (N, P, A)
            steps.append(a)
            if t < hzn - 1:
                zp = model.next(zp, a)
        pi_actions = torch.stack(steps, 1)                                         # (N, H, P, A)
    mean = torch.zeros(n, hzn, a_dim, device=dev)
    keep = (~t0.to(dev).bool()).float()[:, None, None]
    mean[:, :-1] = prev_mean[:, 1:].to(dev) * keep
    std = torch.full((n, hzn, a_dim), p.max_std, device=dev)
    for _ in range(p.iterations):
        eps = noise.randn(hzn, s - pn, a_dim)                                      # (N, H, S-P, A)
        sampled = (mean[:, :, None] + std[:, :, None] * eps).clamp(-1, 1)
        actions = torch.cat([pi_actions, sampled], 2) if pi_actions is not None else sampled
        value = estimate_value(model, z, actions, noise, p).nan_to_num(0.0)        # (N, S)
        elite_value, idx = value.topk(k, dim=1)                                    # (N, K)
        elites = actions.gather(2, idx[:, None, :, None].expand(n, hzn, k, a_dim))  # (N, H, K, A)
        score = torch.exp(p.temperature * (elite_value - elite_value.max(1, keepdim=True).values))
        score = score / score.sum(1, keepdim=True)
        w = score[:, None, :, None]
        total = score.sum(1)[:, None, None] + 1e-9
        mean = (w * elites).sum(2) / total
        std = ((w * (elites - mean[:, :, None]) ** 2).sum(2) / total).sqrt().clamp(p.min_std, p.max_std)
    u = noise.rand(k).clamp(1e-20, 1.0 - 1e-7)                                     # Gumbel-max draw
    choice = (score.log() - torch.log(-torch.log(u))).argmax(1)                    # (N,)
    action = elites[torch.arange(n, device=dev), 0, choice]                        # (N, A)
    if not eval_mode:
        action = action + std[:, 0] * noise.randn(a_dim)
    return action.clamp(-1, 1), mean
