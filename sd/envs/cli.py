"""`sd envs list`, `sd envs preview`, `sd bench env`. Heavy imports happen in handlers."""
from __future__ import annotations

MODES = ("clean", "distracted", "distracted+mask")


def _env_options(parser) -> None:
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--action-repeat", type=int, default=2)


def _list(args) -> int:
    from sd.envs.tasks import load_tasks
    for name, spec in sorted(load_tasks().items()):
        variants = ", ".join(spec.relevance)
        print(f"{name:40s} {spec.suite:9s} reward={spec.reward:6s} relevance: {variants}")
    return 0


def _preview(args) -> int:
    from sd.envs.preview import preview
    out = preview(args.task, args.out, steps=args.steps, seed=args.seed, scale=args.scale,
                  split=args.split, image_size=args.image_size,
                  action_repeat=args.action_repeat, render_quality=args.quality,
                  relevance=args.relevance, videos=args.videos, compositor=args.compositor)
    print(f"wrote {out}")
    return 0


def _bench(args) -> int:
    from sd.envs.bench import run_bench
    run_bench(tasks=args.tasks, qualities=args.qualities, modes=args.modes,
              steps=args.steps, image_size=args.image_size,
              action_repeat=args.action_repeat, seed=args.seed, videos=args.videos,
              out_json=args.json)
    return 0


def register(sub, bench) -> None:
    from sd.catalogue import relevance_help, tasks_help
    from sd.envs.distraction import COMPOSITORS
    from sd.envs.videos import SPLITS

    envs = sub.add_parser("envs", help="environments: list tasks, preview observations")
    envs_sub = envs.add_subparsers(dest="envs_command", metavar="WHAT")
    envs.set_defaults(func=lambda args: envs.print_help())

    p = envs_sub.add_parser("list", help="print the valid task names with their suite, reward "
                                         "and relevance variants (see also `sd list tasks`)")
    p.set_defaults(func=_list)

    p = envs_sub.add_parser("preview", help="write a PNG grid: clean, distracted, GT mask, "
                                            "masked target, parts for a few random steps")
    p.add_argument("--task", required=True, help=tasks_help())
    p.add_argument("--out", required=True, help="output .png path")
    p.add_argument("--steps", type=int, default=4, help="rows (5 agent steps apart)")
    p.add_argument("--scale", type=int, default=3, help="pixel upscaling of each tile")
    p.add_argument("--split", default="train", help=f"video split: {' | '.join(SPLITS)} (default: train)")
    p.add_argument("--quality", default="default",
                   help="render quality: default (stock look) | fast (shadows and reflections off)")
    p.add_argument("--relevance", default="default", help=relevance_help())
    p.add_argument("--videos", default=None, help="folder of video files (default: builtin)")
    p.add_argument("--compositor", default="segmentation",
                   help=f"{' | '.join(COMPOSITORS)} (default: segmentation)")
    _env_options(p)
    p.set_defaults(func=_preview)

    b = bench.add_parser("env", help="agent steps/s per task for clean, distracted, "
                                     "distracted+mask at both render qualities, and the "
                                     "ratio to bare mj_step + render")
    b.add_argument("--tasks", nargs="+", default=None,
                   help="task names (default: the 12 base tasks, no -sparse variants): " + tasks_help())
    b.add_argument("--qualities", nargs="+", default=["default", "fast"],
                   help="render qualities: default | fast (default: both)")
    b.add_argument("--modes", nargs="+", default=list(MODES), help=" | ".join(MODES))
    b.add_argument("--steps", type=int, default=40, help="timed agent steps per setting")
    b.add_argument("--videos", default=None, help="folder of video files (default: builtin)")
    b.add_argument("--json", default=None, help="also write the rows to this JSON file")
    _env_options(b)
    b.set_defaults(func=_bench)
