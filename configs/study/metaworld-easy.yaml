# Issue 34: the paper's three easy Meta-World tasks at the paper's own env-step budget,
# 30k env steps (its appendix on the Meta-World set-up: corner3 camera, action repeat 2,
# 500-step episodes), with this suite's CPU model (size cpu, train ratio 64, batch 16 x 32;
# the paper: size S, train ratio 512, batch 16 x 64): the one place a CPU run can use the
# paper's own budget, with a smaller model and 1/8 of its updates per step.
#
#   snakemake -j2 -P tables figures --config profile=metaworld-easy   (pilot first: -P)
#
# Experiment `pilot` comes first: Dreamer* (the clean env) on each easy task, one seed. The
# paper calls a task easy when its Dreamer* learns it within 30k env steps; the study's
# second task is the one of drawer-close / handle-press whose pilot learns at this budget
# (RESULTS.md), coffee-button being the task where the paper finds SD's advantage largest
# (small task-relevant objects). Measured (session 23, the AVX-512 EPYC): 0.84 h per
# Dreamer* run (3,018-3,022 s; 1,718 updates, 7 evaluations of 10 x 500 env steps), two side
# by side on the two cores with the test suite beside them at nice 10 (the benches' projection
# was 1.1-1.2 h). The pilot (RESULTS.md): drawer-close learned (success 1.0 from 10k), so it is
# the second task; coffee-button not (success 0, return below the untrained policy's), so its
# runs wait on the next pilot (keep_checkpoint for the reward model's check; train ratio 256).
description: >-
  metaworld-easy profile: the paper's easy Meta-World tasks at its own 30k env steps (corner3,
  action repeat 2), size cpu (deter 256, 16x16 latents, CNN depth 8), batch 16 x 32, train
  ratio 64 (the paper: size s, train ratio 512, batch 16 x 64), 2 seeds
results: results/metaworld-easy
seeds: [0, 1]
run:
  size: cpu
  steps: 30000
  eval_every: 5000
  eval_episodes: 10
  train_ratio: 64
  render_quality: fast
  prefill: 2500
  set:
    agent.batch_length: 32
    ckpt_every: 2000
train_threads: 1
masks:
  seed: 0                # one fitted SegFormer-10 per task, shared by every run seed
baselines: [repo]
experiments:
  pilot:
    description: >-
      Dreamer* (clean env) on each of the paper's easy tasks, one seed: does the agent learn
      them within 30k env steps at this size and train ratio (the paper's definition of easy)?
    tasks: [metaworld/coffee-button, metaworld/drawer-close, metaworld/handle-press]
    methods: [dreamer-star]
    seeds: [0]
  easy:
    description: >-
      distracted coffee-button and drawer-close (video backgrounds; test-split videos at
      evaluation): Dreamer, SD-GT, SD-approx on a SegFormer fitted on 10 examples (the offline
      substitute for the paper's SD^SegFormer_10: no pretrained weights can be had here),
      Dreamer* on the clean env. drawer-close is the pilot's pick of drawer-close /
      handle-press (its Dreamer* learns it at this budget)
    tasks: [metaworld/coffee-button, metaworld/drawer-close]
    methods: [dreamer, sd-gt, sd-approx@segformer-10, dreamer-star]
  repo:
    description: RePo (V3 backbone), the paper's strongest Meta-World baseline, distracted coffee-button
    tasks: [metaworld/coffee-button]
    methods: [repo]
  sparse:
    description: >-
      the sparse variant of coffee-button (reward 1 on the agent steps with success, else 0)
    tasks: [metaworld/coffee-button-sparse]
    methods: [dreamer, sd-gt]
tables:
  final:
    title: Final test return on Meta-World's easy tasks, distracted (Dreamer* - clean env)
    experiments: [pilot, easy, repo, sparse]
  success:
    title: Final test success rate on Meta-World's easy tasks, distracted (Dreamer* - clean env)
    experiments: [pilot, easy, repo, sparse]
    score: success
figures:
  curves:
    kind: curves
    title: Test return on Meta-World's easy tasks, distracted (Dreamer* - clean env)
    experiments: [pilot, easy, repo, sparse]
  success-curves:
    kind: curves
    title: Test success rate on Meta-World's easy tasks, distracted (Dreamer* - clean env)
    experiments: [pilot, easy, repo, sparse]
    score: success
  qualitative:
    kind: qualitative
    title: SD-GT and SD-approx reconstructions on distracted coffee-button
    experiments: [easy]
    methods: [sd-gt, sd-approx@segformer-10]
