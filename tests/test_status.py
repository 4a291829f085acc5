"""`sd status`: a study's runs read from their folders -- finished, to extend, running,
stopped, damaged, not started -- with the last evaluation, the speed and the time left."""
import json
import os
import time

from analysis.status import format_status, study_status
from analysis.study import load_study
from sd.cli import main


def _write_run(folder, steps_done, fps, evals, done=False, age_s=0.0, metrics=True):
    folder.mkdir(parents=True)
    if metrics:
        rows = [{"step": s, "fps": fps, "ups": 0.7} for s in range(100, steps_done + 1, 100)]
        rows.append({"step": steps_done, "train/return": 1.0})       # an episode row: no fps
        (folder / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (folder / "eval.jsonl").write_text("".join(json.dumps({"step": s, "return_mean": r}) + "\n"
                                               for s, r in evals))
    if done:
        (folder / "done").write_text("{}")
    _age(folder, age_s)


def _age(folder, age_s):
    stamp = time.time() - age_s
    for path in folder.iterdir():
        os.utime(path, (stamp, stamp))


def test_status_of_a_study_in_progress(tmp_path, capsys):
    study = load_study({"profile": "smoke"})          # 400 env steps per run
    runs = list(study.runs.values())
    by_method = {}
    for r in runs:
        by_method.setdefault(r.method, []).append(r)
    dreamer0, dreamer1 = by_method["dreamer"]
    sd_gt0, sd_gt1 = by_method["sd-gt"]
    random0 = by_method["random"][0]
    _write_run(tmp_path / dreamer0.dir, 400, 50.0, [(0, 5.0), (200, 7.0), (400, 9.5)], done=True)
    _write_run(tmp_path / dreamer1.dir, 200, 10.0, [(0, 4.0), (200, 6.0)])             # running
    _write_run(tmp_path / sd_gt0.dir, 300, 20.0, [(0, 3.0)], age_s=3600)               # stopped
    (tmp_path / sd_gt1.dir).mkdir(parents=True)                                        # a start killed
    (tmp_path / sd_gt1.dir / "train.log").write_text("== 2026-12-25T10:00:00+00:00: snakemake job\n")
    _age(tmp_path / sd_gt1.dir, 3600)                                                  # before a row
    _write_run(tmp_path / random0.dir, 0, None, [(0, 6.0), (200, 6.5)], metrics=False, done=True)  # below budget

    status = study_status(study, tmp_path)
    got = {(r["method"], r["seed"]): r for r in status["runs"]}
    assert [r["method"] for r in status["runs"]] == [r.method for r in runs]   # config order
    f, r, s = got[("dreamer", 0)], got[("dreamer", 1)], got[("sd-gt", 0)]
    assert f["state"] == "finished" and f["left"] == 0 and f["last_eval"] == {"step": 400, "return": 9.5}
    assert r["state"] == "running" and r["step"] == 200 and r["eta_s"] == 200 / 10.0
    assert s["state"] == "stopped" and s["step"] == 300 and s["env_steps_per_s"] == 20.0   # last row with fps
    assert s["eta_s"] == 100 / 20.0
    assert got[("sd-gt", 1)]["state"] == "stopped" and got[("sd-gt", 1)]["step"] == 0
    rnd = got[("random", 0)]
    assert rnd["state"] == "to extend" and rnd["step"] == 200 and rnd["left"] == 200 and rnd["eta_s"] is None
    assert status["counts"] == {"finished": 1, "to extend": 1, "running": 1, "stopped": 2, "failed": 0,
                                "damaged": 0, "not started": len(runs) - 5}
    # time left: each run at its own speed, else at its method's median (sd-gt seed 1 at 20),
    # and a method that has measured none (random, the baselines, SD-approx) is counted apart
    measured = {"dreamer", "sd-gt"}
    assert abs(status["run_hours_left"] * 3600 - (200 / 10.0 + 100 / 20.0 + 400 / 20.0)) < 1e-6
    assert status["runs_without_speed"] == sum(1 for run in runs if run.method not in measured)
    fits = study.mask_fits()
    assert len(status["mask_models"]) == len(fits) and not any(m["fitted"] for m in status["mask_models"])

    text = format_status(status)
    lines = text.splitlines()
    assert lines[0].startswith("study smoke (") and "state" in lines[1] and "left" in lines[1]
    assert any("finished" in line and "9.5 @ 400" in line and "400 / 400" in line for line in lines)
    assert any("running" in line and "200 / 400" in line and line.rstrip().endswith("0:00") for line in lines)
    assert any("to extend" in line and "6.5 @ 200" in line and line.rstrip().endswith("?") for line in lines)
    assert f"{len(runs)} runs: 1 finished, 1 running, 2 stopped" in text and "1 to extend" in text
    assert f"mask models: 0 of {len(fits)} fitted" in text and "run-hours" in text

    # a log that does not parse before its last line: damaged, not silently empty
    metrics = tmp_path / sd_gt0.dir / "metrics.jsonl"
    metrics.write_text("{not json\n" + metrics.read_text())
    assert next(x for x in study_status(study, tmp_path)["runs"]
                if (x["method"], x["seed"]) == ("sd-gt", 0))["state"] == "damaged"

    out = tmp_path / "status.json"
    assert main(["status", "--profile", "smoke", "--root", str(tmp_path), "--json", str(out)]) == 0
    assert "1 finished, 1 running" in capsys.readouterr().out
    assert json.loads(out.read_text())["counts"]["damaged"] == 1


def test_status_of_an_unknown_profile_is_one_line(capsys):
    assert main(["status", "--profile", "no-such-study"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no-such-study" in err[0] and "smoke" in err[0]


def test_status_of_a_missing_root_is_one_line(tmp_path, capsys):
    # not "nothing started": a misspelt --root must not read as a study not begun
    assert main(["status", "--profile", "smoke", "--root", str(tmp_path / "nope")]) == 2
    assert capsys.readouterr().err == f"sd: error: --root {tmp_path / 'nope'}: no such folder\n"


BAR = "dreamer dmc/cheetah-run s0:  40%|####      | 12000/30000 [21:57<32:55,  9.11step/s]"


def test_how_the_last_attempt_ended_is_read_from_train_log_at_once(tmp_path, capsys):
    """A run that says it stopped or failed is so at once (no --stale wait), from its last
    attempt only: an earlier attempt's error or stop does not count once a new one runs."""
    study = load_study({"profile": "smoke"})
    runs = list(study.runs.values())
    attempt = "== 2026-12-25T10:00:00+00:00: snakemake job, log x.log\n"
    logs = {
        # the run's own stop message after its progress bar (carriage returns, then a newline)
        "stopped": attempt + BAR + "\r" + BAR + "\nsd: stopped by SIGTERM at env step 12,000 "
                   "(checkpoint written; rerun the same command to resume)\n",
        "error": attempt + "sd: error: --set agent.horizon=abc: not a number\n",
        "traceback": attempt + BAR + "\nTraceback (most recent call last):\n  File \"x.py\", line 1, in <module>\n"
                     "    main()\nRuntimeError: CUDA out of memory\n",
        # failed, then resumed: the new attempt's bar is last, so it runs (written just now)
        "resumed": attempt + "sd: error: disk full\n" + attempt + BAR + "\r" + BAR,
        # a caught warning's traceback in the middle, training went on: running
        "went on": attempt + "Traceback (most recent call last):\nValueError: logged and caught\n" + BAR,
    }
    for run, text in zip(runs, logs.values()):
        _write_run(tmp_path / run.dir, 200, 10.0, [(0, 4.0)])      # logs written just now
        (tmp_path / run.dir / "train.log").write_text(text)
    got = {name: r for name, r in zip(logs, study_status(study, tmp_path)["runs"])}
    assert {n: r["state"] for n, r in got.items()} == {
        "stopped": "stopped", "error": "failed", "traceback": "failed", "resumed": "running",
        "went on": "running"}
    assert got["error"]["error"] == "sd: error: --set agent.horizon=abc: not a number"
    assert got["traceback"]["error"] == "RuntimeError: CUDA out of memory"
    assert got["stopped"]["error"] is None and got["stopped"]["eta_s"] == 200 / 10.0

    text = format_status(study_status(study, tmp_path))
    assert "2 failed (below)" in text and "1 stopped" in text
    assert f"failed: {runs[1].dir}: sd: error: --set agent.horizon=abc: not a number" in text.splitlines()
    assert f"failed: {runs[2].dir}: RuntimeError: CUDA out of memory" in text.splitlines()


def test_last_attempt_end_reads_the_exit_line_and_the_message_before_it(tmp_path):
    """train_shell's end line (`== <time>: exit N`) says the attempt ended and with what
    status; the message before it says how. Logs without an end line (older jobs, a run
    still going) are read from their last lines, without taking a caught traceback or a
    later log line for the end."""
    from analysis.status import last_attempt_end

    start = "\n== 2026-12-25T10:00:00+00:00: snakemake job, log x.log\n"
    end = "== 2026-12-25T11:00:00+00:00: exit {}\n"
    frames = 'Traceback (most recent call last):\n  File "x.py", line 3, in <module>\n    load()\n'
    stop = "sd: stopped by SIGTERM at env step 12,000 (checkpoint written; rerun the same command to resume)"
    logs = {
        "argparse": (start + "usage: sd train [-h] ...\nsd train: error: unrecognized arguments: --foo\n"
                     + end.format(2), ("failed", "sd train: error: unrecognized arguments: --foo")),
        "baseline prog": (start + "baselines/repo/train.py: error: --steps: not a number\n" + end.format(2),
                          ("failed", "baselines/repo/train.py: error: --steps: not a number")),
        "multi-line exception": (
            start + BAR + "\n" + frames + "RuntimeError: Error(s) in loading state_dict for WorldModel:\n"
            '\tMissing key(s) in state_dict: "enc.w".\n' + end.format(1),
            ("failed", "RuntimeError: Error(s) in loading state_dict for WorldModel:")),
        "multi-line exception, no end line": (
            start + frames + "RuntimeError: Error(s) in loading:\n\tMissing key(s).\n",
            ("failed", "RuntimeError: Error(s) in loading:")),
        "stop message, then the end": (
            start + BAR + "\nSIGTERM: stopping at the end of this episode\n" + BAR + "\r" + BAR + "\n"
            + stop + "\n" + end.format(143), ("stopped", stop)),
        "second Ctrl-C": (start + BAR + "\nsd: interrupted\n" + end.format(130), ("stopped", "sd: interrupted")),
        "SIGKILL, no word": (start + BAR + "\r" + BAR + "\n" + end.format(137),
                             ("stopped", "exit status 137 (SIGKILL)")),
        "segfault": (start + BAR + "\n" + end.format(139), ("failed", "exit status 139 (SIGSEGV)")),
        "plain status 1": (start + "something went wrong\n" + end.format(1), ("failed", "exit status 1")),
        "finished": (start + "trained 200 steps\n" + end.format(0), (None, None)),
        # running: a caught traceback earlier, then the run's own stop notice while it
        # finishes its episode (no end line yet)
        "caught, then the stop notice": (
            start + frames + "ValueError: caught\n" + BAR + "\nSIGTERM: stopping at the end of this episode\n",
            (None, None)),
        # a killed attempt's bar has no newline: the next start line is glued to it, and the
        # killed attempt's traceback is not the new attempt's
        "glued start": (start + frames + "ValueError: old\n" + BAR + "\r" + BAR
                        + start.lstrip("\n") + BAR + "\r" + BAR, (None, None)),
        "an old failed attempt, then a new one going": (
            start + "sd: error: disk full\n" + end.format(2) + start + BAR, (None, None)),
    }
    for name, (text, want) in logs.items():
        path = tmp_path / f"{name}.log"
        path.write_text(text)
        assert last_attempt_end(path) == want, name
    assert last_attempt_end(tmp_path / "absent.log") == (None, None)
