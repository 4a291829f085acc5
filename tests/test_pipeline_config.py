"""Study configs (configs/study/*.yaml): every profile loads and says what it should; a typo
in a task, method, key or value fails at once with one line naming it and the valid ones."""
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from analysis.study import PROFILES_DIR, load_study
from sd.errors import UserError

REPO = Path(__file__).resolve().parent.parent
SNAKEMAKE = Path(sys.executable).parent / "snakemake"

DMC = ["dmc/cartpole-swingup", "dmc/cartpole-swingup-sparse", "dmc/cheetah-run",
       "dmc/hopper-stand", "dmc/reacher-easy", "dmc/walker-run"]
PAPER_DMC_METHODS = ["dreamer", "dreamer-star", "sd-gt", "sd-approx@persam-1",
                     "sd-approx@segformer-5", "sd-approx@segformer-10", "as-input@persam-1",
                     "naive-l2@persam-1", "no-sg@persam-1", "dreamerpro", "repo", "tia", "tdmpc2"]


def test_paper_profile_is_the_papers_study():
    study = load_study({"profile": "paper"})
    run = study.config["run"]
    assert (run["size"], run["steps"], run["render_quality"], run["eval_episodes"]) == ("s", 1_000_000, "default", 10)
    assert study.config["seeds"] == [0, 1, 2, 3]
    dmc = study.experiments["dmc"]
    assert dmc["tasks"] == DMC and dmc["methods"] == PAPER_DMC_METHODS
    budgets = {r.task: r.settings.steps for r in study.runs.values() if r.task.startswith("metaworld/")}
    for name, steps in [("coffee-button", 30_000), ("drawer-close", 30_000), ("handle-press", 30_000),
                        ("button-press-topdown", 100_000), ("door-open", 1_000_000),
                        ("drawer-open", 1_000_000)]:
        assert budgets[f"metaworld/{name}"] == budgets[f"metaworld/{name}-sparse"] == steps
    prior = {r.method for r in study.runs.values() if "prior-knowledge" in r.experiments}
    assert prior == {"sd-gt", "sd-gt-ground"}
    assert study.tables["ablation"].methods == ("sd-approx@persam-1", "as-input@persam-1", "naive-l2@persam-1")
    assert study.tables["no-sg"].methods == ("sd-approx@persam-1", "no-sg@persam-1")
    assert {"precision-recall", "noise-sweep", "test-iou-vs-return", "qualitative", "curves",
            "iou-vs-return"} <= {f.kind for f in study.figures.values()}
    # sd-gt on cheetah is in the main and the prior-knowledge experiment: one run, not two
    cheetah = study.runs[("dmc/cheetah-run", "sd-gt", 0)]
    assert cheetah.experiments == ("dmc", "prior-knowledge", "mask-noise")
    # the baselines: all four on DMC, DreamerPro, RePo and TD-MPC2 (not TIA, as in the paper)
    # on Meta-World
    assert study.baselines == ["dreamerpro", "repo", "tia", "tdmpc2"]
    mw_baselines = {r.method for r in study.runs.values() if r.task.startswith("metaworld/") and r.baseline}
    assert mw_baselines == {"dreamerpro", "repo", "tdmpc2"}
    assert len(study.runs) == 6 * 13 * 4 + 4 + 12 * 7 * 4 + 2 * 6 * 4


def test_every_profile_loads():
    from analysis.study import profile_names

    for name in profile_names():            # a malformed or invalid profile fails here, named
        study = load_study({"profile": name})
        assert study.runs and study.config["results"].startswith("results"), name
    outside = load_study({"profile": "learn-check", "results": "/work/studies/learn-check"})  # absolute
    assert outside.runs[("dmc/cheetah-run", "random", 0)].done.startswith("/work/studies/learn-check/runs/")
    tdmpc2 = load_study({"profile": "cheetah-sd"}).runs[("dmc/cheetah-run", "tdmpc2", 0)]
    assert tdmpc2.settings.overrides["keep_checkpoint"] is True and tdmpc2.settings.overrides["baseline.utd"] == 0.125


def test_quick_and_smoke_profiles():
    quick = load_study({})                          # no profile named: quick
    assert quick.profile == "quick" and quick.config["seeds"] == [0, 1]
    assert quick.experiments["dmc"]["methods"] == ["dreamer", "sd-gt", "sd-approx@segformer-5"]
    assert quick.mask_fits() == [("dmc/cartpole-swingup", "segformer", 5, 0),
                                 ("dmc/reacher-easy", "segformer", 5, 0)]
    smoke = load_study({"profile": "smoke"})
    assert smoke.baselines == ["random", "dreamerpro", "repo", "tia", "tdmpc2"]
    assert smoke.runs[("dmc/cartpole-swingup", "random", 1)].baseline
    assert all(smoke.runs[("dmc/cartpole-swingup", b, 0)].baseline for b in ("dreamerpro", "repo", "tia", "tdmpc2"))
    kinds = {r.mask.kind for r in smoke.runs.values() if r.mask}
    assert kinds == {"segformer", "corrupt"}        # a fitted mask model and a corrupted source
    assert smoke.analysis.final_fraction == 0.1   # schema default filled in
    # each profile keeps its own results root: smoke's finished runs are not quick's
    assert quick.results == "results" and smoke.results == "results/smoke"
    assert quick.runs[("dmc/cartpole-swingup", "dreamer", 0)].dir == "results/runs/dmc-cartpole-swingup/dreamer/seed0"
    assert smoke.runs[("dmc/cartpole-swingup", "dreamer", 0)].dir.startswith("results/smoke/runs/")
    assert smoke.mask_eval_csv("dmc/cartpole-swingup", "segformer-1", 0).startswith("results/smoke/masks/")


def test_command_line_keys_override_the_profile():
    study = load_study({"profile": "quick", "seeds": [3]})
    assert {r.seed for r in study.runs.values()} == {3}
    assert load_study({"profile": "quick", "masks": {"seed": "run"}}).runs[
        ("dmc/reacher-easy", "sd-approx@segformer-5", 1)].mask_model_dir.endswith("segformer-5/seed1")


def test_command_line_lists_get_their_numbers_typed():
    """`snakemake --config 'seeds=[2,3]'` hands the study ['2', '3'] (Snakemake reads a list
    with YAML's BaseLoader); the study reads them as the seeds 2 and 3, as it would from a
    --configfile, and leaves names as names."""
    from snakemake.cli import parse_config

    config = {"profile": "quick", **parse_config(["seeds=[2,3]"])}
    assert config["seeds"] == ["2", "3"]            # what Snakemake passes on
    study = load_study(config)
    assert {r.seed for r in study.runs.values()} == {2, 3}
    override = parse_config(["experiments={dmc: {tasks: [dmc/cheetah-run], methods: [dreamer], "
                             "run: {steps: 500, eval_every: 250}}}"])
    study = load_study({"profile": "quick", **override, "tables": {}, "figures": {}})
    assert {(r.settings.steps, r.settings.eval_every) for r in study.runs.values()} == {(500, 250)}
    assert {r.task for r in study.runs.values()} == {"dmc/cheetah-run"}


def exp(**experiment):
    return {"profile": "quick", "experiments": {"dmc": {"tasks": ["dmc/cheetah-run"], "methods": ["dreamer"], **experiment}}}


@pytest.mark.parametrize("config, message", [
    ({"profile": "quik"}, "unknown study profile 'quik'; valid: cartpole-sd, cheetah-sd, learn-check, learn-check-r256, metaworld-easy, paper, quick, smoke"),
    (exp(tasks=["dmc/cheetah-runn"]), "experiments.dmc.tasks: unknown task 'dmc/cheetah-runn'; valid: dmc/cartpole-swingup,"),
    (exp(methods=["sd-aprox"]), "experiments.dmc.methods: unknown method 'sd-aprox'; valid: as-input, dreamer,"),
    (exp(methods=["tia-star"]), "experiments.dmc.methods: method 'tia-star' is the baseline baselines/tia/: "
                                "add tia to the study's `baselines:` list"),
    (exp(methods=["sd-gt@persam-1"]), "'sd-gt@persam-1' is not valid"),
    (exp(methods=["sd-approx@persam-2"]), "PerSAM is one-shot"),
    (exp(methods=["sd-approx@sam-1"]), "unknown mask model 'sam-1'"),
    (exp(run={"stepz": 10}), "at experiments.dmc.run: unknown key 'stepz'; valid: device, eval_episodes, eval_every,"),
    (exp(run={"size": "xl"}), "at experiments.dmc.run.size: bad value 'xl'; valid: tiny, cpu, xs, s, m"),
    ({"profile": "quick", "seedz": [0]}, "at top level: unknown key 'seedz'; valid: analysis, baselines,"),
    ({"profile": "quick", "seeds": [0, "one"]}, "at seeds.1: 'one' is not of type 'integer'"),
    ({"profile": "quick", "masks": {"seed": "runs"}}, "at masks.seed: bad value 'runs'; valid: integer >= 0 or 'run'"),
    ({"profile": "quick", "results": "/tmp/my study"}, "at results: bad folder '/tmp/my study': use letters, digits,"),
    ({"profile": "quick", "baselines": ["tim"]}, "unknown baseline 'tim'; valid (folders under baselines/ with a rules.smk): dreamerpro, dreamerv3-torch, random, repo, "),
    ({"profile": "quick", "figures": {"x": {"kind": "curve", "experiments": ["dmc"]}}},
     "at figures.x.kind: bad value 'curve'; valid: curves, train-vs-test, iou-vs-return,"),
    ({"profile": "quick", "figures": {"x": {"kind": "curves", "experiments": ["dmc"], "reference": "dreamerv4"}}},
     "at figures.x.reference: bad value 'dreamerv4'; valid: dreamerv3, tdmpc2-pixels"),
    ({"profile": "quick", "figures": {"x": {"kind": "curves", "experiments": ["dmc"],
                                            "reference": ["dreamerv3", "tdmpc"]}}},
     "at figures.x.reference.1: bad value 'tdmpc'; valid: dreamerv3, tdmpc2-pixels"),
    ({"profile": "quick", "figures": {"x": {"kind": "curves", "experiments": ["dmc"],
                                            "reference": ["dreamerv3", "dreamerv3"]}}},
     "at figures.x.reference: ['dreamerv3', 'dreamerv3'] has non-unique elements"),
    ({"profile": "quick", "figures": {"x": {"kind": "curves", "experiments": ["dmcc"]}}},
     "at figures.x.experiments: unknown experiment 'dmcc'; valid: dmc"),
    ({"profile": "quick", "tables": {"t": {"title": "t", "experiments": ["dmc"], "methods": ["no-sg@persam-1"]}}},
     "at tables.t.methods: 'no-sg@persam-1' is not in its experiments; valid:"),
    ({"profile": "quick", "experiments": {"a": {"tasks": ["dmc/cheetah-run"], "methods": ["dreamer"]},
                                          "b": {"tasks": ["dmc/cheetah-run"], "methods": ["dreamer"], "run": {"steps": 5}}},
      "tables": {}, "figures": {}},
     "run dmc/cheetah-run dreamer seed 0 is in experiments a and b with different settings (steps)"),
])
def test_bad_configs_fail_with_one_line(config, message):
    with pytest.raises(UserError) as info:
        load_study(config)
    text = str(info.value)
    assert message in text
    assert "\n" not in text


def test_snakemake_stops_with_the_one_line(tmp_path):
    bad = tmp_path / "typo.yaml"
    bad.write_text(yaml.safe_dump({"profile": "quick", "experiments": {
        "dmc": {"tasks": ["dmc/walker-runn"], "methods": ["dreamer"]}}}))
    result = subprocess.run([str(SNAKEMAKE), "-s", str(REPO / "Snakefile"), "-d", str(tmp_path),
                             "-n", "--configfile", str(bad)], capture_output=True, text=True, timeout=120)
    assert result.returncode != 0
    lines = result.stderr.strip().splitlines()
    assert lines[-1].startswith("study config error: configs/study/quick.yaml with --config/--configfile keys experiments: "
                                "at experiments.dmc.tasks: unknown task 'dmc/walker-runn'; valid: ")
    assert "Traceback" not in result.stderr


def test_budget_lines_name_the_overrides_that_change_results():
    """Under every table: each experiment's budget with its result-changing `set` keys
    (TD-MPC2's utd, the batch) and prefill, not its checkpointing; videos when set."""
    study = load_study({"profile": "cheetah-sd"})
    claim, tdmpc2 = study.budget_lines(["claim", "tdmpc2"])
    assert claim.startswith("claim: 80,000 env steps per run, model size cpu, train ratio 64")
    assert "prefill 2,500" in claim and "agent.batch_length=32" in claim and "utd" not in claim
    assert "prefill 5,000" in tdmpc2 and "baseline.utd=0.125" in tdmpc2
    assert not any(k in claim + tdmpc2 for k in ("ckpt_every", "keep_checkpoint", "videos"))
    kinetics = load_study({"profile": "cheetah-sd", "videos": "data/kinetics"})
    assert kinetics.budget_lines(["claim"])[0].endswith("videos data/kinetics, seeds 0, 1")


def test_the_loader_types_the_settings_once():
    """Run, table, figure and analysis settings are typed by the loader (analysis.settings):
    an experiment's `run:` over the study's, the `set:` block as overrides, the training
    config in run.yaml's key order, and the plain entries the rules hand the scripts."""
    from analysis.settings import FigureSettings, RunSettings, TableSettings

    study = load_study({"profile": "cheetah-sd"})
    run = study.runs["dmc/cheetah-run", "tia", 0]
    assert isinstance(run.settings, RunSettings)
    assert run.settings.steps == 40_000 and run.settings.train_ratio == 64.0     # TIA's own budget
    assert study.run_settings("claim").steps == 80_000
    config = run.settings.train_config(run.task, run.method, run.seed)
    assert list(config)[:9] == ["task", "method", "seed", "steps", "size", "eval_every",
                                "eval_episodes", "train_ratio", "render_quality"]
    assert config["agent.batch_length"] == 32 and config["prefill"] == 2500
    assert RunSettings.from_dict(run.settings.as_dict()) == run.settings
    table = study.tables["final"]
    assert isinstance(table, TableSettings) and table.kind == "final" and table.score == "return"
    assert TableSettings.from_dict("final", table.as_params()) == table
    assert study.output_methods(table)[:2] == list(study.experiments[table.experiments[0]]["methods"])[:2]
    for name, figure in study.figures.items():
        assert isinstance(figure, FigureSettings) and FigureSettings.from_dict(name, figure.as_params()) == figure
    assert study.analysis.bootstrap_reps == 2000


@pytest.mark.parametrize("profile", sorted(p.stem for p in PROFILES_DIR.glob("*.yaml")))
def test_the_scripts_get_each_entry_as_the_study_file_has_it(profile):
    """Snakemake reruns a finished job whose params' repr changed: the entries the analysis
    rules hand their scripts are the study file's own, key order included."""
    study = load_study({"profile": profile})
    for kind in ("tables", "figures"):
        for name, settings in getattr(study, kind).items():
            assert repr(settings.as_params()) == repr(study.config[kind][name]), (kind, name)
    assert repr(study.analysis.as_params()) == repr(study.config["analysis"])


def test_a_malformed_baseline_folder_the_study_does_not_enable_stops_it_in_one_line(tmp_path):
    bad = tmp_path / "broken"
    bad.mkdir()
    (bad / "rules.smk").write_text("")
    (bad / "baseline.yaml").write_text("suites: dmc\n")
    with pytest.raises(UserError) as exc:
        load_study({"profile": "quick"}, baselines_dir=tmp_path)
    text = str(exc.value)
    assert text.startswith("configs/study/quick.yaml: ") and "broken/baseline.yaml: suites must be a list" in text
    assert "\n" not in text
