"""A stand-in for what depth tells about candidate blocks, for the decision-rule tests."""

from __future__ import annotations


class DepthStub:
    """A :class:`~cell.plugins.grounding.mdetr.attributes.BlockMeasure` from per-test callables;
    what a test leaves out is what depth could not decide (no type verdict, no centre, a block
    in every box, one block per region, no block pixels)."""

    def __init__(self, fits=None, locate=None, is_block=None, pixels=None, single_block=None) -> None:  # type: ignore[no-untyped-def]
        self._f, self._l, self._b, self._p, self._s = fits, locate, is_block, pixels, single_block

    def fits(self, c, t):  # type: ignore[no-untyped-def]
        return None if self._f is None else self._f(c, t)

    def locate(self, c):  # type: ignore[no-untyped-def]
        return None if self._l is None else self._l(c)

    def is_block(self, c) -> bool:  # type: ignore[no-untyped-def]
        return True if self._b is None else self._b(c)

    def pixels(self, c):  # type: ignore[no-untyped-def]
        return None if self._p is None else self._p(c)

    def single_block(self, c) -> bool:  # type: ignore[no-untyped-def]
        return True if self._s is None else self._s(c)
