"""Plugin objects (entry-point targets) for the toy stages."""

from __future__ import annotations

from cell.core.hookspecs import hookimpl

from toy_cell.stages import ToyDriver, ToyDriverConfig, ToyGrasp, ToyGrounder, ToyMotion, ToyOracle, ToyPose


class DriverPlugin:
    @hookimpl
    def cell_register_stages(self, registry):
        registry.add("driver", "toy-driver", ToyDriver, ToyDriverConfig)

    @hookimpl
    def cell_make_oracle(self, driver):
        return ToyOracle(driver) if isinstance(driver, ToyDriver) else None


class GroundingPlugin:
    @hookimpl
    def cell_register_stages(self, registry):
        registry.add("grounding", "toy-grounding", ToyGrounder)


class PosePlugin:
    @hookimpl
    def cell_register_stages(self, registry):
        registry.add("pose", "toy-pose", ToyPose)


class MotionPlugin:
    @hookimpl
    def cell_register_stages(self, registry):
        registry.add("grasp", "toy-motion", ToyGrasp)
        registry.add("motion", "toy-motion", ToyMotion)


class RecorderPlugin:
    """Records every lifecycle event it sees (for tests of the hooks)."""

    def __init__(self) -> None:
        self.events: list[tuple] = []

    @hookimpl
    def cell_before_episode(self, episode):
        self.events.append(("before_episode", episode.seed))

    @hookimpl
    def cell_after_episode(self, episode, result):
        self.events.append(("after_episode", result.success))

    @hookimpl
    def cell_before_stage(self, step, plugin):
        self.events.append(("before", step, plugin))

    @hookimpl
    def cell_after_stage(self, step, outputs, duration_s):
        self.events.append(("after", step, type(outputs).__name__, duration_s >= 0))

    @hookimpl
    def cell_on_stage_error(self, step, error):
        self.events.append(("error", step, type(error).__name__))


driver = DriverPlugin()
grounding = GroundingPlugin()
pose = PosePlugin()
motion = MotionPlugin()
recorder = RecorderPlugin()
