"""Actor-critic learned in imagination (DreamerV3 v1 `ImagActorCritic` + `VFunction`).

From every posterior state of the batch (B*T starts), imagine `imag_horizon` steps with
the actor on stop-gradient features; rewards from the reward head, continues from the
continue head's mode, lambda returns bootstrapped by the critic. The actor maximises the
normalised advantage by backpropagating through the (frozen) dynamics, reward head and
critic, plus an entropy bonus; the critic regresses the returns (two-hot) with a
regulariser towards its slow EMA copy. Loss weights = cumulative discounted continues.

Speed: world-model parameters are frozen (requires_grad False) while imagining, so the
backward pass computes no weight gradients for them; the actor's distribution from the
rollout is reused for the entropy term and the returns are reused as critic targets
(both are exactly what v1 recomputes).
"""
from __future__ import annotations

import torch
from torch import nn

from sd.agent.config import AgentConfig
from sd.agent.maths import BoundedNormal, ReturnNorm, TwoHot, lambda_returns
from sd.agent.nets import MLP


class ActorCritic(nn.Module):
    def __init__(self, cfg: AgentConfig, action_dim: int):
        super().__init__()
        self.cfg = cfg
        feat, eps = cfg.feat_dim, cfg.norm_eps
        # mean and std pre-activations (v1 has two output layers; one of width 2A is the same map)
        self.actor = MLP(feat, 2 * action_dim, cfg.units, cfg.layers, 1.0, eps)
        self.critic = MLP(feat, cfg.bins, cfg.units, cfg.layers, outscale=0.0, eps=eps)
        self.slow_critic = MLP(feat, cfg.bins, cfg.units, cfg.layers, outscale=0.0, eps=eps)
        self.slow_critic.load_state_dict(self.critic.state_dict())
        self.slow_critic.requires_grad_(False)
        self.retnorm = ReturnNorm(cfg.retnorm_decay, cfg.retnorm_max, cfg.retnorm_low, cfg.retnorm_high)
        self.register_buffer("bins", torch.linspace(cfg.bin_low, cfg.bin_high, cfg.bins))
        self.register_buffer("slow_updates", torch.zeros((), dtype=torch.long))
        self.action_dim = action_dim

    def policy(self, feat) -> BoundedNormal:
        mean, std = self.actor(feat).float().chunk(2, -1)
        return BoundedNormal(mean, std, self.cfg.actor_minstd, self.cfg.actor_maxstd)

    def imagine(self, wm, h, z, generator=None):
        """Roll out the actor from start states h (N, D), z (N, S*C) for H steps.
        Returns feats (H+1, N, F), actions (H, N, A), policy entropies (H, N)."""
        feats, actions, ents = [torch.cat([h, z], -1)], [], []
        for _ in range(self.cfg.imag_horizon):
            dist = self.policy(feats[-1].detach())
            action = dist.sample(generator)
            h, z, _ = wm.rssm.img_step(h, z, action, generator)
            feats.append(torch.cat([h, z], -1))
            actions.append(action)
            ents.append(dist.entropy())
        return torch.stack(feats), torch.stack(actions), torch.stack(ents)

    def actor_loss(self, wm, start_h, start_z, start_terminal, generator=None, amp=None):
        cfg = self.cfg
        with amp:
            feats, actions, ent = self.imagine(wm, start_h, start_z, generator)
            reward = TwoHot(wm.reward_head(feats[1:]), self.bins).mean()       # (H, N)
            value = TwoHot(self.critic(feats), self.bins).mean()             # (H+1, N)
            with torch.no_grad():
                cont = (wm.cont_head(feats[1:]).squeeze(-1) > 0).float()      # mode
        cont = torch.cat([(1.0 - start_terminal.float())[None], cont], 0)    # (H+1, N)
        weight = (torch.cumprod(cfg.discount * cont, 0) / cfg.discount).detach()
        ret = lambda_returns(reward, value, cfg.discount * cont[1:], cfg.return_lambda)
        self.retnorm.update(ret)
        scale = self.retnorm.scale()
        adv = (ret - value[:-1]) / scale                                      # (H, N)
        loss = (-adv - cfg.actor_entropy * ent) * weight[:-1]
        loss = cfg.actor_scale * loss.mean()
        metrics = {
            "actor/entropy": ent.mean().detach(), "actor/adv": adv.mean().detach(),
            "actor/ret": ret.mean().detach(), "actor/ret_scale": scale.detach(),
            "actor/imag_reward": reward.mean().detach(), "actor/action_mag": actions.abs().mean().detach(),
            "loss/actor": loss.detach(),
        }
        traj = dict(feats=feats.detach(), ret=ret.detach(), weight=weight)
        return loss, traj, metrics

    def critic_loss(self, traj, amp=None):
        cfg = self.cfg
        feats = traj["feats"][:-1]                                           # (H, N, F)
        with amp:
            logits = self.critic(feats)
            with torch.no_grad():
                slow = TwoHot(self.slow_critic(feats), self.bins).mean()
        dist = TwoHot(logits, self.bins)
        loss = -dist.log_prob(traj["ret"]) - cfg.slowreg * dist.log_prob(slow)
        loss = cfg.critic_scale * (loss * traj["weight"][:-1]).mean()
        metrics = {"loss/critic": loss.detach(), "critic/value": dist.mean().mean().detach()}
        return loss, metrics

    @torch.no_grad()
    def update_slow_critic(self) -> None:
        """v1 SlowUpdater: copy at the first update, then EMA every `slow_critic_every`."""
        n = int(self.slow_updates)
        if n % self.cfg.slow_critic_every == 0:
            mix = 1.0 if n == 0 else self.cfg.slow_critic_fraction
            for slow, fast in zip(self.slow_critic.parameters(), self.critic.parameters()):
                slow.lerp_(fast, mix)
        self.slow_updates += 1
