"""The learned instruction reader: shipped weights, refusals, canonical text, training, the CLI."""

from __future__ import annotations

import subprocess
import sys

import pytest

from cell.core.errors import InstructionError, WeightsError
from cell.core.reader import DEFAULT_READER_WEIGHTS, InstructionReader, NotAnInstruction
from cell.core.reader.canonical import canonical_instruction


@pytest.fixture(scope="module")
def reader() -> InstructionReader:
    return InstructionReader().load()


def _ref(r, role):  # type: ignore[no-untyped-def]
    ref = getattr(r, role)
    return (ref.phrase(r.text).lower(), ref.color, ref.type)


def test_reads_the_template_language(reader):
    r = reader.read("Insert the yellow peg into the blue block with the hole.")
    assert r.action == "insert"
    assert _ref(r, "target") == ("the yellow peg", "yellow", "peg")
    assert _ref(r, "base") == ("the blue block with the hole", "blue", "hole_block")


@pytest.mark.parametrize("text,action,target,base", [
    ("could you shove the lemon pin in the navy socket", "insert", ("yellow", "peg"), ("blue", "hole_block")),
    ("grab the crimson brick and set it on top of the white cube please", "stack", ("red", "bar"), ("white", "cube")),
    ("the green cube goes behind the orange cylinder", "back", ("green", "cube"), ("orange", "cylinder")),
    # "the red block" names no type; the opening named before it says it has a slot: either reading
    # grounds the red block (the generator labels the shape noun "block" so, and the generic one not)
    ("pick up the purple tab, then slide it into the slot of the red block", "combine", ("purple", "tongue"),
     {("red", "slot_block"), ("red", None)}),
    ("put the white block to the left of the green bar", "left", ("white", None), ("green", "bar")),
])
def test_reads_operator_sentences_outside_the_templates(reader, text, action, target, base):
    r = reader.read(text)
    assert r.is_request, r
    assert r.action == action
    assert (r.target.color, r.target.type) == target
    assert (r.base.color, r.base.type) in (base if isinstance(base, set) else {base})


@pytest.mark.parametrize("text", ["what colour is the red cube?", "asdf jkl qwerty", "throw the red cube",
                                  "hello there", "is the peg left of the bar?", "paint the blue bar yellow"])
def test_refuses_what_is_no_assembly_request(reader, text):
    r = reader.read(text)
    assert not r.is_request
    with pytest.raises(NotAnInstruction):
        r.require()
    assert issubclass(NotAnInstruction, InstructionError)


def test_empty_and_overlong_text_are_refused(reader):
    with pytest.raises(InstructionError):
        reader.read("   ")
    with pytest.raises(InstructionError, match="tokens long"):
        reader.read("put the red cube on the blue bar " * 30)


def test_relation_is_read_with_its_anchor(reader):
    r = reader.read("pick up the red cube left of the green bar, then stack it on the blue cylinder")
    assert r.action == "stack"
    t = r.target
    assert (t.color, t.type, t.relation, t.anchor_color, t.anchor_type) == ("red", "cube", "left", "green", "bar")
    assert r.text[t.anchor_span[0]:t.anchor_span[1]] == "the green bar"
    assert (r.base.color, r.base.type) == ("blue", "cylinder")


def test_canonical_instruction_is_the_training_vocabulary(reader):
    r = reader.read("could you shove the lemon pin in the navy socket")
    text, ts, bs = canonical_instruction(r)
    assert text == "insert the yellow peg into the blue block with the hole"
    assert text[ts[0]:ts[1]] == "the yellow peg" and text[bs[0]:bs[1]] == "the blue block with the hole"
    with pytest.raises(NotAnInstruction):
        canonical_instruction(reader.read("where is the peg?"))


def test_corrupt_or_missing_weights_are_refused(tmp_path):
    data = bytearray(DEFAULT_READER_WEIGHTS.read_bytes())
    data[-100] ^= 0xFF
    bad = tmp_path / "reader.safetensors"
    bad.write_bytes(bytes(data))
    with pytest.raises(WeightsError):
        InstructionReader(bad).load()
    with pytest.raises(WeightsError, match="not found"):
        InstructionReader(tmp_path / "none.safetensors").load()


def test_training_on_a_small_set_writes_loadable_weights(tmp_path):
    from cell.core.reader.train import train_reader

    out = tmp_path / "r.safetensors"
    m = train_reader(out, examples=400, val_examples=100, epochs=2, batch_size=64)
    assert 0.0 <= m["val_held_out_variety"]["all"] <= 1.0
    assert len(m["history"]) == 2 and m["history"][1]["loss"] < m["history"][0]["loss"]
    r = InstructionReader(out).read("put the red cube on the blue bar")
    assert r.text == "put the red cube on the blue bar"


def test_fine_tuning_starts_from_the_given_weights_and_records_them(tmp_path):
    """``init``: the shipped reader fine-tuned on a few sentences reads far better after one
    short epoch than a reader trained from scratch on the same sentences, and the file says
    what it started from."""
    import json

    from safetensors import safe_open

    from cell.core.reader.train import train_reader
    from cell.core.weights import DIGEST_KEY

    tuned, scratch = tmp_path / "tuned.safetensors", tmp_path / "scratch.safetensors"
    m_tuned = train_reader(tuned, examples=200, val_examples=100, epochs=1, batch_size=64, lr=1e-4,
                           init=DEFAULT_READER_WEIGHTS)
    m_scratch = train_reader(scratch, examples=200, val_examples=100, epochs=1, batch_size=64, lr=1e-4)
    assert m_tuned["val_train_variety"]["all"] > m_scratch["val_train_variety"]["all"] + 0.3
    with safe_open(str(DEFAULT_READER_WEIGHTS), "pt") as f:
        shipped = f.metadata()
    with safe_open(str(tuned), "pt") as f:
        meta = f.metadata()
    assert meta["init"] == shipped[DIGEST_KEY]
    assert json.loads(meta["init_record"])["examples"] == shipped["examples"]


def test_fine_tuning_refuses_weights_of_another_text_model(tmp_path):
    from cell.core.reader.train import train_reader

    with pytest.raises(WeightsError, match="text model"):
        train_reader(tmp_path / "x.safetensors", examples=50, val_examples=20, epochs=1,
                     init=DEFAULT_READER_WEIGHTS, text_model=str(tmp_path / "other_model"))


def test_cell_read_prints_the_reading_and_exits_1_for_no_request():
    ok = subprocess.run([sys.executable, "-m", "cell.core.cli.main", "read", "put the red peg into the blue socket"],
                        capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert '"action": "insert"' in ok.stdout
    no = subprocess.run([sys.executable, "-m", "cell.core.cli.main", "read", "how are you today?"],
                        capture_output=True, text=True, timeout=120)
    assert no.returncode == 1
    assert '"is_request": false' in no.stdout
