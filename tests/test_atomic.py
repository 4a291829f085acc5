"""The one atomic writer (sd.atomic), used by the agent and the analysis alike: whole files
or nothing, and readable by everyone (0644) whatever the umask's mkstemp default (0600)."""
from __future__ import annotations

import os
import stat

import pandas as pd
import pytest

from sd import atomic


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_every_writer_creates_0644_files(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure()
    paths = [atomic.atomic_write_text(tmp_path / "a.md", "x\n"),
             atomic.atomic_write_bytes(tmp_path / "b.bin", b"\0"),
             atomic.atomic_write_json(tmp_path / "c.json", {"k": 1}),
             atomic.atomic_write_csv(tmp_path / "d.csv", pd.DataFrame({"a": [1, 2]})),
             atomic.atomic_save_figure(fig, tmp_path / "e.png"),
             atomic.atomic_save_figure(fig, tmp_path / "e.pdf")]
    plt.close(fig)
    for path in paths:
        assert _mode(path) == 0o644, path
    assert (tmp_path / "e.png").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "e.pdf").read_bytes()[:4] == b"%PDF"
    assert pd.read_csv(tmp_path / "d.csv")["a"].tolist() == [1, 2]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.md", "b.bin", "c.json", "d.csv", "e.pdf", "e.png"]


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temp(tmp_path):
    target = atomic.atomic_write_text(tmp_path / "table.md", "old\n")

    def fail(f):
        f.write(b"half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        atomic.atomic_write(target, fail)
    assert target.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["table.md"]


def test_analysis_outputs_are_world_readable(tmp_path):
    """Tables written by the analysis pipeline go through sd.atomic (was 0600 before)."""
    from analysis import pipeline

    pipeline.atomic.atomic_write_text(tmp_path / "t.md", "| a |\n")
    assert _mode(tmp_path / "t.md") == 0o644
    assert pipeline.atomic is atomic


def test_durable_writes_reach_the_disk_before_and_after_the_rename(tmp_path, monkeypatch):
    atomic.atomic_write(tmp_path / "real.pt", lambda f: f.write(b"w"), durable=True)   # the real fsyncs
    assert (tmp_path / "real.pt").read_bytes() == b"w"
    synced = []
    monkeypatch.setattr(atomic, "_fsync", lambda p: synced.append((str(p), os.path.exists(tmp_path / "ckpt.pt"))))
    atomic.atomic_write(tmp_path / "plain.bin", lambda f: f.write(b"x"))
    assert synced == []                                   # the default: no fsync
    atomic.atomic_write(tmp_path / "ckpt.pt", lambda f: f.write(b"weights"), durable=True)
    (temp, renamed_yet), (folder, renamed) = synced
    # the temp file's data first, while the name still holds the old file (here: none) ...
    assert os.path.dirname(temp) == str(tmp_path) and temp.endswith(".tmp.pt") and not renamed_yet
    # ... then the folder, after the rename
    assert folder == str(tmp_path) and renamed
    assert (tmp_path / "ckpt.pt").read_bytes() == b"weights" and _mode(tmp_path / "ckpt.pt") == 0o644
