# Baseline "dreamerv3-torch": a second, independent DreamerV3 implementation
# (NM512/dreamerv3-torch, MIT) trained at the study's budget by
# scripts/peer_dreamerv3_torch.py, on its own clean DMC wrapper. It is the learn-check
# profile's check that our agent learns like another implementation at the same
# configuration (same sizes, batch, train ratio, prefill and env steps; one thread).
#
# Its code stays outside the project: point $SD_PEER_DREAMERV3_TORCH at a checkout
# (git clone https://github.com/NM512/dreamerv3-torch DIR) before running a study that
# lists it. The run folder follows the baseline contract (baselines/README.md):
# eval.jsonl (converted from the peer's own logs), config.yaml (the peer config and every
# difference from ours), provenance.json (its commit), `done` last.

PEER_DREAMERV3_TORCH = os.path.join(workflow.basedir, "scripts", "peer_dreamerv3_torch.py")


def peer_dreamerv3_torch_repo(wildcards):
    repo = os.environ.get("SD_PEER_DREAMERV3_TORCH", "")
    if not repo or not os.path.isfile(os.path.join(repo, "dreamer.py")):
        raise UserError(
            f"baseline dreamerv3-torch needs a checkout of NM512/dreamerv3-torch: set "
            f"SD_PEER_DREAMERV3_TORCH to its folder (got {repo!r}, which has no dreamer.py)")
    return repo


def peer_dreamerv3_torch_args(wildcards):
    s = run_settings(wildcards, "dreamerv3-torch")   # the study's budget for this run
    args = [f"--size {s['size']}", f"--steps {s['steps']}", f"--eval-every {s['eval_every']}",
            f"--eval-episodes {s['eval_episodes']}", f"--train-ratio {s['train_ratio']:g}"]
    if s.get("prefill") is not None:
        args.append(f"--prefill {s['prefill']}")
    if s.get("device"):
        args.append(f"--device {s['device']}")
    for key, value in (s.get("set") or {}).items():
        args.append(f"--set {key}={value}")
    return " ".join(args)


rule baseline_dreamerv3_torch:
    output:
        done=RESULTS + "/runs/{task}/dreamerv3-torch/seed{seed}/" + paths.DONE,
    log:
        RESULTS + "/logs/train/{task}/dreamerv3-torch/seed{seed}.log",
    params:
        repo=peer_dreamerv3_torch_repo,
        task=lambda wc: paths.task_from_slug(wc.task),
        args=peer_dreamerv3_torch_args,
        out=lambda wc, output: os.path.dirname(output.done),
    threads: 1
    shell:
        "{PYTHON} {PEER_DREAMERV3_TORCH} --repo {params.repo} --task {params.task}"
        " --seed {wildcards.seed} {params.args} --threads 1 --quiet --out {params.out} > {log} 2>&1"
