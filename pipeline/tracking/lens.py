"""Where the tracker looks: grey frames, the lens model's ideal (undistorted) image, and the
windows of it the tracker reads."""
from __future__ import annotations

import math

import numpy as np


def to_gray(bgr: np.ndarray) -> np.ndarray:
    """BGR uint8 (H, W, 3) -> uint8 grey (H, W); the tracker converts only the small windows
    it reads to float32 (a whole-frame conversion per frame costs more than the search)."""
    import cv2

    if bgr.ndim == 2:
        return bgr
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)


class Lens:
    """Where the tracker looks: raw image pixels, or the *ideal* (undistorted) image.

    With a camera matrix and distortion coefficients the marker is tracked in the ideal
    pinhole image, where a planar marker keeps its shape across the field, so the key-frame
    template fits everywhere; the distorted image of a disc is egg-shaped and its centre of
    shape is off the projected centre by up to ~0.1 px on strong lenses. The ideal image is
    sampled through a look-up map computed once (``cv2.initUndistortRectifyMap``), only in
    the small windows the tracker reads. Positions are converted back to raw pixels for
    ``track.csv``.

    Without a lens model every method is the identity.
    """

    def __init__(self, size_wh: tuple[int, int], camera_matrix=None, dist_coeffs=None,
                 margin_px: int = 0):
        import cv2

        self.w, self.h = size_wh
        self.K = None if camera_matrix is None else np.asarray(camera_matrix, float)
        self.D = None if dist_coeffs is None else np.asarray(dist_coeffs, float)
        self.distorted = self.K is not None and self.D is not None and np.any(self.D != 0)
        self.m = 0
        if self.distorted:
            self.m = int(margin_px or 0.25 * max(self.w, self.h))
            Kc = self.K.copy()
            Kc[0, 2] += self.m
            Kc[1, 2] += self.m
            self.mapx, self.mapy = cv2.initUndistortRectifyMap(
                self.K, self.D, None, Kc, (self.w + 2 * self.m, self.h + 2 * self.m), cv2.CV_32FC1)

    @property
    def ideal_size(self) -> tuple[int, int]:
        return self.w + 2 * self.m, self.h + 2 * self.m

    def to_ideal(self, u: float, v: float) -> tuple[float, float]:
        """Raw pixel -> canvas coordinates of the ideal image."""
        if not self.distorted:
            return u, v
        import cv2

        p = cv2.undistortPoints(np.array([[[u, v]]], float), self.K, self.D, P=self.K,
                                criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10))
        return float(p[0, 0, 0]) + self.m, float(p[0, 0, 1]) + self.m

    def to_raw(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Canvas coordinates of the ideal image -> raw pixels (arrays; NaN stays NaN)."""
        u = np.asarray(u, float)
        v = np.asarray(v, float)
        if not self.distorted:
            return u, v
        import cv2

        ok = np.isfinite(u) & np.isfinite(v)
        ru, rv = np.full(u.shape, np.nan), np.full(v.shape, np.nan)
        if ok.any():
            obj = np.column_stack([(u[ok] - self.m - self.K[0, 2]) / self.K[0, 0],
                                   (v[ok] - self.m - self.K[1, 2]) / self.K[1, 1],
                                   np.ones(int(ok.sum()))])
            p, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), self.K, self.D)
            ru[ok], rv[ok] = p[:, 0, 0], p[:, 0, 1]
        return ru, rv

    def region(self, gray: np.ndarray, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
        """The ideal image's pixels ``[y0:y1, x0:x1]`` (canvas coordinates), float32."""
        if not self.distorted:
            return gray[y0:y1, x0:x1].astype(np.float32)
        import cv2

        mx, my = self.mapx[y0:y1, x0:x1], self.mapy[y0:y1, x0:x1]
        H, W = gray.shape
        ax0 = min(max(int(math.floor(float(mx.min()))) - 1, 0), W - 2)
        ay0 = min(max(int(math.floor(float(my.min()))) - 1, 0), H - 2)
        ax1 = max(min(int(math.ceil(float(mx.max()))) + 2, W), ax0 + 2)
        ay1 = max(min(int(math.ceil(float(my.max()))) + 2, H), ay0 + 2)
        crop = gray[ay0:ay1, ax0:ax1].astype(np.float32)   # float, so remap keeps sub-levels
        return cv2.remap(crop, mx - np.float32(ax0), my - np.float32(ay0), cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE)

    def reduced(self, gray: np.ndarray, f: int) -> np.ndarray:
        """The whole ideal image reduced ``f`` times (float32, ``(H // f, W // f)`` of the
        canvas): the raw image area-reduced, then undistorted through the map sampled at every
        ``f``-th canvas pixel (cached), for the whole-frame re-detection."""
        import cv2

        w, h = self.ideal_size
        nx, ny = w // f, h // f
        H, W = gray.shape
        small = cv2.resize(gray.astype(np.float32), (W // f, H // f), interpolation=cv2.INTER_AREA)
        if not self.distorted:
            return small[:ny, :nx]
        key = (f, nx, ny)
        if getattr(self, "_small_maps", (None,))[0] != key:
            mx = (self.mapx[:ny * f:f, :nx * f:f] + 0.5) / f - 0.5
            my = (self.mapy[:ny * f:f, :nx * f:f] + 0.5) / f - 0.5
            self._small_maps = (key, mx.astype(np.float32), my.astype(np.float32))
        _, mx, my = self._small_maps
        return cv2.remap(small, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    def patch(self, gray: np.ndarray, size: int, u: float, v: float) -> np.ndarray:
        """Square ``size`` x ``size`` patch of the ideal image centred (sub-pixel) at (u, v)."""
        import cv2

        if not self.distorted:
            return cv2.getRectSubPix(gray, (size, size), (float(u), float(v)),
                                     patchType=cv2.CV_32F)
        x0, y0 = int(math.floor(u)) - size // 2 - 2, int(math.floor(v)) - size // 2 - 2
        W, H = self.ideal_size
        x0 = min(max(x0, 0), W - size - 5)
        y0 = min(max(y0, 0), H - size - 5)
        reg = self.region(gray, x0, y0, x0 + size + 5, y0 + size + 5)
        return cv2.getRectSubPix(reg, (size, size), (float(u - x0), float(v - y0)))


def read_patch(gray: np.ndarray, size: int, u: float, v: float, lens: "Lens | None" = None
           ) -> np.ndarray:
    """Square ``size`` x ``size`` patch centred (sub-pixel, bilinear) at ``(u, v)``."""
    import cv2

    if lens is not None:
        return lens.patch(gray, size, u, v)
    return cv2.getRectSubPix(gray, (size, size), (float(u), float(v)), patchType=cv2.CV_32F)


def image_size(gray: np.ndarray, lens: "Lens | None") -> tuple[int, int]:
    """(width, height) of the image the search runs in (the undistorted canvas with a lens)."""
    return lens.ideal_size if lens is not None else (gray.shape[1], gray.shape[0])


def read_region(gray: np.ndarray, lens: "Lens | None", x0: int, y0: int, x1: int,
            y1: int) -> np.ndarray:
    """The box ``[y0:y1, x0:x1]`` of the (undistorted, with a lens) image as float32."""
    if lens is not None:
        return lens.region(gray, x0, y0, x1, y1)
    return gray[y0:y1, x0:x1].astype(np.float32)
