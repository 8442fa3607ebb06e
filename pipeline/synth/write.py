"""Write a synthetic drive folder ``<out_dir>/<drive_id>/`` exactly per docs/formats.md, "A drive", with truth.

The drive is built in a hidden temporary folder beside the target and renamed into place, so a
failed generation never leaves a partial drive behind.
"""
from __future__ import annotations

import logging
import shutil
import time
import zlib
from dataclasses import asdict, replace
from pathlib import Path

import av
import numpy as np
import pandas as pd
import yaml

from pipeline.config import validate_drive_metadata
from pipeline.io import write_csv, write_json
from pipeline.synth.render import (Camera, OccluderSpec, Scene, build_scene, leo_mesh,
                                   marker_centre_world, marker_visible_fraction, render_subframes,
                                   sensor_effects)
from pipeline.synth.scenarios import MocapSpec, Scenario, scenario as preset
from pipeline.synth.truth import WHEELS, TruthSolution, simulate_truth

log = logging.getLogger("slipstudy")
GENERATOR_VERSION = 1
TRUTH_DT_S = 1e-3                 # sampling step of the dense truth used for path lengths
REST_SPEED_MPS = 0.02             # config slip.rest_speed_mps default: below = rest
CRUISE_ACCEL_MPS2 = 0.08          # config slip.cruise_accel_mps2 default: below = cruise


# ----------------------------------------------------------------------------- truth figures
def tape_measured(body_xy_m, sd_m: float, rng: np.random.Generator) -> list[float]:
    """A marker's place on the body ``[x, y]`` (m) as a person reads it off a tape measure: the true
    place plus a Gaussian error of ``sd_m`` per axis, rounded to the millimetre. Never the exact true
    place (a draw that rounds to it is drawn again: the example drives are to test the measured
    place's prior, not to hand the fits the truth)."""
    truth = [round(float(v), 3) + 0.0 for v in body_xy_m]
    while True:
        xy = [round(float(v) + float(e), 3) + 0.0 for v, e in zip(body_xy_m, rng.normal(0.0, sd_m, 2))]
        if xy != truth:
            return xy


def scenario_tape_measure(sc: Scenario) -> list[float]:
    """The scenario's drive.yaml ``marker.body_xy_m`` (:func:`tape_measured`, ``sc.tape_error_m``): the
    user's own random stream, per drive id (drives share seeds: lab_arc and tags_straight), so the
    rest of a drive does not change with it."""
    rng = np.random.default_rng([sc.seed, 0x7A9E, zlib.crc32(sc.drive_id.encode())])
    return tape_measured(sc.marker.body_xy_m, sc.tape_error_m, rng)


def geometric_centre_pose(sol: TruthSolution, t_s: np.ndarray) -> np.ndarray:
    """Pose (n, 3) ``x_m, y_m, yaw_rad`` of the robot's geometric centre."""
    pw = sol.point_world(t_s, (0.0, 0.0))
    return np.stack([pw["x_m"], pw["y_m"], pw["yaw_rad"]], axis=1)


def shared_span_truth(sol: TruthSolution, t0_s: float, t1_s: float, marker_xy_m, r_nominal_m: float,
                      *, rest_speed_mps: float = REST_SPEED_MPS,
                      cruise_accel_mps2: float = CRUISE_ACCEL_MPS2) -> dict:
    """The slip figures (docs/formats.md, "Definitions") from the truth over the simulation-time span ``[t0_s, t1_s]``.

    ``s_cmd`` uses the nominal wheel radius (as the pipeline does), ``s_track`` the true path of
    the marker. Cruise = marker speed above ``rest_speed_mps`` and |tangential acceleration|
    below ``cruise_accel_mps2`` (the definitions of the slip stage's defaults).
    """
    n = max(int(np.ceil((t1_s - t0_s) / TRUTH_DT_S)), 2)
    t = np.linspace(t0_s, t1_s, n + 1)
    y = sol.state(t)
    pw = sol.point_world(t, marker_xy_m)
    v_track = np.hypot(pw["vx_mps"], pw["vy_mps"])
    seg = np.hypot(np.diff(pw["x_m"]), np.diff(pw["y_m"]))
    s_track = np.concatenate([[0.0], np.cumsum(seg)])
    theta = y[10:14]
    s_cmd = r_nominal_m * (theta - theta[:, :1]).mean(axis=0)
    v_cmd = r_nominal_m * y[6:10].mean(axis=0)
    acc = np.gradient(v_track, t)
    cruise = (v_track > rest_speed_mps) & (np.abs(acc) < cruise_accel_mps2)
    ddp = 100.0 * (s_cmd[-1] - s_track[-1]) / s_track[-1] if s_track[-1] > 0 else float("nan")
    vdp = (100.0 * (v_cmd[cruise].mean() - v_track[cruise].mean()) / v_track[cruise].mean()
           if cruise.any() else float("nan"))
    return dict(t=t, s_track=s_track, s_cmd=s_cmd, v_track=v_track, v_cmd=v_cmd, cruise=cruise,
                x=pw["x_m"], y=pw["y_m"], yaw=pw["yaw_rad"],
                displacement_difference_pct=float(ddp), velocity_difference_pct=float(vdp),
                s_track_m=float(s_track[-1]), s_cmd_m=float(s_cmd[-1]),
                cruise_duration_s=float(cruise.sum() * (t[1] - t[0])))


# ----------------------------------------------------------------------------- video
def frame_times(sc: Scenario) -> np.ndarray:
    """Simulation times (n_frames,) of the frames' mid-exposure."""
    fps = sc.render.fps
    n = int(np.floor((sc.video_end_s - sc.video_start_s) * fps + 1e-9)) + 1
    return sc.video_start_s + np.arange(n) / fps


def subframe_times(t_mid_s: np.ndarray, spec) -> np.ndarray:
    """Sub-frame times (n_frames, n_sub): evenly spaced inside each exposure window."""
    if spec.clean:
        return t_mid_s[:, None]
    E = spec.exposure_frac / spec.fps
    k = spec.n_subframes
    return t_mid_s[:, None] + ((np.arange(k) + 0.5) / k - 0.5)[None, :] * E


def render_video(path: Path, scene: Scene, sol: TruthSolution, t_frames_s: np.ndarray, seed: int,
                 *, png_frame: int | None = None) -> dict:
    """Render, add sensor effects, encode H.264 (pts = frame index, time base 1/fps); the bytes are
    a function of the scene and ``seed``."""
    spec = scene.spec
    rng = np.random.default_rng(seed)
    tsub = subframe_times(t_frames_s, spec)
    poses = geometric_centre_pose(sol, tsub.ravel()).reshape(tsub.shape + (3,))
    wheels = sol.state(tsub.ravel())[10:14].T.reshape(tsub.shape + (4,))
    fps_frac = _fps_fraction(spec.fps)
    still = None
    with av.open(str(path), "w", format="mp4") as container:
        # One seed, the same bytes: x264's macroblock tree (mbtree) reads uninitialised memory, so
        # with it the same frames encoded twice in one process differ whenever the heap does
        # (decoded frames up to 53 grey levels apart); without it the PSNR is the same (30.9 dB at
        # 320x240, the sensor noise dominates) for ~35 % more bytes. One thread, set before the
        # codec opens: PyAV's default (one slice per CPU) would make the bytes depend on the machine.
        stream = container.add_stream("libx264", rate=fps_frac,
                                      options={"crf": str(spec.crf), "preset": "medium",
                                               "x264-params": "mbtree=0"})
        stream.codec_context.thread_type = "NONE"
        stream.codec_context.thread_count = 1
        stream.width, stream.height, stream.pix_fmt = spec.width, spec.height, "yuv420p"
        for k in range(len(t_frames_s)):
            img, _ = render_subframes(scene, [tuple(p) for p in poses[k]], list(wheels[k]))
            bgr = sensor_effects(img, scene, float(t_frames_s[k]), rng)
            if k == png_frame:
                still = bgr
            frame = av.VideoFrame.from_ndarray(bgr, format="bgr24")
            frame.pts = k
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return {"still": still}


def _fps_fraction(fps: float):
    from fractions import Fraction
    return Fraction(fps).limit_denominator(1001)


# ----------------------------------------------------------------------------- motion capture
def motion_capture_frame(sol: TruthSolution, sc: Scenario, rng: np.random.Generator
                         ) -> tuple[pd.DataFrame, dict]:
    """``motion.csv`` (``t_s, x_m, y_m, yaw_rad``) of the scenario's :class:`MocapSpec`.

    The rigid body is the robot's geometric centre; its pose is sampled at the capture rate on
    the capture clock, with noise; the dropout's rows have empty values. Returns the table and
    its truth (``motion_offset_s`` = t_log - t_motion, ``video_motion_offset_s`` = t_motion -
    t_video, the dropout's span on the motion clock).
    """
    M = sc.mocap
    t_sim = np.arange(M.start_s, sc.duration_s + 1e-12, 1.0 / M.rate_hz)
    pose = geometric_centre_pose(sol, t_sim)
    n = t_sim.size
    x = pose[:, 0] + rng.normal(0.0, M.noise_m, n)
    y = pose[:, 1] + rng.normal(0.0, M.noise_m, n)
    yaw = pose[:, 2] + rng.normal(0.0, M.yaw_noise_rad, n)
    m0, m1 = sc.profile.motion_span_s
    d0 = m0 + M.dropout_at * (m1 - m0)
    gone = (t_sim >= d0) & (t_sim < d0 + M.dropout_s)
    t_motion = M.t0_motion_s + (t_sim - M.start_s)
    frame = pd.DataFrame({"t_s": t_motion, "x_m": np.where(gone, np.nan, x),
                          "y_m": np.where(gone, np.nan, y), "yaw_rad": np.where(gone, np.nan, yaw)})
    L = sc.log
    truth = {"motion_offset_s": float((L.t0_log_s - L.start_s) - (M.t0_motion_s - M.start_s)),
             "video_motion_offset_s": float(M.t0_motion_s - M.start_s + sc.video_start_s),
             "dropout_motion_s": [float(M.t0_motion_s + d0 - M.start_s),
                                  float(M.t0_motion_s + d0 + M.dropout_s - M.start_s)],
             "samples": int(n), "dropout_samples": int(gone.sum()), "rate_hz": M.rate_hz,
             "noise_m": M.noise_m, "point_m": list(sc.marker.body_xy_m)}
    return frame, truth


# ----------------------------------------------------------------------------- wheel log
def log_times(sc: Scenario, rng: np.random.Generator) -> np.ndarray:
    """Simulation times of the log samples: nominal rate with small jitter, strictly increasing."""
    L = sc.log
    end = sc.duration_s - L.end_margin_s
    nominal = np.arange(L.start_s, end + 1e-12, 1.0 / L.rate_hz)
    jitter = np.clip(rng.normal(0.0, L.jitter_s, nominal.size), -0.4 / L.rate_hz, 0.4 / L.rate_hz)
    jitter[0] = 0.0
    t = np.clip(nominal + jitter, L.start_s, end)
    return t[np.concatenate([[True], np.diff(t) > 0])]


def wheel_log_frame(sol: TruthSolution, sc: Scenario, t_sim: np.ndarray,
                    rng: np.random.Generator) -> pd.DataFrame:
    """The wheel log (wheels.csv columns of docs/formats.md) at simulation times ``t_sim``."""
    y = sol.state(t_sim)
    q = sol.quantities(t_sim)
    L = sc.log
    data = {"t_s": L.t0_log_s + (t_sim - L.start_s)}
    for i, w in enumerate(WHEELS):
        if L.kind == "csv_ticks":
            ticks = np.floor(y[10 + i] / (2 * np.pi) * L.ticks_per_rev).astype(np.int64)
            data[f"{w}_ticks"] = (ticks + L.counter_start[i]) % (1 << L.counter_bits)
        else:
            data[f"{w}_rad"] = y[10 + i]
    for i, w in enumerate(WHEELS):
        data[f"{w}_vel_rads"] = y[6 + i] + rng.normal(0, L.vel_noise_rads, t_sim.size)
    for i, w in enumerate(WHEELS):
        data[f"{w}_torque_Nm"] = q["torque_Nm"][i]
    for i, w in enumerate(WHEELS):
        data[f"{w}_cmd_rads"] = q["cmd_rads"][i]
    return pd.DataFrame(data)


def write_ros2_bag(folder: Path, frame: pd.DataFrame, torque_limit_Nm: float) -> int:
    """Write ``leo_msgs/msg/WheelStates`` on /firmware/wheel_states (order FL RL FR RR)."""
    from rosbags.rosbag2 import Writer

    from pipeline.leo_msgs import (WHEEL_STATES_ORDER, WHEEL_STATES_TOPIC, WHEEL_STATES_TYPE,
                                   typestore_with_leo_msgs)

    store = typestore_with_leo_msgs(2)
    WheelStates = store.types[WHEEL_STATES_TYPE]
    Time = store.types["builtin_interfaces/msg/Time"]
    order = list(WHEEL_STATES_ORDER)
    n = 0
    with Writer(folder, version=8) as writer:
        conn = writer.add_connection(WHEEL_STATES_TOPIC, WHEEL_STATES_TYPE, typestore=store)
        for row in frame.itertuples(index=False):
            r = row._asdict()
            ns = int(round(r["t_s"] * 1e9))
            pos = np.array([r[f"{w}_rad"] for w in order], np.float32)
            vel = np.array([r[f"{w}_vel_rads"] for w in order], np.float32)
            tq = np.array([r[f"{w}_torque_Nm"] for w in order], np.float32)
            pwm = np.clip(tq / torque_limit_Nm, -1, 1).astype(np.float32)
            msg = WheelStates(stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000),
                              position=pos, velocity=vel, torque=tq, pwm_duty_cycle=pwm)
            writer.write(conn, ns, store.serialize_cdr(msg, WHEEL_STATES_TYPE))
            n += 1
    return n


# ----------------------------------------------------------------------------- calibration
def click_errors(rng: np.random.Generator, n: int, error_px: tuple[float, float]) -> np.ndarray:
    """``n`` click errors (n, 2), px: each ``error_px[0]..error_px[1]`` long (uniform), in a
    uniformly random direction: where a user's click lands relative to the true point."""
    r = rng.uniform(error_px[0], error_px[1], n)
    a = rng.uniform(0.0, 2.0 * np.pi, n)
    return np.column_stack([r * np.cos(a), r * np.sin(a)])


def calibration_points(camera: Camera, path_xy_m: np.ndarray, height_m: float,
                       rng: np.random.Generator, click_error_px: tuple[float, float], *,
                       n_side: int = 3) -> tuple:
    """A grid of points at the marker's height around the marker's path, as a user would click
    them (each off by a click error, :func:`click_errors`).

    Returns ``(image_points (n, 2), world_points (n, 2))`` of the points inside the image.
    """
    centre = (path_xy_m.min(axis=0) + path_xy_m.max(axis=0)) / 2
    half = np.maximum((path_xy_m.max(axis=0) - path_xy_m.min(axis=0)) / 2 + 0.25, 0.6)
    lo, hi = centre - half, centre + half
    gx = np.linspace(lo[0], hi[0], n_side + 1)
    gy = np.linspace(lo[1], hi[1], n_side)
    W = np.array([[x, y] for y in gy for x in gx])
    uv, z = camera.project(np.column_stack([W, np.full(len(W), height_m)]))
    m = 8
    ok = (z > 0) & (uv[:, 0] > m) & (uv[:, 0] < camera.width - 1 - m) & (uv[:, 1] > m) \
        & (uv[:, 1] < camera.height - 1 - m)
    if ok.sum() < 4:
        raise RuntimeError("fewer than 4 calibration points inside the image; move the camera")
    uv = uv[ok] + click_errors(rng, int(ok.sum()), click_error_px)
    return np.round(uv, 2), np.round(W[ok], 4)


# ----------------------------------------------------------------------------- the drive
def _place_occluder(sc: Scenario, sol: TruthSolution, camera: Camera) -> OccluderSpec | None:
    if sc.occluder is None:
        return None
    if sc.occlude_at_s is None:
        return sc.occluder
    pose = geometric_centre_pose(sol, np.array([sc.occlude_at_s]))[0]
    M = marker_centre_world(tuple(pose), sc.marker)
    C = camera.position_m
    P = M + sc.occluder_depth_frac * (C - M)
    return replace(sc.occluder, xy_m=(float(P[0]), float(P[1])))


def resolve_scenario(scenario: Scenario | str, *, width: int | None = None, height: int | None = None,
                     fps: float | None = None, duration_s: float | None = None,
                     supersample: int | None = None, n_subframes: int | None = None,
                     clean: bool | None = None, log_kind: str | None = None,
                     drive_id: str | None = None, mocap: MocapSpec | bool | None = None) -> Scenario:
    """A preset (by name) or a scenario, with the given overrides applied."""
    sc = preset(scenario) if isinstance(scenario, str) else scenario
    if duration_s is not None:
        sc = sc.scaled_to(duration_s)
    r = sc.render
    r = replace(r, width=width or r.width, height=height or r.height, fps=fps or r.fps,
                supersample=supersample or r.supersample, n_subframes=n_subframes or r.n_subframes,
                clean=r.clean if clean is None else clean)
    sc = replace(sc, render=r, drive_id=drive_id or sc.drive_id)
    if log_kind is not None:
        rate = 20.0 if log_kind == "ros2" else sc.log.rate_hz      # the firmware publishes ~20 Hz
        sc = replace(sc, log=replace(sc.log, kind=log_kind, rate_hz=rate))
    if mocap is not None and mocap is not False:
        sc = replace(sc, mocap=MocapSpec() if mocap is True else mocap)
    return sc


def generate_drive(out_dir: str | Path, scenario: Scenario | str, *, width: int | None = None,
                   height: int | None = None, fps: float | None = None,
                   duration_s: float | None = None, supersample: int | None = None,
                   n_subframes: int | None = None, clean: bool | None = None,
                   log_kind: str | None = None, drive_id: str | None = None,
                   still_png: str | Path | None = None, mocap: MocapSpec | bool | None = None) -> dict:
    """Generate one synthetic drive ``<out_dir>/<drive_id>/`` (docs/formats.md, "A drive") with ``truth/``.

    Parameters
    ----------
    out_dir : path
        The raw folder; the drive goes into its sub-folder named after the drive id.
    scenario : Scenario or str
        A scenario or the name of a preset (``paper_straight``, ``skid_turn``, ...).
    width, height, fps, duration_s, supersample, n_subframes, clean, log_kind, drive_id
        Overrides (e.g. ``width=160, height=120, duration_s=2.0`` for a tiny test drive;
        ``duration_s`` compresses the whole timeline). ``log_kind`` in csv_rad/csv_ticks/ros2.
    mocap : MocapSpec or bool, optional
        Also write ``motion.csv``, a motion-capture stream of the marker (``True``: the default
        :class:`MocapSpec`); the drive then has a video and a motion source.
    still_png : path, optional
        Also save the frame in the middle of the motion as a PNG.

    Returns
    -------
    dict
        The drive folder, truth figures, sizes and timings.
    """
    t_start = time.perf_counter()
    sc = resolve_scenario(scenario, width=width, height=height, fps=fps, duration_s=duration_s,
                          supersample=supersample, n_subframes=n_subframes, clean=clean,
                          log_kind=log_kind, drive_id=drive_id, mocap=mocap)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    final = out_dir / sc.drive_id
    tmp = out_dir / f".{sc.drive_id}.tmp"
    if tmp.exists():
        shutil.rmtree(tmp)
    (tmp / "truth").mkdir(parents=True)
    try:
        summary = _generate_into(tmp, sc, still_png)
        if final.exists():
            shutil.rmtree(final)
        tmp.rename(final)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    for f in final.rglob("*"):
        f.chmod(0o755 if f.is_dir() else 0o644)
    summary["folder"] = str(final)
    summary["generation_s"] = time.perf_counter() - t_start
    return summary


def _generate_into(folder: Path, sc: Scenario, still_png) -> dict:
    rng = np.random.default_rng(sc.seed)
    t0 = time.perf_counter()
    sol = simulate_truth(sc.vehicle, sc.profile, sc.duration_s, sc.pose)
    t_sim = time.perf_counter() - t0
    spec = sc.render
    cam = Camera.look_at(sc.camera.position_m, sc.camera.target_m, width=spec.width, height=spec.height,
                         hfov_deg=sc.camera.hfov_deg, dist=sc.camera.dist_coeffs)
    occ = _place_occluder(sc, sol, cam)
    mesh = leo_mesh(wheelbase_m=sc.vehicle.wheelbase_m, track_m=sc.vehicle.track_m,
                    body_length_m=sc.vehicle.body_length_m,
                    wheel_radius_m=sc.vehicle.rolling_radius_m, deck_top_m=sc.marker.height_m)
    scene = build_scene(cam, spec, mesh, sc.marker, occ, floor_seed=sc.seed, floor_tags=sc.floor_tags)
    E = 0.0 if spec.clean else spec.exposure_frac / spec.fps
    t_frames = frame_times(sc)
    if t_frames[0] - E / 2 < 0 or t_frames[-1] + E / 2 > sc.duration_s:
        raise ValueError("the video's exposures must lie inside the simulated time")
    t_video = t_frames - sc.video_start_s

    # --- truth of the marker per frame (mid-exposure)
    poses = geometric_centre_pose(sol, t_frames)
    pw = sol.point_world(t_frames, sc.marker.body_xy_m)
    Mw = np.column_stack([pw["x_m"], pw["y_m"], np.full(t_frames.size, sc.marker.height_m)])
    uv, _ = cam.project(Mw)
    visible = np.array([marker_visible_fraction(scene, tuple(p)) for p in poses])
    marker = pd.DataFrame({"frame": np.arange(t_frames.size), "t_video_s": t_video,
                           "u_px": uv[:, 0], "v_px": uv[:, 1], "x_m": pw["x_m"], "y_m": pw["y_m"],
                           "visible_fraction": visible})
    if sc.marker.aruco is not None:   # the robot's heading (the tag's x-axis + yaw_offset_rad)
        marker["yaw_rad"] = poses[:, 2]
    if visible[0] < 1.0:
        raise ValueError("the marker must be fully visible in frame 0 (where the user marks it)")

    # --- video
    m0, m1 = sc.profile.motion_span_s
    mid_frame = int(np.argmin(np.abs(t_frames - (m0 + m1) / 2)))
    t1 = time.perf_counter()
    rv = render_video(folder / "video.mp4", scene, sol, t_frames, sc.seed + 1000, png_frame=mid_frame)
    t_render = time.perf_counter() - t1
    if still_png is not None and rv["still"] is not None:
        import cv2
        Path(still_png).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(still_png), rv["still"])

    # --- wheel log
    t_log_sim = log_times(sc, rng)
    wl = wheel_log_frame(sol, sc, t_log_sim, rng)
    if sc.log.kind == "ros2":
        n_msgs = write_ros2_bag(folder / "wheels", wl, sc.vehicle.torque_limit_Nm)
        log_file = "wheels/"
    else:
        write_csv(folder / "wheels.csv", wl, float_format="%.10g")
        n_msgs = len(wl)
        log_file = "wheels.csv"
    offset_s = sc.log.t0_log_s - sc.log.start_s + sc.video_start_s    # t_log - t_video
    mocap_truth = None
    if sc.mocap is not None:          # motion capture beside the video: the reference
        motion, mocap_truth = motion_capture_frame(sol, sc, np.random.default_rng([sc.seed, 0x30CA]))
        write_csv(folder / "motion.csv", motion, float_format="%.7f")

    # --- calibration and drive.yaml
    # The user's clicks: their own random stream, so the rest of the drive does not change
    clicks = np.random.default_rng([sc.seed, 0xC1_1C])
    cal_img, cal_world = calibration_points(cam, marker[["x_m", "y_m"]].to_numpy(), sc.marker.height_m,
                                            clicks, sc.click_error_px)
    ring_uv, _ = cam.project(_ring(poses[0], sc))
    radius_px = float(np.round(np.mean(np.linalg.norm(ring_uv - uv[0], axis=1)), 1))
    click = uv[0] + click_errors(clicks, 1, sc.click_error_px)[0]
    points = {"image_points": cal_img.tolist(), "world_points": cal_world.tolist()}
    meta = {"robot": "leo_rover", "description": sc.description, "surface": sc.surface,
            "calibration": dict(points),
            "marker": {"frame": 0, "center_px": [round(float(click[0]), 1), round(float(click[1]), 1)],
                       "radius_px": radius_px},
            "sync": {"offset_s": None}}
    if sc.marker.aruco is not None:
        dictionary, tag_id, size_m = sc.marker.aruco
        meta["marker"] = {"aruco": {"dictionary": dictionary, "id": int(tag_id), "size_m": size_m,
                                    "yaw_offset_rad": -sc.marker.tag_yaw_rad},
                          "height_m": sc.marker.height_m}
    if sc.floor_tags is not None:
        ft = sc.floor_tags
        meta["calibration"] = {"aruco": {"dictionary": ft.dictionary, "size_m": ft.size_m,
                                         "tags": {int(i): [float(x), float(y)] for i, x, y, _ in ft.tags}}}
        meta["marker"]["height_m"] = sc.marker.height_m
    if sc.tape_error_m is not None:   # the user's tape measure
        meta["marker"]["body_xy_m"] = scenario_tape_measure(sc)
    if sc.mocap is not None:          # the capture's rigid body is the robot's centre
        meta["motion"] = {"point_m": [float(v) for v in sc.marker.body_xy_m]}
    if sc.camera.give_intrinsics:
        meta["calibration"]["camera_matrix"] = cam.K.round(4).tolist()
        meta["calibration"]["dist_coeffs"] = [float(d) for d in cam.dist]
    if sc.log.kind == "csv_ticks":
        meta["encoder"] = {"ticks_per_rev": sc.log.ticks_per_rev, "counter_bits": sc.log.counter_bits}
    problems = validate_drive_metadata(meta, path=folder / "drive.yaml", drive=sc.drive_id,
                                       robots={"leo_rover": {}})
    if problems:
        raise ValueError("generated drive.yaml is invalid:\n" + "\n".join(problems))
    (folder / "drive.yaml").write_text(yaml.safe_dump(meta, sort_keys=False, default_flow_style=None),
                                       encoding="utf-8")

    # --- truth figures over the span video and log share
    span0 = max(t_frames[0], t_log_sim[0])
    span1 = min(t_frames[-1], t_log_sim[-1])
    r_nom = sc.vehicle.nominal_wheel_radius_m
    fig = shared_span_truth(sol, span0, span1, sc.marker.body_xy_m, r_nom)
    write_csv(folder / "truth" / "marker.csv", marker, float_format="%.6f")
    body = _body_table(sol, sc, fig, offset_s)
    write_csv(folder / "truth" / "body.csv", body, float_format="%.7g")
    q = sol.quantities(fig["t"])
    truth = {
        "generator": "pipeline.synth", "generator_version": GENERATOR_VERSION, "synthetic": True,
        "drive_id": sc.drive_id,
        "offset_s": offset_s,
        "displacement_difference_pct": fig["displacement_difference_pct"],
        "velocity_difference_pct": fig["velocity_difference_pct"],
        "shared_span_log_s": [span0 - sc.video_start_s + offset_s, span1 - sc.video_start_s + offset_s],
        "shared_span_video_s": [span0 - sc.video_start_s, span1 - sc.video_start_s],
        "s_track_m": fig["s_track_m"], "s_cmd_m": fig["s_cmd_m"],
        "cruise_duration_s": fig["cruise_duration_s"],
        "peak_speed_mps": float(fig["v_track"].max()),
        "max_abs_slip_kappa": float(np.abs(q["kappa"]).max()),
        "nominal_wheel_radius_m": r_nom, "rolling_radius_m": sc.vehicle.rolling_radius_m,
        "mu": sc.vehicle.mu, "surface": sc.surface,
        "straight_effective_radius_m": straight_effective_radius_m(sc.vehicle),
        "prediction_goal_pct": {"path_rmse": 1.0, "final_position_error_turning": 2.0},
        "marker_truth": ("u_px, v_px = exact projection (with lens distortion) of the marker centre at "
                         "the frame's mid-exposure time t_video_s (= container timestamp); pixel "
                         "centres at integer coordinates (OpenCV); x_m, y_m in the calibration's world "
                         "frame (the marker's plane at height marker_height_m)"),
        "marker_height_m": sc.marker.height_m, "marker_body_xy_m": list(sc.marker.body_xy_m),
        "exposure_s": E, "n_subframes": 1 if spec.clean else spec.n_subframes,
        "frames": int(t_frames.size), "fps": spec.fps, "width": spec.width, "height": spec.height,
        "frames_occluded": int((visible < 1.0).sum()),
        "wheel_log": {"file": log_file, "kind": sc.log.kind, "samples": n_msgs,
                      "rate_hz": sc.log.rate_hz, "t0_log_s": float(wl["t_s"].iloc[0])},
        "camera": {"camera_matrix": cam.K.tolist(), "dist_coeffs": list(cam.dist),
                   "R_world_to_cam": cam.R.tolist(), "t_world_to_cam_m": cam.t.tolist(),
                   "position_m": cam.position_m.tolist()},
        "occluder": None if occ is None else asdict(occ),
        "scenario": _scenario_dict(sc),
    }   # (no timings here: the drive is a function of its seed; they are in the returned summary)
    if mocap_truth is not None:
        truth["motion_capture"] = mocap_truth
    if sc.floor_tags is not None:
        # what a user clicking the calibration grid would have given (for comparisons)
        truth["clicked_calibration"] = points
        truth["floor_tags"] = asdict(sc.floor_tags)
    write_json(folder / "truth" / "truth.json", truth)
    return {"drive_id": sc.drive_id, "displacement_difference_pct": fig["displacement_difference_pct"],
            "velocity_difference_pct": fig["velocity_difference_pct"], "offset_s": offset_s,
            "frames": int(t_frames.size), "video_bytes": (folder / "video.mp4").stat().st_size,
            "simulate_s": t_sim, "render_s": t_render, "frames_occluded": int((visible < 1.0).sum())}


def straight_effective_radius_m(vehicle) -> float:
    """The kinematic effective radius of the truth on a straight cruise: body speed / wheel speed.

    Cruising, each tyre carries its rolling resistance ``f N``: the longitudinal slip ``kappa`` solving
    ``mu sin(C atan(B kappa - E (B kappa - atan(B kappa)))) = f``, with the truth's slip definition
    ``kappa = (w - x) / sqrt((w^2 + x^2) / 2)`` (rolling speed ``w = r_e omega``, body speed ``x``; its
    low-speed floor neglected), gives ``x / (omega)``: what a kinematic model's radius should come to.
    """
    from scipy.optimize import brentq

    from pipeline.synth.truth import magic_formula

    v = vehicle
    kappa = brentq(lambda k: v.mu * magic_formula(k, v.pacejka_B, v.pacejka_C, v.pacejka_E) - v.rolling_resistance,
                   0.0, 0.5)
    # kappa = (w - x) / sqrt((w^2 + x^2) / 2) with x = body speed / wheel rolling speed w: solve for x
    ratio = brentq(lambda x: (1 - x) / np.sqrt(0.5 * (1 + x * x)) - kappa, 0.0, 1.0)
    return float(v.rolling_radius_m * ratio)


def _ring(pose, sc: Scenario) -> np.ndarray:
    from pipeline.synth.render import marker_circle_world
    return marker_circle_world(tuple(pose), sc.marker, sc.marker.ring_radius_m, n=64)


def _body_table(sol: TruthSolution, sc: Scenario, fig: dict, offset_s: float) -> pd.DataFrame:
    """Truth time series at 100 Hz over the shared span (log clock)."""
    t = fig["t"][::10]
    q = sol.quantities(t)
    y = sol.state(t)
    i = np.arange(0, fig["t"].size, 10)
    data = {"t_s": t - sc.video_start_s + offset_s, "t_video_s": t - sc.video_start_s,
            "x_m": fig["x"][i], "y_m": fig["y"][i], "yaw_rad": fig["yaw"][i],
            "s_track_m": fig["s_track"][i], "s_cmd_m": fig["s_cmd"][i],
            "v_track_mps": fig["v_track"][i], "v_cmd_mps": fig["v_cmd"][i],
            "cruise": fig["cruise"][i]}
    for k, w in enumerate(WHEELS):
        data[f"{w}_omega_rads"] = y[6 + k]
        data[f"{w}_kappa"] = q["kappa"][k]
        data[f"{w}_Fx_N"] = q["Fx_N"][k]
    return pd.DataFrame(data)


def _scenario_dict(sc: Scenario) -> dict:
    d = asdict(sc)
    d["vehicle"]["mass_kg"] = sc.vehicle.mass_kg
    d["vehicle"]["yaw_inertia_kgm2"] = sc.vehicle.yaw_inertia_kgm2
    return d
