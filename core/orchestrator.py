"""The episode orchestrator: capture → ground → estimate poses → plan grasp → plan motion →
execute → verify.

Every step runs between the ``cell_before_stage`` / ``cell_after_stage`` hooks (or
``cell_on_stage_error``), is timed and logged, and checks that the stage returned what its
contract promises. Any failure ends the episode as data — an :class:`EpisodeResult` naming
the failing step — never as an exception.
"""

from __future__ import annotations

import dataclasses

import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import structlog

from cell.core.data import (
    EpisodeResult,
    EpisodeStart,
    Grasp,
    GraspRequest,
    GroundingResult,
    MotionPlan,
    MotionRequest,
    Observation,
    PoseResult,
    StageRecord,
    Verification,
)
from cell.core.discovery import CellPlugins
from cell.core.extras import missing_dependency_hint
from cell.core.errors import AmbiguousReference, CellError, ContractViolation, PluginImportError, ImplausibleResult, InstructionError, NothingGrounded, UsageError, \
    ValidationError
from cell.core.oracle import SimOracle
from cell.core.plausibility import grounding_problem, pose_problem
from cell.core.robot.moves import joint_move
from cell.core.stages import Driver, GraspPlanner, Grounder, MotionPlanner, PoseEstimator, Stage, StageContext

log = structlog.get_logger("cell.orchestrator")

STEP_STAGE = {"survey": "driver", "capture": "driver", "grounding": "grounding", "pose": "pose", "grasp": "grasp",
              "motion": "motion", "execute": "driver", "verify": None}


class _StepFailed(Exception):
    def __init__(self, step: str, error: CellError) -> None:
        super().__init__(str(error))
        self.step = step
        self.error = error


@dataclass
class Pipeline:
    """The five instantiated stages and the plugin name behind each."""

    stages: dict[str, Stage]
    plugin_names: dict[str, str]
    hooks: CellPlugins | None = None
    oracle: SimOracle | None = None
    contexts: dict[str, StageContext] = field(default_factory=dict)

    @property
    def driver(self) -> Driver:
        """The driver stage."""
        return self.stages["driver"]  # type: ignore[return-value]


CUT_PX = 2.0
"""A candidate box this close to the image border (px) shows a block the border may cut."""


def _cut_by_border(error: AmbiguousReference, size: tuple[int, int] | None) -> bool:
    """Whether the image border (``size`` W×H px) cuts one of the refusal's candidate boxes."""
    if size is None:
        return False
    W, H = size
    return any(x1 <= CUT_PX or y1 <= CUT_PX or x2 >= W - CUT_PX or y2 >= H - CUT_PX
               for (x1, y1, x2, y2), _ in error.candidates)


class Orchestrator:
    """Runs episodes on a :class:`Pipeline`. Use as a context manager: stages are set up on
    enter (driver first, so that the oracle is known to the others) and closed on exit."""

    def __init__(self, pipeline: Pipeline) -> None:
        self.p = pipeline
        self._last_size: tuple[int, int] | None = None
        self._setup_error: tuple[str, CellError] | None = None

    # -- lifecycle ---------------------------------------------------------------------------
    def setup(self, seed: int | None = None) -> None:
        """Set up every stage; a failure is remembered and reported by the next episode."""
        order = ["driver", "grounding", "pose", "grasp", "motion"]
        for stage in order:
            obj = self.p.stages[stage]
            ctx = StageContext(plugin=self.p.plugin_names[stage], seed=seed, oracle=self.p.oracle)
            self.p.contexts[stage] = ctx
            try:
                obj.setup(ctx)
            except CellError as exc:
                self._setup_error = (stage, exc)
                return
            except ModuleNotFoundError as exc:  # an optional dependency is not installed
                self._setup_error = (stage, PluginImportError(
                    f"plugin {self.p.plugin_names[stage]!r} ({stage}) needs a module that is not installed: "
                    f"{exc}{missing_dependency_hint(exc)}", plugin=self.p.plugin_names[stage], stage=stage))
                return
            except Exception as exc:  # noqa: BLE001
                self._setup_error = (stage, ContractViolation(
                    f"plugin {self.p.plugin_names[stage]!r} ({stage}) setup raised {type(exc).__name__}: {exc}",
                    plugin=self.p.plugin_names[stage], stage=stage))
                return
            if stage == "driver" and self.p.hooks is not None and self.p.oracle is None:
                try:
                    self.p.oracle = self.p.hooks.hook.cell_make_oracle(driver=obj)
                except Exception as exc:  # noqa: BLE001
                    log.warning("cell_make_oracle raised", error=str(exc))

    def close(self) -> None:
        """Close every stage (reverse order), logging but never raising."""
        for stage in ["motion", "grasp", "pose", "grounding", "driver"]:
            try:
                self.p.stages[stage].close()
            except Exception as exc:  # noqa: BLE001
                log.warning("stage close raised", stage=stage, error=f"{type(exc).__name__}: {exc}")

    def __enter__(self) -> "Orchestrator":
        self.setup()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- steps -------------------------------------------------------------------------------
    def _emit(self, hook: str, **kw: Any) -> None:
        if self.p.hooks is not None:
            self.p.hooks.safe_call(hook, **kw)

    def _step(self, step: str, fn: Callable[[], Any], inputs: dict[str, Any], expect: type | None,
              records: list[StageRecord]) -> Any:
        stage = STEP_STAGE[step]
        plugin = self.p.plugin_names.get(stage) if stage else None
        ctx = self.p.contexts.get(stage) if stage else None
        self._emit("cell_before_stage", step=step, plugin=plugin, inputs=inputs, context=ctx)
        t0 = time.perf_counter()
        try:
            out = fn()
            if expect is not None and not isinstance(out, expect):
                raise ContractViolation(f"plugin {plugin!r} ({stage}) returned {type(out).__name__} from {step}, "
                                        f"expected {expect.__name__}", plugin=plugin, stage=stage)
        except Exception as exc:  # noqa: BLE001 - turned into data below
            dt = time.perf_counter() - t0
            if isinstance(exc, ValidationError) and plugin is not None:
                err: CellError = ContractViolation(
                    f"plugin {plugin!r} ({stage}) returned a malformed result: {exc}", plugin=plugin, stage=stage)
                err.__cause__ = exc
            elif isinstance(exc, CellError):
                err = exc
            else:
                err = ContractViolation(f"plugin {plugin!r} ({stage}) raised {type(exc).__name__} in {step}: {exc}",
                                        plugin=plugin, stage=stage)
                err.__cause__ = exc
            records.append(StageRecord(step, plugin, dt, False))
            log.warning("step failed", step=step, plugin=plugin, seconds=round(dt, 4),
                        error_type=type(err).__name__, error=str(err))
            self._emit("cell_on_stage_error", step=step, plugin=plugin, error=err, duration_s=dt, context=ctx)
            raise _StepFailed(step, err) from None
        dt = time.perf_counter() - t0
        records.append(StageRecord(step, plugin, dt, True))
        log.info("step done", step=step, plugin=plugin, seconds=round(dt, 4))
        self._emit("cell_after_stage", step=step, plugin=plugin, inputs=inputs, outputs=out, duration_s=dt, context=ctx)
        return out

    # -- episode -----------------------------------------------------------------------------
    def run_episode(self, *, seed: int | None = None, instruction: str | None = None,
                    out_dir: str | None = None) -> EpisodeResult:
        """Run one episode and return its result; never raises for stage failures.

        In simulation (an oracle exists) ``seed`` selects the scene and, unless
        ``instruction`` is given, the instruction. Raises :class:`UsageError` only when no
        instruction is given and there is no oracle to provide one.
        """
        records: list[StageRecord] = []
        p = self.p
        extra: dict[str, Any] = {}
        text = instruction or ""
        if self._setup_error is None and p.oracle is not None:
            try:
                task = p.oracle.reset(0 if seed is None else int(seed))
                text = task.instruction if instruction is None else instruction
                extra["task"] = {"target_id": task.target_id, "base_id": task.base_id, "action": task.action}
            except CellError as exc:
                self._setup_error = ("driver", exc)
        if instruction is None and not text and self._setup_error is None:
            raise UsageError("no instruction given and the driver provides no simulated task; use --instruction")
        for ctx in p.contexts.values():
            ctx.seed = seed
        episode = EpisodeStart(seed=seed, instruction=text, plugins=dict(p.plugin_names), out_dir=out_dir)
        self._emit("cell_before_episode", episode=episode)
        log.info("episode start", seed=seed, instruction=text)
        result: EpisodeResult
        try:
            if self._setup_error is not None:
                stage, err = self._setup_error
                self._setup_error = None
                records.append(StageRecord(stage, p.plugin_names.get(stage), 0.0, False))
                extra["setup_failed"] = True
                raise _StepFailed(stage, err)
            verification = self._pipeline(text, records, extra)
            result = EpisodeResult(
                success=bool(verification.success), instruction=text, plugins=dict(p.plugin_names),
                stages=tuple(records), failure_stage=None if verification.success else "verify",
                error=None if verification.success else verification.details.get("reason", "assembly out of tolerance"),
                assembly_error_mm=verification.assembly_error_mm, rotation_error_deg=verification.rotation_error_deg,
                seed=seed, extra=extra)
        except _StepFailed as f:
            result = EpisodeResult(success=False, instruction=text, plugins=dict(p.plugin_names), stages=tuple(records),
                                   failure_stage=f.step, error=str(f.error), error_type=type(f.error).__name__,
                                   seed=seed, extra=extra)
            if p.oracle is not None and f.step in ("execute",):
                try:
                    v = p.oracle.verify()
                    result = EpisodeResult(**{**result.__dict__, "assembly_error_mm": v.assembly_error_mm,
                                              "rotation_error_deg": v.rotation_error_deg})
                except Exception as exc:  # noqa: BLE001
                    log.warning("verification after failure raised", error=str(exc))
        log.info("episode end", success=result.success, failure_stage=result.failure_stage,
                 assembly_error_mm=result.assembly_error_mm)
        self._emit("cell_after_episode", episode=episode, result=result)
        return result

    def _capture_and_ground(self, text: str, records: list[StageRecord]) -> tuple[Observation, GroundingResult]:
        p = self.p
        grounder: Grounder = p.stages["grounding"]  # type: ignore[assignment]
        obs: Observation = self._step("capture", p.driver.capture, {}, Observation, records)
        self._last_size = (obs.width, obs.height)
        g: GroundingResult = self._step("grounding", lambda: grounder.ground(obs, text),
                                        {"observation": obs, "instruction": text}, GroundingResult, records)
        if g.image_size != (obs.width, obs.height):
            raise _StepFailed("grounding", ContractViolation(
                f"plugin {p.plugin_names['grounding']!r} (grounding) returned boxes for a {g.image_size} image, "
                f"the observation is {(obs.width, obs.height)}", plugin=p.plugin_names["grounding"], stage="grounding"))
        why = grounding_problem(g, obs.camera.intrinsics, obs.depth)
        if why is not None:
            records[-1] = dataclasses.replace(records[-1], ok=False)
            raise _StepFailed("grounding", ImplausibleResult(f"{p.plugin_names['grounding']!r} (grounding): {why}"))
        return obs, g

    def _survey_views(self) -> list[np.ndarray]:
        driver = self.p.driver
        try:
            views = [np.asarray(q, dtype=np.float64) for q in driver.survey_views()]
        except Exception as exc:  # noqa: BLE001 - a broken survey is reported, the episode looks where it is
            log.warning("driver survey_views raised; capturing where the arm is",
                        error=f"{type(exc).__name__}: {exc}")
            return []
        n = len(driver.joint_limits.names)
        good = [q for q in views if q.shape == (n,) and np.all(np.isfinite(q))]
        if len(good) != len(views):
            log.warning("survey views with the wrong size or non-finite values left out", given=len(views),
                        kept=len(good))
        return good

    def _look(self, text: str, records: list[StageRecord], extra: dict[str, Any]) -> tuple[Observation, GroundingResult]:
        """Capture and ground at each survey view in turn until the grounder finds both
        referents. A view is left for :class:`NothingGrounded`, and for an
        :class:`AmbiguousReference` among candidates of which the image border cuts one (a
        view that shows them whole may tell them apart; when none does, the first such
        refusal is reported); any other refusal is final. Every move between views is a
        trajectory through the driver's ``execute`` and its safety guard."""
        driver = self.p.driver
        views = self._survey_views()
        if not views:
            return self._capture_and_ground(text, records)
        first_cut: _StepFailed | None = None
        for i, q in enumerate(views):
            extra["survey_view"] = i
            q_now = np.asarray(driver.joint_state().q, dtype=np.float64)
            if float(np.max(np.abs(q_now - q))) > 1e-3:
                traj = joint_move(q_now, q, driver.joint_limits)
                self._step("survey", lambda: driver.execute(traj), {"view": i, "q": q, "trajectory": traj}, None,
                           records)
            try:
                return self._capture_and_ground(text, records)
            except _StepFailed as f:
                cut = f.step == "grounding" and isinstance(f.error, AmbiguousReference) \
                    and _cut_by_border(f.error, self._last_size)
                if f.step != "grounding" or not (isinstance(f.error, NothingGrounded) or cut):
                    raise
                if cut and first_cut is None:
                    first_cut = f
                if i + 1 < len(views):
                    log.info("referent not settled in this view; next survey view", view=i + 1, of=len(views),
                             reason=str(f.error))
                    continue
                if first_cut is not None:
                    raise first_cut from None
                raise _StepFailed("grounding", NothingGrounded(
                    f"{f.error} (looked from all {len(views)} survey views)")) from None
        raise AssertionError("unreachable")  # pragma: no cover

    def _pipeline(self, text: str, records: list[StageRecord], extra: dict[str, Any]) -> Verification:
        p = self.p
        driver = p.driver
        poser: PoseEstimator = p.stages["pose"]  # type: ignore[assignment]
        grasper: GraspPlanner = p.stages["grasp"]  # type: ignore[assignment]
        mover: MotionPlanner = p.stages["motion"]  # type: ignore[assignment]

        if not text.strip():  # whatever the grounder: an empty instruction is never a command
            records.append(StageRecord("grounding", p.plugin_names.get("grounding"), 0.0, False))
            raise _StepFailed("grounding", InstructionError("the instruction is empty"))
        obs, g = self._look(text, records, extra)
        extra["action"] = g.action
        if p.oracle is not None:
            try:
                extra.update(p.oracle.identify(g))
            except Exception as exc:  # noqa: BLE001
                log.warning("oracle identify raised", error=str(exc))
        poses: PoseResult = self._step("pose", lambda: poser.estimate(obs, g, text),
                                       {"observation": obs, "grounding": g, "instruction": text}, PoseResult, records)
        why = pose_problem(poses, obs.camera.T_world_cam)
        if why is not None:
            records[-1] = dataclasses.replace(records[-1], ok=False)
            raise _StepFailed("pose", ImplausibleResult(f"{p.plugin_names.get('pose')!r} (pose): {why}"))
        greq = GraspRequest(obs, g, poses)
        grasp: Grasp = self._step("grasp", lambda: grasper.plan_grasp(greq), {"request": greq}, Grasp, records)
        mreq = MotionRequest(driver.joint_state(), grasp, greq)
        plan: MotionPlan = self._step("motion", lambda: mover.plan_motion(mreq), {"request": mreq}, MotionPlan, records)
        self._step("execute", lambda: driver.run_plan(plan), {"plan": plan}, None, records)
        if p.oracle is None:
            ver = Verification(success=True, details={"reason": "no ground truth on this driver; executed fully"})
        else:
            ver = self._step("verify", p.oracle.verify, {}, Verification, records)
        return ver
