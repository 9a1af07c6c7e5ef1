"""The simulator oracle's optional capabilities are declared on the contract (defaults: cannot),
not found by duck typing; the pybullet oracle provides them."""

from __future__ import annotations

from cell.core.oracle import SimOracle


class _Minimal(SimOracle):
    def reset(self, seed):  # type: ignore[no-untyped-def]
        raise AssertionError("not called")

    @property
    def task(self):  # type: ignore[no-untyped-def]
        raise AssertionError("not called")

    def true_grounding(self, observation_size):  # type: ignore[no-untyped-def]
        raise AssertionError("not called")

    def true_poses(self):  # type: ignore[no-untyped-def]
        raise AssertionError("not called")

    def verify(self):  # type: ignore[no-untyped-def]
        raise AssertionError("not called")


def test_a_minimal_oracle_declares_what_it_cannot_do() -> None:
    o = _Minimal()
    assert o.choose_target_type("peg") is False
    assert o.place_calibration_board(object()) is None and o.true_T_flange_cam() is None


def test_the_pybullet_oracle_chooses_the_target_type() -> None:
    from cell.plugins.hardware.pybullet.driver import PyBulletDriver
    from cell.plugins.hardware.pybullet.oracle import PyBulletOracle

    d = PyBulletDriver()
    d.setup()
    try:
        o = PyBulletOracle(d)
        assert o.choose_target_type("peg") is True
        for seed in (1, 2):
            task = o.reset(seed)
            assert d.world.scene.spec.block(task.target_id).type == "peg"
        assert o.true_T_flange_cam().shape == (4, 4)
    finally:
        d.close()
