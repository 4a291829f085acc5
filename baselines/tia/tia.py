"""TIA (Fu, Yang, Agrawal, Jaakkola, "Learning Task Informed Abstractions", ICML 2021) on
the suite's DreamerV3 core: the maths and modules (the script is train.py, the sources of
every value are in README.md).

Two world models share one observation:

  * the task stream is the core world model unchanged (encoder, RSSM, reward and continue
    heads); the policy acts and imagines with it alone;
  * the distractor stream has its own encoder and RSSM (sd/agent/rssm.py, the same sizes).

Each stream has a decoder that outputs an image and mask features; a 1x1 convolution over
the two streams' mask features gives one sigmoid mask M, and the observation is
reconstructed as the per-pixel composite

    o_hat = M * o_task + (1 - M) * o_distractor                               (composite)

The distractor stream also reconstructs the observation alone (its own decoder), and an
adversarial reward head is fitted to predict the reward from the distractor's (detached)
features, while the distractor's features are trained to defeat it:

    adversary:   min_psi  E[(r - f_psi(sg(s^-)))^2]            (its own Adam, N iterations)
    model:       ... - lambda_adv * E[(r - f_psi(s^-))^2]     (the features, not psi)

Every Gaussian image/reward likelihood here uses the core's convention (squared error
summed over pixels, = 2x the unit-variance Gaussian NLL up to a constant), so the
original's relative scales of these terms carry over unchanged (against the KL they
weigh 2x: README, Loss terms).

Loss terms added to the core's (names -> scales in agent.loss_scales, set by train.py):
  tia_joint        composite reconstruction          (B, T)   scale: the core's "image"
  tia_disen_only   distractor-only reconstruction     (B, T)   scale: disen_rec_scale
  tia_dyn/tia_rep  distractor RSSM KL terms           (B, T)   scale: disen_kl_scale x dyn/rep
  tia_adv          -(r - f_psi(s^-))^2               (B, T)   scale: disen_neg_rew_scale
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn
from torch.func import functional_call

from sd.agent.agent import Agent
from sd.agent.maths import kl_losses
from sd.agent.nets import MLP, Decoder, Encoder, init_weight
from sd.agent.rssm import RSSM
from sd.agent.world_model import autocast
from sd.objective import image_to_float

# extra world-model loss terms of this baseline (each needs a scale in agent.loss_scales)
TERMS = ("tia_joint", "tia_disen_only", "tia_dyn", "tia_rep", "tia_adv")
ADVERSARY_OPT = "tia_adversary"   # name of the adversary's optimiser in extra_optimizers


@dataclass
class Hyper:
    """TIA's own hyperparameters (official code kyonofx/tia, Dreamer/train_configs/tia.yaml,
    block `dmc`; line numbers in README.md). Everything else is the core's (AgentConfig)."""
    disen_rec_scale: float = 1.5          # distractor-only reconstruction scale (tia.yaml:37)
    disen_neg_rew_scale: float = 20000.0  # adversarial reward scale (tia.yaml:36)
    disen_kl_scale: float = 1.0           # distractor KL scale, times the core's dyn/rep (tia.yaml:38)
    num_reward_opt_iters: int = 20        # adversary Adam steps per model update (tia.yaml:35)
    disen_reward_lr: float = 6e-4         # adversary learning rate (tia.yaml:49)
    disen_reward_eps: float = 1e-7        # adversary Adam epsilon (TF2 Adam default; tools.py:357)
    disen_reward_clip: float = 100.0      # adversary global-norm gradient clip (grad_clip, tia.yaml:53)
    adversary_units: int = 400            # adversary MLP width (num_units, tia.yaml:28; dreamers.py:454-455)
    adversary_layers: int = 2             # adversary MLP hidden layers (DenseDecoder((), 2, ...), dreamers.py:454)


def loss_scales(hyper: Hyper, core: dict) -> dict:
    """Scales of TERMS given the core's loss scales (deterministic, so a resume sees the
    same config): the composite plays the core image term's role; the distractor KL is
    the core's two KL terms times disen_kl_scale."""
    return {"tia_joint": core["image"], "tia_disen_only": hyper.disen_rec_scale,
            "tia_dyn": hyper.disen_kl_scale * core["dyn"],
            "tia_rep": hyper.disen_kl_scale * core["rep"],
            "tia_adv": hyper.disen_neg_rew_scale}


# ----------------------------------------------------------------------------------------
# The distinctive maths
# ----------------------------------------------------------------------------------------

def composite(task_image, disen_image, mask):
    """Per-pixel mask-weighted composite of the two streams' images.
    task_image, disen_image (B, T, 3, H, W); mask (B, T, 1, H, W) in [0, 1] (the task
    stream's weight) -> (B, T, 3, H, W). A mask of ones gives the task stream's image."""
    return mask * task_image + (1.0 - mask) * disen_image


def squared_error(pred, target):
    """(B, T, C, H, W) -> (B, T): summed over pixels and channels (the core's image term)."""
    return (pred - target).square().sum((-3, -2, -1))


def adversary_loss(pred, reward):
    """The adversary's own objective, the original's Gaussian reward NLL up to a constant:
    mean over (B, T) of 0.5 (r - f(s^-))^2. pred, reward (B, T)."""
    return 0.5 * (pred - reward).square().mean()


def adversarial_term(pred, reward):
    """The model-loss term that trains the distractor features to defeat the adversary:
    -(r - f(s^-))^2 per step (B, T), scaled by disen_neg_rew_scale (positive), i.e.
    + lambda * log-likelihood of the reward under the adversary, as in the original."""
    return -(pred - reward).square()


# ----------------------------------------------------------------------------------------
# Modules
# ----------------------------------------------------------------------------------------

class MaskedDecoder(nn.Module):
    """The core's conv decoder with 3 image + 3 mask-feature channels (the original's
    ConvDecoderMask): (B, T, F) -> image (B, T, 3, H, W), mask features (B, T, 3, H, W)."""

    def __init__(self, feat_dim: int, depth: int, image_size: int, minres: int, eps: float):
        super().__init__()
        self.net = Decoder(feat_dim, depth, 6, image_size, minres, eps)

    def forward(self, feat):
        out = self.net(feat)
        return out[..., :3, :, :], out[..., 3:, :, :]


class MaskMixer(nn.Module):
    """1x1 convolution over the two streams' mask features (3 + 3 channels) to one
    channel, then a sigmoid: the task stream's per-pixel weight M (B, T, 1, H, W)."""

    def __init__(self):
        super().__init__()
        self.conv = nn.Conv2d(6, 1, 1)
        init_weight(self.conv.weight, "uniform")      # glorot uniform, as Keras' default
        nn.init.zeros_(self.conv.bias)

    def forward(self, task_mask_feat, disen_mask_feat):
        x = torch.cat([task_mask_feat, disen_mask_feat], -3)   # (B, T, 6, H, W)
        lead = x.shape[:-3]
        logit = self.conv(x.reshape(-1, *x.shape[-3:]))          # (N, 1, H, W)
        return torch.sigmoid(logit).reshape(*lead, *logit.shape[1:])


class TIAModel(nn.Module):
    """Everything of TIA that the world-model optimiser trains: the task stream's masked
    decoder, the whole distractor stream (encoder, RSSM, masked decoder, decoder alone)
    and the mask mixer. The adversarial reward head is not here (own optimiser)."""

    def __init__(self, cfg, action_dim: int):
        super().__init__()
        c = cfg
        self.task_decoder = MaskedDecoder(c.feat_dim, c.cnn_depth, c.image_size, c.minres, c.norm_eps)
        self.encoder = Encoder(c.cnn_depth, c.image_size, c.minres, 3, c.norm_eps)
        self.rssm = RSSM(c.deter, c.stoch, c.classes, c.units, self.encoder.out_dim, action_dim,
                         c.unimix, c.action_clip, c.norm_eps)
        self.disen_decoder = MaskedDecoder(c.feat_dim, c.cnn_depth, c.image_size, c.minres, c.norm_eps)
        self.disen_only_decoder = Decoder(c.feat_dim, c.cnn_depth, 3, c.image_size, c.minres, c.norm_eps)
        self.mixer = MaskMixer()


class TIAAgent(Agent):
    """The core agent (whose world model is TIA's task stream) plus the distractor stream,
    the composite reconstruction and the adversarial reward head."""

    def __init__(self, cfg, spec, action_dim, device="cpu", seed=0, *, hyper: Hyper | None = None):
        super().__init__(cfg, spec, action_dim, device, seed)
        self.hyper = hyper = hyper or Hyper()
        self._tia_index = len(self.wm.extra_modules)
        self.add_model_params(TIAModel(cfg, action_dim))
        # Kept out of the world model (not in its optimiser); an attribute, so it is in
        # this agent's state_dict and hence in the checkpoint.
        self.adversary = MLP(cfg.feat_dim, 1, hyper.adversary_units, hyper.adversary_layers,
                             outscale=1.0, eps=cfg.norm_eps).to(self.device)
        self.extra_optimizers[ADVERSARY_OPT] = torch.optim.Adam(
            self.adversary.parameters(), hyper.disen_reward_lr, eps=hyper.disen_reward_eps)
        self.wm.extra_terms.append(self.tia_terms)

    @property
    def tia(self) -> TIAModel:
        return self.wm.extra_modules[self._tia_index]

    def model_grad_groups(self) -> dict[str, list]:
        """The original's three optimisers, each clipped on its own (dreamers.py:415-417,
        486-494): the task stream (the core world model), the distractor stream (its
        encoder, RSSM and decoder alone) and the decoders (both masked decoders and the
        mask conv). One clip over all would let the distractor's adversarial gradients
        (~5,700 at initialisation on the tiny model) scale down the task stream's step."""
        t = self.tia
        distractor = [*t.encoder.parameters(), *t.rssm.parameters(), *t.disen_only_decoder.parameters()]
        decoders = [*t.task_decoder.parameters(), *t.disen_decoder.parameters(), *t.mixer.parameters()]
        own = {id(p) for p in t.parameters()}
        task = [p for p in self.wm.parameters() if id(p) not in own]
        return {"model": task, "tia_distractor": distractor, "tia_decoders": decoders}

    def distractor(self, x, action, is_first, generator=None):
        """The distractor stream's filter: encoder input (B, T, 3, H, W) -> h, z, post,
        prior, feat (B, T, F)."""
        embed = self.tia.encoder(x)                                        # (B, T, E)
        h, z, post, prior = self.tia.rssm.observe(embed, action, is_first, generator)
        return h, z, post, prior, torch.cat([h, z], -1)

    def fit_adversary(self, feat, reward) -> dict:
        """num_reward_opt_iters Adam steps of the adversary on detached distractor features
        feat (B, T, F) and rewards (B, T), before the model loss uses it (the original's
        order, dreamers.py:330-346). Returns its loss before and after."""
        opt, h = self.extra_optimizers[ADVERSARY_OPT], self.hyper
        feat, reward = feat.detach().float(), reward.detach().float()
        params = list(self.adversary.parameters())
        before = after = None
        for i in range(h.num_reward_opt_iters):
            loss = adversary_loss(self.adversary(feat).squeeze(-1), reward)
            if i == 0:
                before = loss.detach()
            opt.zero_grad(set_to_none=True)
            loss.backward(inputs=params)
            norm = nn.utils.clip_grad_norm_(params, h.disen_reward_clip)
            opt.step()
        with torch.no_grad():
            after = adversary_loss(self.adversary(feat).squeeze(-1), reward)
        out = {"tia/adv_loss_after": after}
        if before is not None:
            out.update({"tia/adv_loss_before": before, "grad/tia_adversary": norm})
        return out

    def adversary_on(self, feat):
        """The adversary's prediction (B, T) with its parameters held fixed: the model loss
        moves the distractor features only (no gradient reaches the adversary)."""
        frozen = {k: v.detach() for k, v in self.adversary.named_parameters()}
        return functional_call(self.adversary, frozen, (feat,)).squeeze(-1)

    def tia_terms(self, ctx):
        """Extra world-model terms (sd.agent.world_model): ctx from the core's loss."""
        cfg, batch = self.cfg, ctx["batch"]
        metrics = {}
        with autocast(cfg, self.device):
            _, _, post, prior, feat = self.distractor(ctx["encoder_input"], batch["action"],
                                                      batch["is_first"], ctx["generator"])
            task_img, task_mfeat = self.tia.task_decoder(ctx["feat"])          # (B, T, 3, H, W)
            disen_img, disen_mfeat = self.tia.disen_decoder(feat)
            mask = self.tia.mixer(task_mfeat, disen_mfeat)                     # (B, T, 1, H, W)
            alone = self.tia.disen_only_decoder(feat)                          # (B, T, 3, H, W)
        target = image_to_float(batch["image"])                                # (B, T, 3, H, W)
        joint = composite(task_img.float(), disen_img.float(), mask.float())
        dyn, rep, kl = kl_losses(post.float(), prior.float(), cfg.free_nats)
        feat, reward = feat.float(), batch["reward"].float()
        # The adversary is fitted only in a training step (not in the qualitative dump,
        # which runs this loss under no_grad with the agent in eval mode).
        if torch.is_grad_enabled() and self.training:
            metrics.update(self.fit_adversary(feat, reward))
        terms = {"tia_joint": squared_error(joint, target),
                 "tia_disen_only": squared_error(alone.float(), target),
                 "tia_dyn": dyn, "tia_rep": rep,
                 "tia_adv": adversarial_term(self.adversary_on(feat), reward)}
        ctx["rgb"] = joint                                   # qualitative dump: the composite
        with torch.no_grad():
            metrics["tia/mask_mean"] = mask.float().mean()
            metrics["tia/kl"] = kl.mean()
            metrics["tia/task_only_image"] = squared_error(task_img.float(), target).mean()
        return terms, metrics
