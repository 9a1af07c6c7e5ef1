"""Action head: which of the seven assembly actions an instruction asks for, from the frozen
language model's token features (not in the paper; the paper's language branch regresses the
assembly pose directly).

Masked mean and max pooling of the token features, then two linear layers with GELU give one
logit per action of :data:`cell.core.data.actions.ACTIONS`. It is trained in stage 3 on the
training instructions. With it, the assembly pose snaps to the chosen action's catalogue entry
when the grounding stage parsed no action (:mod:`cell.core.assembly.snap`). Because the head
reads the pretrained language model's features and no word list, it also covers phrasings the
rule-based matcher does not know.
"""

from __future__ import annotations

import torch
from torch import nn


class ActionHead(nn.Module):
    """(text B×L×D, mask B×L bool) → action logits B×A."""

    def __init__(self, text_dim: int, n_actions: int, dim: int = 128) -> None:
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(2 * text_dim, dim), nn.GELU(), nn.Linear(dim, n_actions))

    def forward(self, text: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:  # noqa: D102
        m = mask.to(text.dtype)[..., None]
        mean = (text * m).sum(1) / m.sum(1).clamp_min(1.0)
        mx = text.masked_fill(~mask[..., None], float("-inf")).amax(1)
        mx = torch.where(torch.isfinite(mx), mx, torch.zeros_like(mx))
        return self.mlp(torch.cat([mean, mx], 1))
