"""World model: encoder, RSSM, decoder(s) via the method's ReconstructionObjective, reward
and continue heads; its loss is a dict of named (B, T) terms with scales from config.

Extension points (so SD variants and baselines need no copy of the agent):
  * the method's `ReconstructionObjective` decides the encoder input, the RGB target and
    the image/mask terms (sd.objective); `rgb_target: none` builds no decoder at all
    (reconstruction-free baselines);
  * `train_view`: an optional `fn(x, generator) -> x` applied to the encoder input
    (B, T, 3, H, W) during training only (e.g. random-shift augmentation); acting and
    evaluation see the plain input;
  * `extra_terms`: callables `fn(ctx) -> (terms, metrics)` receiving the context dict
    (batch, encoder_input, embed, h, z, feat, post, prior, rgb, generator) and returning
    more (B, T) terms; their modules go into `extra_modules` (`Agent.add_model_params`)
    so they are optimised and checkpointed with the model. Every term needs a scale in
    `AgentConfig.loss_scales`. A term may put its own image prediction in ctx["rgb"]
    (for the qualitative dump) when the model has no decoder.
"""
from __future__ import annotations

import contextlib
from typing import Callable

import torch
import torch.nn.functional as F
from torch import nn

from sd.agent.config import AgentConfig
from sd.agent.maths import TwoHot, categorical_entropy, kl_losses
from sd.agent.nets import MLP, Decoder, Encoder
from sd.agent.rssm import RSSM
from sd.errors import UserError
from sd.methods import MethodSpec
from sd.objective import ReconstructionObjective


def autocast(cfg: AgentConfig, device: torch.device):
    if cfg.precision == "bf16":
        return torch.autocast(device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


class WorldModel(nn.Module):
    def __init__(self, cfg: AgentConfig, spec: MethodSpec, action_dim: int):
        super().__init__()
        self.cfg = cfg
        feat = cfg.feat_dim
        self.encoder = Encoder(cfg.cnn_depth, cfg.image_size, cfg.minres, 3, cfg.norm_eps)
        self.rssm = RSSM(cfg.deter, cfg.stoch, cfg.classes, cfg.units, self.encoder.out_dim,
                         action_dim, cfg.unimix, cfg.action_clip, cfg.norm_eps)
        self.decoder = self.make_decoder(3) if spec.rgb_target != "none" else None
        self.objective = ReconstructionObjective(spec, self.make_decoder)
        self.reward_head = MLP(feat, cfg.bins, cfg.units, cfg.layers, outscale=0.0, eps=cfg.norm_eps)
        self.cont_head = MLP(feat, 1, cfg.units, cfg.layers, outscale=1.0, eps=cfg.norm_eps)
        self.register_buffer("bins", torch.linspace(cfg.bin_low, cfg.bin_high, cfg.bins))
        self.train_view: Callable | None = None
        self.extra_terms: list[Callable] = []
        self.extra_modules = nn.ModuleList()
        if cfg.compile:
            self.encoder.compile()
            if self.decoder is not None:
                self.decoder.compile()

    def make_decoder(self, out_channels: int) -> Decoder:
        c = self.cfg
        return Decoder(c.feat_dim, c.cnn_depth, out_channels, c.image_size, c.minres, c.norm_eps)

    # --- acting -------------------------------------------------------------------------
    def embed(self, obs: dict) -> torch.Tensor:
        return self.encoder(self.objective.encoder_input(obs))

    # --- training -------------------------------------------------------------------------
    def loss(self, batch: dict, generator=None):
        """batch: replay tensors (B, T, ...). Returns (scalar loss, context, metrics)."""
        cfg = self.cfg
        device = batch["action"].device
        with autocast(cfg, device):
            x = self.objective.encoder_input(batch)                   # (B, T, 3, H, W)
            if self.train_view is not None and self.training:
                x = self.train_view(x, generator)
            embed = self.encoder(x)                                    # (B, T, E)
            h, z, post, prior = self.rssm.observe(embed, batch["action"], batch["is_first"], generator)
            feat = torch.cat([h, z], -1)                               # (B, T, F)
            rgb = self.decoder(feat) if self.decoder is not None else None  # (B, T, 3, H, W)
            reward_logits = self.reward_head(feat)
            cont_logits = self.cont_head(feat).squeeze(-1)
        if rgb is not None:
            terms, metrics = self.objective.losses(feat, rgb.float(), batch)
            terms = dict(terms)
        else:
            terms, metrics = {}, {}
        terms["reward"] = -TwoHot(reward_logits, self.bins).log_prob(batch["reward"])
        cont_target = 1.0 - batch["is_terminal"].float()
        terms["cont"] = F.binary_cross_entropy_with_logits(cont_logits.float(), cont_target, reduction="none")
        post, prior = post.float(), prior.float()
        terms["dyn"], terms["rep"], kl = kl_losses(post, prior, cfg.free_nats)
        ctx = dict(batch=batch, encoder_input=x, embed=embed, h=h, z=z, feat=feat, post=post,
                   prior=prior, rgb=rgb, generator=generator)
        for fn in self.extra_terms:
            more_terms, more_metrics = fn(ctx)
            terms.update(more_terms)
            metrics.update(more_metrics)
        ctx["term_names"] = tuple(terms)
        total = 0.0
        for name, term in terms.items():
            if name not in cfg.loss_scales:
                raise UserError(f"loss term {name!r} has no scale in agent.loss_scales "
                                f"(have: {', '.join(sorted(cfg.loss_scales))})")
            total = total + cfg.loss_scales[name] * term.float().mean()
        with torch.no_grad():
            stats = {f"loss/{k}": v.float().mean() for k, v in terms.items()}
            stats["loss/model"] = total.detach()
            stats["wm/kl"] = kl.mean()
            stats["wm/post_ent"] = categorical_entropy(post).mean()
            stats["wm/prior_ent"] = categorical_entropy(prior).mean()
            stats["wm/reward_pred_mag"] = TwoHot(reward_logits, self.bins).mean().abs().max()
        stats.update(metrics)
        return total, ctx, stats
