"""The tiny agent learns: on a small fixed dataset (a square moved by the actions, reward =
its horizontal position), a few hundred updates cut the image and reward losses."""

import numpy as np
import torch

from sd.agent.agent import Agent
from sd.agent.config import make_config
from sd.methods import load_method
from tests.helpers import square_dataset


def test_tiny_model_fits_fixed_dataset():
    torch.manual_seed(0)
    torch.set_num_threads(1)  # a shared 2-core machine: one thread avoids OpenMP contention
    cfg = make_config(size="tiny", sets=["agent.batch_size=4", "agent.batch_length=16",
                                         "agent.model_lr=6e-4"]).agent
    agent = Agent(cfg, load_method("dreamer"), 2, seed=0)
    replay = square_dataset(np.random.default_rng(0))
    history = [agent.update(replay.sample(4, 16)) for _ in range(160)]
    first = {k: np.mean([float(m[k]) for m in history[:10]]) for k in ("loss/image", "loss/reward")}
    last = {k: np.mean([float(m[k]) for m in history[-20:]]) for k in ("loss/image", "loss/reward")}
    # measured: image 2417 -> 116 (x0.05), reward 5.45 -> 2.43 (x0.45; 5.54 = log 255 is
    # the zero-initialised head's uniform prediction)
    assert last["loss/image"] < 0.15 * first["loss/image"], (first, last)
    assert last["loss/reward"] < 0.65 * first["loss/reward"], (first, last)
    assert all(np.isfinite(float(m["loss/actor"])) and np.isfinite(float(m["loss/critic"])) for m in history)
