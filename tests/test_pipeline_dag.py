"""The Snakemake DAG, by dry runs (no training): a figure target pulls in only the runs
it shows; a half-written run is not taken for a finished one; the SLURM profile plans
the paper study with GPUs for training."""
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
SNAKEMAKE = Path(sys.executable).parent / "snakemake"


def dry_run(workdir, *args, profile="quick", extra=()):
    cmd = [str(SNAKEMAKE), "-s", str(REPO / "Snakefile"), "-d", str(workdir), "-n", *args,
           "--config", f"profile={profile}", *extra]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=REPO)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return result.stdout + result.stderr


def planned(text):
    """rule name -> list of its jobs' outputs, from a dry run's log."""
    jobs = {}
    for rule, outputs in re.findall(r"^(?:local)?rule (\S+):\n(?:    .*\n)*?    output: (.*)$", text, re.M):
        jobs.setdefault(rule, []).append(outputs.removesuffix(" (update)"))   # the flag, shown
    return jobs


def test_one_figure_needs_only_its_runs(tmp_path):
    jobs = planned(dry_run(tmp_path, "results/figures/iou-vs-return.png"))
    assert set(jobs) == {"collect_mask_examples", "fit_mask_model", "train", "figure_iou_vs_return"}
    trained = sorted(o.split("/")[3] for o in jobs["train"])
    # quick profile: the figure shows sd-gt and sd-approx@segformer-5 on 2 tasks x 2 seeds
    assert trained == ["sd-approx@segformer-5"] * 4 + ["sd-gt"] * 4
    assert not any("/dreamer/" in o for o in jobs["train"])


def test_tables_target_trains_every_run_of_the_study(tmp_path):
    jobs = planned(dry_run(tmp_path, "tables"))
    assert len(jobs["train"]) == 2 * 3 * 2
    assert {"aggregate", "table_final_dmc", "mask_quality", "evaluate_mask_source"} <= set(jobs)
    assert not any(rule.startswith("figure_") for rule in jobs)


def test_half_written_run_is_rerun(tmp_path):
    run = tmp_path / "results/runs/dmc-cartpole-swingup/dreamer/seed0"
    (run / "ckpt").mkdir(parents=True)
    (run / "eval.jsonl").write_text('{"step": 0, "return_mean": 1.0}\n')   # no `done` yet
    done = tmp_path / "results/runs/dmc-cartpole-swingup/dreamer/seed1/done"
    done.parent.mkdir(parents=True)
    done.write_text("{}\n")
    text = dry_run(tmp_path, str((run / "done").relative_to(tmp_path)), str(done.relative_to(tmp_path)))
    outputs = planned(text).get("train", [])
    assert outputs == ["results/runs/dmc-cartpole-swingup/dreamer/seed0/done"]


def test_study_videos_reach_every_command_that_builds_a_distracted_env(tmp_path):
    """`videos: DIR` (a study's top-level key, here from --config): every run's run.yaml,
    the mask examples and evaluations, and the random baseline get the folder; unset,
    none of them names one (run.yaml as before the key existed)."""
    folder = tmp_path / "kinetics"
    (folder / "train").mkdir(parents=True)
    with_videos = dry_run(tmp_path / "a", "-p", "tables", profile="smoke", extra=[f"videos={folder}"])
    commands = [line for line in with_videos.splitlines() if "sd.cli masks examples" in line
                or "sd.cli masks eval" in line or "random/evaluate.py" in line]
    assert {"examples", "eval", "random"} <= {("examples" if "examples" in c else "eval" if "masks eval" in c
                                               else "random") for c in commands}
    assert all(f"--videos {folder}" in c for c in commands), commands
    # each printed training command holds its run.yaml text (several lines) before the mv
    n_runs = with_videos.count("run.yaml.tmp && mv")
    assert n_runs > 0 and with_videos.count(f"\nvideos: {folder}\n") == n_runs
    without = dry_run(tmp_path / "b", "-p", "tables", profile="smoke")
    assert "--videos" not in without and "videos: " not in without
    # clean-env runs draw no video: their run.yaml stays as it was, so a finished one stays valid
    runs = "results/cheetah-sd/runs/dmc-cheetah-run"
    text = dry_run(tmp_path / "c", "-p", f"{runs}/dreamer/seed0/done", f"{runs}/dreamer-star/seed0/done",
                   f"{runs}/tdmpc2-star/seed0/done", profile="cheetah-sd", extra=[f"videos={folder}"])
    blocks = text.split("run.yaml.tmp && mv")[:-1]        # each training command's run.yaml text
    assert len(blocks) == 3
    assert sorted(("method: dreamer\n" in b[-2000:], f"videos: {folder}" in b[-2000:]) for b in blocks) == \
        [(False, False), (False, False), (True, True)]
    # a folder that is not there stops the pipeline at once, in one line
    bad = subprocess.run([str(SNAKEMAKE), "-s", str(REPO / "Snakefile"), "-d", str(tmp_path), "-n",
                          "tables", "--config", "profile=smoke", f"videos={tmp_path / 'nope'}"],
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode != 0
    assert f"study config error: videos='{tmp_path / 'nope'}': no such folder" in bad.stderr


def test_run_outside_the_study_is_refused(tmp_path):
    cmd = [str(SNAKEMAKE), "-s", str(REPO / "Snakefile"), "-d", str(tmp_path), "-n",
           "results/runs/dmc-walker-run/dreamer/seed0/done"]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert result.returncode != 0
    assert "is not a run of study profile 'quick'" in result.stdout + result.stderr
    assert result.stderr.strip().splitlines()[-1].startswith("error: results/runs/dmc-walker-run/dreamer/seed0 ")
    assert "Traceback" not in result.stdout + result.stderr          # one line, not Snakemake's block


@pytest.mark.parametrize("target, message", [
    ("results/figures/dmc-curvs.png", "results/figures/dmc-curvs.png: not an output of study profile "
     "'quick'; valid: figures/dmc-curves.{png,pdf}, "),
    ("results/smoke/figures/dmc-curves.png", "results/smoke/figures/dmc-curves.png: an output of another "
     "study profile (this one is 'quick', results in results/); add --config profile=smoke"),
    ("results/runs/dmc-cheetah-run/tia-star/seed0/done", "tia-star: a method of baselines/tia/, which "
     "study profile 'quick' does not enable; add tia to `baselines:` in configs/study/quick.yaml"),
])
def test_an_output_the_study_does_not_make_names_the_ones_it_does(tmp_path, target, message):
    cmd = [str(SNAKEMAKE), "-s", str(REPO / "Snakefile"), "-d", str(tmp_path), "-n", target]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert result.returncode != 0
    assert result.stderr.strip().splitlines()[-1].startswith("error: " + message)   # one line, last
    assert "Traceback" not in result.stdout + result.stderr


def test_an_absolute_target_is_told_its_relative_name(tmp_path):
    # Snakemake matches targets against the rules' relative outputs, so an absolute path to
    # a real output would otherwise be "not under this study's results folder"
    target = tmp_path / "results" / "figures" / "dmc-curves.png"
    cmd = [str(SNAKEMAKE), "-s", str(REPO / "Snakefile"), "-d", str(tmp_path), "-n", str(target)]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert result.returncode != 0
    last = result.stderr.strip().splitlines()[-1]
    assert last.startswith(f"error: {target}: an absolute path; ") and last.endswith(
        ": ask for results/figures/dmc-curves.png"), last
    assert "Traceback" not in result.stdout + result.stderr


@pytest.mark.skipif(shutil.which("sbatch") is not None, reason="checks planning off a cluster")
def test_slurm_profile_plans_the_paper_study(tmp_path):
    # A dry run does not start the SLURM executor, so it needs no sbatch/sinfo/sacct:
    # this runs on a machine without SLURM (skipped where sbatch exists, to never submit).
    text = dry_run(tmp_path, "all", profile="paper", extra=["--profile", str(REPO / "profiles/slurm")])
    jobs = planned(text)
    assert len(jobs["train"]) == 460
    train_resources = re.findall(r"^rule train:\n(?:    .*\n)*?    resources: (.*)$", text, re.M)
    assert train_resources and all("gpu=1" in r and "slurm_partition=gpu" in r for r in train_resources)
    for rule in ("baseline_dreamerpro", "baseline_repo", "baseline_tia", "baseline_tdmpc2"):
        found = re.findall(rf"^rule {rule}:\n(?:    .*\n)*?    resources: (.*)$", text, re.M)
        assert found and all("gpu=1" in r and "runtime=4320" in r for r in found), rule
    table_resources = re.findall(r"^rule table_ablation:\n(?:    .*\n)*?    resources: (.*)$", text, re.M)
    assert table_resources and "slurm_partition=cpu" in table_resources[0] and "gpu" not in table_resources[0]
    assert "figure_selective_vs_naive" in jobs and "figure_metaworld_sparse" in jobs


def test_metaworld_easy_plans_the_pilot_study_and_its_success_tables(tmp_path):
    """Issue 34's profile: Dreamer* on the three easy tasks (the pilot), the distracted
    coffee-button and drawer-close study with SegFormer-10 fitted once per task, RePo, the
    sparse variant, the random floor on both study tasks, and a success-rate table beside
    the return table."""
    jobs = planned(dry_run(tmp_path, "tables", "figures", profile="metaworld-easy"))
    runs = "results/metaworld-easy/runs"
    trained = sorted(o.removeprefix(f"{runs}/").removesuffix("/done") for o in jobs["train"])
    assert trained == sorted([
        *(f"metaworld-{t}/dreamer-star/seed0" for t in ("coffee-button", "drawer-close", "handle-press")),
        *(f"metaworld-{t}/dreamer-star/seed1" for t in ("coffee-button", "drawer-close")),
        *(f"metaworld-{t}/{m}/seed{s}" for t in ("coffee-button", "drawer-close")
          for m in ("dreamer", "sd-gt", "sd-approx@segformer-10") for s in (0, 1)),
        *(f"metaworld-coffee-button-sparse/{m}/seed{s}" for m in ("dreamer", "sd-gt") for s in (0, 1))])
    assert sorted(jobs["fit_mask_model"]) == [
        f"results/metaworld-easy/masks/metaworld-{t}/segformer-10/seed0/model.json"
        for t in ("coffee-button", "drawer-close")]
    assert len(jobs["baseline_repo"]) == 2
    assert sorted(o.removeprefix(f"{runs}/").removesuffix("/done") for o in jobs["baseline_random"]) == [
        f"metaworld-{t}/random/seed{s}" for t in ("coffee-button", "drawer-close") for s in (0, 1)]
    assert {"table_final", "table_success", "figure_curves", "figure_success_curves"} <= set(jobs)


def test_metaworld_easy_runs_coffee_button_at_its_own_ratio_and_says_so_under_tables():
    """coffee-button's Dreamer* did not learn at train ratio 64 (the pilot), drawer-close's
    did: every coffee-button run (the four methods, RePo, the sparse variant) shares one
    higher ratio, so they stay comparable with each other, and the tables' budget lines
    name each experiment's ratio."""
    from analysis.study import load_study

    study = load_study({"profile": "metaworld-easy"})
    ratios = {}
    for (task, method, seed), run in study.runs.items():
        ratios.setdefault(task.removesuffix("-sparse"), set()).add(run.settings.train_ratio)
    assert ratios["metaworld/drawer-close"] == {64.0} == ratios["metaworld/handle-press"]
    (coffee,) = ratios["metaworld/coffee-button"]
    assert coffee > 64
    lines = study.budget_lines(["pilot", "easy", "easy-coffee", "repo", "sparse"])
    assert [re.search(r"train ratio (\d+)", line).group(1) for line in lines] == \
        ["64", "64", f"{coffee:g}", f"{coffee:g}", f"{coffee:g}"]
