# Baseline "tia": TIA on the suite's DreamerV3 core (baselines/tia/README.md).
TIA_TRAIN = baseline_file("tia", "train.py")


rule baseline_tia:
    output:
        done=update(RESULTS + "/runs/{task}/{method}/seed{seed}/" + rundir.DONE),  # train_shell
    log:
        RESULTS + "/logs/train/{task}/{method}/seed{seed}.log",
    wildcard_constraints:
        method=baseline_method_regex("tia"),  # its baseline.yaml's methods
    params:
        run_yaml=lambda wc: run_yaml_text(wc, wc.method),
        out=lambda wc, output: os.path.dirname(output.done),
    threads: study.config["train_threads"]
    shell:
        train_shell("{PYTHON} {TIA_TRAIN}")
