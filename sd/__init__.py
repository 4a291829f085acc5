"""Segmentation Dreamer: task-relevant reconstruction for visual control with distractions.

Subpackages:
    sd.envs       distracted DMC / Meta-World environments with ground-truth relevance masks
    sd.agent      DreamerV3 in PyTorch (world model, actor-critic, replay, training loop)
    sd.methods    the method table (configs/methods.yaml), torch-free
    sd.objective  Segmentation Dreamer's change to the agent (targets, mask head, selective L2)
    sd.masks      foundation-model masks (examples, SegFormer, PerSAM, corrupted GT) and
                  their agreement with the ground truth (sd.masks.metrics)
"""
# Importing sd changes nothing in the process. The entry points (the `sd` CLI, train(),
# the bench subprocesses, scripts/) call sd.runtime.configure_process(), which applies the
# measured defaults: headless rendering, OMP_WAIT_POLICY=PASSIVE, glibc malloc tuning.

__version__ = "0.1.0"
