"""Writes the hand-made run logs under tests/data/runs/ (kept in git; rerun this only to
change them, then update the expected numbers in tests/test_analysis_*.py).

Every run has 20 evaluations (steps 0, 1000, ..., 19000), so with final_fraction 0.1 the
"final" return is the mean of the last 2 evaluations, which are FINAL - 5 and FINAL + 5:
the final return of each run is exactly the FINAL listed below. Each evaluation has 3
episodes with returns (m - 10, m, m + 10). cartpole/dreamer/seed0 logs step 18000 twice
(as a resumed run does); the second row is the real one.

    python tests/data/make_runs.py
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE / "runs"

# task slug -> method -> per-seed final returns
FINAL = {
    "dmc-cartpole-swingup": {
        "dreamer": [100, 200, 300],
        "sd-gt": [700, 800, 900],
        "sd-approx@persam-1": [600, 650, 700],
        "naive-l2@persam-1": [500, 550],
        "sd-approx@corrupt-drop0.1": [640, 660],
        "sd-approx@corrupt-drop0.3": [580, 620],
        "naive-l2@corrupt-drop0.1": [560, 600],
        "naive-l2@corrupt-drop0.3": [300, 340],
    },
    "dmc-reacher-easy": {
        "dreamer": [50, 70, 90],
        "sd-gt": [900, 910, 920],
        "sd-approx@persam-1": [400],
        "naive-l2@persam-1": [300, 500, 700],
    },
}
# mean training IoU of the mask model per method (sd-gt uses the GT: no iou_fm logged)
IOU = {"sd-approx@persam-1": 0.8, "naive-l2@persam-1": 0.8,
       "sd-approx@corrupt-drop0.1": 0.9, "naive-l2@corrupt-drop0.1": 0.9,
       "sd-approx@corrupt-drop0.3": 0.7, "naive-l2@corrupt-drop0.3": 0.7}
STEPS = list(range(0, 20000, 1000))


def write_jsonl(path: Path, rows) -> None:
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))


def eval_rows(final: float, iou: float | None, rng) -> list[dict]:
    rows = []
    for i, step in enumerate(STEPS):
        if i == len(STEPS) - 2:
            m = final - 5
        elif i == len(STEPS) - 1:
            m = final + 5
        else:  # a rising curve that ends near `final`
            m = round(final * (i / (len(STEPS) - 2)) ** 0.7 + rng.normal(0, 10), 1)
        returns = [round(m - 10, 1), m, round(m + 10, 1)]
        ious = None if iou is None else [round(iou - 0.05, 3), iou, round(iou + 0.05, 3)]
        rows.append({"step": step, "return_mean": m, "returns": returns, "length_mean": 500.0,
                     "iou_mean": None if iou is None else iou, "ious": ious})
    return rows


def metrics_rows(method: str, rng) -> list[dict]:
    rows = []
    for step in range(500, 20000, 500):
        row = {"step": step, "updates": step // 4, "loss/image": round(float(rng.uniform(1, 2)), 3),
               "fps": 30.0}
        if method in IOU:
            row["mask/iou_fm"] = IOU[method]
            row["mask/precision_fm"] = round(IOU[method] + 0.1, 3)
            row["mask/recall_fm"] = round(IOU[method] - 0.1 * (step / 20000), 3)
        if method != "dreamer":
            selective = method.startswith("sd-approx")
            row["mask/precision_dec"] = 0.8 if selective else 0.86
            row["mask/recall_dec"] = round(0.6 + (0.3 if selective else 0.05) * step / 20000, 3)
        rows.append(row)
    return rows


def qual_png(path: Path, seed: int) -> None:
    from sd.viz import grid, save_png
    rng = np.random.default_rng(seed)
    mask = np.zeros((32, 32), bool)
    mask[8:24, 12:20] = True
    frames = [[mask, mask], [rng.random((32, 32)) > 0.5, mask],
              [rng.integers(0, 255, (32, 32, 3), dtype=np.uint8)] * 2]
    save_png(grid(frames, ["GT mask", "SD mask", "SD RGB"], scale=1, label_width=60), path)


def main() -> None:
    if ROOT.exists():
        shutil.rmtree(ROOT)
    rng = np.random.default_rng(0)
    for slug, methods in FINAL.items():
        for method, finals in methods.items():
            for seed, final in enumerate(finals):
                run = ROOT / slug / method / f"seed{seed}"
                run.mkdir(parents=True)
                evals = eval_rows(final, IOU.get(method), rng)
                if slug == "dmc-cartpole-swingup" and method == "dreamer" and seed == 0:
                    bogus = dict(evals[-2], return_mean=-999.0, returns=[-999.0] * 3)
                    evals.insert(len(evals) - 2, bogus)
                write_jsonl(run / "eval.jsonl", evals)
                write_jsonl(run / "metrics.jsonl", metrics_rows(method, rng))
                if seed == 0 and method in ("sd-gt", "sd-approx@persam-1"):
                    (run / "qual").mkdir()
                    qual_png(run / "qual" / "step00019000.png", seed)
                (run / "done").write_text(json.dumps({"steps": STEPS[-1], "final": final}) + "\n")


if __name__ == "__main__":
    main()
