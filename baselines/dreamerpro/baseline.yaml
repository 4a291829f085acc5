# DreamerPro (Deng, Jang, Ahn, ICML 2022) on the suite's DreamerV3 core; see README.md.
core: true                 # train.py: NAME, Hyper, build on the DreamerV3 core
suites: [dmc, metaworld]
methods:
  dreamerpro:
    label: DreamerPro (V3 backbone)
  dreamerpro-star:
    label: DreamerPro* (V3 backbone)
