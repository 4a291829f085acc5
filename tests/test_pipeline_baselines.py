"""Adding a baseline as a rule (baselines/README.md): a throwaway folder under baselines/
with a rules.smk and its code, enabled by listing it in the study, appears in the DAG and
its runs reach the tables, with no edit anywhere else."""
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parent.parent
SNAKEMAKE = Path(sys.executable).parent / "snakemake"
WORKFLOW_PARTS = ("Snakefile", "workflow", "configs", "analysis", "baselines", "profiles")

RULES = '''
# A throwaway baseline for the tests: "trains" by writing a constant return per seed.
THROWAWAY_RUN = baseline_file("throwaway", "fake_run.py")


rule baseline_throwaway:
    output:
        done=update(RESULTS + "/runs/{task}/throwaway/seed{seed}/" + rundir.DONE),  # train_shell
    log:
        RESULTS + "/logs/train/{task}/throwaway/seed{seed}.log",
    params:
        run_yaml=lambda wc: run_yaml_text(wc, "throwaway"),
        out=lambda wc, output: os.path.dirname(output.done),
    threads: 1
    shell:
        train_shell("{PYTHON} {THROWAWAY_RUN}")
'''
FAKE_RUN = '''
import argparse, json, os, sys
from pathlib import Path
import yaml
parser = argparse.ArgumentParser()
parser.add_argument("--config"), parser.add_argument("--threads"), parser.add_argument("--out")
args = parser.parse_args()
cfg, out = yaml.safe_load(Path(args.config).read_text()), Path(args.out)
steps, every, seed = cfg["steps"], cfg["eval_every"], cfg["seed"]
if steps > 100_000:
    sys.exit(f"throwaway: refusing {steps} steps")
rows = [{"step": s, "return_mean": 42.0 + seed, "returns": [42.0 + seed]} for s in range(0, steps + 1, every)]
(out / "eval.jsonl").write_text("".join(json.dumps(r) + "\\n" for r in rows))
tmp = out / ".done.tmp"
tmp.write_text(json.dumps({"evaluations": len(rows)}))
os.replace(tmp, out / "done")
print(f"trained seed {seed} for {steps} steps")
'''


@pytest.fixture
def workflow_copy(tmp_path):
    """The workflow's files in a temporary folder, plus baselines/throwaway/."""
    repo = tmp_path / "repo"
    for part in WORKFLOW_PARTS:
        src = REPO / part
        if src.is_dir():
            shutil.copytree(src, repo / part, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            repo.mkdir(exist_ok=True)
            shutil.copy(src, repo / part)
    folder = repo / "baselines" / "throwaway"
    folder.mkdir()
    (folder / "rules.smk").write_text(textwrap.dedent(RULES))
    (folder / "fake_run.py").write_text(textwrap.dedent(FAKE_RUN))
    (folder / "baseline.yaml").write_text("methods:\n  throwaway:\n    label: Throwaway BL\n")
    study = tmp_path / "study.yaml"
    study.write_text(yaml.safe_dump({
        "profile": "smoke", "baselines": ["throwaway"],
        "experiments": {"b": {"tasks": ["dmc/cartpole-swingup"], "methods": ["throwaway"]}},
        "tables": {"b": {"title": "Throwaway baseline", "experiments": ["b"]}}, "figures": {}}))
    return repo, study


def snakemake(repo, study, *args, ok=True):
    work = repo.parent / "work"
    work.mkdir(exist_ok=True)
    result = subprocess.run([str(SNAKEMAKE), "-s", str(repo / "Snakefile"), "-d", str(work),
                             "--configfile", str(study), *args],
                            capture_output=True, text=True, timeout=300)
    assert (result.returncode == 0) == ok, result.stdout[-3000:] + result.stderr[-3000:]
    return work, result.stdout + result.stderr


def test_throwaway_baseline_appears_in_the_dag(workflow_copy):
    repo, study = workflow_copy
    _, text = snakemake(repo, study, "-n", "tables")
    assert text.count("rule baseline_throwaway:") == 2           # seeds 0 and 1
    # the smoke profile keeps its own results root
    assert "results/smoke/runs/dmc-cartpole-swingup/throwaway/seed1/done" in text
    assert "rule train:" not in text


def test_unlisted_baseline_folder_is_not_used(workflow_copy):
    repo, study = workflow_copy
    config = yaml.safe_load(study.read_text())
    config.update(baselines=[], experiments={"b": {"tasks": ["dmc/cartpole-swingup"], "methods": ["throwaway"]}})
    study.write_text(yaml.safe_dump(config))
    result = subprocess.run([str(SNAKEMAKE), "-s", str(repo / "Snakefile"), "-d", str(repo.parent),
                             "-n", "--configfile", str(study)], capture_output=True, text=True, timeout=300)
    assert result.returncode != 0
    assert ("experiments.b.methods: method 'throwaway' is the baseline baselines/throwaway/: "
            "add throwaway to the study's `baselines:` list") in result.stderr


@pytest.mark.slow
def test_throwaway_baseline_reaches_the_table(workflow_copy):
    repo, study = workflow_copy
    work, _ = snakemake(repo, study, "-j2", "tables")
    md = (work / "results/smoke/tables/b.md").read_text()
    # seeds 0 and 1 return 42 and 43: mean 42.5, SEM 0.5
    assert "| Cartpole Swingup | **42.5 ± 0.5** |" in md
    assert "Throwaway BL" in md.splitlines()[2]           # the copy's own baseline.yaml labels it
    smoke = yaml.safe_load((repo / "configs/study/smoke.yaml").read_text())
    run = work / "results/smoke/runs/dmc-cartpole-swingup/throwaway/seed1"
    log = work / "results/smoke/logs/train/dmc-cartpole-swingup/throwaway/seed1.log"
    assert log.read_text() == f"trained seed 1 for {smoke['run']['steps']} steps\n"
    # an update of the suite that edits a rule's command does not rerun (start over) the
    # runs it finished (profiles/default: no `code` rerun trigger) ...
    rules = repo / "baselines/throwaway/rules.smk"
    rules.write_text(rules.read_text().replace("{PYTHON} {THROWAWAY_RUN}", "{PYTHON} -u {THROWAWAY_RUN}"))
    assert "Nothing to be done" in snakemake(repo, study, "-n", "tables")[1]
    # ... while a changed budget (a param) does
    config = yaml.safe_load(study.read_text())
    config["run"] = {**smoke["run"], "steps": 200_000}
    study.write_text(yaml.safe_dump(config))
    _, text = snakemake(repo, study, "-n", "tables")
    assert text.count("rule baseline_throwaway:") == 2 and "Params have changed" in text
    # train_shell: the run folder's train.log keeps every attempt between a dated line and
    # one with its exit status, where Snakemake's log holds the last; a failing command fails
    # the job (through the tee)
    snakemake(repo, study, "-j1", "--keep-going", "tables", ok=False)
    text = (run / "train.log").read_text()
    attempts = re.findall(r"^== \S+: snakemake job, log [^\n]*\n(.*?)^== \S+: exit (\d+)$", text, re.M | re.S)
    assert len(attempts) == 2 and text.count("== ") == 4, text
    assert attempts[0][0].endswith(f"trained seed 1 for {smoke['run']['steps']} steps\n") and attempts[0][1] == "0"
    assert attempts[1] == ("throwaway: refusing 200000 steps\n", "1")      # sys.exit(message): status 1
    assert log.read_text() == "throwaway: refusing 200000 steps\n"
    assert (run / "done").exists()                   # update(): restored after the failure


def _dry_run(args, env):
    return subprocess.run([str(SNAKEMAKE), "-n", "-j1", *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=600)


def test_learn_check_schedules_the_peer_and_names_its_missing_checkout(tmp_path):
    """The learn-check profile runs dreamerv3-torch as a baseline: with
    $SD_PEER_DREAMERV3_TORCH pointing at a checkout its runs are in the DAG with the study's
    budget; without one the study warns up front and only those jobs fail, with one line
    saying what to set (the other runs can go on)."""
    import os

    env = {**os.environ, "MUJOCO_GL": "egl"}
    env.pop("SD_PEER_DREAMERV3_TORCH", None)
    args = ["tables", "--config", "profile=learn-check", "-p"]
    missing = _dry_run(args, env)
    assert missing.returncode == 0, missing.stderr[-2000:]
    assert "warning: dreamerv3-torch runs need a checkout" in missing.stderr
    assert "SD_PEER_DREAMERV3_TORCH" in missing.stderr and "rule train:" in missing.stdout
    job = subprocess.run([sys.executable, str(REPO / "baselines" / "dreamerv3-torch" / "driver.py"), "--repo", "",
                          "--out", str(tmp_path / "run")], capture_output=True, text=True, timeout=120)
    assert job.returncode == 2 and len(job.stderr.strip().splitlines()) == 1, job.stderr
    assert "--repo (none given): not a dreamerv3-torch checkout" in job.stderr and "SD_PEER_DREAMERV3_TORCH" in job.stderr
    checkout = tmp_path / "dreamerv3-torch"
    checkout.mkdir()
    (checkout / "dreamer.py").write_text("# stand-in\n")
    env["SD_PEER_DREAMERV3_TORCH"] = str(checkout)
    ok = _dry_run(args, env)
    assert ok.returncode == 0, ok.stdout[-2000:] + ok.stderr[-2000:]
    out = ok.stdout
    assert out.count("rule baseline_dreamerv3_torch:") == 2           # two seeds
    # the checkout is read in the job's shell, not a param: a param that changed (the
    # variable unset, the checkout moved) would make Snakemake rerun finished peer runs
    assert 'baselines/dreamerv3-torch/driver.py --repo "${SD_PEER_DREAMERV3_TORCH:-}"' in out
    assert str(checkout) not in out
    assert "--size cpu --steps 160000 --eval-every 8000 --eval-episodes 10 --train-ratio 64" in out
    assert "--set agent.batch_length=32" in out


def _study_with(tmp_path, meta: str, methods, tasks):
    from analysis.study import load_study
    folder = tmp_path / "mybl"
    folder.mkdir()
    (folder / "rules.smk").write_text("# rules would go here\n")
    (folder / "baseline.yaml").write_text(meta)
    return load_study({"profile": "smoke", "baselines": ["mybl"],
                       "experiments": {"b": {"tasks": tasks, "methods": methods}},
                       "tables": {"b": {"title": "T", "experiments": ["b"]}}, "figures": {}},
                      baselines_dir=tmp_path)


def test_baseline_yaml_names_a_clean_env_variant_and_limits_suites(tmp_path):
    meta = "suites: [dmc]\nmethods:\n  mybl: {label: My BL}\n  mybl-star: {label: My BL*}\n"
    study = _study_with(tmp_path, meta, ["mybl", "mybl-star", "dreamer"], ["dmc/cartpole-swingup"])
    runs = {r.method: r for r in study.runs.values()}
    assert runs["mybl-star"].baseline and runs["mybl"].baseline and not runs["dreamer"].baseline


def test_baseline_on_a_suite_it_does_not_support_is_one_line(tmp_path):
    from sd.errors import UserError
    meta = "suites: [dmc]\nmethods:\n  mybl: {label: My BL}\n"
    with pytest.raises(UserError) as err:
        _study_with(tmp_path, meta, ["mybl"], ["dmc/cartpole-swingup", "metaworld/drawer-open"])
    message = str(err.value)
    assert "\n" not in message and "'mybl' does not run on metaworld/drawer-open" in message
    assert "supports dmc" in message


def test_a_variant_the_baseline_yaml_does_not_name_is_unknown(tmp_path):
    from sd.errors import UserError
    with pytest.raises(UserError, match="mybl-star.*valid.*mybl"):
        _study_with(tmp_path, "methods:\n  mybl: {label: My BL}\n", ["mybl-star"], ["dmc/cartpole-swingup"])


@pytest.mark.parametrize("rules, message", [
    ("# nothing here yet\n", "error: baselines/throwaway/rules.smk defines no rule baseline_throwaway"),
    (RULES.replace('"/runs/{task}/throwaway/seed{seed}/" + rundir.DONE', '"/runs/{task}/throwaway/seed{seed}/finished"'),
     "error: rule baseline_throwaway in baselines/throwaway/rules.smk must output "
     "results/smoke/runs/{task}/<method>/seed{seed}/done; it outputs "
     "results/smoke/runs/{task}/throwaway/seed{seed}/finished"),
])
def test_a_baseline_folder_that_breaks_the_rule_contract_stops_the_study_in_one_line(workflow_copy, rules, message):
    """A rules.smk without baseline_NAME, or one whose rule does not make the run's done,
    would leave the baseline's runs, its aggregate and its tables out of the plan."""
    repo, study = workflow_copy
    (repo / "baselines/throwaway/rules.smk").write_text(textwrap.dedent(rules))
    _, text = snakemake(repo, study, "-n", "tables", ok=False)
    assert message in text and "Traceback" not in text
