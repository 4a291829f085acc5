# Baseline "tdmpc2": TD-MPC2 from pixels (baselines/tdmpc2/README.md). Method `tdmpc2`
# trains on the distracted env, `tdmpc2-star` on the clean one; both are evaluated on the
# distracted test split at the study's cadence. The run's settings (steps, eval cadence,
# size, prefill, `set:` keys incl. baseline.KEY) reach the script as its run.yaml.
TDMPC2_TRAIN = baseline_file("tdmpc2", "train.py")


rule baseline_tdmpc2:
    output:
        done=update(RESULTS + "/runs/{task}/{method}/seed{seed}/" + rundir.DONE),  # train_shell
    log:
        RESULTS + "/logs/train/{task}/{method}/seed{seed}.log",
    wildcard_constraints:
        method=baseline_method_regex("tdmpc2"),  # its baseline.yaml's methods
    params:
        run_yaml=lambda wc: run_yaml_text(wc, wc.method),
        out=lambda wc, output: os.path.dirname(output.done),
    threads: study.config["train_threads"]
    shell:
        train_shell("{PYTHON} {TDMPC2_TRAIN}")
