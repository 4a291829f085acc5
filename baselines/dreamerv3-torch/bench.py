"""Seconds per update of our DreamerV3 next to NM512/dreamerv3-torch, the fastest public
PyTorch port measured on this kind of machine (docs/anchors.md), in one process.

Both agents are DreamerV3 size S (deter 512, 32x32 latents, CNN depth 32, kernel 4, units
512), batch 16 x 64, 64x64 images, 6 continuous actions, fp32, eager, on one fixed random
batch. Their update is `Dreamer._train(data)` from the checkout's own dreamer.py (world
model step, then actor + critic on imagined rollouts, slow critic included), built from its
configs.yaml `defaults` + `dmc_vision` with device cpu, compile off, precision 32. The two
updates alternate, so every pair sees the same machine state (this VM's speed drifts by
~20% over minutes), and both share the allocator and OpenMP settings `import sd` applies.

    git clone https://github.com/NM512/dreamerv3-torch DIR   # measured at commit 7433d1e
    python baselines/dreamerv3-torch/bench.py --repo DIR [--pairs 6] [--threads 2] [--json out.json]

dreamer.py imports modules its update never calls (ruamel.yaml, exploration, envs,
parallel); they are replaced by empty modules so no extra packages are needed.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
import types
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]     # the repository: sd importable (run as a script)
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from sd.runtime import load_sibling  # noqa: E402

# the driver's config reading (this folder's peer_config.py), under the driver's module name
config_map = load_sibling(__file__, "peer_config", "dreamerv3_torch_peer_config")

B, T, A, SIDE = 16, 64, 6, 64


def _stub_unused_imports() -> None:
    for name in ("ruamel", "ruamel.yaml", "exploration", "envs", "envs.wrappers", "parallel"):
        sys.modules.setdefault(name, types.ModuleType(name))
    sys.modules["envs"].__path__ = []
    sys.modules["parallel"].Parallel = sys.modules["parallel"].Damy = None


class _Space:
    def __init__(self, shape=(), spaces=None):
        self.shape, self.spaces = tuple(shape), spaces


def build_theirs(repo: Path):
    import yaml

    sys.path.insert(0, str(repo))
    _stub_unused_imports()
    import dreamer
    import tools

    configs = yaml.load((repo / "configs.yaml").read_text(), Loader=config_map.yaml12_loader())
    merged: dict = {}
    for name in ("defaults", "dmc_vision"):
        config_map.merge(merged, configs[name])
    config = argparse.Namespace(**{k: tools.args_type(v)(v) for k, v in merged.items()})
    config.device, config.compile, config.precision = "cpu", False, 32
    config.batch_size, config.batch_length, config.size, config.num_actions = B, T, (SIDE, SIDE), A
    for key in ("steps", "eval_every", "log_every", "time_limit"):   # as dreamer.main() does
        setattr(config, key, getattr(config, key) // config.action_repeat)
    tools.set_seed_everywhere(0)
    obs_space = _Space(spaces={"image": _Space((SIDE, SIDE, 3)), "is_first": _Space(),
                               "is_last": _Space(), "is_terminal": _Space()})
    logger = types.SimpleNamespace(step=0)
    agent = dreamer.Dreamer(obs_space, _Space((A,)), config, logger, dataset=None).to("cpu")
    agent.requires_grad_(requires_grad=False)                      # as dreamer.main() does
    rng = np.random.default_rng(0)
    data = {"image": rng.integers(0, 256, (B, T, SIDE, SIDE, 3), dtype=np.uint8),
            "action": rng.uniform(-1, 1, (B, T, A)).astype(np.float32),
            "reward": rng.normal(size=(B, T)).astype(np.float32),
            "discount": np.ones((B, T), np.float32), "logprob": np.zeros((B, T), np.float32),
            "is_first": np.eye(1, T, dtype=bool).repeat(B, 0),
            "is_last": np.zeros((B, T), bool), "is_terminal": np.zeros((B, T), bool)}
    return lambda: agent._train(data)


def build_ours(precision: str):
    from sd.agent.agent import Agent
    from sd.agent.bench import random_batch
    from sd.agent.config import make_config
    from sd.methods import load_method

    cfg = make_config(size="s", sets=[f"agent.batch_size={B}", f"agent.batch_length={T}",
                                      f"agent.precision={precision}"])
    agent = Agent(cfg.agent, load_method("dreamer"), A, "cpu", seed=0)
    batch = random_batch(B, T, A)
    return lambda: agent.update(batch)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repo", required=True, type=Path, help="checkout of NM512/dreamerv3-torch")
    p.add_argument("--pairs", type=int, default=6, help="timed (ours, theirs) update pairs")
    p.add_argument("--warmup", type=int, default=2, help="untimed pairs first")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--precision", default="fp32", choices=("fp32", "bf16"), help="ours (theirs stays fp32)")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    if args.pairs < 1:
        print(f"--pairs {args.pairs}: need at least 1 timed pair", file=sys.stderr)
        return 2
    if not (args.repo / "dreamer.py").is_file() or not (args.repo / "configs.yaml").is_file():
        print(f"--repo {args.repo}: not a dreamerv3-torch checkout (needs dreamer.py and configs.yaml)",
              file=sys.stderr)
        return 2
    from sd.runtime import configure_process
    configure_process()            # before torch: our allocator and OpenMP settings, for both agents
    import torch

    warnings.filterwarnings("ignore", category=FutureWarning)   # their torch.cuda.amp calls
    torch.set_num_threads(args.threads)
    theirs, ours = build_theirs(args.repo), build_ours(args.precision)
    for _ in range(args.warmup):
        ours(), theirs()
    times = {"ours": [], "dreamerv3-torch": []}
    for i in range(args.pairs):
        for name, step in (("ours", ours), ("dreamerv3-torch", theirs)):
            start = time.perf_counter()
            step()
            times[name].append(time.perf_counter() - start)
        print(f"pair {i}: ours {times['ours'][-1]:.2f} s, dreamerv3-torch {times['dreamerv3-torch'][-1]:.2f} s",
              flush=True)
    med = {k: statistics.median(v) for k, v in times.items()}
    ratios = [a / b for a, b in zip(times["ours"], times["dreamerv3-torch"])]
    print(f"median s/update: ours ({args.precision}) {med['ours']:.2f}, dreamerv3-torch (fp32) "
          f"{med['dreamerv3-torch']:.2f}; ours/theirs median pair ratio {statistics.median(ratios):.2f}")
    if args.json:
        args.json.write_text(json.dumps({"threads": args.threads, "precision": args.precision,
                                         "times": times, "median": med,
                                         "median_pair_ratio": statistics.median(ratios)}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
