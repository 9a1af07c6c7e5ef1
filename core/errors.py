"""The typed exception hierarchy of cell.

Every error a stage, the orchestrator or the CLI raises on purpose derives from
:class:`CellError`, so callers can catch one base and still tell cases apart.
"""

from __future__ import annotations

from typing import Any, Sequence


class CellError(Exception):
    """Base class of every error cell raises on purpose."""


class ValidationError(CellError, ValueError):
    """A value handed to a cell data type is malformed (shape, finiteness, frame, order).

    ``field`` names the offending field, ``value`` is a short repr of what was given.
    """

    def __init__(self, message: str, *, field: str | None = None, value: Any = None) -> None:
        super().__init__(message)
        self.field = field
        self.value = value


class ConfigError(CellError):
    """A configuration file, section, key or ``--set`` override is invalid."""


class WeightsError(ConfigError):
    """A weights file is missing, unreadable, corrupt, or does not fit the model that loads it."""


class UsageError(CellError):
    """The command line asks for something that cannot be done (exit status 2)."""


class PluginError(CellError):
    """A plugin could not be imported, registered, resolved or misbehaved.

    ``plugin`` is the user-facing plugin name, ``stage`` the stage involved (if any).
    """

    def __init__(self, message: str, *, plugin: str | None = None, stage: str | None = None) -> None:
        super().__init__(message)
        self.plugin = plugin
        self.stage = stage


class PluginImportError(PluginError):
    """A plugin's entry point failed to import."""


class UnknownPluginError(PluginError):
    """A plugin name that no installed distribution provides."""

    def __init__(self, name: str, known: Sequence[str]) -> None:
        known_s = ", ".join(sorted(known)) or "(none installed)"
        super().__init__(f"unknown plugin {name!r}; installed plugins: {known_s}", plugin=name)
        self.known = tuple(sorted(known))


class StageResolutionError(PluginError):
    """No plugin, or more than one, could provide a stage.

    ``candidates`` maps each unresolved stage to the plugin names that could provide it.
    """

    def __init__(self, message: str, candidates: dict[str, list[str]]) -> None:
        super().__init__(message)
        self.candidates = candidates


class ContractViolation(PluginError):
    """A stage implementation returned something its contract forbids (wrong type,
    malformed value) or raised an exception outside the :class:`CellError` hierarchy."""


# --- stage failures ---------------------------------------------------------------------------


class StageError(CellError):
    """A stage could not do its work for this input. The episode records it and fails."""


class GroundingError(StageError):
    """Base of grounding failures."""


class NothingGrounded(GroundingError):
    """The instruction refers to something that is not found in the image. ``role``: the
    phrase that found nothing (``"target"`` / ``"base"``), where the grounder says."""

    def __init__(self, message: str, *, role: str | None = None) -> None:
        super().__init__(message)
        self.role = role


class AmbiguousReference(GroundingError):
    """A phrase matches several objects equally well.

    ``candidates`` lists the competing boxes (pixels, xyxy) with their scores.
    """

    def __init__(self, message: str, *, role: str, candidates: Sequence[tuple[tuple[float, float, float, float], float]] = ()) -> None:
        super().__init__(message)
        self.role = role
        self.candidates = tuple(candidates)


class InstructionError(GroundingError):
    """The instruction text is empty or cannot be parsed into target, base and action."""


class ImplausibleResult(StageError):
    """A stage returned a result no real scene can produce (a box too small or too large for any
    block, a pose outside the camera's working range; :mod:`cell.core.plausibility`)."""


class PoseEstimationFailed(StageError):
    """The pose stage could not estimate a pose."""


class ImpossibleAssembly(PoseEstimationFailed):
    """The instruction asks for an assembly the two blocks, as estimated, do not allow (a cube
    into a cylinder, a peg into a slot): refused before anything moves."""


class NoGraspFound(StageError):
    """No grasp candidate survived the filters (stroke, clearance, reachability)."""


class IKInfeasible(StageError):
    """Inverse kinematics found no solution within tolerance and joint limits.

    ``T_world_tcp`` is the pose that could not be reached (4×4, metres).
    """

    def __init__(self, message: str, *, T_world_tcp: Any = None) -> None:
        super().__init__(message)
        self.T_world_tcp = T_world_tcp


class TrajectoryInfeasible(StageError):
    """No time parameterisation satisfies the limits, or a path is in collision."""


class DriverFault(StageError):
    """The driver refused a command or the hardware reported a fault."""


class SafetyViolation(DriverFault):
    """The safety guard refused a command: ``joint`` (name), ``quantity`` (position,
    velocity, acceleration, nan), ``value`` and ``limit`` (SI units)."""

    def __init__(self, message: str, *, joint: str | None = None, quantity: str | None = None,
                 value: float | None = None, limit: float | None = None) -> None:
        super().__init__(message)
        self.joint = joint
        self.quantity = quantity
        self.value = value
        self.limit = limit


class ContactJam(DriverFault):
    """A guarded step stopped on contact before it arrived, and so did every alternative the
    plan offered; the arm has backed out to the step's start and holds there. ``step``: the
    guarded step's label; ``tries``: how many insertions were tried; ``max_force``: the largest
    force change felt (N)."""

    def __init__(self, message: str, *, step: str | None = None, tries: int = 0, max_force: float | None = None) -> None:
        super().__init__(message)
        self.step = step
        self.tries = tries
        self.max_force = max_force


class NotConnected(DriverFault):
    """A command was given to a driver that is not connected (``setup`` not called or lost)."""


class VerificationError(StageError):
    """The result of an episode could not be measured."""
