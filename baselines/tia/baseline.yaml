# TIA (Fu et al., ICML 2021) on the suite's DreamerV3 core (README.md). DMC only: the SD
# paper leaves TIA out of Meta-World (its appendix on Meta-World), and so does the study.
core: true                 # train.py: NAME, Hyper, build on the DreamerV3 core
suites: [dmc]
methods:
  tia:
    label: TIA (V3 backbone)
  tia-star:
    label: TIA* (V3 backbone)
