# A uniform random policy (README.md in baselines/): the floor every curve should clear.
# Every suite; not on the DreamerV3 core (evaluate.py acts without a model).
methods:
  random:
    label: Random
