# Baseline "dreamerpro": DreamerPro (reconstruction-free, prototypical representations) on
# the suite's DreamerV3 core, trained by baselines/dreamerpro/train.py through the same
# loop, run folder and evaluation protocol as `sd train` (see README.md in this folder).
# Methods: dreamerpro (distracted env) and dreamerpro-star (clean env). The rule writes the
# run's settings to run.yaml (common.smk: run_config) and passes it with --config.
DREAMERPRO_TRAIN = baseline_file("dreamerpro", "train.py")


rule baseline_dreamerpro:
    output:
        done=update(RESULTS + "/runs/{task}/{method}/seed{seed}/" + rundir.DONE),  # train_shell
    log:
        RESULTS + "/logs/train/{task}/{method}/seed{seed}.log",
    wildcard_constraints:
        method=baseline_method_regex("dreamerpro"),  # its baseline.yaml's methods
    params:
        run_yaml=lambda wc: run_yaml_text(wc, wc.method),
        out=lambda wc, output: os.path.dirname(output.done),
    threads: study.config["train_threads"]
    shell:
        train_shell("{PYTHON} {DREAMERPRO_TRAIN}")
