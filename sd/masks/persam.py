"""PerSAM: training-free one-shot personalisation of SAM (Zhang et al. 2023), on
transformers' SamModel.

One-shot "fit" (no training): encode the reference image, average its SAM features under
the reference mask -> target embedding. Per test frame:
  1. location prior: cosine similarity of the target embedding with every SAM feature;
     a positive point prompt at the similarity map's max and a negative one at its min;
  2. target-guided attention: the normalised similarity map (sigmoid) is added to the
     token-to-image cross-attention logits (SamModel's `attention_similarity`);
  3. target-semantic prompting: the target embedding is added to the decoder's tokens
     (SamModel's `target_embedding`);
  4. cascaded post-refinement: a second pass prompted with the first pass's mask logits
     (multimask, best by predicted IoU), a third with the second mask's box as well.

The paper used MobileSAM (ViT-T). SamModel has no TinyViT encoder, so use any checkpoint
SamModel loads: facebook/sam-vit-base (-large, -huge) or the small pruned SlimSAM
(nielsr/slimsam-77-uniform). No weights -> a UserError saying how to provide them;
PerSAM never falls back to GT masks.

Frames are 64x64; they are resized to SAM's input size (1024 for real checkpoints) and
masks are resized back to the frame size.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from sd.errors import UserError
from sd.masks.augment import imagenet_normalise, to_float_images
from sd.masks.base import MaskModel, atomic_write_bytes, read_model_json, write_model_json

SAM_WEIGHTS_ENV = "SD_SAM_WEIGHTS"
# hub ids looked up in the local Hugging Face cache only (never downloaded implicitly)
CACHED_HUB_IDS = ("facebook/sam-vit-base", "nielsr/slimsam-77-uniform")
REFERENCE_FILE = "reference.npz"
NO_WEIGHTS = ("PerSAM needs SAM weights: pass --weights DIR (a transformers SAM checkpoint, e.g. "
              "facebook/sam-vit-base or a MobileSAM conversion; SamModel itself loads ViT SAMs such "
              "as facebook/sam-vit-base or nielsr/slimsam-77-uniform) or set SD_SAM_WEIGHTS=DIR. "
              "This machine cannot download weights: on a connected one run "
              "`hf download facebook/sam-vit-base --local-dir DIR` and copy DIR here. "
              "PerSAM never falls back to ground-truth masks.")


def resolve_sam_weights(weights: str | None) -> str:
    """--weights, else $SD_SAM_WEIGHTS, else a default checkpoint already in the HF cache."""
    if weights:
        return weights
    if os.environ.get(SAM_WEIGHTS_ENV):
        return os.environ[SAM_WEIGHTS_ENV]
    from huggingface_hub import try_to_load_from_cache
    for hub_id in CACHED_HUB_IDS:
        if isinstance(try_to_load_from_cache(hub_id, "config.json"), str):
            return hub_id
    raise UserError(NO_WEIGHTS)


def load_sam(weights: str):
    from transformers import SamModel
    local = Path(weights).expanduser()
    if not local.exists() and (weights.startswith((".", "/", "~")) or weights.count("/") != 1):
        raise UserError(f"SAM weights {weights!r} not found (no such directory). {NO_WEIGHTS}")
    if local.exists() and not (local / "config.json").is_file():
        # from_pretrained would silently build a default-size SAM with re-initialised weights
        raise UserError(f"SAM weights {weights!r}: no config.json there, so it is not a "
                        f"transformers SAM checkpoint. {NO_WEIGHTS}")
    try:
        sam = SamModel.from_pretrained(str(local) if local.exists() else weights)
    except (OSError, ValueError) as exc:
        raise UserError(f"cannot load SAM weights {weights!r}: {str(exc).splitlines()[0]}. {NO_WEIGHTS}") from None
    return sam.eval()


def _resize(x: torch.Tensor, size) -> torch.Tensor:
    """Bilinear resize of (B, C, h, w); antialiased when shrinking."""
    size = tuple(int(s) for s in size)
    if tuple(x.shape[-2:]) == size:
        return x
    shrink = size[0] < x.shape[-2]
    return F.interpolate(x, size=size, mode="bilinear", align_corners=False, antialias=shrink)


class PerSam:
    """The PerSAM pipeline on a SamModel. Tensor code only; no files."""

    def __init__(self, sam):
        self.sam = sam.eval()
        self.input_size = int(sam.config.vision_config.image_size)          # S, e.g. 1024

    # --- features ----------------------------------------------------------------------------
    def preprocess(self, images: np.ndarray) -> torch.Tensor:
        """(B, H, W, 3) uint8 -> (B, 3, S, S) normalised SAM input."""
        x = _resize(to_float_images(images), (self.input_size, self.input_size))
        return imagenet_normalise(x)

    def embed(self, images: np.ndarray) -> torch.Tensor:
        """(B, H, W, 3) uint8 -> (B, C, h, w) SAM image embeddings."""
        return self.sam.get_image_embeddings(self.preprocess(images))

    @staticmethod
    def target_from_reference(feat: torch.Tensor, mask: np.ndarray):
        """feat (C, h, w), mask (H, W) bool -> target_feat (C,) unit-norm, target_embedding
        (1, 1, C), cells K: how many embedding cells lie under the mask."""
        m = torch.from_numpy(np.asarray(mask, np.float32))[None, None]
        m = F.interpolate(m, size=feat.shape[-2:], mode="bilinear", align_corners=False)[0, 0]
        inside = m > 0
        if not inside.any():                  # object smaller than a cell: take the best cell
            inside = m == m.max()
        local = feat.permute(1, 2, 0)[inside]                                 # (K, C)
        mean = local.mean(0)
        return mean / mean.norm(), mean.view(1, 1, -1), int(local.shape[0])

    @staticmethod
    def similarity(target_feat: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
        """target_feat (C,), feat (C, h, w) -> (h, w) cosine similarity."""
        feat = feat / feat.norm(dim=0, keepdim=True).clamp_min(1e-8)
        return torch.einsum("c,chw->hw", target_feat, feat)

    def location_prior(self, sim_frame: torch.Tensor):
        """sim_frame (H, W) similarity at frame resolution -> points (2, 2) as (x, y) in SAM
        input pixels and labels (2,) = [1 (max: target), 0 (min: background)]."""
        h, w = sim_frame.shape
        flat = sim_frame.flatten()
        pix = torch.stack([flat.argmax(), flat.argmin()])
        rows, cols = pix // w, pix % w
        # SAM's prompt encoder adds 0.5 (pixel centre): land on the frame pixel's centre
        scale = self.input_size / w
        xy = torch.stack([(cols + 0.5) * scale - 0.5, (rows + 0.5) * (self.input_size / h) - 0.5], 1)
        return xy.float(), torch.tensor([1, 0])

    def attention_guidance(self, sim: torch.Tensor) -> torch.Tensor:
        """(h, w) similarity -> (1, 1, 1, h*w) target-guided attention term."""
        sim = (sim - sim.mean()) / sim.std().clamp_min(1e-8)
        return sim.sigmoid().flatten()[None, None, None]

    # --- decoding ----------------------------------------------------------------------------
    def decode(self, feat, points, labels, *, masks=None, box=None, multimask=False,
               attention_similarity=None, target_embedding=None):
        """One SAM decoder pass on one frame -> (logits (M, s, s), iou (M,)), M = 1 or 3."""
        out = self.sam(image_embeddings=feat[None], input_points=points[None, None],
                       input_labels=labels[None, None], input_masks=masks,
                       input_boxes=None if box is None else box.view(1, 1, 4),
                       multimask_output=multimask, attention_similarity=attention_similarity,
                       target_embedding=target_embedding)
        return out.pred_masks[0, 0], out.iou_scores[0, 0]

    def _box(self, mask_frame: torch.Tensor) -> torch.Tensor | None:
        """(H, W) bool -> (4,) x0, y0, x1, y1 in SAM input pixels, or None when empty."""
        ys, xs = torch.nonzero(mask_frame, as_tuple=True)
        if len(xs) == 0:
            return None
        h, w = mask_frame.shape
        sx, sy = self.input_size / w, self.input_size / h
        return torch.tensor([xs.min() * sx, ys.min() * sy, (xs.max() + 1) * sx - 1,
                             (ys.max() + 1) * sy - 1], dtype=torch.float32)

    def segment(self, feat: torch.Tensor, target_feat, target_embedding, frame_size) -> torch.Tensor:
        """feat (C, h, w) of one frame -> (H, W) bool mask."""
        sim = self.similarity(target_feat, feat)                               # (h, w)
        sim_frame = _resize(sim[None, None], frame_size)[0, 0]                 # (H, W)
        points, labels = self.location_prior(sim_frame)
        guidance = self.attention_guidance(sim)
        to_frame = lambda logits: _resize(logits[None, None], frame_size)[0, 0]
        # pass 1: point prompts + target-guided attention + target-semantic prompting
        logits, _ = self.decode(feat, points, labels, attention_similarity=guidance,
                                target_embedding=target_embedding)
        # pass 2: cascaded refinement with the first mask's logits
        logits, iou = self.decode(feat, points, labels, masks=logits[0][None, None], multimask=True)
        best = logits[iou.argmax()]
        mask = to_frame(best) > 0
        # pass 3: ... and with its box
        box = self._box(mask)
        if box is None:
            return mask
        logits, iou = self.decode(feat, points, labels, masks=best[None, None], box=box, multimask=True)
        return to_frame(logits[iou.argmax()]) > 0


class PerSamMaskModel(MaskModel):
    """persam-1. `sam` may be given directly (tests use a tiny random SamConfig)."""

    def __init__(self, *, weights: str | None = None, sam=None):
        self.spec = "persam-1"
        if sam is None:
            weights = resolve_sam_weights(weights)
            sam = load_sam(weights)
        local = Path(weights).expanduser() if weights else None
        self.weights = str(local.resolve()) if local is not None and local.exists() else weights
        self.label = f"SAM weights: {self.weights}" if self.weights else "SAM: in-memory model"
        self.name = f"{self.spec} ({self.label})"
        self.pipeline = PerSam(sam)
        self.reference: dict | None = None
        self.info: dict = {}

    def fit(self, images, masks):
        """One reference: images (1, H, W, 3) uint8, masks (1, H, W) bool."""
        if len(images) != 1:
            raise UserError(f"PerSAM is one-shot: got {len(images)} examples; collect them with "
                            "`sd masks examples --n 1`")
        if not np.asarray(masks[0]).any():
            raise UserError("PerSAM reference mask is empty: the reference frame shows no relevant object")
        start = time.perf_counter()
        with torch.inference_mode():
            feat = self.pipeline.embed(images)[0]                               # (C, h, w)
            target_feat, target_embedding, cells = self.pipeline.target_from_reference(feat, masks[0])
        self.reference = {"image": np.asarray(images[0]), "mask": np.asarray(masks[0], bool),
                          "target_feat": target_feat.numpy(),
                          "target_embedding": target_embedding.numpy()}
        self.info = {"fit_seconds": time.perf_counter() - start,
                     "sam_input_size": self.pipeline.input_size,
                     "n_reference_cells": cells}
        return self.info

    def predict(self, images, *, gt_masks=None, parts=None):
        """(B, H, W, 3) uint8 -> (B, H, W) bool; gt_masks/parts are ignored."""
        if self.reference is None:
            raise RuntimeError("PerSAM has no reference: call fit first")
        images = np.asarray(images)
        target_feat = torch.from_numpy(self.reference["target_feat"])
        target_embedding = torch.from_numpy(self.reference["target_embedding"])
        out = np.zeros(images.shape[:3], bool)
        with torch.inference_mode():
            for k in range(len(images)):
                feat = self.pipeline.embed(images[k:k + 1])[0]
                out[k] = self.pipeline.segment(feat, target_feat, target_embedding,
                                               images.shape[1:3]).numpy()
        return out

    def save(self, directory, extra: dict | None = None):
        import io
        if self.reference is None:
            raise RuntimeError("PerSAM has no reference: call fit first")
        if not self.weights:
            raise ValueError("an in-memory SAM cannot be saved: build PerSamMaskModel from weights")
        directory = Path(directory)
        buf = io.BytesIO()
        np.savez(buf, **self.reference)
        atomic_write_bytes(directory / REFERENCE_FILE, buf.getvalue())
        write_model_json(directory, {"spec": self.spec, "name": self.name, "kind": "persam",
                                     "label": self.label, "weights": self.weights, "n_examples": 1,
                                     **self.info, **(extra or {})})

    @classmethod
    def load(cls, directory):
        directory = Path(directory)
        info = read_model_json(directory)
        try:
            self = cls(weights=info["weights"])
        except UserError as exc:
            raise UserError(f"PerSAM model {directory} was made with SAM weights {info['weights']!r}, "
                            f"which cannot be loaded here: {exc}") from None
        try:            # plain arrays only: a pickled object in the file is refused, never run
            with np.load(directory / REFERENCE_FILE, allow_pickle=False) as ref:
                self.reference = {k: ref[k] for k in ref.files}
        except (OSError, ValueError) as exc:
            raise UserError(f"corrupt PerSAM model directory {directory} ({REFERENCE_FILE}: "
                            f"{str(exc).splitlines()[0]})") from None
        self.info = info
        return self
