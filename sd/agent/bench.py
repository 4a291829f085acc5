"""`sd bench agent`: seconds per update (world model + actor-critic) per size preset and
precision on random replay-shaped batches, FLOPs per update (torch's FLOP formulas:
matmuls and convolutions, forward + backward), the fraction of the machine's peak,
peak RSS; optionally the collection speed (env steps/s with the policy acting).

Each (size, precision) runs in its own subprocess so peak memory is its own.

`--kernel-floor` also replays every matmul and convolution of one update (same shapes,
strides and dtypes, random data) in isolation and sums their times: how fast the update
could be if nothing but those kernels ran, each at the speed MKL/oneDNN reach on it alone.
The rest of the measured time is elementwise work, normalisation, the optimisers and
framework overhead.
"""
from __future__ import annotations

import json
import os
import platform
import statistics
import subprocess
import sys
import time


def peak_flops(device: str, precision: str, threads: int, flags: set[str] | None = None) -> float | None:
    """Nominal peak per core from the CPU's flags: fp32 FMA = 2 units x lanes x 2 FLOP per
    cycle, 64 with AVX-512 (16 lanes), 32 with AVX2 (8); bf16 = 1024 with AMX, 128 with
    AVX512-BF16, else no better than fp32 (emulated). Clock from /proc/cpuinfo (else 2.6 GHz)."""
    if device != "cpu":
        return None
    from sd.runtime import cpu_flags

    flags = cpu_flags() if flags is None else flags
    ghz = 2.6
    try:
        mhz = [float(line.split(":")[1]) for line in open("/proc/cpuinfo") if line.startswith("cpu MHz")]
        ghz = max(mhz) / 1000 if mhz else ghz
    except OSError:
        pass
    fp32 = 64 if "avx512f" in flags or not flags else 32     # unknown flags: the Xeon's figure
    per_cycle = fp32
    if precision == "bf16":
        per_cycle = 1024 if "amx_bf16" in flags else 128 if "avx512_bf16" in flags else fp32
    return threads * ghz * 1e9 * per_cycle


# matmul / convolution ops the kernel floor replays (forward and backward)
_KERNEL_OPS = ("mm", "addmm", "bmm", "baddbmm", "addbmm", "mv", "addmv", "dot",
               "convolution", "convolution_backward")


def _kernel_recorder():
    """A dispatch mode over one update: counts matmul/conv FLOPs (forward and backward) with
    torch's formulas -- unlike FlopCounterMode it needs no module hooks, which trip over
    frozen modules -- and counts those calls by signature (op, tensor shapes/strides/dtypes,
    other arguments) for the kernel floor, keeping no tensors alive."""
    import torch
    from torch.utils._python_dispatch import TorchDispatchMode
    from torch.utils.flop_counter import flop_registry

    def describe(x):
        if isinstance(x, torch.Tensor):
            return ("T", tuple(x.shape), tuple(x.stride()), str(x.dtype).split(".")[-1])
        if isinstance(x, (list, tuple)):   # torch.Size and other tuple types come back as tuples
            return ("list" if isinstance(x, list) else "tuple", tuple(describe(v) for v in x))
        return ("V", x)

    class KernelRecorder(TorchDispatchMode):
        def __init__(self):
            super().__init__()
            self.flops = 0
            self.calls: dict = {}

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            kwargs = kwargs or {}
            if func._overloadpacket.__name__ in _KERNEL_OPS:
                key = (func, describe(tuple(args)), describe(tuple(sorted(kwargs.items()))))
                self.calls[key] = self.calls.get(key, 0) + 1
            out = func(*args, **kwargs)
            fn = flop_registry.get(func._overloadpacket)
            if fn is not None:
                self.flops += fn(*args, **kwargs, out_val=out)
            return out

    return KernelRecorder


def random_batch(B: int, T: int, action_dim: int, seed: int = 0, masks: bool = False) -> dict:
    """A replay-shaped batch of random data (uint8 64x64 images; is_first at t = 0); with
    `masks`, also the ground-truth and mask-model masks (B, T, 64, 64) bool that SD's
    methods read ("mask", "mask_fm"; ~20% of pixels relevant)."""
    import numpy as np
    rng = np.random.default_rng(seed)
    batch = dict(image=rng.integers(0, 256, (B, T, 64, 64, 3), dtype=np.uint8),
                 action=rng.uniform(-1, 1, (B, T, action_dim)).astype(np.float32),
                 reward=rng.normal(size=(B, T)).astype(np.float32),
                 is_first=np.zeros((B, T), bool), is_terminal=np.zeros((B, T), bool))
    batch["is_first"][:, 0] = True
    if masks:
        batch["mask"] = rng.random((B, T, 64, 64)) < 0.2
        batch["mask_fm"] = rng.random((B, T, 64, 64)) < 0.2
    return batch


def method_agent(method: str, cfg):
    """(MethodSpec, agent factory) of `method` on this agent: a method of
    configs/methods.yaml (dreamer, sd-gt, sd-approx@MODEL, ...) with the core Agent, or a
    baseline on the DreamerV3 core (baselines/<name>/train.py: dreamerpro, repo, tia, and
    their -star variants) with its own spec and agent, its hyperparameters at their
    defaults plus `cfg.baseline`. Any other name is a one-line error naming both kinds."""
    from sd import baselines
    from sd.agent.agent import Agent
    from sd.agent.core_baselines import build_core_baseline, load_core_baseline
    from sd.errors import UserError
    from sd.methods import load_method

    owner = baselines.method_owners().get(method)
    if owner is None:
        try:
            return load_method(method), Agent
        except UserError as exc:
            core = ", ".join(f"{n}[-star]" for n in baselines.core_names())
            raise UserError(f"{exc}; or a baseline on the DreamerV3 core: {core}") from None
    cfg.method = method
    return build_core_baseline(*load_core_baseline(owner.name), cfg)


def _materialise(desc, device):
    import torch
    kind = desc[0]
    if kind == "T":
        _, shape, stride, dtype = desc
        # fill the storage, then view it: strides may be 0 (expanded tensors)
        size = 1 + sum((n - 1) * st for n, st in zip(shape, stride)) if all(shape) else 0
        base = torch.empty(size, dtype=getattr(torch, dtype), device=device)
        # positive values: log/sqrt of negatives take slow NaN paths that real data never hits
        base = base.uniform_(0.01, 1.0) if base.is_floating_point() else base.zero_()
        return base.as_strided(shape, stride)
    if kind in ("list", "tuple"):
        items = [_materialise(d, device) for d in desc[1]]
        return items if kind == "list" else tuple(items)
    return desc[1]


def kernel_floor(calls: dict, device: str, reps: int = 3) -> dict:
    """Time each recorded (op, signature) alone: best of `reps` after a warm-up, times its
    count in the update. Returns seconds in total and per op name."""
    import torch
    sync = torch.cuda.synchronize if torch.device(device).type == "cuda" else (lambda: None)
    per_op: dict = {}
    for (func, args_desc, kwargs_desc), count in calls.items():
        args = _materialise(args_desc, device)
        kwargs = dict(_materialise(kwargs_desc, device))
        func(*args, **kwargs)
        best = float("inf")
        for _ in range(reps):
            sync()
            start = time.perf_counter()
            func(*args, **kwargs)
            sync()
            best = min(best, time.perf_counter() - start)
        name = func._overloadpacket.__name__
        per_op[name] = per_op.get(name, 0.0) + best * count
        del args, kwargs
    return {"kernel_floor_s": sum(per_op.values()), "kernel_floor_by_op": per_op,
            "kernel_signatures": len(calls)}


def run_bench(args) -> list[dict]:
    sizes = [s.strip() for s in args.sizes.split(",") if s.strip()]
    precisions = ["fp32", "bf16"] if args.precision == "both" else [args.precision]
    from sd.agent.config import SIZES
    from sd.errors import unknown
    for size in sizes:
        if size not in SIZES:
            raise unknown("size", size, SIZES)
    if args.updates > 0:                 # a bad method name: one line here, not in a subprocess
        from sd.agent.config import make_config
        method_agent(args.method, make_config(size=sizes[0], sets=args.sets))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    print(f"# sd bench agent  method {args.method}  batch {args.batch}  host {platform.node()}  "
          f"load {load:.2f}  cores {os.cpu_count()}", flush=True)
    print(f"{'size':>5} {'prec':>5} {'s/update':>9} {'median':>8} {'cpu s':>7} {'wm s':>7} {'ac s':>7} "
          f"{'upd/s':>7} {'TFLOP':>7} {'%peak':>6} {'RSS GiB':>8}", flush=True)
    from sd.runtime import slow_bf16_warning
    warning = slow_bf16_warning(args.device, "bf16") if "bf16" in precisions else None
    if warning:
        print(f"# {warning}", flush=True)
    results = []
    for size in sizes if args.updates > 0 else []:     # --updates 0: env/eval figures only
        for precision in precisions:
            cmd = [sys.executable, "-m", "sd.agent.bench", json.dumps({
                "size": size, "precision": precision, "batch": args.batch, "updates": args.updates,
                "method": args.method,
                "warmup": args.warmup, "threads": args.threads, "device": args.device,
                "sets": args.sets, "kernel_floor": args.kernel_floor})]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                print(proc.stderr[-3000:], file=sys.stderr)
                raise SystemExit(f"bench of size {size} ({precision}) failed")
            r = json.loads(proc.stdout.strip().splitlines()[-1])
            results.append(r)
            if "kernel_floor_s" in r:
                ops = ", ".join(f"{k} {v:.2f}" for k, v in sorted(r["kernel_floor_by_op"].items(), key=lambda kv: -kv[1]))
                print(f"#   kernel floor {r['kernel_floor_s']:.2f} s ({r['kernel_signatures']} matmul/conv "
                      f"signatures alone: {ops}); rest {r['s_per_update'] - r['kernel_floor_s']:.2f} s", flush=True)
            pct = f"{100 * r['peak_fraction']:.0f}" if r["peak_fraction"] is not None else "-"
            print(f"{size:>5} {precision:>5} {r['s_per_update']:9.3f} {r['median']:8.3f} {r['cpu_s_per_update']:7.2f} "
                  f"{r['world_model_s']:7.3f} {r['actor_critic_s']:7.3f} {1 / r['s_per_update']:7.3f} "
                  f"{r['tflop_per_update']:7.3f} {pct:>6} {r['peak_rss_gib']:8.2f}", flush=True)
    if args.env_steps:
        r = collection_speed(args.task, args.env_steps, args.threads)
        print(f"# collection ({args.task}, tiny policy acting, fast render): "
              f"{r['env_steps_per_s']:.1f} env steps/s ({r['agent_steps_per_s']:.1f} agent steps/s)")
        results.append(r)
    if args.eval_envs:
        rows = evaluation_speed(args.task, [int(n) for n in args.eval_envs.split(",")],
                                args.eval_episodes, args.eval_length, args.sizes.split(",")[0],
                                args.threads)
        for r in rows:
            print(f"# evaluation ({args.task}, size {r['size']}, {r['episodes']} episodes x "
                  f"{r['length']} agent steps, fast render, {r['envs']} env(s) in lockstep): "
                  f"{r['env_steps_per_s']:.1f} env steps/s (rounds: "
                  f"{', '.join(f'{v:.1f}' for v in r['rounds'])})")
        results.extend(rows)
    return results


def evaluation_speed(task: str, envs: list[int], episodes: int, length: int, size: str,
                     threads: int, rounds: int = 2) -> list[dict]:
    """Env steps/s of `evaluate` with each number of lockstep envs, the settings alternating
    round by round (this VM's speed drifts); one agent, clean env, fast render."""
    import torch

    from sd.agent.agent import Agent
    from sd.agent.config import default_threads, make_config
    from sd.agent.driver import Driver, evaluate, make_env
    from sd.methods import load_method

    torch.set_num_threads(threads or default_threads())
    cfg = make_config(size=size, task=task, render_quality="fast", episode_limit=length)
    spec = load_method("dreamer-star")
    drivers = [Driver(make_env(cfg, spec, "test", 0), None, length) for _ in range(max(envs))]
    agent = Agent(cfg.agent, spec, drivers[0].env.action_space.shape[0])
    seeds = list(range(episodes))
    evaluate(agent, drivers[:1], 1, seeds, "sample")                  # warm-up
    speed = {n: [] for n in envs}
    for _ in range(rounds):
        for n in envs:
            start = time.perf_counter()
            evaluate(agent, drivers[:n], episodes, seeds, "sample")
            speed[n].append(episodes * length * cfg.action_repeat / (time.perf_counter() - start))
    for d in drivers:
        d.env.close()
    return [{"task": task, "size": size, "envs": n, "episodes": episodes, "length": length,
             "env_steps_per_s": statistics.median(v), "rounds": v} for n, v in speed.items()]


def _one(spec: dict) -> dict:
    import resource

    import torch

    from sd.agent.config import default_threads, make_config

    threads = spec["threads"] or default_threads()
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    B, T = (int(x) for x in spec["batch"].lower().split("x"))
    sets = [f"agent.batch_size={B}", f"agent.batch_length={T}", f"agent.precision={spec['precision']}",
            *spec["sets"]]
    cfg = make_config(size=spec["size"], sets=sets)
    action_dim = 6
    method, factory = method_agent(spec.get("method", "dreamer"), cfg)
    agent = factory(cfg.agent, method, action_dim, spec["device"], 0)
    batch = random_batch(B, T, action_dim, masks=method.mask_source != "none")
    for _ in range(spec["warmup"]):
        agent.update(batch)
    with _kernel_recorder()() as recorder:        # FLOPs, and the kernels the floor replays
        agent.update(batch)
    flops = recorder.flops
    times, cpu, phases = [], [], {}
    for _ in range(spec["updates"]):
        start, start_cpu = time.perf_counter(), time.process_time()
        agent.update(batch, phases)
        times.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    mean = statistics.mean(times)
    peak = peak_flops(spec["device"], spec["precision"], threads)
    peak_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20
    # replayed after the timing and the RSS reading: its tensors are not the update's
    floor = kernel_floor(recorder.calls, spec["device"]) if spec.get("kernel_floor") else {}
    return {"size": spec["size"], "precision": spec["precision"], "batch": spec["batch"],
            "method": method.name, "threads": threads, "s_per_update": mean, "median": statistics.median(times),
            "min": min(times), "times": times,
            # CPU seconds of this process: with 1 thread, robust to other processes' load
            "cpu_s_per_update": statistics.mean(cpu),
            "world_model_s": phases["world_model"] / len(times),
            "actor_critic_s": phases["actor_critic"] / len(times),
            "tflop_per_update": flops / 1e12, "achieved_tflops": flops / mean / 1e12,
            "peak_fraction": flops / mean / peak if peak else None,
            "peak_rss_gib": peak_rss,
            "load_before": os.getloadavg()[0], **floor}


def collection_speed(task: str, steps: int, threads: int) -> dict:
    """Env steps/s of the acting loop alone (tiny policy on each observation, fast render)."""
    import torch

    from sd.agent.agent import Agent
    from sd.agent.config import default_threads, make_config
    from sd.agent.driver import Driver, make_env
    from sd.methods import load_method

    torch.set_num_threads(threads or default_threads())
    cfg = make_config(size="tiny", task=task, render_quality="fast")
    spec = load_method("dreamer")
    env = make_env(cfg, spec, "train", 0)
    agent = Agent(cfg.agent, spec, env.action_space.shape[0])
    driver = Driver(env)
    obs, state, first, done = driver.reset(0), agent.initial_state(), True, False
    start = time.perf_counter()
    for _ in range(steps // cfg.action_repeat):
        if done:
            obs, state, first = driver.reset(0), agent.initial_state(), True
        action, state = agent.act(obs, state, first)
        obs, _, done, _ = driver.step(action)
        first = False
    dt = time.perf_counter() - start
    env.close()
    n = steps // cfg.action_repeat
    return {"task": task, "agent_steps_per_s": n / dt, "env_steps_per_s": n * cfg.action_repeat / dt}


if __name__ == "__main__":
    from sd.runtime import configure_process

    configure_process()            # before torch loads (OpenMP reads its wait policy then)
    print(json.dumps(_one(json.loads(sys.argv[1]))))
