# Train and evaluate one run: task x method x seed -> results/runs/<task>/<method>/seed<k>/.
# The rule writes the run's settings to run.yaml in that folder (common.smk: run_config)
# and calls `sd train --config run.yaml`. `sd train` writes config.yaml, provenance.json, metrics.jsonl, eval.jsonl, tb/, ckpt/,
# qual/ and, last and atomically, `done`. Only `done` is the rule's output, so Snakemake
# never takes a half-finished run for a finished one, and it leaves ckpt/ alone: a run
# that was interrupted resumes from its checkpoint when the rule runs again. `done` is an
# update() output: a finished run whose settings changed keeps it, and `sd train` decides
# (extends, accepts or refuses; common.smk: train_shell).
import shlex


def train_inputs(wildcards):
    run = study_run(wildcards)
    return {"mask_model": f"{run.mask_model_dir}/model.json"} if run.mask_model_dir else {}


rule train:
    input:
        unpack(train_inputs),
    output:
        done=update(RESULTS + "/runs/{task}/{method}/seed{seed}/" + rundir.DONE),  # train_shell
    log:
        RESULTS + "/logs/train/{task}/{method}/seed{seed}.log",
    wildcard_constraints:
        method=SD_METHOD_REGEX,
    params:
        run_yaml=run_yaml_text,          # the run's settings (common.smk: run_config)
        out=lambda wc, output: os.path.dirname(output.done),
        mask_model=lambda wc, input: (
            f"--mask-model {shlex.quote(os.path.dirname(input.mask_model))}"
            if "mask_model" in input.keys() else ""
        ),
    threads: study.config["train_threads"]
    shell:
        train_shell("{PYTHON} -m sd.cli train {params.mask_model}")


# A run of a baseline whose folder this study does not enable (`baselines:`): that folder's
# rules are not loaded, so Snakemake alone would say only "No rule to produce". Its method
# names are literal here, so the rule competes with no other.
_IDLE_BASELINES = {m: b.name for m, b in study.idle_baseline_methods().items()}

if _IDLE_BASELINES:

    rule baseline_not_enabled:
        input:
            lambda wc: stop_with(
                f"{wc.method}: a method of baselines/{_IDLE_BASELINES[wc.method]}/, which study "
                f"profile {study.profile!r} does not enable; add {_IDLE_BASELINES[wc.method]} to "
                f"`baselines:` in configs/study/{study.profile}.yaml"
            ),
        output:
            RESULTS + "/runs/{task}/{method}/seed{seed}/" + rundir.DONE,
        wildcard_constraints:
            method="|".join(map(re.escape, _IDLE_BASELINES)),
