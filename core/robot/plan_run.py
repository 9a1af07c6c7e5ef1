"""Running a motion plan on a driver, guarded steps included (the driver side of
:class:`cell.core.data.ContactGuard`).

A guarded step on a driver that senses contact (``Driver.senses_contact``) runs through
``Driver.execute_guarded``. A stop before the step's ``arrived_after`` is a jam: the arm goes
back along the path it came (:func:`cell.core.robot.moves.retrace`, through ``execute`` and so
the safety guard) and the step's alternatives are tried in turn, each replacing the rest of the
plan. A driver that senses no contact runs a guarded step as a plain trajectory.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable

import structlog

from cell.core.data import JointTrajectory, MotionPlan, PlanStep
from cell.core.data.trajectory import guarded_index
from cell.core.errors import ContactJam
from cell.core.robot.moves import retrace

if TYPE_CHECKING:  # pragma: no cover
    from cell.core.stages import Driver

log = structlog.get_logger(__name__)


def run_plan(driver: "Driver", plan: MotionPlan, on_step: Callable[[str], None] | None = None) -> None:
    """Execute ``plan`` on ``driver`` step by step; ``on_step(label)`` is told each step (and
    each step of an alternative) before it runs, and ``back_out`` before the way out of a jam.
    Raises what the driver raises, and :class:`ContactJam` when a guarded step and all its
    alternatives stopped on contact before arriving."""
    steps: list[PlanStep] = list(plan.steps)
    i = 0
    while i < len(steps):
        step = steps[i]
        if on_step is not None:
            on_step(step.label)
        if step.trajectory is None:
            driver.gripper(step.gripper)  # type: ignore[arg-type]
        elif step.contact is None or not driver.senses_contact:
            driver.execute(step.trajectory)
        else:
            rest = _guarded(driver, step, on_step)
            if rest is not None:
                steps = steps[: i + 1] + list(rest)
        i += 1


def _guarded(driver: "Driver", step: PlanStep, on_step: Callable[[str], None] | None) -> tuple[PlanStep, ...] | None:
    """Run a guarded step and, after a jam, its alternatives; return the steps to run next
    (None: the plan's own)."""
    guard = step.contact
    assert guard is not None and step.trajectory is not None
    tries: list[tuple[PlanStep, ...]] = [(step,), *guard.alternatives]
    felt = 0.0
    for k, seq in enumerate(tries):
        j = guarded_index(seq)
        assert j is not None
        done: list[JointTrajectory] = []  # this try's moves before its guarded one, retraced after a jam
        for s in seq[: j + 1]:
            if k and on_step is not None:
                on_step(s.label)
            if s.contact is None and s.trajectory is not None:
                driver.execute(s.trajectory)
                done.append(s.trajectory)
        s = seq[j]
        tr, g = s.trajectory, s.contact
        assert tr is not None and g is not None
        t_stop, force = driver.execute_guarded(tr, g.max_force)
        felt = max(felt, float(force))
        if t_stop is None or t_stop >= g.arrived_after:
            log.info("guarded step arrived", step=s.label, attempt=k, stopped_at_s=t_stop,
                     force_N=round(float(force), 2))
            return None if k == 0 else tuple(seq[j + 1:])
        log.info("guarded step stopped on contact; backing out", step=s.label, attempt=k,
                 stopped_at_s=round(t_stop, 3), arrives_after_s=round(g.arrived_after, 3), force_N=round(float(force), 2))
        if on_step is not None:
            on_step("back_out")
        for back, until in [(tr, t_stop)] + [(d, d.duration) for d in reversed(done)]:
            dt = float(back.t[1] - back.t[0]) if back.t.shape[0] > 1 else 0.005
            driver.execute(retrace(back, until, driver.joint_limits, dt=dt))
    raise ContactJam(f"the {step.label} step stopped on contact before arriving in all {len(tries)} tries "
                     f"(largest force change {felt:.1f} N); the arm backed out and holds the block",
                     step=step.label, tries=len(tries), max_force=felt)
