"""RePo (Zhu, Simchowitz, Gadipudi, Gupta; NeurIPS 2023) on the suite's DreamerV3 core.

RePo trains the representation without reconstruction: the world model maximises reward
prediction (plus the core's continue head here) subject to a bound on how much the
posterior says that the prior cannot predict,

    max  E[log p(r_t | s_t)]   s.t.   E[ KL( q(s_t | s_{t-1}, a_{t-1}, o_t) || p(s_t | s_{t-1}, a_{t-1}) ) ] <= epsilon,

solved by dual gradient descent on the Lagrangian: the model minimises
reward loss + beta * (KL_balanced - epsilon) with beta held fixed (detached), and beta,
kept in log space so that it stays positive, takes its own Adam step on
-log(beta) * (KL - epsilon) after each model step: it rises while the KL is above
epsilon and falls towards 0 (never below) while it is under. The KL is balanced: its
prior-side part KL(sg(q) || p) has weight alpha = n / (1 + n), its posterior-side part
KL(q || sg(p)) weight 1 - alpha, n = `prior_train_steps` (official code,
algorithms/repo/repo.py:64-83; the dual step :93-96; log-space beta :17-23).

Optionally (`decoder: true`, the default) an image decoder reads the features through a
stop-gradient, as the official code's probe decoder does (repo.py:45-53): it trains the
decoder alone and only feeds the qualitative PNGs; no image gradient reaches the encoder
or the RSSM.

Mapping onto the core (sd.agent): the spec has `rgb_target: none` (no core decoder); the
core's `dyn`/`rep` KL terms get scale 0 in `build`; `repo_kl` (the multiplier-weighted,
balanced KL) and `repo_probe` (the stop-gradient decoder) are the world model's extra
terms; the multiplier is a parameter of `RePoAgent` with its own optimiser in
`extra_optimizers`, stepped by a post-model hook. Shapes: (B, T) batch x time,
(S, C) categorical latents x classes, F = deter + S*C.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import torch
from torch import nn

from sd.agent.agent import Agent
from sd.agent.baseline import baseline_spec
from sd.agent.maths import categorical_kl
from sd.agent.world_model import autocast
from sd.errors import UserError, unknown
from sd.objective import image_to_float

NAME = "repo"
DESCRIPTION = ("RePo (Zhu et al., NeurIPS 2023) on the DreamerV3 core: reward prediction "
               "with the posterior-prior KL held below a target by a dual-ascent Lagrange "
               "multiplier; no reconstruction (probe decoder on stop-gradient features)")

# The four RePo hyperparameters that could differ between benchmarks, per preset. Both
# presets hold the official code's values (zchuning/repo c6c813f,
# experiments/train_repo.py:53-56): its README trains DMC and ManiSkill2 with that same
# script and no overrides (README.md, "Distracted DMC experiments" and "Maniskill
# experiments"), so its ManiSkill2 values equal its DMC ones. The SD paper (appendix
# "Details on Baselines") ran RePo on Meta-World with the ManiSkill2 values; this table is
# the one place to change should a source give other ManiSkill2 values (README.md).
PRESETS: dict[str, dict] = {
    "dmc": {"target_kl": 3.0, "init_beta": 1e-5, "beta_lr": 1e-4, "prior_train_steps": 5},
    "maniskill": {"target_kl": 3.0, "init_beta": 1e-5, "beta_lr": 1e-4, "prior_train_steps": 5},
}
# preset `auto`: the task's suite (the part of the task name before "/") picks it
SUITE_PRESETS = {"dmc": "dmc", "metaworld": "maniskill"}
PRESET_CHOICES = ("auto", *PRESETS)
_PRESET_FIELDS = tuple(PRESETS["dmc"])

# loss-term names of the world model's extra terms (each needs a scale in loss_scales)
KL_TERM, PROBE_TERM = "repo_kl", "repo_probe"


@dataclass
class Hyper:
    """RePo's hyperparameters (`--set baseline.KEY=VALUE` or `baseline:` in run.yaml).
    The four `None` fields come from the preset unless given; `build` records the values
    used (and the preset they came from) in cfg.baseline, hence in config.yaml."""
    preset: str = "auto"      # auto | dmc | maniskill; auto: dmc/* -> dmc, metaworld/* ->
                              # maniskill (the SD paper's choice for Meta-World)
    target_kl: float | None = None   # epsilon, the KL bound in nats (train_repo.py:53)
    init_beta: float | None = None   # initial Lagrange multiplier (train_repo.py:55)
    beta_lr: float | None = None     # Adam learning rate of log(beta) (train_repo.py:54)
    prior_train_steps: int | None = None  # n: KL balance alpha = n/(1+n) on the prior
                              # side (train_repo.py:56; repo.py:80)
    beta_eps: float = 1e-8    # Adam epsilon of the dual optimiser (repo.py:23: torch's
                              # Adam default)
    decoder: bool = True      # probe decoder on stop-gradient features, for the
                              # qualitative PNGs only (repo.py:45-53)


def resolve(hyper: Hyper, task: str) -> Hyper:
    """Concrete hyperparameters for `task`: the preset (auto: by the task's suite) fills
    every field left unset; values given explicitly win. One-line UserError on bad input."""
    if hyper.preset not in PRESET_CHOICES:
        raise unknown("repo preset", hyper.preset, PRESET_CHOICES)
    preset = hyper.preset
    if preset == "auto":
        suite = task.partition("/")[0]
        if suite not in SUITE_PRESETS:
            raise UserError(f"repo: no preset for suite {suite!r} of task {task!r} "
                            f"(auto knows {', '.join(SUITE_PRESETS)}); set baseline.preset")
        preset = SUITE_PRESETS[suite]
    values = {"preset": preset}
    for key in _PRESET_FIELDS:
        given = getattr(hyper, key)
        value = PRESETS[preset][key] if given is None else given
        kind = type(PRESETS[preset][key])
        try:            # --set values arrive as YAML scalars ("1e-5" is a string in YAML 1.1)
            if kind is int and isinstance(value, float) and not value.is_integer():
                raise ValueError
            value = kind(float(value)) if kind is int else kind(value)
        except (TypeError, ValueError):
            raise UserError(f"repo hyperparameter {key}={given!r} is not a valid {kind.__name__}") from None
        values[key] = value
    out = dataclasses.replace(hyper, **values)
    if out.target_kl < 0:
        raise UserError(f"repo hyperparameter target_kl={out.target_kl!r} must be >= 0")
    for key in ("init_beta", "beta_lr", "beta_eps"):
        if not getattr(out, key) > 0:
            raise UserError(f"repo hyperparameter {key}={getattr(out, key)!r} must be > 0")
    if out.prior_train_steps < 0:
        raise UserError(f"repo hyperparameter prior_train_steps={out.prior_train_steps!r} must be >= 0")
    return out


# ----------------------------------------------------------------------------------------
# The maths
# ----------------------------------------------------------------------------------------

def kl_balance(prior_train_steps: int) -> float:
    """alpha, the weight of the prior-side KL: n / (1 + n) (repo.py:80)."""
    return prior_train_steps / (1.0 + prior_train_steps)


def balanced_kl(post: torch.Tensor, prior: torch.Tensor, alpha: float) -> torch.Tensor:
    """alpha * KL(sg(post) || prior) + (1 - alpha) * KL(post || sg(prior)), summed over
    the latents: post, prior normalised logits (B, T, S, C) -> (B, T). Its value is the
    plain KL(post || prior); alpha only splits the gradient between prior and posterior."""
    to_prior = categorical_kl(post.detach(), prior)       # trains the prior
    to_post = categorical_kl(post, prior.detach())        # trains the posterior (encoder)
    return alpha * to_prior + (1.0 - alpha) * to_post


def dual_step(log_beta: nn.Parameter, optimizer: torch.optim.Optimizer, kl_mean: float,
              target_kl: float) -> dict:
    """One dual-ascent step on the multiplier: minimise -log(beta) * (KL - epsilon) with
    the KL held fixed (repo.py:93-96), so log(beta) rises when KL > epsilon and falls when
    KL < epsilon; beta = exp(log beta) stays > 0. Returns the metrics of the step."""
    violation = float(kl_mean) - float(target_kl)
    loss = -log_beta * violation
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    return {"repo/beta": log_beta.detach().exp(), "repo/beta_loss": loss.detach()}


# ----------------------------------------------------------------------------------------
# The agent
# ----------------------------------------------------------------------------------------

class RePoAgent(Agent):
    """The core agent with RePo's representation objective (see the module docstring).
    The policy, critic, reward and continue heads, RSSM and encoder are the core's."""

    def __init__(self, cfg, spec, action_dim, device="cpu", seed=0, *, hyper: Hyper):
        super().__init__(cfg, spec, action_dim, device, seed)
        if any(getattr(hyper, k) is None for k in _PRESET_FIELDS):
            raise ValueError("RePoAgent needs resolved hyperparameters (repo.resolve)")
        self.hyper = hyper
        self.alpha = kl_balance(hyper.prior_train_steps)
        # The multiplier, in log space as the official code keeps it (repo.py:17-22): an
        # attribute of the agent, not of the world model, so the model optimiser never
        # touches it; it is in state_dict (hence the checkpoint), its optimiser in
        # extra_optimizers (checkpointed by name).
        self.log_beta = nn.Parameter(torch.tensor(math.log(hyper.init_beta), device=self.device))
        self.extra_optimizers["repo_beta"] = torch.optim.Adam([self.log_beta], lr=hyper.beta_lr,
                                                              eps=hyper.beta_eps)
        self.wm.extra_terms.append(self.constraint_term)
        self.probe = None
        if hyper.decoder:
            self.probe = self.wm.make_decoder(3)          # feat (B,T,F) -> (B,T,3,H,W)
            self.add_model_params(self.probe)
            self.wm.extra_terms.append(self.probe_term)
        self.add_post_model_hook(self.dual_hook)

    @property
    def beta(self) -> torch.Tensor:
        return self.log_beta.detach().exp()

    def constraint_term(self, ctx):
        """beta * (balanced KL - epsilon), (B, T), beta detached: the Lagrangian's model
        side. The -epsilon shifts the logged value only, not the gradient."""
        kl = balanced_kl(ctx["post"], ctx["prior"], self.alpha)         # (B, T)
        term = self.beta * (kl - self.hyper.target_kl)
        with torch.no_grad():
            kl_mean = kl.mean()
        return {KL_TERM: term}, {"repo/kl": kl_mean, "repo/kl_violation": kl_mean - self.hyper.target_kl}

    def probe_term(self, ctx):
        """The probe decoder's squared error summed over pixels (the core's image-term
        form), (B, T), on feat.detach(): it trains the decoder only. Its prediction goes
        to ctx["rgb"] for the qualitative PNG."""
        with autocast(self.cfg, self.device):
            rgb = self.probe(ctx["feat"].detach())                      # (B, T, 3, H, W)
        rgb = rgb.float()
        target = image_to_float(ctx["batch"]["image"])                 # (B, T, 3, H, W)
        ctx["rgb"] = rgb.detach()
        return {PROBE_TERM: (rgb - target).square().sum((-3, -2, -1))}, {}

    def dual_hook(self, ctx) -> dict:
        """After the model step: the multiplier's step on this batch's KL (the same forward
        pass as the model loss, as in repo.py:82-96)."""
        with torch.no_grad():
            kl_mean = categorical_kl(ctx["post"].detach(), ctx["prior"].detach()).mean().item()
        return dual_step(self.log_beta, self.extra_optimizers["repo_beta"], kl_mean, self.hyper.target_kl)


# ----------------------------------------------------------------------------------------
# What train.py hands to sd.agent.baseline.main
# ----------------------------------------------------------------------------------------

def build(cfg, hyper: Hyper):
    """(MethodSpec, agent_factory) for a run, after fixing what RePo changes in the config:
    the hyperparameters resolved for the task's suite (recorded in cfg.baseline), the
    core's KL terms scaled to 0 and RePo's terms scaled 1 (the multiplier is the KL's
    weight). Deterministic in (cfg, hyper), so a resume resolves the same config."""
    hyper = resolve(hyper, cfg.task)
    cfg.baseline = dataclasses.asdict(hyper)
    scales = cfg.agent.loss_scales
    scales["dyn"] = 0.0           # RePo replaces DreamerV3's KL terms and their free bits
    scales["rep"] = 0.0
    scales[KL_TERM] = 1.0
    if hyper.decoder:
        scales[PROBE_TERM] = 1.0  # trains the probe decoder only (stop-gradient input)
    else:
        scales.pop(PROBE_TERM, None)
    spec = baseline_spec(cfg.method, NAME, DESCRIPTION, rgb_target="none")

    def agent_factory(agent_cfg, spec, action_dim, device, seed):
        return RePoAgent(agent_cfg, spec, action_dim, device, seed, hyper=hyper)

    return spec, agent_factory
