"""Stage contracts: the typed abstract classes every grounding, pose, grasp, motion and
driver implementation subclasses.

Each implementation has a ``config_cls`` (a dataclass; its fields are the plugin's config keys),
a lifecycle — :meth:`Stage.setup` loads models or connects, :meth:`Stage.close` releases; both
idempotent, and a stage is a context manager — and one work method. Constructors must stay
cheap: heavy work (loading weights, connecting, starting a simulator) belongs in ``setup``.
Work methods raise subclasses of :class:`cell.core.errors.StageError` on failure.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Generic, TypeVar

import numpy as np

from cell.core.data import (
    Grasp,
    GraspRequest,
    GripperCommand,
    GroundingResult,
    JointLimits,
    JointState,
    JointTrajectory,
    MotionPlan,
    MotionRequest,
    Observation,
    PoseResult,
)
from cell.core.errors import DriverFault, NotConnected

if TYPE_CHECKING:
    from cell.core.oracle import SimOracle


@dataclass(frozen=True)
class EmptyConfig:
    """Config class of an implementation without options."""


@dataclass
class StageContext:
    """What the orchestrator hands to :meth:`Stage.setup`.

    ``oracle``: the simulator oracle when the driver is simulated, else None — only
    privileged (oracle) plugins and evaluators may use it. ``seed``: the episode seed (or
    None). ``plugin``: the user-facing name of the plugin that provided this stage.
    ``extras``: free-form values other plugins share (e.g. a robot model).
    """

    plugin: str = ""
    seed: int | None = None
    oracle: "SimOracle | None" = None
    extras: dict[str, Any] = field(default_factory=dict)

    @property
    def rng(self) -> np.random.Generator:
        """A generator seeded from :attr:`seed` (fresh each access)."""
        return np.random.default_rng(self.seed)


ConfigT = TypeVar("ConfigT")
"""The config dataclass of a stage implementation (``class MyGrounder(Grounder[MyConfig])``)."""


class Stage(ABC, Generic[ConfigT]):
    """Base of all stage implementations, generic in its config dataclass ``ConfigT`` (the type
    of :attr:`config`; :attr:`config_cls` is that class)."""

    config: ConfigT

    stage: ClassVar[str] = ""
    config_cls: ClassVar[type] = EmptyConfig
    conformance: ClassVar[dict[str, Any]] = {}
    """What this implementation promises to its conformance suite: suite attributes (e.g.
    ``{"min_iou": 0.7, "max_refusals": 0}``) that raise the suite's bars; a lower bar than the
    suite's own is ignored. ``cell plugins check NAME --conformance`` and the pytest suites read
    it."""
    privileged: ClassVar[bool] = False
    """True for a stage that answers from the simulator's truth (``context.oracle``) rather
    than from its inputs; it runs only in simulation, and the conformance checks that vary an
    input the truth already answers (the words, the boxes) do not apply to it."""

    def __init__(self, config: ConfigT | None = None) -> None:
        if config is None:
            config = self.config_cls()
        if dataclasses.is_dataclass(self.config_cls) and not isinstance(config, self.config_cls):
            raise TypeError(f"{type(self).__name__} expects a {self.config_cls.__name__}, got {type(config).__name__}")
        self.config = config
        self.context: StageContext | None = None
        self._ready = False

    @property
    def ready(self) -> bool:
        """True between :meth:`setup` and :meth:`close`."""
        return self._ready

    def setup(self, context: StageContext | None = None) -> None:
        """Acquire resources. Idempotent: a second call does nothing."""
        if self._ready:
            return
        self.context = context or StageContext()
        self._setup(self.context)
        self._ready = True

    def close(self) -> None:
        """Release resources. Idempotent, and safe to call without ``setup``."""
        if not self._ready:
            return
        try:
            self._close()
        finally:
            self._ready = False

    def _setup(self, context: StageContext) -> None:
        """Override to load models, connect, start simulators."""

    def _close(self) -> None:
        """Override to release what :meth:`_setup` acquired."""

    def __enter__(self) -> "Stage":
        self.setup(self.context)
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Grounder(Stage[ConfigT]):
    """Grounding: find the target and the base block an instruction refers to."""

    stage = "grounding"

    @abstractmethod
    def ground(self, observation: Observation, instruction: str) -> GroundingResult:
        """Return the target and base boxes (pixels, xyxy, inside the image) with scores and
        the phrases they came from, and each reference's block type where the grounder read one
        (:attr:`~cell.core.data.grounding.GroundedPhrase.block_type`). Raise :class:`NothingGrounded` when a referenced block is
        not in view, :class:`AmbiguousReference` when a phrase fits several blocks equally,
        :class:`InstructionError` for an empty or unparseable instruction."""

    def ground_network(self, observation: Observation, instruction: str) -> GroundingResult:
        """The learned model alone, for evaluation in the paper's setting (``cell eval grounding
        --network-only``): RGB only (``observation.depth`` is not read), the instruction as
        given, the network's best box per role, no rule-based checks and no refusal. Raises
        :class:`UsageError` for a grounder without a network of its own (the default)."""
        from cell.core.errors import UsageError

        raise UsageError(f"the grounding plugin {type(self).__name__} has no network-only mode")


class PoseEstimator(Stage[ConfigT]):
    """Pose: 6D poses of target and base and the assembly pose, in the camera frame."""

    stage = "pose"

    @abstractmethod
    def estimate(self, observation: Observation, grounding: GroundingResult, instruction: str) -> PoseResult:
        """Return ``T_cam_target``, ``T_cam_base`` and ``T_cam_assembly`` (OpenCV camera frame,
        metres). Raise :class:`PoseEstimationFailed` when no pose can be given."""

    def estimate_network(self, observation: Observation, grounding: GroundingResult, instruction: str) -> PoseResult:
        """The learned model alone, for evaluation in the paper's setting (``cell eval pose
        --network-only``): RGB only (``observation.depth`` is not read), the network's own
        poses, no depth refinement, no catalogue. Raises :class:`UsageError` for an estimator
        without a network of its own (the default)."""
        from cell.core.errors import UsageError

        raise UsageError(f"the pose plugin {type(self).__name__} has no network-only mode")


class GraspPlanner(Stage[ConfigT]):
    """Grasp: choose how to hold the target block."""

    stage = "grasp"

    @abstractmethod
    def plan_grasp(self, request: GraspRequest) -> Grasp:
        """Return the best grasp of the target (world frame). Raise :class:`NoGraspFound`."""


class MotionPlanner(Stage[ConfigT]):
    """Motion: a time-parameterised plan from the current joints through grasp to assembly."""

    stage = "motion"

    @abstractmethod
    def plan_motion(self, request: MotionRequest) -> MotionPlan:
        """Return the plan (trajectories within the robot's limits, gripper commands). Raise
        :class:`IKInfeasible` or :class:`TrajectoryInfeasible`. Nothing moves while planning."""


class Driver(Stage[ConfigT]):
    """Driver: the cell's hardware (arm, gripper, camera), real or simulated.

    Nothing simulator-only is exposed here; ground truth goes through a separate
    :class:`cell.core.oracle.SimOracle` that the driver's plugin may provide.
    """

    stage = "driver"
    simulated: ClassVar[bool] = False

    @property
    @abstractmethod
    def joint_limits(self) -> JointLimits:
        """The arm's limits, the ones the driver's safety guard enforces."""

    @abstractmethod
    def capture(self) -> Observation:
        """One RGB(-D) capture from the eye-in-hand camera with ``T_world_cam``."""

    @abstractmethod
    def joint_state(self) -> JointState:
        """Measured joint positions (rad) and velocities (rad/s)."""

    @abstractmethod
    def execute(self, trajectory: JointTrajectory) -> None:
        """Stream a trajectory through the safety guard; blocks until done. A trajectory that
        violates a limit is refused before the arm moves (:class:`SafetyViolation`)."""

    @abstractmethod
    def gripper(self, command: GripperCommand) -> bool:
        """Move the fingers; return True when an object is held after the motion."""

    @abstractmethod
    def stop(self) -> None:
        """Stop all motion now, holding position."""

    def survey_views(self) -> list[np.ndarray]:
        """Joint positions (rad, one array per view) the arm surveys the workspace from, in
        the order an episode visits them: camera poses chosen without the task that together
        cover the table. An episode captures at the first; when the grounder finds no block
        for a phrase there, the arm moves (through :meth:`execute` and its guard) to the next.
        Empty (the default): no survey; the episode captures from wherever the arm is."""
        return []

    senses_contact: ClassVar[bool] = False
    """True when :meth:`execute_guarded` measures contact (a wrist force/torque sensor, or the
    arm's external-torque estimate); a driver without it runs guarded steps as plain ones."""

    def execute_guarded(self, trajectory: JointTrajectory, max_force: float) -> tuple[float | None, float]:
        """Stream ``trajectory`` like :meth:`execute`, stopping (the arm holding where it is)
        as soon as the contact force at the wrist has changed by more than ``max_force`` N
        from the start. Return ``(t_stop, force)``: the time into the trajectory of the stop
        (s; None when it ran to the end) and the largest force change felt (N). Only drivers
        with :attr:`senses_contact` implement it; the others raise :class:`DriverFault`."""
        raise DriverFault(f"driver {type(self).__name__} senses no contact: it cannot run a guarded move")

    def run_plan(self, plan: MotionPlan) -> None:
        """Execute each step of ``plan`` in order (trajectories and gripper commands); guarded
        steps as guarded moves when the driver senses contact, with the plan's alternatives
        after a jam (:mod:`cell.core.robot.plan_run`)."""
        from cell.core.robot.plan_run import run_plan

        run_plan(self, plan)

    def require_ready(self) -> None:
        """Raise :class:`NotConnected` unless :meth:`setup` has been called."""
        if not self.ready:
            raise NotConnected(f"driver {type(self).__name__} is not connected; call setup() first")


STAGE_CLASSES: dict[str, type[Stage]] = {
    "grounding": Grounder,
    "pose": PoseEstimator,
    "grasp": GraspPlanner,
    "motion": MotionPlanner,
    "driver": Driver,
}
"""Stage name → the contract class its implementations subclass."""
