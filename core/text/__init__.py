"""The pretrained language model both learned stages share (token features + character offsets)."""

from cell.core.text.encoder import TextEncoder, TextEncoderConfig, TokenFeatures

__all__ = ["TextEncoder", "TextEncoderConfig", "TokenFeatures"]
