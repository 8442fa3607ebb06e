"""Calibration from ArUco tags lying on the floor at known positions (``calibration.aruco``).

The tags' centres are given (metres, the calibration's world frame), not their headings:
each tag's heading is found from the image. In one frame (``calibration.aruco.frame``):

1. detect the tags (``cv2.aruco``, on a 2x enlarged frame: far tags are small);
2. alternate a floor homography from every tag's four corners (the given centre plus the
   tag's corners at its current heading) and each tag's heading from its corners mapped to
   the floor, from heading 0, until they settle;
3. refine each tag by aligning its known design through that homography
   (:func:`pipeline.tags.align_tag`), giving precise image corners; once more from 2;
4. solve the camera: pose by ``cv2.solvePnP`` with a given ``camera_matrix`` (and
   ``dist_coeffs``), else focal length and pose by ``cv2.calibrateCamera`` on the one view
   (square pixels, principal point at the image centre, no distortion; started from the
   focal length the homography implies);
5. the marker's plane is the floor raised by ``marker.height_m``: its homography is
   ``K [r1 r2 r3 h + t]``; the reprojection error of the tags' corners is reported.
"""
from __future__ import annotations

import logging
import math

import numpy as np

from pipeline.errors import PipelineError
from pipeline.tags import TagTemplate, align_tag, corners_in_tag_frame, detect_tags, fit_square

log = logging.getLogger("slipstudy.calibration")


def _apply(H, p):
    q = np.c_[p, np.ones(len(p))] @ np.asarray(H, float).T
    return q[:, :2] / q[:, 2:]


def _rot(a: float) -> np.ndarray:
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def _world_corners(centres: np.ndarray, yaws: np.ndarray, size_m: float) -> np.ndarray:
    c = corners_in_tag_frame(size_m)
    return np.concatenate([centres[i] + c @ _rot(yaws[i]).T for i in range(len(centres))])


def _focal_from_homography(H: np.ndarray, cx: float, cy: float) -> float | None:
    """Focal length (px) implied by a floor -> image homography (square pixels, known
    principal point), from the orthogonality and equal length of its first two columns."""
    T = np.array([[1, 0, -cx], [0, 1, -cy], [0, 0, 1.0]])
    h = T @ H
    h1, h2 = h[:, 0], h[:, 1]
    cands = []
    d1 = h1[2] * h2[2]
    if abs(d1) > 1e-12:
        cands.append(-(h1[0] * h2[0] + h1[1] * h2[1]) / d1)
    d2 = h1[2] ** 2 - h2[2] ** 2
    if abs(d2) > 1e-12:
        cands.append(-(h1[0] ** 2 + h1[1] ** 2 - h2[0] ** 2 - h2[1] ** 2) / d2)
    f2 = [c for c in cands if c > 0]
    return math.sqrt(float(np.mean(f2))) if f2 else None


def floor_tag_calibration(gray: np.ndarray, spec: dict, height_m: float, *, camera_matrix=None,
                          dist_coeffs=None, drive=None, file=None):
    """The calibration (:class:`pipeline.calibration.Calibration`) from the floor tags seen in
    ``gray`` (raw grey frame), ``spec`` the ``calibration.aruco`` section.

    Raises
    ------
    PipelineError
        Fewer than 2 of the given tags seen (key ``calibration.aruco.tags``, naming those seen
        and those missing).
    """
    import cv2

    from pipeline.calibration import Calibration

    name, size = str(spec["dictionary"]), float(spec["size_m"])
    given = {int(k): np.asarray(v, float) for k, v in spec["tags"].items()}
    seen = detect_tags(gray, name, upsample=2)
    ids = sorted(i for i in given if i in seen)
    if len(ids) < 2:
        others = sorted(set(seen) - set(given))
        raise PipelineError(
            f"only {len(ids)} of the floor tags {sorted(given)} found in frame "
            f"{spec.get('frame', 0)} (found: {ids or 'none'}"
            f"{f'; other tags seen: {others}' if others else ''}); at least 2 are needed: check "
            f"calibration.aruco.dictionary, the ids and that the tags are in view",
            drive=drive, file=file, key="calibration.aruco.tags")
    centres_all = np.array([given[i] for i in ids])
    spread = np.linalg.svd(centres_all - centres_all.mean(axis=0), compute_uv=False)
    if spread[0] < size or (len(ids) > 2 and spread[-1] < 0.05 * spread[0]):
        raise PipelineError(
            f"the centres of the floor tags {ids} coincide or lie on a line "
            f"({', '.join(f'{i}: {given[i].tolist()}' for i in ids)}); expected each tag's "
            f"measured centre on the floor (m), the tags spread over the floor around the drive",
            drive=drive, file=file, key="calibration.aruco.tags")
    missing = sorted(set(given) - set(ids))
    if missing:
        log.warning("calibration: floor tags %s not found; using %s", missing, ids)
    K = None if camera_matrix is None else np.asarray(camera_matrix, float).reshape(3, 3)
    D = None if dist_coeffs is None else np.asarray(dist_coeffs, float).ravel()
    h_img, w_img = gray.shape[:2]
    raw = np.concatenate([seen[i][0] for i in ids])                 # (4n, 2) raw px
    lens = None
    if K is not None and D is not None and np.any(D != 0):
        from pipeline.tracking.lens import Lens
        lens = Lens((w_img, h_img), K, D)

    def ideal(p):
        if lens is None:
            return p
        u, v = zip(*(lens.to_ideal(*q) for q in p))
        return np.column_stack([u, v]) - lens.m

    img = ideal(raw)
    centres = np.array([given[i] for i in ids])
    yaws = np.zeros(len(ids))

    def settle(img_pts, yaws):
        for _ in range(20):
            H, _ = cv2.findHomography(_world_corners(centres, yaws, size).reshape(-1, 1, 2),
                                      img_pts.reshape(-1, 1, 2), 0)      # floor -> ideal px
            Hi = np.linalg.inv(H)
            new = np.array([fit_square(_apply(Hi, img_pts[4 * k:4 * k + 4]), size)[2]
                            for k in range(len(ids))])
            step = np.abs(np.angle(np.exp(1j * (new - yaws)))).max()
            yaws = new
            if step < 1e-7:
                break
        return H, yaws

    H, yaws = settle(img, yaws)
    m = 0 if lens is None else lens.m
    shift = np.array([[1.0, 0, m], [0, 1.0, m], [0, 0, 1.0]])
    for _ in range(2):                                 # refine by the tags' designs
        refined = []
        for k, i in enumerate(ids):
            cx, cy = centres[k]
            J = np.linalg.norm(_apply(H, np.array([[cx + 0.01, cy]])) - _apply(H, np.array([[cx, cy]]))) / 0.01
            tmpl = TagTemplate.build(name, i, size, float(J))
            x, y, yaw, sc, score = align_tag(gray, tmpl, shift @ H, cx, cy, yaws[k], lens=lens)
            corners = np.array([x, y]) + sc * corners_in_tag_frame(size) @ _rot(yaw).T
            refined.append(_apply(H, corners))
        img = np.concatenate(refined)
        H, yaws = settle(img, yaws)
    world = np.column_stack([_world_corners(centres, yaws, size), np.zeros(4 * len(ids))])
    raw_pts = img if lens is None else np.array(
        [lens.to_raw(np.array([u + m]), np.array([v + m])) for u, v in img]).reshape(-1, 2)
    focal_estimated = K is None
    if K is None:
        cx, cy = (w_img - 1) / 2.0, (h_img - 1) / 2.0
        f0 = _focal_from_homography(H, cx, cy) or float(max(w_img, h_img))
        K0 = np.array([[f0, 0, cx], [0, f0, cy], [0, 0, 1.0]])
        flags = (cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_FIX_PRINCIPAL_POINT
                 | cv2.CALIB_FIX_ASPECT_RATIO | cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K1
                 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3)
        _, Kc, _, rvecs, tvecs = cv2.calibrateCamera(
            [world.astype(np.float32)], [raw_pts.astype(np.float32).reshape(-1, 1, 2)],
            (w_img, h_img), K0, np.zeros(5), flags=flags)
        Kuse, Duse, rvec, tvec = Kc, np.zeros(5), rvecs[0], tvecs[0]
    else:
        Kuse, Duse = K, (np.zeros(5) if D is None else D)
        ok, rvec, tvec = cv2.solvePnP(world, raw_pts.reshape(-1, 1, 2), Kuse, Duse,
                                      flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok:
            raise PipelineError("the camera pose could not be solved from the floor tags",
                                drive=drive, file=file, key="calibration.aruco.tags")
    proj, _ = cv2.projectPoints(world, rvec, tvec, Kuse, Duse)
    reproj = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - raw_pts) ** 2, axis=1))))
    Rm, _ = cv2.Rodrigues(rvec)
    t = tvec.ravel()
    G = Kuse @ np.column_stack([Rm[:, 0], Rm[:, 1], Rm[:, 2] * float(height_m) + t])
    Hm = np.linalg.inv(G)
    Hm /= Hm[2, 2]
    Gf = Kuse @ np.column_stack([Rm[:, 0], Rm[:, 1], t])
    back = _apply(np.linalg.inv(Gf), img)
    res_m = float(np.sqrt(np.mean(np.sum((back - world[:, :2]) ** 2, axis=1))))
    camera = {"camera_matrix": Kuse.tolist(), "focal_px": float(Kuse[0, 0]),
              "focal_estimated": focal_estimated, "rvec": rvec.ravel().tolist(), "tvec_m": t.tolist(),
              "position_m": (-Rm.T @ t).tolist(), "reprojection_px": reproj,
              "tags": ids, "tags_missing": missing, "corners_px": raw_pts.tolist(),
              "tag_yaw_rad": {int(i): float(y) for i, y in zip(ids, yaws)}}
    log.info("calibration: %d floor tags %s, camera %s focal %.1f px, height %.3f m; "
             "reprojection %.3f px (RMS over %d corners)", len(ids), ids,
             "estimated" if focal_estimated else "given", float(Kuse[0, 0]),
             float(camera["position_m"][2]), reproj, 4 * len(ids))
    lens_K = K if (K is not None and D is not None) else None
    lens_D = D if (K is not None and D is not None) else None
    if lens_K is None and K is not None:
        lens_K, lens_D = None, None
    return Calibration(Hm, lens_K, lens_D, "homography", residual_px=reproj, residual_m=res_m,
                       centre_px=tuple(img.mean(axis=0)), camera=camera)
