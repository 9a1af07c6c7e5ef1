"""Fault injection of the Sunrise emulator and its ``--faults`` spec.

Spec: comma-separated ``key=value`` pairs, e.g. ``drop=0.3`` or
``delay=0.002,jitter=0.001,dup=0.05,reorder=0.05,truncate=0.01,bad_id=0.01,idle_at=5,safety_stop_at=3``.
Probabilities are per monitoring message (or per reply for ``drop_reply``); times are seconds
since the emulator started (``*_at``) or since the overlay became active (``*_after_active``).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from cell.core.errors import UsageError


@dataclass(frozen=True)
class FaultConfig:
    """``drop``: probability a monitoring message is lost on the way to the client;
    ``drop_reply``: probability a reply is lost on the way back; ``delay`` / ``jitter``: added
    one-way latency of monitoring messages (s; uniform ±jitter, clipped at 0; the messages are
    queued and sent when due, in order, so the send rate stays 1/period); ``dup``:
    probability a monitoring message is sent twice; ``reorder``: probability a message is held
    back and sent after the next one; ``truncate``: probability a message is cut short;
    ``bad_id``: probability a message carries a wrong ``messageIdentifier``; ``idle_at``: close
    the session (sudden IDLE) at this time (s); ``safety_stop_at``: raise a safety stop (level
    1) at this time (s); ``idle_after_active`` / ``safety_stop_after_active``: the same,
    measured from the first COMMANDING_ACTIVE (s)."""

    drop: float = 0.0
    drop_reply: float = 0.0
    delay: float = 0.0
    jitter: float = 0.0
    dup: float = 0.0
    reorder: float = 0.0
    truncate: float = 0.0
    bad_id: float = 0.0
    idle_at: float | None = None
    safety_stop_at: float | None = None
    idle_after_active: float | None = None
    safety_stop_after_active: float | None = None

    def __post_init__(self) -> None:
        for f in ("drop", "drop_reply", "dup", "reorder", "truncate", "bad_id"):
            v = getattr(self, f)
            if not 0.0 <= v <= 1.0:
                raise UsageError(f"fault {f} must be a probability in [0, 1], got {v}")
        if self.delay < 0 or self.jitter < 0:
            raise UsageError("fault delay and jitter must be ≥ 0 s")

    @property
    def any(self) -> bool:
        """True when some fault is configured."""
        return self != FaultConfig()


def parse_faults(spec: str | None) -> FaultConfig:
    """Parse a ``--faults`` spec (see the module docstring); empty or None → no faults."""
    if not spec:
        return FaultConfig()
    known = {f.name for f in fields(FaultConfig)}
    kw: dict[str, float] = {}
    for part in spec.split(","):
        part = part.strip()
        if not part:
            continue
        key, sep, val = part.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or key not in known:
            raise UsageError(f"bad fault {part!r}; use key=value with keys {', '.join(sorted(known))}")
        try:
            kw[key] = float(val)
        except ValueError:
            raise UsageError(f"fault {key} needs a number, got {val!r}") from None
    return FaultConfig(**kw)  # type: ignore[arg-type]
