"""Calibration: scale stick, homography, undistortion, degenerate inputs."""
import logging

import cv2
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from pipeline.calibration import calibration_from_meta
from pipeline.errors import PipelineError

K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
D = np.array([-0.3, 0.1, 0.001, -0.0005, 0.0])


def _meta(img, world, **extra):
    return {"calibration": {"image_points": np.asarray(img).tolist(),
                            "world_points": np.asarray(world).tolist(), **extra}}


def test_scale_stick_top_down():
    c = calibration_from_meta(_meta([[100, 400], [500, 400]], [[0, 0], [2, 0]]))
    assert c.kind == "scale_stick"
    x, y = c.image_to_world([100, 500, 300, 100], [400, 400, 400, 300])
    np.testing.assert_allclose(x, [0, 2, 1, 0], atol=1e-12)
    np.testing.assert_allclose(y, [0, 0, 0, 0.5], atol=1e-12)   # y up: image v down
    assert c.m_per_px == pytest.approx(0.005)
    assert c.residual_px == pytest.approx(0, abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(st.floats(-0.3, 0.3), st.floats(0.5, 3.0), st.floats(-5e-4, 5e-4), st.floats(-5e-4, 5e-4))
def test_homography_recovers_known_points(angle, scale, p1, p2):
    c, s = np.cos(angle), np.sin(angle)
    H_true = np.array([[scale * c / 400, -scale * s / 400, -0.5],
                       [scale * s / 400, -scale * c / 400, 1.0], [p1, p2, 1.0]])
    grid = np.array([[u, v] for u in (50, 320, 600) for v in (40, 240, 440)], float)
    world = cv2.perspectiveTransform(grid.reshape(-1, 1, 2), H_true).reshape(-1, 2)
    cal = calibration_from_meta(_meta(grid, world))
    assert cal.kind == "homography"
    test = np.array([[123.4, 321.0], [500.5, 77.7]])
    want = cv2.perspectiveTransform(test.reshape(-1, 1, 2), H_true).reshape(-1, 2)
    got = np.column_stack(cal.image_to_world(test[:, 0], test[:, 1]))
    np.testing.assert_allclose(got, want, atol=1e-6 * max(1.0, np.abs(want).max()))
    assert cal.residual_px < 1e-4


def test_least_squares_homography_with_noise_reports_residual(caplog):
    rng = np.random.default_rng(1)
    world = np.array([[x, y] for x in (0, 1, 2) for y in (0, 1)], float)
    img = world * 200 + [100, 50] + rng.normal(0, 0.5, world.shape)
    with caplog.at_level(logging.INFO, logger="slipstudy"):
        cal = calibration_from_meta(_meta(img, world))
    assert 0.05 < cal.residual_px < 1.5
    assert cal.residual_m == pytest.approx(cal.residual_px / 200, rel=0.3)
    assert "residual" in caplog.text


def test_undistortion_round_trip():
    world = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]], float)
    # a top-down camera: ideal image = affine of the plane, then distorted by the lens
    ideal = world * 300 + [170, 90]
    norm = np.column_stack([(ideal[:, 0] - K[0, 2]) / K[0, 0], (ideal[:, 1] - K[1, 2]) / K[1, 1],
                            np.ones(len(ideal))])
    raw, _ = cv2.projectPoints(norm, np.zeros(3), np.zeros(3), K, D)
    raw = raw.reshape(-1, 2)
    cal = calibration_from_meta(_meta(raw, world, camera_matrix=K.tolist(),
                                      dist_coeffs=D.tolist()))
    x, y = cal.image_to_world(raw[:, 0], raw[:, 1])
    np.testing.assert_allclose(np.column_stack([x, y]), world, atol=1e-7)
    u, v = cal.world_to_image(world[:, 0], world[:, 1])
    np.testing.assert_allclose(np.column_stack([u, v]), raw, atol=1e-5)
    # a held-out point: exact with the lens model, off by millimetres without it
    probe_w = np.array([[0.1, 0.9]])
    pi = probe_w * 300 + [170, 90]
    pn = np.array([[(pi[0, 0] - K[0, 2]) / K[0, 0], (pi[0, 1] - K[1, 2]) / K[1, 1], 1.0]])
    pr, _ = cv2.projectPoints(pn, np.zeros(3), np.zeros(3), K, D)
    pr = pr.reshape(-1, 2)
    assert np.hypot(*(np.ravel(cal.image_to_world(pr[:, 0], pr[:, 1])) - probe_w[0])) < 1e-7
    plain = calibration_from_meta(_meta(raw, world))
    assert np.hypot(*(np.ravel(plain.image_to_world(pr[:, 0], pr[:, 1])) - probe_w[0])) > 1e-3


def test_iterated_undistortion_against_opencvs_default_on_the_example_lens():
    """docs/tracking.md: cv2.undistortPoints' default 5 iterations leave a few hundredths of a pixel
    on occluded_distorted's strong lens (k1 -0.28) within the image; the calibration's iteration to
    1e-10 leaves none (ideal pixels on a grid over the image -> raw -> ideal)."""
    import yaml

    from tests.conftest import REPO

    meta = yaml.safe_load((REPO / "raw" / "occluded_distorted" / "drive.yaml").read_text())
    cam, dist = np.array(meta["calibration"]["camera_matrix"], float), np.array(meta["calibration"]["dist_coeffs"], float)
    uu, vv = np.meshgrid(np.linspace(0, 640, 9), np.linspace(0, 480, 7))
    ideal = np.column_stack([uu.ravel(), vv.ravel()])
    rays = cv2.undistortPoints(ideal.reshape(-1, 1, 2), cam, None)[:, 0, :]
    raw, _ = cv2.projectPoints(np.column_stack([rays, np.ones(len(rays))]), np.zeros(3), np.zeros(3), cam, dist)
    default = cv2.undistortPoints(raw, cam, dist, P=cam)[:, 0, :]
    cal = calibration_from_meta(meta)
    ours = np.column_stack(cal.undistort(raw[:, 0, 0], raw[:, 0, 1]))
    err_default_px = np.hypot(*(default - ideal).T).max()
    print(f"undistortion: OpenCV's default leaves {err_default_px:.3f} px, ours {np.hypot(*(ours - ideal).T).max():.1e} px")
    # measured 0.072 px ("a few hundredths"): the bounds are half and twice that
    assert 0.036 < err_default_px < 0.15
    assert np.hypot(*(ours - ideal).T).max() < 1e-8


@pytest.mark.parametrize("img, world, key", [
    ([[0, 0], [10, 10], [20, 20], [30, 30]], [[0, 0], [1, 0], [1, 1], [0, 1]], "calibration.image_points"),
    ([[0, 0], [100, 0], [200, 0], [50, 80]], [[0, 0], [1, 0], [1, 1], [0, 1]], "calibration.image_points"),
    ([[5, 5], [5.2, 5.1]], [[0, 0], [1, 0]], "calibration.image_points"),
    ([[0, 0], [100, 0], [0, 100]], [[0, 0], [1, 0], [0, 1]], "calibration.image_points"),
    ([[0, 0], [100, 0], [100, 100], [0, 100]], [[0, 0], [1, 0], [2, 0], [3, 0]], "calibration.world_points"),
    ([[0, 0], [100, 0]], [[0, 0], [1, 0], [2, 0]], "calibration.world_points"),
])
def test_degenerate_calibrations_raise(img, world, key):
    with pytest.raises(PipelineError) as exc:
        calibration_from_meta(_meta(img, world), drive="d1", file="drive.yaml")
    assert exc.value.key == key
    assert "drive.yaml" in str(exc.value)


def test_lens_needs_both_matrices():
    with pytest.raises(PipelineError):
        calibration_from_meta(_meta([[0, 0], [100, 0]], [[0, 0], [1, 0]],
                                    camera_matrix=K.tolist()))


def _grid_meta(noise_px=0.0, bad=None, offset_px=(0.0, 0.0)):
    """3 x 3 points of a tilted view (a known homography) with one point optionally moved."""
    H = np.array([[120.0, 15.0, 200.0], [5.0, -60.0, 400.0], [0.01, 0.08, 1.0]])
    world = np.array([[x, y] for y in (0.0, 1.0, 2.0) for x in (0.0, 1.0, 2.0)])
    q = np.c_[world, np.ones(len(world))] @ H.T
    img = q[:, :2] / q[:, 2:] + np.random.default_rng(3).normal(0, noise_px, (len(world), 2))
    if bad is not None:
        img[bad] += offset_px
    return {"calibration": {"image_points": img.tolist(), "world_points": world.tolist()}}


def test_leave_one_out_names_the_point_clicked_wrong():
    """Each point against the homography of the others: a point clicked 4 px off stands out
    (its own fit spreads it over the residuals of all)."""
    good = calibration_from_meta(_grid_meta(noise_px=0.3))
    assert len(good.loo_px) == 9 and max(good.loo_px) < 2.0
    c = calibration_from_meta(_grid_meta(noise_px=0.3, bad=4, offset_px=(4.0, -2.0)))
    assert int(np.argmax(c.loo_px)) == 4
    assert max(c.loo_px) > 3.0 > sorted(c.loo_px)[-2]
    assert c.residual_px < max(c.loo_px)


def test_fewer_than_5_points_have_no_leave_one_out():
    meta = _grid_meta()
    meta["calibration"]["image_points"] = meta["calibration"]["image_points"][:4:]
    meta["calibration"]["world_points"] = [[0, 0], [1, 0], [2, 0.5], [0, 2]]
    meta["calibration"]["image_points"] = [[0, 0], [100, 0], [200, 40], [0, 180]]
    assert calibration_from_meta(meta).loo_px is None


def test_points_on_a_line_are_named():
    meta = {"calibration": {"image_points": [[0, 0], [100, 0], [50, 0.01], [0, 100]],
                            "world_points": [[0, 0], [1, 0], [0.5, 0.5], [0, 1]]}}
    with pytest.raises(PipelineError, match=r"points 1, 2, 3 \(counting from 1\) lie on one line"):
        calibration_from_meta(meta)
    meta = {"calibration": {"image_points": [[0, 0], [100, 0], [60, 50], [0, 100]],
                            "world_points": [[0, 0], [1, 0], [2, 0], [0, 1]]}}
    with pytest.raises(PipelineError, match=r"world points are collinear \(points 1, 2, 3") as err:
        calibration_from_meta(meta)
    assert err.value.key == "calibration.world_points"
