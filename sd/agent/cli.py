"""`sd train` and `sd bench agent`. Heavy imports happen inside the handlers."""
from __future__ import annotations

import json


def register(sub, bench) -> None:
    from sd.agent.config import CHOICES, SIZES
    from sd.catalogue import methods_help, tasks_help

    p = sub.add_parser("train", help="train one agent (DreamerV3 base; any method of configs/methods.yaml)")
    add_train_arguments(p, methods_help())
    p.set_defaults(func=_train)

    b = bench.add_parser("agent", help="seconds per update for size presets (world model + actor-critic)")
    b.add_argument("--sizes", default="tiny,xs,s",
                   help=f"comma-separated presets of {', '.join(SIZES)} (default: tiny,xs,s)")
    b.add_argument("--batch", default="16x64", help="BxT, e.g. 16x64")
    b.add_argument("--method", default="dreamer",
                   help="the method whose update is timed: a method of configs/methods.yaml "
                        "(dreamer, sd-gt, ...) or a baseline on the DreamerV3 core "
                        "(dreamerpro, repo, tia; -star for the clean env); default: dreamer")
    b.add_argument("--updates", type=int, default=5,
                   help="timed updates per size (after warm-up); 0 = no update timing")
    b.add_argument("--warmup", type=int, default=2)
    b.add_argument("--precision", default="fp32",
                   help=" | ".join((*CHOICES["agent.precision"], "both")) + " (default: fp32)")
    b.add_argument("--threads", type=int, default=0)
    b.add_argument("--device", default="cpu", help=" | ".join(CHOICES["device"]) + " (default: cpu)")
    b.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    b.add_argument("--kernel-floor", action="store_true",
                   help="also time every matmul/conv of one update alone and sum them")
    b.add_argument("--env-steps", type=int, default=0,
                   help="also time N env steps of the training loop (tiny model) on --task")
    b.add_argument("--task", default="dmc/cartpole-swingup",
                   help="task of --env-steps (default: dmc/cartpole-swingup): " + tasks_help())
    b.add_argument("--eval-envs", default=None, metavar="N,N",
                   help="also time evaluation on --task with each number of lockstep envs, e.g. 1,5")
    b.add_argument("--eval-episodes", type=int, default=5, help="episodes per timed evaluation (5)")
    b.add_argument("--eval-length", type=int, default=250, help="agent steps per timed episode (250)")
    b.add_argument("--json", default=None, help="write the results to this JSON file")
    b.set_defaults(func=_bench)

    c = bench.add_parser("method-cost", help="a method's cost to a run, split into update, "
                         "collection (with its mask model) and evaluation, against other methods")
    c.add_argument("--methods", required=True,
                   help="comma-separated methods timed in alternating rounds, e.g. "
                        "sd-gt,sd-approx@segformer-5")
    c.add_argument("--task", default="dmc/cheetah-run", help=tasks_help() + " (default: dmc/cheetah-run)")
    c.add_argument("--mask-model", default=None, help="folder of the fitted mask model of the @MODEL methods")
    c.add_argument("--size", default="cpu", help=f"{', '.join(SIZES)} (default: cpu)")
    c.add_argument("--config", default=None,
                   help="YAML file of run config values (the run.yaml a study's rule writes); "
                        "its budget (steps, eval_every, eval_episodes, train ratio) is projected")
    c.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    c.add_argument("--threads", type=int, default=1, help="torch threads (default 1, as a study run)")
    c.add_argument("--rounds", type=int, default=2, help="alternating rounds (default 2)")
    c.add_argument("--updates", type=int, default=3, help="updates timed per round (default 3)")
    c.add_argument("--agent-steps", type=int, default=250,
                   help="agent steps of collection timed per round (default 250)")
    c.add_argument("--eval-episodes", type=int, default=5, help="episodes per timed evaluation (5)")
    c.add_argument("--eval-length", type=int, default=100, help="agent steps per timed episode (100)")
    c.add_argument("--json", default=None, help="write the results to this JSON file")
    c.set_defaults(func=_bench_method_cost)


def add_train_arguments(p, method_help: str) -> None:
    """The flags of `sd train`, shared by the baselines built on this agent."""
    from sd.agent.config import CHOICES, SIZES, RunConfig
    from sd.catalogue import tasks_help

    run = RunConfig()   # the defaults a flag left out keeps
    sizes = " | ".join(f"{s} (paper)" if s == "s" else s for s in SIZES)
    p.add_argument("--task", default=None, help=tasks_help() + " (or `task:` in --config)")
    p.add_argument("--method", default=None, help=f"default {run.method}; {method_help}")
    p.add_argument("--seed", type=int, default=None, help=f"default {run.seed}")
    p.add_argument("--steps", type=int, default=None,
                   help="env steps (frames) to train for (or `steps:` in --config)")
    p.add_argument("--out", required=True, help="run folder (resumed if it holds a checkpoint)")
    p.add_argument("--size", default=None, help=f"model size preset: {sizes} (default: {run.size})")
    p.add_argument("--device", default=None,
                   help=" | ".join(CHOICES["device"]) + f" (default: {run.device})")
    p.add_argument("--eval-every", type=int, default=None, help="env steps between evaluations")
    p.add_argument("--eval-episodes", type=int, default=None)
    p.add_argument("--train-ratio", type=float, default=None, help="replayed steps per agent step (512)")
    p.add_argument("--render-quality", default=None,
                   help=" | ".join(CHOICES["render_quality"]) + f" (default: {run.render_quality})")
    p.add_argument("--prefill", type=int, default=None, help="env steps of random actions first")
    p.add_argument("--videos", default=None, metavar="DIR",
                   help="background videos of the distracted envs: a folder of video files "
                        "(train/ and test/ subfolders = the splits); default: the builtin clips")
    p.add_argument("--log-every", type=int, default=None, help="env steps between metrics rows")
    p.add_argument("--ckpt-every", type=int, default=None, help="env steps between checkpoints")
    p.add_argument("--precision", default=None,
                   help=" | ".join(CHOICES["agent.precision"])
                   + f" (bf16: autocast; default: {run.agent.precision})")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (0 = all)")
    p.add_argument("--mask-model", default=None, help="folder of a fitted mask model (sd-approx and friends)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override any config value, e.g. agent.units=256, train_ratio=64")
    p.add_argument("--config", default=None,
                   help="YAML file of config values (nested or dotted keys), e.g. the run.yaml "
                        "a study's rule writes; flags and --set override it")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def config_from_args(args, default_method: str | None = None):
    """RunConfig from `sd train`'s flags: defaults <- size <- --config <- flags <- --set."""
    from sd.agent.config import load_config_file, make_config
    from sd.errors import UserError

    run_fields = dict(task=args.task, method=args.method, seed=args.seed,
                      steps=args.steps, out=args.out, size=args.size, device=args.device,
                      eval_every=args.eval_every, eval_episodes=args.eval_episodes,
                      train_ratio=args.train_ratio, render_quality=args.render_quality,
                      prefill=args.prefill, log_every=args.log_every, ckpt_every=args.ckpt_every,
                      threads=args.threads, mask_model=args.mask_model, videos=args.videos)
    sets = list(args.sets)
    if args.precision is not None:
        sets = [f"agent.precision={args.precision}"] + sets
    if args.no_progress:
        sets = ["progress=false"] + sets
    given = set(load_config_file(args.config)) if args.config else set()
    if run_fields["method"] is None and "method" not in given:
        run_fields["method"] = default_method
    for name in ("task", "steps"):
        if run_fields[name] is None and name not in given:
            raise UserError(f"--{name} is required (or `{name}:` in the --config file)")
    return make_config(sets=sets, config_file=args.config, **run_fields)


def _train(args) -> int:
    from sd.agent.train import train

    summary = train(config_from_args(args))
    print(json.dumps(summary))
    return 0


def _bench(args) -> int:
    from sd.agent.bench import run_bench

    results = run_bench(args)
    if args.json:
        from pathlib import Path
        from sd.atomic import atomic_write_text
        atomic_write_text(Path(args.json), json.dumps(results, indent=1))
    return 0


def _bench_method_cost(args) -> int:
    import os
    import platform

    from sd.agent.config import make_config
    from sd.agent.method_cost import method_cost
    from sd.methods import load_method

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    for m in methods:
        load_method(m)                              # a bad name: one line before any env is built
    cfg = make_config(size=args.size, sets=args.sets, config_file=args.config, task=args.task,
                      mask_model=args.mask_model, threads=args.threads)
    print(f"# sd bench method-cost  {args.task}  size {cfg.size}  "
          f"batch {cfg.agent.batch_size}x{cfg.agent.batch_length}  threads {args.threads}  "
          f"host {platform.node()}  load {os.getloadavg()[0]:.2f}", flush=True)
    rows = method_cost(methods, cfg, rounds=args.rounds, updates=args.updates,
                       agent_steps=args.agent_steps, eval_episodes=args.eval_episodes,
                       eval_length=args.eval_length)
    b = rows[0]
    print(f"# projected run: {b['updates']} updates, {b['train_env_steps']} train env steps, "
          f"{b['evaluations']} evaluations ({b['eval_env_steps']} env steps, {rows[0]['eval_envs']} "
          f"envs in lockstep)")
    print(f"{'method':34s} {'s/update':>8} {'ms/coll':>8} {'ms/eval':>8} {'ms/mask':>8} "
          f"{'upd h':>6} {'coll h':>6} {'eval h':>6} {'run h':>6} {'x first':>7}")
    for r in rows:
        print(f"{r['method']:34s} {r['s_per_update']:8.3f} {r['ms_per_collected_env_step']:8.2f} "
              f"{r['ms_per_evaluated_env_step']:8.2f} {r['ms_per_mask_frame']:8.2f} {r['update_h']:6.2f} "
              f"{r['collection_h']:6.2f} {r['evaluation_h']:6.2f} {r['projected_run_h']:6.2f} "
              f"{r['projected_run_h'] / b['projected_run_h']:7.2f}")
        if r["evaluation_per_frame_masks_h"] is not None:
            before = r["projected_run_h"] - r["evaluation_h"] + r["evaluation_per_frame_masks_h"]
            print(f"#   {r['method']}, its eval envs' frames through the mask model one by one: "
                  f"{r['ms_per_evaluated_env_step_per_frame_masks']:.2f} ms per eval env step, "
                  f"evaluation {r['evaluation_per_frame_masks_h']:.2f} h, run {before:.2f} h "
                  f"({before / b['projected_run_h']:.2f}x the first)")
    if args.json:
        from pathlib import Path
        from sd.atomic import atomic_write_text
        atomic_write_text(Path(args.json), json.dumps(rows, indent=1))
    return 0
