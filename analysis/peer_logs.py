"""dreamerv3-torch's own logs -> this suite's run-folder files (eval.jsonl, metrics.jsonl
under our metric names), for baselines/dreamerv3-torch/driver.py, which writes them into the
peer's run folder as it trains, and scripts/plot_run_diagnostics.py, which reads older
folders from the peer's log directly.

The peer's logger (tools.py:77-85, commit 6ef8646) appends {"step" (frames), ...scalars}
to <logdir>/metrics.jsonl; an evaluation row holds eval_return, eval_length,
eval_episodes; training rows train_return, train_length and the agent's metrics under its
names (PEER_KEYS). After a resume its log goes on from the checkpoint's step, so a step
below the previous row's starts a new branch (`resumed_branch`).
"""
from __future__ import annotations

from pathlib import Path

from sd.agent.rundir import read_jsonl

# dreamerv3-torch's metric names (models.py: tensorstats(value.mode(), "value"), of the lambda
# returns "target", of the imagined rewards "imag_reward"; "kl" before free bits) -> ours
PEER_KEYS = {"train_return": "train/return", "train_length": "train/length",
             "imag_reward_mean": "actor/imag_reward", "value_mean": "critic/value",
             "target_mean": "actor/ret", "kl": "wm/kl", "actor_entropy": "actor/entropy"}


def resumed_branch(rows: list[dict]) -> list[dict]:
    """A step below the previous row's starts a resumed run's log: the rows from that step
    on written before it came from an agent that was not kept. (Only a step *below* the
    last: training rows share steps, an episode's and the agent's; evaluations are one per
    step, so eval_rows also replaces a re-evaluation at the same step.)"""
    kept: list[dict] = []
    for row in rows:
        step = row.get("step")
        if step is not None and kept and step < kept[-1].get("step", step):
            kept = [r for r in kept if r.get("step", -1) < step]
        kept.append(row)
    return kept


def metrics_rows(peer_metrics_path) -> list[dict]:
    """The peer's training rows (no evaluation rows) under our names, the latest branch of a
    resumed log, one row per step (its episode and its agent rows at one step merged: a
    run folder's metrics.jsonl has one row per step); its RewardEMA's range gives
    actor/ret_scale = max(1, EMA_095 - EMA_005)."""
    by_step: dict[int, dict] = {}
    episodes: dict[int, int] = {}                 # training episodes logged at each step
    for row in resumed_branch(read_jsonl(Path(peer_metrics_path), live=True)):
        if "step" not in row or "eval_return" in row or len(row) == 1:   # evaluations, bare steps
            continue
        step = int(row["step"])
        out = by_step.setdefault(step, {"step": step})
        mapped = {PEER_KEYS.get(k, k): v for k, v in row.items() if k != "step"}
        if "train/return" in mapped:              # several episodes at one step (its prefill
            n = episodes[step] = episodes.get(step, 0) + 1      # logs them all at 0): their mean
            for key in ("train/return", "train/length"):
                if key in mapped and key in out:
                    mapped[key] = out[key] + (mapped[key] - out[key]) / n
        out.update(mapped)
        if "EMA_095" in row and "EMA_005" in row:
            out["actor/ret_scale"] = max(1.0, row["EMA_095"] - row["EMA_005"])
    return list(by_step.values())


def _episode_returns(eval_dir: Path) -> list[float]:
    """Returns of the saved eval episodes in the order they were played (file name starts
    with the reset time to the second; ties by modification time)."""
    import numpy as np

    files = []
    for f in eval_dir.glob("*.npz"):
        try:
            files.append(((f.name.split("-")[0], f.stat().st_mtime_ns, f.name), f))
        except OSError:
            continue
    returns = []
    for _, f in sorted(files):
        try:
            with np.load(f) as episode:
                returns.append(float(np.asarray(episode["reward"], np.float32).sum()))
        except Exception:                          # half-written or unreadable: skip
            continue
    return returns


def eval_rows(peer_metrics_path, eval_dir=None) -> list[dict]:
    """The peer's metrics.jsonl -> our eval.jsonl rows, one per evaluation:
    {"step" (frames), "return_mean", "returns", "length_mean", "iou_mean": None, "ious": None}.
    A row at a step <= an earlier row's (a resumed run re-evaluating) replaces the rows
    from that step on, as our own resumed runs do. With `eval_dir` (the peer's eval_eps/),
    `returns` lists each episode's return when eval_episodes consecutive saved episodes
    average to the logged eval_return; otherwise it is [return_mean]."""
    rows: list[dict] = []
    for row in read_jsonl(Path(peer_metrics_path), live=True):
        if "eval_return" not in row or "step" not in row:
            continue
        step = int(row["step"])
        while rows and rows[-1]["step"] >= step:
            rows.pop()
        mean = float(row["eval_return"])
        length = row.get("eval_length")
        rows.append({"step": step, "return_mean": mean, "returns": [mean],
                     "length_mean": None if length is None else float(length),
                     "iou_mean": None, "ious": None,
                     "_n": int(row.get("eval_episodes") or 1)})
    episodes = _episode_returns(Path(eval_dir)) if eval_dir and Path(eval_dir).is_dir() else []
    cursor = 0
    for row in rows:
        n = row.pop("_n")
        for start in range(cursor, len(episodes) - n + 1):
            window = episodes[start:start + n]
            if abs(sum(window) / n - row["return_mean"]) <= 1e-5 * max(1.0, abs(row["return_mean"])):
                row["returns"], cursor = window, start + n
                break
    return rows
