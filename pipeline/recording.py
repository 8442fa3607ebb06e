"""Write one drive's Rerun recording (recording.rrd).

What is in it (entity paths; every time-varying entity sits on the timeline ``t_s``, the log clock,
and on ``t_motion_s``, the same time counted from the start of motion: the first sample of
``slip.csv`` that is not ``rest``):

- ``video/frame``: the camera frames as JPEG ``EncodedImage`` at reduced size, each at
  ``t_video_s + offset_s`` (also on the ``frame`` sequence timeline); ``video/marker`` the tracked
  point (green, labelled with its score; red and labelled ``lost`` at the last known position
  when the frame is lost); ``video/trail`` the last ``trail_s`` seconds of the tracked point.
- ``plane/...``: the paths in the world plane (metres, z = 0): ``plane/tracked``,
  ``plane/commanded`` (wheel odometry from the commanded wheel displacements),
  ``plane/simulated``, ``plane/wheels/<wheel>`` (simulated wheel tracks), and the drive predicted from
  its wheel log by each model fitted on the other drives of its surface: ``plane/corrected_odometry``
  (the kinematic model), ``plane/predicted/<model>``; each a static ``LineStrips3D`` ``path`` with a
  moving ``position`` point.
- ``prediction``: a markdown ``TextDocument``, the table of ``prediction.json``.
- ``series/...``: speeds, slip ratio, fitted torque, per-wheel forces, tracking score, as
  ``Scalars`` sent column-wise with ``send_columns`` and styled once with static ``SeriesLines``.
- a blueprint (video, plane, four time-series views) sent with the recording, so the viewer opens
  laid out.

Why JPEG frames rather than an H.264 ``AssetVideo``: the native viewer decodes H.264 only through
an ``ffmpeg`` executable on the user's PATH, while JPEG images decode in every viewer; each frame
stays individually addressable; downscaling to ``max_width_px`` keeps the file small (a few tens
of kB per frame).

Why the plane is a 3D view seen from above rather than a 2D view: Rerun's 2D views draw y
downwards (image convention); the world plane has y up. In a 3D view with ``Z_UP`` coordinates
the paths keep their true coordinates (hovering shows the real x, y) and the camera looks
straight down, so it reads as a map.
"""
from __future__ import annotations

import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence

import cv2
import numpy as np
import pandas as pd
import rerun as rr
import rerun.blueprint as rrb

from pipeline.cli import run_stage, stage_parser
from pipeline.errors import PipelineError
from pipeline.io import atomic_path, read_csv_table, read_json_object, read_yaml_object
from pipeline.plot_data import (WHEELS, check_fit, dead_reckoning, initial_heading_rad,
                            read_table, torque_course, wheel_tracks)
from pipeline.plots_prediction import model_paths

TIMELINE = "t_s"
MOTION_TIMELINE = "t_motion_s"   # t_s from the start of motion
APPLICATION_ID = "slipstudy"

GREEN = (40, 200, 60)
RED = (230, 30, 30)
COLOURS = {"v_track": (20, 20, 20), "v_cmd": (214, 39, 40), "v_sim": (31, 119, 180),
           "tracked": (255, 255, 255), "commanded": (214, 39, 40), "simulated": (31, 119, 180),
           "left": (44, 160, 44), "right": (148, 103, 189), "paper": (128, 128, 128),
           "FL": (27, 158, 119), "FR": (217, 95, 2), "RL": (117, 112, 179), "RR": (231, 41, 138),
           "slip": (240, 240, 240), "score": (200, 200, 60),
           "corrected_odometry": (148, 103, 189), "predicted/odometry": (214, 39, 40),
           "predicted/slip": (23, 190, 207)}
TRACK_COLUMNS = ("frame", "t_video_s", "u_px", "v_px", "score", "lost")


@dataclass(frozen=True)
class RecordingParams:
    """Tunables of the recording (sizes in pixels, times in seconds)."""

    max_width_px: int = 480     # frames wider than this are downscaled (keeps the .rrd small)
    jpeg_quality: int = 65      # 0..100
    trail_s: float = 2.0        # length of the drawn trail of the tracked point
    max_fps: float = 30.0       # frames closer together than 1/max_fps are skipped (0 = log all)


@dataclass(frozen=True)
class DriveRecordingData:
    """Inputs of one drive's recording (tables as in docs/formats.md, "Results")."""

    drive_id: str
    video: Path | None         # None: a motion-capture drive without a video
    fps_override: float | None
    offset_s: float
    track: pd.DataFrame | None  # frame, t_video_s, u_px, v_px, score, lost (None without video)
    trajectory: pd.DataFrame   # t_s, x_m, y_m, s_m, v_mps, ...
    commanded: pd.DataFrame    # t_s, FL_m .. RR_m, s_cmd_m, v_cmd_mps
    slip: pd.DataFrame         # t_s, ..., v_track_mps, v_cmd_mps, slip_ratio, phase
    fit: dict
    simulation: pd.DataFrame | None   # t_s, x_m, ..., Fx_*_N; None where the model does not apply
    robot: dict
    prediction: pd.DataFrame | None = None     # prediction.csv: t_s, model, x_m, y_m, v_mps, yaw_rad
    prediction_summary: dict | None = None     # prediction.json

    @property
    def model_applies(self) -> bool:
        return self.simulation is not None and self.fit.get("applies", True) is not False


def motion_start_s(slip: pd.DataFrame) -> float:
    """Log time of the start of motion: the first slip.csv sample not labelled ``rest``."""
    moving = slip.loc[slip["phase"].astype(str) != "rest", "t_s"]
    return float(moving.iloc[0] if len(moving) else slip["t_s"].iloc[0])


def _time_columns(t_s: np.ndarray, t0_s: float) -> list:
    return [rr.TimeColumn(TIMELINE, duration=t_s), rr.TimeColumn(MOTION_TIMELINE, duration=t_s - t0_s)]


# ----------------------------------------------------------------------------- video

def _frames(video: Path, fps_override: float | None) -> Iterator[tuple[int, float, np.ndarray]]:
    from pipeline.video import iter_frames

    yield from iter_frames(video, fps_override=fps_override, threads=1)  # least CPU (see main)


def encode_jpeg(bgr: np.ndarray, *, max_width_px: int, quality: int) -> tuple[bytes, float]:
    """JPEG bytes of a frame downscaled to at most ``max_width_px`` wide, and the scale used.

    Down to half size the frame is interpolated bilinearly (each output pixel still draws on the
    source pixels around it: no aliasing), below that averaged over its source area (``INTER_AREA``,
    3-4 times slower at a non-integer scale such as 640 -> 480 px)."""
    h, w = bgr.shape[:2]
    scale = min(1.0, max_width_px / float(w))
    if scale < 1.0:
        bgr = cv2.resize(bgr, (max(1, round(w * scale)), max(1, round(h * scale))),
                         interpolation=cv2.INTER_LINEAR if scale >= 0.5 else cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise PipelineError("JPEG encoding of a video frame failed")
    return buf.tobytes(), scale


class _VideoColumns:
    """The video entities of a run of frames, gathered and then sent column-wise (one
    ``send_columns`` call per entity for up to :attr:`BATCH` frames instead of three ``log`` calls
    a frame). A frame without a marker or trail gets an empty batch at its time (nothing drawn)."""

    BATCH = 256   # frames held before sending (bounded memory on long videos)

    def __init__(self, rec: rr.RecordingStream):
        self.rec = rec
        self.clear()

    def clear(self) -> None:
        self.frame, self.t_s, self.t_motion_s, self.jpeg = [], [], [], []
        self.marker = {"uv": [], "colour": [], "radius": [], "label": [], "show": [], "n": []}
        self.trail = {"strip": [], "colour": [], "radius": [], "n": []}

    def add(self, frame: int, t_s: float, t_motion_s: float, jpeg: bytes, marker: tuple | None,
            trail: np.ndarray | None, trail_radius: float) -> None:
        self.frame.append(frame)
        self.t_s.append(t_s)
        self.t_motion_s.append(t_motion_s)
        self.jpeg.append(jpeg)
        m = self.marker
        if marker is None:
            m["n"].append(0)
        else:
            uv, colour, radius, label, show = marker
            m["uv"].append(uv)
            m["colour"].append(colour)
            m["radius"].append(radius)
            m["label"].append(label)
            m["show"].append(show)
            m["n"].append(1)
        tr = self.trail
        if trail is None:
            tr["n"].append(0)
        else:
            tr["strip"].append(trail)
            tr["colour"].append(GREEN)
            tr["radius"].append(trail_radius)
            tr["n"].append(1)
        if len(self.frame) >= self.BATCH:
            self.send()

    def send(self) -> None:
        if not self.frame:
            return
        index = [rr.TimeColumn("frame", sequence=np.asarray(self.frame, np.int64)),
                 rr.TimeColumn(TIMELINE, duration=np.asarray(self.t_s, float)),
                 rr.TimeColumn(MOTION_TIMELINE, duration=np.asarray(self.t_motion_s, float))]
        self.rec.send_columns("video/frame", indexes=index, columns=rr.EncodedImage.columns(
            blob=self.jpeg, media_type=["image/jpeg"] * len(self.jpeg)))
        m, tr = self.marker, self.trail
        self.rec.send_columns("video/marker", indexes=index, columns=rr.Points2D.columns(
            positions=np.asarray(m["uv"], float).reshape(-1, 2), colors=np.asarray(m["colour"], np.uint8).reshape(-1, 3),
            radii=np.asarray(m["radius"], np.float32), labels=m["label"],
            show_labels=np.asarray(m["show"], bool)).partition(m["n"]))
        self.rec.send_columns("video/trail", indexes=index, columns=rr.LineStrips2D.columns(
            strips=tr["strip"], colors=np.asarray(tr["colour"], np.uint8).reshape(-1, 3),
            radii=np.asarray(tr["radius"], np.float32)).partition(tr["n"]))
        self.clear()


def log_video(rec: rr.RecordingStream, data: DriveRecordingData, params: RecordingParams) -> int:
    """Log the frames with the tracked point, its trail and lost-frame markers; return frames logged."""
    if data.video is None or data.track is None:
        return 0
    track = data.track.set_index("frame")
    visible = track[~track["lost"]]
    vis_frames = visible.index.to_numpy()
    vis_t = visible["t_video_s"].to_numpy(float)
    vis_uv = visible[["u_px", "v_px"]].to_numpy(float)
    n_logged = 0
    t_motion = motion_start_s(data.slip)
    last_uv = None
    r_px = None
    next_t = -np.inf
    columns = _VideoColumns(rec)
    for i, t_video, bgr in _frames(data.video, data.fps_override):
        row = track.loc[i] if i in track.index else None
        if row is not None and not bool(row["lost"]):
            last_uv = np.array([row["u_px"], row["v_px"]], float)
        if t_video < next_t - 1e-9:
            continue
        next_t = t_video + (1.0 / params.max_fps if params.max_fps > 0 else 0.0)
        jpeg, scale = encode_jpeg(bgr, max_width_px=params.max_width_px, quality=params.jpeg_quality)
        if r_px is None:   # marker size relative to the shown frame, so it is visible at any size
            r_px = max(2.0, 0.008 * bgr.shape[1] * scale)
        # trail: visible positions within trail_s before this frame
        in_trail = (vis_frames <= i) & (vis_t >= t_video - params.trail_s)
        trail = vis_uv[in_trail] * scale if in_trail.sum() >= 2 else None
        lost = row is None or bool(row["lost"])
        if not lost:
            marker = (last_uv * scale, GREEN, r_px, f"score {float(row['score']):.2f}", False)
        elif last_uv is not None:
            marker = (last_uv * scale, RED, 1.6 * r_px, "lost", True)
        else:
            marker = None
        columns.add(int(i), float(t_video) + data.offset_s, float(t_video) + data.offset_s - t_motion,
                    jpeg, marker, trail, 0.4 * r_px)
        n_logged += 1
    columns.send()
    return n_logged


# ----------------------------------------------------------------------------- plane

def _xyz(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.column_stack([np.asarray(x, float), np.asarray(y, float), np.zeros(len(x))])


def plane_paths(data: DriveRecordingData) -> dict[str, pd.DataFrame]:
    """The planar paths ``{name: DataFrame[t_s, x_m, y_m]}``: tracked, commanded (odometry), simulated."""
    traj = data.trajectory
    dr = dead_reckoning(data.commanded, track_m=float(data.robot.get("track_m", 0.358)),
                        x0_m=float(traj["x_m"].iloc[0]), y0_m=float(traj["y_m"].iloc[0]),
                        heading0_rad=initial_heading_rad(traj, data.fit, data.robot),
                        t_ref_s=float(traj["t_s"].iloc[0]), robot=data.robot)
    dr = dr[(dr["t_s"] >= traj["t_s"].iloc[0]) & (dr["t_s"] <= traj["t_s"].iloc[-1])]
    paths = {"tracked": traj[["t_s", "x_m", "y_m"]], "commanded": dr[["t_s", "x_m", "y_m"]]}
    if data.model_applies:
        paths["simulated"] = data.simulation[["t_s", "x_m", "y_m"]]
    for model, path in model_paths(data.prediction).items():
        name = "corrected_odometry" if model == "kinematic" else f"predicted/{model}"
        paths[name] = path[["t_s", "x_m", "y_m"]]
    return paths


def prediction_markdown(summary: dict | None) -> str:
    """prediction.json as a markdown table (one row per model)."""
    if not summary:
        return "No prediction."
    lines = ["Predicted from the wheel log and initial pose, parameters fitted on the other drives of the surface.",
             "", "| model | path RMSE [% of distance] | final position error [% of distance] | path RMSE [m] | "
             "fitted on |", "| --- | --- | --- | --- | --- |"]
    for model, e in summary.items():
        if not isinstance(e, dict):
            continue
        if not e.get("ok"):
            lines.append(f"| {model} | - | - | - | {e.get('message', '')} |")
            continue
        lines.append(f"| {model} | {e['path_rmse_pct']:.2f} | {e['final_position_error_pct']:.2f} | "
                     f"{e['path_rmse_m']:.4f} | {', '.join(e.get('fitted_on') or [])} |")
    return "\n".join(lines)


def robot_outline_m(robot: dict) -> tuple[float, float]:
    """Length and width (m) of the robot's outline in the plane, from its config entry.

    ``body_length_m``/``body_width_m`` where the entry gives them; otherwise the wheels'
    footprint: ``wheelbase_m + 2 wheel_radius_m`` long (the wheels' front and rear edges) and
    ``track_m`` wide (wheel centre to wheel centre).
    """
    wheelbase = float(robot.get("wheelbase_m", 0.0))
    radius = float(robot.get("wheel_radius_m", 0.0))
    track = float(robot.get("track_m", 0.0))
    length = float(robot.get("body_length_m") or wheelbase + 2.0 * radius)
    width = float(robot.get("body_width_m") or track)
    if length <= 0 or width <= 0:
        raise PipelineError("the robot's config entry gives no size for its outline (expected "
                            "body_length_m/body_width_m or wheelbase_m, wheel_radius_m, track_m)",
                            key="robots")
    return length, width


def log_plane(rec: rr.RecordingStream, data: DriveRecordingData) -> None:
    """Static paths and wheel tracks, and a moving point per path on ``t_s``."""
    rec.log("plane", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    widths = {"tracked": 0.008}
    for name, path in plane_paths(data).items():
        if len(path) == 0:
            continue
        xyz = _xyz(path["x_m"], path["y_m"])
        colour = COLOURS.get(name, (127, 127, 127))
        rec.log(f"plane/{name}/path", rr.LineStrips3D([xyz], colors=[colour],
                                                      radii=[widths.get(name, 0.005)]), static=True)
        rec.send_columns(f"plane/{name}/position",
                         indexes=_time_columns(path["t_s"].to_numpy(float), motion_start_s(data.slip)),
                         columns=rr.Points3D.columns(positions=xyz))
        rec.log(f"plane/{name}/position", rr.Points3D.from_fields(colors=[colour], radii=[0.02]),
                static=True)
    traj = data.trajectory
    if "yaw_rad" in traj.columns and len(traj):   # a tag measured the heading: the robot's outline
        yaw = traj["yaw_rad"].to_numpy(float)
        length_m, width_m = robot_outline_m(data.robot)
        half = [length_m / 2, width_m / 2, 0.01]
        quats = np.column_stack([np.zeros(len(yaw)), np.zeros(len(yaw)), np.sin(yaw / 2), np.cos(yaw / 2)])
        rec.log("plane/robot", rr.Boxes3D.from_fields(half_sizes=[half], colors=[COLOURS["tracked"]],
                                                      fill_mode="MajorWireframe"), static=True)
        rec.send_columns("plane/robot",
                         indexes=[rr.TimeColumn(TIMELINE, duration=traj["t_s"].to_numpy(float))],
                         columns=rr.Boxes3D.columns(centers=_xyz(traj["x_m"], traj["y_m"]),
                                                    quaternions=quats))
    if not data.model_applies:
        return
    tracks = wheel_tracks(data.simulation, wheelbase_m=float(data.robot.get("wheelbase_m", 0.305)),
                          track_m=float(data.robot.get("track_m", 0.358)))
    for w, tr in tracks.items():
        rec.log(f"plane/wheels/{w}", rr.LineStrips3D([_xyz(tr["x_m"], tr["y_m"])], colors=[COLOURS[w]],
                                                     radii=[0.003]), static=True)


# ----------------------------------------------------------------------------- time series

def _series(rec: rr.RecordingStream, entity: str, t_s: np.ndarray, values: np.ndarray, *, name: str,
            colour: tuple[int, int, int], width: float = 1.5, t0_s: float = 0.0) -> None:
    """One scalar series: static SeriesLines style, then all samples in one send_columns call."""
    t_s = np.asarray(t_s, float)
    values = np.asarray(values, float)
    keep = np.isfinite(t_s) & np.isfinite(values)
    rec.log(entity, rr.SeriesLines(names=[name], colors=[colour], widths=[width]), static=True)
    rec.send_columns(entity, indexes=_time_columns(t_s[keep], t0_s),
                     columns=rr.Scalars.columns(scalars=values[keep]))


def log_series(rec: rr.RecordingStream, data: DriveRecordingData) -> list[str]:
    """Speeds, slip ratio, torque, wheel forces and tracking score; return the entity paths."""
    s, sim, fit = data.slip, data.simulation, data.fit
    entities = []

    t0 = motion_start_s(s)

    def add(entity, t, v, name, colour, width=1.5):
        _series(rec, entity, t, v, name=name, colour=colour, width=width, t0_s=t0)
        entities.append(entity)

    add("series/speed/v_track", s["t_s"], s["v_track_mps"], "v_track [m/s] (tracked)", COLOURS["v_track"], 2.5)
    add("series/speed/v_cmd", s["t_s"], s["v_cmd_mps"], "v_cmd [m/s] (wheels)", COLOURS["v_cmd"])
    add("series/slip_ratio", s["t_s"], s["slip_ratio"], "slip ratio [-]", COLOURS["slip"])
    if "omega_rads" in data.trajectory.columns:
        tj = data.trajectory
        add("series/yaw_rate/measured", tj["t_s"], tj["omega_rads"], "yaw rate [rad/s] (measured)",
            COLOURS["v_track"], 2.0)
    if "omega_rads" in data.trajectory.columns and "omega_cmd_rads" in data.commanded.columns:
        cm = data.commanded
        add("series/yaw_rate/wheels", cm["t_s"], cm["omega_cmd_rads"], "yaw rate [rad/s] (wheels)",
            COLOURS["v_cmd"])
    if data.track is not None:
        tr = data.track
        score = np.where(tr["lost"].to_numpy(bool), 0.0, tr["score"].to_numpy(float))
        add("series/tracking/score", tr["t_video_s"].to_numpy(float) + data.offset_s, score,
            "tracking score (0 = lost)", COLOURS["score"])
    if not data.model_applies:
        return entities
    add("series/speed/v_sim", sim["t_s"], sim["v_mps"], "v_sim [m/s] (simulated)", COLOURS["v_sim"])
    knots = np.asarray(fit["knots_t_s"], float)
    t0 = float(fit.get("t_start_s", knots.min()))
    t1 = float(fit.get("t_end_s", knots.max()))
    t_torque = np.union1d(knots, [min(t0, knots.min()), max(t1, knots.max())])
    course = torque_course(fit, t_torque)   # piecewise linear: the knots (and ends) draw it exactly
    add("series/torque/left", t_torque, course["torque_left_Nm"], "left torque [N·m]", COLOURS["left"], 2)
    add("series/torque/right", t_torque, course["torque_right_Nm"], "right torque [N·m]", COLOURS["right"], 2)
    paper = data.robot.get("effective_torque_Nm")
    if paper is not None:
        # Table 1's effective torque is the robot's total; the series are per wheel (as Fig. 10)
        add("series/torque/paper", t_torque[[0, -1]], [float(paper) / 4] * 2,
            f"paper {float(paper):.3f} N·m / 4 wheels", COLOURS["paper"], 1)
    for w in WHEELS:
        add(f"series/forces/{w}", sim["t_s"], sim[f"Fx_{w}_N"], f"Fx {w} [N]", COLOURS[w])
    return entities


# ----------------------------------------------------------------------------- blueprint / file

def shown_timeline(data: DriveRecordingData) -> str:
    """The timeline the viewer opens on: ``t_s``, or ``t_motion_s`` where the log clock is a ROS
    clock (seconds since 1970: the viewer would show ``t_s`` as some 19000 days)."""
    from pipeline.plot_time import EPOCH_LIKE_S

    t = data.trajectory["t_s"]
    return MOTION_TIMELINE if len(t) and abs(float(t.iloc[0])) >= EPOCH_LIKE_S else TIMELINE


def make_blueprint(data: DriveRecordingData) -> rrb.Blueprint:
    """Video and plane on the left, the time series on the right, the ``t_s`` timeline selected
    (``t_motion_s`` for a ROS clock, :func:`shown_timeline`)."""
    traj = data.trajectory
    cx, cy = float(traj["x_m"].mean()), float(traj["y_m"].mean())
    extent = float(max(np.ptp(traj["x_m"]), np.ptp(traj["y_m"]), 0.5))
    eye = rrb.EyeControls3D(position=(cx, cy, 1.1 * extent), look_target=(cx, cy, 0.0), eye_up=(0.0, 1.0, 0.0))
    plane = rrb.Spatial3DView(origin="plane", name="plane, seen from above (x, y in m)",
                              eye_controls=eye, line_grid=rrb.LineGrid3D(visible=True))
    text = rrb.TextDocumentView(origin="prediction", name="prediction from the other drives")
    left = (rrb.Vertical(rrb.Spatial2DView(origin="video", name="video with tracked point"),
                         plane, text, row_shares=[3, 2, 1]) if data.video is not None
            else rrb.Vertical(plane, text, row_shares=[4, 1]))
    series = [rrb.TimeSeriesView(origin="series/speed", name="speed [m/s]"),
              rrb.TimeSeriesView(origin="series/slip_ratio", name="slip ratio [-]")]
    shares = [3, 2]
    if data.model_applies:
        series += [rrb.TimeSeriesView(origin="series/torque", name="effective torque [N·m]"),
                   rrb.TimeSeriesView(origin="series/forces", name="wheel forces Fx [N]")]
        shares += [2, 2]
    if "omega_rads" in data.trajectory.columns:
        series.append(rrb.TimeSeriesView(origin="series/yaw_rate", name="yaw rate [rad/s]"))
        shares.append(2)
    if data.track is not None:
        series.append(rrb.TimeSeriesView(origin="series/tracking", name="tracking score"))
        shares.append(1)
    return rrb.Blueprint(
        rrb.Horizontal(left, rrb.Vertical(*series, row_shares=shares), column_shares=[1, 1]),
        rrb.TimePanel(timeline=shown_timeline(data), state="expanded"),
        collapse_panels=False,
    )


def write_recording(path: str | Path, data: DriveRecordingData,
                    params: RecordingParams = RecordingParams()) -> dict:
    """Write the recording atomically; return a summary (frames logged, series entities)."""
    # Same inputs, same content: a fixed recording id, no start-time property (wall clock), no
    # log_time / log_tick timelines. The bytes still differ run to run: Rerun's row and chunk ids are
    # time-based (unique by design) and its batcher cuts chunks on a timer; the rows read back are
    # the same (tests/test_e2e.py compares them).
    rec = rr.RecordingStream(APPLICATION_ID,
                             recording_id=uuid.uuid5(uuid.NAMESPACE_URL, f"slipstudy/{data.drive_id}"),
                             send_properties=False)
    rec.set_log_time_enabled(False)   # wall-clock timelines would only make files differ run to run
    rec.set_log_tick_enabled(False)
    with atomic_path(path) as tmp:
        rec.save(tmp)
        rec.send_recording_name(f"slipstudy {data.drive_id}")
        rec.send_blueprint(make_blueprint(data), make_active=True, make_default=True)
        log_plane(rec, data)
        rec.log("prediction", rr.TextDocument(prediction_markdown(data.prediction_summary),
                                              media_type=rr.MediaType.MARKDOWN), static=True)
        entities = log_series(rec, data)
        n_frames = log_video(rec, data, params)
        rec.flush()
        rec.disconnect()
    return {"frames": n_frames, "series": entities}


# ----------------------------------------------------------------------------- CLI

def read_track(path: str | Path, *, drive: str) -> pd.DataFrame:
    """track.csv with ``lost`` as booleans (PipelineError naming a missing column)."""
    track = read_csv_table(path, columns=TRACK_COLUMNS, drive=drive)
    lost = track["lost"]
    if lost.dtype != bool:
        lost = lost.astype(str).str.strip().str.lower().isin(("true", "1", "yes"))
    track["lost"] = lost | track["u_px"].isna() | track["v_px"].isna()
    return track


def main(argv: Sequence[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--meta", required=True)
    parser.add_argument("--video", help="absent for a motion-capture drive without a video")
    parser.add_argument("--track", help="with --video")
    parser.add_argument("--sync", required=True)
    parser.add_argument("--trajectory", required=True)
    parser.add_argument("--commanded", required=True)
    parser.add_argument("--slip-csv", required=True)
    parser.add_argument("--fit", required=True)
    parser.add_argument("--simulation", help="absent where the model does not apply")
    parser.add_argument("--prediction-csv", help="prediction.csv (corrected odometry, predicted paths)")
    parser.add_argument("--prediction-json", help="prediction.json (the table)")
    parser.add_argument("--validation", help="validation.json of a video beside a motion source "
                        "(its video_motion_offset_s places the frames)")
    parser.add_argument("--out-recording", required=True)
    args = parser.parse_args(argv)
    # one thread for OpenCV's resize and JPEG encoding (and one for decoding, _frames): the
    # workflow runs a job per core, where more threads only add CPU (paper_straight's video:
    # 0.97 -> 0.74 CPU s decoded, downscaled and encoded)
    cv2.setNumThreads(1)
    d = args.drive
    meta = read_yaml_object(args.meta, drive=d)
    sync = read_json_object(args.sync, drive=d, numbers=("offset_s",))  # t_log - t_video in s
    fit = read_json_object(args.fit, drive=d)
    check_fit(fit, drive=d, path=args.fit)
    if bool(args.video) != bool(args.track):
        raise PipelineError("--video and --track go together", drive=d)
    video_offset_s = float(sync["offset_s"])
    if args.validation:     # sync.json is the motion source's clock; the video's is mapped onto it
        reference = read_json_object(args.validation, drive=d, numbers=("video_motion_offset_s",))
        video_offset_s += float(reference["video_motion_offset_s"])
    data = DriveRecordingData(
        drive_id=d, video=Path(args.video) if args.video else None,
        fps_override=(meta.get("video") or {}).get("fps"), offset_s=video_offset_s,
        track=read_track(args.track, drive=d) if args.track else None,
        trajectory=read_table(args.trajectory, "trajectory", drive=d),
        commanded=read_table(args.commanded, "commanded", drive=d),
        slip=read_table(args.slip_csv, "slip", drive=d), fit=fit,
        simulation=(read_table(args.simulation, "simulation", drive=d) if args.simulation
                    else None),
        robot=args.params.get("robot", {}),
        prediction=(read_csv_table(args.prediction_csv, columns=("t_s", "model", "x_m", "y_m"), drive=d,
                                   text_columns=("model",))
                    if args.prediction_csv else None),
        prediction_summary=read_json_object(args.prediction_json, drive=d) if args.prediction_json else None)
    try:
        write_recording(args.out_recording, data)
    except PipelineError as exc:
        raise exc.with_context(drive=d, file=args.video or args.trajectory) from None


if __name__ == "__main__":
    run_stage(main, stage="recording")
