"""ArUco tags for the renderer: a tag's cells as flat polygons in its own frame.

A tag lies flat, its centre at the origin of its frame, its x-axis along the marker image's
columns (left to right) and its y-axis against the image's rows (the image's top is +y), so a
tag seen from above reads as printed. It is ``size_m`` wide from black border to black
border, on a white quiet zone of one cell all round (ArUco finds the tag by that contrast).
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

BLACK_BGR = (28.0, 28.0, 30.0)
WHITE_BGR = (238.0, 238.0, 236.0)


@lru_cache(maxsize=None)
def tag_bits(dictionary: str, tag_id: int) -> np.ndarray:
    """The tag's cells (n, n) with its black border, 1 = white (OpenCV's marker image)."""
    import cv2

    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    n = d.markerSize + 2
    return (cv2.aruco.generateImageMarker(d, int(tag_id), n, borderBits=1) > 127).astype(np.uint8)


def tag_polygons(dictionary: str, tag_id: int, size_m: float) -> list[tuple[np.ndarray, tuple]]:
    """Polygons ``[(corners (4, 2) m in the tag frame, colour BGR), ...]`` to paint in order:
    the white quiet zone, the black square, then each white cell."""
    bits = tag_bits(dictionary, tag_id)
    n = bits.shape[0]
    cell = size_m / n

    def square(c0: float, c1: float, r0: float, r1: float) -> np.ndarray:
        # columns c0..c1 and rows r0..r1 of the marker image (cells), to the tag frame
        x0, x1 = c0 * cell - size_m / 2, c1 * cell - size_m / 2
        y0, y1 = size_m / 2 - r0 * cell, size_m / 2 - r1 * cell
        return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])

    out = [(square(-1, n + 1, -1, n + 1), WHITE_BGR), (square(0, n, 0, n), BLACK_BGR)]
    for r in range(n):
        for c in range(n):
            if bits[r, c]:
                out.append((square(c, c + 1, r, r + 1), WHITE_BGR))
    return out


def tag_corners_m(size_m: float) -> np.ndarray:
    """The tag's 4 corners (4, 2) in its frame, in OpenCV's order (the marker image's
    top-left, top-right, bottom-right, bottom-left)."""
    h = size_m / 2
    return np.array([[-h, h], [h, h], [h, -h], [-h, -h]])


def place(poly_m: np.ndarray, x_m: float, y_m: float, yaw_rad: float, z_m: float) -> np.ndarray:
    """Tag-frame polygon (k, 2) -> world points (k, 3) of a tag at (x, y, yaw), height z."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.column_stack([x_m + c * poly_m[:, 0] - s * poly_m[:, 1],
                            y_m + s * poly_m[:, 0] + c * poly_m[:, 1], np.full(len(poly_m), z_m)])
