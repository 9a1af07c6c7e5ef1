"""The ``iiwa`` driver against an in-process Sunrise emulator on loopback: a TOPP-RA move
reaches its goal, no commanded step exceeds v_max·dt, a 1 rad jump is refused, the security
rules (loopback unless real, explicit bind interface), devices and the oracle rule."""

from __future__ import annotations

import time

import numpy as np
import pytest

from cell.core.data import GripperCommand, JointTrajectory
from cell.core.errors import ConfigError, DriverFault, SafetyViolation
from cell.core.robot.limits import JOINT_NAMES
from cell.plugins.hardware.iiwa import plugin
from cell.plugins.hardware.iiwa.driver import IiwaConfig, IiwaDriver
from cell.plugins.hardware.iiwa.fri_schema import SessionState
from cell.plugins.hardware.iiwa.timing import joint_move

from iiwa_fixtures import RT_PRIORITY, restore_logging  # noqa: F401


@pytest.fixture(scope="module")
def driver():  # type: ignore[no-untyped-def]
    d = IiwaDriver(IiwaConfig(emulate="kinematic", port=0, realtime_priority=RT_PRIORITY, receive_timeout=1.0,
                              emulator_quality="simulation"))  # function, not timing
    d.setup()
    yield d
    d.close()


def test_toppra_move_reaches_goal_with_bounded_steps(driver):
    assert driver.client.wait_for_state((SessionState.COMMANDING_ACTIVE,), 10)
    q0 = driver.joint_state().q
    goal = q0 + np.array([0.3, -0.2, 0.25, 0.2, -0.3, 0.2, 0.4])
    traj = joint_move(q0, goal, driver.joint_limits, velocity_scale=0.8, acceleration_scale=0.8)
    driver.execute(traj)
    q1 = driver.joint_state().q
    assert np.max(np.abs(q1 - goal)) < 1e-3
    assert np.max(np.abs(driver.client.session.hold - goal)) < 1e-9
    lim = driver.guard.v_max * driver.client.session.command_period
    assert driver.last_job.max_step <= float(np.max(lim))
    assert driver.client.session.max_step_seen <= float(np.max(lim))


def test_one_radian_jump_is_refused_before_motion(driver):
    q0 = driver.joint_state().q
    q = np.vstack([q0, q0 + [1.0, 0, 0, 0, 0, 0, 0]])
    traj = JointTrajectory(t=np.array([0.0, 0.005]), q=q, qd=np.zeros_like(q), qdd=np.zeros_like(q),
                           joint_names=JOINT_NAMES)
    hold = driver.client.session.hold.copy()
    with pytest.raises(SafetyViolation) as ei:
        driver.execute(traj)
    assert ei.value.joint == "iiwa_joint_1" and ei.value.quantity == "velocity"
    assert np.array_equal(driver.client.session.hold, hold)


def test_devices_and_oracle_without_a_simulated_plant(driver):
    with pytest.raises(DriverFault, match="emulate"):
        driver.capture()
    with pytest.raises(DriverFault, match="emulate"):
        driver.gripper(GripperCommand(0.05))
    assert plugin.cell_make_oracle(driver=driver) is None


def test_security_rules():
    with pytest.raises(ConfigError, match="real"):
        IiwaDriver(IiwaConfig(host="192.170.10.2")).setup()
    with pytest.raises(ConfigError, match="bind_host"):
        IiwaDriver(IiwaConfig(host="192.170.10.2", real=True)).setup()
    with pytest.raises(ConfigError, match="loopback"):
        IiwaDriver(IiwaConfig(host="192.170.10.2", real=True, bind_host="192.170.10.1", emulate="kinematic")).setup()


@pytest.mark.parametrize("args, needle", [
    (["status", "--host", "::1"], "IPv6"),
    (["move", "--host", "::1", "--to", "0,0,0,0,0,0,0"], "IPv6"),
    (["status", "--host", "127.0.0.1", "--bind", "0.0.0.0"], "every interface"),
    (["status", "--host", "controller.local"], "not an IP address"),
    (["move", "--host", "127.0.0.1", "--to", "0,0,nan,0,0,0,0"], "finite"),
    (["move", "--host", "127.0.0.1", "--to", "0,0,0,0,0,0,0", "--velocity-scale", "nan"], "velocity-scale"),
    (["move", "--host", "127.0.0.1", "--to", "0,0,0,0,0,0,0", "--overlay-timeout", "0"], "overlay-timeout"),
    (["status", "--host", "127.0.0.1", "--seconds", "nan"], "seconds"),
])
def test_cli_bad_input_is_a_usage_error_without_traceback(args, needle, capsys, restore_logging):
    from cell.core.cli.main import main
    rc = main(["--plugins", "iiwa", "iiwa", *args])
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and "Traceback" not in err


def test_config_refuses_ipv6_and_all_interfaces_without_real():
    with pytest.raises(ConfigError, match="IPv6"):
        IiwaDriver(IiwaConfig(host="::1")).setup()
    with pytest.raises(ConfigError, match="every interface"):
        IiwaDriver(IiwaConfig(bind_host="0.0.0.0")).setup()


def test_status_exits_1_when_the_controller_falls_silent(capsys, restore_logging):
    """The controller answers for a while and then stops: the loop ends, and status says so."""
    import json
    import threading
    from cell.core.cli.main import main
    from iiwa_fixtures import TEST_QUALITY, free_udp_port
    from cell.plugins.hardware.iiwa.emulator import EmulatorConfig, SunriseEmulator
    port = free_udp_port()
    emu = SunriseEmulator(EmulatorConfig(client_port=port, quality=TEST_QUALITY))

    def run() -> None:
        time.sleep(1.5)  # the status command's loop process is up by then
        emu.start()
        time.sleep(0.5)
        emu.stop()       # IDLE, then silence: the loop's receive timeout (1 s) ends it

    t = threading.Thread(target=run)
    t.start()
    try:
        rc = main(["--plugins", "iiwa", "iiwa", "status", "--host", "127.0.0.1", "--port", str(port), "--seconds", "4",
                   "--json"])
    finally:
        t.join()
        emu.close()
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rc == 1 and out["connected"] and not out["loop_alive"] and "no valid datagram" in out["lost"]
    assert out["counters"]["received"] > 20 and out["ok"] is False


def test_cli_refuses_non_loopback_without_real(capsys, restore_logging):
    from cell.core.cli.main import main
    rc = main(["--plugins", "iiwa", "iiwa", "move", "--host", "10.1.2.3", "--to", "0,0,0,0,0,0,0"])
    assert rc == 2 and "--real" in capsys.readouterr().err
    rc = main(["--plugins", "iiwa", "iiwa", "status", "--host", "10.1.2.3", "--real"])
    assert rc == 2 and "--bind" in capsys.readouterr().err


def test_end_to_end_episode_against_the_emulated_pybullet_cell(capsys, restore_logging):
    """oracle-grounding + oracle-pose + pinocchio + iiwa (in-process emulator, PyBullet plant)."""
    pytest.importorskip("cell.plugins.motion.pinocchio.plugin")
    import json

    from cell.core.cli.main import main
    # On a loaded 2-core machine a scheduler stall can make the emulated controller end the
    # overlay (the documented, correct reaction: the arm holds). That is a timing outcome, not a
    # functional one, so such an abort is retried twice; any other failure fails at once. The
    # timing itself is measured by benchmarks/bench_fri.py. The in-process PyBullet plant shares
    # the interpreter with the client, so the emulated controller sends every 10 ms (at 5 ms about
    # half the runs aborted on a busy 2-core machine; 10 ms passed 5 of 5).
    for _attempt in range(3):
        rc = main(["run", "--plugins", "oracle-grounding,oracle-pose,pinocchio,iiwa", "--seed", "4", "--json",
                   "--set", "iiwa.emulate=pybullet", "--set", f"iiwa.realtime_priority={RT_PRIORITY}",
                   "--set", "iiwa.emulator_quality=simulation", "--set", "iiwa.emulator_period_ms=10"])
        res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        if rc == 0 or "the controller ended the overlay" not in (res.get("error") or ""):
            break
    assert res["plugins"]["driver"] == "iiwa"
    assert rc == 0 and res["success"], res
    assert res["assembly_error_mm"] < 5.0


def test_survey_views_are_checked_and_reshaped():
    good = (0.0, 0.3, 0.0, -1.6, 0.0, 1.0, 0.0) * 2
    assert [q.tolist() for q in IiwaDriver(IiwaConfig(survey_views=good)).survey_views()] == [list(good[:7])] * 2
    assert IiwaDriver(IiwaConfig()).survey_views() == []
    with pytest.raises(ConfigError, match="7 finite"):
        IiwaDriver(IiwaConfig(survey_views=good[:9])).setup()
    with pytest.raises(ConfigError, match="7 finite"):
        IiwaDriver(IiwaConfig(survey_views=(float("nan"),) + good[1:7])).setup()
    with pytest.raises(ConfigError, match="view 1 puts iiwa_joint_4"):
        IiwaDriver(IiwaConfig(survey_views=good[:7] + (0.0, 0.3, 0.0, -2.09, 0.0, 1.0, 0.0))).setup()
