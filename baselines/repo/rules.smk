# Baseline "repo": RePo (Zhu et al., NeurIPS 2023) on the suite's DreamerV3 core
# (baselines/repo/README.md). Methods `repo` (distracted env) and `repo-star` (clean env),
# on DMC and Meta-World tasks. The rule writes the run's settings to run.yaml in the run
# folder (common.smk: run_config) and calls train.py with it; train.py writes the same run
# folder as `sd train` (config.yaml, provenance.json, metrics.jsonl, eval.jsonl, ckpt/,
# qual/, `done` last) and resumes from ckpt/ when the rule runs again.
REPO_TRAIN = baseline_file("repo", "train.py")


rule baseline_repo:
    output:
        done=update(RESULTS + "/runs/{task}/{method}/seed{seed}/" + rundir.DONE),  # train_shell
    log:
        RESULTS + "/logs/train/{task}/{method}/seed{seed}.log",
    wildcard_constraints:
        method=baseline_method_regex("repo"),  # its baseline.yaml's methods
    params:
        run_yaml=lambda wc: run_yaml_text(wc, wc.method),   # a changed budget reruns the rule
        out=lambda wc, output: os.path.dirname(output.done),
    threads: study.config["train_threads"]
    shell:
        train_shell("{PYTHON} {REPO_TRAIN}")
