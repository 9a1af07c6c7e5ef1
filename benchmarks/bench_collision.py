"""Collision checking: microseconds per query of the planner's checker, and its answers, on the
same inputs side by side with a peer checker (another checkout's ``collision.py``).

Inputs: seeded PyBullet scenes (oracle block poses → the planner's scene estimate: support
plane, base and target shapes), joint configurations drawn uniformly within the iiwa limits, and
top-down TCP poses around the target (the grasp screening's query). Per query kind it prints the
median µs over ``--repeats`` passes and how often each checker reports a collision, and where the
two disagree. The queries are interleaved pass by pass so both see the same machine load.

    git worktree add /tmp/peer <commit>      # the checkout to compare with
    python benchmarks/bench_collision.py --peer /tmp/peer [--scenes 20] [--configs 300]
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
import time
from pathlib import Path
from types import ModuleType

import numpy as np

from cell.core.blocks.vocabulary import BLOCK_TYPES
from cell.core.data import GraspRequest
from cell.plugins.hardware.pybullet.driver import PyBulletDriver
from cell.plugins.hardware.pybullet.oracle import PyBulletOracle
from cell.plugins.motion.pinocchio.collision import CollisionChecker
from cell.plugins.motion.pinocchio.model import load_robot_model
from cell.plugins.motion.pinocchio.scene import estimate_scene
from cell.plugins.motion.pinocchio.shapes import block_boxes


def load_peer(checkout: Path) -> ModuleType:
    """The peer's collision module, imported from its file."""
    path = checkout / "plugins" / "motion" / "pinocchio" / "collision.py"
    spec = importlib.util.spec_from_file_location("peer_collision", path)
    if spec is None or spec.loader is None:
        raise SystemExit(f"no collision module at {path}")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["peer_collision"] = mod
    spec.loader.exec_module(mod)
    return mod


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--peer", type=Path, required=True, help="checkout holding the peer checker")
    ap.add_argument("--scenes", type=int, default=20)
    ap.add_argument("--configs", type=int, default=300, help="joint configurations per scene")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    from cell.core.logs import configure_logging
    configure_logging(level="warning")
    peer = load_peer(args.peer)
    robot = load_robot_model()
    robot.link_shapes()
    drv = PyBulletDriver()
    drv.setup()
    oracle = PyBulletOracle(drv)
    rng = np.random.default_rng(args.seed)
    cases = []
    for i in range(args.scenes):
        oracle.target_type = BLOCK_TYPES[i % 7]
        oracle.reset(args.seed + i)
        obs = drv.capture()
        scene = estimate_scene(GraspRequest(obs, oracle.true_grounding((obs.width, obs.height)), oracle.true_poses()))
        boxes = block_boxes(scene.base, scene.T_world_base, "base") + block_boxes(scene.target, scene.T_world_target, "target")
        ours = CollisionChecker(robot, scene.plane, boxes, plane_margin=0.003, block_margin=0.003)
        pplane = peer.Plane(scene.plane.point, scene.plane.normal)
        pboxes = [peer.Box(b.T, b.half, b.name, b.round) for b in boxes]
        theirs = peer.CollisionChecker(robot, pplane, pboxes, plane_margin=0.003, block_margin=0.003)
        Q = rng.uniform(robot.limits.lower, robot.limits.upper, size=(args.configs, 7))
        T_tcp = []
        for _ in range(args.configs):
            T = np.eye(4)
            T[:3, :3] = np.diag([1.0, -1.0, -1.0])
            T[:3, 3] = scene.T_world_target[:3, 3] + rng.uniform([-0.05, -0.05, -0.02], [0.05, 0.05, 0.12])
            T_tcp.append(T)
        cases.append((ours, theirs, Q, T_tcp))
    drv.close()

    kinds = {
        "configuration (arm + hand, fingers 80 mm)": lambda c, Q, Ts: [c.config_collision(q, 0.08) for q in Q],
        "arm alone": lambda c, Q, Ts: [c.arm_collision(q) for q in Q],
        "TCP pose (hand alone)": lambda c, Q, Ts: [c.pose_collision(T, 0.08) for T in Ts],
    }
    n_queries = args.scenes * args.configs
    print(f"collision benchmark: {args.scenes} scenes (seed {args.seed}), {args.configs} queries per scene and kind, "
          f"{args.repeats} passes; peer: {args.peer}")
    print(f"{'query':44s} {'peer µs':>9s} {'coal µs':>9s} {'peer hits':>10s} {'coal hits':>10s} {'disagree':>9s}")
    for label, fn in kinds.items():
        tp, to = [], []
        hits_p: list = []
        hits_o: list = []
        for _ in range(args.repeats):
            hits_p, hits_o = [], []
            t = time.perf_counter()
            for ours, theirs, Q, Ts in cases:
                hits_p += fn(theirs, Q, Ts)
            tp.append((time.perf_counter() - t) / n_queries * 1e6)
            t = time.perf_counter()
            for ours, theirs, Q, Ts in cases:
                hits_o += fn(ours, Q, Ts)
            to.append((time.perf_counter() - t) / n_queries * 1e6)
        hp = [h is not None for h in hits_p]
        ho = [h is not None for h in hits_o]
        dis = sum(a != b for a, b in zip(hp, ho))
        print(f"{label:44s} {statistics.median(tp):9.1f} {statistics.median(to):9.1f} "
              f"{sum(hp):10d} {sum(ho):10d} {dis:9d}")
    t = time.perf_counter()
    for ours, theirs, Q, Ts in cases:
        for q in Q[:50]:
            ours.clearance(q, 0.08)
    print(f"{'distance to the nearest pair (coal only)':44s} {'':9s} "
          f"{(time.perf_counter() - t) / (50 * args.scenes) * 1e6:9.1f}")


if __name__ == "__main__":
    main()
