"""Tracker (Open Source Physics) interoperability; compare its marks with our track
(tracker_comparison.json).

Reads

* Tracker project files: ``.trk`` (XML) and ``.trz`` (a zip holding one or more ``.trk``, the
  video and documentation). From the XML: the video clip (start frame, step size, frame
  interval), the image coordinate system (origin, angle of the x axis, scale in px per world
  unit), a calibration tape/stick, and every point-mass track's marks (frame number and image
  position). Tracker saves step positions in *image* coordinates, pixel corners on integers,
  so a pixel's centre is at ``+0.5``; here ``u_px = x - 0.5`` (OpenCV's convention, pixel
  centres on integers, as in ``track.csv``).
* Tracker's exported data (``tracker.txt``): delimited text (tab, comma or semicolon), an
  optional first line with the track's name, a header row (``t``, ``x``, ``y`` and whatever
  else was exported, e.g. ``frame``/``step``, ``pixel x``, ``pixel y``), one row per step; x and y
  in world units of Tracker's coordinate system.

Tracker's image-to-world transform (``ImageCoordSystem``): with origin (x0, y0), x-axis angle
theta (counter-clockwise on screen) and scales sx, sy (px per unit),
``x_img = x0 + sx (cos theta X - sin theta Y)``, ``y_img = y0 - sy (sin theta X + cos theta Y)``.
"""
from __future__ import annotations

import logging
import math
import re
import zipfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from pipeline.cli import run_stage, stage_parser
from pipeline.errors import PipelineError

log = logging.getLogger("slipstudy.tracker_io")


@dataclass(frozen=True)
class TrackerCoords:
    """Tracker's image coordinate system at frame 0 (fixed origin, angle and scale).

    Attributes
    ----------
    x0_px, y0_px : float
        Image position of the world origin (Tracker image coordinates).
    angle_rad : float
        Angle of the world x axis, counter-clockwise from the image x axis.
    xscale, yscale : float
        Pixels per world unit.
    """

    x0_px: float = 0.0
    y0_px: float = 0.0
    angle_rad: float = 0.0
    xscale: float = 1.0
    yscale: float = 1.0

    def world_to_image(self, X, Y) -> tuple[np.ndarray, np.ndarray]:
        """World (Tracker units) -> Tracker image coordinates."""
        X = np.asarray(X, float)
        Y = np.asarray(Y, float)
        c, s = math.cos(self.angle_rad), math.sin(self.angle_rad)
        return (self.x0_px + self.xscale * (c * X - s * Y),
                self.y0_px - self.yscale * (s * X + c * Y))

    def image_to_world(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """Tracker image coordinates -> world (Tracker units)."""
        dx = (np.asarray(x, float) - self.x0_px) / self.xscale
        dy = -(np.asarray(y, float) - self.y0_px) / self.yscale
        c, s = math.cos(self.angle_rad), math.sin(self.angle_rad)
        return c * dx + s * dy, -s * dx + c * dy


@dataclass(frozen=True)
class TrackerProject:
    """The parts of a Tracker project the pipeline uses.

    Attributes
    ----------
    coords : TrackerCoords
    tracks : dict of str -> DataFrame
        Point-mass marks per track name: ``frame, x_img, y_img, u_px, v_px``.
    tape : dict or None
        Calibration tape/stick end points (image coordinates) and its world length if saved.
    start_frame, step_size : int
        The video clip's first frame and frame step.
    frame_interval_s : float or None
        Tracker's time step between frames (``delta_t``), seconds.
    video_path : str or None
        The video's path inside the project (an ``ImageVideo``: its first image).
    video_class : str or None
        The class of Tracker's video object, without its package: ``ImageVideo`` for an
        image sequence, ``XuggleVideo``/``FFMPegVideo``/... for a movie.
    video_paths : tuple of str
        An ``ImageVideo``'s explicit list of frame images, when the project saves one (else
        the frames are the numbered series starting at ``video_path``).
    video_delta_t_s : float or None
        An ``ImageVideo``'s frame interval (its ``delta_t``), seconds.
    length_unit : str
    """

    coords: TrackerCoords
    tracks: dict = field(default_factory=dict)
    tape: dict | None = None
    start_frame: int = 0
    step_size: int = 1
    frame_interval_s: float | None = None
    video_path: str | None = None
    video_class: str | None = None
    video_paths: tuple = ()
    video_delta_t_s: float | None = None
    length_unit: str = "m"


# ------------------------------------------------------------------------------ XML parsing


def _props(obj: ET.Element) -> dict[str, ET.Element]:
    return {p.get("name"): p for p in obj.findall("property")}


def _value(prop: ET.Element | None):
    if prop is None:
        return None
    kind = prop.get("type")
    text = (prop.text or "").strip()
    if kind in ("double", "float"):
        return float(text)
    if kind == "int":
        return int(text)
    if kind == "boolean":
        return text == "true"
    if kind == "string":
        return text
    if kind == "object":
        return prop.find("object")
    return prop


def _frame_data(prop: ET.Element | None) -> dict[int, dict]:
    """A Tracker ``framedata`` array: ``{index: {name: value}}`` for ``[k]`` entries."""
    out: dict[int, dict] = {}
    if prop is None:
        return out
    for item in prop.findall("property"):
        m = re.fullmatch(r"\[(\d+)\]", item.get("name") or "")
        obj = item.find("object")
        if m and obj is not None:
            out[int(m.group(1))] = {k: _value(v) for k, v in _props(obj).items()}
    return out


def parse_trk(text: str | bytes, *, source: str | Path = "tracker.trk") -> TrackerProject:
    """Parse a Tracker ``.trk`` XML document.

    Raises
    ------
    PipelineError
        If the text is not Tracker XML.
    """
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise PipelineError(f"not a Tracker project (XML error: {exc})", file=source) from None
    if root.tag != "object" or "TrackerPanel" not in (root.get("class") or ""):
        raise PipelineError("not a Tracker project (expected an <object class=...TrackerPanel> "
                            "root)", file=source)
    top = _props(root)
    coords = TrackerCoords()
    cobj = _value(top.get("coords"))
    if cobj is not None:
        fd = _frame_data(_props(cobj).get("framedata"))
        if fd:
            d = fd[min(fd)]
            coords = TrackerCoords(
                x0_px=float(d.get("xorigin", 0.0)), y0_px=float(d.get("yorigin", 0.0)),
                angle_rad=math.radians(float(d.get("angle", 0.0))),
                xscale=float(d.get("xscale", 1.0)), yscale=float(d.get("yscale", 1.0)))
    start, step, video, video_class, video_paths, video_dt = 0, 1, None, None, (), None
    clip = _value(top.get("videoclip"))
    if clip is not None:
        cp = _props(clip)
        start = int(_value(cp.get("startframe")) or 0)
        step = int(_value(cp.get("stepsize")) or 1)
        vobj = _value(cp.get("video"))
        if vobj is not None:
            vp = _props(vobj)
            video = _value(vp.get("path"))
            video_class = (vobj.get("class") or "").rsplit(".", 1)[-1] or None
            paths = vp.get("paths")
            if paths is not None:
                video_paths = tuple((q.text or "").strip() for q in paths.findall("property")
                                    if (q.text or "").strip())
            d_ms = _value(vp.get("delta_t"))
            video_dt = None if d_ms is None else float(d_ms) / 1000.0
    dt = None
    cc = _value(top.get("clipcontrol"))
    if cc is not None:
        d_ms = _value(_props(cc).get("delta_t"))
        dt = None if d_ms is None else float(d_ms) / 1000.0
    tracks: dict[str, pd.DataFrame] = {}
    tape = None
    tprop = top.get("tracks")
    for item in (tprop.findall("property") if tprop is not None else []):
        obj = item.find("object")
        if obj is None:
            continue
        cls = obj.get("class") or ""
        p = _props(obj)
        name = _value(p.get("name")) or cls.rsplit(".", 1)[-1]
        if cls.endswith(".PointMass"):
            fd = _frame_data(p.get("framedata"))
            frames = sorted(k for k, v in fd.items() if "x" in v and "y" in v)
            x = np.array([fd[k]["x"] for k in frames], float)
            y = np.array([fd[k]["y"] for k in frames], float)
            tracks[name] = pd.DataFrame({"frame": np.array(frames, int), "x_img": x,
                                         "y_img": y, "u_px": x - 0.5, "v_px": y - 0.5})
        elif cls.endswith(".TapeMeasure") and tape is None:
            fd = _frame_data(p.get("framedata"))
            if fd:
                d = fd[min(fd)]
                tape = {k: float(d[k]) for k in ("x1", "y1", "x2", "y2") if k in d}
                tape["length_px"] = math.hypot(tape.get("x2", 0) - tape.get("x1", 0),
                                               tape.get("y2", 0) - tape.get("y1", 0))
                tape["length_world"] = tape["length_px"] / coords.xscale
                tape["stick_mode"] = bool(_value(p.get("stickmode")))
    unit = _value(top.get("length_unit")) or "m"
    return TrackerProject(coords=coords, tracks=tracks, tape=tape, start_frame=start,
                          step_size=step, frame_interval_s=dt, video_path=video,
                          video_class=video_class, video_paths=video_paths,
                          video_delta_t_s=video_dt, length_unit=unit)


def read_tracker_project(path: str | Path) -> TrackerProject:
    """Read a ``.trk`` file, or the (first) ``.trk`` inside a ``.trz`` project zip."""
    path = Path(path)
    if not path.is_file():
        raise PipelineError("Tracker file not found", file=path)
    if zipfile.is_zipfile(path):
        with zipfile.ZipFile(path) as z:
            names = sorted(n for n in z.namelist() if n.lower().endswith(".trk"))
            if not names:
                raise PipelineError("the Tracker project zip holds no .trk file", file=path)
            return parse_trk(z.read(names[0]), source=f"{path}:{names[0]}")
    return parse_trk(path.read_bytes(), source=path)


# ------------------------------------------------------------------------------ text export


def _number(s: str) -> float:
    s = s.strip()
    if not s:
        return math.nan
    try:
        return float(s)
    except ValueError:
        return float(s.replace(",", "."))  # decimal comma of some locales


def read_tracker_text(path: str | Path | None = None, *, text: str | None = None) -> pd.DataFrame:
    """Read Tracker's exported data text.

    Returns
    -------
    DataFrame
        The columns as named in the header (lower-cased, spaces to ``_``: ``t, x, y,
        pixel_x, ...``), numeric; ``attrs["track_name"]`` holds the name line if any.

    Raises
    ------
    PipelineError
        Without a header holding ``x`` and ``y`` (or ``pixel_x`` and ``pixel_y``), or with
        non-numeric data.
    """
    source = path if path is not None else "<text>"
    if text is None:
        try:
            text = Path(path).read_text(encoding="utf-8-sig")
        except (OSError, UnicodeDecodeError) as exc:
            raise PipelineError(f"cannot read Tracker text ({exc})", file=source) from None
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines:
        raise PipelineError("empty Tracker data file", file=source)
    delim = "\t" if "\t" in "".join(lines[:3]) else (";" if ";" in lines[min(1, len(lines) - 1)]
                                                   else ",")
    name = None
    head = 0
    first = [c.strip() for c in lines[0].split(delim)]
    if len(first) == 1 or not any(c.lower() in ("x", "y", "t", "pixel x", "pixel_x")
                                  for c in first):
        name, head = lines[0].strip(), 1
    if head >= len(lines):
        raise PipelineError("no header row (expected column names t, x, y)", file=source)
    cols = [re.sub(r"\s+", "_", c.strip().lower()) for c in lines[head].split(delim)]
    has_xy = {"x", "y"} <= set(cols) or {"pixel_x", "pixel_y"} <= set(cols)
    if not has_xy:
        raise PipelineError(f"expected columns x and y (or pixel x, pixel y) in the header, "
                            f"got {', '.join(cols)}", file=source, key="x")
    rows = []
    for k, ln in enumerate(lines[head + 1:], start=head + 2):
        cells = ln.split(delim)
        try:
            vals = [_number(c) for c in cells[:len(cols)]]
        except ValueError:
            raise PipelineError(f"line {k}: expected numbers, got {ln.strip()!r}",
                                file=source) from None
        rows.append(vals + [math.nan] * (len(cols) - len(vals)))
    df = pd.DataFrame(rows, columns=cols, dtype=float)
    df.attrs["track_name"] = name
    return df


# ------------------------------------------------------------------------------ comparison


def fit_similarity(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, bool]:
    """Least-squares similarity (rotation, uniform scale, translation, optional mirror)
    mapping ``src`` (n, 2) onto ``dst`` (n, 2); returns (3x3 matrix, mirrored)."""
    zs = src[:, 0] + 1j * src[:, 1]
    zd = dst[:, 0] + 1j * dst[:, 1]
    best = None
    for mirror in (False, True):
        z = np.conj(zs) if mirror else zs
        A = np.column_stack([z, np.ones_like(z)])
        (a, b), *_ = np.linalg.lstsq(A, zd, rcond=None)
        r = float(np.sum(np.abs(A @ np.array([a, b]) - zd) ** 2))
        if best is None or r < best[0]:
            best = (r, a, b, mirror)
    _, a, b, mirror = best
    if mirror:   # x + iy -> a (x - iy) + b
        M = np.array([[a.real, a.imag, b.real], [a.imag, -a.real, b.imag], [0, 0, 1.0]])
    else:
        M = np.array([[a.real, -a.imag, b.real], [a.imag, a.real, b.imag], [0, 0, 1.0]])
    return M, mirror


def tracker_marks_from_text(df: pd.DataFrame, track: pd.DataFrame) -> tuple[pd.DataFrame, str]:
    """Frame numbers and image positions of a Tracker text export, matched to our track.

    Frames come from a ``frame`` column, else from ``t`` (nearest frame time of our track,
    within half a frame; Tracker's t is 0 at the clip's start frame, taken as frame 0).
    Positions come from ``pixel_x, pixel_y`` when exported (Tracker image coordinates), else
    from world ``x, y`` mapped into the image by the least-squares similarity that best fits
    our track on the common frames (the export carries no coordinate system); the method used
    is returned.
    """
    ours = track.loc[~track["lost"].astype(bool)]
    if "frame" in df.columns:
        frames = df["frame"].to_numpy(float)
    elif "t" in df.columns:
        t_ours = track["t_video_s"].to_numpy(float)
        dt = float(np.median(np.diff(t_ours))) if len(t_ours) > 1 else 1.0
        # Tracker's t counts from the clip's first frame; ours from the container's first timestamp.
        tt = df["t"].to_numpy(float) + (t_ours[0] if len(t_ours) else 0.0)
        idx = np.clip(np.searchsorted(t_ours, tt), 0, len(t_ours) - 1)
        idx_prev = np.clip(idx - 1, 0, len(t_ours) - 1)
        pick = np.where(np.abs(t_ours[idx_prev] - tt) < np.abs(t_ours[idx] - tt), idx_prev, idx)
        frames = np.where(np.abs(t_ours[pick] - tt) <= dt / 2,
                          track["frame"].to_numpy()[pick], np.nan)
    else:
        raise PipelineError("expected a frame or t column to match Tracker's steps to frames",
                            key="t")
    marks = pd.DataFrame({"frame": frames})
    if {"pixel_x", "pixel_y"} <= set(df.columns):
        marks["u_px"] = df["pixel_x"].to_numpy(float) - 0.5
        marks["v_px"] = df["pixel_y"].to_numpy(float) - 0.5
        method = "pixel columns of the export"
        marks = marks.dropna()
    else:
        marks["X"], marks["Y"] = df["x"].to_numpy(float), df["y"].to_numpy(float)
        marks = marks.dropna()
        common = marks.merge(ours[["frame", "u_px", "v_px"]], on="frame")
        if len(common) < 3:
            raise PipelineError(f"only {len(common)} frames in common with our track; at least "
                                f"3 are needed to place Tracker's world coordinates in the image")
        M, mirrored = fit_similarity(common[["X", "Y"]].to_numpy(), common[["u_px", "v_px"]].to_numpy())
        uv = (M @ np.vstack([marks["X"], marks["Y"], np.ones(len(marks))]))[:2]
        marks["u_px"], marks["v_px"] = uv[0], uv[1]
        method = ("world x, y placed in the image by a fitted similarity"
                  + (" (mirrored)" if mirrored else ""))
    marks["frame"] = marks["frame"].astype(int)
    return marks[["frame", "u_px", "v_px"]], method


def compare_with_marks(track: pd.DataFrame, marks: pd.DataFrame) -> dict:
    """RMSE etc. of our track against Tracker's marks on the frames both have.

    Returns
    -------
    dict
        ``n_frames`` (common frames where we found the marker), ``rmse_px``,
        ``max_error_px``, ``mean_offset_px`` ([du, dv], ours minus Tracker's),
        ``frames`` ([first, last]), ``n_tracker_frames``, ``n_lost_on_tracker_frames``.
    """
    m = marks.merge(track[["frame", "u_px", "v_px", "lost"]], on="frame", suffixes=("_tk", ""))
    lost = m["lost"].astype(bool) | m["u_px"].isna()
    ok = m.loc[~lost]
    du = ok["u_px"].to_numpy() - ok["u_px_tk"].to_numpy()
    dv = ok["v_px"].to_numpy() - ok["v_px_tk"].to_numpy()
    e = np.hypot(du, dv)
    n = int(len(e))
    return {
        "n_frames": n,
        "rmse_px": float(np.sqrt(np.mean(e ** 2))) if n else None,
        "max_error_px": float(e.max()) if n else None,
        "mean_offset_px": [float(du.mean()), float(dv.mean())] if n else None,
        "frames": [int(ok["frame"].min()), int(ok["frame"].max())] if n else None,
        "n_tracker_frames": int(len(marks)),
        "n_lost_on_tracker_frames": int(lost.sum()),
    }


def _pick_track(project: TrackerProject, marker: dict | None) -> tuple[str, pd.DataFrame]:
    """The point mass marking our marker: the one nearest the marked point at its frame."""
    if not project.tracks:
        raise PipelineError("the Tracker project has no point-mass track", key="tracks")
    if marker is None or len(project.tracks) == 1:
        name = max(project.tracks, key=lambda k: len(project.tracks[k]))
        return name, project.tracks[name]
    f0 = int(marker["frame"])
    u0, v0 = marker["center_px"]

    def dist(df: pd.DataFrame) -> float:
        k = int(np.argmin(np.abs(df["frame"].to_numpy() - f0)))
        return float(np.hypot(df["u_px"].iloc[k] - u0, df["v_px"].iloc[k] - v0))

    name = min(project.tracks, key=lambda k: dist(project.tracks[k]))
    return name, project.tracks[name]


def compare_tracker_file(track: pd.DataFrame, tracker_path: str | Path,
                         marker: dict | None = None) -> dict:
    """Read a Tracker file (``.trk``, ``.trz`` or exported ``.txt``) and compare with our track."""
    tracker_path = Path(tracker_path)
    is_project = tracker_path.suffix.lower() in (".trk", ".trz") or zipfile.is_zipfile(tracker_path)
    if is_project:
        project = read_tracker_project(tracker_path)
        name, marks = _pick_track(project, marker)
        method = "image positions of the project's point-mass marks"
        kind = "project"
    else:
        df = read_tracker_text(tracker_path)
        marks, method = tracker_marks_from_text(df, track)
        name = df.attrs.get("track_name")
        kind = "data_text"
    result = {"source": tracker_path.name, "kind": kind, "track_name": name,
              "alignment": method}
    result.update(compare_with_marks(track, marks))
    return result


def main(argv: Sequence[str] | None = None) -> None:
    from pipeline.io import read_csv_table, read_yaml_object, write_json

    parser = stage_parser(__doc__)
    parser.add_argument("--meta", required=True)
    parser.add_argument("--track", required=True)
    parser.add_argument("--tracker", required=True)
    parser.add_argument("--out-comparison", required=True)
    args = parser.parse_args(argv)
    meta = read_yaml_object(args.meta, drive=args.drive)
    track = read_csv_table(args.track, columns=("frame", "t_video_s", "u_px", "v_px", "lost"),
                           drive=args.drive)
    track["lost"] = track["lost"].astype(str).str.lower().isin(["true", "1"])
    try:
        result = compare_tracker_file(track, args.tracker, meta.get("marker"))
    except PipelineError as exc:
        raise exc.with_context(drive=args.drive, file=args.tracker) from None
    log.info("Tracker comparison: %s frames, RMSE %s px, max %s px", result["n_frames"],
             result["rmse_px"], result["max_error_px"])
    write_json(args.out_comparison, result)


if __name__ == "__main__":
    run_stage(main, stage="tracker_io")
