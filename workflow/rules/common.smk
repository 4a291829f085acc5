# Helpers shared by the rule modules: wildcard constraints and run look-ups.
import re

from sd.methods import method_names

# Runs of the study by their on-disk path components (task slug, method, seed).
RUNS_BY_PATH = {(paths.task_slug(r.task), r.method, r.seed): r for r in study.runs.values()}

# `{method}` of the generic `train` rule: a method of configs/methods.yaml, optionally
# with @SPEC. Baselines' own rules match their literal name, so no rule is ambiguous. Keep
# it so: the input functions of `train`, the baseline rules and the fallbacks
# (`baseline_not_enabled`, `unknown_output`) end the whole call (stop_with) for a target the
# study does not have, where Snakemake would have tried another rule for the same file.
SD_METHOD_REGEX = "(?:" + "|".join(map(re.escape, method_names())) + r")(?:@[a-z0-9_.\-]+)?"


wildcard_constraints:
    task=r"[a-z0-9]+-[a-z0-9][a-z0-9\-]*",
    seed=r"[0-9]+",
    n=r"[0-9]+",


def stop_with(message: str):
    """End the whole Snakemake call with one line, `error: MESSAGE` (exit status 1), from
    an input function that finds a target the study does not have. A UserError raised there
    would be printed inside Snakemake's InputFunctionException block, with a traceback."""
    sys.exit(f"error: {message}")


def check_baseline_rule(name: str) -> None:
    """baselines/NAME/rules.smk must define `rule baseline_NAME` (a `-` of the folder's name
    is `_` in the rule's: sd.baselines.Baseline.rule_name) whose output is the run folder's
    done, RESULTS/runs/{task}/<method>/seed{seed}/done (baselines/README.md)."""
    from sd.baselines import load_baseline

    where, rule_name = f"baselines/{name}/rules.smk", load_baseline(name, study.baselines_dir).rule_name
    if not workflow.is_rule(rule_name):
        sys.exit(f"error: {where} defines no rule {rule_name}; a baseline folder's rules.smk "
                 f"must (baselines/README.md)")
    from snakemake.io import strip_wildcard_constraints

    outputs = [strip_wildcard_constraints(str(o)) for o in workflow.get_rule(rule_name).output]
    expected = RESULTS + "/runs/{task}/"
    if not any(o.startswith(expected) and o.endswith("/seed{seed}/" + rundir.DONE) for o in outputs):
        sys.exit(f"error: rule {rule_name} in {where} must output "
                 f"{expected}<method>/seed{{seed}}/{rundir.DONE}; it outputs "
                 f"{', '.join(outputs) or 'nothing'}")


def baseline_method_regex(name: str) -> str:
    """The `{method}` wildcard constraint of baselines/NAME's rule: the method names its
    baseline.yaml lists (e.g. `dreamerpro|dreamerpro-star`)."""
    from sd.baselines import load_baseline

    return load_baseline(name, study.baselines_dir).method_regex


def study_run(wildcards, method=None):
    """The study's StudyRun for a {task}/{method}/seed{seed} path (a clear error otherwise).
    Baseline rules, whose method is literal in their output, pass it as `method`."""
    key = (wildcards.task, method or wildcards.method, int(wildcards.seed))
    if key not in RUNS_BY_PATH:
        stop_with(
            f"{RESULTS}/runs/{key[0]}/{key[1]}/seed{key[2]} is not a run of study profile "
            f"{study.profile!r}; add it to an experiment in configs/study/{study.profile}.yaml"
        )
    return RUNS_BY_PATH[key]


def run_settings(wildcards, method=None):
    """The budget of a run, an analysis.settings.RunSettings (steps, eval_every,
    eval_episodes, size, train_ratio, render_quality, prefill, device, overrides: the `set:`
    block); baseline rules call run_settings(wildcards, "<name>")."""
    return study_run(wildcards, method).settings


def policy_baseline_args(wildcards, name) -> str:
    """The flags of a policy-only baseline's script (sd.agent.policy_baseline) for the run of
    baselines/NAME: the study's budget and evaluation protocol, its episode limit, videos."""
    s = run_settings(wildcards, name)
    limit = s.overrides.get("episode_limit", 0)
    return (f"--steps {s.steps} --eval-every {s.eval_every} "
            f"--eval-episodes {s.eval_episodes} --render-quality {s.render_quality} "
            f"--episode-limit {limit} {videos_option()}").rstrip()


def baseline_file(name, filename) -> str:
    """Path of a file in baselines/<name>/ (for a baseline rule's shell command). A fixed
    path, unlike workflow.source_path(), whose cache path changes every invocation and
    would make Snakemake rerun the rule for "changed params". The study's baselines folder,
    the one its registry read, so a rule and the study agree on which folder is meant."""
    return os.path.join(str(study.baselines_dir), name, filename)


def run_config(run) -> dict:
    """A run's settings as `sd train --config` reads them (Study.train_config; flags stay
    for people at the shell)."""
    return study.train_config(run)


def videos_flag() -> str:
    """videos_option() with a leading space, braces escaped for a shell: string ('' unset).
    Put straight into a rule's shell command rather than into a param: a new param (even an
    empty one) would make Snakemake rerun every finished job of the rule."""
    option = videos_option()
    return (" " + option).replace("{", "{{").replace("}", "}}") if option else ""


def videos_option() -> str:
    """`--videos DIR` for the commands that build distracted envs themselves (mask examples
    and evaluation, the random baseline) when the study sets `videos`; '' otherwise."""
    import shlex
    return f"--videos {shlex.quote(str(study.config['videos']))}" if study.config.get("videos") else ""


def run_yaml_text(wildcards, method=None) -> str:
    """The run.yaml of a run (a rule's param, so a changed budget reruns the rule)."""
    import yaml
    return yaml.safe_dump(run_config(study_run(wildcards, method)), sort_keys=False)


def train_shell(command: str) -> str:
    """The shell command of a training rule (train, baseline_*): write the run's settings
    (`params.run_yaml`) to <out>/run.yaml atomically (a temp file, then a rename), then run
    `command --config <out>/run.yaml --threads T --out <out>` with its output in the log,
    and appended to <out>/train.log as well, under a line with the time: Snakemake deletes
    a job's log when it reruns it, and the run folder keeps what every attempt printed.
    The rule needs params `run_yaml` and `out`, and declares its `done` as
    `update(...)`: Snakemake deletes a job's other outputs before running it, so a finished
    run rerun for changed settings would lose its `done` and the training command would
    start over on its folder; with `update`, the command's own checks decide (continue a
    kept checkpoint to a longer budget, accept a resumable change, or refuse another config
    in one line, whereupon Snakemake restores `done`). A `shell:` rule, not `run:`:
    Snakemake starts a second Snakemake process for every `run:` job (~4 s each).

    Ctrl-C (SIGINT to the whole process group) or SIGTERM sent to the group must reach the
    training command alone, which then stops at its episode end after a checkpoint
    (sd.agent.train.StopRequest): the job's shell waits for it (a no-op trap defers the
    signal until the command is done, and the job's status stays the command's), and tee
    ignores both, so the command's last lines still reach the logs rather than a closed
    pipe. Snakemake waits for its running jobs on either signal.

    An attempt's lines in train.log: a dated start line (after a newline, in case a killed
    attempt's progress bar left none), what the command printed, and an end line with its
    exit status, which `sd status` reads (analysis/status.py); the job's status stays the
    command's."""
    return (
        "trap : INT TERM; "   # wait for the command (children get default handlers back)
        "set -o pipefail; "   # the command's status, not tee's (whatever shell.prefix says)
        "rc=0; "
        "mkdir -p {params.out:q} && printf '%s' {params.run_yaml:q} > {params.out:q}/run.yaml.tmp"
        " && mv -f {params.out:q}/run.yaml.tmp {params.out:q}/run.yaml"
        " && printf '\\n== %s: snakemake job, log %s\\n' \"$(date -Is)\" {log:q} >> {params.out:q}/train.log"
        " && OMP_NUM_THREADS={threads} MKL_NUM_THREADS={threads} " + command +
        " --config {params.out:q}/run.yaml --threads {threads} --out {params.out:q} 2>&1"
        " | (trap '' INT TERM; exec tee -a {params.out:q}/train.log) > {log:q} || rc=$?; "
        "printf '== %s: exit %s\\n' \"$(date -Is)\" \"$rc\" >> {params.out:q}/train.log || true; "
        "exit $rc"
    )
