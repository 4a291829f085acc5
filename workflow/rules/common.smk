# Helpers shared by the rule modules: wildcard constraints and run look-ups.
import re

from sd.methods import method_names

# Runs of the study by their on-disk path components (task slug, method, seed).
RUNS_BY_PATH = {(paths.task_slug(r.task), r.method, r.seed): r for r in study.runs.values()}

# `{method}` of the generic `train` rule: a method of configs/methods.yaml, optionally
# with @SPEC. Baselines' own rules match their literal name, so no rule is ambiguous.
SD_METHOD_REGEX = "(?:" + "|".join(map(re.escape, method_names())) + r")(?:@[a-z0-9_.\-]+)?"


wildcard_constraints:
    task=r"[a-z0-9]+-[a-z0-9][a-z0-9\-]*",
    seed=r"[0-9]+",
    n=r"[0-9]+",


def study_run(wildcards, method=None):
    """The study's Run for a {task}/{method}/seed{seed} path (a clear error otherwise).
    Baseline rules, whose method is literal in their output, pass it as `method`."""
    key = (wildcards.task, method or wildcards.method, int(wildcards.seed))
    if key not in RUNS_BY_PATH:
        raise UserError(
            f"{RESULTS}/runs/{key[0]}/{key[1]}/seed{key[2]} is not a run of study profile "
            f"{study.profile!r}; add it to an experiment in configs/study/{study.profile}.yaml"
        )
    return RUNS_BY_PATH[key]


def run_settings(wildcards, method=None) -> dict:
    """Settings of a run (steps, eval_every, eval_episodes, size, render_quality, set, ...);
    baseline rules call run_settings(wildcards, "<name>")."""
    return dict(study_run(wildcards, method).settings)


def baseline_file(name, filename) -> str:
    """Path of a file in baselines/<name>/ (for a baseline rule's shell command). A fixed
    path, unlike workflow.source_path(), whose cache path changes every invocation and
    would make Snakemake rerun the rule for "changed params"."""
    return os.path.join(workflow.basedir, "baselines", name, filename)


def train_cli_args(run) -> str:
    """The `sd train` flags of a run (everything but --out / --mask-model)."""
    s = run.settings
    args = [
        f"--task {run.task}", f"--method {run.method}", f"--seed {run.seed}",
        f"--steps {s['steps']}", f"--size {s['size']}", f"--eval-every {s['eval_every']}",
        f"--eval-episodes {s['eval_episodes']}", f"--train-ratio {s['train_ratio']:g}",
        f"--render-quality {s['render_quality']}",
    ]
    if s.get("device"):
        args.append(f"--device {s['device']}")
    if s.get("prefill") is not None:
        args.append(f"--prefill {s['prefill']}")
    for key, value in (s.get("set") or {}).items():
        args.append(f"--set {key}={value}")
    return " ".join(args)
