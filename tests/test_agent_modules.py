"""Shapes and wiring of every agent module, the config system and the replay."""
import numpy as np
import pytest
import torch

from sd.agent.agent import Agent
from sd.agent.behavior import ActorCritic
from sd.agent.config import SIZES, config_differences, make_config, to_dict
from sd.agent.nets import Decoder, Encoder
from sd.agent.replay import Replay
from sd.agent.rssm import RSSM
from sd.agent.world_model import WorldModel
from sd.errors import UserError
from sd.methods import load_method

B, T, A = 2, 5, 3


def tiny(**sets):
    return make_config(size="tiny", sets=[f"{k}={v}" for k, v in sets.items()]).agent


def fake_batch(rng, b=B, t=T, masks=False):
    batch = dict(image=rng.integers(0, 256, (b, t, 64, 64, 3), dtype=np.uint8),
                 action=rng.uniform(-1, 1, (b, t, A)).astype(np.float32),
                 reward=rng.normal(size=(b, t)).astype(np.float32),
                 is_first=np.zeros((b, t), bool), is_terminal=np.zeros((b, t), bool))
    batch["is_first"][:, 0] = True
    batch["is_first"][0, 3] = True                           # an episode boundary mid-sequence
    if masks:
        batch["mask"] = rng.random((b, t, 64, 64)) > 0.5
        batch["mask_fm"] = rng.random((b, t, 64, 64)) > 0.5
    return batch


def test_encoder_decoder_shapes_and_layout():
    enc = Encoder(depth=8)
    x = torch.rand(B, T, 3, 64, 64) - 0.5
    e = enc(x)
    assert e.shape == (B, T, 8 * 8 * 4 * 4) and enc.out_dim == e.shape[-1]
    dec = Decoder(feat_dim=40, depth=8, out_channels=3)
    y = dec(torch.randn(B, T, 40))
    assert y.shape == (B, T, 3, 64, 64)
    assert Decoder(40, 8, out_channels=1)(torch.randn(B, T, 40)).shape == (B, T, 1, 64, 64)
    # LayerNorm over channels: each pixel's channel vector is normalised
    conv_out = enc.net[:2](x.reshape(-1, 3, 64, 64))
    pre = enc.net[0](x.reshape(-1, 3, 64, 64))
    ln = torch.nn.functional.layer_norm(pre.permute(0, 2, 3, 1), (8,), enc.net[1].norm.weight,
                                        enc.net[1].norm.bias, 1e-3)
    assert torch.allclose(conv_out.permute(0, 2, 3, 1), torch.nn.functional.silu(ln), atol=1e-5)


def test_zero_initialised_output_layers():
    cfg = tiny()
    wm = WorldModel(cfg, load_method("dreamer"), A)
    ac = ActorCritic(cfg, A)
    for layer in (wm.reward_head.out, ac.critic.out):
        assert layer.weight.abs().sum() == 0 and layer.bias.abs().sum() == 0
    assert wm.cont_head.out.weight.abs().sum() > 0


def test_rssm_observe_and_imagine_shapes():
    rssm = RSSM(deter=16, stoch=4, classes=5, units=12, embed_dim=7, action_dim=A)
    embed, action = torch.randn(B, T, 7), torch.rand(B, T, A) * 4 - 2
    is_first = torch.zeros(B, T, dtype=torch.bool)
    is_first[:, 0] = True
    h, z, post, prior = rssm.observe(embed, action, is_first, torch.Generator().manual_seed(0))
    assert h.shape == (B, T, 16) and z.shape == (B, T, 20)
    assert post.shape == prior.shape == (B, T, 4, 5)
    assert torch.allclose(post.exp().sum(-1), torch.ones(B, T, 4), atol=1e-5)
    zz = z.detach().reshape(B, T, 4, 5)
    assert torch.allclose(zz.sum(-1), torch.ones(B, T, 4))
    h2, z2, logits = rssm.img_step(h[:, -1], z[:, -1], torch.randn(B, A))
    assert h2.shape == (B, 16) and z2.shape == (B, 20) and logits.shape == (B, 4, 5)
    # a step of observe equals obs_step with the same randomness
    g1, g2 = torch.Generator().manual_seed(3), torch.Generator().manual_seed(3)
    h, z, _, _ = rssm.observe(embed[:, :1], action[:, :1], is_first[:, :1], g1)
    h0, z0 = torch.zeros(B, 16), torch.zeros(B, 20)
    hs, zs = rssm.obs_step(h0, z0, torch.zeros(B, A), embed[:, 0], torch.ones(B, dtype=torch.bool), g2)
    assert torch.allclose(h[:, 0], hs, atol=1e-6) and torch.allclose(z[:, 0], zs)


def test_rssm_resets_state_at_is_first():
    rssm = RSSM(deter=16, stoch=4, classes=5, units=12, embed_dim=7, action_dim=A)
    embed, action = torch.randn(1, 6, 7), torch.randn(1, 6, A)
    first = torch.zeros(1, 6, dtype=torch.bool)
    first[0, 0] = first[0, 3] = True
    h, *_ = rssm.observe(embed, action, first, torch.Generator().manual_seed(0))
    h_tail, *_ = rssm.observe(embed[:, 3:], action[:, 3:], first[:, 3:], torch.Generator().manual_seed(0))
    assert torch.allclose(h[:, 3], h_tail[:, 0], atol=1e-6)  # history before step 3 is forgotten


@pytest.mark.parametrize("method", ["dreamer", "sd-gt", "sd-approx"])
def test_world_model_loss_terms(method):
    cfg = tiny()
    wm = WorldModel(cfg, load_method(method), A)
    batch = {k: torch.as_tensor(v) for k, v in fake_batch(np.random.default_rng(0), masks=True).items()}
    loss, ctx, metrics = wm.loss(batch, torch.Generator().manual_seed(0))
    assert loss.shape == () and torch.isfinite(loss)
    expected = {"image", "reward", "cont", "dyn", "rep"} | ({"mask"} if method == "sd-approx" else set())
    assert {k[5:] for k in metrics if k.startswith("loss/")} == expected | {"model"}
    assert ctx["feat"].shape == (B, T, cfg.feat_dim)
    assert metrics["loss/dyn"] >= 1.0 - 1e-6                   # free bits
    loss.backward()
    assert wm.encoder.net[0].weight.grad.abs().sum() > 0


def test_missing_loss_scale_is_a_clear_error():
    cfg = tiny()
    wm = WorldModel(cfg, load_method("dreamer"), A)
    wm.extra_terms.append(lambda ctx: ({"novel": ctx["feat"].square().sum(-1)}, {}))
    batch = {k: torch.as_tensor(v) for k, v in fake_batch(np.random.default_rng(0)).items()}
    with pytest.raises(UserError, match="novel"):
        wm.loss(batch)
    cfg.loss_scales["novel"] = 0.5
    loss, _, metrics = wm.loss(batch)
    assert "loss/novel" in metrics


def test_misspelt_loss_scale_stops_the_first_update():
    # --set agent.loss_scales.imgae=0 names no term: it would change nothing, silently
    agent = Agent(tiny(**{"agent.loss_scales.imgae": 0}), load_method("dreamer"), A, seed=0)
    with pytest.raises(UserError, match=r"agent\.loss_scales\.imgae: no loss term .*valid: .*image"):
        agent.update(fake_batch(np.random.default_rng(0)))
    # a default without a term in this run (mask, for dreamer) and a baseline's own term pass
    agent = Agent(tiny(**{"agent.loss_scales.mask": 2, "agent.loss_scales.novel": 0.5}),
                  load_method("dreamer"), A, seed=0)
    agent.wm.extra_terms.append(lambda ctx: ({"novel": ctx["feat"].square().sum(-1)}, {}))
    assert "loss/novel" in agent.update(fake_batch(np.random.default_rng(0)))


def test_agent_update_and_act():
    cfg = tiny()
    agent = Agent(cfg, load_method("dreamer"), A, seed=0)
    m = agent.update(fake_batch(np.random.default_rng(0)))
    for key in ("loss/image", "loss/actor", "loss/critic", "grad/model", "actor/entropy"):
        assert np.isfinite(float(m[key])), key
    obs = {"image": np.zeros((64, 64, 3), np.uint8)}
    state = agent.initial_state()
    action, state = agent.act(obs, state, True)
    assert action.shape == (A,) and action.dtype == np.float32 and np.abs(action).max() <= 1
    # mode: the policy's mode at the new latent state (latents are still sampled, as in v1);
    # a sample from the same latent state differs from it
    a2, (h, z, _) = agent.act(obs, state, False, mode="mode", generator=torch.Generator().manual_seed(5))
    a3, (h3, z3, _) = agent.act(obs, state, False, generator=torch.Generator().manual_seed(5))
    with torch.no_grad():
        expected = agent.ac.policy(torch.cat([h, z], -1)).mode().clamp(-1, 1)[0].numpy()
    assert a2.shape == (A,) and np.allclose(a2, expected)
    assert torch.equal(h, h3) and torch.equal(z, z3) and not np.allclose(a2, a3)


def test_imagine_with_the_policy_or_given_actions():
    agent = Agent(tiny(), load_method("dreamer"), A, seed=0)
    wm, ac, n = agent.wm, agent.ac, 4
    h, z = torch.randn(n, wm.rssm.deter), torch.zeros(n, wm.rssm.stoch * wm.rssm.classes)
    with torch.no_grad():
        feats, actions, ents = ac.imagine(wm, h, z, torch.Generator().manual_seed(1))
        H = ac.cfg.imag_horizon
        assert feats.shape[0] == H + 1 and actions.shape == (H, n, A) and ents.shape == (H, n)
        g = torch.Generator().manual_seed(1)                       # the same rollout by hand
        hh, zz = h, z
        for t in range(H):
            torch.testing.assert_close(ac.policy(torch.cat([hh, zz], -1)).sample(g), actions[t])
            hh, zz, _ = wm.rssm.img_step(hh, zz, actions[t], g)
        torch.testing.assert_close(feats[-1], torch.cat([hh, zz], -1))
        # open loop: the given actions, no policy draws
        given = torch.rand(H, n, A) * 2 - 1
        looped, taken, none = ac.imagine(wm, h, z, torch.Generator().manual_seed(2), actions=given)
        assert none is None and torch.equal(taken, given)
        g, hh, zz = torch.Generator().manual_seed(2), h, z
        for t in range(H):
            hh, zz, _ = wm.rssm.img_step(hh, zz, given[t], g)
        torch.testing.assert_close(looped[-1], torch.cat([hh, zz], -1))
        short, _, _ = ac.imagine(wm, h, z, torch.Generator().manual_seed(1), horizon=3)
        torch.testing.assert_close(short, feats[:4])                 # a prefix of the same rollout
        with pytest.raises(ValueError, match="2 actions given for a horizon of 9"):
            ac.imagine(wm, h, z, torch.Generator().manual_seed(1), horizon=9, actions=actions[:2])
        few, _, _ = ac.imagine(wm, h, z, torch.Generator().manual_seed(1), horizon=2, actions=actions)
        assert few.shape[0] == 3                                      # the first 2 of them


def masked_by_hand(image, mask):
    """(H,W,3) uint8 -> (3,H,W) float32 in [-0.5, 0.5], black (-0.5) outside mask."""
    x = image.astype(np.float64) / 255.0 - 0.5
    if mask is not None:
        x = np.where(mask[..., None], x, -0.5)
    return torch.from_numpy(x.transpose(2, 0, 1).astype(np.float32))


class _FakeEnv:
    """Three-step episodes of random frames, GT mask and parts (3 parts), like SDEnv's obs."""

    def __init__(self):
        self.rng = np.random.default_rng(0)
        self.t = 0

    def _obs(self):
        parts = self.rng.integers(0, 4, (64, 64)).astype(np.uint8)
        return {"image": self.rng.integers(0, 256, (64, 64, 3), dtype=np.uint8),
                "mask": parts > 0, "parts": parts}

    def reset(self, seed=None):
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        self.t += 1
        return self._obs(), 0.0, False, self.t >= 3, {}


@pytest.mark.parametrize("method, masked_by", [("as-input@corrupt-drop0.5", "mask_fm"),
                                               ("sd-approx@corrupt-drop0.5", None),
                                               ("sd-gt", None)])
def test_acting_feeds_the_encoder_what_the_method_prescribes(method, masked_by):
    """At test time (evaluate, through the Driver and the mask obs hook) As Input's encoder
    sees the observation masked by mask_fm, never by the GT mask; other methods see it raw
    and need no mask to act."""
    from sd.agent.driver import Driver, evaluate
    from sd.masks import load_mask_source, make_obs_hook

    spec = load_method(method)
    assert spec.needs_mask_at_test == (masked_by is not None)
    agent = Agent(tiny(), spec, A, seed=0)
    seen, given = [], []
    agent.wm.encoder.register_forward_pre_hook(lambda module, args: seen.append(args[0].clone()))
    hook = make_obs_hook(load_mask_source("corrupt-drop0.5", seed=0))
    driver = Driver(_FakeEnv(), lambda obs: given.append(hook(obs)) or given[-1])
    evaluate(agent, driver, 1, [0], "mode", torch.Generator().manual_seed(0))
    assert len(seen) == len(given) - 1 == 3                    # the last obs is not acted on
    differs = 0
    for x, obs in zip(seen, given):
        assert x.shape == (1, 1, 3, 64, 64)
        want = masked_by_hand(obs["image"], obs[masked_by] if masked_by else None)
        torch.testing.assert_close(x[0, 0], want, rtol=0, atol=1e-7)
        if masked_by:
            gt_masked = masked_by_hand(obs["image"], obs["mask"])
            differs += not torch.allclose(x[0, 0], gt_masked)
    if masked_by:
        assert differs == len(seen)                            # mask_fm != GT in every frame
        with pytest.raises(KeyError):                          # no mask_fm, no action
            agent.act({"image": given[0]["image"]}, agent.initial_state(), True)
    else:
        agent.act({"image": given[0]["image"]}, agent.initial_state(), True)


def test_update_is_deterministic_given_seed():
    metrics = []
    for _ in range(2):
        torch.manual_seed(0)
        agent = Agent(tiny(), load_method("dreamer"), A, seed=7)
        for _ in range(2):
            m = agent.update(fake_batch(np.random.default_rng(1)))
        metrics.append({k: float(v) for k, v in m.items()})
    assert metrics[0] == metrics[1]


def test_config_presets_and_overrides():
    s = make_config(size="s")
    assert (s.agent.deter, s.agent.units, s.agent.cnn_depth, s.agent.stoch, s.agent.classes) == (512, 512, 32, 32, 32)
    assert s.agent.discount == pytest.approx(0.997, abs=1e-4)
    assert set(SIZES) >= {"tiny", "xs", "s"}
    c = make_config(size="tiny", sets=["agent.units=48", "train_ratio=64", "agent.loss_scales.image=2"])
    assert c.agent.units == 48 and c.train_ratio == 64.0 and c.agent.loss_scales["image"] == 2.0
    assert config_differences(to_dict(s), to_dict(c))
    assert config_differences(to_dict(s), to_dict(make_config(size="s", steps=5))) == []
    # a run started before a field existed: the field at its default is no difference,
    # at another value it is; a field the old config has and the new one lacks differs
    old = to_dict(s)
    del old["agent"]["unimix"], old["eval_policy"]
    assert config_differences(old, to_dict(s)) == []
    assert config_differences(old, to_dict(make_config(size="s", sets=["eval_policy=mode"]))) == ["eval_policy"]
    assert config_differences(to_dict(s), old) == ["agent.unimix", "eval_policy"]
    # what a run used, recorded only by later versions (the mask model's digest): its
    # absence is no difference, another recorded value is
    del old["mask_model_digest"]
    fit = make_config(size="s", sets=["mask_model_digest=abc"])
    assert config_differences(old, to_dict(fit)) == []
    refit = make_config(size="s", sets=["mask_model_digest=def"])
    assert config_differences(to_dict(fit), to_dict(refit)) == ["mask_model_digest"]


@pytest.mark.parametrize("kwargs,match", [
    (dict(size="huge"), "unknown size 'huge'; valid: cpu, m, s, tiny, xs"),
    (dict(sets=["agent.unit=3"]), "unknown config key 'agent.unit'"),
    (dict(sets=["noequals"]), "key=value"),
    (dict(sets=["agent.units=abc"]), "not a valid int"),
    (dict(sets=["device=tpu"]), "device='tpu'; valid: cpu, cuda"),
    (dict(train_ratio=-1), "train_ratio must be positive, got -1"),
    (dict(prefill=-5), "prefill must be >= 0, got -5"),
    (dict(sets=["threads=-2"]), "threads must be >= 0, got -2"),
])
def test_config_errors(kwargs, match):
    with pytest.raises(UserError, match=match):
        make_config(**kwargs)


def _step(i, a=2):
    return {"image": np.full((4, 4, 3), i % 256, np.uint8), "action": np.full(a, i, np.float32),
            "reward": np.float32(i), "is_first": i % 7 == 0, "is_last": False, "is_terminal": False}


def test_replay_sampling_windows_and_is_first():
    replay = Replay(capacity=100, chunk=16, seed=0)
    for i in range(50):
        replay.add(_step(i))
    s = replay.sample(8, 10)
    assert s["image"].shape == (8, 10, 4, 4, 3) and s["image"].dtype == np.uint8
    assert s["action"].shape == (8, 10, 2)
    assert s["is_first"][:, 0].all()
    r = s["reward"]
    assert (np.diff(r, axis=1) == 1).all()                   # consecutive windows (across chunks)


def test_replay_capacity_and_persistence(tmp_path):
    replay = Replay(capacity=40, chunk=16, directory=tmp_path, seed=0)
    for i in range(100):
        replay.add(_step(i))
    assert len(replay) == 40 and replay.start == 60
    assert replay.sample(64, 5)["reward"].min() >= 60
    # evicted chunks leave memory, their files stay for the last checkpoint's resume ...
    assert set(replay.chunks) == {3, 4, 5, 6} and len(list(tmp_path.glob("*.npz"))) == 6
    early = Replay(capacity=40, chunk=16, directory=tmp_path, seed=0)
    early.load_state_dict({**replay.state_dict(), "count": 64, "partial": {}}, prune=False)
    assert early.start == 24 and early.gather(np.arange(24, 64))["reward"].tolist() == list(range(24, 64))
    state = replay.state_dict()
    replay.release(state)                                       # ... until a newer one is written
    assert sorted(p.name for p in tmp_path.glob("*.npz")) == ["000003.npz", "000004.npz", "000005.npz"]
    expected = replay.sample(4, 8)
    restored = Replay(capacity=40, chunk=16, directory=tmp_path, seed=123)
    restored.load_state_dict(state)
    replay.rng.bit_generator.state = state["rng"]
    assert len(restored) == len(replay)
    got = restored.sample(4, 8)
    want = replay.sample(4, 8)
    for k in want:
        np.testing.assert_array_equal(got[k], want[k])
    assert expected["reward"].shape == (4, 8)

    # a reader of a run still training (an older checkpoint, newer chunk files) leaves them
    older = {**state, "count": 90, "partial": {}}             # chunks 3-4 full; 5 came after it
    Replay(capacity=40, chunk=16, directory=tmp_path, seed=0).load_state_dict(older, prune=False)
    assert len(list(tmp_path.glob("*.npz"))) == 3
    Replay(capacity=40, chunk=16, directory=tmp_path, seed=0).load_state_dict(older)   # a resume prunes
    assert sorted(p.name for p in tmp_path.glob("*.npz")) == ["000003.npz", "000004.npz"]
