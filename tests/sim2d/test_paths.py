"""Fixed-spacing path kernels against their NumPy twins."""

import numpy as np
import pytest

from sim2d import paths


def _curve():
    t = np.linspace(0.0, np.pi, 40)
    return np.column_stack([20.0 * np.cos(t), 20.0 * np.sin(t)])


def test_resample_matches_twin():
    pts = _curve()
    buf, n = paths.resample(pts, 1.0, 64)
    ref, n_ref = paths.resample_np(pts, 1.0, 64)
    assert n == n_ref == 63
    np.testing.assert_allclose(buf[:n], ref, atol=1e-9)
    assert np.isnan(buf[n:]).all()


def test_resample_from_offset_and_cut():
    pts = _curve()
    buf, n = paths.resample(pts, 0.5, 200, s0=3.2, max_length=20.0)
    ref, n_ref = paths.resample_np(pts, 0.5, 200, s0=3.2, max_length=20.0)
    assert n == n_ref == 41
    np.testing.assert_allclose(buf[:n], ref, atol=1e-9)


def test_too_short_gives_nothing():
    assert paths.resample([[0, 0], [0.5, 0]], 1.0, 8)[1] == 0
    with pytest.raises(ValueError):
        paths.resample([[0, 0], [1, 0]], 0.0, 8)


def test_point_and_project_match_twins():
    buf, n = paths.resample(_curve(), 1.0, 64)
    rng = np.random.default_rng(0)
    for s in rng.uniform(-2.0, 70.0, 50):
        x, y, h = paths.path_point(buf, n, 1.0, s)
        xr, yr, hr = paths.path_point_np(buf, n, 1.0, np.array([s]))
        assert (x, y, h) == pytest.approx((xr[0], yr[0], hr[0]), abs=1e-12)
    for s in rng.uniform(1.0, 60.0, 50):
        x, y, h = paths.path_point(buf, n, 1.0, s)
        px, py = x - 0.7 * np.sin(h), y + 0.7 * np.cos(h)   # 0.7 m to the left
        got = paths.path_project(buf, n, 1.0, px, py, s + 1.5, 3.0, 3.0)
        ref = paths.path_project_np(buf, n, 1.0, px, py)
        assert got == pytest.approx(ref, abs=1e-9)
        assert got[0] == pytest.approx(s, abs=0.05) and got[1] == pytest.approx(0.7, abs=0.01)


def test_pursuit_velocity_points_ahead():
    buf, n = paths.resample([[0, 0], [50, 0]], 1.0, 64)
    vx, vy = paths.pursuit_velocity(buf, n, 1.0, 10.0, 10.0, 2.0, 4.0, 3.0)
    assert np.hypot(vx, vy) == pytest.approx(3.0)
    assert vx > 0 and vy < 0
