"""Published numbers to set ours against:

- the paper's reported final performance (docs/design.md §8: 1M env steps, mean +- SEM over
  4 seeds; Tables 1 and 2 of the paper), shown as "paper" columns beside ours in tables
  with `reference: true`;
- published learning curves (reference_curves/*.json: the official DreamerV3 and TD-MPC2
  on DMC), drawn beside ours in curves figures with `reference: NAME`.
"""
import json
from pathlib import Path

import pandas as pd

# task -> method -> (mean, SEM)
PAPER = {
    "dmc/cartpole-swingup": {
        "sd-approx@persam-1": (730, 75), "as-input@persam-1": (565, 108),
        "naive-l2@persam-1": (719, 62), "no-sg@persam-1": (439, 81)},
    "dmc/cartpole-swingup-sparse": {
        "sd-approx@persam-1": (521, 92), "as-input@persam-1": (457, 151),
        "naive-l2@persam-1": (408, 114), "no-sg@persam-1": (112, 40)},
    "dmc/cheetah-run": {
        "sd-approx@persam-1": (619, 35), "as-input@persam-1": (524, 37),
        "naive-l2@persam-1": (486, 58), "no-sg@persam-1": (376, 50)},
    "dmc/hopper-stand": {
        "sd-approx@persam-1": (846, 27), "as-input@persam-1": (689, 39),
        "naive-l2@persam-1": (790, 51), "no-sg@persam-1": (587, 127)},
    "dmc/reacher-easy": {
        "sd-approx@persam-1": (597, 97), "as-input@persam-1": (642, 116),
        "naive-l2@persam-1": (415, 50), "no-sg@persam-1": (273, 74)},
    "dmc/walker-run": {
        "sd-approx@persam-1": (730, 13), "as-input@persam-1": (589, 28),
        "naive-l2@persam-1": (557, 51), "no-sg@persam-1": (407, 62)},
}
PAPER_SETTING = "paper: 1M env steps, DreamerV3 size S, 4 seeds"


def paper_value(task: str, method: str):
    """(mean, SEM) the paper reports, or None."""
    return PAPER.get(task, {}).get(method)


def paper_methods() -> set[str]:
    return {m for row in PAPER.values() for m in row}


# --- published learning curves ---------------------------------------------------------

REFERENCE_DIR = Path(__file__).resolve().parent / "reference_curves"
REFERENCES = {
    # name -> (file, legend label, line colour): each file's "source" and "what" say where
    # its numbers come from and what x and y are (x always env steps = frames here)
    "dreamerv3": ("dreamerv3_dmcvision.json",
                  "DreamerV3 official (clean, size S, ratio 512; 5 seeds, min-max)", "0.3"),
    "tdmpc2-pixels": ("tdmpc2_pixels_dmc.json",
                      "TD-MPC2 official, pixels (clean; 3 seeds, min-max)", "tab:brown"),
}


def reference_names(reference) -> tuple[str, ...]:
    """A figure's `reference:` (None, a name, or a list of names) as a tuple of names."""
    if not reference:
        return ()
    return (reference,) if isinstance(reference, str) else tuple(reference)


def reference_curves(name: str, task: str) -> pd.DataFrame:
    """Published per-seed curves of `task` as a tidy frame (seed, step, return); empty when
    the reference has no such task."""
    file = REFERENCES[name][0]
    table = json.loads((REFERENCE_DIR / file).read_text())["tasks"].get(task, {})
    rows = [{"seed": seed, "step": x, "return": y}
            for seed, curve in table.items() for x, y in zip(curve["steps"], curve["returns"])]
    return pd.DataFrame(rows, columns=["seed", "step", "return"])
