"""PerSAM on a tiny randomly initialised SamConfig: the pipeline runs end to end, prompts sit
at the similarity map's max/min, the refinement passes run, and missing weights fail clearly."""
import shutil

import numpy as np
import pytest
import torch

from sd.errors import UserError
from sd.masks import load_mask_source
from sd.masks.persam import NO_WEIGHTS, PerSamMaskModel

FRAME = 64


def tiny_sam():
    """SAM with an 8x8 embedding grid at a 64-pixel input; low-res masks 32x32."""
    from transformers import SamConfig, SamModel
    config = SamConfig(
        vision_config=dict(hidden_size=32, num_hidden_layers=2, num_attention_heads=2,
                           image_size=64, patch_size=8, output_channels=32, window_size=4,
                           global_attn_indexes=[1], num_pos_feats=16, mlp_dim=64,
                           initializer_range=0.02),
        prompt_encoder_config=dict(hidden_size=32, image_size=64, patch_size=8, mask_input_channels=4),
        mask_decoder_config=dict(hidden_size=32, mlp_dim=64, num_hidden_layers=2,
                                 num_attention_heads=2, iou_head_hidden_dim=32))
    torch.manual_seed(0)
    return SamModel(config).eval()


def frames(n, seed=0):
    return np.random.default_rng(seed).integers(0, 256, (n, FRAME, FRAME, 3), dtype=np.uint8)


def reference_mask():
    mask = np.zeros((FRAME, FRAME), bool)
    mask[16:40, 8:32] = True
    return mask


def test_pipeline_runs_end_to_end_with_random_weights():
    model = PerSamMaskModel(sam=tiny_sam())
    info = model.fit(frames(1), reference_mask()[None])
    assert info["n_reference_cells"] > 0
    assert model.reference["target_embedding"].shape == (1, 1, 32)
    assert np.isclose(np.linalg.norm(model.reference["target_feat"]), 1.0, atol=1e-5)
    pred = model.predict(frames(3, seed=1))
    assert pred.shape == (3, FRAME, FRAME) and pred.dtype == bool


def test_prompts_at_similarity_extremes_and_cascaded_refinement(monkeypatch):
    model = PerSamMaskModel(sam=tiny_sam())
    pipe = model.pipeline
    rng = torch.Generator().manual_seed(0)
    ref_feat = torch.randn(32, 8, 8, generator=rng)
    monkeypatch.setattr(pipe, "embed", lambda images: ref_feat[None])
    model.fit(frames(1), reference_mask()[None])
    target = torch.from_numpy(model.reference["target_feat"])
    # planted test features: weak noise, the target direction at cell (2, 5), its opposite at (6, 1)
    test_feat = 0.01 * torch.randn(32, 8, 8, generator=rng)
    test_feat[:, 2, 5] = 5 * target
    test_feat[:, 6, 1] = -5 * target
    monkeypatch.setattr(pipe, "embed", lambda images: test_feat[None])
    calls = []
    real_decode = pipe.decode

    def spy(feat, points, labels, **kw):
        calls.append({"points": points.clone(), "labels": labels.clone(), **kw})
        logits, iou = real_decode(feat, points, labels, **kw)
        if len(calls) == 2:                  # plant the refined mask so the box pass is defined
            planted = torch.full_like(logits, -10.0)
            planted[:, 8:16, 16:32] = 10.0   # low-res 32x32 -> frame rows 16..31, cols 32..63
            logits = planted
        return logits, iou

    monkeypatch.setattr(pipe, "decode", spy)
    pred = model.predict(frames(1, seed=2))
    assert pred.shape == (1, FRAME, FRAME)
    assert len(calls) == 3
    first, second, third = calls
    # positive point in cell (2, 5), negative in cell (6, 1); SAM input 64 = frame, cells 8 px
    (px, py), (nx, ny) = first["points"].tolist()
    assert first["labels"].tolist() == [1, 0]
    assert (int(py + 0.5) // 8, int(px + 0.5) // 8) == (2, 5)
    assert (int(ny + 0.5) // 8, int(nx + 0.5) // 8) == (6, 1)
    # target-guided attention and target-semantic prompting in the first pass only
    assert first["attention_similarity"].shape == (1, 1, 1, 64)
    assert first["attention_similarity"].flatten().argmax().item() == 2 * 8 + 5
    assert torch.equal(first["target_embedding"], torch.from_numpy(model.reference["target_embedding"]))
    assert first.get("masks") is None and second.get("attention_similarity") is None
    # refinement 1: the first mask's logits as a dense prompt; refinement 2: plus its box
    assert second["masks"].shape == (1, 1, 32, 32) and second["multimask"]
    assert third["box"].tolist() == [32.0, 16.0, 63.0, 31.0]
    assert third["masks"].shape == (1, 1, 32, 32) and third["multimask"]


def test_missing_weights_give_the_clear_error(monkeypatch, tmp_path):
    import huggingface_hub
    monkeypatch.delenv("SD_SAM_WEIGHTS", raising=False)
    monkeypatch.setattr(huggingface_hub, "try_to_load_from_cache", lambda *a, **k: None)
    with pytest.raises(UserError) as exc:
        PerSamMaskModel()
    message = str(exc.value)
    assert message == NO_WEIGHTS and "--weights" in message and "facebook/sam-vit-base" in message
    assert "\n" not in message
    with pytest.raises(UserError, match="not found"):
        PerSamMaskModel(weights=str(tmp_path / "missing"))
    with pytest.raises(UserError, match="sd masks fit"):
        load_mask_source("persam-1")


def test_save_and_load_with_a_local_checkpoint(tmp_path):
    sam = tiny_sam()
    sam.save_pretrained(tmp_path / "sam")
    model = PerSamMaskModel(weights=str(tmp_path / "sam"))
    model.fit(frames(1), reference_mask()[None])
    model.save(tmp_path / "persam", extra={"task": "synthetic"})
    loaded = load_mask_source("persam-1", model_dir=tmp_path / "persam")
    test = frames(2, seed=3)
    assert (loaded.predict(test) == model.predict(test)).all()
    assert str(tmp_path / "sam") in loaded.name
    # a reference file carrying a pickled object is refused in one line, never unpickled
    good = (tmp_path / "persam" / "reference.npz").read_bytes()
    np.savez(tmp_path / "persam" / "reference.npz", feat=np.array([{"x": 1}], dtype=object))
    with pytest.raises(UserError, match="corrupt PerSAM model directory.*allow_pickle") as err:
        load_mask_source("persam-1", model_dir=tmp_path / "persam")
    assert "\n" not in str(err.value)
    (tmp_path / "persam" / "reference.npz").write_bytes(good)
    (tmp_path / "sam" / "config.json").unlink()                    # not a checkpoint any more
    with pytest.raises(UserError, match="cannot be loaded here.*no config.json"):
        load_mask_source("persam-1", model_dir=tmp_path / "persam")
    shutil.rmtree(tmp_path / "sam")                                # weights gone since the fit
    with pytest.raises(UserError, match="cannot be loaded here.*not found"):
        load_mask_source("persam-1", model_dir=tmp_path / "persam")
