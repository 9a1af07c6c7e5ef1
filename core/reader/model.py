"""The reader network: frozen language-model tokens in, roles, action and attributes out.

    tokens (B×L×D, frozen encoder) → input projection → transformer encoder (2 layers)
      ├─ tagger: per token, one of O / T / TA / B / BA
      ├─ action head: attention pooling over the sentence → 7 actions + none
      └─ attribute heads over the tokens of one reference part (mean pooled):
           colour (7 + none) and type (7 + none) of the head noun phrase or of the anchor,
           relation (4 + none) and place in the picture (9 + none) of the whole reference
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from torch import Tensor, nn

from cell.core.language.operator import TAGS
from cell.core.reader.labels import ACTION_CLASSES, COLOR_CLASSES, PLACE_CLASSES, RELATION_CLASSES, TYPE_CLASSES


@dataclass(frozen=True)
class ReaderNetConfig:
    """``text_dim``: the encoder's feature width; ``dim``, ``layers``, ``heads``: the reader's
    transformer; ``dropout`` during training."""

    text_dim: int = 384
    dim: int = 192
    layers: int = 2
    heads: int = 4
    dropout: float = 0.1

    def to_dict(self) -> dict:
        return asdict(self)


class AttentionPool(nn.Module):
    """One learned query attending over the tokens: B×L×d → B×d."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.score = nn.Linear(dim, 1)

    def forward(self, h: Tensor, mask: Tensor) -> Tensor:
        s = self.score(h).squeeze(-1).masked_fill(~mask, -1e4)
        return (s.softmax(-1).unsqueeze(-1) * h).sum(1)


def mean_pool(h: Tensor, mask: Tensor) -> Tensor:
    """Mean of ``h`` (B×L×d) over the tokens of ``mask`` (B×L bool); zeros for an empty mask."""
    m = mask.float().unsqueeze(-1)
    return (h * m).sum(1) / m.sum(1).clamp(min=1.0)


class ReaderNet(nn.Module):
    """See the module docstring."""

    def __init__(self, cfg: ReaderNetConfig = ReaderNetConfig()) -> None:
        super().__init__()
        self.cfg = cfg
        self.input_proj = nn.Sequential(nn.LayerNorm(cfg.text_dim), nn.Linear(cfg.text_dim, cfg.dim))
        layer = nn.TransformerEncoderLayer(cfg.dim, cfg.heads, 2 * cfg.dim, cfg.dropout, batch_first=True)
        self.encoder = nn.TransformerEncoder(layer, cfg.layers, enable_nested_tensor=False)
        self.tagger = nn.Linear(cfg.dim, len(TAGS))
        self.action_pool = AttentionPool(cfg.dim)
        self.action_head = nn.Sequential(nn.Linear(cfg.dim, cfg.dim), nn.GELU(), nn.Linear(cfg.dim, len(ACTION_CLASSES)))
        self.color_head = nn.Sequential(nn.Linear(cfg.dim, cfg.dim), nn.GELU(), nn.Linear(cfg.dim, len(COLOR_CLASSES)))
        self.type_head = nn.Sequential(nn.Linear(cfg.dim, cfg.dim), nn.GELU(), nn.Linear(cfg.dim, len(TYPE_CLASSES)))
        self.relation_head = nn.Sequential(nn.Linear(cfg.dim, cfg.dim), nn.GELU(),
                                           nn.Linear(cfg.dim, len(RELATION_CLASSES)))
        self.place_head = nn.Sequential(nn.Linear(cfg.dim, cfg.dim), nn.GELU(), nn.Linear(cfg.dim, len(PLACE_CLASSES)))

    def encode(self, features: Tensor, mask: Tensor) -> Tensor:
        """B×L×dim contextual token states of B×L×text_dim ``features`` (``mask`` True = token)."""
        return self.encoder(self.input_proj(features), src_key_padding_mask=~mask)

    def forward(self, features: Tensor, mask: Tensor) -> dict[str, Tensor]:
        """``tags`` B×L×5 and ``action`` B×8 logits, and the token states ``h``."""
        h = self.encode(features, mask)
        return {"h": h, "tags": self.tagger(h), "action": self.action_head(self.action_pool(h, mask))}

    def attributes(self, h: Tensor, part: Tensor, whole: Tensor) -> dict[str, Tensor]:
        """Colour and type logits of the reference part ``part`` (B×L bool: its head phrase, or
        its anchor), relation and place logits of the whole reference ``whole``."""
        p, q = mean_pool(h, part), mean_pool(h, whole)
        return {"color": self.color_head(p), "type": self.type_head(p),
                "relation": self.relation_head(q), "place": self.place_head(q)}
