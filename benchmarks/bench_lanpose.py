"""Latency of LanPose for one instruction: both branches (target ROI + base ROI through the
direct branch, the base ROI's geometric maps + the instruction's token features through the
language branch), including ROI cropping and the text encoder (its per-text cache disabled),
median over N runs on this CPU. Also: both branches with the text encoder and ROI crops but
without the depth steps (``median_ms_branches_with_text``, the paper's 36 ms figure); the same with the instruction already encoded by the
grounding stage (``median_ms_text_shared``: the pose stage's cost inside ``cell run``, where
both stages share one MiniLM and its cache), and the network alone.

    python benchmarks/bench_lanpose.py [--weights FILE] [--runs 50] [--threads 2]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--weights", default="", help="weights (default: the shipped ones)")
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0 = torch default)")
    ap.add_argument("--seed", type=int, default=3, help="cell scene seed of the image")
    args = ap.parse_args()
    import torch
    from cell.core.data import Camera, GroundedPhrase, GroundingResult, Observation
    from cell.plugins.pose.lanpose.config import LanPoseConfig
    from cell.plugins.pose.lanpose.estimator import LanPoseEstimator
    from cell.plugins.hardware.pybullet.camera import D435I_COLOR_640x480
    from cell.plugins.hardware.pybullet.world import PyBulletWorld

    if args.threads:
        torch.set_num_threads(args.threads)
    world = PyBulletWorld(intrinsics=D435I_COLOR_640x480)
    try:
        world.reset(args.seed)
        rgbd = world.render()
        K = world.intrinsics
    finally:
        world.close()
    obs = Observation(rgb=rgbd.rgb, camera=Camera(K, np.eye(4)), depth=rgbd.depth)
    instruction = "insert the yellow peg into the blue block with the hole"
    g = GroundingResult(GroundedPhrase(np.array([250.0, 200, 310, 260]), 1.0, "the yellow peg"),
                        GroundedPhrase(np.array([330.0, 210, 420, 300]), 1.0, "the blue block with the hole"),
                        image_size=(obs.width, obs.height), instruction=instruction)
    est = LanPoseEstimator(LanPoseConfig(weights=args.weights))
    est.setup()
    est.encoder.config = type(est.encoder.config)(model=est.encoder.config.model, max_tokens=est.encoder.config.max_tokens,
                                                   cache_size=0)
    est.encoder._cache.clear()
    for _ in range(5):
        est.estimate(obs, g, instruction)
    times, net = [], []
    for i in range(args.runs):
        text = f"{instruction} {'now' if i % 2 else 'please'}"  # defeat the text cache
        est.encoder._cache.clear()
        t0 = time.perf_counter()
        est.estimate(obs, g, text)
        times.append(time.perf_counter() - t0)
    # in the pipeline: the grounding stage (mdetr, same language model) already encoded the
    # instruction, and encoders of one process share their cache
    shared = []
    est.encoder.config = type(est.encoder.config)(model=est.encoder.config.model, max_tokens=est.encoder.config.max_tokens)
    for i in range(args.runs):
        text = f"{instruction} {i}"
        est.encoder.encode([text])  # what the grounder did
        t0 = time.perf_counter()
        est.estimate(obs, g, text)
        shared.append(time.perf_counter() - t0)
    # network only (both branches, text features precomputed)
    from cell.plugins.pose.lanpose.inference import predict, prepare_rois
    x, rois = prepare_rois(obs.rgb, [g.target.box_xyxy, g.base.box_xyxy], est.model.cfg.input_res)
    Kt = torch.from_numpy(K.K).float()[None].expand(2, 3, 3)
    size = torch.tensor([[obs.width, obs.height]], dtype=torch.float32).expand(2, 2)
    tf = est.encoder.encode([instruction])
    for _ in range(args.runs):
        t0 = time.perf_counter()
        predict(est.model, x, rois, Kt, size, tf.features, tf.mask, base_index=1)
        net.append(time.perf_counter() - t0)
    # the paper's figure: both branches for one instruction, text encoding and ROI crops included
    # (no depth refinement, support plane or snapping)
    branches = []
    est.encoder.config = type(est.encoder.config)(model=est.encoder.config.model, max_tokens=est.encoder.config.max_tokens,
                                                   cache_size=0)
    for i in range(args.runs):
        est.encoder._cache.clear()
        t0 = time.perf_counter()
        xb, rb = prepare_rois(obs.rgb, [g.target.box_xyxy, g.base.box_xyxy], est.model.cfg.input_res)
        tfb = est.encoder.encode([f"{instruction} {i}"])
        predict(est.model, xb, rb, Kt, size, tfb.features, tfb.mask, base_index=1)
        branches.append(time.perf_counter() - t0)
    res = {"runs": args.runs, "threads": torch.get_num_threads(),
           "median_ms_branches_with_text": round(1000 * float(np.median(branches)), 2),
           "median_ms_total": round(1000 * float(np.median(times)), 2),
           "p90_ms_total": round(1000 * float(np.percentile(times, 90)), 2),
           "median_ms_text_shared": round(1000 * float(np.median(shared)), 2),
           "median_ms_network": round(1000 * float(np.median(net)), 2),
           "refine": args.refine, "target_ms": 36.0}
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
