"""`sd restore`: a study's finished runs put back from their committed small files, only
when they show they are the study's runs; nothing overwritten, nothing half-made, every
run and source folder accounted for. (The smoke pipeline test restores real runs and
checks that Snakemake then trains nothing and draws the same table.)"""
import json
from pathlib import Path

import pytest
import yaml

from analysis.restore import restore
from analysis.study import load_study
from sd.agent.config import make_config, to_dict
from sd.cli import main

STUDY = load_study({"profile": "smoke"})
DREAMER = STUDY.runs[("dmc/cartpole-swingup", "dreamer", 0)]
SD_APPROX = STUDY.runs[("dmc/cartpole-swingup", "sd-approx@segformer-2", 0)]


def committed(src_root: Path, run, *, steps=None, config_changes=None, last_eval=None,
              config=True) -> Path:
    """A run folder as docs/results keeps it: config.yaml as `sd train` resolves the run's
    run.yaml (make_config), with method_spec beside it as a run writes it; eval.jsonl every
    100 env steps up to `last_eval`; a metrics row."""
    folder = src_root / Path(run.dir).relative_to(Path(STUDY.results) / "runs")
    folder.mkdir(parents=True)
    run_yaml = folder.parent / f"{folder.name}.run.yaml"
    run_yaml.write_text(yaml.safe_dump(STUDY.train_config(run)))
    cfg = to_dict(make_config(config_file=str(run_yaml)))
    run_yaml.unlink()
    if steps is not None:
        cfg["steps"] = steps
    for key, value in (config_changes or {}).items():
        cfg[key] = value
    if run.mask_model_dir:
        cfg["mask_model"], cfg["mask_model_digest"] = run.mask_model_dir, "0123456789abcdef"
    if config:
        (folder / "config.yaml").write_text(yaml.safe_dump({**cfg, "method_spec": {"name": run.method}}))
    last = run.settings.steps if last_eval is None else last_eval
    (folder / "eval.jsonl").write_text("".join(json.dumps({"step": s, "return_mean": s / 100})
                                               + "\n" for s in range(0, last + 1, 100)))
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
    assert done["restored_from"] == str(folder) and done["steps"] == 400 and done["evals"] == 5
    assert done["final_return_mean"] == 4.0
    assert yaml.safe_load((dest / "run.yaml").read_text())["steps"] == 400
    assert not list(dest.parent.glob("*.restoring"))               # renamed into place
    assert strays == [str(stray)]
    # every other run of the study is reported, not dropped
    assert len(outcomes) == len(STUDY.runs)
    assert {o.state for o in outcomes if o.run != DREAMER.dir} == {"not found"}
    # a second restore leaves the finished folder alone
    again, _ = restore(STUDY, [src], root)
    assert outcome(again, DREAMER).state == "already there"


def test_a_longer_run_restores_and_a_resumable_change_does_not_matter(tmp_path):
    committed(tmp_path / "src", DREAMER, steps=800, last_eval=800, config_changes={"ckpt_every": 50})
    outcomes, _ = restore(STUDY, [tmp_path / "src"], tmp_path)
    assert outcome(outcomes, DREAMER).state == "restored"


@pytest.mark.parametrize("kwargs, says", [
    (dict(config_changes={"train_ratio": 32.0}), "another config than the study's (train_ratio: 32.0 -> "),
    (dict(last_eval=200), "its evaluations stop at 200 env steps, short of the study's 400"),
    (dict(config=False), "no config.yaml"),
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
    assert "is not fitted here: fit it first" in outcome(outcomes, SD_APPROX).detail
    model = tmp_path / SD_APPROX.mask_model_dir
    model.mkdir(parents=True)
    (model / "model.json").write_text(json.dumps({"name": "segformer-2", "kind": "segformer"}))
    outcomes, _ = restore(STUDY, [tmp_path / "src"], tmp_path)
    found = outcome(outcomes, SD_APPROX)
    assert found.state == "refused" and "trained on another fit" in found.detail, found.detail
    assert "digest 0123456789abcdef" in found.detail


def test_the_command_reports_in_lines_and_a_missing_source_is_one_line(tmp_path, capsys):
    committed(tmp_path / "src", DREAMER)
    assert main(["restore", "--profile", "smoke", str(tmp_path / "src"), "--root", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert f"restored: {DREAMER.dir} -- from {tmp_path / 'src'}" in out
    assert out.strip().splitlines()[-1].startswith(f"1 restored, {len(STUDY.runs) - 1} not found of")
    assert main(["restore", "--profile", "smoke", str(tmp_path / "nowhere"), "--root", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nowhere: no such folder" in err[0]
