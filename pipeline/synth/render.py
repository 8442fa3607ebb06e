"""Camera renderer of the synthetic drives: an oblique pinhole view of a LEO Rover on a floor.

Conventions
-----------
* World frame: metres, ``z`` up, the floor is ``z = 0``. Body frame: ``x`` forward, ``y`` left,
  origin at the robot's geometric centre on the floor.
* Pixel coordinates follow OpenCV: the centre of pixel ``(col, row)`` is at ``(u, v) = (col, row)``.
  A supersampled image with factor ``s`` has pixel centres at ``U = (u + 0.5) s - 0.5``.
* Frame ``k`` is exposed over ``[t_k - E/2, t_k + E/2]`` (``E`` = exposure); ``t_k`` is its
  container timestamp, i.e. timestamps are **mid-exposure** times. Motion blur averages
  ``n_subframes`` renders at evenly spaced times inside the exposure.

The static scene (floor, optional occluder) is rendered once at the supersampled resolution; per
sub-frame only a region of interest around the robot is redrawn with OpenCV polygons and box-
filtered down (``INTER_AREA`` at an integer factor is an exact area average = anti-aliasing).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import cv2
import numpy as np

LIGHT_DIR = np.array([0.35, -0.45, 1.0]) / np.linalg.norm([0.35, -0.45, 1.0])
SHIFT_BITS = 6                     # fixed-point bits of polygon vertices (sub-pixel precision)
_SHIFT = float(1 << SHIFT_BITS)


# ----------------------------------------------------------------------------- camera
@dataclass(frozen=True)
class Camera:
    """Pinhole camera with OpenCV distortion ``(k1, k2, p1, p2, k3)``.

    ``R`` (3, 3) rotates world into camera coordinates (x right, y down, z forward),
    ``t`` (3,) the translation: ``X_cam = R X_world + t``.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    R: np.ndarray = field(repr=False)
    t: np.ndarray = field(repr=False)
    dist: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @staticmethod
    def look_at(position_m: Sequence[float], target_m: Sequence[float], *, width: int, height: int,
                hfov_deg: float, dist: Sequence[float] = (0, 0, 0, 0, 0)) -> "Camera":
        pos = np.asarray(position_m, float)
        fwd = np.asarray(target_m, float) - pos
        fwd /= np.linalg.norm(fwd)
        right = np.cross(fwd, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        down = np.cross(fwd, right)
        R = np.stack([right, down, fwd])
        f = (width / 2) / np.tan(np.radians(hfov_deg) / 2)
        return Camera(width=width, height=height, fx=f, fy=f, cx=(width - 1) / 2,
                      cy=(height - 1) / 2, R=R, t=-R @ pos, dist=tuple(float(d) for d in dist))

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    @property
    def position_m(self) -> np.ndarray:
        return -self.R.T @ self.t

    @property
    def distorted(self) -> bool:
        return any(d != 0 for d in self.dist)

    def to_camera(self, P_world: np.ndarray) -> np.ndarray:
        """World points (n, 3) -> camera coordinates (n, 3)."""
        return P_world @ self.R.T + self.t

    def project(self, P_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world points (n, 3) to pixels (n, 2) with distortion; also depth (n,) in m."""
        Pc = self.to_camera(np.asarray(P_world, float).reshape(-1, 3))
        z = Pc[:, 2]
        x, y = Pc[:, 0] / z, Pc[:, 1] / z
        k1, k2, p1, p2, k3 = self.dist
        r2 = x * x + y * y
        radial = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return np.stack([self.fx * xd + self.cx, self.fy * yd + self.cy], axis=1), z

    def pixel_rays(self, u_px: np.ndarray, v_px: np.ndarray) -> np.ndarray:
        """Unit-less world directions (n, 3) of the rays through pixels (undistorted first)."""
        pts = np.stack([u_px.ravel(), v_px.ravel()], axis=1).astype(np.float64).reshape(-1, 1, 2)
        if self.distorted:
            crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-12)
            norm = cv2.undistortPoints(pts, self.K, np.array(self.dist), None, None, criteria=crit)
            norm = norm.reshape(-1, 2)
        else:
            norm = np.stack([(pts[:, 0, 0] - self.cx) / self.fx, (pts[:, 0, 1] - self.cy) / self.fy], 1)
        d_cam = np.concatenate([norm, np.ones((norm.shape[0], 1))], axis=1)
        return d_cam @ self.R  # R^T applied to row vectors


# ----------------------------------------------------------------------------- scene
@dataclass(frozen=True)
class MarkerSpec:
    """A coloured disc with a white ring, lying flat at ``height_m`` on the robot; or, with
    ``aruco = (dictionary, id, size_m)``, an ArUco tag there instead, its x-axis
    ``tag_yaw_rad`` from the robot's forward axis."""

    body_xy_m: tuple[float, float] = (-0.04, 0.0)
    height_m: float = 0.18
    disc_radius_m: float = 0.04
    ring_radius_m: float = 0.06
    color_bgr: tuple[int, int, int] = (40, 40, 215)
    ring_bgr: tuple[int, int, int] = (245, 245, 245)
    aruco: tuple[str, int, float] | None = None
    tag_yaw_rad: float = 0.0


@dataclass(frozen=True)
class FloorTagsSpec:
    """ArUco tags lying on the floor: ``tags`` = ((id, x_m, y_m, yaw_rad), ...) of their centres."""

    dictionary: str = "DICT_4X4_50"
    size_m: float = 0.15
    tags: tuple[tuple[int, float, float, float], ...] = ()


@dataclass(frozen=True)
class OccluderSpec:
    """A static vertical pole (box) standing on the floor: centre ``xy_m``, footprint, height."""

    xy_m: tuple[float, float]
    size_m: tuple[float, float] = (0.07, 0.07)
    height_m: float = 1.4
    color_bgr: tuple[int, int, int] = (95, 110, 120)


@dataclass(frozen=True)
class RenderSpec:
    """How a drive is filmed (image formation tunables)."""

    width: int = 640
    height: int = 480
    fps: float = 30.0
    supersample: int = 4
    n_subframes: int = 6
    exposure_frac: float = 0.5          # exposure as a fraction of the frame period
    noise_read_dn: float = 1.5          # read noise std (8-bit digital numbers)
    noise_shot_gain: float = 0.25       # shot-noise variance per DN of signal
    flicker_amp: float = 0.03           # mains lighting flicker (relative amplitude)
    flicker_hz: float = 100.0
    drift_amp: float = 0.02             # slow auto-exposure drift (relative amplitude)
    drift_hz: float = 0.23
    vignette: float = 0.25              # relative darkening in the corners
    crf: int = 23                       # H.264 quality (lower = better, larger)
    clean: bool = False                 # no blur, noise, flicker, vignette (tests)


def _box(cx, cy, cz, lx, ly, lz):
    """Vertices (8, 3) and quad faces (6, 4) with outward normals (6, 3) of a box."""
    hx, hy, hz = lx / 2, ly / 2, lz / 2
    v = np.array([[cx + sx * hx, cy + sy * hy, cz + sz * hz]
                  for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    # index = 4*ix + 2*iy + iz
    faces = np.array([[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]])
    normals = np.array([[-1, 0, 0], [1, 0, 0], [0, -1, 0], [0, 1, 0], [0, 0, -1], [0, 0, 1]], float)
    return v, faces, normals


@dataclass
class RobotMesh:
    """The LEO Rover as convex parts in the body frame; wheels are cylinders with spokes."""

    boxes: list = field(default_factory=list)       # (vertices, faces, normals, colour)
    wheel_centres: np.ndarray = None                # (4, 3) FL FR RL RR
    wheel_radius_m: float = 0.064
    wheel_width_m: float = 0.08
    n_seg: int = 20


def leo_mesh(*, wheelbase_m: float = 0.305, track_m: float = 0.358, body_length_m: float = 0.414,
             wheel_radius_m: float = 0.064, deck_top_m: float = 0.18) -> RobotMesh:
    """A LEO-Rover-sized robot: chassis, deck plate (``body_length_m`` long), rockers, 4 wheels."""
    a, b = wheelbase_m / 2, track_m / 2
    mesh = RobotMesh(wheel_radius_m=wheel_radius_m)
    mesh.boxes.append(_box(0, 0, 0.11, 0.36, 0.25, 0.10) + ((70, 70, 72),))           # chassis
    mesh.boxes.append(_box(0, 0, deck_top_m - 0.01, body_length_m, 0.30, 0.02) + ((48, 48, 52),))
    mesh.boxes.append(_box(0.17, 0, deck_top_m + 0.02, 0.07, 0.10, 0.04) + ((35, 120, 200),))  # camera box
    for side in (1, -1):
        mesh.boxes.append(_box(0, side * (b - 0.055), wheel_radius_m + 0.01, 2 * a + 0.02, 0.02, 0.03)
                          + ((30, 30, 30),))                                           # rocker
    mesh.wheel_centres = np.array([[a, b, wheel_radius_m], [a, -b, wheel_radius_m],
                                   [-a, b, wheel_radius_m], [-a, -b, wheel_radius_m]])
    return mesh


def pose_transform(x_m: float, y_m: float, yaw_rad: float, P_body: np.ndarray) -> np.ndarray:
    """Body-frame points (n, 3) -> world (n, 3)."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    out = np.empty_like(P_body, dtype=float)
    out[:, 0] = x_m + c * P_body[:, 0] - s * P_body[:, 1]
    out[:, 1] = y_m + s * P_body[:, 0] + c * P_body[:, 1]
    out[:, 2] = P_body[:, 2]
    return out


def _shade(color, normal_world, gain=1.0):
    lam = max(0.0, float(normal_world @ LIGHT_DIR))
    k = (0.45 + 0.55 * lam) * gain
    return tuple(float(c) * k for c in color)


def marker_circle_world(pose: tuple[float, float, float], marker: MarkerSpec, radius_m: float,
                        n: int = 96) -> np.ndarray:
    """World points (n, 3) on a circle of the marker plane around the marker centre."""
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    P = np.stack([marker.body_xy_m[0] + radius_m * np.cos(ang),
                  marker.body_xy_m[1] + radius_m * np.sin(ang),
                  np.full(n, marker.height_m)], axis=1)
    return pose_transform(*pose, P)


def tag_pose_world(pose: tuple[float, float, float], marker: MarkerSpec) -> tuple[float, float, float]:
    """(x, y, yaw) of the marker's centre and of the tag's x-axis in the world."""
    c = marker_centre_world(pose, marker)
    return float(c[0]), float(c[1]), float(pose[2] + marker.tag_yaw_rad)


def marker_polygons_world(pose: tuple[float, float, float], marker: MarkerSpec) -> list:
    """The marker's polygons ``[(world points (k, 3), colour), ...]`` to paint in order."""
    if marker.aruco is None:
        return [(marker_circle_world(pose, marker, marker.ring_radius_m), marker.ring_bgr),
                (marker_circle_world(pose, marker, marker.disc_radius_m), marker.color_bgr)]
    from pipeline.synth.tags import place, tag_polygons

    x, y, yaw = tag_pose_world(pose, marker)
    return [(place(P, x, y, yaw, marker.height_m), col)
            for P, col in tag_polygons(marker.aruco[0], marker.aruco[1], marker.aruco[2])]


def marker_centre_world(pose: tuple[float, float, float], marker: MarkerSpec) -> np.ndarray:
    return pose_transform(*pose, np.array([[marker.body_xy_m[0], marker.body_xy_m[1],
                                            marker.height_m]]))[0]


# ----------------------------------------------------------------------------- floor
def floor_texture(X: np.ndarray, Y: np.ndarray, seed: int = 7) -> np.ndarray:
    """Laminate-plank floor colour (…, 3) BGR float in [0, 255] at world points ``X, Y`` (m)."""
    rng = np.random.default_rng(seed)
    noise = cv2.GaussianBlur(rng.random((256, 256)).astype(np.float32), (0, 0), 1.2)
    noise = (noise - noise.mean()) / (noise.std() + 1e-9)
    plank_w, plank_l = 0.19, 1.2
    row = np.floor(Y / plank_w)
    offset = (row * 0.37 % 1.0) * plank_l
    col = np.floor((X + offset) / plank_l)
    plank_id = (row * 7919 + col * 104729) % 997
    tone = 0.85 + 0.3 * ((plank_id * 0.618) % 1.0)
    # wood grain along the plank (x), from the noise texture, stretched
    gu = ((X + offset) * 9.0 + plank_id * 3.1) % 256
    gv = (Y * 160.0) % 256
    grain = cv2.remap(noise, gu.astype(np.float32), gv.astype(np.float32), cv2.INTER_LINEAR,
                      borderMode=cv2.BORDER_WRAP)
    fine = cv2.remap(noise, ((X * 300.0) % 256).astype(np.float32), ((Y * 300.0) % 256).astype(np.float32),
                     cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    shade = tone * (1 + 0.06 * grain + 0.03 * fine)
    # gaps between planks
    fy = (Y / plank_w) % 1.0
    fx = ((X + offset) / plank_l) % 1.0
    gap = np.minimum(np.minimum(fy, 1 - fy) * plank_w, np.minimum(fx, 1 - fx) * plank_l)
    shade = shade * np.where(gap < 0.0025, 0.55, 1.0)
    # a soft pool of light around the origin of the set
    light = 0.82 + 0.25 * np.exp(-((X - 1.5) ** 2 + (Y - 0.5) ** 2) / 8.0)
    base = np.array([95.0, 140.0, 178.0])  # warm oak in BGR
    return np.clip(shade[..., None] * light[..., None] * base, 0, 255)


def render_floor(camera: Camera, supersample: int, seed: int = 7) -> np.ndarray:
    """Floor image at the supersampled resolution, float32 (H*s, W*s, 3)."""
    s = supersample
    Hs, Ws = camera.height * s, camera.width * s
    U, V = np.meshgrid((np.arange(Ws) + 0.5) / s - 0.5, (np.arange(Hs) + 0.5) / s - 0.5)
    d = camera.pixel_rays(U, V)
    C = camera.position_m
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = -C[2] / d[:, 2]
    hit = lam > 0
    X = np.where(hit, C[0] + lam * d[:, 0], 0.0).reshape(Hs, Ws)
    Y = np.where(hit, C[1] + lam * d[:, 1], 0.0).reshape(Hs, Ws)
    img = floor_texture(X, Y, seed)
    img[~hit.reshape(Hs, Ws)] = (200, 205, 210)   # wall beyond the horizon
    return img.astype(np.float32)


# ----------------------------------------------------------------------------- drawing
def _to_fixed(uv_px: np.ndarray, s: int, origin_ss: tuple[int, int]) -> np.ndarray:
    """Final-resolution pixel coordinates -> fixed-point supersampled ROI coordinates."""
    U = (uv_px + 0.5) * s - 0.5 - np.asarray(origin_ss, float)
    return np.round(U * _SHIFT).astype(np.int32)


def _fill(img, uv_px, color, s, origin):
    cv2.fillPoly(img, [_to_fixed(uv_px, s, origin)], color, lineType=cv2.LINE_8, shift=SHIFT_BITS)


@dataclass
class Scene:
    """Everything static of one drive's video."""

    camera: Camera
    spec: RenderSpec
    mesh: RobotMesh
    marker: MarkerSpec
    occluder: OccluderSpec | None
    background_ss: np.ndarray = field(repr=False)     # float32 (H s, W s, 3): floor + occluder
    occluder_alpha_ss: np.ndarray | None = field(repr=False)   # float32 (H s, W s) or None
    background: np.ndarray = field(repr=False)        # float32 (H, W, 3)
    vignette: np.ndarray = field(repr=False)          # float32 (H, W, 1)
    noise_bank: np.ndarray | None = field(default=None, repr=False)


def _box_faces_world(verts_w, faces, normals_w, color, camera: Camera):
    """Visible faces of a convex box: list of (depth, world polygon, colour)."""
    C = camera.position_m
    out = []
    for f, n in zip(faces, normals_w):
        P = verts_w[f]
        centre = P.mean(axis=0)
        if n @ (C - centre) > 1e-9:
            out.append((np.linalg.norm(C - centre), P, _shade(color, n)))
    return out


def _subdivide(P: np.ndarray, n: int) -> np.ndarray:
    """Insert points along each edge of a closed 3-D polygon (so distortion bends edges)."""
    if n <= 1:
        return P
    Q = np.roll(P, -1, axis=0)
    t = (np.arange(n) / n)[None, :, None]
    return (P[:, None, :] * (1 - t) + Q[:, None, :] * t).reshape(-1, 3)


def build_scene(camera: Camera, spec: RenderSpec, mesh: RobotMesh, marker: MarkerSpec,
                occluder: OccluderSpec | None = None, *, floor_seed: int = 7,
                plain_floor: bool = False, floor_tags: FloorTagsSpec | None = None) -> Scene:
    """Render the static parts once (floor and its tags, occluder, vignette); ``plain_floor`` =
    uniform grey."""
    s = spec.supersample
    if plain_floor:
        bg = np.full((camera.height * s, camera.width * s, 3), 128.0, np.float32)
    else:
        bg = render_floor(camera, s, floor_seed)
    if floor_tags is not None:
        from pipeline.synth.tags import place, tag_polygons

        nsub = 8 if camera.distorted else 1
        for tag_id, x, y, yaw in floor_tags.tags:
            for P, col in tag_polygons(floor_tags.dictionary, tag_id, floor_tags.size_m):
                uv, _ = camera.project(_subdivide(place(P, x, y, yaw, 0.0), nsub))
                _fill(bg, uv, col, s, (0, 0))
    alpha = None
    if occluder is not None:
        ox, oy = occluder.xy_m
        v, faces, normals = _box(ox, oy, occluder.height_m / 2, occluder.size_m[0], occluder.size_m[1],
                                 occluder.height_m)
        polys = _box_faces_world(v, faces, normals, occluder.color_bgr, camera)
        mask = np.zeros(bg.shape[:2], np.float32)
        nsub = 8 if camera.distorted else 1
        for _, P, col in sorted(polys, key=lambda e: -e[0]):
            uv, _ = camera.project(_subdivide(P, nsub))
            _fill(bg, uv, col, s, (0, 0))
            _fill(mask, uv, 1.0, s, (0, 0))
        alpha = mask
    small = cv2.resize(bg, (camera.width, camera.height), interpolation=cv2.INTER_AREA)
    yy, xx = np.mgrid[0:camera.height, 0:camera.width].astype(np.float32)
    r2 = ((xx - camera.cx) / (camera.width / 2)) ** 2 + ((yy - camera.cy) / (camera.height / 2)) ** 2
    vig = (1.0 - spec.vignette * r2 / 2.0)[..., None].astype(np.float32)
    return Scene(camera=camera, spec=spec, mesh=mesh, marker=marker, occluder=occluder,
                 background_ss=bg, occluder_alpha_ss=alpha, background=small, vignette=vig)


def robot_polygons(scene: Scene, pose: tuple[float, float, float], wheel_angles_rad: np.ndarray):
    """World polygons of the robot and its shadow at one instant.

    Returns ``(shadow polygon (n, 3), parts)`` where ``parts`` is a list of
    ``(depth_m, [(world polygon (k, 3), colour BGR), ...])`` to paint far to near.
    """
    cam, mesh = scene.camera, scene.mesh
    C = cam.position_m
    yaw = pose[2]
    c, s_ = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1.0]])
    parts = []
    for v, faces, normals, color in mesh.boxes:
        vw = pose_transform(*pose, v)
        polys = _box_faces_world(vw, faces, normals @ rot.T, color, cam)
        if polys:
            centre = vw.mean(axis=0)
            parts.append((np.linalg.norm(C - centre), [(P, col) for _, P, col in
                                                       sorted(polys, key=lambda e: -e[0])]))
    # wheels: cylinders along the body y axis with three rotating spokes on each face
    n = mesh.n_seg
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    R_, W = mesh.wheel_radius_m, mesh.wheel_width_m
    for k, wc in enumerate(mesh.wheel_centres):
        side = 1.0 if wc[1] > 0 else -1.0
        ring = np.stack([wc[0] + R_ * np.cos(ang), np.zeros(n), wc[2] + R_ * np.sin(ang)], 1)
        outer = ring.copy(); outer[:, 1] = wc[1] + side * W / 2
        inner = ring.copy(); inner[:, 1] = wc[1] - side * W / 2
        ow, iw = pose_transform(*pose, outer), pose_transform(*pose, inner)
        centre_w = pose_transform(*pose, wc[None])[0]
        polys = []
        # tread quads
        tread = []
        for j in range(n):
            jn = (j + 1) % n
            quad = np.array([ow[j], ow[jn], iw[jn], iw[j]])
            nb = np.array([np.cos(ang[j] + np.pi / n), 0.0, np.sin(ang[j] + np.pi / n)]) @ rot.T
            qc = quad.mean(axis=0)
            if nb @ (C - qc) > 0:
                tread.append((np.linalg.norm(C - qc), quad, _shade((28, 28, 30), nb)))
        for face, sgn in ((ow, side), (iw, -side)):
            nf = np.array([0.0, sgn, 0.0]) @ rot.T
            if nf @ (C - face.mean(axis=0)) > 0:
                polys.append((face, _shade((40, 40, 44), nf)))
                theta = wheel_angles_rad[k]
                for sp in range(3):
                    a0 = -theta + sp * 2 * np.pi / 3   # forward spin turns the spokes clockwise seen from the left
                    hub = np.array([[0.012, 0.2 * R_], [0.012, 0.8 * R_], [-0.012, 0.8 * R_], [-0.012, 0.2 * R_]])
                    ca, sa = np.cos(a0), np.sin(a0)
                    xz = np.stack([hub[:, 0] * ca - hub[:, 1] * sa, hub[:, 0] * sa + hub[:, 1] * ca], 1)
                    yb = wc[1] + sgn * (W / 2 + 0.001)
                    spoke = np.stack([wc[0] + xz[:, 0], np.full(4, yb), wc[2] + xz[:, 1]], 1)
                    polys.append((pose_transform(*pose, spoke), _shade((150, 150, 150), nf)))
        items = [(q, col) for _, q, col in sorted(tread, key=lambda e: -e[0])] + polys
        parts.append((np.linalg.norm(C - centre_w), items))
    parts.sort(key=lambda e: -e[0])
    a, b = scene.mesh.wheel_centres[0, 0], scene.mesh.wheel_centres[0, 1]
    shadow = pose_transform(*pose, np.array([[a + 0.08, b + 0.05, 0], [-a - 0.08, b + 0.05, 0],
                                             [-a - 0.08, -b - 0.05, 0], [a + 0.08, -b - 0.05, 0]]))
    return shadow, parts


def _roi_of(uv_list: list[np.ndarray], cam: Camera, pad: int = 4) -> tuple[int, int, int, int] | None:
    allp = np.concatenate(uv_list)
    u0 = int(np.floor(allp[:, 0].min())) - pad
    v0 = int(np.floor(allp[:, 1].min())) - pad
    u1 = int(np.ceil(allp[:, 0].max())) + pad + 1
    v1 = int(np.ceil(allp[:, 1].max())) + pad + 1
    u0, v0 = max(u0, 0), max(v0, 0)
    u1, v1 = min(u1, cam.width), min(v1, cam.height)
    if u1 <= u0 or v1 <= v0:
        return None
    return u0, v0, u1, v1


def _project_many(cam: Camera, polys: list[np.ndarray]) -> list[np.ndarray]:
    """Project a list of world polygons with one call; returns their pixel polygons."""
    sizes = [len(P) for P in polys]
    uv, _ = cam.project(np.concatenate(polys))
    return np.split(uv, np.cumsum(sizes)[:-1])


def render_subframes(scene: Scene, poses: Sequence[tuple[float, float, float]],
                     wheel_angles: Sequence[np.ndarray]) -> tuple[np.ndarray, tuple | None]:
    """Average of sub-frame renders of the robot over the static background.

    The soft contact shadow is drawn once, at the middle sub-frame's pose (its blur is
    negligible next to its softness). Returns the frame (H, W, 3) float32 in [0, 255] before
    sensor effects, and the ROI ``(u0, v0, u1, v1)`` that was redrawn (None if off-image).
    """
    cam, s = scene.camera, scene.spec.supersample
    nsub_edge = 6 if cam.distorted else 1
    prepared = []
    uvs = []
    shadow_uv = None
    for j, (pose, theta) in enumerate(zip(poses, wheel_angles)):
        shadow, parts = robot_polygons(scene, pose, theta)
        polys = [_subdivide(P, nsub_edge) if len(P) <= 4 else P for _, items in parts for P, _ in items]
        cols = [col for _, items in parts for _, col in items]
        for P, col in marker_polygons_world(pose, scene.marker):
            polys.append(_subdivide(P, nsub_edge) if len(P) <= 4 else P)
            cols.append(col)
        if j == len(poses) // 2:
            polys.append(_subdivide(shadow, nsub_edge))
        uv = _project_many(cam, polys)
        if j == len(poses) // 2:
            shadow_uv = uv.pop()
            uvs.append(shadow_uv)
        prepared.append(list(zip(uv, cols)))
        uvs.extend(uv)
    frame = scene.background.copy()
    roi = _roi_of(uvs, cam, pad=6)
    if roi is None:
        return frame, None
    u0, v0, u1, v1 = roi
    ys, xs = slice(v0 * s, v1 * s), slice(u0 * s, u1 * s)
    origin = (u0 * s, v0 * s)
    acc = np.zeros((v1 - v0, u1 - u0, 3), np.float32)
    bg = scene.background_ss[ys, xs].copy()
    # soft contact shadow, once per frame, at 1/s resolution
    m = np.zeros(bg.shape[:2], np.float32)
    _fill(m, shadow_uv, 1.0, s, origin)
    m = cv2.resize(m, (u1 - u0, v1 - v0), interpolation=cv2.INTER_AREA)
    m = cv2.GaussianBlur(m, (0, 0), 2.5)
    m = cv2.resize(m, (bg.shape[1], bg.shape[0]), interpolation=cv2.INTER_LINEAR)
    shaded = bg * (1.0 - 0.45 * m)[..., None]
    al = None if scene.occluder_alpha_ss is None else scene.occluder_alpha_ss[ys, xs][..., None]
    for items in prepared:
        patch = shaded.copy()
        for uv, col in items:
            _fill(patch, uv, col, s, origin)
        if al is not None:
            patch = patch * (1 - al) + bg * al
        acc += cv2.resize(patch, (u1 - u0, v1 - v0), interpolation=cv2.INTER_AREA)
    frame[v0:v1, u0:u1] = acc / len(prepared)
    return frame, roi


def marker_visible_fraction(scene: Scene, pose: tuple[float, float, float]) -> float:
    """Fraction of the marker (ring included) inside the image and not behind the occluder."""
    cam, s = scene.camera, scene.spec.supersample
    outline = marker_polygons_world(pose, scene.marker)[0][0]    # the ring, or the quiet zone
    uv, _ = cam.project(_subdivide(outline, 8) if len(outline) <= 4 else outline)
    u0, v0 = np.floor(uv.min(axis=0)).astype(int) - 2
    u1, v1 = np.ceil(uv.max(axis=0)).astype(int) + 3
    w, h = (u1 - u0) * s, (v1 - v0) * s
    m = np.zeros((h, w), np.float32)
    _fill(m, uv, 1.0, s, (u0 * s, v0 * s))
    total = m.sum()
    if total <= 0:
        return 0.0
    # inside the image
    X0, Y0 = max(u0, 0) * s, max(v0, 0) * s
    X1, Y1 = min(u1, cam.width) * s, min(v1, cam.height) * s
    vis = np.zeros_like(m)
    if X1 > X0 and Y1 > Y0:
        sub = m[Y0 - v0 * s:Y1 - v0 * s, X0 - u0 * s:X1 - u0 * s]
        if scene.occluder_alpha_ss is not None:
            sub = sub * (1 - scene.occluder_alpha_ss[Y0:Y1, X0:X1])
        vis[Y0 - v0 * s:Y1 - v0 * s, X0 - u0 * s:X1 - u0 * s] = sub
    return float(vis.sum() / total)


_NOISE_PAD = 64


def _noise(scene: Scene, rng: np.random.Generator) -> np.ndarray:
    """Unit Gaussian noise (H, W, 3): a random window of a bank of pre-drawn noise frames."""
    H, W = scene.camera.height, scene.camera.width
    if scene.noise_bank is None:
        scene.noise_bank = rng.standard_normal((4, H + _NOISE_PAD, W + _NOISE_PAD, 3), dtype=np.float32)
    i = rng.integers(4)
    dy, dx = rng.integers(_NOISE_PAD, size=2)
    return scene.noise_bank[i, dy:dy + H, dx:dx + W]


def sensor_effects(frame: np.ndarray, scene: Scene, t_s: float, rng: np.random.Generator) -> np.ndarray:
    """Flicker (averaged over the exposure), vignetting, shot + read noise -> uint8 (H, W, 3)."""
    spec = scene.spec
    if spec.clean:
        return np.clip(np.rint(frame), 0, 255).astype(np.uint8)
    E = spec.exposure_frac / spec.fps
    w = 2 * np.pi * spec.flicker_hz
    # mean of sin(w t) over the exposure window = sin(w t) * sinc(w E / 2)
    flick = spec.flicker_amp * np.sin(w * t_s) * np.sinc(w * E / 2 / np.pi)
    drift = spec.drift_amp * np.sin(2 * np.pi * spec.drift_hz * t_s + 0.7)
    img = frame * scene.vignette * (1.0 + flick + drift)
    sd = np.sqrt(spec.noise_read_dn ** 2 + spec.noise_shot_gain * np.maximum(img, 0))
    img += _noise(scene, rng) * sd
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)
