# SLURM profile (snakemake-executor-plugin-slurm 2.x). Use on a cluster's login node:
#   snakemake --profile profiles/slurm all --config profile=paper
# Edit slurm_partition / slurm_account for your cluster (or give them on the command
# line: --default-resources slurm_partition=NAME slurm_account=NAME). Every job is one
# sbatch submission; Snakemake keeps track of them and resumes where it stopped.
executor: slurm
jobs: 200                  # at most this many SLURM jobs queued or running at once
latency-wait: 60           # shared filesystems can show a finished job's files late
retries: 1                 # a preempted/timed-out training run resumes from its ckpt/
rerun-incomplete: true
rerun-triggers: [mtime, params, input, software-env]   # not `code` (profiles/default)
keep-going: true           # one failed run does not stop the others
printshellcmds: true

# CPU jobs (mask examples, aggregation, tables, figures) get these.
default-resources:
  slurm_partition: "cpu"
  runtime: 30              # minutes
  mem_mb: 4000
  cpus_per_task: 1

set-resources:
  # One training run: a GPU, a few CPU threads for the environment and replay.
  # DreamerV3 size S at train ratio 512 runs at ~10-35 env steps/s on one GPU, so a
  # 1M-step DMC run takes 8-28 h; 72 h leaves headroom (retries resume from ckpt/).
  train: &training_run
    slurm_partition: "gpu"
    gpu: 1
    cpus_per_task: 4
    mem_mb: 32000
    runtime: 4320
    # SIGTERM to the training command 10 minutes before the time limit: it stops at its
    # episode end after a checkpoint, the job fails, and the retry resumes from there
    slurm_extra: "--signal=TERM@600"
  # The baselines' training runs (baselines/<name>/rules.smk; a `-` in a folder name is `_`
  # in its rule's) need the same; `random` and the dreamerv3-torch reference as well, so
  # that a profile listing them never falls back to the 30-minute CPU default.
  baseline_dreamerpro: *training_run
  baseline_repo: *training_run
  baseline_tia: *training_run
  baseline_tdmpc2: *training_run
  # the dreamerv3-torch reference runs one thread (its rule), on the GPU only when the study
  # sets `device: cuda`
  baseline_dreamerv3_torch:
    slurm_partition: "gpu"
    gpu: 1
    cpus_per_task: 2
    mem_mb: 32000
    runtime: 4320
  baseline_random:
    cpus_per_task: 1
    mem_mb: 4000
    runtime: 240
  # Fitting SegFormer on N examples / PerSAM's one-shot adaptation: a GPU for minutes.
  fit_mask_model:
    slurm_partition: "gpu"
    gpu: 1
    cpus_per_task: 2
    mem_mb: 16000
    runtime: 60
  # Mask-model quality on held-out frames (PerSAM/SegFormer inference).
  evaluate_mask_source:
    slurm_partition: "gpu"
    gpu: 1
    cpus_per_task: 2
    mem_mb: 16000
    runtime: 60
  collect_mask_examples:
    cpus_per_task: 1
    mem_mb: 4000
    runtime: 30

# Training jobs use the CPU threads they are given (threads: of the rule = cpus_per_task).
set-threads:
  train: 4
  baseline_dreamerpro: 4
  baseline_repo: 4
  baseline_tia: 4
  baseline_tdmpc2: 4
