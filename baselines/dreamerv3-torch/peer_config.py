"""The configuration side of the dreamerv3-torch driver (driver.py): this suite's resolved run
config (a study profile's `run:` block, flags, `--set`) mapped onto NM512/dreamerv3-torch's
config keys, and the peer's full config built from its own configs.yaml. What each key
means to the peer (frames against policy steps, the prefill, the train ratio) is in the
driver's docstring; this file only translates. Loaded by path by the driver and bench.py
(`sd.runtime.load_sibling`, as module dreamerv3_torch_peer_config).
"""
from __future__ import annotations

import json
import math
import re
from pathlib import Path

from sd.errors import UserError as UsageError   # a bad flag or input: one line, exit 2

ROOT = Path(__file__).resolve().parents[2]     # the repository (its configs/study/)
PEER_BASE = ("defaults", "dmc_vision")     # configs.yaml sections the peer's DMC runs use

# Our agent/run keys -> peer keys, always passed (sizes, batch, budget).
ALWAYS = {
    "agent.deter": ["dyn_deter"],
    "agent.units": ["dyn_hidden", "units"],
    "agent.stoch": ["dyn_stoch"],
    "agent.classes": ["dyn_discrete"],
    "agent.layers": ["actor.layers", "critic.layers", "reward_head.layers", "cont_head.layers"],
    "agent.cnn_depth": ["encoder.cnn_depth", "decoder.cnn_depth"],
    "agent.image_size": ["size"],
    "agent.batch_size": ["batch_size"],
    "agent.batch_length": ["batch_length"],
    "train_ratio": ["train_ratio"],
    "prefill": ["prefill"],
    "steps": ["steps"],
    "eval_every": ["eval_every"],
    "eval_episodes": ["eval_episode_num"],
    "action_repeat": ["action_repeat"],
    "episode_limit": ["time_limit"],
    "log_every": ["log_every"],
    "replay_capacity": ["dataset_size"],
    "seed": ["seed"],
    "device": ["device"],
}
# Recipe keys with a peer counterpart: passed only when set away from our default, so the
# peer otherwise runs its own v1 values (equal to ours up to rounding, e.g. discount).
IF_CHANGED = {
    "agent.minres": ["encoder.minres", "decoder.minres"],
    "agent.unimix": ["unimix_ratio"],
    "agent.free_nats": ["kl_free"],
    "agent.loss_scales.dyn": ["dyn_scale"],
    "agent.loss_scales.rep": ["rep_scale"],
    "agent.loss_scales.reward": ["reward_head.loss_scale"],
    "agent.loss_scales.cont": ["cont_head.loss_scale"],
    "agent.model_lr": ["model_lr"],
    "agent.model_eps": ["opt_eps"],
    "agent.model_clip": ["grad_clip"],
    "agent.actor_lr": ["actor.lr"],
    "agent.actor_eps": ["actor.eps"],
    "agent.actor_clip": ["actor.grad_clip"],
    "agent.critic_lr": ["critic.lr"],
    "agent.critic_eps": ["critic.eps"],
    "agent.critic_clip": ["critic.grad_clip"],
    "agent.imag_horizon": ["imag_horizon"],
    "agent.horizon": ["discount"],
    "agent.return_lambda": ["discount_lambda"],
    "agent.actor_entropy": ["actor.entropy"],
    "agent.actor_minstd": ["actor.min_std"],
    "agent.actor_maxstd": ["actor.max_std"],
    "agent.slow_critic_fraction": ["critic.slow_target_fraction"],
    "agent.slow_critic_every": ["critic.slow_target_update"],
}
# Fixed for every peer run: one env, no subprocess envs, eager fp32, no videos.
FIXED = {"envs": 1, "parallel": False, "compile": False, "precision": 32,
         "video_pred_log": False, "deterministic_run": False}
# Our keys that do not apply to a peer run (its own env, loop and logs).
NOT_APPLICABLE = {"task", "method", "out", "threads", "progress", "render_quality",
                  "mask_model", "replay_chunk", "ckpt_every", "keep_checkpoint", "size"}


# ----------------------------------------------------------------------------- mapping

def peer_task(task: str) -> str:
    """`dmc/cheetah-run` -> `dmc_cheetah_run` (dreamer.py:147 splits suite_task at the first
    `_`, envs/dmc.py:9 domain_task at the next; ball_in_cup is spelled `cup`, dmc.py:10)."""
    suite, sep, name = task.partition("/")
    if suite != "dmc" or not sep or "-" not in name:
        raise UsageError(f"--task {task!r}: only DeepMind Control tasks (dmc/DOMAIN-TASK) run on the peer")
    domain, _, rest = name.partition("-")
    domain = "cup" if domain in ("ball_in_cup", "ball-in-cup", "cup") else domain
    return f"dmc_{domain}_{rest.replace('-', '_')}"


def flat(tree: dict, prefix: str = "") -> dict:
    """{'a': {'b': 1}} -> {'a.b': 1}."""
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def _set_dotted(tree: dict, key: str, value) -> None:
    *parents, last = key.split(".")
    for part in parents:
        tree = tree.setdefault(part, {})
    tree[last] = value


def _peer_value(ours_key: str, peer_key: str, value, cfg_flat: dict):
    if ours_key == "agent.image_size":
        return [int(value), int(value)]
    if ours_key == "prefill":            # frames -> policy steps (not divided by the peer)
        return math.ceil(value / cfg_flat["action_repeat"])
    if ours_key == "episode_limit":      # decisions (0 = DMC's own 1000 frames) -> frames
        return int(value) * cfg_flat["action_repeat"] if value else 1000
    if ours_key == "agent.horizon":
        return 1.0 - 1.0 / float(value)
    if ours_key == "device":
        return "cuda:0" if value == "cuda" else value
    return value


def peer_overrides(cfg, default_cfg, task: str) -> tuple[dict, list[str], list[str]]:
    """Our resolved RunConfig -> (peer config overrides as a nested dict, mapping lines,
    notes). `default_cfg` is our config at the same size preset with nothing set (what
    "changed" is measured against)."""
    from sd.agent.config import to_dict

    ours, base = flat(to_dict(cfg)), flat(to_dict(default_cfg))
    overrides: dict = {"task": peer_task(task)}
    mapping = [f"task={task} -> task={overrides['task']}"]
    notes: list[str] = []
    for table, always in ((ALWAYS, True), (IF_CHANGED, False)):
        for key, peer_keys in table.items():
            value = ours[key]
            if not always and value == base[key]:
                continue
            for peer_key in peer_keys:
                _set_dotted(overrides, peer_key, _peer_value(key, peer_key, value, ours))
            mapped = ", ".join(f"{k}={_peer_value(key, k, value, ours)}" for k in peer_keys)
            mapping.append(f"{key}={value} -> {mapped}")
    for key, value in FIXED.items():
        overrides[key] = value
    mapping.append("fixed: " + ", ".join(f"{k}={v}" for k, v in FIXED.items()))
    mapped = set(ALWAYS) | set(IF_CHANGED) | NOT_APPLICABLE
    for key in sorted(ours):
        if key not in mapped and ours[key] != base.get(key):
            notes.append(f"{key}={ours[key]!r} has no peer counterpart: not applied "
                         f"(the peer uses its own value)")
    if cfg.render_quality != "default":
        notes.append(f"render_quality={cfg.render_quality}: the peer renders with its own DMC wrapper")
    notes += [
        "eval: the peer evaluates with the actor's mode (ours: eval_policy="
        f"{cfg.eval_policy}), at frames prefill + k*eval_every, on clean DMC (no video backgrounds)",
        "updates: the peer adds `pretrain` updates (default 100) at its first training step",
    ]
    return overrides, mapping, notes


def yaml12_loader():
    """configs.yaml is YAML 1.2 (the peer reads it with ruamel): `3e-5` is a float."""
    import yaml

    class Loader(yaml.SafeLoader):
        pass

    Loader.add_implicit_resolver("tag:yaml.org,2002:float", re.compile(
        r"^[-+]?(?:[0-9][0-9_]*\.[0-9_]*(?:[eE][-+]?[0-9]+)?|[0-9][0-9_]*[eE][-+]?[0-9]+"
        r"|\.[0-9_]+(?:[eE][-+]?[0-9]+)?|\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"), list("-+0123456789."))
    return Loader


def merge(base: dict, update: dict) -> dict:
    """Recursive update, as dreamer.py's __main__ merges config sections (dreamer.py:350-355)."""
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            merge(base[key], value)
        else:
            base[key] = value
    return base


def peer_config(repo: Path, overrides: dict, logdir: Path) -> dict:
    """The peer's full config: configs.yaml defaults <- dmc_vision <- overrides."""
    import yaml

    sections = yaml.load((repo / "configs.yaml").read_text(), Loader=yaml12_loader())
    config: dict = {}
    for name in PEER_BASE:
        merge(config, json.loads(json.dumps(sections[name])))
    unknown = [k for k in flat(overrides) if k.split(".")[0] not in config]
    if unknown:
        raise UsageError(f"peer key(s) {', '.join(unknown)} not in {repo / 'configs.yaml'} defaults")
    merge(config, json.loads(json.dumps(overrides)))
    config["logdir"] = str(logdir)
    return config


# --------------------------------------------------------------------------- our config

def load_profile(name: str, task: str) -> dict:
    """A study profile's `run:` settings (its experiment's `run:` for `task` on top)."""
    import yaml

    path = Path(name)
    if not path.suffix:
        path = ROOT / "configs" / "study" / f"{name}.yaml"
    if not path.is_file():
        raise UsageError(f"--profile {name}: {path} not found (give the budget as flags instead)")
    study = yaml.safe_load(path.read_text()) or {}
    settings = dict(study.get("run") or {})
    for exp in (study.get("experiments") or {}).values():
        if task in (exp.get("tasks") or []):
            settings.update(exp.get("run") or {})
            break
    return settings


def resolve_ours(args) -> tuple:
    """-> (our resolved RunConfig, the same size with nothing set, settings source)."""
    from sd.agent.config import make_config

    settings = load_profile(args.profile, args.task) if args.profile else {}
    sets = [f"{k}={v}" for k, v in (settings.pop("set", None) or {}).items()]
    profile_size = settings.pop("size", None)
    size = args.size or profile_size or "s"
    flags = {"steps": args.steps, "prefill": args.prefill, "train_ratio": args.train_ratio,
             "eval_every": args.eval_every, "eval_episodes": args.eval_episodes,
             "action_repeat": args.action_repeat, "device": args.device}
    settings.update({k: v for k, v in flags.items() if v is not None})
    if args.batch:
        m = re.fullmatch(r"(\d+)x(\d+)", args.batch)
        if not m:
            raise UsageError(f"--batch {args.batch!r}: expected BxT, e.g. 16x64")
        sets += [f"agent.batch_size={m[1]}", f"agent.batch_length={m[2]}"]
    sets += list(args.set or [])
    settings.update(task=args.task, seed=args.seed, threads=args.threads)
    cfg = make_config(size=size, sets=sets, **settings)
    return cfg, make_config(size=size), {"profile": args.profile, "size": size, "sets": sets,
                                         "run_fields": settings}


def parse_peer_sets(items) -> dict:
    import yaml

    out: dict = {}
    for item in items or []:
        key, sep, raw = item.partition("=")
        if not sep:
            raise UsageError(f"--peer-set expects key=value, got {item!r}")
        _set_dotted(out, key.strip(), yaml.safe_load(raw))
    return out
