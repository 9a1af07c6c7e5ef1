"""Guarded moves and the insertion search: the plan data, the time laws, the planner's guarded
insertion with its alternatives, and the simulated arm stopping on a real (PyBullet) contact,
backing out and trying the next alternative."""

from __future__ import annotations

import numpy as np
import pytest

from cell.core.blocks.catalog import get_block
from cell.core.data import ContactGuard, GripperCommand, JointState, MotionPlan, MotionRequest, PlanStep
from cell.core.errors import ContactJam, ValidationError
from cell.core.geometry import invert, make_transform
from cell.core.robot import gripper as g
from cell.core.robot.limits import JOINT_NAMES, iiwa14_limits
from cell.core.robot.moves import along, joint_move, retrace
from cell.core.safety.guard import SafetyGuard

LIMITS = iiwa14_limits()
Q0 = np.array([0.0, 0.6, 0.0, -1.2, 0.0, 1.0, 0.0])


def _line(q0: np.ndarray, dq: np.ndarray, n: int = 20) -> np.ndarray:
    return np.array([q0 + dq * k / (n - 1) for k in range(n)])


# -- data --------------------------------------------------------------------------------------
def test_a_guard_must_fit_its_trajectory_and_its_alternatives_must_start_where_it_starts() -> None:
    tr = along(_line(Q0, np.full(7, 0.02)), LIMITS)
    ok = PlanStep("insert", trajectory=tr, contact=ContactGuard(max_force=10.0, arrived_after=tr.duration * 0.9))
    assert ok.contact is not None and ok.contact.alternatives == ()
    with pytest.raises(ValidationError, match="past the trajectory's end"):
        PlanStep("insert", trajectory=tr, contact=ContactGuard(max_force=10.0, arrived_after=tr.duration + 1.0))
    with pytest.raises(ValidationError, match="only a trajectory step"):
        PlanStep("open", gripper=GripperCommand(0.05), contact=ContactGuard(max_force=10.0, arrived_after=0.0))
    with pytest.raises(ValidationError, match="max_force"):
        ContactGuard(max_force=float("nan"), arrived_after=0.0)
    elsewhere = along(_line(Q0 + 0.1, np.full(7, 0.02)), LIMITS)
    alt_elsewhere = (PlanStep("insert", trajectory=elsewhere, contact=ContactGuard(max_force=10.0, arrived_after=0.0)),)
    with pytest.raises(ValidationError, match="does not start where"):
        PlanStep("insert", trajectory=tr, contact=ContactGuard(max_force=10.0, arrived_after=0.0,
                                                               alternatives=(alt_elsewhere,)))
    with pytest.raises(ValidationError, match="no guarded trajectory"):
        ContactGuard(max_force=10.0, arrived_after=0.0, alternatives=((PlanStep("shift", trajectory=tr),),))
    with pytest.raises(ValidationError, match="gripper step before"):
        ContactGuard(max_force=10.0, arrived_after=0.0, alternatives=((
            PlanStep("open", gripper=GripperCommand(0.05)), ok),))
    nested = PlanStep("insert", trajectory=tr, contact=ContactGuard(max_force=10.0, arrived_after=0.0,
                                                                    alternatives=((ok,),)))
    with pytest.raises(ValidationError, match="alternatives of its own"):
        ContactGuard(max_force=10.0, arrived_after=0.0, alternatives=((nested,),))


# -- time laws ---------------------------------------------------------------------------------
def test_along_and_retrace_are_rest_to_rest_and_pass_the_guard() -> None:
    path = _line(Q0, np.array([0.05, -0.03, 0.02, 0.04, 0.0, -0.02, 0.06]), 30)
    fwd = along(path, LIMITS, velocity_scale=0.05, acceleration_scale=0.05)
    guard = SafetyGuard(LIMITS)
    guard.check_trajectory(fwd, dt=0.005, q_start=path[0])
    assert np.allclose(fwd.q[0], path[0]) and np.allclose(fwd.q[-1], path[-1])
    assert np.allclose(fwd.qd[0], 0) and np.allclose(fwd.qd[-1], 0)
    assert np.max(np.abs(np.diff(fwd.q, axis=0)) / 0.005) <= 0.05 * float(np.min(LIMITS.velocity)) * 1.05
    t_stop = 0.6 * fwd.duration
    back = retrace(fwd, t_stop, LIMITS)
    guard.check_trajectory(back, dt=0.005, q_start=fwd.sample(t_stop))
    assert np.allclose(back.q[0], fwd.sample(t_stop)) and np.allclose(back.q[-1], path[0])
    # back along the same path: every sample of the way back lies on the way there
    d = np.array([np.min(np.max(np.abs(fwd.q - q), axis=1)) for q in back.q])
    assert d.max() < 2e-3


# -- the planner -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def planners():
    from cell.plugins.motion.pinocchio.plugin import PinocchioGraspPlanner, PinocchioMotionPlanner

    gp, mp = PinocchioGraspPlanner(), PinocchioMotionPlanner()
    gp.setup()
    mp.setup()
    return gp, mp


def _request(target: str, base: str, action: str, T_assembly_in_base: np.ndarray):
    from test_pinocchio_grasp import on_table, request

    Tt, Tb = on_table(0.5, -0.12, target, 0.3), on_table(0.6, 0.1, base, -0.2)
    return request(Tt, Tb, Tb @ T_assembly_in_base, target=target, base=base, action=action), Tb


def _plan(planners, req):
    gp, mp = planners
    grasp = gp.plan_grasp(req)
    return grasp, mp.plan_motion(MotionRequest(JointState(JOINT_NAMES, Q0.copy()), grasp, req))


@pytest.mark.parametrize("target, base, action, dz", [("tongue", "slot_block", "combine", 0.020),
                                                       ("peg", "hole_block", "insert", 0.015)])
def test_a_sinking_fit_is_inserted_as_a_guarded_move_with_a_search(planners, target, base, action, dz) -> None:
    from cell.plugins.motion.pinocchio.insertion import search_offsets

    cfg = planners[1].config
    req, Tb = _request(target, base, action, make_transform(t=[0, 0, dz]))
    grasp, plan = _plan(planners, req)
    labels = [s.label for s in plan.steps]
    assert labels[-4:] == ["final_approach", "insert", "open", "retreat"]
    ins = plan.steps[labels.index("insert")]
    assert ins.contact is not None and ins.contact.max_force == cfg.contact_force
    robot = planners[1].planning.robot
    T_end = robot.fk(ins.trajectory.q[-1])
    assert np.linalg.norm(T_end[:3, 3] - grasp.T_world_tcp_place[:3, 3]) < cfg.release_height + 1e-3
    # the insertion starts insert_hover above the rim: the block's bottom above the base's top
    T_start = robot.fk(ins.trajectory.q[0])
    T_block = T_start @ invert(grasp.T_target_tcp)
    bottom = (invert(Tb) @ T_block)[2, 3] - get_block(target).half_extents[2]
    assert bottom - get_block(base).half_extents[2] == pytest.approx(cfg.insert_hover, abs=1.5e-3)
    # the tool is within the arrival tolerance of the end from arrived_after on, not before
    t = ins.trajectory.t
    dist = [np.linalg.norm(robot.fk(q)[:3, 3] - T_end[:3, 3]) for q in ins.trajectory.q]
    k = int(np.searchsorted(t, ins.contact.arrived_after))
    assert max(dist[k:]) <= cfg.arrival_tolerance + 1e-9 and dist[k - 1] > cfg.arrival_tolerance
    # every alternative: a shift from the insertion's start, a guarded insertion, open, retreat,
    # and the block where the search offset puts it
    alts = ins.contact.alternatives
    offsets = search_offsets(get_block(target), cfg.search_tries, cfg.search_step, cfg.search_turn_deg)
    assert 0.8 * len(offsets) <= len(alts) <= len(offsets)
    moves = []
    for alt in alts:
        assert [s.label for s in alt] == ["search_shift", "insert", "open", "retreat"]
        assert np.allclose(alt[0].trajectory.q[0], ins.trajectory.q[0])
        assert np.allclose(alt[1].trajectory.q[0], alt[0].trajectory.q[-1])
        assert alt[1].contact is not None and not alt[1].contact.alternatives
        T_k = robot.fk(alt[1].trajectory.q[-1]) @ invert(grasp.T_target_tcp)
        T_0 = T_end @ invert(grasp.T_target_tcp)
        d = T_k[:3, 3] - T_0[:3, 3]
        turn = np.degrees(np.arccos(np.clip((np.trace(T_0[:3, :3].T @ T_k[:3, :3]) - 1) / 2, -1, 1)))
        moves.append((round(float(np.linalg.norm(d[:2])) * 1000, 1), round(float(turn), 1), abs(d[2]) < 2e-4))
    assert all(flat for _, _, flat in moves)
    want = sorted((round(float(np.hypot(a, b)) * 1000, 1), round(float(np.degrees(abs(c))), 1)) for a, b, c in offsets)
    got = sorted((m, tdeg) for m, tdeg, _ in moves)
    assert set(got) <= set(want)


def test_a_placement_that_does_not_sink_has_no_guarded_step(planners) -> None:
    req, _ = _request("cube", "cube", "stack", make_transform(t=[0, 0, 0.04]))
    _, plan = _plan(planners, req)
    assert all(s.contact is None for s in plan.steps)
    assert [s.label for s in plan.steps][-3:] == ["final_approach", "open", "retreat"]


def test_search_offsets_nearest_first_and_within_reach() -> None:
    from cell.plugins.motion.pinocchio.insertion import search_offsets

    peg = search_offsets(get_block("peg"), 100, 0.001, 3.0)
    r = [np.hypot(a, b) for a, b, _ in peg]
    assert r == sorted(r) and max(r) <= 0.003 + 1e-9 and all(c == 0.0 for _, _, c in peg)
    assert len({(round(a, 6), round(b, 6)) for a, b, _ in peg}) == len(peg) == 18
    tongue = search_offsets(get_block("tongue"), 100, 0.001, 3.0)
    assert len(tongue) == 24 and all(b == 0.0 for _, b, _ in tongue)
    assert tongue[0][0] == pytest.approx(0.001) and tongue[0][2] == 0.0
    assert {round(np.degrees(c)) for _, _, c in tongue} == {-6, -3, 0, 3, 6}
    assert search_offsets(get_block("tongue"), 0, 0.001, 3.0) == []


# -- the simulated arm -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def arm():
    """The pybullet driver with one cube on the table and everything else moved away, the arm
    above the cube with the fingers closed; the joints of a straight descent (rad) onto the cube
    and of the same descent beside it."""
    from cell.core.stages import StageContext
    from cell.plugins.hardware.pybullet.bodies import set_block_pose
    from cell.plugins.hardware.pybullet.driver import PyBulletConfig, PyBulletDriver
    from cell.plugins.hardware.pybullet.oracle import PyBulletOracle
    from cell.plugins.motion.pinocchio.config import PinocchioConfig
    from cell.plugins.motion.pinocchio.ik import IKSolver
    from cell.plugins.motion.pinocchio.model import load_robot_model
    from cell.plugins.motion.pinocchio.plan import MotionBuilder

    drv = PyBulletDriver(PyBulletConfig())
    drv.setup(StageContext(plugin="pybullet"))
    PyBulletOracle(drv).reset(3)
    w = drv.world
    sc = w.scene
    ids = list(sc.bodies)
    cube = ids[0]
    spec = sc.block_specs[cube]
    T_plane = sc.spec.T_world_plane
    T_block = T_plane @ make_transform(t=[0.0, 0.0, spec.half_extents[2] + 1e-4])
    set_block_pose(w.client, sc.bodies[cube], spec, T_block)
    for k, b in enumerate(b for b in ids if b != cube):
        set_block_pose(w.client, sc.bodies[b], sc.block_specs[b], make_transform(t=[1.5 + 0.2 * k, 1.5, 0.5]))
    w.robot.step(200)
    top = T_block[:3, 3] + np.array([0.0, 0.0, spec.half_extents[2]])
    down = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    tip = g.PAD_SIZE[2] / 2.0  # finger tips below the TCP
    robot = load_robot_model()
    builder = MotionBuilder(robot, IKSolver(robot), PinocchioConfig())

    def descent(offset: np.ndarray) -> np.ndarray:
        T_hi = make_transform(down, top + offset + [0.0, 0.0, tip + 0.03])
        T_lo = make_transform(down, top + offset + [0.0, 0.0, tip - 0.012])
        q_hi = builder.ik.solve(T_hi, name="above")
        return builder.straight(q_hi, T_hi, T_lo, "descent")

    onto, beside = descent(np.zeros(3)), descent(np.array([0.0, 0.09, 0.0]))
    drv.gripper(GripperCommand(width=0.0))
    drv.execute(joint_move(drv.joint_state().q, onto[0], LIMITS))
    yield drv, builder, onto, beside, sc.T_world_block(w.client, cube)
    drv.close()


def _back_to(drv, q) -> None:
    q_now = drv.joint_state().q
    if np.max(np.abs(q_now - q)) > 1e-4:
        drv.execute(joint_move(q_now, q, LIMITS, velocity_scale=0.5, acceleration_scale=0.5, min_duration=0.1))


def _fast(builder, W):
    """A move through ``W`` at half the velocity limits (the test's own moves, not under test)."""
    return along(W, LIMITS, velocity_scale=0.5, acceleration_scale=0.5, dt=0.005, min_duration=0.05)


def _descend(builder, W):
    """The descent under test, at the guarded insertion's speed."""
    return builder.slow_line(W)


def _out(drv, tr, t):
    drv.execute(retrace(tr, t, LIMITS, velocity_scale=0.5, acceleration_scale=0.5, min_duration=0.05))


def test_a_guarded_descent_stops_on_the_block_and_runs_through_beside_it(arm) -> None:
    drv, builder, onto, beside, _ = arm
    _back_to(drv, onto[0])
    tr = _descend(builder, onto)
    t_stop, force = drv.execute_guarded(tr, 10.0)
    assert t_stop is not None and 0.0 < t_stop < tr.duration and force > 10.0
    q_stop = drv.joint_state().q
    assert np.max(np.abs(q_stop - tr.sample(t_stop))) < 5e-3  # it holds where it stopped
    drv.execute(retrace(tr, t_stop, LIMITS))  # the way out at the default (slow) speed
    assert np.max(np.abs(drv.joint_state().q - onto[0])) < 1e-3
    shift = _fast(builder, np.array([onto[0], beside[0]]))
    drv.execute(shift)
    down = _descend(builder, beside)
    t_free, f_free = drv.execute_guarded(down, 10.0)
    assert t_free is None and f_free < 10.0
    _out(drv, down, 1e9)
    _out(drv, shift, 1e9)


def test_a_jam_backs_out_and_the_next_alternative_arrives(arm) -> None:
    from cell.core.robot.plan_run import run_plan

    drv, builder, onto, beside, _ = arm
    _back_to(drv, onto[0])
    w = drv.world
    before = {b: w.scene.T_world_block(w.client, b)[:3, 3] for b in w.scene.bodies}
    tr_onto, tr_beside = _descend(builder, onto), _descend(builder, beside)
    shift = _fast(builder, np.array([onto[0], beside[0]]))

    def guarded(tr, alternatives=()):
        return ContactGuard(max_force=10.0, arrived_after=float(tr.t[-1]) - 0.05, alternatives=alternatives)

    hold = PlanStep("hold", trajectory=along(np.array([beside[-1], beside[-1]]), LIMITS, min_duration=0.02))
    alt = (PlanStep("search_shift", trajectory=shift), PlanStep("insert", trajectory=tr_beside, contact=guarded(tr_beside)),
           hold)
    seen: list[str] = []
    run_plan(drv, MotionPlan((PlanStep("insert", trajectory=tr_onto, contact=guarded(tr_onto, (alt,))),)),
             on_step=seen.append)
    assert seen == ["insert", "back_out", "search_shift", "insert", "hold"]
    assert np.max(np.abs(drv.joint_state().q - beside[-1])) < 2e-3  # the alternative's end
    now = {b: w.scene.T_world_block(w.client, b)[:3, 3] for b in w.scene.bodies}
    assert max(np.linalg.norm(now[b] - before[b]) for b in now) < 0.002  # the jam did not shove the block away
    _out(drv, tr_beside, 1e9)
    _out(drv, shift, 1e9)
    seen.clear()
    with pytest.raises(ContactJam) as err:
        run_plan(drv, MotionPlan((PlanStep("insert", trajectory=tr_onto, contact=guarded(tr_onto)),)),
                 on_step=seen.append)
    assert err.value.tries == 1 and err.value.max_force > 10.0 and seen == ["insert", "back_out"]
    assert np.max(np.abs(drv.joint_state().q - onto[0])) < 1e-3  # backed out to the start


def test_a_driver_that_senses_no_contact_runs_a_guarded_step_as_a_plain_one(arm) -> None:
    from cell.core.robot.plan_run import run_plan

    drv = arm[0]
    q = drv.joint_state().q
    tr = along(np.array([q, q + 1e-4]), LIMITS, min_duration=0.05)

    class Numb:
        senses_contact = False
        joint_limits = LIMITS

        def __init__(self) -> None:
            self.ran: list[float] = []

        def execute(self, trajectory) -> None:  # type: ignore[no-untyped-def]
            self.ran.append(trajectory.duration)
            drv.execute(trajectory)

        def execute_guarded(self, trajectory, max_force):  # type: ignore[no-untyped-def]
            raise AssertionError("a driver without contact sensing is never asked to guard")

    numb = Numb()
    run_plan(numb, MotionPlan((PlanStep("insert", trajectory=tr,  # type: ignore[arg-type]
                                        contact=ContactGuard(max_force=10.0, arrived_after=tr.duration)),)))
    assert numb.ran == [tr.duration]


def test_a_driver_without_contact_sensing_refuses_a_guarded_move_with_a_typed_error() -> None:
    import sys
    from pathlib import Path

    from cell.core.errors import DriverFault

    sys.path.insert(0, str(Path(__file__).parent / "toyplugins"))
    from toy_cell.stages import ToyDriver

    drv = ToyDriver()
    assert not drv.senses_contact
    tr = along(np.array([Q0, Q0 + 1e-3]), LIMITS)
    with pytest.raises(DriverFault, match="senses no contact"):
        drv.execute_guarded(tr, 10.0)
