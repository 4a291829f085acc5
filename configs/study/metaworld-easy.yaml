# Issue 34: the paper's three easy Meta-World tasks at the paper's own env-step budget,
# 30k env steps (its appendix on the Meta-World set-up: corner3 camera, action repeat 2,
# 500-step episodes), with this suite's CPU model (size cpu, batch 16 x 32; the paper: size
# S, train ratio 512, batch 16 x 64): the one place a CPU run can use the paper's own
# budget, with a smaller model and fewer updates per step.
#
#   snakemake -j2 tables figures --config profile=metaworld-easy
#
# Experiment `pilot` came first: Dreamer* (the clean env), one seed, train ratio 64. The
# paper calls a task easy when its Dreamer* learns it within 30k env steps. Measured
# (session 23, the AVX-512 EPYC): 0.84 h per Dreamer* run at ratio 64 (3,018-3,022 s; 1,718
# updates, 7 evaluations of 10 x 500 env steps), two side by side on the two cores. The
# pilot (RESULTS.md): drawer-close learned (success 1.0 from 10k), so it is the second task
# and its runs stay at ratio 64; coffee-button did not (success 0 at every evaluation, its
# critic short of updates), nor at ratio 128 (0.2 at 10k, 0 from 15k; 1.85 h a run), and did
# in part at ratio 256 (success 0.3-0.6 from 10k; 2.57 h a run). So coffee-button's
# experiments run at 256, the cheapest of the three ratios that learns it (RESULTS.md; the
# rule, set before the ratio-128 run: 128 if its success at 30k is at least 0.3). The
# ratio-256 pilot is `easy-coffee`'s Dreamer* seed 0 (`sd restore`); the ratio-64 and -128
# pilots are diagnostics outside the study (docs/results/metaworld-easy/diag/): one (task,
# method, seed) is one run folder, so the study cannot hold it at two ratios.
description: >-
  metaworld-easy profile: the paper's easy Meta-World tasks at its own 30k env steps (corner3,
  action repeat 2), size cpu (deter 256, 16x16 latents, CNN depth 8), batch 16 x 32, train
  ratio 64 for drawer-close and handle-press, 256 for coffee-button (the paper: size s,
  train ratio 512, batch 16 x 64), 2 seeds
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
baselines: [repo, random]   # random: the floor, each easy task's success rate with no learning
experiments:
  pilot:
    description: >-
      Dreamer* (clean env) on the easy tasks at train ratio 64, one seed: does the agent learn
      them within 30k env steps at this size and ratio (the paper's definition of easy)?
      coffee-button's ratio-64 pilot did not learn; it is the diagnostic
      docs/results/metaworld-easy/diag/coffee-button-r64, and coffee-button's Dreamer* seed 0
      at its own ratio is in `easy-coffee`
    tasks: [metaworld/drawer-close, metaworld/handle-press]
    methods: [dreamer-star]
    seeds: [0]
  easy:
    description: >-
      distracted drawer-close (video backgrounds; test-split videos at evaluation): Dreamer,
      SD-GT, SD-approx on a SegFormer fitted on 10 examples (the offline substitute for the
      paper's SD^SegFormer_10: no pretrained weights can be had here), Dreamer* on the clean
      env, and the uniform random policy (the floor: the untrained agents' step-0
      evaluations already succeed in 0-5 of 10 episodes here); drawer-close is the pilot's pick of drawer-close / handle-press (its Dreamer*
      learns it at this budget)
    tasks: [metaworld/drawer-close]
    methods: [dreamer, sd-gt, sd-approx@segformer-10, dreamer-star, random]
  easy-coffee:
    description: >-
      the same methods on distracted coffee-button, the task where the paper finds SD's
      advantage largest (small task-relevant objects), at train ratio 256: its
      Dreamer* does not learn it at 64
    tasks: [metaworld/coffee-button]
    methods: [dreamer, sd-gt, sd-approx@segformer-10, dreamer-star, random]
    run: {train_ratio: 256}
  repo:
    description: >-
      RePo (V3 backbone), the paper's strongest Meta-World baseline, distracted coffee-button,
      at coffee-button's train ratio
    tasks: [metaworld/coffee-button]
    methods: [repo]
    run: {train_ratio: 256}
  sparse:
    description: >-
      the sparse variant of coffee-button (reward 1 on the agent steps with success, else 0),
      at coffee-button's train ratio
    tasks: [metaworld/coffee-button-sparse]
    methods: [dreamer, sd-gt]
    run: {train_ratio: 256}
tables:
  final:
    title: Final test return on Meta-World's easy tasks, distracted (Dreamer* - clean env)
    experiments: [pilot, easy, easy-coffee, repo, sparse]
  success:
    title: Final test success rate on Meta-World's easy tasks, distracted (Dreamer* - clean env)
    experiments: [pilot, easy, easy-coffee, repo, sparse]
    score: success
figures:
  curves:
    kind: curves
    title: Test return on Meta-World's easy tasks, distracted (Dreamer* - clean env)
    experiments: [pilot, easy, easy-coffee, repo, sparse]
  success-curves:
    kind: curves
    title: Test success rate on Meta-World's easy tasks, distracted (Dreamer* - clean env)
    experiments: [pilot, easy, easy-coffee, repo, sparse]
    score: success
  qualitative:
    kind: qualitative
    title: SD-GT and SD-approx reconstructions on distracted coffee-button
    experiments: [easy-coffee]
    methods: [sd-gt, sd-approx@segformer-10]
