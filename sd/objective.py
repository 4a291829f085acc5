"""The reconstruction objective: Segmentation Dreamer's change to DreamerV3, in one place.

A method (docs/design.md §4, `configs/methods.yaml`) is a point in a small space: what the
encoder sees, what the RGB decoder reconstructs, where the relevance mask comes from,
and whether a binary mask head with stop-gradient and selective L2 is used. The world
model owns one `ReconstructionObjective` and asks it for the encoder input and for the
reconstruction loss terms; nothing else in the agent knows about masks.

Conventions (shared with sd.agent):
    images from replay   (B, T, H, W, 3) uint8
    masks from replay    (B, T, H, W) bool     keys: "mask" (GT), "mask_fm" (mask model)
    image tensors here   (B, T, 3, H, W) float32 in [-0.5, 0.5]
    loss terms           (B, T) per-step values; the world model averages and scales them

Image loss normalisation: DreamerV3's image term is the squared error summed over all
pixels and channels (a unit-variance Gaussian log-likelihood). Selective L2 multiplies the
per-pixel error by a 0/1 weight and keeps that sum, i.e. dropped pixels simply contribute
nothing and the remaining pixels keep their scale (no re-normalisation by the kept count),
so the loss scale does not jump from frame to frame with the number of dropped pixels.
"""
from __future__ import annotations

from typing import Callable

import torch

from sd.masks.metrics import binary_stats
from sd.methods import MethodSpec

# sigmoid threshold that turns the mask head's output into mask_SD (paper, appendix
# "Details on Selective L2 Loss").
MASK_SD_THRESHOLD = 0.9
# |prediction| threshold that turns the RGB decoder's masked-image prediction into a
# binary "decoder mask" for the precision/recall metrics (figure "selective vs naive"):
# a pixel counts as predicted relevant when any channel of the [0, 1] prediction is
# above this value (masked-out pixels are black, i.e. 0).
DECODER_MASK_THRESHOLD = 0.1

# ----------------------------------------------------------------------------------------
# The objective: tensors in, named loss terms out.
# ----------------------------------------------------------------------------------------

def image_to_float(image):
    """(B, T, H, W, 3) uint8 -> (B, T, 3, H, W) float32 in [-0.5, 0.5]."""
    return image.permute(0, 1, 4, 2, 3).float().div_(255.0).sub_(0.5)


def apply_mask(image_f, mask):
    """Zero (black) the pixels outside `mask`: image_f (B,T,3,H,W) in [-0.5,0.5], mask (B,T,H,W)."""
    black = -0.5
    return (image_f - black) * mask.unsqueeze(2).to(image_f.dtype) + black


class ReconstructionObjective(torch.nn.Module):
    """Owned by the world model (so the mask head is in its optimiser and checkpoint).

    make_decoder(out_channels) builds a decoder from features (B, T, F) to
    (B, T, out_channels, H, W); the world model passes its own decoder factory so the
    mask head has the RGB decoder's architecture with one output channel.
    """

    def __init__(self, spec: MethodSpec, make_decoder: Callable[[int], torch.nn.Module]):
        super().__init__()
        self.spec = spec
        self.mask_head = make_decoder(1) if spec.mask_head else None

    # --- what the encoder sees (also used when acting) -----------------------------------
    def encoder_input(self, obs) -> torch.Tensor:
        """obs: dict with 'image' (B,T,H,W,3) uint8 [+ 'mask_fm'] -> (B,T,3,H,W) float."""
        image = image_to_float(obs["image"])
        if self.spec.encoder_input == "masked":
            image = apply_mask(image, obs[self.spec.relevance_mask_key])
        return image

    def rgb_target(self, batch):
        image = image_to_float(batch["image"])
        if self.spec.rgb_target == "masked":
            image = apply_mask(image, batch[self.spec.relevance_mask_key])
        return image

    # --- loss terms ----------------------------------------------------------------------
    def losses(self, feat, rgb_pred, batch):
        """feat (B,T,F) world-model features [h; z]; rgb_pred (B,T,3,H,W) decoder mean.

        Returns (terms, metrics): terms maps names to (B,T) tensors ("image", and "mask"
        when the head exists); metrics maps names to floats for logging."""
        target = self.rgb_target(batch)
        sq_err = (rgb_pred - target).square()                         # (B,T,3,H,W)
        metrics: dict[str, float] = {}
        terms = {}
        if self.mask_head is not None:
            mask_fm = batch[self.spec.relevance_mask_key]             # (B,T,H,W) bool
            head_in = feat.detach() if self.spec.head_stop_grad else feat
            logits = self.mask_head(head_in)[:, :, 0]                 # (B,T,H,W)
            bce = torch.nn.functional.binary_cross_entropy_with_logits(
                logits, mask_fm.to(logits.dtype), reduction="none")
            terms["mask"] = bce.sum((-2, -1))                         # summed like the image
            with torch.no_grad():
                mask_sd = torch.sigmoid(logits) > MASK_SD_THRESHOLD
            if self.spec.selective_l2:
                drop = mask_sd & ~mask_fm                             # pixel_SD \ pixel_FM
                sq_err = sq_err * (~drop).unsqueeze(2).to(sq_err.dtype)
                metrics["mask/selective_drop_frac"] = drop.float().mean().item()
            if "mask" in batch:
                metrics.update({f"mask/{k}_head": v for k, v in binary_stats(mask_sd, batch["mask"]).items()})
        terms["image"] = sq_err.sum((-3, -2, -1))                     # (B,T)
        with torch.no_grad():
            if "mask" in batch:
                gt = batch["mask"]
                if self.spec.mask_source == "model":
                    stats = binary_stats(batch["mask_fm"], gt)
                    metrics.update({f"mask/{k}_fm": v for k, v in stats.items()})
                if self.spec.rgb_target == "masked":
                    dec_mask = (rgb_pred + 0.5).amax(dim=2) > DECODER_MASK_THRESHOLD
                    stats = binary_stats(dec_mask, gt)
                    metrics["mask/precision_dec"] = stats["precision"]
                    metrics["mask/recall_dec"] = stats["recall"]
        return terms, metrics

    # --- qualitative dump ----------------------------------------------------------------
    @torch.no_grad()
    def qualitative_rows(self, feat, rgb_pred, batch, frames: int = 8):
        """Rows for a PNG (paper figure "binary mask predictions"): observation, GT mask,
        mask_FM, mask-head probability, RGB target, RGB prediction (when rgb_pred is not
        None) — for `frames` frames spread over the first replayed sequence. Returns
        (rows, labels) of numpy images."""
        steps = torch.linspace(0, feat.shape[1] - 1, min(frames, feat.shape[1])).long()

        def pick(x):                       # (B,T,...) -> (frames, ...) numpy
            return x[0, steps].float().cpu().numpy()

        def chw_to_hwc(x):                 # float in [-0.5, 0.5] (F,3,H,W) -> (F,H,W,3) [0,1]
            return (x.transpose(0, 2, 3, 1) + 0.5).clip(0, 1)

        rows, labels = [list(pick(batch["image"]).astype("uint8"))], ["observation"]
        if "mask" in batch:
            rows.append(list(pick(batch["mask"]) > 0.5)); labels.append("GT mask")
        if "mask_fm" in batch:
            rows.append(list(pick(batch["mask_fm"]) > 0.5)); labels.append("mask_FM")
        if self.mask_head is not None:
            prob = torch.sigmoid(self.mask_head(feat[:1, steps]))[0, :, 0]
            rows.append(list(prob.float().cpu().numpy())); labels.append("head (sigmoid)")
        if rgb_pred is not None:           # None: a model without a decoder
            rows.append(list(chw_to_hwc(pick(self.rgb_target(batch))))); labels.append("RGB target")
            rows.append(list(chw_to_hwc(pick(rgb_pred)))); labels.append("RGB prediction")
        return rows, labels
