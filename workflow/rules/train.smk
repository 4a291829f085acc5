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
        done=update(RESULTS + "/runs/{task}/{method}/seed{seed}/" + paths.DONE),  # train_shell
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
