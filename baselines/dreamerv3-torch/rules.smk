# Baseline "dreamerv3-torch": a second, independent DreamerV3 implementation
# (NM512/dreamerv3-torch, MIT) trained at the study's budget by this folder's driver.py,
# on its own clean DMC wrapper. It is the learn-check profile's check that our agent
# learns like another implementation at the same configuration (same sizes, batch, train
# ratio, prefill and env steps; one thread).
#
# Its code stays outside the project: point $SD_PEER_DREAMERV3_TORCH at a checkout
# (git clone https://github.com/NM512/dreamerv3-torch DIR) before running a study that
# lists it. The run folder follows the baseline contract (baselines/README.md):
# eval.jsonl and metrics.jsonl (converted from the peer's own logs, analysis/peer_logs.py),
# config.yaml (the peer config and every difference from ours), provenance.json (its
# commit and checkout), `done` last.

PEER_DREAMERV3_TORCH = baseline_file("dreamerv3-torch", "driver.py")


PEER_DREAMERV3_TORCH_REPO = os.environ.get("SD_PEER_DREAMERV3_TORCH", "")

# Without a checkout only this baseline's jobs fail (the script names the variable), so
# the study's other runs can go on (-k); say so before hours of them run.
if not os.path.isfile(os.path.join(PEER_DREAMERV3_TORCH_REPO, "dreamer.py")) and any(
    r.method == "dreamerv3-torch" and not os.path.exists(r.done) for r in study.runs.values()
):
    print(
        "warning: dreamerv3-torch runs need a checkout of NM512/dreamerv3-torch in "
        f"$SD_PEER_DREAMERV3_TORCH (got {PEER_DREAMERV3_TORCH_REPO!r}); without it their jobs "
        "fail (add -k to train the study's other runs meanwhile)",
        file=sys.stderr,
    )


def dreamerv3_torch_baseline_args(wildcards):
    s = run_settings(wildcards, "dreamerv3-torch")   # the study's budget for this run
    args = [f"--size {s.size}", f"--steps {s.steps}", f"--eval-every {s.eval_every}",
            f"--eval-episodes {s.eval_episodes}", f"--train-ratio {s.train_ratio:g}"]
    if s.prefill is not None:
        args.append(f"--prefill {s.prefill}")
    if s.device:
        args.append(f"--device {s.device}")
    for key, value in s.overrides.items():
        args.append(f"--set {key}={value}")
    return " ".join(args)


rule baseline_dreamerv3_torch:
    output:
        done=RESULTS + "/runs/{task}/dreamerv3-torch/seed{seed}/" + rundir.DONE,
    log:
        RESULTS + "/logs/train/{task}/dreamerv3-torch/seed{seed}.log",
    params:
        # (the checkout is read in the shell, not a param: a param that changes -- unset,
        # moved -- would make Snakemake rerun the finished peer runs)
        task=lambda wc: paths.task_from_slug(wc.task),
        args=dreamerv3_torch_baseline_args,
        out=lambda wc, output: os.path.dirname(output.done),
    threads: 1
    shell:
        "{PYTHON} {PEER_DREAMERV3_TORCH} --repo \"${{SD_PEER_DREAMERV3_TORCH:-}}\" --task {params.task}"
        " --seed {wildcards.seed} {params.args} --threads 1 --quiet --out {params.out} > {log} 2>&1"
