defaults:
  logdir: null
  seed: 0
  steps: 1e6
  parallel: False
  eval_every: 1e4
  eval_episode_num: 10
  log_every: 1e4
  device: 'cuda:0'
  compile: True
  precision: 32
  deterministic_run: False
  video_pred_log: True
  task: 'dmc_walker_walk'
  size: [64, 64]
  envs: 1
  action_repeat: 2
  time_limit: 1000
  prefill: 2500
  dyn_hidden: 512
  dyn_deter: 512
  dyn_stoch: 32
  dyn_discrete: 32
  units: 512
  encoder:
    {mlp_keys: '$^', cnn_keys: 'image', cnn_depth: 32, kernel_size: 4, minres: 4}
  decoder:
    {mlp_keys: '$^', cnn_keys: 'image', cnn_depth: 32, kernel_size: 4, minres: 4}
  actor:
    {layers: 2, dist: 'normal', entropy: 3e-4, lr: 3e-5, eps: 1e-5, grad_clip: 100.0}
  critic:
    {layers: 2, dist: 'symlog_disc', lr: 3e-5, eps: 1e-5, grad_clip: 100.0}
  reward_head:
    {layers: 2, dist: 'symlog_disc', loss_scale: 1.0, outscale: 0.0}
  cont_head:
    {layers: 2, loss_scale: 1.0, outscale: 1.0}
  batch_size: 16
  batch_length: 64
  train_ratio: 512
  pretrain: 100
  model_lr: 1e-4
  dataset_size: 1000000
  discount: 0.997

dmc_vision:
  steps: 1e6
  action_repeat: 2
  envs: 4
  train_ratio: 512
  video_pred_log: true
  encoder: {mlp_keys: '$^', cnn_keys: 'image'}
  decoder: {mlp_keys: '$^', cnn_keys: 'image'}
