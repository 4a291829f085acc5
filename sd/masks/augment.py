"""Training-time augmentation for mask models fitted on a handful of examples.

The examples come with masks, so copy-paste is free: the masked foreground of one example
is moved (shift/scale/rotation/flip) and pasted onto a new background, and the pasted
mask is the label. Backgrounds are either
  * a "scene": another example whose relevant pixels are replaced by a distraction frame
    (what the skybox shows in the distracted env), so floor and scenery stay realistic, or
  * a whole distraction frame (train-split background-video frames, saved with the
    examples by `sd masks examples`; never the test split).
Backgrounds get strong colour jitter (they are what changes at test time), the
foreground only mild jitter (its appearance is fixed by the simulator).

Flips: horizontal only. Left-right mirroring keeps every DMC and Meta-World scene
physically plausible (gravity points down either way); vertical flips would not, and
test frames never show an upside-down world.

Everything runs batched in torch (affine_grid/grid_sample): a batch of 16 64x64 samples
costs about a millisecond, small next to a SegFormer step.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F


@dataclass
class AugmentSettings:
    p_identity: float = 0.15          # share of samples that are an example as-is (mild jitter only)
    p_whole_frame: float = 0.3        # share of pastes onto a whole distraction frame, not a scene
    scale: tuple = (0.8, 1.25)        # foreground scale range
    shift: float = 0.15               # max foreground shift, as a fraction of the image side
    rotate_deg: float = 15.0          # max foreground rotation (degrees)
    hflip: bool = True                # horizontal flips (see module docstring)
    background_jitter: float = 0.4    # brightness/contrast/colour-mixing strength on backgrounds
    foreground_jitter: float = 0.1    # the same on the pasted foreground

    def to_dict(self) -> dict:
        d = asdict(self)
        d["scale"] = list(self.scale)
        return d


# ImageNet statistics, as SegformerImageProcessor and SamProcessor normalise (what
# pretrained weights expect).
IMAGENET_MEAN = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
IMAGENET_STD = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)


def imagenet_normalise(x: torch.Tensor) -> torch.Tensor:
    """(B, 3, H, W) in [0, 1] -> ImageNet-normalised."""
    return (x - IMAGENET_MEAN) / IMAGENET_STD


def to_float_images(images: np.ndarray) -> torch.Tensor:
    """(N, H, W, 3) uint8 -> (N, 3, H, W) float32 in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).float().div_(255.0)


def colour_jitter(x: torch.Tensor, strength: float, gen: torch.Generator) -> torch.Tensor:
    """x (B, 3, H, W) in [0, 1] -> same; brightness, contrast, and a random 3x3 colour mix
    near identity (shifts hue and saturation), each scaled by `strength`."""
    if strength <= 0:
        return x
    b = x.shape[0]
    u = lambda *shape: torch.rand(*shape, generator=gen) * 2 - 1       # U(-1, 1)
    brightness = 1 + strength * u(b, 1, 1, 1)
    contrast = 1 + strength * u(b, 1, 1, 1)
    mix = torch.eye(3) + 0.5 * strength * u(b, 3, 3)                    # (B, 3, 3)
    mean = x.mean(dim=(1, 2, 3), keepdim=True)
    x = (x - mean) * contrast + mean
    x = torch.einsum("bij,bjhw->bihw", mix, x) * brightness
    return x.clamp_(0, 1)


def _affine(b: int, *, scale, shift, rotate_deg, hflip, gen) -> torch.Tensor:
    """(B, 2, 3) sampling matrices for affine_grid: output pixel -> input location. An object
    scaled by s is sampled with 1/s; flipping negates the x column."""
    r = lambda lo, hi: lo + (hi - lo) * torch.rand(b, generator=gen)
    s = torch.exp(r(math.log(scale[0]), math.log(scale[1])))
    angle = r(-rotate_deg, rotate_deg) * math.pi / 180
    tx, ty = r(-2 * shift, 2 * shift), r(-2 * shift, 2 * shift)        # normalised coords span 2
    flip = torch.where(torch.rand(b, generator=gen) < 0.5, -1.0, 1.0) if hflip else torch.ones(b)
    cos, sin = torch.cos(angle) / s, torch.sin(angle) / s
    theta = torch.stack([torch.stack([cos * flip, -sin, tx], 1),
                         torch.stack([sin * flip, cos, ty], 1)], 1)
    return theta


def _warp(x, theta, mode):
    grid = F.affine_grid(theta, list(x.shape), align_corners=False)
    return F.grid_sample(x, grid, mode=mode, padding_mode="zeros", align_corners=False)


class CopyPasteAugmenter:
    """Draws augmented (image, mask) training batches from N examples and M backgrounds."""

    def __init__(self, images: np.ndarray, masks: np.ndarray, backgrounds: np.ndarray,
                 settings: AugmentSettings | None = None, seed: int = 0):
        # images (N, H, W, 3) uint8, masks (N, H, W) bool, backgrounds (M, H, W, 3) uint8
        if images.shape[1:3] != backgrounds.shape[1:3]:
            raise ValueError(f"backgrounds {backgrounds.shape[1:3]} differ in size from images {images.shape[1:3]}")
        self.settings = settings or AugmentSettings()
        self.images = to_float_images(images)                           # (N, 3, H, W)
        self.masks = torch.from_numpy(np.asarray(masks, bool))[:, None].float()  # (N, 1, H, W)
        self.backgrounds = to_float_images(backgrounds)                 # (M, 3, H, W)
        self.gen = torch.Generator().manual_seed(int(seed))

    def _pick(self, n: int, b: int) -> torch.Tensor:
        return torch.randint(0, n, (b,), generator=self.gen)

    def _backgrounds(self, b: int) -> torch.Tensor:
        """(B, 3, H, W): a distraction frame, zoomed in/out a little and maybe flipped."""
        bg = self.backgrounds[self._pick(len(self.backgrounds), b)]
        theta = _affine(b, scale=(1.0, 1.5), shift=0.1, rotate_deg=0.0,
                        hflip=self.settings.hflip, gen=self.gen)
        return _warp(bg, theta, "bilinear")

    def sample(self, b: int) -> tuple[torch.Tensor, torch.Tensor]:
        """-> images (B, 3, H, W) float in [0, 1], masks (B, H, W) bool."""
        s, g = self.settings, self.gen
        frames = self._backgrounds(b)
        # scene: an example with its relevant pixels filled by the distraction frame
        j = self._pick(len(self.images), b)
        scene = self.images[j] * (1 - self.masks[j]) + frames * self.masks[j]
        if s.hflip:
            flip = torch.rand(b, generator=g) < 0.5
            scene[flip] = scene[flip].flip(-1)
        whole = (torch.rand(b, generator=g) < s.p_whole_frame).view(b, 1, 1, 1)
        background = colour_jitter(torch.where(whole, frames, scene), s.background_jitter, g)
        # foreground: another example's relevant pixels, moved
        i = self._pick(len(self.images), b)
        theta = _affine(b, scale=s.scale, shift=s.shift, rotate_deg=s.rotate_deg, hflip=s.hflip, gen=g)
        # colour = bilinear average over foreground pixels only (premultiplied), so no
        # scene pixel of the source example leaks into the pasted edge; hard label (nearest)
        m = self.masks[i]
        fg = _warp(self.images[i] * m, theta, "bilinear") / _warp(m, theta, "bilinear").clamp_min(1e-6)
        fg = colour_jitter(fg.clamp_(0, 1), s.foreground_jitter, g)
        fg_mask = _warp(m, theta, "nearest")                            # (B, 1, H, W) in {0, 1}
        out = background * (1 - fg_mask) + fg * fg_mask
        # a share of untouched examples keeps the real image statistics in every batch
        identity = (torch.rand(b, generator=g) < s.p_identity)
        out[identity] = colour_jitter(self.images[i[identity]], s.foreground_jitter, g)
        fg_mask[identity] = self.masks[i[identity]]
        return out, fg_mask[:, 0] > 0.5


def distraction_frames(n: int, size: int, seed: int = 0, videos=None, split: str = "train") -> np.ndarray:
    """(n, size, size, 3) uint8 frames drawn from the env's background videos of `split`
    (train: never the held-out test videos). videos: None = the offline builtin clips, or
    the folder the envs use (sd.envs.make(videos=...))."""
    from sd.envs.video_sources import open_library
    library = open_library(videos, split, size)
    rng = np.random.default_rng(seed)
    clips = rng.integers(len(library), size=n)
    out = np.empty((n, size, size, 3), np.uint8)
    for k, clip in enumerate(clips):
        frames = library.frames(int(clip))
        out[k] = frames[rng.integers(len(frames))]
    return out
