"""IK benchmark: the pinocchio plugin's IK (pink QP + DLS fallback) against PyBullet's
calculateInverseKinematics on the same random reachable TCP poses, same URDF.

Poses: FK of random configurations of the working (elbow-up) family — A1 and A7 uniform over
±150°, the other joints HOME_Q ± 0.7 rad, inside the limits less 0.1 rad, TCP above the floor.
Both solvers start from the same reference posture (HOME_Q turned toward the target) and are
scored by the same Pinocchio FK: solved = within 1 mm / 0.5° and inside the joint limits.

    python benchmarks/bench_ik.py [--n 1000] [--seed 0]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pybullet as p

from cell.core.robot import description as desc
from cell.plugins.hardware.pybullet.robot_sim import pose_to_pybullet
from cell.plugins.motion.pinocchio.ik import IKSolver, pose_error, posture_for
from cell.plugins.motion.pinocchio.model import load_robot_model


def sample_poses(rm, n: int, rng: np.random.Generator) -> list[np.ndarray]:  # type: ignore[no-untyped-def]
    """``n`` TCP poses (4×4, m) of random configurations of the working family."""
    out = []
    lo, hi = rm.limits.lower + 0.1, rm.limits.upper - 0.1
    while len(out) < n:
        q = np.array(desc.HOME_Q) + rng.uniform(-0.7, 0.7, 7)
        q[0] = rng.uniform(-2.6, 2.6)
        q[6] = rng.uniform(-2.6, 2.6)
        q = np.clip(q, lo, hi)
        T = rm.fk(q)
        if T[2, 3] > 0.05:
            out.append(T)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    from cell.core.logs import configure_logging
    configure_logging(level="warning")  # no debug lines (their printing is timed too)
    rm = load_robot_model()
    ik = IKSolver(rm)
    poses = sample_poses(rm, args.n, np.random.default_rng(args.seed))

    cid = p.connect(p.DIRECT)
    body = p.loadURDF(str(desc.robot_urdf_path()), useFixedBase=True, physicsClientId=cid)
    names = {p.getJointInfo(body, j, physicsClientId=cid)[1].decode(): j for j in range(p.getNumJoints(body, physicsClientId=cid))}
    links = {p.getJointInfo(body, j, physicsClientId=cid)[12].decode(): j for j in range(p.getNumJoints(body, physicsClientId=cid))}
    arm = [names[n] for n in desc.ARM_JOINT_NAMES]
    movable = [j for j in range(p.getNumJoints(body, physicsClientId=cid))
               if p.getJointInfo(body, j, physicsClientId=cid)[2] != p.JOINT_FIXED]
    tcp = links[desc.TCP]
    lo, hi = list(rm.limits.lower + 0.04), list(rm.limits.upper - 0.04)
    nx = len(movable) - 7
    fingers = [names[n] for n in desc.FINGER_JOINT_NAMES]

    res = {"ours": [], "pybullet": []}
    for T in poses:
        post = posture_for(T)
        t0 = time.perf_counter()
        q = ik.try_solve(T)
        dt = time.perf_counter() - t0
        ok = q is not None
        err = pose_error(rm.fk(q), T) if ok else (np.nan, np.nan)
        res["ours"].append((ok, err[0], err[1], dt))

        for j, v in zip(arm, post):
            p.resetJointState(body, j, float(v), physicsClientId=cid)
        for j in fingers:
            p.resetJointState(body, j, 0.07, physicsClientId=cid)
        pos, quat = pose_to_pybullet(T)
        t0 = time.perf_counter()
        sol = p.calculateInverseKinematics(body, tcp, pos, quat, lowerLimits=lo + [0.0] * nx, upperLimits=hi + [0.07] * nx,
                                           jointRanges=[h - l for l, h in zip(lo, hi)] + [0.07] * nx,
                                           restPoses=list(post) + [0.07] * nx, maxNumIterations=200,
                                           residualThreshold=1e-6, physicsClientId=cid)
        dt = time.perf_counter() - t0
        qb = np.array(sol[:7])
        e = pose_error(rm.fk(qb), T)
        inside = rm.within_limits(qb, 0.0)
        res["pybullet"].append((bool(e[0] <= 1e-3 and e[1] <= np.deg2rad(0.5) and inside), e[0], e[1], dt))
    p.disconnect(cid)

    print(f"IK benchmark: {args.n} random reachable TCP poses (seed {args.seed}); solved = ≤ 1 mm, ≤ 0.5°, in limits")
    print(f"{'solver':<28}{'solved %':>10}{'median pos mm':>15}{'p95 pos mm':>12}{'median rot °':>14}{'median ms':>11}{'p95 ms':>9}")
    for name, label in (("ours", "pink QP + DLS (pinocchio)"), ("pybullet", "pybullet calculateIK (DLS)")):
        a = np.array(res[name], dtype=float)
        ok = a[:, 0] > 0
        pe = a[:, 1] * 1000
        re = np.degrees(a[:, 2])
        print(f"{label:<28}{100 * ok.mean():>10.2f}{np.nanmedian(pe):>15.4f}{np.nanpercentile(pe, 95):>12.3f}"
              f"{np.nanmedian(re):>14.4f}{1000 * np.median(a[:, 3]):>11.3f}{1000 * np.percentile(a[:, 3], 95):>9.3f}")
    print(f"ours: solved by pink {ik.stats['pink']}, by the DLS fallback {ik.stats['dls']}, failed {ik.stats['fail']}")


if __name__ == "__main__":
    main()
