description: a hand-made study profile for the peer script's tests
seeds: [0]
run:
  size: tiny
  steps: 6000
  prefill: 1000
  train_ratio: 32
  eval_every: 2000
  eval_episodes: 3
  render_quality: fast
  set:
    agent.batch_size: 8
    agent.batch_length: 32
    agent.deter: 96
experiments:
  other:
    tasks: [dmc/walker-run]
    methods: [dreamer]
    run: {steps: 99}
  check:
    tasks: [dmc/cheetah-run]
    methods: [dreamer]
    run: {eval_episodes: 4}
