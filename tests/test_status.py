"""`sd status`: a study's runs read from their folders -- finished, running, stopped, not
started -- with the last evaluation, the speed and the time left."""
import json
import os
import time

from analysis.status import format_status, study_status
from analysis.study import load_study
from sd.cli import main


def _write_run(folder, steps_done, fps, evals, done=False, age_s=0.0):
    folder.mkdir(parents=True)
    rows = [{"step": s, "fps": fps, "ups": 0.7} for s in range(100, steps_done + 1, 100)]
    (folder / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (folder / "eval.jsonl").write_text("".join(json.dumps({"step": s, "return_mean": r}) + "\n"
                                               for s, r in evals))
    if done:
        (folder / "done").write_text("{}")
    stamp = time.time() - age_s
    for name in ("metrics.jsonl", "eval.jsonl"):
        os.utime(folder / name, (stamp, stamp))


def test_status_of_a_study_in_progress(tmp_path, capsys):
    study = load_study({"profile": "smoke"})          # 400 env steps per run
    runs = list(study.runs.values())
    finished, running, stopped = runs[0], runs[1], runs[2]
    _write_run(tmp_path / finished.dir, 400, 50.0, [(0, 5.0), (200, 7.0), (400, 9.5)], done=True)
    _write_run(tmp_path / running.dir, 200, 10.0, [(0, 4.0), (200, 6.0)])
    _write_run(tmp_path / stopped.dir, 300, 20.0, [(0, 3.0)], age_s=3600)
    (tmp_path / runs[3].dir).mkdir(parents=True)       # a folder, nothing logged yet

    status = study_status(study, tmp_path)
    by_key = {(r["task"], r["method"], r["seed"]): r for r in status["runs"]}
    assert [r["method"] for r in status["runs"]] == [r.method for r in runs]   # config order
    f, r, s = by_key[finished.key], by_key[running.key], by_key[stopped.key]
    assert f["state"] == "finished" and f["eta_s"] == 0.0 and f["last_eval"] == {"step": 400, "return": 9.5}
    assert r["state"] == "running" and r["step"] == 200 and r["eta_s"] == 200 / 10.0
    assert s["state"] == "stopped" and s["step"] == 300 and s["eta_s"] == 100 / 20.0
    assert by_key[runs[3].key]["state"] == "not started"
    assert status["counts"] == {"finished": 1, "running": 1, "stopped": 1, "not started": len(runs) - 3}
    # the rest at the median measured speed (20 env steps/s): 20 + 5 s, and 400 / 20 s per new run
    assert abs(status["core_hours_left"] * 3600 - (20 + 5 + (len(runs) - 3) * 400 / 20.0)) < 1e-6
    fits = study.mask_fits()
    assert len(status["mask_models"]) == len(fits) and not any(m["fitted"] for m in status["mask_models"])

    text = format_status(status)
    lines = text.splitlines()
    assert lines[0].startswith("study smoke (") and "state" in lines[1] and "left" in lines[1]
    assert any("finished" in line and "9.5 @ 400" in line and "400 / 400" in line for line in lines)
    assert any("stopped" in line and "300 / 400" in line and "0:00" in line for line in lines)
    assert f"{len(runs)} runs: 1 finished, 1 running, 1 stopped" in text
    assert f"mask models: 0 of {len(fits)} fitted" in text and "core-hours" in text

    out = tmp_path / "status.json"
    assert main(["status", "--profile", "smoke", "--root", str(tmp_path), "--json", str(out)]) == 0
    assert "1 finished, 1 running, 1 stopped" in capsys.readouterr().out
    assert json.loads(out.read_text())["counts"]["finished"] == 1


def test_status_of_an_unknown_profile_is_one_line(capsys):
    assert main(["status", "--profile", "no-such-study"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no-such-study" in err[0] and "smoke" in err[0]
