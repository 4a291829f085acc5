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


def test_reads_a_dreamerv3_torch_run_under_our_names(tmp_path):
    sys.path.insert(0, str(SCRIPT.parent))
    import plot_run_diagnostics as diag

    logdir = tmp_path / "peer" / "peer_logdir"
    logdir.mkdir(parents=True)
    lines = [{"step": 0, "train_return": 7.0, "train_length": 500.0, "train_episodes": 1.0},
             {"step": 2500, "eval_return": 15.2},
             {"step": 2500, "kl": 3.6, "actor_entropy": 8.0, "value_mean": 0.1, "target_mean": 0.2,
              "imag_reward_mean": 0.01, "model_loss": 956.7, "EMA_005": 0.5, "EMA_095": 3.0},
             {"step": 3500, "EMA_005": 0.0, "EMA_095": 0.2}]
    (logdir / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in lines) + "\n")
    rows = diag.read_metrics(tmp_path / "peer")
    assert rows[0]["train/return"] == 7.0 and rows[0]["real_reward"] == 7.0 / 500
    assert len(rows) == 3                                       # the evaluation row is not a metric
    assert rows[1]["wm/kl"] == 3.6 and rows[1]["actor/entropy"] == 8.0
    assert rows[1]["critic/value"] == 0.1 and rows[1]["actor/ret"] == 0.2
    assert rows[1]["actor/imag_reward"] == 0.01 and rows[1]["model_loss"] == 956.7
    assert rows[1]["actor/ret_scale"] == 2.5 and rows[2]["actor/ret_scale"] == 1.0   # clamped at 1
    # resumed from its 2,500 checkpoint after logging up to 3,500: the later branch is kept
    resumed = lines + [{"step": 2500, "eval_return": 14.0}, {"step": 3000, "kl": 3.0, "actor_entropy": 7.0,
                         "value_mean": 0.2, "target_mean": 0.3, "imag_reward_mean": 0.02}]
    (logdir / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in resumed) + "\n")
    assert [(r["step"], r.get("wm/kl")) for r in diag.read_metrics(tmp_path / "peer")] == [(0, None), (3000, 3.0)]
    (logdir / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in lines) + "\n")
    out = tmp_path / "diag"
    proc = run("--run", f"ours={write_run(tmp_path / 'ours')}", "--run", f"peer={tmp_path / 'peer'}",
               "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert out.with_suffix(".png").read_bytes()[:4] == b"\x89PNG"
