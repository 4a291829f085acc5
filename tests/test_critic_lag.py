"""scripts/critic_lag.py: the critic's gap to its lambda-return targets, per stretch of a
run's metrics.jsonl (hand-made logs; the expectations worked out by hand)."""
import json
import sys
from pathlib import Path

import pytest
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))
import critic_lag  # noqa: E402


def run_folder(tmp_path, rows, horizon=333.0):
    (tmp_path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (tmp_path / "config.yaml").write_text(yaml.safe_dump({"agent": {"horizon": horizon}}))
    return tmp_path


def test_a_critic_that_climbs_behind_its_targets(tmp_path, capsys):
    rows = [{"step": 1000 * k, "updates": 10 * k, "critic/value": float(k), "actor/ret": k + 2.0,
             "actor/imag_reward": 0.3} for k in range(1, 5)]
    rows.append({"step": 4500, "fps": 9.0})                 # a row without the update's keys
    run = run_folder(tmp_path, rows, horizon=100.0)
    assert critic_lag.discount_of(run) == pytest.approx(0.99)
    (s,) = critic_lag.stretches(rows, 4000, 0.99)
    # values 1..4 (mean 2.5), targets 3..6 (mean 4.5); from 10 to 40 updates the value rises 3
    assert s["steps"] == (0, 4000) and s["updates"] == 40
    assert (s["value"], s["target"], s["gap"]) == pytest.approx((2.5, 4.5, 2.0))
    assert s["rise"] == pytest.approx(0.1) and s["updates_per_gap"] == pytest.approx(20.0)
    assert s["of_stationary"] == pytest.approx(2.5 * 0.01 / 0.3)  # 0.3 a step for ever: 30
    assert critic_lag.main([str(run), "--every", "4000"]) == 0
    out = capsys.readouterr().out
    assert "(discount 0.9900)" in out and "20" in out.splitlines()[-1]


def test_a_stretch_with_one_update_is_left_out(tmp_path):
    rows = [{"step": 500, "updates": 5, "critic/value": 1.0, "actor/ret": 2.0, "actor/imag_reward": 0.1}]
    assert critic_lag.stretches(rows, 1000, 0.997) == []


def test_a_folder_without_metrics_is_one_line(tmp_path, capsys):
    assert critic_lag.main([str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"critic_lag: error: {tmp_path}: no metrics.jsonl (a run folder of sd train has one)"


def test_bad_logs_and_configs_are_one_line(tmp_path, capsys):
    rows = [{"step": 1000, "updates": 10, "critic/value": 1.0, "actor/ret": 2.0, "actor/imag_reward": 0.1}]
    run = run_folder(tmp_path, rows)
    with (run / "metrics.jsonl").open("a") as f:        # a run still training: half a line
        f.write('{"step": 20')
    assert critic_lag.main([str(run)]) == 0
    (run / "metrics.jsonl").write_text('{"step": 1}\nnot json\n{"step": 2}\n')   # damaged mid-file
    assert critic_lag.main([str(run)]) == 2
    assert "metrics.jsonl" in capsys.readouterr().err
    run_folder(tmp_path, rows)
    (run / "config.yaml").write_text("agent: {horizon: [1, 2]}\n")
    assert critic_lag.main([str(run)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("not a run's config (no number at agent.horizon)") and "\n" not in err
    (run / "config.yaml").unlink()
    assert critic_lag.main([str(run)]) == 2
    assert "no config.yaml" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        critic_lag.main([str(run), "--every", "0"])
    assert "must be a positive number of env steps, not 0" in capsys.readouterr().err
