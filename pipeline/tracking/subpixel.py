"""Sub-pixel refinement of a match: Lucas-Kanade alignment of the key template (compiled with
numba), the contrast centroid, and the centre of point symmetry near a click."""
from __future__ import annotations

import math

import numba
import numpy as np

from pipeline.tracking.lens import Lens, read_patch
from pipeline.tracking.params import LK_MODELS
from pipeline.tracking.template import Template

from pipeline import kernel_cache  # noqa: F401  (the kernels' cache folder, set before any is defined)

_LK_STEP_TOL_PX = 0.003    # the alignment has converged when a step is shorter than this


# points dominated the per-frame cost; compiled, one alignment takes tens of microseconds.
# Module-level functions so that numba's on-disk cache is reused by every stage process.
@numba.njit(cache=True)
def _bilinear(img, x, y):
    h, w = img.shape
    x = min(max(x, 0.0), w - 1.000001)
    y = min(max(y, 0.0), h - 1.000001)
    x0 = int(x)
    y0 = int(y)
    fx = x - x0
    fy = y - y0
    return ((1 - fy) * ((1 - fx) * img[y0, x0] + fx * img[y0, x0 + 1])
            + fy * ((1 - fx) * img[y0 + 1, x0] + fx * img[y0 + 1, x0 + 1]))


@numba.njit(cache=True)
def _sample_warped(img, mapx, mapy, use_map, R, px, py, u, v, a11, a12, a21, a22, vals):
    """Read the image at the warp ``W(X) = A X + (u, v)`` (``A = [[a11, a12], [a21, a22]]``) of
    the samples' plane coordinates ``(px, py)``, through ``R`` (plane -> image canvas) and the lens
    map when ``use_map``, into ``vals``; returns their mean and standard deviation."""
    n = px.shape[0]
    m = 0.0
    for k in range(n):
        X = u + a11 * px[k] + a12 * py[k]
        Y = v + a21 * px[k] + a22 * py[k]
        wz = R[2, 0] * X + R[2, 1] * Y + R[2, 2]
        x = (R[0, 0] * X + R[0, 1] * Y + R[0, 2]) / wz
        y = (R[1, 0] * X + R[1, 1] * Y + R[1, 2]) / wz
        if use_map:
            x, y = _bilinear(mapx, x, y), _bilinear(mapy, x, y)
        vals[k] = _bilinear(img, x, y)
        m += vals[k]
    m /= n
    var = 0.0
    for k in range(n):
        var += (vals[k] - m) ** 2
    return m, np.sqrt(var / n)


@numba.njit(cache=True)
def _lk_loop(img, mapx, mapy, use_map, R, px, py, key, gx, gy, u, v, A, iterations, tol, model):
    """Inverse-compositional LK of the warp ``W(X) = A X + (u, v)`` in the plane coordinates
    ``X`` of the samples; a sample is read in the image at ``R W(X)`` (``R``, 3x3: plane ->
    image canvas, a homography; the identity aligns in the image itself).

    ``model``: 0 translation, 1 per-axis scale, 2 similarity, 3 affine.
    """
    n_par = (2, 4, 4, 6)[model]
    n = px.shape[0]
    vals = np.empty(n)
    err = np.empty(n)
    wts = np.ones(n)
    J = np.empty((n, n_par))
    for k in range(n):
        J[k, 0] = gx[k]
        J[k, 1] = gy[k]
        if model == 3:
            J[k, 2] = gx[k] * px[k]
            J[k, 3] = gx[k] * py[k]
            J[k, 4] = gy[k] * px[k]
            J[k, 5] = gy[k] * py[k]
        elif model == 2:
            J[k, 2] = gx[k] * px[k] + gy[k] * py[k]
            J[k, 3] = -gx[k] * py[k] + gy[k] * px[k]
        elif model == 1:
            J[k, 2] = gx[k] * px[k]
            J[k, 3] = gy[k] * py[k]
    a11, a12, a21, a22 = A[0, 0], A[0, 1], A[1, 0], A[1, 1]
    converged = False
    for it in range(iterations):
        # sample the warped template footprint, normalise
        m, sd = _sample_warped(img, mapx, mapy, use_map, R, px, py, u, v, a11, a12, a21, a22, vals)
        if sd <= 0:
            break
        for k in range(n):
            err[k] = (vals[k] - m) / sd - key[k]
        if it == 2 or it == 4:   # Tukey weights once roughly aligned
            scale = 1.4826 * np.median(np.abs(err)) + 1e-3
            c = 4.685 * scale
            for k in range(n):
                r = 1.0 - (err[k] / c) ** 2
                wts[k] = r * r if r > 0 else 0.0
        H = np.zeros((n_par, n_par))
        b = np.zeros(n_par)
        for k in range(n):
            for i in range(n_par):
                wj = wts[k] * J[k, i]
                b[i] += wj * err[k]
                for j in range(i, n_par):
                    H[i, j] += wj * J[k, j]
        for i in range(n_par):
            for j in range(i):
                H[i, j] = H[j, i]
        if np.linalg.cond(H) > 1e10:
            break
        d = np.linalg.solve(H, b)
        if model == 3:
            m11, m12, m21, m22 = 1 + d[2], d[3], d[4], 1 + d[5]
        elif model == 2:
            m11, m12, m21, m22 = 1 + d[2], -d[3], d[3], 1 + d[2]
        elif model == 1:
            m11, m12, m21, m22 = 1 + d[2], 0.0, 0.0, 1 + d[3]
        else:
            m11, m12, m21, m22 = 1.0, 0.0, 0.0, 1.0
        det = m11 * m22 - m12 * m21
        if abs(det) < 1e-6:
            break
        i11, i12, i21, i22 = m22 / det, -m12 / det, -m21 / det, m11 / det
        # W <- W o dW^-1: A <- A M^-1, p <- p - A M^-1 d
        b11 = a11 * i11 + a12 * i21
        b12 = a11 * i12 + a12 * i22
        b21 = a21 * i11 + a22 * i21
        b22 = a21 * i12 + a22 * i22
        du = b11 * d[0] + b12 * d[1]
        dv = b21 * d[0] + b22 * d[1]
        a11, a12, a21, a22 = b11, b12, b21, b22
        u -= du
        v -= dv
        if du * du + dv * dv < tol * tol and it >= 4:
            converged = True
            break
    A2 = np.empty((2, 2))
    A2[0, 0], A2[0, 1], A2[1, 0], A2[1, 1] = a11, a12, a21, a22
    return u, v, A2, converged



@numba.njit(cache=True)
def _aligned_ncc(img, mapx, mapy, use_map, R, px, py, key, u, v, A):
    """Normalised correlation of the key samples ``key`` (normalised) with the image read at
    the warp ``W(X) = A X + (u, v)`` of their plane coordinates (as in :func:`_lk_loop`)."""
    n = px.shape[0]
    vals = np.empty(n)
    m, sd = _sample_warped(img, mapx, mapy, use_map, R, px, py, u, v, A[0, 0], A[0, 1], A[1, 0],
                           A[1, 1], vals)
    if sd <= 0:
        return 0.0
    c = 0.0
    for k in range(n):
        c += (vals[k] - m) / sd * key[k]
    return c / n


def aligned_score(gray: np.ndarray, tmpl: Template, u: float, v: float, shape: np.ndarray,
                  lens: Lens) -> float:
    """Normalised correlation of the key template, warped to ``shape`` (the alignment's, in
    its plane coordinates) at ``(u, v)``, with the image, over the alignment's sample points
    (the marker's circular window)."""
    if lens.distorted:
        mapx, mapy, use_map = lens.mapx, lens.mapy, True
    else:
        mapx, mapy, use_map = _NO_MAP, _NO_MAP, False
    X, Y = tmpl.to_plane(u, v)
    return float(_aligned_ncc(gray, mapx, mapy, use_map, tmpl.R, tmpl.px, tmpl.py, tmpl.key_s,
                              X, Y, np.asarray(shape, np.float64)))


def _lk_kernel():
    return _lk_loop


_NO_MAP = np.zeros((2, 2), np.float32)


def refine_lk(gray: np.ndarray, tmpl: Template, u: float, v: float, *, iterations: int,
              lens: Lens, shape: np.ndarray | None = None, model: str = "affine"
              ) -> tuple[float, float, np.ndarray, bool]:
    """Align the key-frame template to the image near (u, v).

    Inverse-compositional Lucas-Kanade of the warp ``X -> shape @ X + t`` (affine, 6
    parameters, so the marker may shrink, grow and flatten; similarity, per-axis scale or
    translation only) on mean/variance-normalised samples (gain and bias changes of the
    lighting do not bias it), at the template's sample points, with Tukey weights on the
    residuals from the third iteration on (pixels covered by an occluder stop counting).
    ``X`` are the samples' coordinates in the marker's plane when the template has one
    (:attr:`Template.plane`, from the calibration homography), so the perspective of the
    view is exact; otherwise image pixels. With a lens model the samples are taken in the
    ideal image through the look-up map.

    Parameters
    ----------
    u, v : float
        Starting centre, px (image canvas).
    shape : ndarray (2, 2), optional
        Starting shape of the warp (the last frame's); identity by default.

    Returns
    -------
    (u_px, v_px, shape, converged)
        The key template's centre (the marked point) in this frame (image canvas, px), and
        the warp's shape (in the plane coordinates).
    """
    lk = _lk_kernel()
    if lens.distorted:
        mapx, mapy, use_map = lens.mapx, lens.mapy, True
    else:
        mapx, mapy, use_map = _NO_MAP, _NO_MAP, False
    A = np.eye(2) if shape is None else np.asarray(shape, np.float64)
    X, Y = tmpl.to_plane(u, v)
    X1, Y1, A1, ok = lk(gray, mapx, mapy, use_map, tmpl.R, tmpl.px, tmpl.py, tmpl.key_s,
                        tmpl.gx_s, tmpl.gy_s, X, Y, A, int(iterations), _LK_STEP_TOL_PX,
                        LK_MODELS[model])
    u1, v1 = tmpl.to_image(X1, Y1)
    return u1, v1, A1, bool(ok)


def refine_centroid(gray: np.ndarray, tmpl: Template, u: float, v: float, *,
                    iterations: int = 3, lens: Lens | None = None) -> tuple[float, float]:
    """Centroid of the marker's contrast against its surround, within the marker's radius.

    Weights are ``|I - I_ring_mean|`` inside ``radius_px + 1`` of the current estimate,
    iterated a few times so the window re-centres.
    """
    r = tmpl.radius_px + 1.0
    for _ in range(iterations):
        p = read_patch(gray, tmpl.size, u, v, lens)
        rr = np.hypot(tmpl.xx, tmpl.yy)
        inner = np.clip(r - rr + 0.5, 0, 1)
        ring = (rr > r + 1) & (rr < r + 3)
        ref = float(p[ring].mean()) if ring.any() else float(p.mean())
        wgt = np.abs(p - ref) * inner
        s = float(wgt.sum())
        if s <= 0:
            break
        u += float((wgt * tmpl.xx).sum() / s)
        v += float((wgt * tmpl.yy).sum() / s)
    return u, v


def snap_to_symmetry_centre(gray: np.ndarray, u: float, v: float, radius_px: float, *,
                            lens: Lens, iterations: int = 20) -> tuple[float, float, bool]:
    """The centre of point symmetry of the marker near a click (u, v).

    A round marker (a disc in a ring, a ball) is point-symmetric about its centre:
    ``I(c + x) = I(c - x)``. Gauss-Newton on ``sum w (I(c + x) - I(c - x))^2`` over a disc of
    radius ``1.6 * radius_px`` (the marker and its ring), with Tukey weights, finds ``c`` to a
    few hundredths of a pixel from a click within about a radius. It fails (returns the click,
    False) when it wanders further than half a radius: the marker is not symmetric.
    """
    half = max(3, int(math.ceil(1.6 * radius_px)))
    n = 2 * half + 1
    yy, xx = np.mgrid[0:n, 0:n] - half
    win = (np.hypot(xx, yy) <= half).astype(np.float64)
    cu, cv = float(u), float(v)
    ok = False
    w = win
    for it in range(iterations):
        q = lens.patch(gray, n + 2, cu, cv).astype(np.float64)
        gx = (q[1:-1, 2:] - q[1:-1, :-2]) / 2.0
        gy = (q[2:, 1:-1] - q[:-2, 1:-1]) / 2.0
        q = q[1:-1, 1:-1]
        e = q - q[::-1, ::-1]
        jx = gx - gx[::-1, ::-1]
        jy = gy - gy[::-1, ::-1]
        if it >= 3:
            sc = 1.4826 * float(np.median(np.abs(e[win > 0]))) + 1e-6
            r = np.clip(1 - (e / (4.685 * sc)) ** 2, 0, None)
            w = win * r * r
        h11, h12, h22 = (w * jx * jx).sum(), (w * jx * jy).sum(), (w * jy * jy).sum()
        b1, b2 = (w * jx * e).sum(), (w * jy * e).sum()
        det = h11 * h22 - h12 * h12
        if det <= 1e-12:
            break
        du = -(h22 * b1 - h12 * b2) / det
        dv = -(h11 * b2 - h12 * b1) / det
        cu, cv = cu + du, cv + dv
        if du * du + dv * dv < 1e-8:
            ok = True
            break
    if not ok or math.hypot(cu - u, cv - v) > 0.5 * radius_px:
        return float(u), float(v), False
    return cu, cv, True
