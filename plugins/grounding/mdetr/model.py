"""The MDETR network, composed from :mod:`.backbone`, :mod:`.position` and :mod:`.transformer`.

Forward pass (one image + one instruction per batch row):

1. backbone → 1×1 ``input_proj`` → image tokens (h·w, d) with 2-D sine positions;
2. frozen language-model token features → ``resizer`` (Linear + LayerNorm + dropout, MDETR's
   FeatureResizer) → text tokens (L, d) with zero positions;
3. the concatenated sequence → transformer encoder (joint image–text memory);
4. decoder queries cross-attend to the whole memory. With ``query_selection`` (the shipped
   tiny model) the queries are the top-k encoder image tokens by an objectness head, each
   with a box proposal that every decoder layer refines; otherwise learned ``query_embed``
   as in MDETR;
5. heads on every decoder layer: ``bbox_embed`` (MLP → sigmoid (cx, cy, w, h)),
   ``class_embed`` (soft-token logits over ``num_token_slots`` text positions + no-object),
   contrastive projections of queries and text tokens (L2-normalised, 64-d), and a per-text-
   token role tagger (other / target / base, :mod:`.roles`).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from cell.plugins.grounding.mdetr.backbone import build_backbone
from cell.plugins.grounding.mdetr.box_ops import inverse_sigmoid
from cell.plugins.grounding.mdetr.config import MdetrModelConfig
from cell.plugins.grounding.mdetr.position import PositionEmbeddingSine, sine_box_embedding
from cell.plugins.grounding.mdetr.transformer import TransformerDecoder, TransformerEncoder

IMAGE_MEAN = (0.485, 0.456, 0.406)
IMAGE_STD = (0.229, 0.224, 0.225)
ANCHOR_SIZE = 0.1
"""Width and height (normalised) of the per-token anchor boxes of query selection."""


class MLP(nn.Module):
    """DETR's MLP: ``num_layers`` linears with ReLU between (names ``layers.i``)."""

    def __init__(self, din: int, dhid: int, dout: int, num_layers: int) -> None:
        super().__init__()
        dims = [din] + [dhid] * (num_layers - 1)
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(dims, dims[1:] + [dout]))

    def forward(self, x: Tensor) -> Tensor:
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i < len(self.layers) - 1:
                x = F.relu(x)
        return x


class FeatureResizer(nn.Module):
    """Linear + LayerNorm(eps 1e-12) + dropout: language features → d (MDETR names)."""

    def __init__(self, din: int, dout: int, dropout: float) -> None:
        super().__init__()
        self.fc = nn.Linear(din, dout)
        self.layer_norm = nn.LayerNorm(dout, eps=1e-12)
        self.dropout = nn.Dropout(dropout)

    def forward(self, x: Tensor) -> Tensor:
        return self.dropout(self.layer_norm(self.fc(x)))


class MDETR(nn.Module):
    """Modulated detection transformer. See the module docstring."""

    def __init__(self, cfg: MdetrModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        d = cfg.hidden_dim
        self.backbone = build_backbone(cfg)
        self.input_proj = nn.Conv2d(self.backbone.num_channels, d, 1)
        self.position = PositionEmbeddingSine(d // 2)
        self.resizer = FeatureResizer(cfg.text_dim, d, cfg.dropout)
        self.encoder = TransformerEncoder(cfg.enc_layers, d, cfg.nheads, cfg.dim_feedforward, cfg.dropout)
        self.decoder = TransformerDecoder(cfg.dec_layers, d, cfg.nheads, cfg.dim_feedforward, cfg.dropout)
        self.query_embed = nn.Embedding(cfg.num_queries, d)
        self.class_embed = nn.Linear(d, cfg.num_token_slots + 1)
        self.bbox_embed = MLP(d, d, 4, 3)
        self.contrastive_align_projection_image = nn.Linear(d, cfg.contrastive_dim)
        self.contrastive_align_projection_text = nn.Linear(d, cfg.contrastive_dim)
        if cfg.query_selection:
            self.enc_output = nn.Sequential(nn.Linear(d, d), nn.LayerNorm(d))
            self.enc_score = nn.Linear(d, 1)
            self.enc_bbox = MLP(d, d, 4, 3)
            self.query_pos_head = MLP(d, d, d, 2)
            nn.init.constant_(self.enc_score.bias, -4.0)
            for m in (self.enc_bbox, self.bbox_embed):
                nn.init.zeros_(m.layers[-1].weight)
                nn.init.zeros_(m.layers[-1].bias)
        if cfg.role_head:
            self.role_embed = nn.Linear(d, 3)
        for name, p in self.encoder.named_parameters():
            if p.dim() > 1:
                nn.init.xavier_uniform_(p)
        for name, p in self.decoder.named_parameters():
            if p.dim() > 1:
                nn.init.xavier_uniform_(p)

    # -- helpers ----------------------------------------------------------------------------
    @staticmethod
    def normalize_images(images_uint8: Tensor) -> Tensor:
        """B×H×W×3 uint8 → B×3×H×W float, ImageNet-normalised."""
        x = images_uint8.permute(0, 3, 1, 2).float() / 255.0
        mean = torch.tensor(IMAGE_MEAN, device=x.device)[None, :, None, None]
        std = torch.tensor(IMAGE_STD, device=x.device)[None, :, None, None]
        return (x - mean) / std

    def _anchors(self, h: int, w: int, device: torch.device) -> Tensor:
        ys = (torch.arange(h, device=device, dtype=torch.float32) + 0.5) / h
        xs = (torch.arange(w, device=device, dtype=torch.float32) + 0.5) / w
        cy, cx = torch.meshgrid(ys, xs, indexing="ij")
        wh = torch.full_like(cx, ANCHOR_SIZE)
        return torch.stack([cx, cy, wh, wh], dim=-1).reshape(h * w, 4)

    # -- forward ----------------------------------------------------------------------------
    def forward(self, images: Tensor, text_features: Tensor, text_mask: Tensor) -> dict[str, Any]:
        """``images``: B×3×H×W normalised; ``text_features``: B×L×text_dim; ``text_mask``: B×L
        (True = real token). L is truncated to ``num_token_slots``. Returns a dict with
        ``pred_logits`` B×Q×(S+1), ``pred_boxes`` B×Q×4 (normalised cx, cy, w, h),
        ``proj_queries`` B×Q×c, ``proj_tokens`` B×L×c, ``aux_outputs`` (earlier decoder layers),
        ``text_mask``, and with the optional heads ``role_logits`` B×L×3 and ``enc_outputs``."""
        cfg = self.cfg
        S = cfg.num_token_slots
        text_features, text_mask = text_features[:, :S], text_mask[:, :S]
        B = images.shape[0]
        feat = self.input_proj(self.backbone(images))
        _, d, h, w = feat.shape
        img = feat.flatten(2).transpose(1, 2)
        pos_img = self.position(h, w, images.device)[None].expand(B, -1, -1)
        txt = self.resizer(text_features)
        src = torch.cat([img, txt], dim=1)
        pos = torch.cat([pos_img, torch.zeros_like(txt)], dim=1)
        pad = torch.cat([torch.zeros(B, h * w, dtype=torch.bool, device=images.device), ~text_mask], dim=1)
        memory = self.encoder(src, pad, pos)
        img_mem, text_mem = memory[:, :h * w], memory[:, h * w:]

        out: dict[str, Any] = {"text_mask": text_mask, "feature_hw": (h, w)}
        Q = cfg.num_queries
        if cfg.query_selection:
            o = self.enc_output(img_mem)
            scores = self.enc_score(o).squeeze(-1)
            anchors = inverse_sigmoid(self._anchors(h, w, images.device))[None]
            enc_unact = self.enc_bbox(o) + anchors
            out["enc_outputs"] = {"scores": scores, "boxes": enc_unact.sigmoid()}
            k = min(Q, h * w)
            top = scores.topk(k, dim=1).indices
            tgt = torch.gather(o, 1, top[..., None].expand(-1, -1, d))
            ref = torch.gather(enc_unact, 1, top[..., None].expand(-1, -1, 4)).detach()
            refs = [ref]

            def qpos(r: Tensor) -> Tensor:
                return self.query_pos_head(sine_box_embedding(r.sigmoid(), d // 4))

            def refine(i: int, hs_i: Tensor) -> Tensor:
                new = (self.bbox_embed(hs_i) + refs[-1]).detach()
                refs.append(new)
                return qpos(new)

            hs = self.decoder(tgt, memory, pad, pos, qpos(ref), refine=refine)
            boxes = torch.stack([(self.bbox_embed(hs[i]) + refs[i]).sigmoid() for i in range(hs.shape[0])])
            out["selected"] = top
        else:
            query_pos = self.query_embed.weight[None].expand(B, -1, -1)
            hs = self.decoder(torch.zeros_like(query_pos), memory, pad, pos, query_pos)
            boxes = self.bbox_embed(hs).sigmoid()
        logits = self.class_embed(hs)
        pq = F.normalize(self.contrastive_align_projection_image(hs), p=2, dim=-1)
        pt = F.normalize(self.contrastive_align_projection_text(text_mem), p=2, dim=-1)
        out.update(pred_logits=logits[-1], pred_boxes=boxes[-1], proj_queries=pq[-1], proj_tokens=pt)
        out["aux_outputs"] = [{"pred_logits": logits[i], "pred_boxes": boxes[i], "proj_queries": pq[i],
                               "proj_tokens": pt} for i in range(hs.shape[0] - 1)]
        if cfg.role_head:
            out["role_logits"] = self.role_embed(text_mem)
        return out


def count_parameters(model: nn.Module) -> int:
    """Number of parameters (trainable or not, buffers excluded)."""
    return sum(p.numel() for p in model.parameters())
