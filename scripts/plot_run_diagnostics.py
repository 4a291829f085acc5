"""What a run's agent believes beside what it gets: one figure per set of run folders, drawn
from their metrics.jsonl (finished or not). For telling a world model that is exploited (the
imagined return and the critic's value rise while the real episodes collapse) from a policy
that merely evaluates noisily.

Panels, per run (one line each), over env steps:
  1. the real training episodes' return (train/return);
  2. reward per agent step: real (train/return / train/length, dashed) against the mean
     reward of the imagined rollouts (actor/imag_reward) and the largest reward the reward
     head predicts in a replay batch (wm/reward_pred_mag: a ceiling, not a mean);
  3. the critic's value, the imagined lambda return (actor/ret) and the scale the advantages
     are divided by (actor/ret_scale: max(1, the 95th - 5th percentile of the returns));
  4. the KL (wm/kl) and the actor's entropy (actor/entropy).

A dreamerv3-torch run written by baselines/dreamerv3-torch/driver.py (its FOLDER/peer_logdir/
metrics.jsonl) is read with the peer's names mapped onto ours (analysis/peer_logs.py), so both
implementations can be compared in one figure. The peer logs no largest replay reward;
its value and lambda return are means over its imagined rollouts, as ours are; its
imagined reward mean also counts the rollout's start state (1 of its 15 steps), ours not.

    python scripts/plot_run_diagnostics.py \\
        --run seed0=results/learn-check/runs/dmc-cheetah-run/dreamer-star/seed0 \\
        --run seed1=results/learn-check/runs/dmc-cheetah-run/dreamer-star/seed1 \\
        --run peer=results/learn-check/runs/dmc-cheetah-run/dreamerv3-torch/seed0 \\
        --out docs/results/learn-check-80k/diagnostics
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from analysis.peer_logs import PEER_KEYS, metrics_rows  # noqa: E402
from sd.atomic import atomic_save_figure  # noqa: E402
from sd.agent import rundir  # noqa: E402
from sd.errors import UserError  # noqa: E402

REAL = ("train/return", "train/length")
PANELS = [  # (title, [(key, label suffix, line style)])
    ("real training episodes: return", [("train/return", "", "-")]),
    ("reward per agent step", [("real_reward", "real", "--"), ("wm/reward_pred_mag", "model max on replay", "-"),
                               ("actor/imag_reward", "imagined mean", ":")]),
    ("values in imagination", [("critic/value", "critic value", "-"), ("actor/ret", "lambda return", ":"),
                               ("actor/ret_scale", "return scale", "-.")]),
    ("KL and actor entropy", [("wm/kl", "KL", "-"), ("actor/entropy", "entropy", ":")]),
]
NEEDED = sorted({k for _, lines in PANELS for k, _, _ in lines
                 if k not in ("real_reward", "actor/ret_scale")} | set(REAL))
PEER_METRICS = Path("peer_logdir") / "metrics.jsonl"


def _read(path: Path) -> list[dict]:
    try:
        return rundir.read_jsonl(path, live=True)      # a half-written last line is left out
    except ValueError as exc:
        raise UserError(str(exc)) from None


def read_metrics(folder: Path) -> list[dict]:
    """metrics.jsonl rows of a run folder (ours, or the peer's under our names: written by
    baselines/dreamerv3-torch/driver.py, or converted here from FOLDER/peer_logdir/ for a
    folder it wrote before it did); a half-written last line is skipped, a folder without
    the file or without the agent's metrics is a UserError."""
    folder = Path(folder)
    path, needed = folder / rundir.METRICS, NEEDED
    peer = (folder / PEER_METRICS).is_file()
    if peer:
        needed = sorted(PEER_KEYS.values())
    if peer and not path.is_file():
        path = folder / PEER_METRICS
        try:
            rows = metrics_rows(path)
        except ValueError as exc:
            raise UserError(str(exc)) from None
    elif path.is_file():
        rows = _read(path)
    else:
        raise UserError(f"{folder}: no metrics.jsonl nor {PEER_METRICS} (expected a run folder)")
    present = set().union(*rows) if rows else set()
    missing = [k for k in needed if k not in present]
    if missing:
        raise UserError(f"{path}: no {', '.join(missing)} (a DreamerV3-core run's metrics "
                         f"are expected; valid keys here: {', '.join(sorted(present)) or 'none'})")
    for row in rows:
        if row.get("train/length"):
            row["real_reward"] = row["train/return"] / row["train/length"]
    return rows


def parse_run(text: str) -> tuple[str, Path]:
    name, sep, folder = text.partition("=")
    if not sep or not name or not folder:
        raise UserError(f"--run {text!r}: expected NAME=FOLDER")
    return name, Path(folder)


def draw(runs: dict[str, list[dict]], out: str, title: str | None = None) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(PANELS), figsize=(4.2 * len(PANELS), 3.4))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, (panel, lines) in zip(axes, PANELS):
        for i, (name, rows) in enumerate(runs.items()):
            for key, suffix, style in lines:
                pts = [(r["step"], r[key]) for r in rows if isinstance(r.get(key), (int, float))]
                if pts:
                    x, y = zip(*pts)
                    ax.plot(x, y, style, color=colors[i % len(colors)], linewidth=1.2,
                            label=f"{name} {suffix}".strip())
        ax.set_title(panel, fontsize=10)
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    paths = [atomic_save_figure(fig, f"{out}{ext}", dpi=120) for ext in (".png", ".pdf")]
    plt.close(fig)
    return paths


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", action="append", required=True, metavar="NAME=FOLDER",
                   help="a run folder and its legend name (repeat for several runs)")
    p.add_argument("--out", required=True, help="output stem (.png and .pdf are written)")
    p.add_argument("--title", default=None)
    args = p.parse_args(argv)
    try:
        runs = {name: read_metrics(folder) for name, folder in map(parse_run, args.run)}
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    for path in draw(runs, args.out, args.title):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
