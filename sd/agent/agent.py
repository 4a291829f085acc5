"""The DreamerV3 agent: world model + actor-critic, their Adam optimisers, one `update` per
replayed batch, and `act` for the environment loop."""
from __future__ import annotations

import time

import numpy as np
import torch
from torch import nn

from sd.agent.behavior import ActorCritic
from sd.agent.config import AgentConfig
from sd.agent.world_model import WorldModel, autocast
from sd.errors import UserError
from sd.methods import MethodSpec

# dtypes of replay keys when moved to torch; other keys keep their numpy dtype.
_FLOAT_KEYS = ("action", "reward")
# observation keys acting reads (the encoder input of every method)
ACT_KEYS = ("image", "mask", "mask_fm")


def to_torch(batch: dict, device) -> dict:
    out = {}
    for key, value in batch.items():
        t = torch.as_tensor(value)
        if key in _FLOAT_KEYS:
            t = t.float()
        out[key] = t.to(device, non_blocking=True)
    return out


def check_loss_scales(scales: dict, term_names) -> None:
    """A scale that is neither a default (sd.agent.config) nor a loss term of this run is a
    misspelt key (`--set agent.loss_scales.imgae=0` would otherwise change nothing): stop,
    naming it and the terms. Checked on the first update, when the terms are known."""
    from sd.agent.config import default_loss_scales

    stray = sorted(set(scales) - set(default_loss_scales()) - set(term_names))
    if stray:
        raise UserError(f"agent.loss_scales.{stray[0]}: no loss term of that name in this run; "
                        f"valid: {', '.join(sorted(set(term_names) | set(default_loss_scales())))}")


class _Ticker:
    """Accumulates wall time per phase into a dict (no-op when the dict is None)."""

    def __init__(self, timings, device):
        self.timings, self.device = timings, device
        self.last = time.perf_counter() if timings is not None else 0.0

    def __call__(self, name: str) -> None:
        if self.timings is None:
            return
        if self.device.type == "cuda":
            torch.cuda.synchronize()
        now = time.perf_counter()
        self.timings[name] = self.timings.get(name, 0.0) + now - self.last
        self.last = now


class Agent(nn.Module):
    def __init__(self, cfg: AgentConfig, spec: MethodSpec, action_dim: int,
                 device: str | torch.device = "cpu", seed: int = 0):
        super().__init__()
        self.cfg, self.spec, self.action_dim = cfg, spec, action_dim
        self.device = torch.device(device)
        self.wm = WorldModel(cfg, spec, action_dim)
        self.ac = ActorCritic(cfg, action_dim)
        self.to(self.device)
        self.model_opt = self._adam(self.wm.parameters(), cfg.model_lr, cfg.model_eps)
        self.actor_opt = self._adam(self.ac.actor.parameters(), cfg.actor_lr, cfg.actor_eps)
        self.critic_opt = self._adam(self.ac.critic.parameters(), cfg.critic_lr, cfg.critic_eps)
        # Separate random streams: training updates and acting (both checkpointed).
        self.train_gen = torch.Generator(self.device).manual_seed(seed * 2 + 1)
        self.act_gen = torch.Generator(self.device).manual_seed(seed * 2 + 2)
        # Baselines' extension points (see add_model_params, add_post_model_hook):
        # optimisers of their own (checkpointed by name) and steps after the model's.
        self.extra_optimizers: dict[str, torch.optim.Optimizer] = {}
        self.post_model_hooks: list = []
        self._scales_checked = False

    def add_model_params(self, module: nn.Module) -> None:
        """Register extra world-model modules (baselines) and rebuild the model optimiser."""
        self.wm.extra_modules.append(module.to(self.device))
        self.model_opt = self._adam(self.wm.parameters(), self.cfg.model_lr, self.cfg.model_eps)

    def add_post_model_hook(self, fn) -> None:
        """`fn(ctx) -> metrics` runs after each world-model step, with that step's context
        (sd.agent.world_model; its graph is freed, so detach what you read) -- e.g. a
        Lagrange multiplier's dual step or an adversary's own updates, with an optimiser
        the baseline puts in `extra_optimizers` (kept in the checkpoint by name). Modules
        it trains that are not world-model parameters must not be in `extra_modules`."""
        self.post_model_hooks.append(fn)

    def model_grad_groups(self) -> dict[str, list]:
        """The world model's parameters in named groups, each clipped to model_clip on its
        own (metric grad/<name>). The core has one group. A baseline whose original steps
        separate optimisers (TIA: task stream, distractor stream, decoders) overrides this,
        so that one group's large gradients do not scale down another's step."""
        return {"model": list(self.wm.parameters())}

    def clip_model_grads(self) -> dict:
        """Clip each of model_grad_groups to model_clip; their norms before clipping."""
        return {f"grad/{name}": nn.utils.clip_grad_norm_(params, self.cfg.model_clip)
                for name, params in self.model_grad_groups().items()}

    @staticmethod
    def _adam(params, lr, eps):
        # foreach: one multi-tensor kernel per step instead of a Python loop over tensors
        return torch.optim.Adam(params, lr, eps=eps, foreach=True)

    # --- training -------------------------------------------------------------------------
    def update(self, batch: dict, timings: dict | None = None) -> dict:
        """One update of world model, actor and critic on a replay batch (B, T, ...).
        Returns metrics as 0-d tensors / floats; `timings` (if given) gets the seconds of
        the world-model and actor-critic phases."""
        cfg, g = self.cfg, self.train_gen
        tick = _Ticker(timings, self.device)
        batch = to_torch(batch, self.device)
        self.train()
        loss, ctx, metrics = self.wm.loss(batch, g)
        if not self._scales_checked:
            check_loss_scales(cfg.loss_scales, ctx["term_names"])
            self._scales_checked = True
        self.model_opt.zero_grad(set_to_none=True)
        loss.backward()
        metrics.update(self.clip_model_grads())
        self.model_opt.step()
        for hook in self.post_model_hooks:
            metrics.update(hook(ctx))
        tick("world_model")

        start_h = ctx["h"].detach().reshape(-1, cfg.deter).float()
        start_z = ctx["z"].detach().reshape(-1, cfg.stoch * cfg.classes).float()
        start_term = batch["is_terminal"].reshape(-1)
        amp = autocast(cfg, self.device)
        actor_params, critic_params = list(self.ac.actor.parameters()), list(self.ac.critic.parameters())
        self.wm.requires_grad_(False)          # gradients flow through, not into, the world model
        try:
            actor_loss, critic_loss, ac_metrics = self.ac.losses(self.wm, start_h, start_z, start_term, g, amp)
            self.actor_opt.zero_grad(set_to_none=True)
            self.critic_opt.zero_grad(set_to_none=True)
            # each loss into its own parameters only (see ActorCritic.losses). The critic's
            # short backward goes first and keeps the shared graph; the actor's long one
            # through the rollout then frees it as it goes.
            critic_loss.backward(inputs=critic_params, retain_graph=True)
            actor_loss.backward(inputs=actor_params)
            del actor_loss, critic_loss
        finally:
            self.wm.requires_grad_(True)
        metrics["grad/actor"] = nn.utils.clip_grad_norm_(actor_params, cfg.actor_clip)
        metrics["grad/critic"] = nn.utils.clip_grad_norm_(critic_params, cfg.critic_clip)
        self.actor_opt.step()
        self.critic_opt.step()
        self.ac.update_slow_critic()
        metrics.update(ac_metrics)
        tick("actor_critic")
        return metrics

    # --- acting -------------------------------------------------------------------------
    def initial_state(self):
        a = torch.zeros(1, self.action_dim, device=self.device)
        h = torch.zeros(1, self.cfg.deter, device=self.device)
        z = torch.zeros(1, self.cfg.stoch * self.cfg.classes, device=self.device)
        return h, z, a

    @torch.no_grad()
    def act(self, obs: dict, state, is_first: bool, mode: str = "sample", generator=None):
        """obs: one observation (numpy, unbatched). Returns (action (A,) float32 in [-1, 1],
        new state). The state resets itself when is_first."""
        obs = {k: np.asarray(v)[None] for k, v in obs.items() if k in ACT_KEYS}
        actions, state = self.act_batch(obs, state, np.array([is_first]), mode,
                                        [generator or self.act_gen])
        return actions[0], state

    @torch.no_grad()
    def act_batch(self, obs: dict, state, is_first, mode: str = "sample", generators=None):
        """N environments in lockstep: obs maps keys to stacked (N, ...) numpy arrays,
        state is (h, z, prev_action) with N rows, is_first (N,) bool. Row n draws its
        noise (latent sample, then action) from generators[n] (a list of N generators) or,
        for generators=None, all rows from the acting stream. A row gets the same numbers
        from its own generator whatever the other rows do, so an episode acted on in a
        batch gets the actions it gets alone. Returns (actions (N, A) float32, new state)."""
        if self.training:
            self.eval()
        h, z, prev_action = state
        x = {k: torch.as_tensor(np.asarray(v))[:, None].to(self.device) for k, v in obs.items()
             if k in ACT_KEYS}
        n = next(iter(x.values())).shape[0]
        if generators is None:
            generators = [self.act_gen]
        if len(generators) == n:
            def draw(fn, shape):           # one row per generator: (N, *shape)
                return torch.stack([fn(shape, generator=g, device=self.device) for g in generators])
        elif len(generators) == 1:
            def draw(fn, shape):
                return fn((n, *shape), generator=generators[0], device=self.device)
        else:
            raise ValueError(f"{len(generators)} generators for {n} rows")
        with autocast(self.cfg, self.device):
            embed = self.wm.embed(x)[:, 0].float()
            first = torch.as_tensor(np.asarray(is_first, bool), device=self.device)
            h, z = self.wm.rssm.obs_step(h, z, prev_action, embed, first,
                                         noise=draw(torch.rand, (self.cfg.stoch, 1)))
            dist = self.ac.policy(torch.cat([h, z], -1))
        if mode == "mode":
            action = dist.mode()
        else:
            action = dist.sample(eps=draw(torch.randn, (self.action_dim,)))
        action = action.clamp(-1.0, 1.0)
        return action.cpu().numpy().astype(np.float32), (h, z, action)

    # --- checkpoint -----------------------------------------------------------------------
    def full_state(self) -> dict:
        return {
            "modules": self.state_dict(),
            "model_opt": self.model_opt.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "train_gen": self.train_gen.get_state(),
            "act_gen": self.act_gen.get_state(),
            "extra_opts": {name: opt.state_dict() for name, opt in self.extra_optimizers.items()},
        }

    def load_full_state(self, state: dict) -> None:
        self.load_state_dict(state["modules"])
        self.model_opt.load_state_dict(state["model_opt"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.train_gen.set_state(state["train_gen"])
        self.act_gen.set_state(state["act_gen"])
        saved = state.get("extra_opts", {})
        if set(saved) != set(self.extra_optimizers):
            raise ValueError(f"checkpoint optimisers {sorted(saved)} != this agent's {sorted(self.extra_optimizers)}")
        for name, opt in self.extra_optimizers.items():
            opt.load_state_dict(saved[name])
