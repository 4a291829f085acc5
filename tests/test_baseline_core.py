"""The general extension points that baselines on the DreamerV3 core use (sd/agent/baseline.py,
the world model's decoder-free spec and training view, the agent's post-model hooks and
extra optimisers, `baseline.*` hyperparameters, run.yaml as `sd train --config`)."""
import argparse
from dataclasses import dataclass

import pytest
import torch
import yaml

from sd.agent.agent import Agent
from sd.agent.baseline import baseline_spec, resolve_hyper
from sd.agent.bench import random_batch
from sd.agent.cli import add_train_arguments, config_from_args
from sd.agent.config import make_config
from sd.errors import UserError


def tiny_cfg():
    return make_config(size="tiny", sets=["agent.batch_size=2", "agent.batch_length=8"]).agent


def test_a_decoder_free_spec_builds_no_decoder_and_no_image_term():
    spec = baseline_spec("mybl", "mybl", "test", rgb_target="none")
    agent = Agent(tiny_cfg(), spec, action_dim=2)
    assert agent.wm.decoder is None
    _, ctx, stats = agent.wm.loss({k: torch.as_tensor(v) for k, v in random_batch(2, 8, 2).items()})
    assert "loss/image" not in stats and ctx["rgb"] is None
    assert {"loss/reward", "loss/cont", "loss/dyn", "loss/rep"} <= set(stats)


def test_clean_variant_and_bad_names():
    assert baseline_spec("mybl-star", "mybl", "t").env == "clean"
    assert baseline_spec("mybl", "mybl", "t").env == "distracted"
    with pytest.raises(UserError, match="mybl, mybl-star"):
        baseline_spec("other", "mybl", "t")
    with pytest.raises(UserError, match="no mask head"):
        baseline_spec("mybl", "mybl", "t", rgb_target="none", mask_head=True)


def test_train_view_applies_in_training_only():
    spec = baseline_spec("mybl", "mybl", "t")
    agent = Agent(tiny_cfg(), spec, action_dim=2)
    seen = []

    def view(x, generator):
        seen.append(agent.wm.training)
        return x * 0.0

    agent.wm.train_view = view
    batch = {k: torch.as_tensor(v) for k, v in random_batch(2, 8, 2).items()}
    agent.wm.train()
    _, ctx, _ = agent.wm.loss(batch)
    assert seen == [True] and torch.all(ctx["encoder_input"] == 0)
    agent.wm.eval()
    _, ctx, _ = agent.wm.loss(batch)
    assert seen == [True] and ctx["encoder_input"].abs().sum() > 0


class _Dual(Agent):
    """A baseline-like agent: a parameter outside the model optimiser, stepped by a hook."""

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        self.multiplier = torch.nn.Parameter(torch.zeros(()))
        self.extra_optimizers["dual"] = torch.optim.Adam([self.multiplier], lr=0.1)
        self.calls = 0
        self.add_post_model_hook(self._dual_step)

    def _dual_step(self, ctx):
        self.calls += 1
        kl = ctx["post"].detach().float().mean()          # any detached quantity
        loss = -self.multiplier * (kl - 1e9)              # pushes the multiplier down
        self.extra_optimizers["dual"].zero_grad()
        loss.backward()
        self.extra_optimizers["dual"].step()
        return {"dual/multiplier": self.multiplier.detach()}


def test_post_model_hooks_run_each_update_and_their_optimisers_are_checkpointed():
    spec = baseline_spec("mybl", "mybl", "t")
    agent = _Dual(tiny_cfg(), spec, action_dim=2)
    for i in range(2):
        metrics = agent.update(random_batch(2, 8, 2, seed=i))
    assert agent.calls == 2 and float(metrics["dual/multiplier"]) < 0
    state = agent.full_state()
    assert state["extra_opts"]["dual"]["state"]               # Adam moments saved
    other = _Dual(tiny_cfg(), spec, action_dim=2)
    other.load_full_state(state)
    assert torch.equal(other.multiplier, agent.multiplier)
    del other.extra_optimizers["dual"]                        # same modules, optimiser missing
    with pytest.raises(ValueError, match="optimisers"):
        other.load_full_state(state)


@dataclass
class Hyper:
    prototypes: int = 2500
    temperature: float = 0.1
    frozen: bool = False
    target: float | None = None      # None = "the preset's"


def test_baseline_hyperparameters_are_checked_and_coerced():
    hyper = resolve_hyper("mybl", Hyper, {"prototypes": "100", "frozen": "true"})
    assert hyper == Hyper(prototypes=100, temperature=0.1, frozen=True)
    # YAML reads 1e-5 as a string; the declared type of an optional field still applies
    assert resolve_hyper("mybl", Hyper, {"target": "1e-5"}).target == 1e-5
    with pytest.raises(UserError, match="unknown mybl hyperparameter 'nope'.*prototypes"):
        resolve_hyper("mybl", Hyper, {"nope": 1})
    with pytest.raises(UserError, match="prototypes=1.5 is not a valid int"):
        resolve_hyper("mybl", Hyper, {"prototypes": 1.5})


@pytest.mark.parametrize("given,bool_value", [("true", True), ("False", False), ("1", True), ("0", False)])
def test_a_baseline_hyperparameter_and_a_config_field_read_a_value_alike(given, bool_value):
    """One rule for --set values: a bool from true/false/1/0, an int from "3.0"."""
    assert resolve_hyper("mybl", Hyper, {"frozen": given}).frozen is bool_value
    assert make_config(size="tiny", sets=[f"keep_checkpoint={given}"]).keep_checkpoint is bool_value
    assert resolve_hyper("mybl", Hyper, {"prototypes": "3.0"}).prototypes == 3
    assert make_config(size="tiny", sets=["agent.units=3.0"]).agent.units == 3
    for bad in ("maybe", "2"):      # (a --set value is YAML: "yes" is true there)
        with pytest.raises(UserError, match=f"frozen={bad!r} is not a valid bool"):
            resolve_hyper("mybl", Hyper, {"frozen": bad})
        with pytest.raises(UserError, match=f"keep_checkpoint='?{bad}'? is not a valid bool"):
            make_config(size="tiny", sets=[f"keep_checkpoint={bad}"])


def _args(argv):
    p = argparse.ArgumentParser()
    add_train_arguments(p, "test methods")
    return p.parse_args(argv)


def test_run_yaml_carries_every_setting_and_flags_override_it(tmp_path):
    run_yaml = tmp_path / "run.yaml"
    run_yaml.write_text(yaml.safe_dump({
        "task": "dmc/cheetah-run", "method": "mybl-star", "seed": 3, "steps": 800, "size": "tiny",
        "train_ratio": 64.0, "agent.batch_length": 32, "baseline.prototypes": 10}))
    cfg = config_from_args(_args(["--config", str(run_yaml), "--out", "x"]), default_method="mybl")
    assert (cfg.task, cfg.method, cfg.seed, cfg.steps, cfg.size) == ("dmc/cheetah-run", "mybl-star", 3, 800, "tiny")
    assert cfg.train_ratio == 64.0 and cfg.agent.batch_length == 32 and cfg.baseline == {"prototypes": 10}
    cfg = config_from_args(_args(["--config", str(run_yaml), "--out", "x", "--seed", "5",
                                  "--set", "baseline.temperature=0.5"]))
    assert cfg.seed == 5 and cfg.baseline == {"prototypes": 10, "temperature": 0.5}
    bare = tmp_path / "bare.yaml"
    bare.write_text("steps: 10\n")
    with pytest.raises(UserError, match="--task is required"):
        config_from_args(_args(["--config", str(bare), "--out", "x"]))
    assert config_from_args(_args(["--task", "dmc/cheetah-run", "--steps", "9", "--out", "x"]),
                            default_method="mybl").method == "mybl"
