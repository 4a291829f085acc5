$schema: "https://json-schema.org/draft/2020-12/schema"
title: Segmentation Dreamer study
description: >
  A study: which runs (task x method x seed) the pipeline trains, with which budget, and
  which tables and figures it makes of them. One file per profile under configs/study/
  (`sd list profiles`). Task and method names are checked against sd.envs.TASKS and
  configs/methods.yaml (plus enabled baselines) by analysis/study.py after this schema.
type: object
additionalProperties: false
required: [description, seeds, run, experiments]
properties:
  profile:
    type: string
    description: which configs/study/<profile>.yaml this came from (set by the loader)
  description:
    type: string
    description: one line printed under every table and in the report
  results:
    type: string
    default: results
    pattern: "^/?[A-Za-z0-9_.\\-]+(/[A-Za-z0-9_.\\-]+)*$"
    description: >
      root folder (relative to the repository, or absolute: a long study kept outside the
      work tree) of everything the study writes: runs/,
      masks/, aggregate/, tables/, figures/, logs/. Profiles other than the default keep
      their own (results/smoke, results/paper) so one profile's finished runs are never
      taken for another's.
  seeds:
    description: default seeds of every experiment
    $ref: "#/$defs/seeds"
  run:
    description: settings of every run (sd train flags); experiments may override keys
    $ref: "#/$defs/run"
    required: [size, steps, eval_every, eval_episodes, train_ratio, render_quality]
  videos:
    type: [string, "null"]
    default: null
    description: >
      background videos of every distracted env of the study -- the runs' training and test
      envs, the mask examples and the mask evaluation: a folder of video files (relative to
      the working directory, or absolute), with train/ and test/ subfolders as the splits
      (the paper's Kinetics-400 "driving car": scripts/fetch_kinetics.md) or split by file
      name; null = the offline builtin clips (6 training, 3 test). Part of a study's
      identity: only the path is recorded, so give a study with other videos its own
      `results:` root (clean-env runs do not get it and are shared safely)
  train_threads:
    type: integer
    minimum: 1
    default: 1
    description: CPU threads per training job (Snakemake `threads:`; OMP/MKL threads)
  masks:
    type: object
    additionalProperties: false
    default: {}
    description: how mask models (the @SPEC of sd-approx@segformer-5 etc.) are made
    properties:
      seed:
        description: >
          seed of example collection and fitting: an integer (one fitted model per task
          and spec, shared by all runs) or "run" (each run seed fits its own)
        default: 0
        anyOf:
          - {type: integer, minimum: 0}
          - {const: run}
      weights:
        type: object
        default: {}
        description: >
          pretrained weights per mask model (segformer, persam): a local path or a hub id,
          passed as `sd masks fit --weights`; null = the offline default
        additionalProperties: {type: [string, "null"]}
      segformer_steps:
        type: [integer, "null"]
        minimum: 1
        default: null
        description: optimiser steps of the SegFormer fit (null = sd masks fit's default)
      segformer_input_size:
        type: [integer, "null"]
        minimum: 32
        multipleOf: 32
        default: null
        description: >
          SegFormer network input side in pixels (null = sd masks fit's default, 128: frames
          upsampled 2x); smaller is faster to fit and to predict at every env step
      eval_frames:
        type: integer
        minimum: 1
        default: 200
        description: held-out test frames per mask-source evaluation (sd masks eval)
  baselines:
    type: array
    default: []
    uniqueItems: true
    description: >
      baselines to enable: folder names under baselines/ (each holds rules.smk); an
      enabled baseline's name can then be listed as a method
    items: {type: string}
  analysis:
    type: object
    additionalProperties: false
    default: {}
    properties:
      final_fraction:
        type: number
        exclusiveMinimum: 0
        maximum: 1
        default: 0.1
        description: >
          "final" return of a run = mean of its evaluation returns over the last
          final_fraction of its evaluations (at least one)
      bootstrap_reps:
        type: integer
        minimum: 10
        default: 2000
        description: stratified-bootstrap replications for the IQM confidence intervals
      confidence:
        type: number
        exclusiveMinimum: 0
        exclusiveMaximum: 1
        default: 0.95
        description: coverage of the IQM confidence intervals
      seed:
        type: integer
        default: 0
        description: random seed of the bootstrap (reproducible tables)
  experiments:
    type: object
    minProperties: 1
    description: named groups of runs (tasks x methods x seeds) sharing settings
    propertyNames: {$ref: "#/$defs/name"}
    additionalProperties: {$ref: "#/$defs/experiment"}
  tables:
    type: object
    default: {}
    description: named tables (results/tables/<name>.{md,tex,csv,html})
    propertyNames: {$ref: "#/$defs/name"}
    additionalProperties: {$ref: "#/$defs/table"}
  figures:
    type: object
    default: {}
    description: named figures (results/figures/<name>.{png,pdf})
    propertyNames: {$ref: "#/$defs/name"}
    additionalProperties: {$ref: "#/$defs/figure"}

$defs:
  name:
    type: string
    pattern: "^[a-z0-9][a-z0-9-]*$"
  seeds:
    type: array
    minItems: 1
    uniqueItems: true
    items: {type: integer, minimum: 0}
  reference_name:
    enum: [dreamerv3, tdmpc2-pixels]     # analysis.reference.REFERENCES
  names:
    type: array
    minItems: 1
    uniqueItems: true
    items: {type: string}
  run:
    type: object
    additionalProperties: false
    properties:
      size:
        enum: [tiny, cpu, xs, s, m]
        description: agent model size preset of sd.agent.config.SIZES (s = the paper's DreamerV3 S; cpu = the CPU studies' preset)
      steps:
        type: integer
        minimum: 1
        description: env steps per run (action repeat included)
      eval_every:
        type: integer
        minimum: 1
        description: env steps between evaluations
      eval_episodes:
        type: integer
        minimum: 1
        description: episodes per evaluation (test videos)
      train_ratio:
        type: number
        exclusiveMinimum: 0
        description: replayed steps per agent step (decision; DreamerV3 default 512)
      render_quality:
        enum: [default, fast]
        description: default = MuJoCo's shadows and reflections; fast = without them
      device:
        enum: [cpu, cuda]
        description: where the agent trains (default - sd train's default, cpu)
      prefill:
        type: [integer, "null"]
        minimum: 0
        description: random-policy env steps before training (null = sd train's default)
      set:
        type: object
        description: extra agent config overrides, passed as `sd train --set key=value`
        additionalProperties: {type: [string, number, boolean]}
  experiment:
    type: object
    additionalProperties: false
    required: [tasks, methods]
    properties:
      description: {type: string}
      tasks:
        $ref: "#/$defs/names"
        description: task names (sd.envs.TASKS), e.g. dmc/cartpole-swingup
      methods:
        $ref: "#/$defs/names"
        description: method names (configs/methods.yaml, METHOD@SPEC) or enabled baselines
      seeds:
        $ref: "#/$defs/seeds"
        description: overrides the study's seeds
      run:
        $ref: "#/$defs/run"
        description: overrides of the study's run settings for these runs
  table:
    type: object
    additionalProperties: false
    required: [title, experiments]
    properties:
      kind:
        enum: [final, peer-check]
        default: final
        description: >
          final - one row per task, one column per method, final returns (mean +- SEM and
          IQM); peer-check - a new implementation against a second one at the same
          configuration (methods [ours, peer]): at each of our evaluations after the
          first `after` of the budget, our mean against the peer's seed range
          (analysis/peer_check.py)
      after:
        type: number
        minimum: 0
        maximum: 1
        description: peer-check only - the fraction of the budget before which evaluations are not compared (default 1/3)
      title: {type: string}
      experiments:
        $ref: "#/$defs/names"
        description: experiments whose runs the table shows
      methods:
        $ref: "#/$defs/names"
        description: columns, in order (default - every method of the experiments); peer-check - exactly [ours, peer]
      tasks:
        $ref: "#/$defs/names"
        description: rows, in order (default - every task of the experiments)
      reference:
        type: boolean
        default: false
        description: add the paper's numbers (docs/design.md §8) beside ours where it has them
      score:
        enum: [return, success]
        default: return
        description: >
          what a run's final score is - its test return, or (Meta-World) its test success
          rate, an episode succeeding when the env reports success at any of its steps
      reference_mask:
        type: string
        description: >
          with reference - the paper's numbers of each METHOD@MASK column are those it reports
          for METHOD@<this mask model> (e.g. persam-1 beside our offline segformer-5, whose
          pretrained counterparts it reports); the paper columns are labelled with that model
  figure:
    type: object
    additionalProperties: false
    required: [kind, experiments]
    properties:
      kind:
        enum: [curves, train-vs-test, iou-vs-return, precision-recall, test-iou-vs-return, qualitative, noise-sweep]
        description: >
          curves - test return vs env steps, mean over seeds with SEM band, one panel per
          task; train-vs-test - the same with each method's training-episode return
          (dashed: training videos) beside its test return (held-out videos);
          iou-vs-return - training mask IoU vs final return; precision-recall -
          mask-model and SD-decoder precision/recall over training (selective vs naive
          L2, give methods as [selective, naive]); test-iou-vs-return - per-episode test
          IoU vs return over the final evaluations; qualitative - grids of the runs'
          qualitative frames; noise-sweep - final return vs mask-corruption level
      title: {type: string}
      experiments:
        $ref: "#/$defs/names"
        description: experiments whose runs the figure draws
      methods:
        $ref: "#/$defs/names"
        description: methods to draw, in legend order (default - every method)
      reference:
        oneOf:
          - $ref: "#/$defs/reference_name"
          - type: array
            items: {$ref: "#/$defs/reference_name"}
            minItems: 1
            uniqueItems: true
        description: >
          curves only - draw published reference curves beside ours where they exist for a
          panel's task (a name or a list of names); dreamerv3 = the official DreamerV3 on
          clean DMC vision (analysis/reference_curves/dreamerv3_dmcvision.json: size S, train
          ratio 512, 5 seeds), tdmpc2-pixels = the official TD-MPC2 from pixels on clean DMC
          (tdmpc2_pixels_dmc.json: 3 seeds; cartpole-swingup-sparse, cheetah-run,
          reacher-easy, walker-run); each as its mean and min-max band, up to a little past
          our last evaluation
      score:
        enum: [return, success]
        default: return
        description: curves only - draw test return, or (Meta-World) test success rate
      tasks:
        $ref: "#/$defs/names"
        description: panels, in order (default - every task)
