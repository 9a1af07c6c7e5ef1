"""The iiwa feels contact through FRI's ``externalTorque``: the torque ↔ wrench conversion, the
loop publishing the torques, and a guarded descent against the emulated controller with the
PyBullet plant stopping on a block and running through beside it (real UDP on loopback)."""

from __future__ import annotations

import numpy as np
import pytest

from cell.core.data import GripperCommand
from cell.core.geometry import make_transform
from cell.core.robot import gripper as g
from cell.core.robot.limits import iiwa14_limits
from cell.core.robot.moves import joint_move, retrace

from iiwa_fixtures import RT_PRIORITY

LIMITS = iiwa14_limits()


def test_a_flange_force_comes_back_from_the_joint_torques_it_causes() -> None:
    from cell.core.robot.wrench import WristWrench

    w = WristWrench()
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(LIMITS.lower * 0.6, LIMITS.upper * 0.6)
        f = rng.normal(0.0, 10.0, 3)
        tau = w.torques(q, f)
        assert np.allclose(w.force(q, tau), f, atol=1e-6)
        wrench = np.r_[f, rng.normal(0.0, 1.0, 3)]
        assert np.allclose(w.wrench(q, w.torques(q, wrench)), wrench, atol=1e-6)
        R = w.data.oMf[w.frame].rotation  # the flange's orientation at q
        assert np.allclose(w.torques_from_flange_force(q, R.T @ f), tau, atol=1e-9)
    q = np.array([0.0, 0.6, 0.0, -1.2, 0.0, 1.0, 0.0])
    # a force straight down at the flange loads the shoulder and elbow pitch joints, not the axial ones
    tau = w.torques(q, [0.0, 0.0, -10.0])
    assert abs(tau[1]) > 1.0 and abs(tau[3]) > 1.0 and abs(tau[0]) < 1e-9 and abs(tau[2]) < 1e-9


@pytest.fixture(scope="module")
def iiwa():
    """The iiwa driver against its in-process emulator with the PyBullet plant: one cube on the
    table, the rest moved away, the closed fingers above the cube; the joints of a straight
    descent onto the cube and of the same descent beside it."""
    from cell.core.stages import StageContext
    from cell.plugins.hardware.iiwa.driver import IiwaConfig, IiwaDriver
    from cell.plugins.hardware.iiwa.oracle import EmulatedCellOracle
    from cell.plugins.hardware.pybullet.bodies import set_block_pose
    from cell.plugins.motion.pinocchio.config import PinocchioConfig
    from cell.plugins.motion.pinocchio.ik import IKSolver
    from cell.plugins.motion.pinocchio.model import load_robot_model
    from cell.plugins.motion.pinocchio.plan import MotionBuilder

    drv = IiwaDriver(IiwaConfig(emulate="pybullet", port=0, realtime_priority=RT_PRIORITY, receive_timeout=1.0,
                                emulator_quality="simulation", emulator_period_ms=10))
    drv.setup(StageContext(plugin="iiwa"))
    plant = drv.sim_plant()
    assert plant is not None
    EmulatedCellOracle(plant).reset(3)

    def clear(p):  # type: ignore[no-untyped-def]
        w = p.world
        sc = w.scene
        ids = list(sc.bodies)
        cube = ids[0]
        spec = sc.block_specs[cube]
        T_block = sc.spec.T_world_plane @ make_transform(t=[0.0, 0.0, spec.half_extents[2] + 1e-4])
        set_block_pose(w.client, sc.bodies[cube], spec, T_block)
        for k, b in enumerate(b for b in ids if b != cube):
            set_block_pose(w.client, sc.bodies[b], sc.block_specs[b], make_transform(t=[1.5 + 0.2 * k, 1.5, 0.5]))
        return T_block[:3, 3] + np.array([0.0, 0.0, spec.half_extents[2]])

    top = plant.call(clear)
    down = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    tip = g.PAD_SIZE[2] / 2.0
    robot = load_robot_model()
    builder = MotionBuilder(robot, IKSolver(robot), PinocchioConfig())

    def descent(offset: np.ndarray) -> np.ndarray:
        T_hi = make_transform(down, top + offset + [0.0, 0.0, tip + 0.03])
        T_lo = make_transform(down, top + offset + [0.0, 0.0, tip - 0.012])
        return builder.straight(builder.ik.solve(T_hi, name="above"), T_hi, T_lo, "descent")

    onto, beside = descent(np.zeros(3)), descent(np.array([0.0, 0.09, 0.0]))
    drv.gripper(GripperCommand(width=0.0))
    drv.execute(joint_move(drv.joint_state().q, onto[0], LIMITS))
    yield drv, builder, onto, beside
    drv.close()


def test_the_loop_publishes_the_external_torque(iiwa) -> None:
    drv = iiwa[0]
    s = drv.client.session
    assert s.external_torque is not None and len(s.external_torque) == 7
    assert np.all(np.isfinite(s.external_torque))
    assert drv.senses_contact


def test_an_iiwa_guarded_descent_stops_on_the_block_and_runs_through_beside_it(iiwa) -> None:
    drv, builder, onto, beside = iiwa
    tr = builder.slow_line(onto)
    t_stop, force = drv.execute_guarded(tr, 10.0)
    assert t_stop is not None and 0.0 < t_stop < tr.duration and force > 10.0
    q = drv.joint_state().q
    assert np.max(np.abs(q - tr.sample(t_stop))) < 0.01  # it holds near where it stopped
    drv.execute(retrace(tr, t_stop, LIMITS))
    assert np.max(np.abs(drv.joint_state().q - onto[0])) < 2e-3
    drv.execute(joint_move(drv.joint_state().q, beside[0], LIMITS))
    down = builder.slow_line(beside)
    t_free, f_free = drv.execute_guarded(down, 10.0)
    assert t_free is None and f_free < 10.0
    drv.execute(retrace(down, 1e9, LIMITS))
