# The positive control (issue 11): does the suite's DreamerV3 learn a visual control task
# on the 2-core development machine? Dreamer* (clean env, no video backgrounds) on
# cheetah-run -- the earliest clean learner of the paper's six DMC tasks (docs/anchors.md: the
# official DreamerV3 leaves the random level by 60k env steps in every seed) -- beside the
# uniform random policy.
#
#   snakemake -j2 tables figures --config profile=learn-check
#   (a study that spans sessions: add results=/some/dir/outside/the/work/tree)
#
# Pass: final test return (mean over the last 10% of evaluations, 10 episodes each) at
# least 150 and at least 3x random's.
#
# Budget, chosen for CPU time: on this machine an update is compute-bound and an env step
# cheap (cheetah-run, fast render: ~10 ms per agent step with the policy), so the budget
# buys more env steps at a low train ratio rather than few env steps at the paper's 512.
# Per run (one core): (80,000 - 1,250) agent steps x 64 / (16 x 32) = ~9,800 updates at
# ~1.8 s (size cpu, batch 16 x 32, one thread) = ~4.9 h, plus ~20 min of collection and
# ~15 min of evaluation (21 x 10 episodes, 5 envs in lockstep). 80k env steps (the first
# budget, RESULTS.md) left the random level (14x) but did not reach 150; `steps` is a
# resumable change, so a run stopped before it finished continues to the longer budget.
# Two runs at a time on the two cores: Dreamer* x 2 seeds, then dreamerv3-torch x 2 seeds
# (NM512/dreamerv3-torch at the same sizes, batch, train ratio, prefill and env steps; its
# own DMC wrapper), then the random baseline (~15 min). A study that spans sessions: runs
# resume from checkpoints.
# The official reference (size S, ratio 512, batch 16 x 64) does ~6x this model's FLOPs
# per update and 4x the updates per env step (8x the replayed steps): compare at equal env
# steps, with that said.
description: >-
  learn-check profile: Dreamer* (clean env) on cheetah-run beside dreamerv3-torch at the
  same configuration and a random policy, size cpu
  (deter 256, 16x16 latents, CNN depth 8), batch 16 x 32, train ratio 64, 160k env steps
  (the paper: size s, train ratio 512, batch 16 x 64, 1M env steps)
results: results/learn-check
seeds: [0, 1]
# dreamerv3-torch needs $SD_PEER_DREAMERV3_TORCH = a checkout of NM512/dreamerv3-torch
# (baselines/dreamerv3-torch/README.md)
baselines: [random, dreamerv3-torch]
run:
  size: cpu
  steps: 160000
  eval_every: 8000
  eval_episodes: 10
  train_ratio: 64
  render_quality: fast
  prefill: 2500
  set:
    agent.batch_length: 32
    ckpt_every: 4000     # a study that spans sessions loses at most this much when stopped
    keep_checkpoint: true  # a finished run can be extended to a longer budget (~1 GB per run)
train_threads: 1
experiments:
  cheetah:
    description: >-
      cheetah-run on the clean env: Dreamer*, the same configuration in a second
      implementation (dreamerv3-torch), and the uniform random policy
    tasks: [dmc/cheetah-run]
    methods: [dreamer-star, dreamerv3-torch, random]
tables:
  final:
    title: Final test return on clean cheetah-run (learn-check profile)
    experiments: [cheetah]
  peer-check:
    kind: peer-check
    title: Dreamer* against dreamerv3-torch at the same configuration (clean cheetah-run)
    experiments: [cheetah]
    methods: [dreamer-star, dreamerv3-torch]     # [ours, peer]
figures:
  curves:
    kind: curves
    title: Test return on clean cheetah-run (Dreamer*) vs random
    experiments: [cheetah]
    reference: dreamerv3
