# The paper's first claim at the CPU positive-control budget (issue 11, section 3), and the
# baselines beside it (issues 12, 13): on cheetah-run with video backgrounds, does Dreamer
# fall behind Dreamer* (the clean env), and does SD-GT keep up with Dreamer*? Experiment
# `claim` first (snakemake -P to put it ahead), then `baselines`, `tia` and `tdmpc2`: 12 new
# runs (Dreamer* reused), ~28 core-hours, a study over several sessions.
#
#   snakemake -j2 tables figures --config profile=cheetah-sd
#   (a study that spans sessions: runs resume from their checkpoints)
#
# Budget: the learn-check profile's first budget (size cpu, batch 16 x 32, train ratio 64,
# 80k env steps, eval every 8k x 10 episodes), at which Dreamer* leaves the random level
# (RESULTS.md) -- learn-check itself has moved on to 160k. Its Dreamer* runs have the same
# settings: copy (`cp -a`) a learn-check run folder into this profile's runs/ to skip them (a
# longer run's evaluations up to 80k are the same numbers: the evaluations fall at the same
# steps and nothing before them depends on the step budget; the analysis reads a run only up
# to the study's budget). Per run on one core
# of the 2-core machine ~2.5-3 h when the machine is quiet (BENCHMARKS.md; DreamerPro and
# TIA ~4-4.5 h at 80k, so TIA runs to 40k here, TD-MPC2 ~2.5 h on the Zen 3 machine, ~4 h on the Xeon), two at a time. The paper: size S, train ratio 512, batch 16 x 64, 1M env steps, after
# which Dreamer "fails across all tasks" (its DMC comparison with Dreamer; the curves'
# numbers are not in its text, its tables give final returns only). A gap can show only
# once Dreamer* has left the random level: here between 40k and 64k env steps (RESULTS.md,
# learn-check).
description: >-
  cheetah-sd profile: Dreamer and SD-GT on distracted cheetah-run, Dreamer* on the clean env,
  at the learn-check budget: size cpu (deter 256, 16x16 latents, CNN depth 8), batch 16 x 32,
  train ratio 64, 80k env steps (the paper: size s, train ratio 512, batch 16 x 64, 1M env steps)
results: results/cheetah-sd
seeds: [0, 1]
run:
  size: cpu
  steps: 80000
  eval_every: 8000
  eval_episodes: 10
  train_ratio: 64
  render_quality: fast
  prefill: 2500
  set:
    agent.batch_length: 32
    ckpt_every: 4000
    keep_checkpoint: true   # a finished run can be extended to a longer budget (~1 GB per run)
train_threads: 1
baselines: [dreamerpro, repo, tia, tdmpc2]
experiments:
  claim:
    description: distracted cheetah-run (video backgrounds; test-split videos at evaluation), Dreamer* on the clean env
    tasks: [dmc/cheetah-run]
    methods: [dreamer, sd-gt, dreamer-star]
  baselines:
    description: >-
      the baselines on the DreamerV3 core (issue 12), distracted and clean (NAME-star), one
      seed each, at the same budget
    tasks: [dmc/cheetah-run]
    methods: [dreamerpro, dreamerpro-star, repo, repo-star]
    seeds: [0]
  tia:
    description: >-
      TIA on the DreamerV3 core (issue 12), distracted and clean, one seed each, at half the
      budget (40k env steps): its two world models make an update ~1.8x Dreamer's
      (BENCHMARKS.md), so 80k takes ~4.3 h on one core, more than a session, whose processes
      end with it; 40k (~2.1 h) fits one. `steps` is a resumable change: with the run
      folders kept, steps: 80000 here extends them from their checkpoints
    tasks: [dmc/cheetah-run]
    methods: [tia, tia-star]
    seeds: [0]
    run:
      steps: 40000
  tdmpc2:
    description: >-
      TD-MPC2 (issue 13), distracted and clean, one seed each, not the published recipe
      but its CPU cut: model_size cpu (its `auto` for size cpu: width 256, batch 64, MPPI
      256 samples x 3 iterations), MPPI when acting and evaluating, its own seed steps
      (5,000 env steps), and utd 0.125 (the original: 1) = the same updates per agent step
      as the DreamerV3 runs' train ratio 64 at batch 16 x 32 (~4,700 updates)
    tasks: [dmc/cheetah-run]
    methods: [tdmpc2, tdmpc2-star]
    seeds: [0]
    run:
      prefill: 5000             # TD-MPC2's seed steps: max(5 x 500, 1000) agent steps (its
                                # envs/__init__.py:82), not the DreamerV3 runs' 2500 env steps
      set:
        agent.batch_length: 32
        ckpt_every: 4000
        keep_checkpoint: true   # (this `set` replaces the top-level one as a whole)
        baseline.utd: 0.125
  # Measured (session 20, the AVX-512 EPYC): SD-approx@segformer-5 2.26 h per run at 80k
  # (8,140 s, 11 evaluations), two side by side on the two cores, this session's tests
  # beside them for ~40 min; SD-approx's mask model is 13% of its run (BENCHMARKS.md)
  # Naive L2 (session 21, the same machine): 2.36 h per run (8,488-8,589 s) side by side,
  # tests at nice 10 beside them for ~1.5 h
  # No SG (sessions 22-23, the same machine): 10,192 s of wall time per run with two stops
  # and resumes, side by side, tests at nice 10 beside them for ~2 h
  # As Input (sessions 23-24, the same machine): 9,067-9,102 s per run with one stop and
  # resume, side by side, a fresh-clone test run beside them for ~30 min
  ablation:
    description: >-
      the paper's own method and its ablations (issue 33): SD-approx (mask head, stop-gradient,
      selective L2) and Naive L2, No SG, As Input, all on a SegFormer fitted on 5 examples by
      `sd masks fit` -- the offline substitute (no pretraining: no weights can be had here) for
      the paper's SD^SegFormer_5 -- at the `claim` budget
    tasks: [dmc/cheetah-run]
    methods: [sd-approx@segformer-5, naive-l2@segformer-5, no-sg@segformer-5, as-input@segformer-5]
  # segformer-1 came out barely poorer than segformer-5 (training IoU 0.768 against
  # 0.776 over its 80k env steps), so it is one seed, and the figure's low point
  # is corrupt-drop0.5: the GT mask with each of the cheetah's 7 parts dropped with
  # probability 0.5 per frame (`sd masks eval --spec corrupt-drop0.5`: IoU 0.50, precision
  # 1.0, recall 0.50 on 200 test frames), chosen by its IoU before any run of it.
  # Measured (sessions 24-25, the same machine): SD-approx@segformer-1 8,857 s with one stop
  # and resume, beside a Meta-World Dreamer* run (train ratio 64, then 256);
  # SD-approx@corrupt-drop0.5 8,061 s and 9,380 s (sessions 25-26, one stop and resume each,
  # beside one other run and, for seed 1's last hour, the test suite at nice 10)
  mask-quality:
    description: >-
      a second mask model for the IoU-vs-return figure (the paper's Fig. 3b): SD-approx on a
      SegFormer fitted on a single example (offline), at the `claim` budget, one seed
    tasks: [dmc/cheetah-run]
    methods: [sd-approx@segformer-1]
    seeds: [0]
  mask-quality-low:
    description: >-
      the figure's clearly poorer mask: SD-approx on the GT mask with each body part dropped
      with probability 0.5 per frame (IoU 0.50, precision 1.0, recall 0.50: a mask model
      that misses half the body, the failure selective L2 is meant to survive), at the
      `claim` budget
    tasks: [dmc/cheetah-run]
    methods: [sd-approx@corrupt-drop0.5]
tables:
  final:
    title: Final test return on cheetah-run, distracted (Dreamer* - clean env) (cheetah-sd profile)
    experiments: [claim, baselines, tia, tdmpc2]
  ablation:
    title: "Ablation: SD-approx vs As Input vs Naive L2 on SegFormer-5, offline (the paper's Table 1; its columns: PerSAM-1)"
    experiments: [ablation]
    methods: [sd-approx@segformer-5, as-input@segformer-5, naive-l2@segformer-5]
    reference: true
    reference_mask: persam-1
  no-sg:
    title: "SD-approx with and without the mask head's stop-gradient, SegFormer-5 offline (the paper's Table 2; its columns: PerSAM-1)"
    experiments: [ablation]
    methods: [sd-approx@segformer-5, no-sg@segformer-5]
    reference: true
    reference_mask: persam-1
figures:
  curves:
    kind: curves
    title: Test return on cheetah-run, distracted (Dreamer* - clean env)
    experiments: [claim, baselines, tia, tdmpc2]
    reference: dreamerv3
  train-vs-test:
    kind: train-vs-test
    title: Training-video vs held-out-video return on cheetah-run (Dreamer* - clean env)
    experiments: [claim, baselines, tia, tdmpc2]
  qualitative:
    kind: qualitative
    title: SD-GT reconstructions on distracted cheetah-run
    experiments: [claim]
    methods: [sd-gt]
  ablation-curves:
    kind: curves
    title: "SD-approx and its ablations on distracted cheetah-run (SegFormer-5, offline), SD-GT beside"
    experiments: [claim, ablation]
    methods: [sd-gt, sd-approx@segformer-5, naive-l2@segformer-5, no-sg@segformer-5, as-input@segformer-5]
  iou-vs-return:
    kind: iou-vs-return
    title: Training mask IoU vs final test return (the paper's Fig. 3b)
    experiments: [claim, ablation, mask-quality, mask-quality-low]
    methods: [sd-gt, sd-approx@segformer-5, sd-approx@segformer-1, sd-approx@corrupt-drop0.5]
  selective-vs-naive:
    kind: precision-recall
    title: "Precision and recall of SegFormer-5 and of the SD decoder: selective vs naive L2 (the paper's Fig. 4c-d)"
    experiments: [ablation]
    methods: [sd-approx@segformer-5, naive-l2@segformer-5]
  test-iou-vs-return:
    kind: test-iou-vs-return
    title: Test episode return vs SegFormer-5's episode IoU (the paper's Fig. 9)
    experiments: [ablation]
    methods: [sd-approx@segformer-5, as-input@segformer-5]
  ablation-qualitative:
    kind: qualitative
    title: "Observation, GT mask, SegFormer-5's mask, SD's mask head, RGB target and prediction"
    experiments: [ablation]
    methods: [sd-approx@segformer-5]
