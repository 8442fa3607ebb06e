"""ArUco tags: detection, and each tag's pose in its plane from its known design.

A tag lies flat in a known plane (the robot's marker plane, or the floor), so its image is
that plane seen through a homography; in the plane its pose is a rigid motion: centre
``(x, y)`` and heading (the direction of the tag's x-axis, the marker image's columns left
to right; its y-axis points to the image's top). OpenCV's detector (``cv2.aruco``) finds
the tag and its four corners; the pose is then refined by aligning the tag's **known
design** (black border, bits, white quiet zone; rendered and blurred like a camera sees it)
to the image through the plane's homography: a Lucas-Kanade alignment of a similarity in
the plane over every edge of the tag, so its centre and heading do not rest on four corner
estimates (ArUco's sub-pixel corners alone leave several times the error).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from pipeline.errors import PipelineError

_MAX_SAMPLES = 800         # alignment samples (the strongest edges of the design)
_SAMPLE_STEP = 0.5         # spacing of the candidate samples, plane units (~px)
_BLUR_PX = 0.8             # the camera's blur of an edge (Gaussian sigma, px)
_RES_PER_CELL = 24         # raster of the rendered design, samples per cell


def dictionary(name: str):
    """OpenCV's predefined ArUco dictionary ``name`` (e.g. ``DICT_4X4_50``)."""
    import cv2

    code = getattr(cv2.aruco, name, None) if name.startswith("DICT_") else None
    if code is None:
        raise PipelineError(f"unknown ArUco dictionary {name!r}; expected one of cv2.aruco's "
                            f"DICT_* names, e.g. DICT_4X4_50", key="aruco.dictionary")
    return cv2.aruco.getPredefinedDictionary(code)


@lru_cache(maxsize=None)
def _detector(name: str):
    import cv2

    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_CONTOUR
    params.adaptiveThreshWinSizeMin = 3
    params.adaptiveThreshWinSizeStep = 4
    return cv2.aruco.ArucoDetector(dictionary(name), params)


def detect_tags(gray: np.ndarray, dictionary_name: str, *, upsample: int = 1,
                offset: tuple[int, int] = (0, 0)) -> dict[int, tuple[np.ndarray, float]]:
    """Tags in a grey image: ``{id: (corners (4, 2) px, confidence)}``.

    Corners in OpenCV's order (the tag's top-left, top-right, bottom-right, bottom-left) and
    convention (pixel centres on integers), plus ``offset`` (where ``gray`` is a crop).
    ``upsample`` > 1 detects on an enlarged copy (small tags far from the camera).
    """
    import cv2

    img = gray
    if upsample > 1:
        img = cv2.resize(gray, None, fx=upsample, fy=upsample, interpolation=cv2.INTER_CUBIC)
    corners, ids, conf, _ = _detector(dictionary_name).detectMarkersWithConfidence(img)
    out: dict[int, tuple[np.ndarray, float]] = {}
    if ids is None:
        return out
    conf = np.ravel(conf) if conf is not None and len(conf) else np.ones(len(ids))
    for c, i, s in zip(corners, np.ravel(ids), conf):
        p = c.reshape(4, 2).astype(np.float64)
        if upsample > 1:
            p = (p + 0.5) / upsample - 0.5
        p += np.asarray(offset, float)
        if int(i) not in out or s > out[int(i)][1]:
            out[int(i)] = (p, float(s))
    return out


def corners_in_tag_frame(size_m: float) -> np.ndarray:
    """The 4 corners (4, 2) of a tag of side ``size_m`` in its own frame, OpenCV's order."""
    h = size_m / 2.0
    return np.array([[-h, h], [h, h], [h, -h], [-h, -h]])


def fit_square(corners_plane: np.ndarray, size_m: float) -> tuple[float, float, float]:
    """Centre and heading ``(x, y, yaw_rad)`` of the square (side ``size_m``) best fitting four
    corners given in its plane (least-squares rigid fit)."""
    c = corners_plane.mean(axis=0)
    M = (corners_plane - c).T @ corners_in_tag_frame(size_m)
    return float(c[0]), float(c[1]), float(math.atan2(M[1, 0] - M[0, 1], M[0, 0] + M[1, 1]))


@lru_cache(maxsize=None)
def design(dictionary_name: str, tag_id: int) -> np.ndarray:
    """The tag's cells with its black border (n, n), 1 = white."""
    import cv2

    d = dictionary(dictionary_name)
    n = d.markerSize + 2
    try:
        img = cv2.aruco.generateImageMarker(d, int(tag_id), n, borderBits=1)
    except cv2.error:
        raise PipelineError(f"tag id {tag_id} is not in {dictionary_name}",
                            key="aruco.id") from None
    return (img > 127).astype(np.float32)


@dataclass
class TagTemplate:
    """The tag's design as alignment samples, in plane units (``scale`` units per metre).

    ``px, py`` are the samples' coordinates in the tag frame, ``key`` their normalised
    values, ``gx, gy`` the gradients of the normalised design there.
    """

    px: np.ndarray
    py: np.ndarray
    key: np.ndarray
    gx: np.ndarray
    gy: np.ndarray
    scale: float

    @staticmethod
    def build(dictionary_name: str, tag_id: int, size_m: float, scale: float) -> "TagTemplate":
        """Samples of the design of tag ``tag_id`` (side ``size_m``) at ``scale`` plane units
        per metre (about the tag's pixels per metre in the image)."""
        import cv2

        cells = design(dictionary_name, tag_id)
        n = cells.shape[0]
        cell_u = size_m / n * scale                 # one cell in plane units
        r = _RES_PER_CELL
        raster = np.ones(((n + 2) * r, (n + 2) * r), np.float32)   # quiet zone: white
        raster[r:-r, r:-r] = np.kron(cells, np.ones((r, r), np.float32))
        sigma = _BLUR_PX * r / cell_u
        raster = cv2.GaussianBlur(raster, (0, 0), sigma)
        gy_r, gx_r = np.gradient(raster)
        half = (n / 2.0 + 1.0) * cell_u - 1.0      # inside the quiet zone's outer edge
        g = np.arange(-half, half + 1e-9, _SAMPLE_STEP)
        X, Y = np.meshgrid(g, g)
        X, Y = X.ravel(), Y.ravel()
        # tag frame (y up) -> raster (rows down), in raster samples
        cx = (X / cell_u + n / 2.0 + 1.0) * r - 0.5
        cy = (-Y / cell_u + n / 2.0 + 1.0) * r - 0.5
        look = lambda a: cv2.remap(a, cx.astype(np.float32)[None], cy.astype(np.float32)[None],
                                   cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[0]
        val = look(raster).astype(np.float64)
        dvx = look(gx_r).astype(np.float64) * r / cell_u          # per plane unit
        dvy = -look(gy_r).astype(np.float64) * r / cell_u         # y up
        mag = np.hypot(dvx, dvy)
        keep = np.flatnonzero(mag > 0.05 * mag.max())
        if keep.size > _MAX_SAMPLES:
            keep = keep[np.argsort(-mag[keep])[:_MAX_SAMPLES]]
        val, dvx, dvy = val[keep], dvx[keep], dvy[keep]
        sd = float(val.std()) or 1.0
        return TagTemplate(X[keep], Y[keep], (val - val.mean()) / sd, dvx / sd, dvy / sd, scale)


def align_tag(gray: np.ndarray, tmpl: TagTemplate, plane_to_image: np.ndarray,
              x: float, y: float, yaw: float, *, lens=None, iterations: int = 12,
              scale: float = 1.0) -> tuple[float, float, float, float, float]:
    """Refine a tag's pose in its plane by aligning its design to the image.

    Parameters
    ----------
    gray : ndarray (H, W), uint8
        The frame (raw image; with ``lens``, sampled through its undistortion map).
    tmpl : TagTemplate
    plane_to_image : ndarray (3, 3)
        The plane's metres -> the image canvas (ideal pixels, plus ``lens.m``).
    x, y, yaw : float
        Starting pose: centre (m) and heading (rad) in the plane.
    scale : float
        Starting size relative to the design (1 = the given ``size_m``).

    Returns
    -------
    (x_m, y_m, yaw_rad, scale, score)
        The pose; ``score`` is the normalised correlation of the image with the design at
        it, clipped to [0, 1].
    """
    from pipeline.tracking.subpixel import _LK_STEP_TOL_PX, _NO_MAP, _lk_loop

    k = tmpl.scale
    R = np.asarray(plane_to_image, float) @ np.diag([1.0 / k, 1.0 / k, 1.0])  # plane units -> canvas
    if lens is not None and lens.distorted:
        mapx, mapy, use_map = lens.mapx, lens.mapy, True
    else:
        mapx, mapy, use_map = _NO_MAP, _NO_MAP, False
    c, s = math.cos(yaw) * scale, math.sin(yaw) * scale
    A = np.array([[c, -s], [s, c]])
    u, v, A1, _ = _lk_loop(gray, mapx, mapy, use_map, R, tmpl.px, tmpl.py, tmpl.key, tmpl.gx,
                           tmpl.gy, x * k, y * k, A, int(iterations), _LK_STEP_TOL_PX * 0.5, 2)
    yaw1 = math.atan2(A1[1, 0], A1[0, 0])
    sc1 = math.hypot(A1[0, 0], A1[1, 0])
    score = tag_score(gray, tmpl, R, u, v, A1, mapx, mapy, use_map)
    return u / k, v / k, yaw1, sc1, score


def tag_score(gray, tmpl: TagTemplate, R, u, v, A, mapx, mapy, use_map) -> float:
    """Normalised correlation of the image at the design's samples placed by ``(u, v, A)``."""
    import cv2

    X = u + A[0, 0] * tmpl.px + A[0, 1] * tmpl.py
    Y = v + A[1, 0] * tmpl.px + A[1, 1] * tmpl.py
    w = R[2, 0] * X + R[2, 1] * Y + R[2, 2]
    xs = (R[0, 0] * X + R[0, 1] * Y + R[0, 2]) / w
    ys = (R[1, 0] * X + R[1, 1] * Y + R[1, 2]) / w
    if use_map:
        xs, ys = (cv2.remap(m, xs.astype(np.float32)[None], ys.astype(np.float32)[None],
                            cv2.INTER_LINEAR)[0] for m in (mapx, mapy))
    vals = cv2.remap(gray,
                     np.asarray(xs, np.float32)[None], np.asarray(ys, np.float32)[None],
                     cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)[0]
    vals = vals.astype(np.float64)
    sd = vals.std()
    if not np.isfinite(sd) or sd <= 0:
        return 0.0
    return float(np.clip(np.mean((vals - vals.mean()) / sd * tmpl.key), 0.0, 1.0))


def tag_image(dictionary_name: str, tag_id: int, side_px: int = 600) -> np.ndarray:
    """A printable tag: its black square ``side_px`` wide on a white quiet zone of one cell, uint8."""
    import cv2

    cells = design(dictionary_name, tag_id)
    n = cells.shape[0]
    cell_px = max(side_px // n, 1)
    img = np.kron(cells, np.ones((cell_px, cell_px), np.float32))
    img = cv2.copyMakeBorder((img * 255).astype(np.uint8), cell_px, cell_px, cell_px, cell_px,
                             cv2.BORDER_CONSTANT, value=255)
    return img


def main(argv=None) -> None:
    """``python -m pipeline.tags DICT_4X4_50 3 4 5 6 7 --out-dir tags/``: printable tags as PNGs."""
    import argparse
    from pathlib import Path

    import cv2

    parser = argparse.ArgumentParser(description="Write printable ArUco tags (PNG, one per id).")
    parser.add_argument("dictionary", help="e.g. DICT_4X4_50")
    parser.add_argument("ids", type=int, nargs="+")
    parser.add_argument("--out-dir", type=Path, required=True)
    parser.add_argument("--px", type=int, default=600, help="side of the black square, px")
    args = parser.parse_args(argv)
    try:
        args.out_dir.mkdir(parents=True, exist_ok=True)
        for i in args.ids:
            path = args.out_dir / f"{args.dictionary}_{i}.png"
            cv2.imwrite(str(path), tag_image(args.dictionary, i, args.px))
            print(f"wrote {path}: print it, then measure the black square's side (size_m)")
    except PipelineError as exc:
        raise SystemExit(exc.describe()) from None


if __name__ == "__main__":
    main()
