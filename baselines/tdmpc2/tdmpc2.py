"""TD-MPC2 from pixels (Hansen, Su, Wang, ICLR 2024): hyperparameters, replay sampling of
frame-stacked sub-trajectories, the joint-embedding loss, and the agent that updates and
acts (MPPI, from tdmpc2_plan.py, or the policy prior). The implicit world model's networks
(conv encoder with SimNorm latent, MLP dynamics, reward head, Q ensemble, policy prior) are
in tdmpc2_nets.py.

Every value's source is in README.md (the official code is nicklashansen/tdmpc2, cited
below as `config.yaml:LINE`, `tdmpc2.py:LINE`, `layers.py:LINE`, ... at commit e9f5932).
This is an independent implementation: the maths follows the paper and that code, the
structure is the suite's (explicit torch.Generators for every random draw, so a run
resumed from a checkpoint continues exactly; one batched rollout of all MPPI samples).

Shapes: N rows (envs / batch), S samples, K elites, P policy trajectories, H horizon,
A action dims, L latent dims, F stacked frames, E Q-functions, C bins.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from sd.errors import UserError, unknown
from sd.runtime import load_sibling

# The networks and the planner sit beside this file; baselines/ is not a package, so they
# load by path.
_nets = load_sibling(__file__, "tdmpc2_nets")
simnorm, soft_ce, decode, shift_crop = _nets.simnorm, _nets.soft_ce, _nets.decode, _nets.shift_crop
WorldModel = _nets.WorldModel
_plan = load_sibling(__file__, "tdmpc2_plan")
RowNoise, PlanSettings, estimate_value, mppi = _plan.RowNoise, _plan.PlanSettings, _plan.estimate_value, _plan.mppi

# --------------------------------------------------------------------------------------
# Hyperparameters
# --------------------------------------------------------------------------------------

ACT_CHOICES = ("plan", "policy")
MODEL_SIZES = ("auto", "5m", "cpu", "tiny")


@dataclass
class Hyper:
    """TD-MPC2's hyperparameters, `--set baseline.KEY=VALUE` or `baseline:` in run.yaml.
    Defaults: the paper's single-task model (5M parameters) and recipe; README.md gives the
    source of each. A `model_size` preset sets some fields first; keys given explicitly
    win over it."""
    model_size: str = "auto"     # auto (the run's --size if tiny or cpu, else 5m) | 5m | cpu | tiny
    # --- architecture ---------------------------------------------------------------------
    num_channels: int = 32       # conv channels; latent_dim = 16 x num_channels (the 4x4 conv
                                 # output flattened: 512 for the paper's 32 channels)
    mlp_dim: int = 512           # hidden units of dynamics, reward, policy and Q MLPs (2 layers)
    num_q: int = 5               # Q-functions in the ensemble
    dropout: float = 0.01        # dropout after the first layer of each Q-function
    simnorm_dim: int = 8         # SimNorm group size
    num_bins: int = 101          # two-hot bins of reward and Q heads
    vmin: float = -10.0          # lowest bin (symlog space)
    vmax: float = 10.0           # highest bin (symlog space)
    frame_stack: int = 3         # stacked RGB frames per observation
    shift_pad: int = 3           # random-shift augmentation: replicate-pad, random crop back
    shift_when_acting: bool = True  # the official encoder shifts acting inputs too
    # --- training -------------------------------------------------------------------------
    batch_size: int = 256        # sub-trajectories per update
    horizon: int = 3             # rollout length of the loss and of planning
    rho: float = 0.5             # temporal decay of the loss terms (weight rho^t)
    consistency_coef: float = 20.0
    reward_coef: float = 0.1
    value_coef: float = 0.1
    entropy_coef: float = 1e-4   # policy prior's entropy bonus
    log_std_min: float = -10.0   # policy log-std range
    log_std_max: float = 2.0
    lr: float = 3e-4             # Adam (model and policy)
    enc_lr_scale: float = 0.3    # encoder learning rate = lr x enc_lr_scale
    pi_eps: float = 1e-5         # Adam epsilon of the policy optimiser
    grad_clip_norm: float = 20.0
    tau: float = 0.01            # Polyak rate of the target Qs and of the Q scale
    discount_denom: float = 5.0  # discount = clip((T/denom - 1)/(T/denom), min, max), T = episode length
    discount_min: float = 0.95
    discount_max: float = 0.995
    utd: float = 1.0             # updates per agent step once seeding is over (the end of
                                 # seeding pays the seed steps' updates at once, as the original)
    # --- planning (MPPI) ------------------------------------------------------------------
    act: str = "plan"            # acting while training: plan (MPPI) | policy (the prior alone)
    eval_act: str = "plan"       # acting at evaluation (no exploration noise): plan | policy
    iterations: int = 6          # +2 when the action space has >= 20 dims (as the original)
    num_samples: int = 512
    num_elites: int = 64
    num_pi_trajs: int = 24       # of the samples, trajectories of the policy prior
    min_std: float = 0.05
    max_std: float = 2.0
    temperature: float = 0.5

    @property
    def latent_dim(self) -> int:
        return 16 * self.num_channels


# Presets: the fields a model size sets (the rest keep the defaults above). `5m` is the
# paper's single-task DMC size (official MODEL_SIZE[5] + config.yaml). `cpu` is for studies
# on the 2-core machine at the learn-check budget (README.md "Sizes"): half the width, a
# quarter of the batch and of the planning samples x iterations. `tiny` is for CPU tests and
# the smoke profile only: far too small to control anything.
PRESETS: dict[str, dict] = {
    "5m": {},
    "cpu": dict(num_channels=16, mlp_dim=256, batch_size=64, num_samples=256, num_elites=32,
                num_pi_trajs=12, iterations=3),
    "tiny": dict(num_channels=4, mlp_dim=64, batch_size=16, num_samples=64, num_elites=8,
                 num_pi_trajs=4, iterations=2),
}


def resolve(given: dict | None, run_size: str) -> Hyper:
    """Hyper from `cfg.baseline`: preset (by model_size; auto follows the run's --size)
    <- explicitly given keys. Unknown keys / bad values: one-line UserError."""
    from sd.agent.baseline import resolve_hyper

    given = dict(given or {})
    size = str(given.get("model_size", "auto"))
    if size not in MODEL_SIZES:
        raise unknown("tdmpc2 model_size", size, MODEL_SIZES)
    if size == "auto":
        size = run_size if run_size in ("tiny", "cpu") else "5m"
    hyper = resolve_hyper("tdmpc2", Hyper, {**PRESETS[size], **given, "model_size": size})
    for key in ("act", "eval_act"):
        if getattr(hyper, key) not in ACT_CHOICES:
            raise unknown(f"tdmpc2 {key}", getattr(hyper, key), ACT_CHOICES)
    checks = [
        ("horizon", hyper.horizon >= 1), ("frame_stack", hyper.frame_stack >= 1),
        ("num_q", hyper.num_q >= 2), ("batch_size", hyper.batch_size >= 1),
        ("num_bins", hyper.num_bins >= 2), ("vmax", hyper.vmax > hyper.vmin),
        ("simnorm_dim", hyper.simnorm_dim >= 1),
        ("num_channels", hyper.num_channels >= 1 and hyper.simnorm_dim >= 1
         and hyper.latent_dim % hyper.simnorm_dim == 0),
        ("num_samples", hyper.num_samples > hyper.num_pi_trajs >= 0),
        ("num_elites", 1 <= hyper.num_elites <= hyper.num_samples),
        ("iterations", hyper.iterations >= 1), ("utd", hyper.utd > 0),
        ("max_std", hyper.max_std >= hyper.min_std > 0), ("shift_pad", hyper.shift_pad >= 0),
        ("dropout", 0 <= hyper.dropout < 1),
        ("discount_denom", hyper.discount_denom > 1), ("rho", 0 < hyper.rho <= 1),
        ("tau", 0 < hyper.tau <= 1), ("temperature", hyper.temperature > 0),
    ]
    for key, ok in checks:
        if not ok:
            raise UserError(f"tdmpc2 hyperparameter {key}={getattr(hyper, key)!r} is out of range "
                            f"(horizon, frame_stack, iterations >= 1; num_q >= 2; "
                            f"num_pi_trajs < num_samples; 1 <= num_elites <= num_samples; "
                            f"16 x num_channels divisible by simnorm_dim >= 1; 0 < min_std <= max_std; "
                            f"0 <= dropout < 1; discount_denom > 1; 0 < rho, tau <= 1; temperature > 0)")
    return hyper


def discount_for(hyper: Hyper, episode_length: int) -> float:
    """The original's heuristic: longer episodes, larger discount (0.99 for DMC's 500 steps)."""
    frac = episode_length / hyper.discount_denom
    return float(min(max((frac - 1) / frac, hyper.discount_min), hyper.discount_max))


# --------------------------------------------------------------------------------------
# Replay: frame-stacked sub-trajectories
# --------------------------------------------------------------------------------------

def stack_index(is_first: np.ndarray, frames: int) -> np.ndarray:
    """For windows (B, W) of replay steps: the step index of each of the `frames` stacked
    frames of the observations at positions frames-1 .. W-1 -> (B, W-frames+1, frames).
    A frame from before the latest episode start repeats that start's frame (the original's
    frame stack is filled with the first frame at reset)."""
    b, w = is_first.shape
    pos = np.arange(w)
    start = np.maximum.accumulate(np.where(is_first, pos[None], 0), axis=1)   # (B, W)
    obs_pos = pos[frames - 1:]                                               # (T,)
    want = obs_pos[:, None] - (frames - 1) + np.arange(frames)[None]         # (T, F)
    return np.maximum(want[None], start[:, obs_pos, None])                   # (B, T, F)


def history_frames(images: np.ndarray, is_first: np.ndarray, frames: int) -> np.ndarray:
    """The frame history an acting state needs, from the latest k <= frames-1 replayed
    steps of the episode in progress: images (k, h, w, 3) uint8, is_first (k,) -> (frames-1,
    3, h, w), oldest first; a frame from before the episode's start (or before the replay's
    first step) repeats the start's frame, as stack_index does for the same steps."""
    start = int(np.flatnonzero(is_first).max()) if is_first.any() else 0
    ep = images[start:]                                                    # this episode's
    need = frames - 1
    ep = np.concatenate([np.repeat(ep[:1], need - len(ep), 0), ep]) if len(ep) < need else ep[-need:]
    return np.ascontiguousarray(ep.transpose(0, 3, 1, 2))


def sample_batch(replay, batch: int, horizon: int, frames: int, max_tries: int = 1000) -> dict:
    """Sub-trajectories of horizon+1 observations inside one episode (the original samples
    slices within episodes), each observation a stack of `frames` frames. Windows of the
    suite's Replay that cross an episode start inside the rollout are redrawn.
    -> numpy: obs (H+1, B, 3F, 64, 64) uint8, action (H, B, A), reward (H, B), terminal (H, B)."""
    w = frames - 1 + horizon + 1
    out = replay.sample(batch, w)
    bad = out["is_first"][:, frames:].any(1)
    tries = 0
    while bad.any():
        tries += 1
        if tries > max_tries:
            raise UserError(f"replay holds no window of {horizon + 1} steps inside one episode; "
                            f"episodes must be longer than horizon={horizon}")
        idx = np.flatnonzero(bad)
        more = replay.sample(len(idx), w)
        for key in out:
            out[key][idx] = more[key]
        bad[idx] = more["is_first"][:, frames:].any(1)
    index = stack_index(out["is_first"], frames)                            # (B, H+1, F)
    images = out["image"][np.arange(batch)[:, None, None], index]           # (B, H+1, F, h, w, 3)
    bsz, t, f, h, wd, c = images.shape
    obs = images.transpose(1, 0, 2, 5, 3, 4).reshape(t, bsz, f * c, h, wd)   # (H+1, B, 3F, h, w)
    sl = slice(frames, w)          # transitions: action at obs t, reward/terminal on reaching t+1
    return {"obs": np.ascontiguousarray(obs),
            "action": np.ascontiguousarray(out["action"][:, frames - 1:w - 1].swapaxes(0, 1)),
            "reward": np.ascontiguousarray(out["reward"][:, sl].swapaxes(0, 1)),
            "terminal": np.ascontiguousarray(out["is_terminal"][:, sl].swapaxes(0, 1))}


# --------------------------------------------------------------------------------------
# The joint-embedding loss's latent rollout
# --------------------------------------------------------------------------------------

def consistency_loss(z0: torch.Tensor, actions: torch.Tensor, targets: torch.Tensor, next_fn,
                     rho: float):
    """Latent rollout z_{t+1} = next(z_t, a_t) from z0 (B, L) under actions (H, B, A) and its
    loss against the encoder's next latents targets (H, B, L): sum_t rho^t MSE_t / H.
    -> (loss, latents (H+1, B, L))."""
    z, zs, loss = z0, [z0], 0.0
    for t in range(actions.shape[0]):
        z = next_fn(z, actions[t])
        loss = loss + rho ** t * F.mse_loss(z, targets[t])
        zs.append(z)
    return loss / actions.shape[0], torch.stack(zs)


# --------------------------------------------------------------------------------------
# The agent
# --------------------------------------------------------------------------------------

def _to(batch: dict, device) -> dict:
    return {k: torch.as_tensor(v).to(device) for k, v in batch.items()}


class TDMPC2Agent(nn.Module):
    """World model + its two Adam optimisers (model with a slower encoder; policy prior),
    the running Q scale, and acting. Duck-types what sd.agent.driver.evaluate needs
    (device, initial_state, act_batch), so evaluation is the suite's own."""

    def __init__(self, hyper: Hyper, action_dim: int, discount: float, device="cpu", seed: int = 0,
                 image_size: int = 64):
        super().__init__()
        h = self.h = hyper
        self.action_dim, self.discount, self.image_size = action_dim, float(discount), image_size
        self.device = torch.device(device)
        self.model = WorldModel(hyper, action_dim)
        self.register_buffer("q_scale", torch.ones(1))       # RunningScale (scale.py)
        self.to(self.device)
        m = self.model
        self.optim = torch.optim.Adam([
            {"params": list(m.encoder.parameters()), "lr": h.lr * h.enc_lr_scale},
            {"params": [*m.dynamics.parameters(), *m.reward_head.parameters(), *m.q.parameters()]},
        ], lr=h.lr, foreach=True)
        self.pi_optim = torch.optim.Adam(m.pi_head.parameters(), lr=h.lr, eps=h.pi_eps, foreach=True)
        self.train_gen = torch.Generator(self.device).manual_seed(seed * 2 + 1)
        self.act_gen = torch.Generator(self.device).manual_seed(seed * 2 + 2)
        self.plan_settings = PlanSettings(
            horizon=h.horizon, iterations=h.iterations + 2 * int(action_dim >= 20),
            num_samples=h.num_samples, num_elites=h.num_elites, num_pi_trajs=h.num_pi_trajs,
            min_std=h.min_std, max_std=h.max_std, temperature=h.temperature, discount=self.discount)
        self.eval()

    # --- training -------------------------------------------------------------------------
    def _offsets(self, n: int, g) -> torch.Tensor:
        return torch.randint(0, 2 * self.h.shift_pad + 1, (n, 2), generator=g, device=self.device)

    def update(self, batch: dict) -> dict:
        """One update on a batch of sample_batch (numpy or tensors, time-major): the model
        (consistency + reward + value), then the policy prior, then the target Qs."""
        h, m, g = self.h, self.model, self.train_gen
        b = _to(batch, self.device)
        obs, action = b["obs"], b["action"].float()                          # (H+1, B, 3F, 64, 64), (H, B, A)
        reward, term = b["reward"].float(), b["terminal"].float()            # (H, B)
        hzn, bsz = action.shape[:2]
        rho_t = h.rho ** torch.arange(hzn + 1, device=self.device, dtype=torch.float32)
        with torch.no_grad():                          # targets (eval mode: no dropout)
            flat = obs[1:].flatten(0, 1)
            next_z = m.encoder(flat, self._offsets(flat.shape[0], g)).view(hzn, bsz, -1)
            a_next = m.policy(next_z, torch.randn(next_z.shape[:-1] + (self.action_dim,),
                                                  generator=g, device=self.device))[0]
            pair = torch.randperm(h.num_q, generator=g, device=self.device)[:2]
            q_next = m.q_pair(next_z, a_next, pair, "min", which="target")[..., 0]
            td = reward + self.discount * (1 - term) * q_next                  # (H, B)
        self.train()
        z0 = m.encoder(obs[0], self._offsets(bsz, g))
        cons, zs = consistency_loss(z0, action, next_z, m.next, h.rho)        # zs (H+1, B, L)
        qs = m.q_logits(zs[:-1], action, "online", g)                         # (E, H, B, C)
        rew_logits = m.reward_head(torch.cat([zs[:-1], action], -1))          # (H, B, C)
        reward_loss = (soft_ce(rew_logits, reward, m.bins).mean(-1) * rho_t[:hzn]).sum() / hzn
        value_ce = soft_ce(qs, td[None].expand(h.num_q, -1, -1), m.bins).mean(-1)   # (E, H)
        value_loss = (value_ce * rho_t[:hzn]).sum() / (hzn * h.num_q)
        total = h.consistency_coef * cons + h.reward_coef * reward_loss + h.value_coef * value_loss
        self.optim.zero_grad(set_to_none=True)
        total.backward()
        model_params = [p for group in self.optim.param_groups for p in group["params"]]
        grad_model = nn.utils.clip_grad_norm_(model_params, h.grad_clip_norm)
        self.optim.step()

        # policy prior: maximise scaled Q (detached Q parameters) + entropy, decayed in time
        zd = zs.detach()
        eps = torch.randn(zd.shape[:-1] + (self.action_dim,), generator=g, device=self.device)
        a_pi, _, entropy, scaled_entropy = m.policy(zd, eps)
        pair = torch.randperm(h.num_q, generator=g, device=self.device)[:2]
        q_pi = m.q_pair(zd, a_pi, pair, "avg", which="detached", generator=g)      # (H+1, B, 1)
        self._update_scale(q_pi[0].detach())
        q_pi = q_pi / self.q_scale
        pi_loss = ((-(h.entropy_coef * scaled_entropy + q_pi)).mean((1, 2)) * rho_t).mean()
        self.pi_optim.zero_grad(set_to_none=True)
        pi_loss.backward()
        grad_pi = nn.utils.clip_grad_norm_(m.pi_head.parameters(), h.grad_clip_norm)
        self.pi_optim.step()
        m.q.soft_update(h.tau)
        self.eval()
        return {"loss/consistency": cons.detach(), "loss/reward": reward_loss.detach(),
                "loss/value": value_loss.detach(), "loss/total": total.detach(),
                "loss/pi": pi_loss.detach(), "grad/model": grad_model, "grad/pi": grad_pi,
                "pi/entropy": entropy.detach().mean(), "pi/q_scale": self.q_scale[0].clone(),
                "value/td_target": td.mean()}

    @torch.no_grad()
    def _update_scale(self, q: torch.Tensor) -> None:
        """Running scale of Q: lerp towards max(1, P95 - P5) of the batch (scale.py)."""
        lo, hi = torch.quantile(q.flatten().float(), torch.tensor([0.05, 0.95], device=q.device))
        self.q_scale.lerp_(torch.clamp(hi - lo, min=1.0).reshape(1), self.h.tau)

    # --- acting ---------------------------------------------------------------------------
    def state_with_history(self, frames: np.ndarray):
        """An acting state whose frame stack holds `frames` ((F-1, 3, s, s) uint8, oldest
        first; history_frames) and no previous plan: for a first action inside an episode
        (the seed steps end mid-episode), so the encoder sees the real history, as the
        replay's stacks of these steps do."""
        hist, mean = self.initial_state()
        return torch.as_tensor(frames, device=self.device).reshape(hist.shape), mean

    def initial_state(self):
        """(previous frames (1, (F-1) x 3 x 64 x 64) uint8, previous plan mean (1, H x A))."""
        s = self.image_size
        return (torch.zeros(1, (self.h.frame_stack - 1) * 3 * s * s, dtype=torch.uint8, device=self.device),
                torch.zeros(1, self.h.horizon * self.action_dim, device=self.device))

    @torch.no_grad()
    def act(self, obs: dict, state, is_first: bool, mode: str = "train", generator=None):
        actions, state = self.act_batch({"image": np.asarray(obs["image"])[None]}, state,
                                        np.array([is_first]), mode, [generator or self.act_gen])
        return actions[0], state

    @torch.no_grad()
    def act_batch(self, obs: dict, state, is_first, mode: str = "train", generators=None):
        """N envs in lockstep: obs["image"] (N, 64, 64, 3) uint8, state rows as
        initial_state, is_first (N,). mode "train": `h.act` with exploration noise; "eval":
        `h.eval_act` without (the original's eval_mode). Row n draws from generators[n].
        -> (actions (N, A) float32, new state)."""
        if self.training:
            self.eval()
        h, m = self.h, self.model
        frames, prev_mean = state
        img = torch.as_tensor(np.asarray(obs["image"])).to(self.device).permute(0, 3, 1, 2)  # (N, 3, s, s)
        n, s = img.shape[0], img.shape[-1]
        first = torch.as_tensor(np.asarray(is_first, bool), device=self.device)
        hist = frames.view(n, h.frame_stack - 1, 3, s, s)
        hist = torch.where(first[:, None, None, None, None], img[:, None].expand_as(hist), hist)
        stack = torch.cat([hist, img[:, None]], 1).reshape(n, 3 * h.frame_stack, s, s)
        noise = RowNoise(generators or [self.act_gen], n, self.device)
        offsets = noise.randint(2 * h.shift_pad + 1, 2) if h.shift_when_acting else None
        z = m.encoder(stack, offsets)
        eval_mode = mode == "eval"
        how = h.eval_act if eval_mode else h.act
        if how == "plan":
            action, mean = mppi(m, z, prev_mean.view(n, h.horizon, self.action_dim), first,
                                eval_mode, noise, self.plan_settings)
        else:
            a, a_mean, _, _ = m.policy(z, noise.randn(self.action_dim))
            action, mean = (a_mean if eval_mode else a), torch.zeros_like(prev_mean)
        new_state = (stack[:, 3:].reshape(n, -1).contiguous(), mean.reshape(n, -1))
        return action.float().cpu().numpy(), new_state

    # --- checkpoint -----------------------------------------------------------------------
    def full_state(self) -> dict:
        return {"modules": self.state_dict(), "optim": self.optim.state_dict(),
                "pi_optim": self.pi_optim.state_dict(), "train_gen": self.train_gen.get_state(),
                "act_gen": self.act_gen.get_state()}

    def load_full_state(self, state: dict) -> None:
        self.load_state_dict(state["modules"])
        self.optim.load_state_dict(state["optim"])
        self.pi_optim.load_state_dict(state["pi_optim"])
        self.train_gen.set_state(state["train_gen"])
        self.act_gen.set_state(state["act_gen"])


def parameter_count(agent: TDMPC2Agent) -> int:
    """Learnable parameters (the paper's model-size measure; target Qs are buffers)."""
    return sum(p.numel() for p in agent.parameters())


__all__ = ["Hyper", "PRESETS", "resolve", "discount_for", "simnorm", "soft_ce", "decode",
           "shift_crop", "stack_index", "history_frames", "sample_batch", "WorldModel", "consistency_loss",
           "RowNoise", "PlanSettings", "estimate_value", "mppi", "TDMPC2Agent",
           "parameter_count"]
