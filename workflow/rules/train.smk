# Train and evaluate one run: task x method x seed -> results/runs/<task>/<method>/seed<k>/.
# `sd train` writes config.yaml, provenance.json, metrics.jsonl, eval.jsonl, tb/, ckpt/,
# qual/ and, last and atomically, `done`. Only `done` is the rule's output, so Snakemake
# never takes a half-finished run for a finished one, and it leaves ckpt/ alone: a run
# that was interrupted resumes from its checkpoint when the rule runs again.


def train_inputs(wildcards):
    run = study_run(wildcards)
    return {"mask_model": f"{run.mask_model_dir}/model.json"} if run.mask_model_dir else {}


rule train:
    input:
        unpack(train_inputs),
    output:
        done=RESULTS + "/runs/{task}/{method}/seed{seed}/" + paths.DONE,
    log:
        RESULTS + "/logs/train/{task}/{method}/seed{seed}.log",
    wildcard_constraints:
        method=SD_METHOD_REGEX,
    params:
        args=lambda wc: train_cli_args(study_run(wc)),
        out=lambda wc, output: os.path.dirname(output.done),
        mask_model=lambda wc, input: (
            f"--mask-model {os.path.dirname(input.mask_model)}" if "mask_model" in input.keys() else ""
        ),
    threads: study.config["train_threads"]
    shell:
        "OMP_NUM_THREADS={threads} MKL_NUM_THREADS={threads}"
        " {PYTHON} -m sd.cli train {params.args} {params.mask_model} --threads {threads}"
        " --out {params.out}"
        " > {log} 2>&1"
