# NM512/dreamerv3-torch, a second DreamerV3 implementation driven at the study's budget
# (README.md). Its driver runs the peer's own clean DMC wrapper: DMC tasks only.
suites: [dmc]
methods:
  dreamerv3-torch:
    label: DreamerV3 (dreamerv3-torch)
