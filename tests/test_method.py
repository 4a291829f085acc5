"""SD's objective on hand-built tensors: masked targets, selective L2, mask head, stop-grad,
and the method table's wiring (DESIGN.md §4)."""
import pytest
import torch

from sd.errors import UserError
from sd.method import (
    MASK_SD_THRESHOLD,
    ReconstructionObjective,
    apply_mask,
    binary_stats,
    frame_iou,
    image_to_float,
    load_method,
    method_names,
)

B, T, H, W, F = 2, 3, 4, 4, 8


class TinyDecoder(torch.nn.Module):
    """features (B,T,F) -> (B,T,C,H,W): a linear map, enough to test gradient flow."""

    def __init__(self, channels):
        super().__init__()
        self.channels = channels
        self.linear = torch.nn.Linear(F, channels * H * W)

    def forward(self, feat):
        return self.linear(feat).view(*feat.shape[:2], self.channels, H, W)


def make_batch(seed=0):
    g = torch.Generator().manual_seed(seed)
    image = torch.randint(0, 256, (B, T, H, W, 3), generator=g, dtype=torch.uint8)
    mask = torch.rand(B, T, H, W, generator=g) > 0.5
    mask_fm = mask.clone()
    mask_fm[..., 0, :] = False          # the mask model misses the top row
    return {"image": image, "mask": mask, "mask_fm": mask_fm}


def test_method_table_is_complete_and_valid():
    names = method_names()
    for required in ["dreamer", "dreamer-star", "sd-gt", "sd-gt-ground", "sd-approx",
                     "as-input", "naive-l2", "no-sg"]:
        assert required in names
    for name in names:
        load_method(name)  # every entry passes validation


@pytest.mark.parametrize("name, expect", [
    ("dreamer", dict(env="distracted", encoder_input="raw", rgb_target="raw", mask_source="none", mask_head=False, selective_l2=False)),
    ("dreamer-star", dict(env="clean", rgb_target="raw", mask_source="none", mask_head=False)),
    ("sd-gt", dict(env="distracted", encoder_input="raw", rgb_target="masked", mask_source="gt", mask_head=False, selective_l2=False)),
    ("sd-gt-ground", dict(rgb_target="masked", mask_source="gt", relevance="with-ground")),
    ("sd-approx", dict(encoder_input="raw", rgb_target="masked", mask_source="model", mask_head=True, head_stop_grad=True, selective_l2=True)),
    ("as-input", dict(encoder_input="masked", rgb_target="masked", mask_source="model", mask_head=True, selective_l2=True)),
    ("naive-l2", dict(encoder_input="raw", rgb_target="masked", mask_source="model", mask_head=False, selective_l2=False)),
    ("no-sg", dict(mask_head=True, head_stop_grad=False, selective_l2=True)),
])
def test_method_wiring_matches_design_table(name, expect):
    spec = load_method(name)
    for key, value in expect.items():
        assert getattr(spec, key) == value, (name, key)


def test_mask_model_override_and_errors():
    assert load_method("sd-approx@persam-1").mask_model == "persam-1"
    assert load_method("sd-approx@persam-1").name == "sd-approx@persam-1"
    with pytest.raises(UserError, match="unknown method 'sd-foo'.*sd-gt"):
        load_method("sd-foo")
    with pytest.raises(UserError, match="no mask model"):
        load_method("sd-gt@segformer-5")


def test_masked_target_is_black_outside_mask():
    batch = make_batch()
    spec = load_method("sd-gt")
    obj = ReconstructionObjective(spec, TinyDecoder)
    target = obj.rgb_target(batch)                                   # (B,T,3,H,W)
    raw = image_to_float(batch["image"])
    inside = batch["mask"].unsqueeze(2).expand_as(target)
    assert torch.equal(target[inside], raw[inside])
    assert torch.all(target[~inside] == -0.5)                      # black in [-0.5, 0.5]
    # the encoder still sees the raw image for SD-GT ...
    assert torch.equal(obj.encoder_input(batch), raw)
    # ... and the masked one (mask_fm) for As Input
    as_input = ReconstructionObjective(load_method("as-input"), TinyDecoder)
    assert torch.equal(as_input.encoder_input(batch), apply_mask(raw, batch["mask_fm"]))


def test_dreamer_image_loss_is_summed_squared_error():
    batch = make_batch()
    obj = ReconstructionObjective(load_method("dreamer"), TinyDecoder)
    pred = torch.zeros(B, T, 3, H, W)
    terms, _ = obj.losses(torch.zeros(B, T, F), pred, batch)
    expected = image_to_float(batch["image"]).square().sum((-3, -2, -1))
    assert set(terms) == {"image"}
    torch.testing.assert_close(terms["image"], expected)


def test_selective_l2_drops_exactly_head_true_fm_false_pixels():
    batch = make_batch()
    obj = ReconstructionObjective(load_method("sd-approx"), TinyDecoder)
    # Force the head's output: sigmoid > 0.9 everywhere in the left half, < 0.9 elsewhere.
    with torch.no_grad():
        obj.mask_head.linear.weight.zero_()
        bias = torch.full((1, H, W), -5.0)
        bias[..., : W // 2] = 5.0
        obj.mask_head.linear.bias.copy_(bias.flatten())
    head_true = torch.zeros(B, T, H, W, dtype=torch.bool)
    head_true[..., : W // 2] = True
    drop = head_true & ~batch["mask_fm"]
    assert drop.any() and (~drop).any()

    pred = torch.zeros(B, T, 3, H, W)
    terms, metrics = obj.losses(torch.zeros(B, T, F), pred, batch)
    sq = (pred - obj.rgb_target(batch)).square()
    expected = (sq * (~drop).unsqueeze(2)).sum((-3, -2, -1))
    torch.testing.assert_close(terms["image"], expected)
    assert metrics["mask/selective_drop_frac"] == pytest.approx(drop.float().mean().item())
    # BCE of the head against mask_fm, summed over pixels
    logits = bias.expand(B, T, 1, H, W)[:, :, 0]
    bce = torch.nn.functional.binary_cross_entropy_with_logits(
        logits, batch["mask_fm"].float(), reduction="none").sum((-2, -1))
    torch.testing.assert_close(terms["mask"], bce)
    assert MASK_SD_THRESHOLD == 0.9


def test_naive_l2_keeps_every_pixel():
    batch = make_batch()
    obj = ReconstructionObjective(load_method("naive-l2"), TinyDecoder)
    assert obj.mask_head is None
    pred = torch.zeros(B, T, 3, H, W)
    terms, metrics = obj.losses(torch.zeros(B, T, F), pred, batch)
    expected = (pred - obj.rgb_target(batch)).square().sum((-3, -2, -1))
    torch.testing.assert_close(terms["image"], expected)
    assert "mask/selective_drop_frac" not in metrics
    assert {"mask/iou_fm", "mask/precision_fm", "mask/recall_fm",
            "mask/precision_dec", "mask/recall_dec"} <= set(metrics)


@pytest.mark.parametrize("name, reaches_features", [("sd-approx", False), ("no-sg", True)])
def test_stop_gradient_on_mask_head_input(name, reaches_features):
    batch = make_batch()
    obj = ReconstructionObjective(load_method(name), TinyDecoder)
    feat = torch.randn(B, T, F, requires_grad=True)      # stands in for [h; z] of the RSSM
    terms, _ = obj.losses(feat, torch.zeros(B, T, 3, H, W), batch)
    (grad_feat,) = torch.autograd.grad(terms["mask"].sum(), feat, allow_unused=True)
    if reaches_features:
        assert grad_feat is not None and grad_feat.abs().sum() > 0
    else:
        assert grad_feat is None or torch.all(grad_feat == 0)
    # the head's own parameters always learn from its loss
    head_grads = torch.autograd.grad(
        obj.losses(feat, torch.zeros(B, T, 3, H, W), batch)[0]["mask"].sum(),
        list(obj.mask_head.parameters()))
    assert any(g.abs().sum() > 0 for g in head_grads)


def test_binary_stats_and_frame_iou():
    pred = torch.tensor([[1, 1, 0, 0]], dtype=torch.bool)
    truth = torch.tensor([[1, 0, 1, 0]], dtype=torch.bool)
    stats = binary_stats(pred, truth)
    assert stats == pytest.approx({"iou": 1 / 3, "precision": 0.5, "recall": 0.5})
    import numpy as np
    a = np.zeros((2, 2, 2), bool)
    b = np.zeros((2, 2, 2), bool)
    a[0, 0, 0] = b[0, 0, 0] = True
    b[0, 1, 1] = True
    np.testing.assert_allclose(frame_iou(a, b), [0.5, 1.0])   # second frame: both empty


def test_qualitative_rows_render_to_png(tmp_path):
    from PIL import Image

    from sd.viz import grid, save_png
    obj = ReconstructionObjective(load_method("sd-approx"), TinyDecoder)
    rows, labels = obj.qualitative_rows(torch.randn(B, T, F), torch.zeros(B, T, 3, H, W),
                                        make_batch(), frames=T)
    assert labels == ["observation", "GT mask", "mask_FM", "head (sigmoid)",
                      "RGB target", "RGB prediction"]
    assert all(len(r) == T for r in rows)
    path = save_png(grid(rows, labels, scale=4), tmp_path / "q.png")
    width, height = Image.open(path).size
    assert height > len(rows) * H * 4 and width > T * W * 4
