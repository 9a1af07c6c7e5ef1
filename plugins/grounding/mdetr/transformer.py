"""MDETR's transformer: a post-norm encoder over the concatenated image + text tokens and a
decoder whose queries self-attend, then cross-attend to the whole joint memory.

Parameter names follow ashkamath/mdetr ``models/transformer.py`` (``self_attn``,
``cross_attn_image``, ``linear1/2``, ``norm1/2`` in the encoder, ``norm1/3/4`` in the
decoder, a final ``decoder.norm``) so that :mod:`.checkpoint` maps published weights by
renaming prefixes only. Sequences are batch-first here (B, N, d); ``nn.MultiheadAttention``'s
parameters are the same either way.
"""

from __future__ import annotations

from typing import Callable

import torch
from torch import Tensor, nn
from torch.nn import functional as F


class TransformerEncoderLayer(nn.Module):
    """Post-norm self-attention + FFN; the positional encoding is added to queries and keys."""

    def __init__(self, d_model: int, nhead: int, dim_feedforward: int, dropout: float) -> None:
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d_model, nhead, dropout=dropout, batch_first=True)
        self.linear1 = nn.Linear(d_model, dim_feedforward)
        self.linear2 = nn.Linear(dim_feedforward, d_model)
        self.norm1 = nn.LayerNorm(d_model)
        self.norm2 = nn.LayerNorm(d_model)
        self.dropout = nn.Dropout(dropout)

    def forward(self, src: Tensor, pad_mask: Tensor | None, pos: Tensor) -> Tensor:
        """``src``/``pos`` B×N×d; ``pad_mask`` B×N, True = padding."""
        q = k = src + pos
        src = self.norm1(src + self.dropout(self.self_attn(q, k, src, key_padding_mask=pad_mask,
                                                           need_weights=False)[0]))
        src = self.norm2(src + self.dropout(self.linear2(self.dropout(F.relu(self.linear1(src))))))
        return src


class TransformerDecoderLayer(nn.Module):
    """Query self-attention → cross-attention to the joint memory → FFN (post-norm)."""

    def __init__(self, d_model: int, nhead: int, dim_feedforward: int, dropout: float) -> None:
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d_model, nhead, dropout=dropout, batch_first=True)
        self.cross_attn_image = nn.MultiheadAttention(d_model, nhead, dropout=dropout, batch_first=True)
        self.linear1 = nn.Linear(d_model, dim_feedforward)
        self.linear2 = nn.Linear(dim_feedforward, d_model)
        self.norm1 = nn.LayerNorm(d_model)
        self.norm3 = nn.LayerNorm(d_model)
        self.norm4 = nn.LayerNorm(d_model)
        self.dropout = nn.Dropout(dropout)

    def forward(self, tgt: Tensor, memory: Tensor, pad_mask: Tensor | None, pos: Tensor, query_pos: Tensor) -> Tensor:
        """``tgt``/``query_pos`` B×Q×d; ``memory``/``pos`` B×N×d."""
        q = k = tgt + query_pos
        tgt = self.norm1(tgt + self.dropout(self.self_attn(q, k, tgt, need_weights=False)[0]))
        t2 = self.cross_attn_image(tgt + query_pos, memory + pos, memory, key_padding_mask=pad_mask,
                                   need_weights=False)[0]
        tgt = self.norm3(tgt + self.dropout(t2))
        tgt = self.norm4(tgt + self.dropout(self.linear2(self.dropout(F.relu(self.linear1(tgt))))))
        return tgt


class TransformerEncoder(nn.Module):
    """A stack of encoder layers (no final norm, as in DETR's post-norm setting)."""

    def __init__(self, num_layers: int, d_model: int, nhead: int, dim_feedforward: int, dropout: float) -> None:
        super().__init__()
        self.layers = nn.ModuleList(TransformerEncoderLayer(d_model, nhead, dim_feedforward, dropout)
                                    for _ in range(num_layers))

    def forward(self, src: Tensor, pad_mask: Tensor | None, pos: Tensor) -> Tensor:
        """Encode the joint sequence."""
        for layer in self.layers:
            src = layer(src, pad_mask, pos)
        return src


class TransformerDecoder(nn.Module):
    """A stack of decoder layers returning every layer's normed output (for the aux losses).

    ``refine``: optional callback ``(layer_index, normed_output) -> new query_pos`` used by
    iterative box refinement (query selection); None keeps ``query_pos`` fixed as in MDETR.
    """

    def __init__(self, num_layers: int, d_model: int, nhead: int, dim_feedforward: int, dropout: float) -> None:
        super().__init__()
        self.layers = nn.ModuleList(TransformerDecoderLayer(d_model, nhead, dim_feedforward, dropout)
                                    for _ in range(num_layers))
        self.norm = nn.LayerNorm(d_model)

    def forward(self, tgt: Tensor, memory: Tensor, pad_mask: Tensor | None, pos: Tensor, query_pos: Tensor,
                refine: Callable[[int, Tensor], Tensor] | None = None) -> Tensor:
        """Return L×B×Q×d intermediate outputs."""
        out = []
        for i, layer in enumerate(self.layers):
            tgt = layer(tgt, memory, pad_mask, pos, query_pos)
            normed = self.norm(tgt)
            out.append(normed)
            if refine is not None and i + 1 < len(self.layers):
                query_pos = refine(i, normed)
        return torch.stack(out)
