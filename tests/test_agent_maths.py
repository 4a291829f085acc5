"""DreamerV3 maths on hand-computed cases: symlog, two-hot, categorical latents, free-bits
KL, the bounded normal policy, lambda returns and percentile return normalisation."""
import math

import numpy as np
import pytest
import torch

from sd.agent import maths


def test_symlog_symexp_inverse_and_values():
    x = torch.tensor([-1e4, -20.0, -1.0, 0.0, 0.5, 1.0, 1e3])
    assert torch.allclose(maths.symexp(maths.symlog(x)), x, rtol=1e-5)
    assert maths.symlog(torch.tensor(1.0)).item() == pytest.approx(math.log(2.0))
    assert maths.symlog(torch.tensor(-1.0)).item() == pytest.approx(-math.log(2.0))
    assert maths.symlog(torch.tensor(0.0)).item() == 0.0


def test_twohot_round_trip_and_weights():
    bins = torch.linspace(-20, 20, 255)
    x = torch.tensor([-300.0, -3.3, 0.0, 0.1, 7.0, 1234.0])
    enc = maths.twohot_encode(x, bins)
    assert torch.allclose(enc.sum(-1), torch.ones(6))
    assert ((enc > 0).sum(-1) <= 2).all()
    assert torch.allclose(maths.twohot_decode(enc, bins), x, rtol=1e-4, atol=1e-5)
    # a value exactly on a bin is one-hot; halfway between two bins splits 0.5 / 0.5
    step = (bins[1] - bins[0]).item()
    on = maths.symexp(bins[100:101])
    assert maths.twohot_encode(on, bins)[0, 100].item() == pytest.approx(1.0, abs=1e-5)
    mid = maths.symexp(bins[100:101] + step / 2)
    enc_mid = maths.twohot_encode(mid, bins)[0]
    assert enc_mid[100].item() == pytest.approx(0.5, abs=1e-4)
    assert enc_mid[101].item() == pytest.approx(0.5, abs=1e-4)
    # values beyond the range clip to the end bins
    assert maths.twohot_encode(torch.tensor([1e12]), bins)[0, -1].item() == pytest.approx(1.0)


def test_twohot_log_prob_is_cross_entropy_with_encoding():
    bins = torch.linspace(-20, 20, 255)
    logits = torch.randn(3, 255)
    x = torch.tensor([0.3, -5.0, 40.0])
    dist = maths.TwoHot(logits, bins)
    expected = (maths.twohot_encode(x, bins) * torch.log_softmax(logits, -1)).sum(-1)
    assert torch.allclose(dist.log_prob(x), expected, atol=1e-5)
    # zero logits (zero-initialised output layer) predict exactly 0
    assert maths.TwoHot(torch.zeros(2, 255), bins).mean().abs().max().item() < 1e-5


def test_unimix_and_straight_through_sample():
    logits = torch.tensor([[[10.0, 0.0, -10.0, 0.0]]], requires_grad=True)   # (1, 1, 4)
    mixed = maths.unimix_logits(logits, 0.01)
    probs = mixed.exp()
    assert torch.allclose(probs.sum(-1), torch.ones(1, 1))
    assert probs.min().item() >= 0.01 / 4 - 1e-7          # every class keeps >= 1%/C
    g = torch.Generator().manual_seed(0)
    sample = maths.sample_onehot(mixed, g)
    assert torch.allclose(sample.detach().sum(-1), torch.ones(1, 1))
    assert set(sample.detach().flatten().round().tolist()) <= {0.0, 1.0}
    (sample * torch.arange(4.0)).sum().backward()          # gradients flow straight through
    assert logits.grad is not None and logits.grad.abs().sum() > 0


def test_onehot_sample_frequencies_follow_probs():
    probs = torch.tensor([0.7, 0.2, 0.1])
    logits = probs.log().expand(20000, 1, 3)
    s = maths.sample_onehot(logits, torch.Generator().manual_seed(1)).detach()
    freq = s.mean((0, 1))
    assert torch.allclose(freq, probs, atol=0.02)


def test_free_bits_kl():
    post = maths.unimix_logits(torch.randn(5, 4, 3) * 3, 0.01)
    prior = maths.unimix_logits(torch.randn(5, 4, 3) * 3, 0.01)
    kl = (post.exp() * (post - prior)).sum((-2, -1))
    dyn, rep, raw = maths.kl_losses(post, prior, free_nats=1.0)
    assert torch.allclose(raw, kl)
    assert torch.allclose(dyn, kl.clamp(min=1.0)) and torch.allclose(rep, kl.clamp(min=1.0))
    same = maths.kl_losses(post, post, 1.0)[0]
    assert torch.allclose(same, torch.ones(5))             # KL 0 is clipped up to 1 nat
    # dyn sends gradient only to the prior, rep only to the posterior
    p = post.clone().requires_grad_()
    q = prior.clone().requires_grad_()
    dyn, rep, _ = maths.kl_losses(p, q, 0.0)
    gp, gq = torch.autograd.grad(dyn.sum(), (p, q), allow_unused=True)
    assert gp is None or gp.abs().sum() == 0
    assert gq.abs().sum() > 0
    gp, gq = torch.autograd.grad(rep.sum(), (p, q), allow_unused=True)
    assert gp.abs().sum() > 0 and (gq is None or gq.abs().sum() == 0)


def test_bounded_normal():
    dist = maths.BoundedNormal(torch.tensor([[100.0, 0.0]]), torch.tensor([[-100.0, 100.0]]), 0.1, 1.0)
    assert torch.allclose(dist.mean, torch.tensor([[1.0, 0.0]]))
    assert torch.allclose(dist.std, torch.tensor([[0.1, 1.0]]))
    expected = 0.5 * math.log(2 * math.pi * math.e) * 2 + math.log(0.1)
    assert dist.entropy().item() == pytest.approx(expected, rel=1e-5)
    x = torch.tensor([[0.9, 0.5]])
    lp = -0.5 * ((0.1 / 0.1) ** 2 + 0.25) - math.log(0.1) - math.log(2 * math.pi)
    assert dist.log_prob(x).item() == pytest.approx(lp, rel=1e-5)


def test_lambda_returns_hand_computed():
    # H = 2, one trajectory: r1 = 1, r2 = 2; v0..v2 = 10, 20, 30; discount d = 0.5, lam = 0.5
    reward = torch.tensor([[1.0], [2.0]])
    value = torch.tensor([[10.0], [20.0], [30.0]])
    disc = torch.full((2, 1), 0.5)
    ret = maths.lambda_returns(reward, value, disc, 0.5)
    r1 = 2 + 0.5 * 30                                       # R_1 = r_2 + d * v_2 = 17
    r0 = 1 + 0.5 * ((1 - 0.5) * 20 + 0.5 * r1)              # 1 + 0.5 * (10 + 8.5) = 10.25
    assert ret.squeeze(-1).tolist() == pytest.approx([r0, r1])
    # lam = 0 is one-step TD, lam = 1 is the discounted Monte-Carlo return bootstrapped at H
    assert maths.lambda_returns(reward, value, disc, 0.0).squeeze(-1).tolist() == pytest.approx([11.0, 17.0])
    assert maths.lambda_returns(reward, value, disc, 1.0).squeeze(-1).tolist() == pytest.approx(
        [1 + 0.5 * 2 + 0.25 * 30, 17.0])


def test_return_norm_percentile_ema():
    norm = maths.ReturnNorm(decay=0.99, max_=1.0, low=5.0, high=95.0)
    x = torch.arange(101.0)                                  # P5 = 5, P95 = 95
    norm.update(x)
    assert norm.low.item() == pytest.approx(0.05)
    assert norm.high.item() == pytest.approx(0.95)
    assert norm.scale().item() == pytest.approx(1.0)          # max(1, 0.9) = 1
    for _ in range(2000):
        norm.update(x)
    assert norm.low.item() == pytest.approx(5.0, rel=1e-3)
    assert norm.scale().item() == pytest.approx(90.0, rel=1e-3)
    ref = np.percentile(np.random.default_rng(0).normal(size=1000), [5, 95])
    n2 = maths.ReturnNorm(decay=0.0)
    n2.update(torch.tensor(np.random.default_rng(0).normal(size=1000)))
    assert [n2.low.item(), n2.high.item()] == pytest.approx(list(ref), rel=1e-5)
