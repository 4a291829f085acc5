"""The peer's logdir made fit for a resume (the dreamerv3-torch driver, driver.py): NM512/
dreamerv3-torch saves latest.pt only after each eval_every block but recounts its step from
the saved train episodes, and its logger appends lines that a kill can cut. Each function
here checks or repairs one of these before the peer is started again (file:line at commit
6ef8646). Loaded by path by the driver (`sd.runtime.load_sibling`, as module
dreamerv3_torch_peer_logdir).
"""
from __future__ import annotations

from pathlib import Path

from sd.errors import UserError as UsageError   # a bad flag or input: one line, exit 2


def check_resumable(logdir: Path) -> None:
    """The peer saves latest.pt only at the end of each eval_every block, but it counts its
    step from the episodes in train_eps/ (dreamer.py:222). Stopped before its first save, a
    rerun would train a fresh agent from that step on the old replay, without the prefill
    it skips as already done: a run that is neither a resume nor a fresh start. Refuse it."""
    episodes = sorted((logdir / "train_eps").glob("*.npz")) if (logdir / "train_eps").is_dir() else []
    if episodes and not (logdir / "latest.pt").is_file():
        raise UsageError(f"{logdir} holds {len(episodes)} train episodes but no latest.pt (stopped "
                         f"before its first save, at prefill + eval_every frames); a rerun would train "
                         f"a fresh agent on old replay: delete {logdir.parent} to start again")


def _episode_steps(path: Path) -> int:
    """Policy steps of a saved episode, from its name (...-<length>.npz), as dreamer.py's
    count_steps (dreamer.py:136-137) counts them."""
    return int(path.name.rsplit("-", 1)[-1][:-4]) - 1


def set_aside_unsaved_episodes(logdir: Path, block_steps: int | None = None) -> list[Path]:
    """Move the train episodes saved after latest.pt (the agent it holds never trained on
    them) to train_eps_after_ckpt/<k>/ (k = 1, 2, ... per resume; kept, not deleted), so the
    peer's step recount (dreamer.py:222) and replay match its checkpoint. -> the moved files.

    It goes by modification times; a copy that did not keep them (`cp -r`) would make most
    of the replay look newer than the checkpoint. latest.pt is written after every block of
    `block_steps` policy steps (its eval_every), so more than a block and an episode after
    it is refused, with one line, rather than moved."""
    ckpt, eps = logdir / "latest.pt", logdir / "train_eps"
    if not ckpt.is_file() or not eps.is_dir():
        return []
    saved_at = ckpt.stat().st_mtime_ns
    later = sorted(f for f in eps.glob("*.npz") if f.stat().st_mtime_ns > saved_at)
    if not later:
        return []
    steps = sum(_episode_steps(f) for f in later)
    if block_steps is not None and steps > block_steps + max(_episode_steps(f) for f in later):
        raise UsageError(f"{eps}: {len(later)} episodes ({steps} policy steps) are newer than latest.pt, "
                         f"more than one save interval ({block_steps}) holds: were the files copied "
                         f"without their times? Restore them (cp -p) or move the unsaved ones by hand")
    aside = logdir / "train_eps_after_ckpt"
    taken = [int(d.name) for d in aside.iterdir() if d.is_dir() and d.name.isdigit()] if aside.is_dir() else []
    dest = aside / str(max(taken, default=0) + 1)
    dest.mkdir(parents=True)
    moved = []
    for f in later:
        f.rename(dest / f.name)
        moved.append(dest / f.name)
    return moved


def cut_half_written_line(path: Path) -> bool:
    """The peer's logger appends whole lines (tools.py:77-85); a file that does not end in a
    newline was cut mid-write by a kill, and the resumed peer would append its next row to
    that fragment, leaving a bad line inside the log. Cut the fragment off -> whether cut."""
    if not path.is_file() or path.stat().st_size == 0:
        return False
    data = path.read_bytes()
    if data.endswith(b"\n"):
        return False
    with path.open("r+b") as f:
        f.truncate(data.rfind(b"\n") + 1)
    return True
