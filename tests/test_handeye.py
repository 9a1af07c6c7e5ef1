"""Hand-eye calibration: the solver on synthetic poses, the config writer, and the whole
procedure through the simulated `pybullet` driver with a rendered ChArUco board — it must
recover a non-nominal simulated mount within 2 mm and 0.5°."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from cell.core.calibration.charuco import CharucoBoardSpec
from cell.core.calibration.config_write import write_hand_eye
from cell.core.calibration.handeye import METHODS, CalibrationError, solve_hand_eye, transform_error
from cell.core.cli.main import main
from cell.core.geometry import invert, make_transform, rot_axis_angle
from cell.core.robot.description import default_T_flange_cam

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def _true_mount() -> np.ndarray:
    """A mount off the nominal one by 2.5° and (4, −3, 6) mm."""
    X = default_T_flange_cam()
    X[:3, :3] = X[:3, :3] @ rot_axis_angle(np.array([0.3, 1.0, 0.2]), np.radians(2.5))
    X[:3, 3] += [0.004, -0.003, 0.006]
    return X


def test_solver_on_synthetic_views() -> None:
    rng = np.random.default_rng(1)
    X = _true_mount()
    T_base_board = make_transform(rot_axis_angle(np.array([1.0, 0, 0]), np.pi), [0.6, 0.0, 0.05])
    flanges, boards = [], []
    for _ in range(12):
        R = rot_axis_angle(rng.normal(size=3), rng.uniform(0.2, 0.6)) @ rot_axis_angle(np.array([0, 1.0, 0]), np.pi)
        F = make_transform(R, [0.55, 0.0, 0.45] + rng.normal(scale=0.05, size=3))
        C = invert(F @ X) @ T_base_board
        C[:3, 3] += rng.normal(scale=2e-4, size=3)  # 0.2 mm of board-pose noise
        flanges.append(F)
        boards.append(C)
    sol = solve_hand_eye(flanges, boards, CharucoBoardSpec().outer_corners())
    assert {m.method for m in sol.methods} == set(METHODS)
    assert sol.best.residual_mm == min(m.residual_mm for m in sol.methods if m.T_flange_cam is not None)
    dt, dr = transform_error(sol.best.T_flange_cam, X)
    assert dt < 1.0 and dr < 0.2 and sol.best.residual_mm < 1.0
    with pytest.raises(CalibrationError, match="at least 3"):
        solve_hand_eye(flanges[:2], boards[:2], CharucoBoardSpec().outer_corners())


def test_config_writer_keeps_the_file(tmp_path: Path) -> None:
    path = tmp_path / "cell.toml"
    path.write_text('plugins = ["iiwa"]\n\n[iiwa]\n# the arm\nhost = "127.0.0.1"\nhand_eye = [\n  1, 0, 0, 0,\n'
                    '  0, 1, 0, 0, 0, 0, 1, 0,\n  0, 0, 0, 1]\nport = 30200\n\n[other]\nx = 1\n')
    T = _true_mount()
    write_hand_eye(path, "iiwa", T, note="test")
    text = path.read_text()
    data = tomllib.loads(text)
    assert np.allclose(np.array(data["iiwa"]["hand_eye"]).reshape(4, 4), T)
    assert data["iiwa"]["port"] == 30200 and data["other"] == {"x": 1} and "# the arm" in text
    write_hand_eye(path, "iiwa", np.eye(4))  # again: replaces line and comment, no duplicates
    text = path.read_text()
    assert text.count("hand_eye =") == 1 and text.count("# hand_eye:") == 1
    write_hand_eye(path, "pybullet", T)  # a new section is appended
    assert np.allclose(np.array(tomllib.loads(path.read_text())["pybullet"]["hand_eye"]), T.reshape(-1))
    pp = tmp_path / "pyproject.toml"
    pp.write_text('[project]\nname = "x"\n\n[tool.cell]\nplugins = ["iiwa"]\n')
    write_hand_eye(pp, "iiwa", T)
    assert len(tomllib.loads(pp.read_text())["tool"]["cell"]["iiwa"]["hand_eye"]) == 16


def test_board_not_in_view_stops_before_moving() -> None:
    from cell.core.calibration.procedure import calibrate_hand_eye
    from cell.plugins.hardware.pybullet.driver import PyBulletDriver

    with PyBulletDriver() as drv:
        q0 = drv.joint_state().q
        with pytest.raises(CalibrationError, match="not in view"):
            calibrate_hand_eye(drv)
        assert np.allclose(drv.joint_state().q, q0, atol=1e-6)


def test_calibration_in_simulation_recovers_the_mount(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    X = _true_mount()
    cfg = tmp_path / "cell.toml"
    cfg.write_text('plugins = ["pybullet"]\n\n[pybullet]\n# true simulated mount\nhand_eye = ['
                   + ", ".join(repr(float(v)) for v in X.reshape(-1)) + "]\n")
    rc = main(["calibrate", "hand-eye", "--config", str(cfg), "--json", "--views", "10"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    print({k: out[k] for k in ("method", "residual_mm", "translation_error_mm", "rotation_error_deg", "n_views")})
    assert out["translation_error_mm"] < 2.0 and out["rotation_error_deg"] < 0.5
    assert out["method"] in METHODS and 0 < out["residual_mm"] < 2.0 and out["n_views"] >= 8
    assert {m["method"] for m in out["methods"]} == set(METHODS)
    written = np.array(tomllib.loads(cfg.read_text())["pybullet"]["hand_eye"]).reshape(4, 4)
    assert np.allclose(written, np.array(out["hand_eye"]).reshape(4, 4), atol=1e-8)
    dt, dr = transform_error(written, X)
    assert dt < 2.0 and dr < 0.5
