"""Actor-critic learned in imagination (DreamerV3 v1 `ImagActorCritic` + `VFunction`).

From every posterior state of the batch (B*T starts), imagine `imag_horizon` steps with
the actor on stop-gradient features; rewards from the reward head, continues from the
continue head's mode, lambda returns bootstrapped by the critic. The actor maximises the
normalised advantage by backpropagating through the (frozen) dynamics, reward head and
critic, plus an entropy bonus; the critic regresses the returns (two-hot) with a
regulariser towards its slow EMA copy. Loss weights = cumulative discounted continues.

Speed: world-model parameters are frozen (requires_grad False) while imagining, so the
backward pass computes no weight gradients for them; the actor's distribution from the
rollout is reused for the entropy term, the returns are reused as critic targets and the
critic's forward pass on the rollout serves both losses (all three are exactly what v1
recomputes).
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

    def imagine(self, wm, h, z, generator=None, horizon=None, actions=None):
        """Roll the prior forward from start states h (N, D), z (N, S*C) for `horizon` steps
        (default cfg.imag_horizon) with the actor's sampled actions -- or, open loop, with
        given `actions` (H, N, A) (scripts/open_loop_rewards.py compares the two).
        Returns feats (H+1, N, F), actions (H, N, A), policy entropies (H, N) (None when
        the actions were given)."""
        horizon = self.cfg.imag_horizon if horizon is None else horizon
        if actions is not None and len(actions) < horizon:
            raise ValueError(f"imagine: {len(actions)} actions given for a horizon of {horizon}")
        if horizon < 1:
            raise ValueError(f"imagine: horizon {horizon}; at least 1 step")
        feats, taken, ents = [torch.cat([h, z], -1)], [], []
        for t in range(horizon):
            if actions is None:
                dist = self.policy(feats[-1].detach())
                action = dist.sample(generator)
                ents.append(dist.entropy())
            else:
                action = actions[t]
            h, z, _ = wm.rssm.img_step(h, z, action, generator)
            feats.append(torch.cat([h, z], -1))
            taken.append(action)
        return torch.stack(feats), torch.stack(taken), torch.stack(ents) if ents else None

    def losses(self, wm, start_h, start_z, start_terminal, generator=None, amp=None):
        """Actor and critic losses from one imagined rollout.

        The critic runs once on the rollout: its values bootstrap the returns and enter the
        actor's advantage (gradient to the features, through the frozen dynamics), and the
        same logits, sliced to the first H steps, are regressed on the returns. The caller
        backpropagates each loss into its own parameters only (`backward(inputs=...)`), so
        the critic's weights get no gradient from the actor loss and the actor none from the
        critic loss -- what v1 gets from a second critic pass on stop-gradient features."""
        cfg = self.cfg
        with amp:
            feats, actions, ent = self.imagine(wm, start_h, start_z, generator)  # (H+1, N, F)
            reward = TwoHot(wm.reward_head(feats[1:]), self.bins).mean()       # (H, N)
            critic_logits = self.critic(feats)                                 # (H+1, N, bins)
            with torch.no_grad():
                cont = (wm.cont_head(feats[1:]).squeeze(-1) > 0).float()      # mode
                slow = TwoHot(self.slow_critic(feats[:-1]), self.bins).mean()   # (H, N)
        value = TwoHot(critic_logits, self.bins).mean()                        # (H+1, N)
        cont = torch.cat([(1.0 - start_terminal.float())[None], cont], 0)    # (H+1, N)
        weight = (torch.cumprod(cfg.discount * cont, 0) / cfg.discount).detach()
        ret = lambda_returns(reward, value, cfg.discount * cont[1:], cfg.return_lambda)
        self.retnorm.update(ret)
        scale = self.retnorm.scale()
        adv = (ret - value[:-1]) / scale                                      # (H, N)
        actor_loss = (-adv - cfg.actor_entropy * ent) * weight[:-1]
        actor_loss = cfg.actor_scale * actor_loss.mean()

        dist = TwoHot(critic_logits[:-1], self.bins)                           # (H, N)
        critic_loss = -dist.log_prob(ret.detach()) - cfg.slowreg * dist.log_prob(slow)
        critic_loss = cfg.critic_scale * (critic_loss * weight[:-1]).mean()
        metrics = {
            "actor/entropy": ent.mean().detach(), "actor/adv": adv.mean().detach(),
            "actor/ret": ret.mean().detach(), "actor/ret_scale": scale.detach(),
            "actor/imag_reward": reward.mean().detach(), "actor/action_mag": actions.abs().mean().detach(),
            "loss/actor": actor_loss.detach(),
            "loss/critic": critic_loss.detach(), "critic/value": value[:-1].mean().detach(),
        }
        return actor_loss, critic_loss, metrics

    @torch.no_grad()
    def update_slow_critic(self) -> None:
        """v1 SlowUpdater: copy at the first update, then EMA every `slow_critic_every`."""
        n = int(self.slow_updates)
        if n % self.cfg.slow_critic_every == 0:
            mix = 1.0 if n == 0 else self.cfg.slow_critic_fraction
            for slow, fast in zip(self.slow_critic.parameters(), self.critic.parameters()):
                slow.lerp_(fast, mix)
        self.slow_updates += 1
