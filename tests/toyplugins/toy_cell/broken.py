"""Deliberately broken plugins, each failing one way."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cell.core.data import GroundedPhrase, GroundingResult, PoseResult
from cell.core.hookspecs import hookimpl

from toy_cell.stages import ToyGrounder, ToyPose


class _FactoryRaises:
    @hookimpl
    def cell_register_stages(self, registry):
        def factory(cfg):
            raise RuntimeError("weights file missing")
        registry.add("pose", "bad-factory", factory)


class NanPose(ToyPose):
    def estimate(self, observation, grounding, instruction):
        good = super().estimate(observation, grounding, instruction)
        T = np.array(good.T_cam_target)
        T[0, 3] = np.nan
        return PoseResult(T, good.T_cam_base, good.T_cam_assembly)


class SkewPose(ToyPose):
    def estimate(self, observation, grounding, instruction):
        good = super().estimate(observation, grounding, instruction)
        T = np.array(good.T_cam_base)
        T[:3, :3] *= 1.2
        return PoseResult(good.T_cam_target, T, good.T_cam_assembly)


class WrongType(ToyPose):
    def estimate(self, observation, grounding, instruction):
        return np.eye(4)


class OutsideBox(ToyGrounder):
    def ground(self, observation, instruction):
        good = super().ground(observation, instruction)
        far = GroundedPhrase([10, 10, observation.width + 50, 40], 0.5)
        return GroundingResult(far, good.base, good.image_size, instruction)


class TinyBox(ToyGrounder):
    """A 0.5 × 0.5 px target box: no block part is that small at any depth of the working range
    (the toy camera has fx = 150 px)."""

    def ground(self, observation, instruction):
        good = super().ground(observation, instruction)
        return GroundingResult(GroundedPhrase([20.0, 20.0, 20.5, 20.5], 0.9), good.base, good.image_size, instruction)


class WholeImageBox(ToyGrounder):
    def ground(self, observation, instruction):
        good = super().ground(observation, instruction)
        whole = GroundedPhrase([0, 0, observation.width, observation.height], 0.9)
        return GroundingResult(whole, good.base, good.image_size, instruction)


class FarPose(ToyPose):
    """The target 2.9 m in front of the camera."""

    def estimate(self, observation, grounding, instruction):
        p = super().estimate(observation, grounding, instruction)
        T = np.array(p.T_cam_target)
        T[:3, 3] *= 2.9 / T[2, 3]
        return PoseResult(T, p.T_cam_base, p.T_cam_assembly)


class BareRaise(ToyGrounder):
    def ground(self, observation, instruction):
        raise RuntimeError("index out of range somewhere")


@dataclass(frozen=True)
class StrictConfig:
    threshold: float = 0.5
    mode: str = "fast"


class Strict(ToyGrounder):
    config_cls = StrictConfig


class _Reg:
    def __init__(self, stage, name, factory, cfg=None):
        self.args = (stage, name, factory) + ((cfg,) if cfg else ())

    @hookimpl
    def cell_register_stages(self, registry):
        registry.add(*self.args)


class _BadHook:
    @hookimpl
    def cell_register_stages(self, registry, not_an_argument):
        pass


factory_raises = _FactoryRaises()
nan_pose = _Reg("pose", "nan-pose", NanPose)
skew_pose = _Reg("pose", "skew-pose", SkewPose)
wrong_type = _Reg("pose", "wrong-type", WrongType)
outside_box = _Reg("grounding", "outside-box", OutsideBox)
bare_raise = _Reg("grounding", "bare-raise", BareRaise)
tiny_box = _Reg("grounding", "tiny-box", TinyBox)
whole_image_box = _Reg("grounding", "whole-image-box", WholeImageBox)
far_pose = _Reg("pose", "far-pose", FarPose)
strict = _Reg("grounding", "strict", Strict, StrictConfig)
bad_hook = _BadHook()
