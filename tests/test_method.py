"""SD's objective on hand-built tensors: masked targets, selective L2, mask head, stop-grad,
and the method table's wiring (docs/design.md §4)."""
import pytest
import torch

from sd.errors import UserError
from sd.masks.metrics import binary_stats, frame_iou
from sd.methods import clean_twin, load_method, method_names, twin_base
from sd.objective import MASK_SD_THRESHOLD, ReconstructionObjective, apply_mask, image_to_float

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
    mask_fm[..., 0, :] = False          # the mask model misses the top row ...
    mask_fm[..., -1, :] = True          # ... and claims the whole bottom row
    assert (mask & ~mask_fm).any() and (mask_fm & ~mask).any()
    return {"image": image, "mask": mask, "mask_fm": mask_fm}


def by_hand(batch, mask_key=None):
    """(B,T,3,H,W) float32 image in [-0.5, 0.5], black (-0.5) outside batch[mask_key]:
    written from the definition with no sd.objective helper, so the tests below do not
    check the code against itself."""
    image = batch["image"].double() / 255.0 - 0.5                  # (B,T,H,W,3)
    if mask_key is not None:
        keep = batch[mask_key].unsqueeze(-1)                        # (B,T,H,W,1)
        image = torch.where(keep, image, torch.full_like(image, -0.5))
    return image.permute(0, 1, 4, 2, 3).float()


def summed_sq(pred, target, keep=None):
    """sum over (3,H,W) of (pred - target)^2, pixels outside `keep` (B,T,H,W) left out."""
    err = (pred.double() - target.double()) ** 2
    if keep is not None:
        err = err * keep.unsqueeze(2).double()
    return err.sum((-3, -2, -1)).float()


def logit(p):
    return float(torch.logit(torch.tensor(p, dtype=torch.float64)))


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


def test_clean_twins_in_the_method_table_differ_from_their_base_only_by_env():
    # the `-star` convention (sd.methods.clean_twin): the figures shade NAME-star as NAME on
    # the clean env, and baselines build NAME-star's spec from it, so a row named NAME-star
    # must be NAME's wiring with env=clean
    twins = [name for name in method_names() if twin_base(name)]
    assert "dreamer-star" in twins
    for name in twins:
        base, twin = load_method(twin_base(name)), load_method(name)
        assert clean_twin(twin_base(name)) == name
        assert (base.env, twin.env) == ("distracted", "clean"), name
        differ = {k for k, v in twin.to_dict().items() if base.to_dict()[k] != v}
        assert differ <= {"name", "description", "env"}, (name, differ)
    assert twin_base("dreamer") is None and twin_base("sd-approx@persam-1") is None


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
    torch.testing.assert_close(raw, by_hand(batch), rtol=0, atol=1e-7)
    torch.testing.assert_close(apply_mask(raw, batch["mask"]), by_hand(batch, "mask"), rtol=0, atol=1e-7)
    # SD-GT masks with the GT mask, never with mask_fm (they differ in this batch)
    torch.testing.assert_close(target, by_hand(batch, "mask"), rtol=0, atol=1e-7)
    assert not torch.allclose(target, by_hand(batch, "mask_fm"))
    # the encoder still sees the raw image for SD-GT ...
    torch.testing.assert_close(obj.encoder_input(batch), by_hand(batch), rtol=0, atol=1e-7)
    # ... and the one masked by mask_fm (not the GT mask) for As Input
    as_input = ReconstructionObjective(load_method("as-input"), TinyDecoder)
    got = as_input.encoder_input(batch)
    torch.testing.assert_close(got, by_hand(batch, "mask_fm"), rtol=0, atol=1e-7)
    assert not torch.allclose(got, by_hand(batch, "mask"))


def test_dreamer_image_loss_is_summed_squared_error():
    batch = make_batch()
    obj = ReconstructionObjective(load_method("dreamer"), TinyDecoder)
    pred = torch.zeros(B, T, 3, H, W)
    terms, _ = obj.losses(torch.zeros(B, T, F), pred, batch)
    expected = summed_sq(pred, by_hand(batch))
    assert set(terms) == {"image"}
    torch.testing.assert_close(terms["image"], expected)


# Head probabilities per image column, and which of them count as mask_SD (> 0.9), written
# out by hand: 0.95 and 0.91 are in, 0.8 and 0.89 are out (0.5 vs 0.9 would not be caught
# by 0.993 / 0.007).
HEAD_PROBS = (0.95, 0.8, 0.91, 0.89)
HEAD_IN_MASK_SD = torch.tensor([True, False, True, False])


def force_head(obj, probs=HEAD_PROBS):
    """Make the (linear) mask head output logit(probs[w]) at every pixel of column w."""
    with torch.no_grad():
        obj.mask_head.linear.weight.zero_()
        bias = torch.tensor([logit(p) for p in probs]).expand(1, H, W).contiguous()
        obj.mask_head.linear.bias.copy_(bias.flatten())
    return bias.expand(B, T, 1, H, W)[:, :, 0]                       # (B,T,H,W) logits


def test_selective_l2_drops_exactly_head_true_fm_false_pixels():
    batch = make_batch()
    obj = ReconstructionObjective(load_method("sd-approx"), TinyDecoder)
    logits = force_head(obj)
    head_true = HEAD_IN_MASK_SD.expand(B, T, H, W)
    drop = head_true & ~batch["mask_fm"]                              # pixel_SD minus pixel_FM
    assert drop.any() and (~drop).any()
    # the columns at 0.8 / 0.89 are never dropped, whatever mask_fm says there
    assert not drop[..., 1].any() and not drop[..., 3].any()
    assert drop[..., 0].any() and drop[..., 2].any()

    pred = torch.zeros(B, T, 3, H, W)
    terms, metrics = obj.losses(torch.zeros(B, T, F), pred, batch)
    expected = summed_sq(pred, by_hand(batch, "mask_fm"), keep=~drop)
    torch.testing.assert_close(terms["image"], expected)
    # the target is masked by mask_fm: a GT-masked or raw target would give other losses
    for wrong in (by_hand(batch, "mask"), by_hand(batch)):
        assert not torch.allclose(terms["image"], summed_sq(pred, wrong, keep=~drop))
    assert metrics["mask/selective_drop_frac"] == pytest.approx(drop.float().mean().item())
    # BCE of the head against mask_fm, summed over pixels, written out
    p = torch.sigmoid(logits.double())
    y = batch["mask_fm"].double()
    bce = -(y * p.log() + (1 - y) * (1 - p).log()).sum((-2, -1))
    torch.testing.assert_close(terms["mask"], bce.float())
    assert MASK_SD_THRESHOLD == 0.9


def test_selective_l2_threshold_is_strictly_above_point_nine():
    """All of mask_fm is False, so every pixel in mask_SD is dropped: the kept pixels show
    exactly which head probabilities pass the threshold."""
    batch = make_batch()
    batch["mask_fm"] = torch.zeros(B, T, H, W, dtype=torch.bool)
    obj = ReconstructionObjective(load_method("sd-approx"), TinyDecoder)
    force_head(obj, (0.8, 0.95, 0.5, 0.999))
    pred = torch.rand(B, T, 3, H, W, generator=torch.Generator().manual_seed(1)) - 0.5
    terms, metrics = obj.losses(torch.zeros(B, T, F), pred, batch)
    keep = torch.tensor([True, False, True, False]).expand(B, T, H, W)   # 0.8, 0.5 kept
    torch.testing.assert_close(terms["image"], summed_sq(pred, by_hand(batch, "mask_fm"), keep))
    assert metrics["mask/selective_drop_frac"] == pytest.approx(0.5)


def test_naive_l2_keeps_every_pixel():
    batch = make_batch()
    obj = ReconstructionObjective(load_method("naive-l2"), TinyDecoder)
    assert obj.mask_head is None
    pred = torch.zeros(B, T, 3, H, W)
    terms, metrics = obj.losses(torch.zeros(B, T, F), pred, batch)
    expected = summed_sq(pred, by_hand(batch, "mask_fm"))
    torch.testing.assert_close(terms["image"], expected)
    # target masked by mask_fm, not by the GT mask and not the raw image
    for wrong in (by_hand(batch, "mask"), by_hand(batch)):
        assert not torch.allclose(terms["image"], summed_sq(pred, wrong))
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
