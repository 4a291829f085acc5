"""The mask pipeline steps behind `sd masks fit` / `sd masks eval`, callable from Python.

Fitting is a cached artifact: a model directory records the request it was made for
(model kind, examples content hash, weights, settings, seed); asking again for the same
request returns the existing directory without refitting (force=True refits).
"""
from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

import torch

import sd
from sd.errors import UserError, unknown
from sd.masks.base import FITTED_KINDS, MODEL_FILE, load_mask_source, read_model_json
from sd.masks.examples import EXAMPLES_FILE, load_examples


def _print(line: str) -> None:
    print(line, flush=True)            # logs of long fits should show progress as it happens


def _file_sha1(path: Path) -> str:
    h = hashlib.sha1()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def fit_model(model: str, examples_dir, out_dir, *, weights: str | None = None,
              steps: int | None = None, seed: int = 0, input_size: int | None = None,
              force: bool = False, log=_print) -> dict:
    """Fit `model` (segformer | persam) on an examples directory into out_dir; returns
    model.json's content. A matching existing fit is reused unless force."""
    if model not in FITTED_KINDS:
        raise unknown("mask model kind", model, FITTED_KINDS)
    if steps is not None and steps < 1:
        raise UserError(f"--steps must be a positive integer, got {steps}")
    if input_size is not None and (input_size < 32 or input_size % 32):
        raise UserError(f"--input-size must be a multiple of 32 (SegFormer's stride), got {input_size}")
    examples_dir, out_dir = Path(examples_dir), Path(out_dir)
    examples = load_examples(examples_dir)
    n = len(examples)
    settings = None
    if model == "segformer":
        from sd.masks.segformer import SegformerSettings
        settings = SegformerSettings(seed=seed)
        if steps is not None:
            settings.steps = steps
        if input_size is not None:
            settings.input_size = input_size
    elif steps is not None or input_size is not None:
        raise UserError("PerSAM is training-free: --steps/--input-size do not apply")
    elif n != 1:
        raise UserError(f"PerSAM is one-shot: {examples_dir} holds {n} examples; collect one "
                        "with `sd masks examples --n 1`")
    # the effective settings (not just the flags) identify a fit, so a changed default refits
    request = {"model": model, "examples_sha1": _file_sha1(examples_dir / EXAMPLES_FILE),
               "weights": weights, "seed": seed, "version": sd.__version__,
               "settings": settings.to_dict() if settings else None}
    if not force and (out_dir / MODEL_FILE).is_file():
        try:
            info = read_model_json(out_dir)
        except UserError:
            info = {}
        if info.get("fit_request") == request:
            log(f"cached: {out_dir} ({info['name']}, fitted in {info.get('fit_seconds', 0):.1f} s)")
            return info
    extra = {"fit_request": request, "examples_dir": str(examples_dir.resolve()),
             "task": examples.meta.get("task"), "examples_seed": examples.meta.get("seed"),
             "created": time.strftime("%Y-%m-%dT%H:%M:%S")}
    if model == "segformer":
        from sd.masks.segformer import SegformerMaskModel
        source = SegformerMaskModel(n, weights=weights, settings=settings,
                                    backgrounds=examples.backgrounds)
        log(f"fitting {source.name} on {n} examples of {examples.meta.get('task')} "
            f"({settings.steps} steps, batch {settings.batch_size}, input {settings.input_size}px, "
            f"{torch.get_num_threads()} torch threads)")
        (out_dir / MODEL_FILE).unlink(missing_ok=True)  # incomplete until model.json is rewritten
        summary = source.fit(examples.images, examples.masks, progress=log)
    else:
        from sd.masks.persam import PerSamMaskModel
        source = PerSamMaskModel(weights=weights)
        log(f"fitting {source.name} on 1 reference of {examples.meta.get('task')}")
        (out_dir / MODEL_FILE).unlink(missing_ok=True)
        summary = source.fit(examples.images, examples.masks)
    source.save(out_dir, extra=extra)
    log(f"wrote {out_dir} in {summary.get('fit_seconds', 0):.1f} s"
        + (f"; IoU on its own examples {summary['train_iou_on_examples']:.3f}"
           if "train_iou_on_examples" in summary else ""))
    return read_model_json(out_dir)


def eval_model(task: str, out_csv, *, model_dir=None, spec: str | None = None, frames: int = 200,
               seed: int = 0, videos=None, batch_size: int = 32, log=_print) -> dict:
    """Quality report row for one task: a fitted model_dir or a corrupt-* spec."""
    import sd.envs
    from sd.masks.evaluate import collect_test_frames, evaluate, write_csv
    if task not in sd.envs.TASKS:
        raise unknown("task", task, sd.envs.TASKS)
    if (model_dir is None) == (spec is None):
        raise UserError("give exactly one of --model-dir DIR (a fitted model) or --spec SPEC "
                        "(e.g. corrupt-drop0.3)")
    if frames < 1 or batch_size < 1:
        raise UserError(f"--frames and --batch-size must be positive, got {frames} and {batch_size}")
    info = {}
    if model_dir is not None:
        info = read_model_json(model_dir)
        if info.get("task") and info["task"] != task:
            raise UserError(f"mask model {model_dir} was fitted on {info['task']} examples, not {task}")
        source = load_mask_source(info["spec"], model_dir=model_dir)
    else:
        source = load_mask_source(spec, seed=seed)
    log(f"collecting {frames} test-split frames of {task}")
    images, masks, parts, part_names = collect_test_frames(task, frames, seed, videos=videos)
    log(f"predicting with {source.name}")
    metrics, _ = evaluate(source, images, masks, parts, part_names=part_names, batch_size=batch_size)
    row = {"task": task, "spec": source.spec, "name": source.name,
           "label": info.get("label", "corrupted simulator GT" if spec else ""),
           "n_examples": info.get("n_examples", ""), "seed": seed,
           "fit_seconds": info.get("fit_seconds", 0.0),
           "model_dir": "" if model_dir is None else str(Path(model_dir).resolve()), **metrics}
    write_csv([row], out_csv)
    log(f"{task} {source.name}: IoU {row['iou']:.3f} precision {row['precision']:.3f} "
        f"recall {row['recall']:.3f} (fit {row['fit_seconds']:.1f} s, predict "
        f"{row['predict_seconds_per_batch']:.3f} s per batch of {batch_size}, "
        f"{row['predict_ms_per_frame_batch1']:.1f} ms per single frame) -> {out_csv}")
    by_part = json.loads(row["part_recall"])
    log("recall by part: " + ", ".join(
        f"{name} {'-' if v['recall'] is None else format(v['recall'], '.3f')} ({100 * v['share']:.2f}% of pixels)"
        for name, v in by_part.items()))
    return row
