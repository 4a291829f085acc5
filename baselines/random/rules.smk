# Baseline "random": a uniform random policy, evaluated at the study's evaluation cadence
# on the same distracted test environment as every method. It learns nothing, so it is
# the floor every curve should clear. Enabled by `baselines: [random]` in a study, after
# which `random` can be listed as a method of any experiment.
#
# The contract of a baseline rule (baselines/README.md): write
# results/runs/{task}/<name>/seed{seed}/ with eval.jsonl (and optionally metrics.jsonl,
# config.yaml, provenance.json) and, last and atomically, `done`. evaluate.py does so
# through sd.agent.policy_baseline, the shared evaluation of a policy-only baseline.
RANDOM_EVALUATE = baseline_file("random", "evaluate.py")


rule baseline_random:
    output:
        done=RESULTS + "/runs/{task}/random/seed{seed}/" + rundir.DONE,
    log:
        RESULTS + "/logs/train/{task}/random/seed{seed}.log",
    params:
        task=lambda wc: paths.task_from_slug(wc.task),
        args=lambda wc: policy_baseline_args(wc, "random"),   # the study's budget (common.smk)
        out=lambda wc, output: os.path.dirname(output.done),
    threads: 1
    shell:
        "{PYTHON} {RANDOM_EVALUATE} --task {params.task} --seed {wildcards.seed} {params.args}"
        " --out {params.out} > {log} 2>&1"
