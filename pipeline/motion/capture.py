"""Motion capture as the measured motion: ``motion.csv`` or a pose topic in the drive's bag.

Both give the pose of a rigid body on their own clock; the tracked point is the body's origin
or ``motion.point_m`` (body frame, m). The heading is the yaw of the body's x axis projected
on the world's x-y plane (``atan2(R10, R00)``), which stays right when the rigid body's frame
is tilted against the robot.

Dropouts are gaps: a motion-capture bridge that loses the body often keeps publishing its last
pose. A message whose pose is bit-identical to the previous one is such a held value (a real
measurement of a body at rest still differs in its last bits from noise) and is dropped, so
the gap stays a gap; their number is logged.
"""
from __future__ import annotations

import csv
import io
import logging
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from pipeline.errors import PipelineError
from pipeline.motion import MEASURED_COLUMNS, YAW_COLUMN

log = logging.getLogger("slipstudy.motion")

POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TransformStamped",
              "nav_msgs/msg/Odometry")


def yaw_from_quaternion(qx, qy, qz, qw) -> np.ndarray:
    """Heading of the body's x axis in the world x-y plane (rad, in (-pi, pi])."""
    qx, qy, qz, qw = (np.asarray(a, dtype=float) for a in (qx, qy, qz, qw))
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r10 = 2.0 * (qx * qy + qw * qz)
    return np.arctan2(r10, r00)


def tracked_point(x_m, y_m, yaw_rad, point_m: Sequence[float] | None):
    """World position of the body-frame point ``point_m`` of a body at ``(x, y, yaw)``."""
    x = np.asarray(x_m, dtype=float)
    y = np.asarray(y_m, dtype=float)
    if point_m is None or (point_m[0] == 0 and point_m[1] == 0):
        return x, y
    if yaw_rad is None:
        raise PipelineError("motion.point_m needs the heading, but the motion source has no "
                            "yaw_rad", key="motion.point_m")
    px, py = float(point_m[0]), float(point_m[1])
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return x + c * px - s * py, y + s * px + c * py


def drop_held_samples(frame: pd.DataFrame, value_columns: Sequence[str]) -> tuple[pd.DataFrame, int]:
    """Remove samples whose values all equal the previous sample's (a held pose); returns the
    kept rows and how many were dropped."""
    values = frame[list(value_columns)].to_numpy(dtype=float)
    held = np.zeros(len(frame), dtype=bool)
    if len(frame) > 1:
        held[1:] = np.all(values[1:] == values[:-1], axis=1)
    return frame.loc[~held].reset_index(drop=True), int(held.sum())


def _finish(t, x, y, yaw, *, point_m, file, drive, key) -> pd.DataFrame:
    t = np.asarray(t, dtype=float)
    if t.size < 2:
        raise PipelineError(f"the motion source has {t.size} sample(s); at least 2 are needed",
                            drive=drive, file=file, key=key)
    order = np.argsort(t, kind="stable")
    if np.any(np.diff(t) < 0):
        log.warning("%s: %s stamps are not in order; sorted", file, key)
    t = t[order]
    x, y = np.asarray(x, float)[order], np.asarray(y, float)[order]
    yaw = None if yaw is None else np.asarray(yaw, float)[order]
    dup = np.flatnonzero(np.diff(t) == 0)
    if dup.size:
        keep = np.ones(t.size, dtype=bool)
        keep[dup + 1] = False
        log.warning("%s: %d samples repeat the previous stamp; the later ones are dropped",
                    file, dup.size)
        t, x, y = t[keep], x[keep], y[keep]
        yaw = None if yaw is None else yaw[keep]
    try:
        px, py = tracked_point(x, y, yaw, point_m)
    except PipelineError as exc:
        raise exc.with_context(drive=drive, file=file) from None
    out = pd.DataFrame({"t_source_s": t, "x_m": px, "y_m": py})
    if yaw is not None:
        out[YAW_COLUMN] = yaw
    return out


def parse_motion_csv(text: str, *, point_m=None, path: str | Path = "motion.csv",
                     drive: str | None = None) -> pd.DataFrame:
    """Parse ``motion.csv``: ``t_s, x_m, y_m`` and optional ``yaw_rad`` (one header row).

    Rows with an empty ``x_m``/``y_m`` are dropouts (kept as gaps); ``t_s`` must be strictly
    increasing and finite.

    Returns
    -------
    DataFrame
        ``t_source_s, x_m, y_m`` (+ ``yaw_rad``), the visible samples of the tracked point.
    """
    if not text.strip():
        raise PipelineError("the motion file is empty (expected a header row t_s, x_m, y_m "
                            "[, yaw_rad] and one row per sample)", drive=drive, file=path)
    try:
        frame = pd.read_csv(io.StringIO(text), dtype=str, keep_default_na=False,
                            skipinitialspace=True, index_col=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, ValueError, csv.Error) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise PipelineError(f"not a readable comma-separated table: {first}", drive=drive,
                            file=path) from None
    frame.columns = [str(c).strip() for c in frame.columns]
    for col in ("t_s", "x_m", "y_m"):
        if col not in frame.columns:
            raise PipelineError(f"missing column (expected t_s, x_m, y_m and optionally yaw_rad; "
                                f"found {', '.join(frame.columns) or 'none'})",
                                drive=drive, file=path, key=col)
    numbers = {c: pd.to_numeric(frame[c].replace("", np.nan), errors="coerce").to_numpy(float)
               for c in frame.columns if c in ("t_s", "x_m", "y_m", YAW_COLUMN)}
    for c in numbers:
        bad = np.flatnonzero(~np.isfinite(numbers[c]) & (frame[c].str.strip() != "").to_numpy())
        if bad.size:
            i = int(bad[0])
            raise PipelineError(f"expected a number in data row {i + 1} (line {i + 2}), got "
                                f"{frame[c].iloc[i]!r}", drive=drive, file=path, key=c)
    t = numbers["t_s"]
    if not np.all(np.isfinite(t)):
        i = int(np.flatnonzero(~np.isfinite(t))[0])
        raise PipelineError(f"t_s is empty in data row {i + 1} (line {i + 2})", drive=drive,
                            file=path, key="t_s")
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise PipelineError(f"t_s must be strictly increasing; data row {i + 1} (line {i + 2}) "
                            f"has {t[i]!r} after {t[i - 1]!r}", drive=drive, file=path, key="t_s")
    seen = np.isfinite(numbers["x_m"]) & np.isfinite(numbers["y_m"])
    yaw = numbers.get(YAW_COLUMN)
    if yaw is not None:
        seen &= np.isfinite(yaw)
    gaps = int((~seen).sum())
    if gaps:
        log.info("%s: %d samples without a position (dropouts) are gaps", path, gaps)
    return _finish(t[seen], numbers["x_m"][seen], numbers["y_m"][seen],
                   None if yaw is None else np.unwrap(yaw[seen]), point_m=point_m,
                   file=path, drive=drive, key="t_s")


def read_pose_topic(path: str | Path, topic: str, *, point_m=None,
                    drive: str | None = None) -> tuple[pd.DataFrame, dict]:
    """Read a pose topic of a ROS bag as the measured motion.

    Parameters
    ----------
    path : str or Path
        ``wheels.bag`` (ROS 1), ``wheels.mcap`` or a ROS 2 bag folder.
    topic : str
        ``drive.yaml`` ``motion.topic``; ``PoseStamped``, ``TransformStamped`` or ``Odometry``.
    point_m : [x, y], optional
        Tracked point in the body frame (m).

    Returns
    -------
    (DataFrame, dict)
        ``t_source_s`` (header stamps, s), ``x_m, y_m, yaw_rad`` (yaw unwrapped) of the samples
        that are real measurements, and counts: ``messages``, ``held`` (repeats of the previous
        pose, dropped), ``stamp_minus_record_s`` (median header stamp minus the bag's record
        time: negative = the stamps trail the recording).
    """
    from rosbags.highlevel import AnyReader

    from pipeline.leo_msgs import typestore_with_leo_msgs
    from pipeline.wheels import _bag_kind

    path = Path(path)
    store = typestore_with_leo_msgs(_bag_kind(path))
    try:
        reader = AnyReader([path], default_typestore=store)
        reader.open()
    except Exception as exc:  # rosbags raises several types for unreadable bags
        raise PipelineError(f"cannot open the ROS bag: {exc}", drive=drive, file=path) from None
    rows = []
    try:
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns or conns[0].msgtype not in POSE_TYPES:
            found = ", ".join(sorted({f"{c.topic} ({c.msgtype})" for c in reader.connections}))
            what = (f"topic {topic} has type {conns[0].msgtype}" if conns
                    else f"no topic {topic}")
            raise PipelineError(f"{what}; motion.topic must name a pose topic "
                                f"({', '.join(POSE_TYPES)}); topics found: {found or 'none'}",
                                drive=drive, file=path, key="motion.topic")
        for index, (conn, record_ns, raw) in enumerate(reader.messages(connections=conns)):
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as exc:
                raise PipelineError(f"message {index + 1} on {topic} cannot be decoded: {exc}",
                                    drive=drive, file=path, key="motion.topic") from None
            if conn.msgtype.endswith("TransformStamped"):
                p, q = msg.transform.translation, msg.transform.rotation
            elif conn.msgtype.endswith("Odometry"):
                p, q = msg.pose.pose.position, msg.pose.pose.orientation
            else:
                p, q = msg.pose.position, msg.pose.orientation
            stamp = msg.header.stamp
            rows.append((float(stamp.sec) + float(stamp.nanosec) * 1e-9, record_ns * 1e-9,
                         p.x, p.y, p.z, q.x, q.y, q.z, q.w))
    finally:
        reader.close()
    if not rows:
        raise PipelineError(f"the bag has no messages on {topic}", drive=drive, file=path,
                            key="motion.topic")
    frame = pd.DataFrame(rows, columns=["t", "rec", "x", "y", "z", "qx", "qy", "qz", "qw"])
    bad = ~np.isfinite(frame[["x", "y", "qx", "qy", "qz", "qw"]].to_numpy()).all(axis=1)
    frame = frame.loc[~bad]
    if np.all(frame["t"] == 0.0):
        log.warning("%s: every stamp on %s is zero; using the bag's record time", path, topic)
        frame["t"] = frame["rec"]
    kept, held = drop_held_samples(frame, ["x", "y", "z", "qx", "qy", "qz", "qw"])
    info = {"messages": len(rows), "held": held, "not_finite": int(bad.sum()),
            "stamp_minus_record_s": float(np.median(frame["t"] - frame["rec"]))}
    log.info("%s %s: %d messages, %d held poses dropped (dropouts), stamps %.4f s from the "
             "record time", path, topic, len(rows), held, info["stamp_minus_record_s"])
    yaw = np.unwrap(yaw_from_quaternion(kept["qx"], kept["qy"], kept["qz"], kept["qw"]))
    return _finish(kept["t"].to_numpy(), kept["x"].to_numpy(), kept["y"].to_numpy(), yaw,
                   point_m=point_m, file=path, drive=drive, key="motion.topic"), info


def read_capture(meta: Mapping, *, motion_file: str | Path | None = None,
                 bag: str | Path | None = None, drive: str | None = None) -> pd.DataFrame:
    """The measured motion of a motion-capture drive (``motion.csv`` or ``motion.topic``)."""
    motion = meta.get("motion") or {}
    point_m = motion.get("point_m")
    if motion_file is not None:
        path = Path(motion_file)
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            raise PipelineError("the motion file is not UTF-8 text", drive=drive,
                                file=path) from None
        return parse_motion_csv(text, point_m=point_m, path=path, drive=drive)
    if not motion.get("topic") or bag is None:
        raise PipelineError("no motion source: expected motion.csv or motion.topic with a ROS "
                            "bag", drive=drive, key="motion.topic")
    return read_pose_topic(bag, motion["topic"], point_m=point_m, drive=drive)[0]



def stamp_regularity(stamps_s, seq=None, *, window_s: float = 2.0) -> dict:
    """How regular a pose stream's header stamps are (a diagnostic of the clock, not used by
    the sync).

    A capture system samples at a fixed rate; stamps put on by a bridge when messages arrive
    come in bursts (two messages microseconds apart, then a long wait). Against the message
    sequence (``seq``, or the message index) a robust line gives the rate; its residual is the
    stamps' jitter (MAD), and the residual's lower envelope (2nd percentile per ``window_s``
    window, the least-delayed messages) shows whether the latency wanders.

    Returns
    -------
    dict
        ``messages``, ``rate_hz`` (from the line), ``median_interval_ms``,
        ``burst_fraction`` (intervals below a quarter of the median), ``jitter_mad_ms``,
        ``envelope_wander_ms`` (peak-to-peak of the lower envelope).
    """
    t = np.asarray(stamps_s, dtype=float)
    k = np.arange(t.size, dtype=float) if seq is None else np.asarray(seq, float) - float(seq[0])
    d = np.diff(t)
    a = np.column_stack([np.ones_like(k), k])
    keep = np.ones(t.size, dtype=bool)
    for _ in range(10):     # least squares with the delayed (bursty) outliers clipped
        coef, *_ = np.linalg.lstsq(a[keep], t[keep] - t[0], rcond=None)
        r = t - t[0] - a @ coef
        mad = float(np.median(np.abs(r[keep] - np.median(r[keep]))))
        keep = np.abs(r - np.median(r)) < 5 * 1.4826 * max(mad, 1e-9)
    lows = [np.percentile(r[(t >= e) & (t < e + window_s)], 2)
            for e in np.arange(t[0], t[-1], window_s) if ((t >= e) & (t < e + window_s)).sum() > 20]
    return {"messages": int(t.size), "rate_hz": float(1.0 / coef[1]) if coef[1] > 0 else None,
            "median_interval_ms": float(np.median(d) * 1e3),
            "burst_fraction": float(np.mean(d < 0.25 * np.median(d))),
            "jitter_mad_ms": mad * 1e3,
            "envelope_wander_ms": float(np.ptp(lows) * 1e3) if lows else None}


def pose_topic_stamps(path: str | Path, topic: str) -> tuple[np.ndarray, np.ndarray]:
    """Header stamps (s) and sequence numbers of every message on a pose topic (no decoding
    of the poses beyond the header; ROS 2 headers have no ``seq``: the message index)."""
    from rosbags.highlevel import AnyReader

    from pipeline.leo_msgs import typestore_with_leo_msgs
    from pipeline.wheels import _bag_kind

    path = Path(path)
    stamps, seqs = [], []
    with AnyReader([path], default_typestore=typestore_with_leo_msgs(_bag_kind(path))) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        for conn, _, raw in reader.messages(connections=conns):
            header = reader.deserialize(raw, conn.msgtype).header
            stamps.append(float(header.stamp.sec) + float(header.stamp.nanosec) * 1e-9)
            seqs.append(int(getattr(header, "seq", len(seqs))))
    return np.array(stamps), np.array(seqs)
