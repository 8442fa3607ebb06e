"""The tracker's appearance model (:class:`Template`)."""
from __future__ import annotations

import math

import numpy as np

from pipeline.tracking.plane import apply_h3, homography_jacobian

_LK_MAX_POINTS = 1500      # sample points of the sub-pixel alignment, at most
_COARSE_RADIUS_PX = 10.0   # markers larger than this are searched coarse-to-fine
_EDGE_SLOPE_FRAC = 0.25    # the radial model's outer edge: its last slope this steep (of the max)
_EDGE_MARGIN = 2.5         # ... and the samples within this much beyond it (plane units ~ px)


class Template:
    """The tracker's appearance model: the key-frame patch, the current (possibly updated)
    patch used for the search, and what the Lucas-Kanade refinement needs of the key patch.

    Parameters
    ----------
    key_patch : ndarray, shape (n, n), float32
        The key-frame patch, centred at the marked point (n odd).
    radius_px : float
        Marker radius; the refinement weights pixels within ``1.6 * radius_px`` of the centre.
    key_source : ndarray, shape (m, m), float32, optional
        A wider key-frame patch around the same centre (for re-shaping the search template).
    centre_px : (float, float), optional
        The key patch's centre in the image (canvas) coordinates; needed with ``plane``.
    plane : ndarray (3, 3), optional
        Homography from the image (canvas) to the marker's plane (the calibration's, in any
        unit): the alignment then runs in that plane, where a flat round marker is round and
        its motion is a rigid motion, so the perspective of the view is modelled exactly
        (an affine warp of the image is not: it leaves ~0.1 px of error on oblique views,
        since the image of the marker's centre is not the centre of its image ellipse).
    radial : bool
        With ``plane``: the alignment's model is the key-frame marker averaged over angle
        about ``centre_px`` in the plane (:meth:`_use_radial_model`), a round mark whose
        centre is ``centre_px`` by construction; aligned by translation in the plane, it
        finds the centre of the mark in every frame, whatever the mark's rotation.
    """

    def __init__(self, key_patch: np.ndarray, radius_px: float,
                 key_source: np.ndarray | None = None, *,
                 centre_px: tuple[float, float] = (0.0, 0.0), plane: np.ndarray | None = None,
                 radial: bool = False):
        import cv2

        self.size = key_patch.shape[0]
        self.key_source = (key_patch if key_source is None else key_source).astype(np.float32)
        self.shape = np.eye(2)   # affine shape of the marker now, relative to the key frame
        self.c0 = (float(centre_px[0]), float(centre_px[1]))
        self.at = self.c0        # where the shape was last measured (image canvas, px)
        self.half = (self.size - 1) / 2.0
        self.key = key_patch.astype(np.float32)
        self.radius_px = radius_px
        # Large markers: the wide search runs on a reduced image (2**level), so its cost
        # does not grow with the marker's area; the final search and refinement are full size.
        self.level = 0
        while radius_px / 2 ** self.level > _COARSE_RADIUS_PX:
            self.level += 1
        self.set_current(self.key.copy())
        yy, xx = np.mgrid[0:self.size, 0:self.size].astype(np.float32) - self.half
        r = np.hypot(xx, yy)
        # soft circular window: the marker and its immediate surround, not the floor corners
        self.window = np.clip(self.half - r, 0.0, 1.0).astype(np.float32)
        self.mask = (self.window > 0.5).astype(np.float32)
        self.xx, self.yy = xx, yy
        key_n = self._normalise(self.key)
        gx = cv2.Sobel(key_n, cv2.CV_32F, 1, 0, ksize=3) / 8.0
        gy = cv2.Sobel(key_n, cv2.CV_32F, 0, 1, ksize=3) / 8.0
        # The refinement's sample points: pixels of the window, at most _LK_MAX_POINTS of them,
        # those with the strongest gradient (where the alignment information is), so the
        # cost per frame does not grow with the marker's area.
        inside = np.flatnonzero(self.window.ravel() > 0.5)
        if inside.size > _LK_MAX_POINTS:
            mag = np.hypot(gx, gy).ravel()[inside]
            inside = inside[np.argsort(-mag)[:_LK_MAX_POINTS]]
        self.pts = inside
        self.px = xx.ravel()[inside].astype(np.float64)   # offsets from the centre, px
        self.py = yy.ravel()[inside].astype(np.float64)
        self.key_s = self._normalise_pts(self.key.ravel()[inside].astype(np.float64))
        self.gx_s = gx.ravel()[inside].astype(np.float64)
        self.gy_s = gy.ravel()[inside].astype(np.float64)
        # The alignment's coordinates: the marker's plane, scaled to ~pixels at the key
        # position and centred there; or the image itself (R = identity).
        self.plane = plane is not None
        self.Hn = np.eye(3)
        if plane is not None:
            P = np.asarray(plane, np.float64)
            J = homography_jacobian(P, *self.c0)
            X0 = apply_h3(P, *self.c0)
            k = 1.0 / math.sqrt(abs(np.linalg.det(J)))
            self.Hn = np.array([[k, 0, -k * X0[0]], [0, k, -k * X0[1]], [0, 0, 1.0]]) @ P
            X, Y = apply_h3(self.Hn, self.c0[0] + self.px, self.c0[1] + self.py)
            self.px, self.py = X, Y   # the samples' plane coordinates (key centre at 0)
            # template gradient in plane coordinates: (dx/dX)^T grad_x T at each sample
            Rm = np.linalg.inv(self.Hn)
            wz = Rm[2, 0] * X + Rm[2, 1] * Y + Rm[2, 2]
            xs, ys = self.c0[0] + xx.ravel()[inside], self.c0[1] + yy.ravel()[inside]
            dxdX = (Rm[0, 0] - xs * Rm[2, 0]) / wz
            dxdY = (Rm[0, 1] - xs * Rm[2, 1]) / wz
            dydX = (Rm[1, 0] - ys * Rm[2, 0]) / wz
            dydY = (Rm[1, 1] - ys * Rm[2, 1]) / wz
            self.gx_s, self.gy_s = (dxdX * self.gx_s + dydX * self.gy_s,
                                    dxdY * self.gx_s + dydY * self.gy_s)
        self.R = np.linalg.inv(self.Hn)
        self.radial = bool(radial and self.plane)
        if self.radial:
            self._use_radial_model()

    def _use_radial_model(self, step: float = 0.25, n_angles: int = 128) -> None:
        """Replace the alignment's samples by those of the radial profile of the key frame.

        The key frame's (ideal) image is sampled on circles about the key centre in the
        plane coordinates (radius steps of ``step``, ``n_angles`` per circle) and averaged
        over angle: the profile ``p(r)`` of the mark (disc, ring and the deck around it),
        with the sensor noise averaged out. The samples keep their plane positions ``X``;
        their values become ``p(|X|)``, their gradients ``p'(|X|) X / |X|``.
        """
        import cv2

        X, Y = self.px, self.py
        r = np.hypot(X, Y)
        rs = np.arange(0.0, float(r.max()) + 2.0 + step, step)
        ang = np.linspace(0.0, 2.0 * math.pi, n_angles, endpoint=False)
        u, v = apply_h3(self.R, rs[:, None] * np.cos(ang), rs[:, None] * np.sin(ang))
        cs = (self.key_source.shape[0] - 1) / 2.0
        rings = cv2.remap(self.key_source, (u - self.c0[0] + cs).astype(np.float32),
                          (v - self.c0[1] + cs).astype(np.float32), cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REPLICATE)
        profile = rings.astype(np.float64).mean(axis=1)
        # Only the mark itself: samples beyond its outer edge (the last strong step of the
        # profile, plus the edge's blur) see the robot and the floor around it, which are
        # not round about the mark (a deck edge, the floor beside the robot) and would pull.
        slope = np.abs(np.gradient(profile, step))
        edge = float(rs[np.flatnonzero(slope >= _EDGE_SLOPE_FRAC * slope.max())[-1]])
        keep = r <= edge + _EDGE_MARGIN
        if keep.sum() >= 16:
            X, Y, r = X[keep], Y[keep], r[keep]
            self.px, self.py, self.pts = X, Y, self.pts[keep]
        values = np.interp(r, rs, profile)
        sd = float(values.std()) or 1.0
        self.key_s = (values - values.mean()) / sd
        g = np.interp(r, rs, np.gradient(profile, step)) / sd
        safe = np.where(r > 1e-9, r, 1.0)
        self.gx_s = np.where(r > 1e-9, g * X / safe, 0.0)
        self.gy_s = np.where(r > 1e-9, g * Y / safe, 0.0)
        self.profile = (rs, profile)

    def to_plane(self, u: float, v: float) -> tuple[float, float]:
        """Image canvas px -> the alignment's plane coordinates."""
        if not self.plane:
            return float(u), float(v)
        X, Y = apply_h3(self.Hn, u, v)
        return float(X), float(Y)

    def to_image(self, X: float, Y: float) -> tuple[float, float]:
        """The alignment's plane coordinates -> image canvas px."""
        if not self.plane:
            return float(X), float(Y)
        u, v = apply_h3(self.R, X, Y)
        return float(u), float(v)

    def image_shape(self, shape: np.ndarray | None = None,
                    at: tuple[float, float] | None = None) -> np.ndarray:
        """The current shape as seen in the image: the Jacobian (2, 2) at the key centre of the
        map from key-frame image offsets to the current image (``shape`` itself without a
        plane). ``shape`` and ``at`` default to the template's own."""
        shape = self.shape if shape is None else shape
        if not self.plane:
            return shape
        X, Y = self.to_plane(*(self.at if at is None else at))
        W = np.array([[shape[0, 0], shape[0, 1], X],
                      [shape[1, 0], shape[1, 1], Y], [0, 0, 1.0]])
        return homography_jacobian(self.R @ W @ self.Hn, *self.c0)

    @staticmethod
    def _normalise_pts(values: np.ndarray) -> np.ndarray:
        d = values - values.mean()
        return d / (float(np.sqrt((d * d).mean())) or 1.0)

    def warped_key(self) -> np.ndarray:
        """The key-frame template seen through the current shape: ``S(y) = T(shape^-1 y)``,
        sampled from the key frame's wider neighbourhood (so shrinking adds no border)."""
        return self.warped_key_for(self.shape, self.at)

    def warped_key_for(self, shape: np.ndarray, at: tuple[float, float]) -> np.ndarray:
        """:meth:`warped_key` for the shape ``shape`` measured at ``at`` (image canvas px)."""
        import cv2

        Ainv = np.linalg.inv(self.image_shape(shape, at))
        cs = (self.key_source.shape[0] - 1) / 2.0
        c = np.array([self.half, self.half])
        M = np.hstack([Ainv, (np.array([cs, cs]) - Ainv @ c)[:, None]])
        return cv2.warpAffine(self.key_source, M, (self.size, self.size),
                              flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_REPLICATE)

    def set_current(self, patch: np.ndarray) -> None:
        """Replace the search template (and its reduced copy for the coarse search)."""
        import cv2

        self.current = patch.astype(np.float32)
        if self.level:
            f = 2 ** self.level
            n = max(3, self.size // f)
            self.current_small = cv2.resize(self.current, (n, n), interpolation=cv2.INTER_AREA)

    def _normalise(self, patch: np.ndarray) -> np.ndarray:
        w = self.window
        m = float((patch * w).sum() / w.sum())
        d = patch - m
        s = math.sqrt(float((d * d * w).sum() / w.sum())) or 1.0
        return d / s
