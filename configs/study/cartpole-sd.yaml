# Issue-4 evidence on CPU: SD-GT vs Dreamer on distracted cartpole-swingup, with Dreamer on
# the clean env as a reference (RESULTS.md).
#   snakemake -j2 tables figures --config profile=cartpole-sd
# A small model and a few tens of thousands of env steps: ~20 min per run on one core of
# the 2-core dev machine, two runs at a time (~75 min for the six). Far below the paper's
# budget (1M env steps, size S, train ratio 512, batch 16 x 64): compare the methods only
# with each other.
description: >-
  cartpole-sd profile: SD-GT vs Dreamer on distracted cartpole-swingup (and Dreamer on the
  clean env), tiny model,
  24k env steps, train ratio 64 with batch 16 x 32 (the paper: 1M steps, size s, 512, 16 x 64)
results: results/cartpole-sd
seeds: [0, 1]
run:
  size: tiny
  steps: 24000
  eval_every: 4000
  eval_episodes: 5
  train_ratio: 64
  render_quality: fast
  prefill: 2000
  set:
    agent.batch_length: 32
train_threads: 1
experiments:
  cartpole:
    description: distracted cartpole-swingup (video backgrounds; test-split videos at evaluation)
    tasks: [dmc/cartpole-swingup]
    # dreamer-star (clean env, no videos) is the budget check: does the agent learn the
    # task from pixels at all at this budget when nothing distracts it?
    methods: [dreamer, sd-gt, dreamer-star]
tables:
  final:
    title: Final test return on cartpole-swingup, distracted (Dreamer* - clean env) (cartpole-sd profile)
    experiments: [cartpole]
figures:
  curves:
    kind: curves
    title: Test return on cartpole-swingup, distracted (Dreamer* - clean env)
    experiments: [cartpole]
  qualitative:
    kind: qualitative
    title: SD-GT reconstructions
    experiments: [cartpole]
    methods: [sd-gt]
