"""The synthetic hard case of the tracker: a fast, turning robot whose marker a passing hand covers.

It reproduces the failure class of real lab footage (a small vehicle filmed as an image sequence:
tens of pixels of motion per frame, the body turning, motion blur, a hand passing in front) with an
exact truth, from the same truth simulator and renderer as the example drives:

* the robot (:func:`pipeline.synth.truth.simulate_truth`) drives a tight left turn at ~1 m/s;
  the marker sits at the front of the deck, so it sweeps round with the body's yaw;
* a low frame rate on small frames gives 30-70 px of marker motion per frame; each frame
  averages ``n_subframes`` renders over its exposure (motion blur of robot and hand alike);
* a hand (a skin-coloured palm with four fingers, drawn in the image) crosses the marker's path
  during a few frames, covering the marker in part, then entirely, then leaving it.

The truth per frame: the marker centre's exact projection at mid-exposure, and the fraction of
the marker (ring included) not covered by the hand nor outside the image (``visible_fraction``).

``write_hard_case(folder)`` writes it as a drive's image-sequence video: ``video/frame_NNNN.png``
plus ``truth/marker.csv``; :func:`hard_case` returns frames and truth in memory.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from pipeline.synth.render import (Camera, MarkerSpec, RenderSpec, _fill, build_scene, leo_mesh,
                                   marker_circle_world, marker_visible_fraction, render_subframes,
                                   sensor_effects)
from pipeline.synth.truth import CommandProfile, InitialPose, VehicleParams, simulate_truth
from pipeline.synth.write import calibration_points, click_errors, geometric_centre_pose

SKIN_BGR = (120, 160, 215)


@dataclass(frozen=True)
class HandSpec:
    """A hand passing in front of the camera, drawn in the image (px).

    The palm's centre moves on a straight line from ``start_px`` to ``end_px`` between the video
    times ``t0_s`` and ``t1_s`` (before and after: out of view); the fingers point along
    ``finger_dir_rad`` (image angle).
    """

    start_px: tuple[float, float]
    end_px: tuple[float, float]
    t0_s: float
    t1_s: float
    palm_px: tuple[float, float] = (20.0, 26.0)    # palm half-axes
    finger_len_px: float = 30.0
    finger_width_px: float = 7.0
    finger_dir_rad: float = -2.0

    def centre_at(self, t_s: float) -> tuple[float, float] | None:
        if not self.t0_s <= t_s <= self.t1_s:
            return None
        a = (t_s - self.t0_s) / (self.t1_s - self.t0_s)
        return (self.start_px[0] + a * (self.end_px[0] - self.start_px[0]),
                self.start_px[1] + a * (self.end_px[1] - self.start_px[1]))

    def polygons(self, t_s: float) -> list[np.ndarray]:
        """The hand's outline polygons (palm, four fingers) at ``t_s``, px; empty when away."""
        c = self.centre_at(t_s)
        if c is None:
            return []
        cu, cv = c
        d = np.array([np.cos(self.finger_dir_rad), np.sin(self.finger_dir_rad)])
        n = np.array([-d[1], d[0]])
        ang = np.linspace(0, 2 * np.pi, 48, endpoint=False)
        a, b = self.palm_px
        palm = (np.array([cu, cv]) + np.outer(a * np.cos(ang), n) + np.outer(b * np.sin(ang), d))
        polys = [palm]
        for k, off in enumerate((-1.5, -0.5, 0.5, 1.5)):
            base = np.array([cu, cv]) + d * b * 0.8 + n * off * self.finger_width_px * 1.15
            length = self.finger_len_px * (0.8 if k in (0, 3) else 1.0)
            w = self.finger_width_px / 2
            polys.append(np.array([base - n * w, base - n * w + d * length,
                                   base + n * w + d * length, base + n * w]))
        return polys


@dataclass(frozen=True)
class HardCase:
    """The hard case's truth, camera and filming parameters.

    The robot turns left on a ~0.6 m circle at ~0.8 m/s (yaw rate ~1.4 rad/s); the camera looks
    down from 1.5 m (~150 px/m), so at 2.5 frames/s the marker moves ~50 px and turns ~33 degrees
    per frame. The hand's palm is over the marker at ``hand_frame`` (palm centre
    ``hand_offset_px`` from the marker's truth position then) and moves
    ``hand_velocity_px_per_frame``; it is in view for ``hand_frames`` frames around that.
    """

    vehicle: VehicleParams = VehicleParams(mu=0.9, torque_limit_Nm=1.2, kp_Nms=0.4, ki_Nm=4.0)
    profile: CommandProfile = CommandProfile.trapezoid(0.2, 0.3, 12.0, 0.3, 0.45, 1.35)
    pose: InitialPose = InitialPose(0.0, 0.0, 0.0)
    camera_position_m: tuple[float, float, float] = (0.0, 0.15, 1.5)
    camera_target_m: tuple[float, float, float] = (0.0, 0.6, 0.0)
    hfov_deg: float = 72.0
    marker: MarkerSpec = MarkerSpec(body_xy_m=(0.06, 0.0))
    render: RenderSpec = RenderSpec(width=320, height=240, fps=2.5, supersample=3, n_subframes=5,
                                    exposure_frac=0.1)
    video_start_s: float = 0.7
    n_frames: int = 24
    hand_frame: int = 10
    hand_offset_px: tuple[float, float] = (-10.0, -5.0)
    hand_velocity_px_per_frame: tuple[float, float] = (45.0, 10.0)
    hand_frames: float = 5.0
    # a user's click (marker.center_px, every calibration point) lands this far off the true
    # point, in a random direction (as the example drives' clicks)
    click_error_px: tuple[float, float] = (0.5, 1.1)
    seed: int = 5


def _place_hand(case: HardCase, sol, cam: Camera, t_sim_s: float) -> HandSpec:
    """The hand's path: over the marker at ``case.hand_frame``, in view ``case.hand_frames``."""
    pose = tuple(geometric_centre_pose(sol, np.array([t_sim_s]))[0])
    uv = cam.project(marker_circle_world(pose, case.marker, 0.0, n=1))[0][0]
    fps = case.render.fps
    t_mid = case.hand_frame / fps
    half = case.hand_frames / 2
    c = np.array(uv) + np.array(case.hand_offset_px)
    vel = np.array(case.hand_velocity_px_per_frame)
    return HandSpec(start_px=tuple(c - half * vel), end_px=tuple(c + half * vel),
                    t0_s=t_mid - half / fps, t1_s=t_mid + half / fps)


def _hand_alpha(hand: HandSpec, t_s: float, shape: tuple[int, int], s: int) -> np.ndarray | None:
    """Coverage (H, W) in [0, 1] of the hand at ``t_s`` (anti-aliased by supersampling ``s``)."""
    polys = hand.polygons(t_s)
    if not polys:
        return None
    h, w = shape
    m = np.zeros((h * s, w * s), np.float32)
    for P in polys:
        _fill(m, P, 1.0, s, (0, 0))
    return cv2.resize(m, (w, h), interpolation=cv2.INTER_AREA)


def _hand_covered_fraction(hand: HandSpec, t_s: float, marker_uv: np.ndarray) -> float:
    """Fraction of the marker outline's area (image polygon) under the hand at ``t_s``."""
    polys = hand.polygons(t_s)
    if not polys:
        return 0.0
    s = 4
    u0, v0 = np.floor(marker_uv.min(axis=0)).astype(int) - 2
    u1, v1 = np.ceil(marker_uv.max(axis=0)).astype(int) + 3
    shape = ((v1 - v0) * s, (u1 - u0) * s)
    mk = np.zeros(shape, np.float32)
    _fill(mk, marker_uv, 1.0, s, (u0 * s, v0 * s))
    hm = np.zeros(shape, np.float32)
    for P in polys:
        _fill(hm, P, 1.0, s, (u0 * s, v0 * s))
    total = float(mk.sum())
    return float((mk * hm).sum() / total) if total else 0.0


def hard_case(case: HardCase = HardCase()) -> tuple[list[np.ndarray], pd.DataFrame, dict]:
    """Render the hard case.

    Returns
    -------
    frames : list of ndarray (H, W, 3) uint8, BGR
    truth : DataFrame
        ``frame, t_video_s, u_px, v_px, visible_fraction, yaw_rad, speed_px_per_frame``: the
        marker centre's exact projection at mid-exposure (OpenCV pixel centres), its uncovered
        fraction, the robot's heading (world frame), and the marker's image displacement
        since the previous frame.
    info : dict
        ``fps``, ``radius_px`` (the ring's mean image radius in frame 0), ``width``, ``height``,
        and ``meta``: a ``drive.yaml`` as a user would write it (a homography calibration from
        clicked floor-grid points at the marker's height, the marker clicked in frame 0, both
        with a click's error, ``video.fps``).
    """
    spec = case.render
    fps = spec.fps
    t_video = np.arange(case.n_frames) / fps
    t_sim = case.video_start_s + t_video
    E = spec.exposure_frac / fps
    sol = simulate_truth(case.vehicle, case.profile, float(t_sim[-1] + E), case.pose)
    cam = Camera.look_at(case.camera_position_m, case.camera_target_m, width=spec.width,
                         height=spec.height, hfov_deg=case.hfov_deg)
    mesh = leo_mesh(wheelbase_m=case.vehicle.wheelbase_m, track_m=case.vehicle.track_m,
                    body_length_m=case.vehicle.body_length_m,
                    wheel_radius_m=case.vehicle.rolling_radius_m, deck_top_m=case.marker.height_m)
    # The subframes are rendered one by one (render_subframes with one pose) so the hand can be
    # composited at each subframe's own time: the hand is motion-blurred like the robot.
    scene = build_scene(cam, replace(spec, n_subframes=1), mesh, case.marker, None,
                        floor_seed=case.seed)
    rng = np.random.default_rng(case.seed)
    hand = _place_hand(case, sol, cam, t_sim[case.hand_frame])
    k_sub = spec.n_subframes
    offsets = ((np.arange(k_sub) + 0.5) / k_sub - 0.5) * E
    frames, rows = [], []
    for k, (tv, ts) in enumerate(zip(t_video, t_sim)):
        acc = np.zeros((spec.height, spec.width, 3), np.float32)
        for dt in offsets:
            pose = tuple(geometric_centre_pose(sol, np.array([ts + dt]))[0])
            wheels = sol.state(np.array([ts + dt]))[10:14, 0]
            img, _ = render_subframes(scene, [pose], [wheels])
            alpha = _hand_alpha(hand, tv + dt, (spec.height, spec.width), spec.supersample)
            if alpha is not None:
                img = img * (1 - alpha[..., None]) + np.array(SKIN_BGR, np.float32) * alpha[..., None]
            acc += img
        frames.append(sensor_effects(acc / k_sub, scene, float(ts), rng))
        pose = tuple(geometric_centre_pose(sol, np.array([ts]))[0])
        centre = marker_circle_world(pose, case.marker, 0.0, n=1)
        uv = cam.project(centre)[0][0]
        ring_uv = cam.project(marker_circle_world(pose, case.marker, case.marker.ring_radius_m))[0]
        in_image = marker_visible_fraction(scene, pose)
        covered = _hand_covered_fraction(hand, tv, ring_uv)
        rows.append((k, tv, uv[0], uv[1], in_image * (1 - covered), pose[2], ring_uv))
    truth = pd.DataFrame([r[:6] for r in rows], columns=["frame", "t_video_s", "u_px", "v_px",
                                                         "visible_fraction", "yaw_rad"])
    d = np.hypot(np.diff(truth["u_px"]), np.diff(truth["v_px"]))
    truth["speed_px_per_frame"] = np.concatenate([[np.nan], d])
    ring0 = rows[0][6]
    radius_px = float(np.mean(np.linalg.norm(ring0 - np.array([rows[0][2], rows[0][3]]), axis=1)))
    pw = sol.point_world(t_sim, case.marker.body_xy_m)
    # a floor grid of +-0.6 m around the circle's centre at the marker's height (in view)
    centre = np.array([(pw["x_m"].min() + pw["x_m"].max()) / 2, (pw["y_m"].min() + pw["y_m"].max()) / 2])
    clicks = np.random.default_rng([case.seed, 0xC1_1C])   # the clicks' own random stream
    cal_img, cal_world = calibration_points(cam, np.vstack([centre - 0.3, centre + 0.3]),
                                            case.marker.height_m, clicks, case.click_error_px)
    click = (truth.loc[0, ["u_px", "v_px"]].to_numpy(float)
             + click_errors(clicks, 1, case.click_error_px)[0])
    meta = {"robot": "leo_rover",
            "description": "synthetic hard case: fast turning robot, a hand passing in front",
            "video": {"fps": float(fps)},
            "calibration": {"image_points": cal_img.tolist(), "world_points": cal_world.tolist()},
            "marker": {"frame": 0, "center_px": [round(float(c), 2) for c in click],
                       "radius_px": round(radius_px, 1)}}
    return frames, truth, {"fps": fps, "radius_px": radius_px, "width": spec.width,
                           "height": spec.height, "meta": meta}


def write_hard_case(folder: str | Path, case: HardCase = HardCase()) -> dict:
    """Write the hard case as ``folder/video/frame_NNNN.png``, ``folder/drive.yaml`` and
    ``folder/truth/marker.csv`` (no wheel log: it tests the tracker alone).

    Returns the ``info`` of :func:`hard_case` with the truth table under ``truth``.
    """
    import yaml

    folder = Path(folder)
    frames, truth, info = hard_case(case)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "drive.yaml").write_text(yaml.safe_dump(info["meta"], sort_keys=False,
                                                      default_flow_style=None), encoding="utf-8")
    (folder / "video").mkdir(parents=True, exist_ok=True)
    (folder / "truth").mkdir(parents=True, exist_ok=True)
    for k, bgr in enumerate(frames):
        cv2.imwrite(str(folder / "video" / f"frame_{k:04d}.png"), bgr)
    truth.to_csv(folder / "truth" / "marker.csv", index=False, float_format="%.6f")
    return dict(info, truth=truth)
