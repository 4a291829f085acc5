"""Mask sources on synthetic frames: spec parsing, corrupted GT, copy-paste augmentation,
SegFormer fitting, the PerSAM pipeline on a tiny random SamConfig, loader errors."""
import numpy as np
import pytest
import torch

from sd.errors import UserError
from sd.masks import load_mask_source, make_obs_hook, mask_model_label, parse_spec
from sd.masks.augment import AugmentSettings, CopyPasteAugmenter
from sd.masks.corrupted import CorruptedGT
from sd.masks.metrics import binary_stats


def synthetic(n, seed=0, size=64):
    """Noise frames with an orange disk + bar (the 'agent'); parts: disk 1, bar 2."""
    rng = np.random.default_rng(seed)
    images = rng.integers(0, 256, (n, size, size, 3), dtype=np.uint8)
    parts = np.zeros((n, size, size), np.uint8)
    yy, xx = np.mgrid[:size, :size]
    for k in range(n):
        cy, cx = rng.integers(16, size - 16, 2)
        parts[k][(yy - cy) ** 2 + (xx - cx) ** 2 < 64] = 1
        parts[k][(abs(yy - cy - 9) < 3) & (abs(xx - cx) < 12)] = 2
        images[k][parts[k] > 0] = (220, 130, 40)
    return images, parts > 0, parts


# --- spec strings ------------------------------------------------------------------------

def test_parse_spec_forms():
    assert parse_spec("segformer-5").kind == "segformer" and parse_spec("segformer-5").n_examples == 5
    assert parse_spec("persam-1").n_examples == 1
    assert parse_spec("corrupt-drop0.2+erode1").corruptions == (("drop", 0.2), ("erode", 1))
    assert parse_spec("corrupt-flicker0.2").corruptions == (("flicker", 0.2),)


@pytest.mark.parametrize("bad", ["unet-5", "segformer", "segformer-0", "segformer-x", "persam-5",
                                 "corrupt-", "corrupt-blur1", "corrupt-drop1.5", "corrupt-erode0",
                                 "corrupt-dilate1.5", "corrupt-drop0.2+"])
def test_parse_spec_rejects(bad):
    with pytest.raises(UserError) as exc:
        parse_spec(bad)
    assert "\n" not in str(exc.value)


def test_learned_sources_need_a_fitted_dir(tmp_path):
    with pytest.raises(UserError, match="sd masks fit"):
        load_mask_source("segformer-5")
    with pytest.raises(UserError, match="sd masks fit"):
        load_mask_source("persam-1", model_dir=tmp_path)          # exists but no model.json


# --- corrupted GT -------------------------------------------------------------------------

def test_part_stats_give_each_parts_share_and_recall():
    from sd.masks.evaluate import part_recall_json, part_stats
    # 2 frames of 2 x 4: part 1 has 5 pixels (4 kept), part 2 has 2 (none kept), part 3 none
    parts = np.array([[[1, 1, 0, 2], [0, 0, 0, 0]],
                      [[1, 1, 1, 0], [0, 2, 0, 0]]], np.uint8)
    pred = np.array([[[1, 1, 0, 0], [1, 0, 0, 0]],
                     [[1, 0, 1, 0], [0, 0, 0, 1]]], bool)
    got = part_stats(pred, parts, ("arm", "button", "mug"))
    assert got == {"arm": {"share": 5 / 16, "recall": 4 / 5}, "button": {"share": 2 / 16, "recall": 0.0},
                   "mug": {"share": 0.0, "recall": None}}
    import json
    assert json.loads(part_recall_json(got)) == {"arm": {"share": 0.3125, "recall": 0.8},
                                                 "button": {"share": 0.125, "recall": 0.0},
                                                 "mug": {"share": 0.0, "recall": None}}


def test_corrupt_drop_removes_whole_parts_at_rate_p():
    _, masks, parts = synthetic(400)
    pred = CorruptedGT("corrupt-drop0.3", seed=1).predict(None, gt_masks=masks, parts=parts)
    assert not (pred & ~masks).any()
    kept = np.array([[pred[k][parts[k] == p].all() for p in (1, 2)] for k in range(len(masks))])
    gone = np.array([[not pred[k][parts[k] == p].any() for p in (1, 2)] for k in range(len(masks))])
    assert (kept | gone).all()                                     # each part all-or-nothing
    assert 0.24 < gone.mean() < 0.36
    assert (CorruptedGT("corrupt-drop1", seed=0).predict(None, gt_masks=masks, parts=parts) == 0).all()
    assert (CorruptedGT("corrupt-drop0", seed=0).predict(None, gt_masks=masks, parts=parts) == masks).all()


def test_corrupt_erode_dilate_and_flicker():
    square = np.zeros((1, 9, 9), bool)
    square[0, 2:7, 2:7] = True                                     # 5x5
    eroded = CorruptedGT("corrupt-erode1").predict(None, gt_masks=square, parts=square.astype(np.uint8))
    assert eroded[0, 3:6, 3:6].all() and eroded.sum() == 9
    dot = np.zeros((1, 9, 9), bool)
    dot[0, 4, 4] = True
    dilated = CorruptedGT("corrupt-dilate2").predict(None, gt_masks=dot)
    assert dilated.sum() == 13                                     # disk of radius 2
    edge = np.ones((1, 6, 6), bool)                                # the image border is not an edge
    assert CorruptedGT("corrupt-erode1").predict(None, gt_masks=edge).all()
    _, masks, parts = synthetic(300)
    flick = CorruptedGT("corrupt-flicker0.2", seed=0).predict(None, gt_masks=masks, parts=parts)
    empty = ~flick.any((1, 2))
    assert (flick[~empty] == masks[~empty]).all() and 0.14 < empty.mean() < 0.26
    both = CorruptedGT("corrupt-dilate1+flicker1").predict(None, gt_masks=masks, parts=parts)
    assert not both.any()


def test_corrupt_is_deterministic_by_seed_and_needs_gt():
    _, masks, parts = synthetic(50)
    run = lambda seed: [CorruptedGT("corrupt-drop0.5+flicker0.3", seed=seed).predict(
        None, gt_masks=masks[k:k + 5], parts=parts[k:k + 5]) for k in range(0, 50, 5)]
    a, b, c = run(3), run(3), run(4)
    assert all((x == y).all() for x, y in zip(a, b))
    assert any((x != z).any() for x, z in zip(a, c))
    with pytest.raises(ValueError):
        CorruptedGT("corrupt-erode1").predict(np.zeros((1, 8, 8, 3), np.uint8))


def test_obs_hook_adds_mask_fm():
    from scipy import ndimage
    images, masks, parts = synthetic(1)
    hook = make_obs_hook(load_mask_source("corrupt-erode1", seed=0))
    obs = {"image": images[0], "mask": masks[0], "parts": parts[0]}
    out = hook(obs)
    assert "mask_fm" not in obs and out["image"] is obs["image"]
    assert out["mask_fm"].dtype == bool
    # erosion by the radius-1 disk, i.e. the 3x3 cross
    cross = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], bool)
    np.testing.assert_array_equal(out["mask_fm"], ndimage.binary_erosion(masks[0], cross, border_value=1))


def test_random_source_state_resumes_the_same_masks(tmp_path):
    """What a training checkpoint saves of a random corruption (plain data, loadable with
    weights_only=True) makes a fresh source draw on exactly where the first one was."""
    _, masks, parts = synthetic(12)
    obs = [{"image": np.zeros((64, 64, 3), np.uint8), "mask": m, "parts": p}
           for m, p in zip(masks, parts)]
    spec = "corrupt-drop0.5+flicker0.2+erode1"
    hook = make_obs_hook(load_mask_source(spec, seed=7))
    for o in obs[:5]:
        hook(o)
    torch.save({"obs_hook": hook.state_dict()}, tmp_path / "ckpt.pt")
    want = [hook(o)["mask_fm"] for o in obs[5:]]

    resumed = make_obs_hook(load_mask_source(spec, seed=7))
    resumed.load_state_dict(torch.load(tmp_path / "ckpt.pt", weights_only=True)["obs_hook"])
    got = [resumed(o)["mask_fm"] for o in obs[5:]]
    assert all((a == b).all() for a, b in zip(got, want))
    restarted = make_obs_hook(load_mask_source(spec, seed=7))      # what resume did before
    assert any((restarted(o)["mask_fm"] != w).any() for o, w in zip(obs[5:], want))
    with pytest.raises(ValueError, match="corrupt-drop0.3"):
        load_mask_source("corrupt-drop0.3").load_state_dict(hook.state_dict())


# --- augmentation -------------------------------------------------------------------------

def test_copy_paste_labels_exactly_the_pasted_pixels():
    images = np.zeros((3, 32, 32, 3), np.uint8)
    masks = np.zeros((3, 32, 32), bool)
    masks[:, 10:20, 8:24] = True
    images[masks] = (255, 0, 0)                                    # pure red foreground
    images[~masks] = (0, 0, 255)                                   # blue scene
    backgrounds = np.zeros((4, 32, 32, 3), np.uint8)
    backgrounds[..., 1] = 200                                      # green distraction frames
    settings = AugmentSettings(p_identity=0.0, background_jitter=0.0, foreground_jitter=0.0)
    x, y = CopyPasteAugmenter(images, masks, backgrounds, settings, seed=0).sample(16)
    assert x.shape == (16, 3, 32, 32) and y.shape == (16, 32, 32) and y.dtype == torch.bool
    assert float(x.min()) >= 0 and float(x.max()) <= 1
    assert y.any((1, 2)).all()
    inside = x.permute(0, 2, 3, 1)[y]                              # (K, 3)
    assert torch.allclose(inside[:, 0], torch.ones(len(inside)), atol=0.02)
    outside = x.permute(0, 2, 3, 1)[~y]
    assert (outside[:, 0] < 0.02).all()                            # no red leaks outside the label
    assert len({tuple(m.nonzero()[0].tolist()) for m in y}) > 4   # shifted/scaled: positions vary
    ident = AugmentSettings(p_identity=1.0, foreground_jitter=0.0)
    x, y = CopyPasteAugmenter(images, masks, backgrounds, ident, seed=0).sample(4)
    assert (y == torch.from_numpy(masks[:1])).all()
    assert torch.allclose(x[0].permute(1, 2, 0) * 255, torch.from_numpy(images[0]).float())


# --- SegFormer ----------------------------------------------------------------------------

def test_segformer_fit_lowers_loss_and_predicts_masks(tmp_path):
    from sd.masks.segformer import SegformerMaskModel, SegformerSettings
    images, masks, _ = synthetic(2)
    backgrounds = np.random.default_rng(1).integers(0, 256, (8, 64, 64, 3), dtype=np.uint8)
    settings = SegformerSettings(steps=40, batch_size=4, warmup=5, log_every=10, seed=0,
                                 input_size=64)
    model = SegformerMaskModel(2, settings=settings, backgrounds=backgrounds)
    assert model.name == "segformer-2 (offline, no pretraining)"
    info = model.fit(images, masks)
    losses = [loss for _, loss in info["loss_history"]]
    assert len(losses) == 4 and losses[-1] < 0.8 * losses[0]
    test_images, test_masks, _ = synthetic(4, seed=5)
    pred = model.predict(test_images, gt_masks=np.zeros_like(test_masks))
    assert pred.shape == (4, 64, 64) and pred.dtype == bool
    # it has learned the objects (measured: train IoU 0.78, test IoU 0.77 at these settings)
    assert info["train_iou_on_examples"] > 0.5
    assert binary_stats(torch.from_numpy(pred), torch.from_numpy(test_masks))["iou"] > 0.5
    model.save(tmp_path / "m", extra={"task": "synthetic"})
    loaded = load_mask_source("segformer-2", model_dir=tmp_path / "m")
    assert (loaded.predict(test_images) == pred).all()
    assert mask_model_label(tmp_path / "m") == "segformer-2 (offline, no pretraining)"
    with pytest.raises(UserError, match="holds 'segformer-2'"):
        load_mask_source("segformer-5", model_dir=tmp_path / "m")


def test_segformer_missing_pretrained_weights_is_a_user_error(tmp_path):
    from sd.masks.segformer import SegformerMaskModel
    with pytest.raises(UserError, match="cannot load SegFormer weights"):
        SegformerMaskModel(5, weights=str(tmp_path / "no-such-dir"))


def test_segformer_pretrained_weights_load_encoder_and_get_a_new_head(tmp_path):
    """A local checkpoint laid out like nvidia/mit-b0 (an ImageNet classifier): the encoder
    weights are taken, the 2-label decode head is new, and the origin is in the name."""
    from transformers import SegformerForImageClassification
    from sd.masks.segformer import SegformerMaskModel, SegformerSettings, _mit_b0_config
    config = _mit_b0_config()
    config.num_labels = 1000
    classifier = SegformerForImageClassification(config)
    classifier.save_pretrained(tmp_path / "mit-b0")
    settings = SegformerSettings(steps=2, batch_size=2, input_size=64)
    model = SegformerMaskModel(2, weights=str(tmp_path / "mit-b0"), settings=settings)
    assert model.name == f"segformer-2 (pretrained: {tmp_path / 'mit-b0'})"
    assert model.model.config.num_labels == 2
    loaded = dict(model.model.segformer.named_parameters())
    for name, weight in classifier.segformer.named_parameters():     # the whole MiT encoder
        assert torch.equal(loaded[name], weight), name
    images, masks, _ = synthetic(2)
    model.fit(images, masks)
    assert model.predict(images).shape == (2, 64, 64)


@pytest.mark.parametrize("input_size", [64, 128])
def test_segformer_prediction_logits_equal_the_transformers_forward(input_size):
    """predict's reordered decode head (projection, fuse and batch norm folded per stage,
    before upsampling) gives transformers' logits to float rounding: 1e-5 of their scale."""
    from sd.masks.segformer import SegformerMaskModel, SegformerSettings
    model = SegformerMaskModel(2, settings=SegformerSettings(input_size=input_size, seed=1))
    bn = model.model.decode_head.batch_norm
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():      # running statistics and affine of a fitted model, not the init's
        bn.running_mean.copy_(torch.randn(bn.num_features, generator=gen) * 0.5)
        bn.running_var.copy_(torch.rand(bn.num_features, generator=gen) + 0.5)
        bn.weight.copy_(1 + 0.2 * torch.randn(bn.num_features, generator=gen))
        bn.bias.copy_(0.2 * torch.randn(bn.num_features, generator=gen))
    x = torch.rand(3, 3, 64, 64, generator=gen)
    with torch.inference_mode():
        reference = model._logits(x, (64, 64))          # SegformerForSemanticSegmentation.forward
        folded = model._inference_logits(x, (64, 64))
    assert folded.shape == reference.shape == (3, 2, 64, 64)
    assert (folded - reference).abs().max() <= 1e-5 * reference.abs().max()
    # and predict's masks are the reference's argmax (on the uint8 frames predict takes),
    # the classifier's bias set so that about half the pixels are relevant
    images = (x.permute(0, 2, 3, 1) * 255).round().to(torch.uint8).numpy()
    frames = torch.from_numpy(images).permute(0, 3, 1, 2).float() / 255
    with torch.inference_mode():
        margin = model._logits(frames, (64, 64)).diff(dim=1)
        model.model.decode_head.classifier.bias[1] -= margin.median()
        reference = model._logits(frames, (64, 64))
    expected = (reference[:, 1] > reference[:, 0]).numpy()
    assert 0.02 < expected.mean() < 0.98
    assert np.mean(model.predict(images) != expected) <= 1e-3
