"""Conformance suite for grasp stages."""

from __future__ import annotations

import numpy as np

from cell.core.blocks.catalog import get_block
from cell.core.data import Camera, Grasp, GraspRequest, Observation, PoseResult
from cell.core.geometry import make_transform
from cell.core.robot.gripper import STROKE
from cell.core.testing._util import median_seconds
from cell.core.testing.base import StageConformance, call_typed
from cell.core.testing.grounding import METAMORPHIC_FLOOR


class GraspConformance(StageConformance):
    """Checks for :class:`cell.core.stages.GraspPlanner` implementations, fed ground-truth
    poses of rendered scenes: the grasp lies within the gripper's stroke, at the block and not
    below its support; it is refused for an unreachable block; and it turns with the scene (a
    metamorphic check, :data:`~cell.core.testing.grounding.METAMORPHIC_FLOOR` of the cases)."""

    stage = "grasp"

    def _request(self, case) -> GraspRequest:  # type: ignore[no-untyped-def]
        return GraspRequest(case.observation, case.grounding, case.poses)

    def test_check_valid_grasps_on_scenes(self, stage_obj, scenes, record_property) -> None:
        cases = list(scenes.cases())
        record_property("scenes", len(cases))
        for case in cases:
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

    def test_check_grasp_clear_of_the_support(self, stage_obj, scenes) -> None:
        """The TCP of the grasp is not below the surface the target stands on (the lowest point
        of the target's mesh in the world)."""
        for case in scenes.cases():
            req = self._request(case)
            g = stage_obj.plan_grasp(req)
            T = req.world_poses["T_world_target"]
            v = get_block(case.target_type).mesh.vertices
            support_z = float((v @ T[:3, :3].T + T[:3, 3])[:, 2].min())
            z = float(g.T_world_tcp_grasp[2, 3])
            assert z >= support_z - 1e-3, f"the grasp TCP is {1000 * (support_z - z):.1f} mm below the support surface"

    def test_check_grasp_turns_with_the_scene(self, stage_obj, scenes, record_property) -> None:
        """The whole scene turned by ±15° about the vertical through the target → the grasp, in
        the target's frame, stays the same (up to the target's symmetries): within 5 mm and 10°."""
        from cell.core.geometry import rot_z, rotation_angle

        compared, same = 0, 0
        for case in scenes.cases():
            req = self._request(case)
            g = stage_obj.plan_grasp(req)
            syms = get_block(case.target_type).symmetry_transforms(72)
            p = req.world_poses["T_world_target"][:3, 3]
            for angle in (np.radians(15.0), -np.radians(15.0)):
                turn = make_transform(rot_z(angle), p - rot_z(angle) @ p)
                cam = case.observation.camera
                obs = Observation(rgb=case.observation.rgb, camera=Camera(cam.intrinsics, turn @ cam.T_world_cam),
                                  depth=case.observation.depth)
                res, err = call_typed(lambda: stage_obj.plan_grasp(GraspRequest(obs, case.grounding, case.poses)))
                if res is None:
                    continue
                compared += 1
                best = min((float(np.linalg.norm((S @ g.T_target_tcp)[:3, 3] - res.T_target_tcp[:3, 3])),
                            rotation_angle((S @ g.T_target_tcp)[:3, :3].T @ res.T_target_tcp[:3, :3])) for S in syms)
                same += int(best[0] < 5e-3 and best[1] < np.radians(10.0))
        record_property("turned_same", f"{same}/{compared}")
        assert compared, "no grasp was planned for the turned scenes"
        assert same / compared >= METAMORPHIC_FLOOR, (
            f"turning the scene about the vertical changed the grasp on the block in {compared - same} of {compared} cases")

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
