"""The D435i sensor model reproduces the figures it is built from: depth RMS on a plane growing
with z² (0.93 mm at 0.5 m, 3.7 mm at 1 m), the occlusion shadow's width beside an edge of known
height, 1 mm units, the minimum range, about one pixel of registration error; and the colour
model keeps an image's content while adding its noise."""

from __future__ import annotations

import numpy as np
import pytest

from cell.core.errors import ValidationError
from cell.core.sensor import D435iColor, D435iModel, check_sensor, d435i_color, d435i_depth, \
    occlusion_shadow

K = (610.0, 610.0, 320.0, 240.0)


def _plane(z: float) -> np.ndarray:
    return np.full((480, 640), z, dtype=np.float32)


@pytest.mark.parametrize("z, rms_mm", [(0.5, 0.93), (1.0, 3.72)])
def test_depth_rms_on_a_plane_grows_with_z_squared(z: float, rms_mm: float) -> None:
    m = D435iModel(registration_px=0.0, dropout=0.0)
    assert m.depth_rms(z) * 1000 == pytest.approx(rms_mm, rel=0.01)
    errs = []
    for seed in range(4):
        out = d435i_depth(_plane(z), np.random.default_rng(seed), K, m)
        v = out > 0
        assert v.mean() > 0.99
        errs.append(out[v] - z)
    e = np.concatenate(errs)
    # 1 mm units add ≈ 0.29 mm RMS of quantisation on top of the disparity noise
    expected = np.hypot(m.depth_rms(z), 0.001 / np.sqrt(12))
    assert np.sqrt(np.mean(np.square(e))) == pytest.approx(expected, rel=0.15)
    assert abs(np.mean(e)) < 0.5 * expected
    assert np.allclose(np.round(out[v] / 0.001) * 0.001, out[v], atol=1e-6)  # 1 mm units


def test_the_noise_is_spatially_correlated() -> None:
    m = D435iModel(registration_px=0.0, dropout=0.0, correlated_fraction=0.5)
    out = d435i_depth(_plane(1.0), np.random.default_rng(1), K, m) - 1.0
    a, b = out[:, :-8].ravel(), out[:, 8:].ravel()  # pixels 8 apart
    assert np.corrcoef(a, b)[0, 1] > 0.25
    white = d435i_depth(_plane(1.0), np.random.default_rng(1), K, D435iModel(registration_px=0.0, dropout=0.0,
                                                                             correlated_fraction=0.0)) - 1.0
    assert abs(np.corrcoef(white[:, :-8].ravel(), white[:, 8:].ravel())[0, 1]) < 0.1


def test_the_shadow_beside_an_edge_is_as_wide_as_the_disparity_step() -> None:
    z_far, z_near = 0.60, 0.50
    depth = _plane(z_far)
    depth[:, 400:] = z_near  # a nearer surface on the right of the image
    shadow = occlusion_shadow(depth, 610.0, 0.05)
    width = 610.0 * 0.05 * (1 / z_near - 1 / z_far)   # 10.2 px
    cols = np.nonzero(shadow[240])[0]
    assert cols.max() == 399 and len(cols) == pytest.approx(width, abs=1.0)
    assert not shadow[:, 400:].any()                  # the near surface itself is seen
    out = d435i_depth(depth, np.random.default_rng(0), K, D435iModel(registration_px=0.0, dropout=0.0))
    assert (out[240, 390:400] == 0).mean() > 0.8      # the sensor's output has the hole


def test_minimum_range_grazing_and_dark_surfaces_give_no_depth() -> None:
    m = D435iModel(registration_px=0.0, dropout=0.0)
    assert (d435i_depth(_plane(0.25), np.random.default_rng(0), K, m) == 0).all()
    rgb = np.full((480, 640, 3), 120, np.uint8)
    rgb[:100] = 3
    out = d435i_depth(_plane(0.5), np.random.default_rng(0), K, m, rgb=rgb)
    assert (out[:100] == 0).all() and (out[150:] > 0).mean() > 0.99
    # a plane seen almost edge-on: depth rises steeply along x
    u = np.arange(640, dtype=np.float32)
    tilted = np.broadcast_to(0.4 + 0.02 * u, (480, 640)).astype(np.float32).copy()
    assert (d435i_depth(tilted, np.random.default_rng(0), K, m) == 0).mean() > 0.5


def test_registration_error_is_about_a_pixel() -> None:
    depth = _plane(0.6)
    depth[200:280, 300:380] = 0.5
    shifts = []
    for seed in range(40):
        out = d435i_depth(depth, np.random.default_rng(seed), K, D435iModel(sigma_subpixel=0.0, dropout=0.0))
        near = (out > 0) & (out < 0.55)
        ys, xs = np.nonzero(near)
        shifts.append(np.hypot(xs.max() - 379, ys.min() - 200))
    assert 0.4 < np.sqrt(np.mean(np.square(shifts))) < 2.0


def test_scale_zero_is_ideal_depth_in_millimetres_and_bad_input_is_typed() -> None:
    z = _plane(0.5123)
    out = d435i_depth(z, np.random.default_rng(0), K, D435iModel(scale=0.0))
    assert np.allclose(out, 0.512, atol=1e-6)
    with pytest.raises(ValidationError, match="H×W"):
        d435i_depth(np.zeros((4, 4, 3)), np.random.default_rng(0), K)
    with pytest.raises(ValidationError, match="unknown sensor"):
        check_sensor("kinect")
    assert check_sensor("d435i") == "d435i"


def test_colour_model_keeps_the_picture_and_adds_noise() -> None:
    rgb = np.zeros((480, 640, 3), np.uint8)
    rgb[:, :320] = (200, 40, 40)
    rgb[:, 320:] = (40, 40, 200)
    out = d435i_color(rgb, np.random.default_rng(0), D435iColor())
    assert out.shape == rgb.shape and out.dtype == np.uint8
    left, right = out[200:280, 100:200].reshape(-1, 3).mean(0), out[200:280, 440:540].reshape(-1, 3).mean(0)
    assert left[0] > 2 * left[2] and right[2] > 2 * right[0]      # colours survive
    assert out[200:280, 100:200, 0].std() > 1.0                    # noise added
    assert out[5, 5].mean() < out[240, 160].mean() * 1.05         # darker towards the corners


def test_the_driver_and_datagen_offer_the_sensor(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from cell.core.errors import ConfigError
    from cell.plugins.hardware.pybullet.driver import PyBulletConfig, PyBulletDriver
    from cell.plugins.hardware.pybullet.oracle import PyBulletOracle

    d = PyBulletDriver(PyBulletConfig(sensor="d435i"))
    d.setup()
    try:
        oracle = PyBulletOracle(d)
        oracle.reset(3)
        a, b = d.capture(), d.capture()
        ideal = d.world.render()
        assert (a.depth == 0).mean() > 0.005 and (ideal.depth == 0).mean() == 0.0
        v = (a.depth > 0) & (ideal.depth > 0.3)
        assert 3e-4 < np.median(np.abs(a.depth[v] - ideal.depth[v])) < 3e-3
        assert not np.array_equal(a.depth, b.depth)            # each capture draws new noise
        oracle.reset(3)
        assert np.array_equal(d.capture().depth, a.depth)      # the same scene repeats exactly
    finally:
        d.close()
    with pytest.raises(ConfigError, match="sensor"):
        PyBulletDriver(PyBulletConfig(sensor="kinect")).setup()
    from cell.plugins.hardware.pybullet.datagen.config import DatagenConfig
    with pytest.raises(ValidationError, match="sensor"):
        DatagenConfig(sensor="kinect")
