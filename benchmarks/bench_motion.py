"""Motion benchmark over seeded scenes (balanced over the 7 target types; plans only, from the
look pose, with oracle grounding and poses): planning time per episode (grasp + IK + TOPP-RA),
limit violations of every trajectory resampled at 1 ms, and TOPP-RA duration against a
synchronised trapezoidal profile over the same waypoints and scaled limits (the classical
point-to-point profile: every joint starts and stops together at each waypoint).

    python benchmarks/bench_motion.py [--episodes 140] [--seed 0]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cell.core.blocks.vocabulary import BLOCK_TYPES
from cell.core.data import GraspRequest, MotionRequest
from cell.core.robot.limits import iiwa14_limits
from cell.core.safety.guard import SafetyGuard
from cell.plugins.hardware.pybullet.driver import PyBulletDriver
from cell.plugins.hardware.pybullet.oracle import PyBulletOracle
from cell.plugins.motion.pinocchio.plugin import PinocchioGraspPlanner, PinocchioMotionPlanner


def trapezoid_time(dq: np.ndarray, v: np.ndarray, a: np.ndarray) -> float:
    """Duration (s) of a synchronised rest-to-rest trapezoidal move by ``dq`` (rad) under
    per-joint ``v`` (rad/s) and ``a`` (rad/s²): the slowest joint's time-optimal profile."""
    d = np.abs(dq)
    t_tri = 2.0 * np.sqrt(d / a)
    t_trap = d / v + v / a
    return float(np.max(np.where(d < v * v / a, t_tri, t_trap)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=140)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    from cell.core.logs import configure_logging
    configure_logging(level="warning")  # no debug lines (their printing is timed too)
    L = iiwa14_limits()
    drv = PyBulletDriver()
    drv.setup()
    oracle = PyBulletOracle(drv)
    gp, mp = PinocchioGraspPlanner(), PinocchioMotionPlanner()
    gp.setup()
    mp.setup()
    guard_1ms = SafetyGuard(L, position_margin=0.0, velocity_tolerance=0.0, acceleration_tolerance=0.0)
    plan_t, plan_cpu, n_traj, viol, failed = [], [], 0, 0, 0
    vmax_ratio, amax_ratio = 0.0, 0.0
    t_toppra, t_trap = 0.0, 0.0
    for i in range(args.episodes):
        oracle.target_type = BLOCK_TYPES[i % 7]
        oracle.reset(args.seed + i)
        obs = drv.capture()
        req = GraspRequest(obs, oracle.true_grounding((obs.width, obs.height)), oracle.true_poses())
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            grasp = gp.plan_grasp(req)
            plan = mp.plan_motion(MotionRequest(drv.joint_state(), grasp, req))
        except Exception:  # noqa: BLE001 - counted
            failed += 1
            continue
        plan_t.append(time.perf_counter() - t0)
        plan_cpu.append(time.process_time() - c0)
        wps = mp.planning.motion.last_waypoints
        for (name, W), tr in zip(wps, plan.trajectories):
            n_traj += 1
            stream = guard_1ms.resample(tr, 0.001)
            ext = np.vstack([stream[:1], stream, stream[-1:]])
            v = np.diff(ext, axis=0) / 0.001
            vmax_ratio = max(vmax_ratio, float(np.max(np.abs(v) / L.velocity)))
            amax_ratio = max(amax_ratio, float(np.max(np.abs(tr.qdd) / L.acceleration)))
            viol += int(np.any(np.abs(v) > L.velocity) or np.any(np.abs(tr.qdd) > L.acceleration)
                        or np.any(stream < L.lower) or np.any(stream > L.upper))
            scale = mp.config.velocity_scale * (mp.config.approach_speed_scale if name in ("approach", "final approach") else 1.0)
            vl, al = L.velocity * scale, L.acceleration * mp.config.acceleration_scale
            t_trap += sum(trapezoid_time(b - a, vl, al) for a, b in zip(W[:-1], W[1:]) if np.max(np.abs(b - a)) > 1e-9)
            t_toppra += tr.duration
    drv.close()
    pt = np.array(plan_t) * 1000
    pc = np.array(plan_cpu) * 1000
    print(f"motion benchmark: {args.episodes} scenes (seed {args.seed}), {failed} without a plan, {n_traj} trajectories")
    print(f"planning per episode (grasp + motion): median {np.median(pt):.1f} ms, p90 {np.percentile(pt, 90):.1f} ms, "
          f"max {pt.max():.1f} ms (wall); CPU time of this process: median {np.median(pc):.1f} ms, "
          f"p90 {np.percentile(pc, 90):.1f} ms (less sensitive to other processes' load)")
    print(f"1 ms resampling: trajectories exceeding a full limit: {viol}; max |v|/v_max {vmax_ratio:.3f}, "
          f"max |a|/a_max (TOPP-RA samples) {amax_ratio:.3f} (planned at {mp.config.velocity_scale:.0%} / "
          f"{mp.config.acceleration_scale:.0%})")
    print(f"TOPP-RA total {t_toppra:.1f} s vs synchronised trapezoid over the same waypoints {t_trap:.1f} s: "
          f"ratio {t_toppra / t_trap:.3f}")


if __name__ == "__main__":
    main()
