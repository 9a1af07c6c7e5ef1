"""The shared language model loads offline from its PyPI package and maps spans to tokens."""

import numpy as np
import pytest

from cell.core.errors import ConfigError, InstructionError
from cell.core.text import TextEncoder, TextEncoderConfig
from cell.core.text.encoder import span_token_mask


@pytest.fixture(scope="module")
def enc():
    return TextEncoder().load()


def test_encodes_with_offsets(enc):
    text = "insert the yellow peg into the blue block with the hole"
    f = enc.encode([text, "stack the cube on the bar"])
    assert f.features.shape[0] == 2 and f.features.shape[2] == enc.dim == 384
    assert f.mask[1].sum() < f.mask[0].sum()
    m = span_token_mask(f.offsets[0], (7, 21))  # "the yellow peg"
    toks = [text[s:e] for (s, e), k in zip(f.offsets[0], m) if k]
    assert toks == ["the", "yellow", "peg"]
    assert np.isfinite(f.features.numpy()).all()


def test_same_text_same_features(enc):
    a = enc.encode(["put the red cube behind the bar"]).features
    b = enc.encode(["put the red cube behind the bar"]).features
    assert (a == b).all()


def test_bad_inputs(enc):
    with pytest.raises(InstructionError):
        enc.encode(["   "])
    with pytest.raises(ConfigError, match="config.json"):
        TextEncoder(TextEncoderConfig(model="/nonexistent/roberta")).load()


def test_encoders_of_one_process_share_the_model_and_the_cache() -> None:
    from cell.core.text.encoder import TextEncoder, TextEncoderConfig
    a = TextEncoder(TextEncoderConfig(model="minilm")).load()
    b = TextEncoder(TextEncoderConfig(model="minilm")).load()
    c = TextEncoder(TextEncoderConfig(model="minilm", max_tokens=16)).load()
    assert a._model is b._model is c._model
    text = "put the shared red cube on the blue bar"
    fa = a.encode([text])
    assert text in b._cache and text not in c._cache  # another truncation length, another cache
    fb = b.encode([text])
    assert np.array_equal(fa.features.numpy(), fb.features.numpy())
