"""`sd restore`: a study's finished runs put back from their committed small files, only
when they show they are the study's runs; nothing overwritten, nothing half-made, every
run and source folder accounted for. (The smoke pipeline test restores real runs and
checks that Snakemake then trains nothing and draws the same table.)"""
import hashlib
import json
from pathlib import Path

import pytest
import yaml

from analysis.restore import restore
from analysis.status import format_status, study_status
from analysis.study import load_study
from sd.agent import rundir
from sd.agent.config import make_config, to_dict
from sd.cli import main

STUDY = load_study({"profile": "smoke"})
DREAMER = STUDY.runs[("dmc/cartpole-swingup", "dreamer", 0)]
SD_APPROX = STUDY.runs[("dmc/cartpole-swingup", "sd-approx@segformer-2", 0)]
RANDOM = STUDY.runs[("dmc/cartpole-swingup", "random", 0)]
DREAMERPRO = STUDY.runs[("dmc/cartpole-swingup", "dreamerpro", 0)]
SMOKE_RUN = yaml.safe_load((Path(__file__).resolve().parent.parent / "configs/study/smoke.yaml")
                           .read_text())["run"]


def smoke_run_yaml(run) -> dict:
    """The run.yaml the smoke profile's `run:` block gives a run, written out here from the
    profile file (its `set:` keys at the top level), not by the study loader."""
    values = {"task": run.task, "method": run.method, "seed": run.seed}
    values.update({k: v for k, v in SMOKE_RUN.items() if k != "set"})
    values.update(SMOKE_RUN["set"])
    return values


def source_folder(src_root: Path, run) -> Path:
    folder = src_root / Path(run.dir).relative_to(Path(STUDY.results) / "runs")
    folder.mkdir(parents=True)
    return folder


def write_evals(folder: Path, last: int, step=lambda s: s) -> None:
    (folder / "eval.jsonl").write_text("".join(json.dumps({"step": step(s), "return_mean": s / 100})
                                               + "\n" for s in range(0, last + 1, 100)))


def committed(src_root: Path, run, *, config_changes=None, last_eval=None, config=True,
              digest="0123456789abcdef") -> Path:
    """A run folder as docs/results keeps it: config.yaml as `sd train` resolves the run's
    run.yaml (make_config), with method_spec beside it as a run writes it; eval.jsonl every
    100 env steps up to `last_eval`; a metrics row."""
    folder = source_folder(src_root, run)
    run_yaml = folder.parent / f"{folder.name}.run.yaml"
    run_yaml.write_text(yaml.safe_dump(smoke_run_yaml(run)))
    cfg = to_dict(make_config(config_file=str(run_yaml)))
    run_yaml.unlink()
    for key, value in (config_changes or {}).items():
        cfg[key] = value
    if run.mask_model_dir:
        cfg["mask_model"], cfg["mask_model_digest"] = run.mask_model_dir, digest
    if config:
        (folder / "config.yaml").write_text(yaml.safe_dump({**cfg, "method_spec": {"name": run.method}}))
    write_evals(folder, run.settings.steps if last_eval is None else last_eval)
    (folder / "metrics.jsonl").write_text(json.dumps({"step": 100, "fps": 9.0}) + "\n")
    return folder


def outcome(outcomes, run):
    (found,) = [o for o in outcomes if o.run == run.dir]
    return found


def test_a_run_of_the_studys_config_is_restored_with_run_yaml_and_done(tmp_path):
    src, root = tmp_path / "committed", tmp_path / "work"
    root.mkdir()
    folder = committed(src, DREAMER)
    stray = src / "dmc-walker-run" / "dreamer" / "seed0"      # none of the study's runs
    stray.mkdir(parents=True)
    (stray / "eval.jsonl").write_text('{"step": 0, "return_mean": 1.0}\n')
    outcomes, strays = restore(STUDY, [src], root)
    assert outcome(outcomes, DREAMER).state == "restored"
    dest = root / DREAMER.dir
    for name in ("eval.jsonl", "metrics.jsonl", "config.yaml"):
        assert (dest / name).read_bytes() == (folder / name).read_bytes()
    done = json.loads((dest / "done").read_text())
    assert done["restored_from"] == str(folder.resolve()) and done["steps"] == 400 and done["evals"] == 5
    assert done["final_return_mean"] == 4.0
    assert yaml.safe_load((dest / "run.yaml").read_text())["steps"] == 400
    assert not list(dest.parent.glob("*.restoring"))               # renamed into place
    assert strays == [str(stray)]
    # every other run of the study is reported, not dropped
    assert len(outcomes) == len(STUDY.runs)
    assert {o.state for o in outcomes if o.run != DREAMER.dir} == {"not found"}
    # `sd status` counts it finished and says it was restored (it holds no checkpoint)
    status = study_status(STUDY, root)
    (row,) = [r for r in status["runs"] if r["dir"] == DREAMER.dir]
    assert row["state"] == "finished" and row["restored"] and status["counts"]["finished"] == 1
    assert any("finished (restored)" in line and "400 / 400" in line
               for line in format_status(status).splitlines())
    # a second restore leaves the finished folder alone
    again, _ = restore(STUDY, [src], root)
    assert outcome(again, DREAMER).state == "already there"


def test_a_longer_run_restores_and_sd_train_then_reuses_it(tmp_path):
    committed(tmp_path / "src", DREAMER, last_eval=800, config_changes={"steps": 800, "ckpt_every": 50})
    outcomes, _ = restore(STUDY, [tmp_path / "src"], tmp_path)
    assert outcome(outcomes, DREAMER).state == "restored"
    run_yaml = tmp_path / DREAMER.dir / "run.yaml"          # what the pipeline's rerun would ask
    rundir.check_reusable(tmp_path / DREAMER.dir, make_config(config_file=str(run_yaml)))


def test_the_first_source_that_passes_is_restored_and_a_leftover_temp_folder_is_replaced(tmp_path, monkeypatch):
    committed(tmp_path / "a", DREAMER, config=False)
    good = committed(tmp_path / "b", DREAMER)
    leftover = (tmp_path / DREAMER.dir).with_name("seed0.restoring")   # an interrupted restore
    leftover.mkdir(parents=True)
    (leftover / "eval.jsonl").write_text("junk\n")
    monkeypatch.chdir(tmp_path)
    outcomes, _ = restore(STUDY, [Path("a"), Path("b")], Path("."))
    found = outcome(outcomes, DREAMER)
    assert found.state == "restored" and "a/dmc-cartpole-swingup/dreamer/seed0: no config.yaml" in found.detail
    assert json.loads((tmp_path / DREAMER.dir / "done").read_text())["restored_from"] == str(good.resolve())
    assert (tmp_path / DREAMER.dir / "eval.jsonl").read_bytes() == (good / "eval.jsonl").read_bytes()
    assert not leftover.exists()


def test_a_policy_baseline_is_compared_on_the_keys_it_records(tmp_path):
    # the layout of sd.agent.policy_baseline's config.yaml: its flags, no training settings
    recorded = {"baseline": "random", "task": RANDOM.task, "seed": 0, "steps": 400, "eval_every": 200,
                "eval_episodes": 2, "render_quality": "fast", "videos": None, "episode_limit": 100,
                "out": "elsewhere"}
    for root, changes, state in (("ok", {}, "restored"), ("other", {"eval_episodes": 3}, "refused"),
                                 ("seed", {"seed": 1}, "refused")):
        folder = source_folder(tmp_path / root, RANDOM)
        (folder / "config.yaml").write_text(yaml.safe_dump({**recorded, **changes}))
        write_evals(folder, 400)
        outcomes, _ = restore(STUDY, [tmp_path / root], tmp_path / f"dest-{root}")
        found = outcome(outcomes, RANDOM)
        assert found.state == state, found.detail
    assert "eval_episodes: 3 -> 2" in outcome(restore(STUDY, [tmp_path / "other"], tmp_path / "x")[0], RANDOM).detail


CHEETAH = load_study({"profile": "cheetah-sd"})
CHEETAH_DREAMERPRO = CHEETAH.runs[("dmc/cheetah-run", "dreamerpro", 0)]
# the config.yaml a real `sd train` of this run recorded (committed; its evaluations stop
# at 56k, so the tests below write their own up to the budget)
RECORDED_DREAMERPRO = (Path(__file__).resolve().parent.parent
                       / "docs/results/cheetah-sd/dmc-cheetah-run/dreamerpro/seed0/config.yaml")


@pytest.mark.parametrize("prototypes, state", [(None, "restored"), (7, "refused")])
def test_a_core_baselines_own_hyperparameters_are_compared(tmp_path, prototypes, state):
    # a core baseline's recorded config holds every hyperparameter and loss scale its build
    # filled in: the real one restores as it is, one with a changed hyperparameter does not
    cfg = yaml.safe_load(RECORDED_DREAMERPRO.read_text())
    if prototypes is not None:
        assert cfg["baseline"]["prototypes"] != prototypes
        cfg["baseline"]["prototypes"] = prototypes
    folder = tmp_path / "src" / Path(CHEETAH_DREAMERPRO.dir).relative_to(Path(CHEETAH.results) / "runs")
    folder.mkdir(parents=True)
    (folder / "config.yaml").write_text(yaml.safe_dump(cfg))
    write_evals(folder, CHEETAH_DREAMERPRO.settings.steps)
    found = outcome(restore(CHEETAH, [tmp_path / "src"], tmp_path)[0], CHEETAH_DREAMERPRO)
    assert found.state == state, found.detail
    if prototypes is not None:
        assert f"baseline.prototypes: {prototypes} -> 2500" in found.detail, found.detail
    else:
        done = json.loads((tmp_path / CHEETAH_DREAMERPRO.dir / "done").read_text())
        assert done["steps"] == CHEETAH_DREAMERPRO.settings.steps


@pytest.mark.parametrize("kwargs, says", [
    (dict(config_changes={"train_ratio": 32.0}), "another config than the study's (train_ratio: 32.0 -> "),
    (dict(last_eval=200), "its evaluations stop at 200 env steps, short of the study's 400"),
    (dict(config=False), "no config.yaml"),
    (dict(config_changes={"mask_model": "some/model"}), "mask_model: 'some/model' -> None"),
])
def test_a_run_that_is_not_the_studys_is_refused(tmp_path, kwargs, says):
    committed(tmp_path / "src", DREAMER, **kwargs)
    outcomes, _ = restore(STUDY, [tmp_path / "src"], tmp_path)
    found = outcome(outcomes, DREAMER)
    assert found.state == "refused" and says in found.detail, found.detail
    assert not (tmp_path / DREAMER.dir).exists()


def test_a_started_run_is_not_overwritten_and_a_dry_run_writes_nothing(tmp_path):
    committed(tmp_path / "src", DREAMER)
    started = tmp_path / DREAMER.dir
    started.mkdir(parents=True)
    (started / "eval.jsonl").write_text('{"step": 0, "return_mean": 9.0}\n')
    outcomes, _ = restore(STUDY, [tmp_path / "src"], tmp_path)
    assert outcome(outcomes, DREAMER).state == "refused"
    assert (started / "eval.jsonl").read_text() == '{"step": 0, "return_mean": 9.0}\n'
    assert not (started / "done").exists()
    other = tmp_path / "other"
    other.mkdir()
    outcomes, _ = restore(STUDY, [tmp_path / "src"], other, dry_run=True)
    assert outcome(outcomes, DREAMER).state == "would restore" and not (other / "results").exists()


def test_a_mask_model_run_needs_the_fit_it_was_trained_on(tmp_path):
    committed(tmp_path / "src", SD_APPROX)
    outcomes, _ = restore(STUDY, [tmp_path / "src"], tmp_path)
    assert "(the fit with model.json digest 0123456789abcdef) is not here" in outcome(outcomes, SD_APPROX).detail
    model = tmp_path / SD_APPROX.mask_model_dir
    model.mkdir(parents=True)
    (model / "model.json").write_text(json.dumps({"name": "segformer-2", "kind": "segformer"}))
    outcomes, _ = restore(STUDY, [tmp_path / "src"], tmp_path)
    found = outcome(outcomes, SD_APPROX)
    assert found.state == "refused" and "trained on another fit" in found.detail, found.detail
    assert "digest 0123456789abcdef" in found.detail
    # the fit it was trained on: model.json's digest (a SHA-1 prefix) is the one it recorded
    digest = hashlib.sha1((model / "model.json").read_bytes()).hexdigest()[:16]
    committed(tmp_path / "src2", SD_APPROX, digest=digest)
    outcomes, _ = restore(STUDY, [tmp_path / "src2"], tmp_path)
    assert outcome(outcomes, SD_APPROX).state == "restored"


def test_an_evaluation_log_with_a_bad_step_is_refused_in_a_line(tmp_path):
    folder = committed(tmp_path / "src", DREAMER)
    write_evals(folder, 400, step=lambda s: None if s == 200 else s)
    found = outcome(restore(STUDY, [tmp_path / "src"], tmp_path)[0], DREAMER)
    assert found.state == "refused" and "not a whole number" in found.detail


def test_the_command_reports_in_lines_and_a_missing_source_is_one_line(tmp_path, capsys):
    committed(tmp_path / "src", DREAMER)
    assert main(["restore", "--profile", "smoke", str(tmp_path / "src"), "--root", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert f"restored: {DREAMER.dir} -- from {tmp_path / 'src'}" in out
    assert out.strip().splitlines()[-1].startswith(f"1 restored, {len(STUDY.runs) - 1} not found of")
    assert main(["restore", "--profile", "smoke", str(tmp_path / "nowhere"), "--root", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nowhere: no such folder" in err[0]
