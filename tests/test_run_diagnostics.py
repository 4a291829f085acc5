"""scripts/plot_run_diagnostics.py draws a run's real against imagined returns from its
metrics.jsonl (a half-written last line skipped); a folder that is not a DreamerV3-core run,
or a malformed --run, is a one-line error."""
import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SCRIPT = REPO / "scripts" / "plot_run_diagnostics.py"


def write_run(folder: Path, rows: int = 5, torn: bool = False) -> Path:
    folder.mkdir(parents=True)
    lines = [json.dumps({"step": 1000 * (i + 1), "train/return": 10.0 * i, "train/length": 500.0,
                         "wm/reward_pred_mag": 0.1, "actor/imag_reward": 0.05, "critic/value": 0.5 * i,
                         "actor/ret": 0.6 * i, "wm/kl": 1.0, "actor/entropy": 2.0 - i})
             for i in range(rows)]
    text = "\n".join(lines) + "\n" + ('{"step": 6000, "train/ret' if torn else "")
    (folder / "metrics.jsonl").write_text(text)
    return folder


def run(*args):
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True,
                          timeout=300)


def test_draws_runs_and_refuses_what_is_not_a_run(tmp_path):
    a, b = write_run(tmp_path / "a"), write_run(tmp_path / "b", torn=True)   # b still being written
    out = tmp_path / "fig" / "diag"
    proc = run("--run", f"seed 0={a}", "--run", f"seed 1={b}", "--out", str(out), "--title", "t")
    assert proc.returncode == 0, proc.stderr
    assert out.with_suffix(".png").read_bytes()[:4] == b"\x89PNG"
    assert out.with_suffix(".pdf").read_bytes()[:4] == b"%PDF"

    other = tmp_path / "tdmpc2"
    other.mkdir()
    (other / "metrics.jsonl").write_text(json.dumps({"step": 1000, "loss/consistency": 1.0}) + "\n")
    for bad in ([f"x={tmp_path / 'nowhere'}"], [f"x={other}"], [str(a)]):
        proc = run(*[v for r in bad for v in ("--run", r)], "--out", str(out))
        assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "train/return" in run("--run", f"x={other}", "--out", str(out)).stderr
