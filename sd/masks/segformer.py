"""SegFormer MiT-b0 mask model (2 labels: not relevant / relevant), fitted on N examples.

Two origins, always labelled in `name` (and so in method names, tables, legends):
  * pretrained: `weights` is a local directory or a hub id (e.g. nvidia/mit-b0 on a
    connected machine); the ImageNet-pretrained encoder is fine-tuned, the decode head is
    new (ignore_mismatched_sizes). This is the paper's setting.
  * offline substitute (the default, since these machines cannot download weights): the
    same architecture, randomly initialised and trained from the N examples alone with
    copy-paste augmentation (sd.masks.augment). It is NOT the paper's pretrained model.

Frames (64x64) are upsampled to the network input (128 by default); logits come out at 1/4
of it (32x32) and are upsampled bilinearly to the frame size for the loss and prediction.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from sd.errors import UserError
from sd.masks.augment import (AugmentSettings, CopyPasteAugmenter, distraction_frames,
                              imagenet_normalise, to_float_images)
from sd.masks.base import MaskModel, read_model_json, write_model_json
from sd.masks.metrics import binary_stats

WEIGHTS_SUBDIR = "segformer"
OFFLINE_LABEL = "offline, no pretraining"


@dataclass
class SegformerSettings:
    steps: int = 600                # optimiser steps (~5 min at 1 thread, see input_size)
    batch_size: int = 8
    lr: float = 1e-3                # peak AdamW learning rate (offline; pretrained uses lr_pretrained)
    lr_pretrained: float = 2e-4     # fine-tuning a pretrained encoder wants a smaller step
    weight_decay: float = 0.01
    warmup: int = 50                # linear warm-up steps, then cosine decay to 0
    # network input side; frames are upsampled to it. 128 -> 32x32 logits: at the native 64
    # the 16x16 logits cannot draw 2-3 px limbs (cheetah-run N=5 test IoU 0.52 at 64 vs 0.77
    # at 128, reacher-easy 0.64 vs 0.77), for ~2.5x the step time.
    input_size: int = 128
    dice_weight: float = 1.0        # soft-Dice term added to cross-entropy (small objects, e.g. reacher)
    seed: int = 0
    log_every: int = 50             # loss history granularity (recorded in model.json)
    augment: AugmentSettings = field(default_factory=AugmentSettings)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["augment"] = self.augment.to_dict()
        return d


def _mit_b0_config():
    """SegFormer MiT-b0 sizes (as nvidia/mit-b0), 2 labels."""
    from transformers import SegformerConfig
    return SegformerConfig(num_labels=2, hidden_sizes=[32, 64, 160, 256], depths=[2, 2, 2, 2],
                           num_attention_heads=[1, 2, 5, 8], sr_ratios=[8, 4, 2, 1],
                           decoder_hidden_size=256, id2label={0: "background", 1: "relevant"},
                           label2id={"background": 0, "relevant": 1})


def load_pretrained(weights: str):
    """SegformerForSemanticSegmentation from a local dir or hub id, with a fresh 2-label head."""
    from transformers import SegformerForSemanticSegmentation
    try:
        return SegformerForSemanticSegmentation.from_pretrained(
            weights, num_labels=2, ignore_mismatched_sizes=True,
            id2label={0: "background", 1: "relevant"}, label2id={"background": 0, "relevant": 1})
    except (OSError, ValueError) as exc:
        raise UserError(f"cannot load SegFormer weights {weights!r} (a local directory with a "
                        f"transformers SegFormer checkpoint, or a hub id such as nvidia/mit-b0 on a "
                        f"connected machine): {str(exc).splitlines()[0]}") from None


class SegformerMaskModel(MaskModel):

    def __init__(self, n_examples: int, *, weights: str | None = None,
                 settings: SegformerSettings | None = None, backgrounds: np.ndarray | None = None):
        from transformers import SegformerForSemanticSegmentation
        self.settings = settings or SegformerSettings()
        self.n_examples = int(n_examples)
        self.spec = f"segformer-{self.n_examples}"
        self.weights = weights
        self.label = f"pretrained: {weights}" if weights else OFFLINE_LABEL
        self.name = f"{self.spec} ({self.label})"
        self.backgrounds = backgrounds         # (M, H, W, 3) uint8 distraction frames, or None
        if weights:
            self.model = load_pretrained(weights)
        else:
            torch.manual_seed(self.settings.seed)
            self.model = SegformerForSemanticSegmentation(_mit_b0_config())
        self.model.eval()
        self.info: dict = {}

    # --- tensors ----------------------------------------------------------------------------
    def _logits(self, x: torch.Tensor, size) -> torch.Tensor:
        """x (B, 3, H, W) in [0, 1] -> (B, 2, *size) logits."""
        if x.shape[-1] != self.settings.input_size or x.shape[-2] != self.settings.input_size:
            x = F.interpolate(x, size=(self.settings.input_size,) * 2, mode="bilinear", align_corners=False)
        x = imagenet_normalise(x)
        logits = self.model(pixel_values=x).logits                          # (B, 2, S/4, S/4)
        return F.interpolate(logits, size=size, mode="bilinear", align_corners=False)

    def _inference_logits(self, x: torch.Tensor, size) -> torch.Tensor:
        """`_logits` for prediction (eval mode, no gradients), with the decode head's sums
        reordered: the same logits to float rounding (tests/test_masks.py: 1e-5), at ~1/7 of
        the head's cost. transformers' head projects each of the 4 encoder stages to D=256
        channels, upsamples all to the first stage's 32x32, concatenates them and fuses the
        4D channels with a 1x1 convolution (+ batch norm): ~270 MFLOP a frame, and PyTorch
        runs a 1x1 convolution on one thread at batch < 16 without oneDNN. Projection, fuse
        and the eval-mode batch norm are linear, and so is bilinear upsampling, so each
        stage's projection is folded with its block of the fuse (and the norm's scale) into
        one matrix applied before upsampling, and the stages are summed after it."""
        if x.shape[-1] != self.settings.input_size or x.shape[-2] != self.settings.input_size:
            x = F.interpolate(x, size=(self.settings.input_size,) * 2, mode="bilinear", align_corners=False)
        stages = self.model.segformer(imagenet_normalise(x), output_hidden_states=True,
                                      return_dict=True).hidden_states          # (B, C_i, h_i, w_i)
        head = self.model.decode_head
        bn = head.batch_norm
        scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)               # (D,)
        fuse = head.linear_fuse.weight[:, :, 0, 0] * scale[:, None]          # (D, 4D)
        d, n, top = fuse.shape[0], len(stages), stages[0].shape[2:]
        total = None
        for i, (h, mlp) in enumerate(zip(stages, head.linear_projections)):
            block = fuse[:, (n - 1 - i) * d:(n - i) * d]       # the head concatenates stages last-first
            b, c, hh, ww = h.shape
            y = torch.addmm(block @ mlp.proj.bias, h.flatten(2).transpose(1, 2).reshape(-1, c),
                            (block @ mlp.proj.weight).T)                          # (B*hh*ww, D)
            y = y.reshape(b, hh, ww, d).permute(0, 3, 1, 2)
            if (hh, ww) != tuple(top):
                y = F.interpolate(y, size=top, mode="bilinear", align_corners=False)
            total = y if total is None else total + y
        hidden = torch.relu(total + (bn.bias - scale * bn.running_mean)[:, None, None])
        logits = head.classifier(hidden)                                        # (B, 2, S/4, S/4)
        return F.interpolate(logits, size=size, mode="bilinear", align_corners=False)

    def loss(self, logits: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
        """logits (B, 2, H, W), masks (B, H, W) bool -> cross-entropy + dice_weight * soft Dice."""
        ce = F.cross_entropy(logits, masks.long())
        if not self.settings.dice_weight:
            return ce
        p = logits.softmax(1)[:, 1]                                         # (B, H, W)
        t = masks.float()
        dice = 1 - (2 * (p * t).sum((1, 2)) + 1) / (p.sum((1, 2)) + t.sum((1, 2)) + 1)
        return ce + self.settings.dice_weight * dice.mean()

    # --- interface --------------------------------------------------------------------------
    def fit(self, images: np.ndarray, masks: np.ndarray, progress=None) -> dict:
        """images (N, H, W, 3) uint8, masks (N, H, W) bool. Returns a summary (also kept in
        self.info and written to model.json by save). progress(str) gets a line now and then."""
        s = self.settings
        if len(images) != self.n_examples:
            raise ValueError(f"{self.spec} fitted on {len(images)} examples")
        backgrounds = self.backgrounds
        background_source = "train-split distraction frames saved with the examples"
        if backgrounds is None or len(backgrounds) == 0:
            backgrounds = distraction_frames(256, images.shape[1], seed=s.seed)
            background_source = "builtin train-split distraction frames"
        aug = CopyPasteAugmenter(images, masks, backgrounds, s.augment, seed=s.seed)
        lr = s.lr_pretrained if self.weights else s.lr
        opt = torch.optim.AdamW(self.model.parameters(), lr=lr, weight_decay=s.weight_decay)
        schedule = lambda k: min(1.0, (k + 1) / max(1, s.warmup)) * 0.5 * (1 + np.cos(np.pi * k / s.steps))
        sched = torch.optim.lr_scheduler.LambdaLR(opt, schedule)
        torch.manual_seed(s.seed)
        history, window = [], []
        size = images.shape[1:3]
        start = time.perf_counter()
        self.model.train()
        for step in range(s.steps):
            x, y = aug.sample(s.batch_size)                                  # (B,3,H,W), (B,H,W)
            loss = self.loss(self._logits(x, size), y)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            window.append(loss.item())
            if len(window) == s.log_every or step == s.steps - 1:
                history.append([step + 1, float(np.mean(window))])
                window = []
                if progress and (len(history) % 10 == 0 or step == s.steps - 1):
                    progress(f"step {step + 1}/{s.steps}: loss {history[-1][1]:.4f} "
                             f"({time.perf_counter() - start:.0f} s)")
        self.model.eval()
        fit_seconds = time.perf_counter() - start
        with torch.inference_mode():
            examples_x = to_float_images(images)
            pred = self._logits(examples_x, size).argmax(1).numpy().astype(bool)
        self.info = {"fit_seconds": fit_seconds, "loss_history": history,
                     "train_iou_on_examples": binary_stats(torch.from_numpy(pred),
                                                           torch.from_numpy(masks))["iou"],
                     "backgrounds": background_source, "n_backgrounds": int(len(backgrounds)),
                     "torch_threads": torch.get_num_threads()}
        return self.info

    def predict(self, images, *, gt_masks=None, parts=None):
        """(B, H, W, 3) uint8 -> (B, H, W) bool; gt_masks/parts are ignored."""
        images = np.asarray(images)
        with torch.inference_mode():
            x = torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).float().div_(255)
            logits = (self._logits if self.model.training else self._inference_logits)(x, images.shape[1:3])
            return (logits[:, 1] > logits[:, 0]).numpy()

    def save(self, directory, extra: dict | None = None):
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        self.model.save_pretrained(directory / WEIGHTS_SUBDIR)             # safetensors
        write_model_json(directory, {
            "spec": self.spec, "name": self.name, "kind": "segformer", "label": self.label,
            "weights": self.weights, "n_examples": self.n_examples,
            "settings": self.settings.to_dict(), **self.info, **(extra or {})})

    @classmethod
    def load(cls, directory):
        from transformers import SegformerForSemanticSegmentation
        directory = Path(directory)
        info = read_model_json(directory)
        settings = SegformerSettings(**{k: v for k, v in info["settings"].items() if k != "augment"},
                                     augment=AugmentSettings(**info["settings"]["augment"]))
        self = cls.__new__(cls)
        self.settings, self.n_examples, self.weights = settings, info["n_examples"], info["weights"]
        self.spec, self.label, self.name = info["spec"], info["label"], info["name"]
        self.backgrounds, self.info = None, info
        try:
            # save() writes safetensors; never fall back to a (pickled) pytorch_model.bin
            self.model = SegformerForSemanticSegmentation.from_pretrained(
                directory / WEIGHTS_SUBDIR, use_safetensors=True)
        except OSError as exc:
            raise UserError(f"corrupt SegFormer model directory {directory}: {str(exc).splitlines()[0]}") from None
        self.model.eval()
        return self
