"""Agent and run configuration: dataclasses with every field documented where declared,
size presets, `--set key=value` overrides and YAML round trips.

Defaults are DreamerV3's paper-v1 recipe (danijar/dreamerv3 `configs.yaml`, `dmc_vision`
= size S), which the SD paper used unchanged.
"""
from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field, fields
from pathlib import Path

import yaml

from sd.errors import UserError, unknown


def default_loss_scales() -> dict:
    # World-model loss terms: prediction terms (image, mask, reward, cont) and the two
    # KL terms. Extra terms (baselines' representation losses) add their own key here.
    return {"image": 1.0, "mask": 1.0, "reward": 1.0, "cont": 1.0, "dyn": 0.5, "rep": 0.1}


@dataclass
class AgentConfig:
    # --- sizes (set together by the presets in SIZES) -------------------------------------
    deter: int = 512            # GRU (deterministic) state size h
    stoch: int = 32             # number of categorical latents in z
    classes: int = 32           # classes per categorical latent
    units: int = 512            # hidden units of the RSSM layers and of every MLP
    layers: int = 2             # hidden layers of reward/cont heads, actor and critic
    cnn_depth: int = 32         # channels of the first conv; doubles every stage
    # --- world model ----------------------------------------------------------------------
    image_size: int = 64        # square image side; the CNN halves it down to minres
    minres: int = 4             # spatial side where the encoder stops / decoder starts
    unimix: float = 0.01        # uniform mixture of the categorical latents
    action_clip: float = 1.0    # RSSM scales actions down to this magnitude
    bins: int = 255             # two-hot bins of reward head and critic (symlog space)
    bin_low: float = -20.0      # lowest bin (symlog space)
    bin_high: float = 20.0      # highest bin (symlog space)
    free_nats: float = 1.0      # each KL term is clipped below at this value (free bits)
    loss_scales: dict = field(default_factory=default_loss_scales)
    norm_eps: float = 1e-3      # LayerNorm epsilon (DreamerV3 uses 1e-3)
    # --- optimisers (Adam; gradients clipped by global norm) ------------------------------
    model_lr: float = 1e-4
    model_eps: float = 1e-8
    model_clip: float = 1000.0
    actor_lr: float = 3e-5
    actor_eps: float = 1e-5
    actor_clip: float = 100.0
    critic_lr: float = 3e-5
    critic_eps: float = 1e-5
    critic_clip: float = 100.0
    # --- actor-critic in imagination ------------------------------------------------------
    imag_horizon: int = 15      # imagined steps per start state
    horizon: float = 333.0      # discount = 1 - 1/horizon = 0.997
    return_lambda: float = 0.95
    actor_entropy: float = 3e-4  # entropy bonus scale
    actor_minstd: float = 0.1   # bounded normal policy: std in [minstd, maxstd]
    actor_maxstd: float = 1.0
    actor_scale: float = 1.0    # loss scale of the actor
    critic_scale: float = 1.0   # loss scale of the critic
    slowreg: float = 1.0        # scale of the critic's regulariser towards the slow critic
    slow_critic_fraction: float = 0.02  # EMA mixing fraction of the slow critic
    slow_critic_every: int = 1  # slow critic update period (updates)
    retnorm_decay: float = 0.99  # EMA decay of the return percentiles
    retnorm_max: float = 1.0    # returns are divided by max(1/retnorm_max, P95 - P5)
    retnorm_low: float = 5.0    # lower percentile
    retnorm_high: float = 95.0  # upper percentile
    # --- replay batches -------------------------------------------------------------------
    batch_size: int = 16
    batch_length: int = 64
    # --- compute --------------------------------------------------------------------------
    precision: str = "fp32"     # fp32 | bf16 (autocast for the networks; losses stay fp32);
                                # on this CPU (AMX) bf16 is ~1.9x faster with matching losses
    compile: bool = False       # torch.compile the conv encoder/decoder (measured 12% slower
                                # on CPU, plus ~75 s compile; may pay on CUDA)

    @property
    def discount(self) -> float:
        return 1.0 - 1.0 / self.horizon

    @property
    def feat_dim(self) -> int:
        return self.deter + self.stoch * self.classes


# Size presets (DreamerV3 v1 table: XS 256/24/256/1, S 512/32/512/2, M 1024/48/640/3).
# `tiny` is for tests only: it learns, but is far too small for control. `cpu` is the CPU
# studies' preset (profile learn-check): XS's recurrent width with 16x16 latents and the
# thinnest CNN, so that a 2-core machine affords thousands of updates (BENCHMARKS.md).
SIZES: dict[str, dict] = {
    "tiny": dict(deter=64, stoch=8, classes=8, units=64, layers=1, cnn_depth=8),
    "cpu": dict(deter=256, stoch=16, classes=16, units=256, layers=1, cnn_depth=8),
    "xs": dict(deter=256, stoch=32, classes=32, units=256, layers=1, cnn_depth=24),
    "s": dict(deter=512, stoch=32, classes=32, units=512, layers=2, cnn_depth=32),
    "m": dict(deter=1024, stoch=32, classes=32, units=640, layers=3, cnn_depth=48),
}


@dataclass
class RunConfig:
    task: str = "dmc/cartpole-swingup"  # one of sd.envs.TASKS
    method: str = "dreamer"   # any name sd.methods.load_method accepts
    seed: int = 0
    steps: int = 1_000_000    # env steps (frames; one decision = action_repeat frames)
    out: str = "runs/default"  # run folder
    size: str = "s"           # model size preset (SIZES)
    device: str = "cpu"       # cpu | cuda
    threads: int = 0          # torch CPU threads; 0 = all cores this process may use
    train_ratio: float = 512.0  # replayed steps per agent step (decision), as in DreamerV3
    prefill: int = 2500       # env steps of uniform random actions before training starts
    replay_capacity: int = 1_000_000  # transitions kept (FIFO)
    replay_chunk: int = 1024  # transitions per replay file on disk
    eval_every: int = 10_000  # env steps between evaluations (at episode ends; also at 0)
    eval_episodes: int = 10
    eval_envs: int = 0        # test envs stepped in lockstep (one batched policy call per
                              # step); 0 = min(5, eval_episodes). Results do not depend on it
    eval_policy: str = "sample"  # sample (DreamerV3 v1) | mode
    log_every: int = 1_000    # env steps between metrics rows
    ckpt_every: int = 10_000  # env steps between checkpoints (written at episode ends)
    keep_checkpoint: bool = False  # keep ckpt/latest.pt and the replay (~12 KB per env step)
                              # after `done`, so the run can be extended: asked later for more
                              # steps, it goes on from its last checkpoint
    action_repeat: int = 2
    render_quality: str = "default"  # default | fast (see sd.envs)
    videos: str | None = None  # background videos of the distracted envs: None = the offline
                              # builtin clips; or a folder of video files, with train/ and
                              # test/ subfolders as the splits (the paper's Kinetics-400
                              # "driving car", scripts/fetch_kinetics.md) or split by file name
    episode_limit: int = 0    # 0 = the env's own episode length; >0 truncates earlier (tests)
    mask_model: str | None = None  # folder of a fitted mask model (used by obs_hook factories)
    mask_model_digest: str | None = None  # set by `sd train` from mask_model's model.json
                              # (sd.masks.base.model_digest), not by hand: a refitted model
                              # makes the run another config, so it is neither resumed nor
                              # reused with masks from the old fit
    progress: bool = True     # tqdm progress bar on stderr
    agent: AgentConfig = field(default_factory=AgentConfig)
    baseline: dict = field(default_factory=dict)  # hyperparameters of a baseline built on
                              # this agent (baselines/<name>/), `--set baseline.KEY=VALUE`;
                              # the baseline checks the names and fills in its defaults


# Fields an older run may lack whatever their new value: they record what the run used
# (the suite did not record it then), so their absence is not a difference.
RECORDED_LATER = {"mask_model_digest"}
# Run fields that may change between a checkpoint and its resume (they change no result).
RESUMABLE_CHANGES = {"steps", "device", "threads", "progress", "out", "ckpt_every", "eval_envs",
                     "keep_checkpoint"}
CHOICES = {"device": ("cpu", "cuda"), "eval_policy": ("sample", "mode"),
           "render_quality": ("default", "fast"), "agent.precision": ("fp32", "bf16")}


def load_config_file(path: str) -> dict:
    """A YAML mapping of config values (nested or dotted keys); one-line errors."""
    try:
        values = yaml.safe_load(Path(path).read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise UserError(f"cannot read config file {path}: {exc}".splitlines()[0]) from None
    if not isinstance(values, dict):
        raise UserError(f"config file {path} must hold a mapping of keys")
    return values


def config_from_values(values: dict, size: str) -> RunConfig:
    """Defaults <- the size preset <- `values` (nested or dotted keys; a `size` key among
    them is ignored): a run's config from a file, or from a checkpoint's `config`."""
    if size not in SIZES:
        raise unknown("size", size, SIZES)
    cfg = RunConfig(size=size)
    for key, value in SIZES[size].items():
        setattr(cfg.agent, key, value)
    for key, value in flatten(values).items():
        if key != "size":
            set_value(cfg, key, value)
    return cfg


def make_config(size: str | None = None, sets: list[str] | tuple = (), config_file: str | None = None,
                **run_fields) -> RunConfig:
    """Resolve a run config: defaults <- size preset <- config file <- run_fields <- --set."""
    file_values = load_config_file(config_file) if config_file else {}
    size = size or file_values.get("size") or "s"      # --size beats the file beats S
    cfg = config_from_values(file_values, size)
    for key, value in run_fields.items():
        if value is not None:
            set_value(cfg, key, value)
    for item in sets:
        key, sep, raw = item.partition("=")
        if not sep:
            raise UserError(f"--set expects key=value, got {item!r}")
        set_value(cfg, key.strip(), yaml.safe_load(raw))
    validate(cfg)
    return cfg


def validate(cfg: RunConfig) -> None:
    flat = flatten(to_dict(cfg))
    for key, choices in CHOICES.items():
        if flat[key] not in choices:
            raise UserError(f"{key}={flat[key]!r}; valid: {', '.join(choices)}")
    for key in ("steps", "eval_episodes", "log_every", "ckpt_every", "eval_every", "action_repeat",
                "train_ratio"):
        if flat[key] <= 0:
            raise UserError(f"{key} must be positive, got {flat[key]!r}")
    for key in ("prefill", "threads"):            # 0: no prefill; all cores
        if flat[key] < 0:
            raise UserError(f"{key} must be >= 0, got {flat[key]!r}")
    if cfg.videos is not None:
        from sd.envs.video_sources import require_folder
        require_folder(cfg.videos)
    if cfg.agent.image_size % cfg.agent.minres:
        raise UserError(f"agent.image_size={cfg.agent.image_size} must be a multiple of minres")


def settable_keys(cfg: RunConfig) -> list[str]:
    return sorted(flatten(to_dict(cfg)))


def set_value(cfg: RunConfig, key: str, value) -> None:
    """Set a dotted key (`train_ratio`, `agent.units`, `agent.loss_scales.image`)."""
    parts = key.split(".")
    target = cfg
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        if isinstance(target, dict):
            if parts[0] == "baseline":             # free-form: the baseline validates it
                _set_nested(target, parts[i:], value)
                return
            if last:
                if part not in target and parts[-2] != "loss_scales":
                    raise unknown("config key", key, settable_keys(cfg))
                target[part] = float(value)
                return
            raise unknown("config key", key, settable_keys(cfg))
        names = {f.name: f for f in fields(target)}
        if part not in names:
            raise unknown("config key", key, settable_keys(cfg))
        if last:
            setattr(target, part, _coerce(key, names[part], getattr(target, part), value))
            return
        target = getattr(target, part)


def _set_nested(tree: dict, parts: list[str], value) -> None:
    for part in parts[:-1]:
        tree = tree.setdefault(part, {})
    tree[parts[-1]] = value


def _coerce(key, fld, current, value):
    if fld.name == "baseline":
        if not isinstance(value, dict):
            raise UserError(f"{key} expects a mapping, got {value!r}")
        return {**current, **value}
    if isinstance(current, dict):
        if not isinstance(value, dict):
            raise UserError(f"{key} expects a mapping, got {value!r}")
        return {**current, **{k: float(v) for k, v in value.items()}}
    kind = type(current) if current is not None else None
    if kind is str or fld.name in ("mask_model", "mask_model_digest"):
        return None if value is None else str(value)
    try:
        return coerce_scalar(kind, value)
    except (TypeError, ValueError):
        raise UserError(f"{key}={value!r} is not a valid {kind.__name__}") from None


def coerce_scalar(kind, value):
    """`value` (from YAML or a --set string) as a bool, int or float field takes it, the one
    rule for every config field and baseline hyperparameter: bools from true/false/1/0
    (any case), ints from integral numbers or strings ("3", "3.0"), floats from numbers or
    strings; a ValueError otherwise. Other kinds pass the value through."""
    if kind is bool:
        if isinstance(value, str):
            if value.lower() not in ("true", "false", "1", "0"):
                raise ValueError(value)
            return value.lower() in ("true", "1")
        if isinstance(value, (int, float)) and value not in (0, 1):
            raise ValueError(value)
        return bool(value)
    if kind is int:
        number = float(value) if isinstance(value, str) else value
        if isinstance(number, bool) or not float(number).is_integer():
            raise ValueError(value)
        return int(number)
    if kind is float:
        return float(value)
    return value


def to_dict(cfg) -> dict:
    return dataclasses.asdict(cfg)


def flatten(tree: dict, prefix: str = "") -> dict:
    flat = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and key != "loss_scales":
            flat.update(flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


def config_differences(old: dict, new: dict, ignore=RESUMABLE_CHANGES) -> list[str]:
    """Dotted keys whose values differ between two resolved configs (as dicts). A key the
    old config lacks is no difference while the new one holds the field's default: a field
    added to the suite after the run was started (its default keeps the old behaviour, the
    suite's rule for new fields), so updating the suite does not make the run unresumable.
    A field at another value, one the old config has and the new one lacks, or a new key
    that is not a RunConfig/AgentConfig field (a baseline's own hyperparameter) differs,
    except a RECORDED_LATER key, which an older config may lack whatever its new value."""
    a, b = flatten(old), flatten(new)
    defaults = flatten(to_dict(RunConfig()))
    keys = sorted(set(a) | set(b))
    return [k for k in keys if k not in ignore and a.get(k, "<missing>") != b.get(k, "<missing>")
            and not (k not in a and (k in RECORDED_LATER or k in defaults and b[k] == defaults[k]))]


def default_threads() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1
