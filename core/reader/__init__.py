"""The learned instruction reader: what an operator's sentence asks for.

Modules, one concept each:

* :mod:`.labels` — class lists and the per-token training labels of an example;
* :mod:`.model` — :class:`ReaderNet`, a small transformer over the frozen text encoder's tokens
  with a role tagger, an action head and attribute heads;
* :mod:`.decode` — token probabilities back to character spans;
* :mod:`.reader` — :class:`InstructionReader`: text → :class:`ReadInstruction`;
* :mod:`.canonical` — a reading written in the words the grounding network was trained on;
* :mod:`.train` — ``cell train reader``.
"""

from cell.core.reader.reader import DEFAULT_READER_WEIGHTS, InstructionReader, NotAnInstruction, ReadInstruction

__all__ = ["DEFAULT_READER_WEIGHTS", "InstructionReader", "NotAnInstruction", "ReadInstruction"]
