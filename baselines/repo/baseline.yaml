# RePo on the suite's DreamerV3 core (sd/baselines.py reads this file).
# Meta-World runs use the RePo ManiSkill2 hyperparameters, as the SD paper did (README.md).
core: true                 # train.py: NAME, Hyper, build on the DreamerV3 core
suites: [dmc, metaworld]
methods:
  repo:
    label: RePo (V3 backbone)
  repo-star:
    label: RePo* (V3 backbone)
