"""Results of one assembly episode."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from cell.core.errors import ValidationError

STAGES: tuple[str, ...] = ("grounding", "pose", "grasp", "motion", "driver")
"""The five pluggable stages, in pipeline order."""

STEPS: tuple[str, ...] = ("survey", "capture", "grounding", "pose", "grasp", "motion", "execute", "verify")
"""The orchestrator's steps; ``survey`` (a move to the next survey view), ``capture`` and ``execute``
are done by the driver stage."""


@dataclass(frozen=True)
class Verification:
    """The measured outcome of an episode.

    ``assembly_error_mm``: position error of the target block against its true assembly pose
    (mm); ``rotation_error_deg``: symmetry-aware rotation error (degrees); both None when the
    cell cannot measure them (a real robot without ground truth).
    """

    success: bool
    assembly_error_mm: float | None = None
    rotation_error_deg: float | None = None
    details: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class EpisodeStart:
    """What the lifecycle hooks ``cell_before_episode`` and ``cell_after_episode`` are told of an
    episode: its ``seed`` (None when not seeded), the ``instruction`` text, the stage → plugin
    mapping ``plugins`` and the ``out_dir`` its results are written to (None: not written)."""

    seed: int | None
    instruction: str
    plugins: dict[str, str]
    out_dir: str | None = None


@dataclass(frozen=True)
class StageRecord:
    """Timing of one orchestrator step: the ``plugin`` that ran it and wall ``seconds``."""

    step: str
    plugin: str | None
    seconds: float
    ok: bool


@dataclass(frozen=True)
class EpisodeResult:
    """One episode. A failed episode is data: ``failure_stage`` names the step that failed
    and ``error`` says why."""

    success: bool
    instruction: str
    plugins: dict[str, str]
    stages: tuple[StageRecord, ...]
    failure_stage: str | None = None
    error: str | None = None
    error_type: str | None = None
    assembly_error_mm: float | None = None
    rotation_error_deg: float | None = None
    seed: int | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.success and self.failure_stage is not None:
            raise ValidationError("a successful episode has no failure_stage", field="failure_stage")
        if self.failure_stage is not None and self.failure_stage not in STEPS + STAGES:
            raise ValidationError(f"unknown failure_stage {self.failure_stage!r}", field="failure_stage")

    def to_json(self) -> dict[str, Any]:
        """The JSON object ``cell run --json`` prints."""
        # one entry per step: total seconds, the last run's outcome and, where a step ran more
        # than once (capture and grounding at several survey views), how often
        stages: dict[str, dict[str, Any]] = {}
        for rec in self.stages:
            prev = stages.get(rec.step)
            if prev is None:
                stages[rec.step] = {"plugin": rec.plugin, "seconds": round(rec.seconds, 6), "ok": rec.ok}
            else:
                prev.update(seconds=round(prev["seconds"] + rec.seconds, 6), ok=rec.ok, runs=prev.get("runs", 1) + 1)
        out: dict[str, Any] = {
            "success": bool(self.success),
            "failure_stage": self.failure_stage,
            "error": self.error,
            "error_type": self.error_type,
            "assembly_error_mm": self.assembly_error_mm,
            "rotation_error_deg": self.rotation_error_deg,
            "instruction": self.instruction,
            "seed": self.seed,
            "plugins": dict(self.plugins),
            "stages": stages,
        }
        out.update(self.extra)
        return out
