# The default study (`make tables` / `snakemake -j2 tables`): small but honest, for a
# laptop CPU. Two DMC tasks, Dreamer vs SD-GT vs SD-approx (SegFormer, 5 examples),
# 2 seeds. The budget is far below the paper's 1M steps: the tables say so.
# Budget knobs (steps, size, train_ratio, eval cadence, segformer_steps) aim at the whole
# study finishing in under 30 minutes on 2 CPU cores. Measured on a shared 2-core machine
# (load ~4.5): one tiny 4,000-step run with 4 evaluations x 2 episodes took 220 s (SD-GT)
# and 593 s (SD-approx: SegFormer runs on every frame, train and eval), projecting ~38 min
# for the study; evaluation episodes (1,000 env steps each) were most of it, so the budget is
# 3,000 steps with 3 evaluations (~28 min projected at that load). The SegFormer fit costs
# ~0.3-0.5 s per optimiser step on CPU, so it gets 200 steps here.
description: >-
  quick profile: a laptop-CPU study, far below the paper's budget (1M env steps, size s,
  4 seeds); compare methods only against each other
seeds: [0, 1]
run:
  size: tiny
  steps: 3000
  eval_every: 1500
  eval_episodes: 2
  train_ratio: 64
  render_quality: fast
  prefill: 1000
train_threads: 1
masks:
  seed: 0
  segformer_steps: 200
  eval_frames: 100
experiments:
  dmc:
    description: two DMC tasks with video backgrounds
    tasks: [dmc/cartpole-swingup, dmc/reacher-easy]
    methods: [dreamer, sd-gt, sd-approx@segformer-5]
tables:
  final-dmc:
    title: Final test return on distracted DMC (quick profile)
    experiments: [dmc]
figures:
  dmc-curves:
    kind: curves
    title: Test return on distracted DMC
    experiments: [dmc]
  iou-vs-return:
    kind: iou-vs-return
    title: Training mask IoU vs final test return
    experiments: [dmc]
    methods: [sd-gt, sd-approx@segformer-5]
  test-iou-vs-return:
    kind: test-iou-vs-return
    title: Test-time episodic IoU vs return
    experiments: [dmc]
    methods: [sd-approx@segformer-5]
  qualitative:
    kind: qualitative
    title: Qualitative rows
    experiments: [dmc]
    methods: [sd-gt, sd-approx@segformer-5]
