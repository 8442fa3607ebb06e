"""Pixels to metres in the marker's plane (``drive.yaml`` ``calibration``).

1. *Undistort* (when ``camera_matrix`` and ``dist_coeffs`` are given): raw pixels go to the
   ideal pinhole image with ``cv2.undistortPoints`` (iterated to 1e-10, not OpenCV's default
   of 5 iterations, which leaves ~0.1 px on strong lenses), re-projected with the same matrix.
2. *Map to the plane*:
   - 2 points: a scale stick for a camera looking straight down (Tracker's calibration stick):
     a similarity (scale, rotation, translation; mirrored when the world axes are) that sends
     the stick's two image points onto its two world points;
   - >= 4 points: a plane-to-plane homography, least squares over all points
     (``cv2.findHomography`` method 0), for an oblique camera.
3. The *residual* of the calibration points (reprojected world error, in m, and the image
   error of the world points mapped back, in px) is kept and logged, RMS over the points.

Degenerate point sets (coincident, collinear for a homography) raise
:class:`~pipeline.errors.PipelineError` naming ``calibration.image_points``.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from pipeline.errors import PipelineError

log = logging.getLogger("slipstudy.calibration")

_UNDISTORT_CRITERIA = (3, 100, 1e-10)  # cv2.TERM_CRITERIA_COUNT | EPS, iterations, epsilon


@dataclass(frozen=True)
class Calibration:
    """An image-to-plane mapping.

    Attributes
    ----------
    H : ndarray, shape (3, 3)
        Ideal (undistorted) pixel -> world metres, homogeneous.
    camera_matrix : ndarray (3, 3) or None
    dist_coeffs : ndarray (k,) or None
    kind : str
        ``scale_stick`` or ``homography``.
    residual_px : float
        RMS image distance between the calibration image points and their world points mapped
        back into the (raw) image, px.
    residual_m : float
        RMS world distance between the calibration world points and their image points mapped
        to the plane, m.
    """

    H: np.ndarray
    camera_matrix: np.ndarray | None
    dist_coeffs: np.ndarray | None
    kind: str
    residual_px: float = 0.0
    residual_m: float = 0.0
    loo_px: tuple[float, ...] | None = None   # leave-one-out error of each point (>= 5 points)

    centre_px: tuple[float, float] = (0.0, 0.0)
    camera: dict | None = None     # the solved camera (tags on the floor): pose, focal, error

    @property
    def m_per_px(self) -> float:
        """Local scale at the centre of the calibration points (ideal image), metres per pixel
        (square root of the mapping's Jacobian determinant there)."""
        u0, v0 = self.centre_px
        h = 0.5
        xu = np.array(_apply_h(self.H, np.array([u0 - h, u0 + h, u0, u0]),
                               np.array([v0, v0, v0 - h, v0 + h])))
        J = np.array([[xu[0, 1] - xu[0, 0], xu[0, 3] - xu[0, 2]],
                      [xu[1, 1] - xu[1, 0], xu[1, 3] - xu[1, 2]]]) / (2 * h)
        return float(np.sqrt(abs(np.linalg.det(J))))

    def undistort(self, u_px, v_px) -> tuple[np.ndarray, np.ndarray]:
        """Raw pixels -> ideal pixels (same camera matrix); identity without a lens model."""
        u = np.asarray(u_px, float)
        v = np.asarray(v_px, float)
        if self.camera_matrix is None or self.dist_coeffs is None:
            return u, v
        import cv2

        shape = u.shape
        ok = np.isfinite(u) & np.isfinite(v)
        uu, vv = np.full(shape, np.nan), np.full(shape, np.nan)
        if ok.any():
            pts = np.column_stack([u[ok], v[ok]]).reshape(-1, 1, 2)
            und = cv2.undistortPoints(pts, self.camera_matrix, self.dist_coeffs,
                                      P=self.camera_matrix, criteria=_UNDISTORT_CRITERIA)
            uu[ok], vv[ok] = und[:, 0, 0], und[:, 0, 1]
        return uu, vv

    def distort(self, u_px, v_px) -> tuple[np.ndarray, np.ndarray]:
        """Ideal pixels -> raw pixels (``cv2.projectPoints``); identity without a lens model."""
        u = np.asarray(u_px, float)
        v = np.asarray(v_px, float)
        if self.camera_matrix is None or self.dist_coeffs is None:
            return u, v
        import cv2

        K = self.camera_matrix
        obj = np.column_stack([(u.ravel() - K[0, 2]) / K[0, 0], (v.ravel() - K[1, 2]) / K[1, 1],
                               np.ones(u.size)])
        p, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), K, self.dist_coeffs)
        return p[:, 0, 0].reshape(u.shape), p[:, 0, 1].reshape(v.shape)

    def image_to_world(self, u_px, v_px) -> tuple[np.ndarray, np.ndarray]:
        """Raw image pixels -> world metres in the marker's plane.

        Parameters
        ----------
        u_px, v_px : array_like, shape (n,)
            Pixel coordinates (OpenCV convention: pixel centres at integers). NaN stays NaN.

        Returns
        -------
        x_m, y_m : ndarray, shape (n,)
        """
        u, v = self.undistort(u_px, v_px)
        return _apply_h(self.H, u, v)

    def world_to_image(self, x_m, y_m) -> tuple[np.ndarray, np.ndarray]:
        """World metres -> raw image pixels (the inverse of :meth:`image_to_world`)."""
        u, v = _apply_h(np.linalg.inv(self.H), np.asarray(x_m, float), np.asarray(y_m, float))
        return self.distort(u, v)


def _apply_h(H: np.ndarray, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    u = np.asarray(u, float)
    v = np.asarray(v, float)
    w = H[2, 0] * u + H[2, 1] * v + H[2, 2]
    return (H[0, 0] * u + H[0, 1] * v + H[0, 2]) / w, (H[1, 0] * u + H[1, 1] * v + H[1, 2]) / w


def _similarity_from_stick(img: np.ndarray, world: np.ndarray) -> np.ndarray:
    """The similarity (possibly mirrored) taking 2 image points onto 2 world points, (3, 3).

    A top-down camera sees the plane with image v pointing down; world axes are usually
    right-handed with y up, which is a mirror image. The stick alone cannot tell, so the
    mirror is chosen as the usual case: world y up when image v is down (``det < 0``), as in
    Tracker's default coordinate system.
    """
    # complex numbers: z_world = a * conj(z_img) + b  (mirrored similarity)
    zi0, zi1 = complex(*img[0]), complex(*img[1])
    zw0, zw1 = complex(*world[0]), complex(*world[1])
    a = (zw1 - zw0) / (zi1 - zi0).conjugate()
    b = zw0 - a * zi0.conjugate()
    # x + i y = a (u - i v) + b
    return np.array([[a.real, a.imag, b.real],
                     [a.imag, -a.real, b.imag],
                     [0.0, 0.0, 1.0]])


def _collinear(points: np.ndarray, tol: float) -> bool:
    centred = points - points.mean(axis=0)
    s = np.linalg.svd(centred, compute_uv=False)
    return s[-1] <= tol * max(s[0], 1e-12)


def _calibration_from_tags(meta: dict, *, drive, file, video) -> Calibration:
    """``calibration.aruco``: the floor tags in the drive's video (:mod:`pipeline.calibration_tags`)."""
    from pathlib import Path

    from pipeline.calibration_tags import floor_tag_calibration

    cal = meta["calibration"]
    height = (meta.get("marker") or {}).get("height_m")
    if height is None:
        raise PipelineError("calibration.aruco (tags on the floor) needs marker.height_m, the "
                            "height of the marker's plane above the floor (m)", drive=drive,
                            file=file, key="marker.height_m")
    if video is None:
        if file is None:
            raise PipelineError("calibration.aruco needs the drive's video to find the floor tags",
                                drive=drive, key="calibration.aruco")
        folder = Path(file).parent
        found = sorted(p for p in folder.iterdir() if p.stem == "video")
        if not found:
            raise PipelineError(f"calibration.aruco needs the drive's video; none in {folder}",
                                drive=drive, file=file, key="calibration.aruco")
        video = found[0]
    frame = int(cal["aruco"].get("frame", 0))
    gray = _frame_gray(video, frame, fps=(meta.get("video") or {}).get("fps"))
    if gray is None:
        raise PipelineError(f"calibration.aruco.frame {frame} is not in the video", drive=drive,
                            file=file, key="calibration.aruco.frame")
    return floor_tag_calibration(gray, cal["aruco"], float(height),
                                 camera_matrix=cal.get("camera_matrix"),
                                 dist_coeffs=cal.get("dist_coeffs"), drive=drive, file=file)


def _frame_gray(video, frame: int, fps=None):
    import cv2

    from pipeline.video import iter_frames

    for i, _, bgr in iter_frames(video, fps):
        if i == frame:
            return bgr if bgr.ndim == 2 else cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    return None


def _points_on_a_line(points: np.ndarray) -> str:
    """Which points (counting from 1) lie on one line, for the message."""
    from itertools import combinations

    n = len(points)
    for k in range(n, 2, -1):
        for idx in combinations(range(n), k):
            if _collinear(points[list(idx)], 1e-3):
                return f"points {', '.join(str(i + 1) for i in idx)} (counting from 1) lie on one line"
    return "they coincide"


def leave_one_out_px(ideal: np.ndarray, world: np.ndarray, calibration: Calibration) -> tuple[float, ...]:
    """For each calibration point, the image distance (raw px) between it and its world point
    mapped back by the homography of the *other* points: a point clicked or measured wrong
    stands out (its own fit hides it among the residuals)."""
    import cv2

    out = []
    for k in range(len(ideal)):
        keep = np.arange(len(ideal)) != k
        H, _ = cv2.findHomography(ideal[keep].reshape(-1, 1, 2), world[keep].reshape(-1, 1, 2), 0)
        if H is None or not np.all(np.isfinite(H)):
            out.append(float("nan"))
            continue
        u, v = _apply_h(np.linalg.inv(H), np.array([world[k, 0]]), np.array([world[k, 1]]))
        u, v = calibration.distort(u, v)
        ur, vr = calibration.distort(np.array([ideal[k, 0]]), np.array([ideal[k, 1]]))
        out.append(float(np.hypot(u[0] - ur[0], v[0] - vr[0])))
    return tuple(out)


def calibration_from_meta(meta: dict, *, drive: str | None = None, file=None,
                          video=None) -> Calibration:
    """Build the image-to-plane mapping from a drive's metadata.

    Parameters
    ----------
    meta : dict
        ``drive.yaml`` contents; uses ``calibration.image_points`` (px), ``world_points`` (m),
        optional ``camera_matrix`` (3x3) and ``dist_coeffs``; or ``calibration.aruco`` (tags on
        the floor, found in the video: ``video``, or the drive folder's ``video.*`` next to
        ``file``) with ``marker.height_m``.

    Returns
    -------
    Calibration

    Raises
    ------
    PipelineError
        For a missing section, unequal point counts, 3 points, coincident points (stick) or
        collinear/degenerate points (homography), with key ``calibration.image_points``.
    """
    import cv2

    def fail(problem: str, key: str = "calibration.image_points") -> PipelineError:
        return PipelineError(problem, drive=drive, file=file, key=key)

    cal = meta.get("calibration")
    if not isinstance(cal, dict):
        raise fail("missing calibration section", key="calibration")
    if "aruco" in cal:
        return _calibration_from_tags(meta, drive=drive, file=file, video=video)
    try:
        img = np.asarray(cal["image_points"], float).reshape(-1, 2)
        world = np.asarray(cal["world_points"], float).reshape(-1, 2)
    except (KeyError, ValueError, TypeError) as exc:
        raise fail(f"expected lists of [u, v] and [x, y] points ({exc})") from None
    if len(img) != len(world):
        raise fail(f"expected as many world_points as image_points, got {len(world)} and "
                   f"{len(img)}", key="calibration.world_points")
    K = cal.get("camera_matrix")
    D = cal.get("dist_coeffs")
    K = None if K is None else np.asarray(K, float).reshape(3, 3)
    D = None if D is None else np.asarray(D, float).ravel()
    if (K is None) != (D is None):
        raise fail("camera_matrix and dist_coeffs must be given together",
                   key="calibration.camera_matrix" if K is None else "calibration.dist_coeffs")
    lens = Calibration(np.eye(3), K, D, "lens")
    u_i, v_i = lens.undistort(img[:, 0], img[:, 1])
    ideal = np.column_stack([u_i, v_i])
    n = len(img)
    if n == 2:
        if np.hypot(*(ideal[1] - ideal[0])) < 1.0:
            raise fail("the two scale-stick image points coincide (less than 1 px apart)")
        if np.hypot(*(world[1] - world[0])) <= 0:
            raise fail("the two scale-stick world points coincide",
                       key="calibration.world_points")
        H, kind = _similarity_from_stick(ideal, world), "scale_stick"
    elif n >= 4:
        span = float(np.ptp(ideal, axis=0).max())
        three_on_a_line = n == 4 and any(
            _collinear(np.delete(ideal, k, axis=0), 1e-3) for k in range(4))
        if _collinear(ideal, 1e-3) or span < 1.0 or three_on_a_line:
            raise fail(f"the {n} image points are collinear or coincide ({_points_on_a_line(ideal)}); "
                       f"a homography needs at least 4 points spread over the plane, no 3 of "
                       f"them on a line")
        if _collinear(world, 1e-3) or (n == 4 and any(
                _collinear(np.delete(world, k, axis=0), 1e-3) for k in range(4))):
            raise fail(f"the {n} world points are collinear ({_points_on_a_line(world)}); a "
                       f"homography needs at least 4 points spread over the plane, no 3 of them "
                       f"on a line", key="calibration.world_points")
        H, _ = cv2.findHomography(ideal.reshape(-1, 1, 2), world.reshape(-1, 1, 2), 0)
        if H is None or not np.all(np.isfinite(H)) or abs(np.linalg.det(H)) < 1e-18:
            raise fail("the points do not define a homography (degenerate configuration)")
        kind = "homography"
    else:
        raise fail(f"expected 2 points (scale stick) or at least 4 (homography), got {n}")
    c = Calibration(H / H[2, 2], K, D, kind)
    x, y = c.image_to_world(img[:, 0], img[:, 1])
    res_m = float(np.sqrt(np.mean((x - world[:, 0]) ** 2 + (y - world[:, 1]) ** 2)))
    uu, vv = c.world_to_image(world[:, 0], world[:, 1])
    res_px = float(np.sqrt(np.mean((uu - img[:, 0]) ** 2 + (vv - img[:, 1]) ** 2)))
    loo = leave_one_out_px(ideal, world, c) if kind == "homography" and n >= 5 else None
    c = Calibration(c.H, K, D, kind, residual_px=res_px, residual_m=res_m,
                    centre_px=(float(ideal[:, 0].mean()), float(ideal[:, 1].mean())),
                    loo_px=loo)
    if loo is not None:
        worst = int(np.argmax(loo))
        log.info("calibration: leave-one-out error %.3f px RMS, worst point %d (counting from "
                 "1) %.3f px", float(np.sqrt(np.mean(np.square(loo)))), worst + 1, loo[worst])
    log.info("calibration: %s from %d points%s; residual %.3f px, %.2f mm (RMS); %.3f mm/px",
             kind, n, ", undistorted first" if K is not None else "", res_px, 1000 * res_m,
             1000 * c.m_per_px)
    return c
