"""Conformance suite for grasp stages."""

from __future__ import annotations

import numpy as np

from cell.core.blocks.catalog import get_block
from cell.core.data import Grasp, GraspRequest, PoseResult
from cell.core.geometry import make_transform
from cell.core.robot.gripper import STROKE
from cell.core.testing._util import median_seconds
from cell.core.testing.base import StageConformance, call_typed


class GraspConformance(StageConformance):
    """Checks for :class:`cell.core.stages.GraspPlanner` implementations, fed ground-truth
    poses of rendered scenes."""

    stage = "grasp"

    def _request(self, case) -> GraspRequest:  # type: ignore[no-untyped-def]
        return GraspRequest(case.observation, case.grounding, case.poses)

    def test_check_valid_grasps_on_scenes(self, stage_obj, scenes) -> None:
        for case in scenes.cases():
            req = self._request(case)
            g = stage_obj.plan_grasp(req)
            assert isinstance(g, Grasp)
            assert 0.0 <= g.width <= STROKE + 1e-9, f"width {g.width} m outside the 2F-140 stroke"
            w = req.world_poses
            assert np.allclose(g.T_world_tcp_place, w["T_world_assembly"] @ g.T_target_tcp, atol=1e-6), \
                "T_world_tcp_place must equal T_world_assembly · T_target_tcp"
            syms = get_block(case.target_type).symmetry_transforms(360)
            err = min(np.abs(w["T_world_target"] @ S @ g.T_target_tcp - g.T_world_tcp_grasp).max() for S in syms)
            assert err < 2e-3, ("T_world_tcp_grasp must equal T_world_target · S · T_target_tcp for a symmetry S "
                                f"of the target (off by {err:.4f})")
            assert np.linalg.norm(g.T_target_tcp[:3, 3]) < 0.1, "the TCP must be at the block (within 10 cm)"

    def test_check_unreachable_target_typed_error(self, stage_obj, scenes) -> None:
        case = scenes.first()
        far = make_transform(None, [0.0, 0.0, 8.0])  # 8 m in front of the camera
        poses = PoseResult(far, case.poses.T_cam_base, case.poses.T_cam_assembly)
        res, err = call_typed(lambda: stage_obj.plan_grasp(GraspRequest(case.observation, case.grounding, poses)))
        assert err is not None, "a target 8 m away must be refused with a typed error, not grasped"

    def test_check_deterministic(self, stage_obj, scenes) -> None:
        case = scenes.first()
        a = stage_obj.plan_grasp(self._request(case))
        b = stage_obj.plan_grasp(self._request(case))
        assert np.allclose(a.T_target_tcp, b.T_target_tcp) and a.width == b.width

    def test_check_latency(self, stage_obj, scenes, record_property) -> None:
        case = scenes.first()
        s = median_seconds(lambda: stage_obj.plan_grasp(self._request(case)))
        record_property("latency_ms", round(s * 1000, 2))
        assert s < 30.0
