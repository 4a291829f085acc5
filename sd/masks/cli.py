"""`sd masks examples|fit|eval` and `sd bench masks`. Heavy imports happen in handlers."""
from __future__ import annotations


def _set_threads(args) -> None:
    """--threads N: torch intra-op threads for this command (default: untouched, i.e.
    OMP_NUM_THREADS or all cores). On a shared machine 1 thread is far faster than 2
    oversubscribed ones (a SegFormer step: 0.55 s vs 3.5 s with another job running)."""
    if args.threads is not None:
        import torch
        from sd.errors import UserError
        if args.threads < 1:
            raise UserError(f"--threads must be a positive integer, got {args.threads}")
        torch.set_num_threads(args.threads)


def _examples(args) -> int:
    from sd.masks.examples import collect_examples, save_examples
    examples = collect_examples(args.task, args.n, args.seed, videos=args.videos,
                                image_size=args.image_size, relevance=args.relevance)
    out = save_examples(examples, args.out)
    print(f"wrote {len(examples)} examples of {args.task} to {out} (contact sheet: "
          f"{out / 'contact_sheet.png'})")
    return 0


def _fit(args) -> int:
    from sd.masks.steps import fit_model
    _set_threads(args)
    fit_model(args.model, args.examples, args.out, weights=args.weights, steps=args.steps,
              seed=args.seed, input_size=args.input_size, force=args.force)
    return 0


def _eval(args) -> int:
    from sd.masks.steps import eval_model
    _set_threads(args)
    eval_model(args.task, args.out, model_dir=args.model_dir, spec=args.spec, frames=args.frames,
               seed=args.seed, videos=args.videos, batch_size=args.batch_size)
    return 0


def _bench(args) -> int:
    from sd.masks.bench import run_bench
    run_bench(persam_arch=args.persam_arch, frames=args.frames, out_json=args.json)
    return 0


def register(sub, bench) -> None:
    from sd.catalogue import mask_specs_help, relevance_help, tasks_help
    from sd.masks.base import FITTED_KINDS

    masks = sub.add_parser("masks", help="foundation-model masks: examples, fit, eval")
    masks_sub = masks.add_subparsers(dest="masks_command", metavar="WHAT")
    masks.set_defaults(func=lambda args: masks.print_help())

    p = masks_sub.add_parser("examples", help="collect N (RGB, GT mask) examples (distracted, "
                                              "train split) and a contact sheet PNG")
    p.add_argument("--task", required=True, help=tasks_help())
    p.add_argument("--n", type=int, required=True,
                   help="number of examples: 1 = an initial state; >1 = random-agent states")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--videos", default=None, help="folder of video files (default: builtin)")
    p.add_argument("--relevance", default="default", help=relevance_help())
    p.add_argument("--image-size", type=int, default=64)
    p.set_defaults(func=_examples)

    p = masks_sub.add_parser("fit", help="fit a mask model on an examples directory (cached: "
                                         "an identical earlier fit in --out is reused)")
    p.add_argument("--model", required=True,
                   help=f"{' | '.join(FITTED_KINDS)} (`sd list mask-models`)")
    p.add_argument("--examples", required=True, help="directory from `sd masks examples`")
    p.add_argument("--out", required=True, help="model directory to write")
    p.add_argument("--weights", default=None,
                   help="pretrained weights: a local transformers checkpoint directory or a hub "
                        "id (segformer: e.g. nvidia/mit-b0; default none = the offline substitute "
                        "trained from the examples alone. persam: a SAM checkpoint, required unless "
                        "$SD_SAM_WEIGHTS is set or a default one is in the Hugging Face cache)")
    p.add_argument("--steps", type=int, default=None, help="segformer optimiser steps (default 600)")
    p.add_argument("--input-size", type=int, default=None,
                   help="segformer network input side in pixels, a multiple of 32 "
                        "(default 128: frames are upsampled 2x)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--force", action="store_true", help="refit even if --out holds this fit")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: untouched)")
    p.set_defaults(func=_fit)

    p = masks_sub.add_parser("eval", help="IoU/precision/recall on held-out test-split frames "
                                          "+ fit/predict wall time, as one CSV row")
    p.add_argument("--task", required=True, help=tasks_help())
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--model-dir", default=None, help="a fitted model directory")
    source.add_argument("--spec", default=None,
                        help="a corrupted-GT spec: " + mask_specs_help(corrupt_only=True))
    p.add_argument("--frames", type=int, default=200, help="test frames (default 200)")
    p.add_argument("--batch-size", type=int, default=32, help="frames per predict call")
    p.add_argument("--seed", type=int, default=0, help="test-frame seed (and corrupt-* seed)")
    p.add_argument("--videos", default=None, help="folder of video files (default: builtin)")
    p.add_argument("--out", required=True, help="output CSV path")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: untouched)")
    p.set_defaults(func=_eval)

    b = bench.add_parser("masks", help="mask-model predict cost per frame (SegFormer-b0 at "
                                       "64x64; optionally PerSAM on a randomly initialised SAM)")
    b.add_argument("--frames", type=int, default=50, help="timed single-frame predictions")
    b.add_argument("--persam-arch", default=None,
                   help="also time PerSAM on a random-init SAM of this size: vit-base | slimsam-77")
    b.add_argument("--json", default=None, help="also write the results to this JSON file")
    b.set_defaults(func=_bench)
