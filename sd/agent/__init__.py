"""DreamerV3 (paper-v1 recipe) in PyTorch: the base learner of every method in the suite.

    from sd.agent.config import make_config      # RunConfig (run) + AgentConfig (agent)
    from sd.agent.train import train             # train(cfg, obs_hook_factory=...) -> summary
    from sd.agent.agent import Agent             # world model + actor-critic + optimisers

Modules: config (dataclasses, size presets, --set), maths (symlog, two-hot, latents,
returns), nets (MLP, CNN encoder/decoder), rssm, world_model (named loss terms),
behavior (actor-critic in imagination), agent, replay, driver (env loop, eval), runlog,
train (loop, resume), checkpoint (the no-pickle checkpoint format, RNG states), bench (`sd bench agent`), cli (`sd train`).
This file imports nothing heavy so that `sd --help` stays instant.
"""
