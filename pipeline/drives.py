"""Drive discovery (docs/formats.md, "A drive"): every folder of ``raw_dir`` holding a ``drive.yaml``.

Metadata problems of all drives are collected and reported together, before any job runs.
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

from pipeline.config import read_yaml, validate_drive_metadata
from pipeline.errors import PipelineError

DRIVE_ID_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]*")
VIDEO_NAMES = ("video.mp4", "video.avi", "video.mov", "video.mkv")
VIDEO_FOLDER = "video"   # an image sequence: numbered .jpg/.png/.tif frames, needs video.fps
WHEEL_LOG_NAMES = ("wheels.csv", "wheels.bag", "wheels.mcap", "wheels")
TRACKER_NAMES = ("tracker.txt", "tracker.trk", "tracker.trz")
MOTION_NAME = "motion.csv"   # motion capture: t_s, x_m, y_m [, yaw_rad]
# results_dir/study/ holds the study-level outputs, so no drive may be called that.
STUDY_DIR = "study"
#: default uncertainty (1 sigma, per axis) of a tape-measured ``marker.body_xy_m``, m
TAPE_UNCERTAINTY_M = 0.005


@dataclass(frozen=True)
class Drive:
    """One test drive's input files."""

    drive_id: str
    folder: Path
    meta_path: Path
    video: Path | None   # a movie file, a ``video/`` folder of images, the Tracker project; None
    wheel_log: Path      # (a motion-capture drive without a video)
    tracker_file: Path | None
    truth_dir: Path | None
    robot: str = ""
    surface: str = "default"
    motion_file: Path | None = None   # motion.csv (motion capture), if the drive has one
    motion_topic: str | None = None   # drive.yaml motion.topic: a pose topic in the wheel bag
    marker: str = ""                  # the tracked marker's kind (:func:`marker_kind`)
    marker_body_xy_m: tuple[float, float] | None = None   # drive.yaml marker.body_xy_m (tape-measured)
    marker_body_xy_uncertainty_m: float = TAPE_UNCERTAINTY_M

    @property
    def group(self) -> str:
        """``robot/surface``: drives of one group share the physical parameters of floor and tyres."""
        return f"{self.robot}/{self.surface}"

    @property
    def motion_source(self) -> str:
        """Where the measured motion comes from: ``capture`` (motion.csv or a pose topic) or
        ``video`` (the marker's track)."""
        return "capture" if (self.motion_file or self.motion_topic) else "video"

    @property
    def motion_has_heading(self) -> bool:
        """The motion capture measures the heading (a pose topic, or ``yaw_rad`` in motion.csv)."""
        if self.motion_topic:
            return True
        if self.motion_file is None:
            return False
        with open(self.motion_file, encoding="utf-8", errors="replace") as fh:
            header = fh.readline()
        return "yaw_rad" in [c.strip() for c in header.split(",")]

    @property
    def wheel_log_kind(self) -> str:
        """``csv``, ``bag`` (ROS 1), ``mcap`` or ``ros2`` (a ROS 2 bag folder)."""
        if self.wheel_log.is_dir():
            return "ros2"
        return self.wheel_log.suffix.lstrip(".")


def _wheel_logs(folder: Path) -> list[Path]:
    found = []
    for name in WHEEL_LOG_NAMES:
        p = folder / name
        if name == "wheels" and p.is_dir():
            found.append(p)
        elif name != "wheels" and p.is_file():
            found.append(p)
    return found


def _project_images(trackers: list[Path]) -> Path | None:
    """The Tracker project (``tracker.trz``) whose video is an image sequence inside it."""
    from pipeline.tracker_io import read_tracker_project

    for p in trackers:
        if p.suffix == ".trz":
            try:
                if read_tracker_project(p).video_class == "ImageVideo":
                    return p
            except PipelineError:
                return None   # the tracker comparison reports a broken project
    return None


def _videos(folder: Path, meta: dict | None, trackers: list[Path]) -> tuple[list[Path], str | None]:
    """The drive's video (a movie, a ``video/`` folder of images, or a Tracker project holding
    an image sequence) and the metadata problem, if any."""
    videos = [folder / n for n in VIDEO_NAMES if (folder / n).is_file()]
    if (folder / VIDEO_FOLDER).is_dir():
        videos.append(folder / VIDEO_FOLDER)
    names = " / ".join(VIDEO_NAMES + (f"{VIDEO_FOLDER}/ (numbered images)",))
    if not videos:
        project = _project_images(trackers)
        if project is not None:
            return [project], None
    if len(videos) != 1:
        got = ", ".join(v.name + ("/" if v.is_dir() else "") for v in videos) or "none"
        return videos, f"{folder}: expected exactly one video ({names}), got {got}"
    if videos[0].is_dir() and meta is not None and not (meta.get("video") or {}).get("fps"):
        return videos, (f"{folder / 'drive.yaml'}: key 'video.fps': required with an image-sequence "
                        f"video ({videos[0]}/): still images carry no time; set the camera's "
                        f"frame rate, e.g. video: {{fps: 240}}")
    return videos, None


def inspect_drive(folder: Path, robots: dict | None) -> tuple[Drive | None, list[str]]:
    """Check one drive folder; return the drive (or None) and its metadata problems."""
    meta_path = folder / "drive.yaml"
    problems: list[str] = []
    if not DRIVE_ID_PATTERN.fullmatch(folder.name):
        problems.append(f"{folder}: folder name '{folder.name}' is not a valid drive_id "
                        f"(expected letters, digits, '_' or '-', starting with a letter or digit)")
    elif folder.name == STUDY_DIR:
        problems.append(f"{folder}: '{STUDY_DIR}' is reserved for the study-level results; "
                        f"rename the folder")
    meta = None
    try:
        meta = read_yaml(meta_path)
        problems += validate_drive_metadata(meta, path=meta_path, drive=folder.name, robots=robots)
    except PipelineError as exc:
        problems.append(exc.describe())
    readable = isinstance(meta, dict)      # else its problem is already listed
    meta = meta if readable else {}
    motion_file = folder / MOTION_NAME if (folder / MOTION_NAME).is_file() else None
    motion = meta.get("motion")
    motion_topic = motion.get("topic") if isinstance(motion, dict) else None
    has_motion = motion_file is not None or bool(motion_topic)
    trackers = [folder / n for n in TRACKER_NAMES if (folder / n).is_file()]
    videos, video_problem = _videos(folder, meta if readable else None, trackers)
    if video_problem and not (has_motion and not videos):
        problems.append(video_problem if videos or not readable else
                        video_problem + f", and no motion source ({MOTION_NAME} or motion.topic "
                        f"in drive.yaml)")
    logs = _wheel_logs(folder)
    if motion_file is not None and motion_topic:
        problems.append(f"{meta_path}: key 'motion.topic': the drive has {MOTION_NAME} too; "
                        f"give one motion source (remove motion.topic or {MOTION_NAME})")
    if motion_topic and len(logs) == 1 and logs[0].name == "wheels.csv":
        problems.append(f"{meta_path}: key 'motion.topic': a pose topic is read from the drive's "
                        f"ROS bag, but its wheel log is wheels.csv (use {MOTION_NAME} instead)")
    if "wheels" in meta and len(logs) == 1 and logs[0].name == "wheels.csv":
        problems.append(f"{meta_path}: key 'wheels': selects messages of a ROS bag, but the "
                        f"drive's wheel log is wheels.csv (remove the key)")
    if len(videos) == 1 and readable:
        problems += [f"{meta_path}: key '{k}': missing required key (a drive with a video needs "
                     f"calibration and marker)" for k in ("calibration", "marker")
                     if k not in meta]
    elif not videos and has_motion:
        problems += [f"{meta_path}: key '{k}': not used without a video (the motion source "
                     f"gives metres directly); remove it" for k in ("calibration", "marker")
                     if k in meta]
    if len(logs) != 1:
        got = ", ".join(p.name for p in logs) or "none"
        problems.append(f"{folder}: expected exactly one wheel log (wheels.csv, wheels.bag, "
                        f"wheels.mcap or a ROS 2 bag folder wheels/), got {got}")
    truth = folder / "truth"
    if problems:
        return None, problems
    return Drive(drive_id=folder.name, folder=folder, meta_path=meta_path,
                 video=videos[0] if videos else None,
                 wheel_log=logs[0], tracker_file=trackers[0] if trackers else None,
                 truth_dir=truth if truth.is_dir() else None, robot=str(meta["robot"]),
                 surface=str(meta.get("surface") or "default"), motion_file=motion_file,
                 motion_topic=motion_topic or None, marker=marker_kind(meta, bool(videos)),
                 **measured_marker_place(meta)), []


def measured_marker_place(meta: dict) -> dict:
    """``marker_body_xy_m`` (tuple or None) and ``marker_body_xy_uncertainty_m`` of a drive.yaml: the
    tracked point's tape-measured place on the body (x forward, y left of the robot's geometric
    centre, m) and its uncertainty (default :data:`TAPE_UNCERTAINTY_M`)."""
    marker = meta.get("marker") if isinstance(meta.get("marker"), dict) else {}
    xy = marker.get("body_xy_m")
    return {"marker_body_xy_m": None if xy is None else (float(xy[0]), float(xy[1])),
            "marker_body_xy_uncertainty_m": float(marker.get("body_xy_uncertainty_m", TAPE_UNCERTAINTY_M))}


def marker_kind(meta: dict, has_video: bool) -> str:
    """The kind of the tracked point, so that drives tracking the same marker share its place on the
    body: ``aruco <dictionary> <id>`` for a tag on the robot, ``round`` for a round mark (one per
    robot), ``motion`` for a motion-capture point (``motion.point_m``, default the pose's origin)."""
    if not has_video:
        point = (meta.get("motion") or {}).get("point_m") if isinstance(meta.get("motion"), dict) else None
        return "motion" if not point else f"motion {float(point[0]):g} {float(point[1]):g}"
    marker = meta.get("marker") or {}
    tag = marker.get("aruco") if isinstance(marker, dict) else None
    if isinstance(tag, dict):
        return f"aruco {tag.get('dictionary')} {tag.get('id')}"
    return "round"


def not_a_drive(folder: Path) -> list[str]:
    """Why a folder without a readable ``drive.yaml`` looks like a drive anyway (empty: it does not).

    A misnamed metadata file (``drive.yml``, ``Drive.yaml``, ``drive.yaml.txt``), a ``drive.yaml``
    that is a dangling symbolic link or a folder, or a video and a wheel log without metadata
    would otherwise be skipped without a word.
    """
    meta = folder / "drive.yaml"
    if meta.is_symlink() and not meta.exists():
        return [f"{meta}: a symbolic link to {os.readlink(meta)}, which does not exist; "
                f"fix the link or copy the file in"]
    if meta.exists():
        return [f"{meta}: expected a file, found a folder"]
    try:
        names = sorted(p.name for p in folder.iterdir())
    except OSError as exc:
        return [f"{folder}: cannot list the folder ({exc.strerror})"]
    lookalikes = [n for n in names if n.lower().startswith("drive.") and n != "drive.yaml"]
    if lookalikes:
        return [f"{folder}: no drive.yaml, but {', '.join(lookalikes)}; the metadata file must be "
                f"named exactly drive.yaml"]
    data = [n for n in names if n in VIDEO_NAMES or n in WHEEL_LOG_NAMES or n == "video"
            or n in TRACKER_NAMES]
    if data:
        return [f"{folder}: holds {', '.join(data)} but no drive.yaml; add one (docs/formats.md) or "
                f"move the folder out of raw_dir"]
    return []


def discover_drives(raw_dir: Path, robots: dict | None = None) -> dict[str, Drive]:
    """Find and check every drive in ``raw_dir``.

    Parameters
    ----------
    raw_dir : Path
        Folder with one sub-folder per drive.
    robots : dict, optional
        The config's ``robots:`` mapping; when given, ``robot:`` keys are checked against it.

    Returns
    -------
    dict
        ``drive_id -> Drive``, sorted by id.

    Raises
    ------
    PipelineError
        Listing the problems of every bad drive at once.
    """
    raw_dir = Path(raw_dir)
    if not raw_dir.is_dir():
        raise PipelineError("raw_dir does not exist or is not a folder", file=raw_dir, key="raw_dir")
    drives: dict[str, Drive] = {}
    problems: list[str] = []
    for folder in sorted(p for p in raw_dir.iterdir() if p.is_dir()):
        if not (folder / "drive.yaml").is_file():
            problems += not_a_drive(folder)
            continue
        drive, found = inspect_drive(folder, robots)
        problems += found
        if drive is not None:
            drives[drive.drive_id] = drive
    if problems:
        raise PipelineError(
            f"{len(problems)} metadata problem(s) in {raw_dir}; nothing was run:\n  - "
            + "\n  - ".join(problems))
    return drives
