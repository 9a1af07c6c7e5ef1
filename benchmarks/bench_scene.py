"""Scene sampling + physics settling + one 640×480 RGB-D capture, per seed.

Prints the median, min and max wall time over N seeds (robot loaded once, outside the timing).
Usage: python benchmarks/bench_scene.py [--seeds 20]
"""

from __future__ import annotations

import argparse
import statistics
import time

import structlog

from cell.plugins.hardware.pybullet.camera import D435I_COLOR_640x480
from cell.plugins.hardware.pybullet.world import PyBulletWorld


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=20)
    args = ap.parse_args()
    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(30))
    world = PyBulletWorld(intrinsics=D435I_COLOR_640x480)
    times, render_times, blocks, attempts = [], [], [], []
    for seed in range(args.seeds):
        t0 = time.perf_counter()
        world.reset(seed)
        t1 = time.perf_counter()
        world.render()
        t2 = time.perf_counter()
        times.append(t2 - t0)
        render_times.append(t2 - t1)
        blocks.append(len(world.scene.spec.blocks))
        attempts.append(world.scene.spec.attempt + 1)
    world.close()
    print(f"scene sample + settle + capture over {args.seeds} seeds: median {statistics.median(times):.3f} s "
          f"(min {min(times):.3f}, max {max(times):.3f}); capture alone median {statistics.median(render_times):.3f} s")
    print(f"blocks per scene: mean {statistics.mean(blocks):.1f}; sampling attempts: mean {statistics.mean(attempts):.2f}")
    print("note: reset() already renders once to check visibility; the timed capture is the episode's own capture")


if __name__ == "__main__":
    main()
