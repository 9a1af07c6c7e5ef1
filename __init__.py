"""cell: language-instructed robotic assembly with swappable stage plugins.

The repository root is the ``cell`` package; ``cell.core`` holds the data types, stage
contracts, hook specifications and the orchestrator, ``cell.plugins`` the first-party plugins.

What a plugin author needs is importable from ``cell`` itself (loaded on first use, so
``import cell`` stays cheap)::

    from cell import hookimpl, Grounder, GroundingResult, GroundedPhrase, NothingGrounded

- the hook marker: :data:`hookimpl` (reference: :mod:`cell.core.hookspecs`);
- the stage contracts: :class:`Stage`, :class:`Grounder`, :class:`PoseEstimator`,
  :class:`GraspPlanner`, :class:`MotionPlanner`, :class:`Driver`, :class:`StageContext`;
- the data types of :mod:`cell.core.data` and the errors of :mod:`cell.core.errors`;
- the conformance suites: :mod:`cell.testing`.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

from cell._version import __version__

_STAGES = ("Stage", "Grounder", "PoseEstimator", "GraspPlanner", "MotionPlanner", "Driver", "StageContext",
           "EmptyConfig")
_DATA = ("ACTIONS", "ROLES", "STAGES", "Camera", "CameraIntrinsics", "EpisodeResult", "EpisodeStart", "Grasp", "GraspRequest",
         "GripperCommand", "GroundedPhrase", "GroundingResult", "JointLimits", "JointState", "JointTrajectory",
         "MotionPlan", "MotionRequest", "Observation", "PlanStep", "PoseResult", "StageRecord", "Verification")
_ERRORS = ("CellError", "ValidationError", "ConfigError", "WeightsError", "UsageError", "PluginError",
           "ContractViolation", "StageError", "GroundingError", "NothingGrounded", "AmbiguousReference",
           "InstructionError", "ImplausibleResult", "PoseEstimationFailed", "ImpossibleAssembly", "NoGraspFound",
           "IKInfeasible", "TrajectoryInfeasible", "DriverFault", "VerificationError", "SafetyViolation")

_WHERE: dict[str, str] = {"hookimpl": "cell.core.hookspecs", "testing": "cell.testing",
                          **{n: "cell.core.stages" for n in _STAGES}, **{n: "cell.core.data" for n in _DATA},
                          **{n: "cell.core.errors" for n in _ERRORS}}

__all__ = ["__version__", *_WHERE]


def __getattr__(name: str) -> Any:
    """The public names, imported from their modules on first use (PEP 562)."""
    where = _WHERE.get(name)
    if where is None:
        raise AttributeError(f"module 'cell' has no attribute {name!r}")
    module = import_module(where)
    value = module if name == "testing" else getattr(module, name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
