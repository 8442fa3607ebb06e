"""Wheel log (CSV or ROS bag) to commanded displacement (commanded.csv).

Two steps, both pure:

1. :func:`read_wheel_log` reads ``wheels.csv`` (docs/formats.md, "A drive") or a ROS bag (ROS 1 ``.bag``,
   ROS 2 bag folder with sqlite3 or mcap storage, bare ``.mcap`` file) into one table of
   cumulative wheel angles on the log clock: ``t_s, FL_rad, FR_rad, RL_rad, RR_rad`` plus, when
   the log has them, ``*_vel_rads``, ``*_torque_Nm``, ``*_cmd_rads``.
2. :func:`commanded_from_angles` turns the angles into wheel displacement ``r_k * (angle - angle
   at start)`` per wheel, their mean ``s_cmd_m`` and its rate ``v_cmd_mps``.

``v_cmd_mps`` is the derivative of ``s_cmd_m`` by a local quadratic least-squares fit in time
(a Savitzky-Golay derivative on the non-uniform time grid): for each sample, a parabola in
``t - t_i`` is fitted to the samples within ``+-window_s/2`` (at least the two neighbours), and
its slope at ``t_i`` is the rate. With three samples this is the exact second-order central
difference of a non-uniform grid; at the ends the fit is one-sided.
"""
from __future__ import annotations

import csv
import io
import logging
import math
import re
import warnings
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from pipeline.cli import run_stage, stage_parser
from pipeline.errors import PipelineError

log = logging.getLogger("slipstudy")

WHEELS = ("FL", "FR", "RL", "RR")
# Optional per-wheel columns kept from the log: suffix -> meaning.
OPTIONAL_SUFFIXES = ("vel_rads", "torque_Nm", "cmd_rads")
# Window of the local quadratic fit giving v_cmd (s). At 20 Hz it spans the two neighbours.
DERIVATIVE_WINDOW_S = 0.1

COMMANDED_COLUMNS = ["t_s", "FL_m", "FR_m", "RL_m", "RR_m", "s_cmd_m", "v_cmd_mps", "vx_cmd_mps",
                     "vy_cmd_mps", "omega_cmd_rads"]


# --------------------------------------------------------------------------------------------
# Encoder ticks


def unwrap_ticks(ticks: Sequence[int] | np.ndarray, counter_bits: int | None) -> np.ndarray:
    """Unwrap a raw encoder counter into a cumulative count.

    Parameters
    ----------
    ticks : sequence of int, shape (n,)
        Raw counter values. With ``counter_bits``, any integer is read modulo
        ``2**counter_bits`` (so signed and unsigned representations both work).
    counter_bits : int or None
        Width of the counter. ``None``: the values are already cumulative.

    Returns
    -------
    ndarray of int64, shape (n,)
        Cumulative counts relative to the first sample (first value 0). Between two samples the
        wheel must turn less than half the counter range (the shortest signed step is taken).
    """
    if counter_bits is None:
        values = [int(v) for v in ticks]
        rel = [v - values[0] for v in values]
        if any(not -(1 << 63) <= v < (1 << 63) for v in rel):
            raise PipelineError("encoder counts differ by more than 2**63 ticks",
                                key="encoder.counter_bits")
        return np.asarray(rel, dtype=np.int64)
    if not 1 <= counter_bits <= 64:
        raise PipelineError(f"counter_bits must be in 1..64, got {counter_bits}",
                            key="encoder.counter_bits")
    modulus = 1 << counter_bits
    half = modulus >> 1
    raw = [int(v) % modulus for v in ticks]
    out = np.zeros(len(raw), dtype=np.int64)
    total = 0
    for i in range(1, len(raw)):
        step = (raw[i] - raw[i - 1]) % modulus
        if step >= half:
            step -= modulus
        total += step
        if not -(1 << 63) <= total < (1 << 63):
            raise PipelineError("the unwrapped encoder count exceeds 2**63 ticks "
                                "(is encoder.counter_bits right?)", key="encoder.counter_bits")
        out[i] = total
    return out


# --------------------------------------------------------------------------------------------
# CSV


def _row_label(index: int) -> str:
    return f"data row {index + 1} (line {index + 2} of the file)"


def _numeric_column(frame: pd.DataFrame, column: str, *, path, drive) -> np.ndarray:
    """A column as float64; names the first row that is empty, not a number or NaN."""
    text = frame[column]
    values = pd.to_numeric(text, errors="coerce").to_numpy(dtype=float)
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        i = int(bad[0])
        raw = text.iloc[i]
        what = "empty" if (raw is None or (isinstance(raw, str) and raw.strip() == "")
                           or (isinstance(raw, float) and math.isnan(raw))) else f"{raw!r}"
        raise PipelineError(f"expected a finite number in {_row_label(i)}, got {what}",
                            drive=drive, file=path, key=column)
    return values


def _integer_column(frame: pd.DataFrame, column: str, *, path, drive) -> list[int]:
    """A ticks column as Python ints (exact beyond 2**53); names the first bad row."""
    out = []
    for i, raw in enumerate(frame[column].tolist()):
        s = "" if raw is None else str(raw).strip()
        try:
            out.append(int(s))
            continue
        except ValueError:
            pass
        try:
            f = float(s)
        except ValueError:
            f = math.nan
        if not math.isfinite(f) or f != int(f):
            raise PipelineError(f"expected an integer encoder count in {_row_label(i)}, "
                                f"got {s!r}" if s else
                                f"expected an integer encoder count in {_row_label(i)}, got empty",
                                drive=drive, file=path, key=column)
        out.append(int(f))
    return out


def _check_time(t_s: np.ndarray, *, path, drive, what: str = "data row") -> None:
    if t_s.size == 0:
        raise PipelineError("the wheel log has no samples", drive=drive, file=path, key="t_s")
    dt = np.diff(t_s)
    bad = np.flatnonzero(~(dt > 0))
    if bad.size:
        i = int(bad[0]) + 1
        where = _row_label(i) if what == "data row" else f"{what} {i + 1}"
        raise PipelineError(
            f"t_s must be strictly increasing; {where} has t_s = {float(t_s[i])!r} after "
            f"{float(t_s[i - 1])!r}", drive=drive, file=path, key="t_s")


# A wheel log is sampled at ~2 Hz .. 10 kHz; a median step above this is a log in another unit.
MAX_SAMPLE_STEP_S = 0.5
_TIME_UNITS = (("milliseconds", 1e3), ("microseconds", 1e6), ("nanoseconds", 1e9))


def _check_time_unit(t_s: np.ndarray, *, path, drive) -> None:
    """Refuse ``t_s`` that is evidently not in seconds (ms / us / ns), naming the factor."""
    if t_s.size < 3:
        return
    step = float(np.median(np.diff(t_s)))
    if step <= MAX_SAMPLE_STEP_S:
        return
    for unit, factor in _TIME_UNITS:
        if step / factor <= MAX_SAMPLE_STEP_S:
            raise PipelineError(
                f"t_s looks like {unit}, not seconds: the median step between samples is {step:g} "
                f"({1.0 / (step / factor):.4g} Hz if {unit}, {1.0 / step:.3g} Hz if seconds); "
                f"divide the column by {factor:g} (t_s is in seconds)", drive=drive, file=path,
                key="t_s")
    raise PipelineError(f"the median step between samples is {step:g} s; a wheel log needs at least "
                        f"{1 / MAX_SAMPLE_STEP_S:g} samples per second (is t_s in seconds?)",
                        drive=drive, file=path, key="t_s")


def _separator_problem(text: str) -> str | None:
    """What is wrong with a header that is not comma-separated (``;`` or tab, decimal commas)."""
    lines = text.lstrip("\ufeff").splitlines()
    header = lines[0] if lines else ""
    for sep, name in ((";", "semicolons"), ("\t", "tabs")):
        if sep in header and "," not in header:
            sample = text.splitlines()[1] if len(text.splitlines()) > 1 else ""
            commas = "," in sample
            return (f"the columns are separated by {name} ({header[:60]!r})"
                    + (" and the numbers use decimal commas" if commas else "")
                    + "; wheels.csv must be comma-separated with a decimal point: export it again "
                    "with ',' as the field separator and '.' as the decimal mark (a spreadsheet's "
                    "'CSV, comma' with an English number format)")
    return None


def parse_wheel_csv(text: str, meta: Mapping | None = None, *, path: str | Path = "wheels.csv",
                    drive: str | None = None) -> pd.DataFrame:
    """Parse the text of a ``wheels.csv`` (docs/formats.md, "A drive").

    Parameters
    ----------
    text : str
        The file's content: comma-separated, one header row.
    meta : mapping, optional
        The drive's metadata; ``encoder.ticks_per_rev`` / ``encoder.counter_bits`` are used for
        ``*_ticks`` columns.
    path, drive : for error messages.

    Returns
    -------
    DataFrame
        ``t_s, FL_rad, FR_rad, RL_rad, RR_rad`` and the optional groups present
        (``*_vel_rads``, ``*_torque_Nm``, ``*_cmd_rads``), float64, one row per sample.

    Raises
    ------
    PipelineError
        Empty file, missing column, non-numeric or NaN value (column and row named), ``t_s``
        not strictly increasing (row named), ticks without ``encoder.ticks_per_rev``.
    """
    meta = meta or {}
    if not text.strip():
        raise PipelineError("the wheel log is empty (expected a header row t_s, FL_rad, ... "
                            "and one row per sample)", drive=drive, file=path)
    separator = _separator_problem(text)
    if separator:
        raise PipelineError(separator, drive=drive, file=path)
    try:
        with warnings.catch_warnings():
            # A row longer than the header would silently lose values: refuse it instead.
            warnings.simplefilter("error", pd.errors.ParserWarning)
            frame = pd.read_csv(io.StringIO(text), dtype=str, keep_default_na=False,
                                skipinitialspace=True, index_col=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, pd.errors.ParserWarning,
            ValueError, csv.Error) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        hint = ("; rows with more fields than the header: decimal commas? (numbers must use '.' "
                "as the decimal mark)" if re.search(r"\d,\d+,\d", text) else "")
        raise PipelineError(f"not a readable comma-separated table: {first}{hint}",
                            drive=drive, file=path) from None
    frame.columns = [str(c).strip() for c in frame.columns]
    dup = sorted({c for c in frame.columns if list(frame.columns).count(c) > 1})
    if dup:
        raise PipelineError("duplicate column in the header", drive=drive, file=path, key=dup[0])
    columns = set(frame.columns)
    if "t_s" not in columns:
        raise PipelineError(f"missing column (expected t_s, then FL_rad ... or FL_ticks ...; "
                            f"found {', '.join(frame.columns) or 'none'})",
                            drive=drive, file=path, key="t_s")
    if len(frame) == 0:
        raise PipelineError("the wheel log has a header but no samples", drive=drive, file=path,
                            key="t_s")
    t_s = _numeric_column(frame, "t_s", path=path, drive=drive)
    _check_time(t_s, path=path, drive=drive)
    _check_time_unit(t_s, path=path, drive=drive)
    out = {"t_s": t_s}
    encoder = meta.get("encoder") or {}
    for wheel in WHEELS:
        rad, ticks = f"{wheel}_rad", f"{wheel}_ticks"
        if rad in columns:
            out[rad] = _numeric_column(frame, rad, path=path, drive=drive)
        elif ticks in columns:
            tpr = encoder.get("ticks_per_rev")
            if tpr is None:
                raise PipelineError(f"column {ticks} holds raw encoder counts, which need "
                                    f"encoder.ticks_per_rev in drive.yaml",
                                    drive=drive, file=path, key=ticks)
            counts = unwrap_ticks(_integer_column(frame, ticks, path=path, drive=drive),
                                  encoder.get("counter_bits"))
            out[rad] = counts.astype(float) * (2.0 * math.pi / float(tpr))
        else:
            raise PipelineError(f"missing column: expected {rad} (rad) or {ticks} (encoder "
                                f"counts); found {', '.join(frame.columns)}",
                                drive=drive, file=path, key=rad)
    for suffix in OPTIONAL_SUFFIXES:
        names = [f"{w}_{suffix}" for w in WHEELS]
        present = [n for n in names if n in columns]
        if present and len(present) < 4:
            missing = [n for n in names if n not in columns]
            raise PipelineError(f"optional columns *_{suffix} must be given for all four wheels; "
                                f"missing {', '.join(missing)}",
                                drive=drive, file=path, key=missing[0])
        for name in present:
            out[name] = _numeric_column(frame, name, path=path, drive=drive)
    return pd.DataFrame(out)


# --------------------------------------------------------------------------------------------
# ROS bags

_JOINT_PATTERNS = {
    "FL": re.compile(r"(?:^|[^a-z])(fl|front_left|left_front)(?:[^a-z]|$)"),
    "FR": re.compile(r"(?:^|[^a-z])(fr|front_right|right_front)(?:[^a-z]|$)"),
    "RL": re.compile(r"(?:^|[^a-z])(rl|rear_left|left_rear|back_left|bl)(?:[^a-z]|$)"),
    "RR": re.compile(r"(?:^|[^a-z])(rr|rear_right|right_rear|back_right|br)(?:[^a-z]|$)"),
}


def joint_wheel(name: str) -> str | None:
    """The wheel (FL/FR/RL/RR) a joint name such as ``wheel_FL_joint`` refers to, or None."""
    low = name.lower()
    found = [w for w, pat in _JOINT_PATTERNS.items() if pat.search(low)]
    return found[0] if len(found) == 1 else None


def _stamp_s(stamp) -> float:
    return float(stamp.sec) + float(stamp.nanosec) * 1e-9


def _bag_kind(path: Path) -> int:
    if path.is_dir() or path.suffix == ".mcap" or path.suffix == ".db3":
        return 2
    if path.suffix == ".bag":
        return 1
    raise PipelineError("not a ROS bag (expected wheels.bag, wheels.mcap or a ROS 2 bag folder)",
                        file=path)


def joint_indices(names: Sequence[str], joints: Mapping[str, str] | None) -> dict[str, int]:
    """Index of each wheel's joint in a JointState ``name`` list.

    Parameters
    ----------
    names : sequence of str
        The message's joint names.
    joints : mapping wheel -> joint name, optional
        ``drive.yaml`` ``wheels.joints`` (``{FL: front_left, ...}``): exact names. Without it,
        the names are recognised by pattern (``wheel_FL_joint``, ``front_left_wheel``, ...).

    Returns
    -------
    dict
        ``wheel -> index`` for the wheels found (a wheel missing from the message is absent).
    """
    if joints:
        where = {name: j for j, name in enumerate(names)}
        return {w: where[joints[w]] for w in WHEELS if joints.get(w) in where}
    idx = {}
    for j, name in enumerate(names):
        wheel = joint_wheel(name)
        if wheel is not None:
            idx[wheel] = j
    return idx


def read_wheel_bag(path: str | Path, *, drive: str | None = None,
                   wheels: Mapping | None = None,
                   encoder: Mapping | None = None) -> pd.DataFrame:
    """Read the wheel states from a ROS bag.

    Reads ``leo_msgs/msg/WheelStates`` (preferably on ``/firmware/wheel_states``; arrays in the
    firmware's order FL, RL, FR, RR) or, for older firmware, ``sensor_msgs/msg/JointState``
    (preferably on ``/joint_states``; joints mapped to wheels by name). ``t_s`` is the
    message's own stamp (``stamp`` / ``header.stamp``); if every stamp is zero (never set) the
    bag's receive time is used instead, with a warning.

    Parameters
    ----------
    path : str or Path
        The bag.
    drive : str, optional
        Drive id for error messages.
    wheels : mapping, optional
        ``drive.yaml`` ``wheels:``: ``topic`` (read that topic, whatever its type among the
        two), ``joints`` (``{FL: <joint name>, FR: ..., RL: ..., RR: ...}``, exact JointState
        names) and ``position`` (``rad``, the default, or ``ticks``: cumulative encoder counts,
        converted with ``encoder.ticks_per_rev`` and unwrapped at ``encoder.counter_bits``).
        With ``position: ticks`` the messages' ``velocity`` and ``effort`` are not read (a
        publisher that puts counts into ``position`` does not keep the message's units).
    encoder : mapping, optional
        ``drive.yaml`` ``encoder:``; needed for ``position: ticks``.

    Returns
    -------
    DataFrame
        As :func:`parse_wheel_csv`: ``t_s, FL_rad, FR_rad, RL_rad, RR_rad`` and, when the
        messages carry them, ``*_vel_rads`` and ``*_torque_Nm`` (WheelStates ``torque``,
        JointState ``effort``).
    """
    from rosbags.highlevel import AnyReader

    from pipeline.leo_msgs import (JOINT_STATES_TOPIC, WHEEL_STATES_ORDER, WHEEL_STATES_TOPIC,
                                   WHEEL_STATES_TYPE, typestore_with_leo_msgs)

    path = Path(path)
    wheels = dict(wheels or {})
    encoder = dict(encoder or {})
    joints = wheels.get("joints")
    in_ticks = wheels.get("position", "rad") == "ticks"
    if in_ticks and encoder.get("ticks_per_rev") is None:
        raise PipelineError("wheels.position: ticks needs encoder.ticks_per_rev in drive.yaml",
                            drive=drive, file=path, key="encoder.ticks_per_rev")
    version = _bag_kind(path)
    store = typestore_with_leo_msgs(version)
    joint_type = "sensor_msgs/msg/JointState"
    try:
        reader = AnyReader([path], default_typestore=store)
        reader.open()
    except Exception as exc:  # rosbags raises several types for unreadable bags
        raise PipelineError(f"cannot open the ROS bag: {exc}", drive=drive, file=path) from None
    try:
        conns = reader.connections

        def pick(msgtype, topic):
            of_type = [c for c in conns if c.msgtype == msgtype]
            on_topic = [c for c in of_type if c.topic == topic]
            return on_topic or of_type

        wanted = wheels.get("topic")
        if wanted:
            chosen = [c for c in conns if c.topic == wanted
                      and c.msgtype in (WHEEL_STATES_TYPE, joint_type)]
            if not chosen:
                found = ", ".join(sorted({f"{c.topic} ({c.msgtype})" for c in conns})) or "none"
                raise PipelineError(
                    f"no {WHEEL_STATES_TYPE} or {joint_type} messages on topic {wanted} "
                    f"(drive.yaml wheels.topic); topics found: {found}",
                    drive=drive, file=path, key="wheels.topic")
            kind = "wheel_states" if chosen[0].msgtype == WHEEL_STATES_TYPE else "joint_states"
        else:
            chosen = pick(WHEEL_STATES_TYPE, WHEEL_STATES_TOPIC)
            kind = "wheel_states"
            if not chosen:
                chosen = pick(joint_type, JOINT_STATES_TOPIC)
                kind = "joint_states"
        if not chosen:
            found = ", ".join(sorted({f"{c.topic} ({c.msgtype})" for c in conns})) or "none"
            raise PipelineError(
                f"no wheel states in the bag: expected {WHEEL_STATES_TYPE} on "
                f"{WHEEL_STATES_TOPIC} or {joint_type} on {JOINT_STATES_TOPIC}; topics found: "
                f"{found}", drive=drive, file=path, key=WHEEL_STATES_TOPIC)
        topic = chosen[0].topic
        chosen = [c for c in chosen if c.topic == topic]
        known = reader.typestore.fielddefs

        def deserialize(raw, msgtype):
            if msgtype in known:
                return reader.deserialize(raw, msgtype)
            if version == 2:
                return store.deserialize_cdr(raw, msgtype)
            return store.deserialize_ros1(raw, msgtype)

        rows_t, rows_recv, pos, vel, trq = [], [], [], [], []
        for index, (conn, timestamp, raw) in enumerate(reader.messages(connections=chosen)):
            try:
                msg = deserialize(raw, conn.msgtype)
            except Exception as exc:
                raise PipelineError(f"message {index + 1} on {topic} cannot be decoded: {exc}",
                                    drive=drive, file=path, key=topic) from None
            rows_recv.append(timestamp * 1e-9)
            if kind == "wheel_states":
                rows_t.append(_stamp_s(msg.stamp))
                order = {w: WHEEL_STATES_ORDER.index(w) for w in WHEELS}
                p, v, q = (np.asarray(a, dtype=np.float32)
                           for a in (msg.position, msg.velocity, msg.torque))
                pos.append([float(p[order[w]]) for w in WHEELS])
                vel.append([float(v[order[w]]) for w in WHEELS] if len(v) == 4 else None)
                trq.append([float(q[order[w]]) for w in WHEELS] if len(q) == 4 else None)
            else:
                rows_t.append(_stamp_s(msg.header.stamp))
                idx = joint_indices(list(msg.name), joints)
                missing = [w for w in WHEELS if w not in idx]
                if missing:
                    expected = (", ".join(f"{w}: {joints[w]}" for w in missing) + " (drive.yaml "
                                "wheels.joints)" if joints else "names like wheel_FL_joint, or "
                                "set wheels.joints in drive.yaml")
                    raise PipelineError(
                        f"message {index + 1} on {topic} has no joint for wheel(s) "
                        f"{', '.join(missing)} (joint names: {', '.join(msg.name) or 'none'}; "
                        f"expected {expected})",
                        drive=drive, file=path, key="wheels.joints" if joints else topic)
                p = np.asarray(msg.position, dtype=float)
                n = len(msg.name)
                if len(p) != n:
                    raise PipelineError(
                        f"message {index + 1} on {topic} has {len(p)} positions for {n} joints",
                        drive=drive, file=path, key=topic)
                pos.append([float(p[idx[w]]) for w in WHEELS])
                if in_ticks:
                    vel.append(None)
                    trq.append(None)
                    continue
                v = np.asarray(msg.velocity, dtype=float)
                e = np.asarray(msg.effort, dtype=float)
                vel.append([float(v[idx[w]]) for w in WHEELS] if len(v) == n else None)
                trq.append([float(e[idx[w]]) for w in WHEELS] if len(e) == n else None)
    finally:
        reader.close()
    if not rows_t:
        raise PipelineError(f"the bag has no messages on {topic}", drive=drive, file=path,
                            key=topic)
    t_s = np.asarray(rows_t, dtype=float)
    if np.all(t_s == 0.0):
        log.warning("%s: every message stamp on %s is zero; using the bag's receive time",
                    path, topic)
        t_s = np.asarray(rows_recv, dtype=float)
    _check_time(t_s, path=path, drive=drive, what=f"message on {topic} number")
    out = {"t_s": t_s}
    pos = np.asarray(pos, dtype=float)
    if in_ticks:
        if not np.all(pos == np.round(pos)):
            i, k = np.argwhere(pos != np.round(pos))[0]
            raise PipelineError(f"message {i + 1} on {topic}: position {pos[i, k]!r} of wheel "
                                f"{WHEELS[k]} is not an integer encoder count (wheels.position: "
                                f"ticks; use position: rad for angles)",
                                drive=drive, file=path, key="wheels.position")
        scale = 2.0 * math.pi / float(encoder["ticks_per_rev"])
        for k in range(4):
            counts = unwrap_ticks([int(c) for c in pos[:, k]], encoder.get("counter_bits"))
            pos[:, k] = counts.astype(float) * scale
    for k, w in enumerate(WHEELS):
        out[f"{w}_rad"] = pos[:, k]
    for name, rows in (("vel_rads", vel), ("torque_Nm", trq)):
        if all(r is not None for r in rows):
            arr = np.asarray(rows, dtype=float)
            for k, w in enumerate(WHEELS):
                out[f"{w}_{name}"] = arr[:, k]
    frame = pd.DataFrame(out)
    value_cols = [c for c in frame.columns if c != "t_s"]
    bad = ~np.isfinite(frame[value_cols].to_numpy())
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise PipelineError(f"NaN or infinite value in message {i + 1} on {topic}",
                            drive=drive, file=path, key=value_cols[j])
    return frame


# --------------------------------------------------------------------------------------------
# Public entry points


def read_wheel_log(path: str | Path, meta: Mapping | None = None, *,
                   drive: str | None = None) -> pd.DataFrame:
    """Read a drive's wheel log, CSV or ROS bag, into cumulative wheel angles.

    Parameters
    ----------
    path : str or Path
        ``wheels.csv``, ``wheels.bag`` (ROS 1), ``wheels.mcap`` or a ROS 2 bag folder.
    meta : mapping, optional
        The drive's metadata (``encoder:`` for ``*_ticks`` columns).
    drive : str, optional
        Drive id for error messages.

    Returns
    -------
    DataFrame
        ``t_s`` (s, log clock, strictly increasing), ``FL_rad, FR_rad, RL_rad, RR_rad`` (rad,
        cumulative, forward positive) and the optional ``*_vel_rads``, ``*_torque_Nm``,
        ``*_cmd_rads`` present in the log; shape (n_samples, 5 + 4 * n_optional_groups).
    """
    path = Path(path)
    if not path.exists():
        raise PipelineError("the wheel log does not exist", drive=drive, file=path)
    meta = meta or {}
    if path.is_dir() or path.suffix in (".bag", ".mcap", ".db3"):
        return read_wheel_bag(path, drive=drive, wheels=meta.get("wheels"),
                              encoder=meta.get("encoder"))
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise PipelineError("the wheel log is not UTF-8 text (expected a comma-separated table)",
                            drive=drive, file=path) from None
    return parse_wheel_csv(text, meta, path=path, drive=drive)


def rate_of(t_s: np.ndarray, y: np.ndarray, *, window_s: float = DERIVATIVE_WINDOW_S) -> np.ndarray:
    """Time derivative on a non-uniform grid by a local quadratic least-squares fit.

    Parameters
    ----------
    t_s : ndarray, shape (n,)
        Strictly increasing times (s).
    y : ndarray, shape (n,)
        Values at those times.
    window_s : float
        Width of the fitting window centred on each sample; the two neighbours are always
        included (so with three samples it is the second-order non-uniform central difference).

    Returns
    -------
    ndarray, shape (n,)
        dy/dt at each sample (units of y per second). Zero for a single sample; the secant
        slope for two.
    """
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(y, dtype=float)
    n = t.size
    if n < 2:
        return np.zeros(n)
    if n == 2:
        slope = (y[1] - y[0]) / (t[1] - t[0])
        return np.array([slope, slope])
    lo, hi = _window_bounds(t, window_s)
    return _local_quadratic_slopes(t, y, lo, hi, window_s / 2.0)


def _window_bounds(t: np.ndarray, window_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Sample ranges ``t[lo[i]:hi[i]]`` of :func:`rate_of`'s fitting windows (n >= 3 samples):
    the samples within ``window_s / 2`` of ``t[i]``, always both neighbours, at least three."""
    n = t.size
    half = window_s / 2.0
    lo = np.searchsorted(t, t - half, side="left")
    hi = np.searchsorted(t, t + half, side="right")
    idx = np.arange(n)
    lo = np.minimum(lo, np.maximum(idx - 1, 0))
    hi = np.maximum(hi, np.minimum(idx + 2, n))
    # At the ends, keep at least three samples for the one-sided parabola.
    hi = np.where(hi - lo < 3, np.minimum(lo + 3, n), hi)
    lo = np.where(hi - lo < 3, np.maximum(hi - 3, 0), lo)
    return lo, hi


# Prefix sums restart every this many half-windows (a local origin at the block's middle keeps the
# moments' binomial expansion to differences of numbers at most (BLOCK/2)^4 = 4096 times the result).
BLOCK_HALF_WINDOWS = 16


def _local_quadratic_slopes(t: np.ndarray, y: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                            half: float) -> np.ndarray:
    """Slope at ``t[i]`` of the least-squares parabola through samples ``lo[i]:hi[i]``, for all i.

    Linear in the number of samples: the normal equations of every window come from prefix sums
    of powers of time (moments about each sample by the binomial expansion), not one least-squares
    solve per sample. The prefix sums restart every ``BLOCK_HALF_WINDOWS`` half-windows of time with
    a local origin and time in half-windows, so that the moments stay differences of numbers of
    similar size wherever the log is in time.
    """
    n = t.size
    h = half if half > 0 else float(np.median(np.diff(t)))
    block = np.floor((t - t[0]) / (BLOCK_HALF_WINDOWS * h)).astype(np.int64)
    starts = np.flatnonzero(np.r_[True, block[1:] != block[:-1]])
    ends = np.r_[starts[1:], n]
    out = np.empty(n)
    # Windows far from the window's nominal width (a neighbour pulled in across a gap, or a burst of
    # samples much closer together than the window) would make the normal equations lose digits,
    # and a far sample in the prefix sums would spoil its neighbours' windows too: those few are
    # solved one by one (below), as are the windows of three samples.
    extent = t[hi - 1] - t[lo]
    odd = (hi - lo > 3) & ((extent < h / 8) | (extent > 2 * h * (1 + 1e-9)))
    fast = (hi - lo > 3) & ~odd
    for a, b in zip(starts, ends):
        keep = np.flatnonzero(fast[a:b]) + a
        if keep.size == 0:
            continue
        s0, s1 = int(lo[keep].min()), int(hi[keep].max())
        c, yc = 0.5 * (t[keep[0]] + t[keep[-1]]), y[keep[0]]
        u = (t[s0:s1] - c) / h
        v = y[s0:s1] - yc
        powers = np.empty((8, u.size + 1))
        powers[:, 0] = 0.0
        u2 = u * u
        for k, col in enumerate((np.ones_like(u), u, u2, u2 * u, u2 * u2, v, v * u, v * u2)):
            powers[k, 1:] = col
        np.cumsum(powers, axis=1, out=powers)
        i0, i1 = lo[keep] - s0, hi[keep] - s0
        S0, S1, S2, S3, S4, Y0, Y1, Y2 = powers[:, i1] - powers[:, i0]  # window sums of u^k, v u^k
        ui = (t[keep] - c) / h
        vi = y[keep] - yc
        # moments about each sample: M_k = sum (u - ui)^k, R_k = sum (v - vi) (u - ui)^k
        M0 = S0
        M1 = S1 - ui * S0
        M2 = S2 - 2 * ui * S1 + ui ** 2 * S0
        M3 = S3 - 3 * ui * S2 + 3 * ui ** 2 * S1 - ui ** 3 * S0
        M4 = S4 - 4 * ui * S3 + 6 * ui ** 2 * S2 - 4 * ui ** 3 * S1 + ui ** 4 * S0
        R0 = Y0 - vi * M0
        R1 = Y1 - ui * Y0 - vi * M1
        R2 = Y2 - 2 * ui * Y1 + ui ** 2 * Y0 - vi * M2
        # the linear coefficient of [[M0 M1 M2] [M1 M2 M3] [M2 M3 M4]] x = [R0 R1 R2] (Cramer)
        det = M0 * (M2 * M4 - M3 * M3) - M1 * (M1 * M4 - M3 * M2) + M2 * (M1 * M3 - M2 * M2)
        det1 = M0 * (R1 * M4 - M3 * R2) - R0 * (M1 * M4 - M3 * M2) + M2 * (M1 * R2 - R1 * M2)
        out[keep] = det1 / det / h
    for i in np.flatnonzero(odd):
        tau, yy = t[lo[i]:hi[i]] - t[i], y[lo[i]:hi[i]] - y[i]
        out[i] = np.linalg.lstsq(np.vander(tau, 3, increasing=True), yy, rcond=None)[0][1]
    # Windows of exactly three samples (the ends, sparse logs) are the interpolating parabola: its
    # slope straight from the Lagrange form, which stays exact where the normal equations lose
    # digits (two samples close together, the third far away).
    three = np.flatnonzero(hi - lo == 3)
    if three.size:
        x = t[lo[three, None] + np.arange(3)] - t[three, None]
        f = y[lo[three, None] + np.arange(3)] - y[three, None]
        x0, x1, x2 = x.T
        f0, f1, f2 = f.T
        out[three] = (f0 * (-x1 - x2) / ((x0 - x1) * (x0 - x2))
                      + f1 * (-x0 - x2) / ((x1 - x0) * (x1 - x2))
                      + f2 * (-x0 - x1) / ((x2 - x0) * (x2 - x1)))
    return out


def commanded_from_angles(log_df: pd.DataFrame, wheel_radius_m: float | Mapping[str, float], *,
                          window_s: float = DERIVATIVE_WINDOW_S, kinematics: str = "skid_steer",
                          lever_m: float | None = None) -> pd.DataFrame:
    """Wheel angles to commanded displacement and speed (commanded.csv).

    Parameters
    ----------
    log_df : DataFrame
        From :func:`read_wheel_log`: ``t_s, FL_rad, FR_rad, RL_rad, RR_rad`` (+ optional).
    wheel_radius_m : float or mapping wheel -> float
        Wheel radius r_k (m), one for all wheels or one per wheel.
    window_s : float
        Window of the local quadratic fit for ``v_cmd_mps`` (see :func:`rate_of`).
    kinematics : ``skid_steer`` (default) or ``mecanum``
        How the wheels move the body (:mod:`pipeline.kinematics`).
    lever_m : float, optional
        ``L`` of :mod:`pipeline.kinematics` (mecanum ``l + w``, skid-steer ``track / 2``);
        without it ``omega_cmd_rads`` is NaN.

    Returns
    -------
    DataFrame
        ``t_s, FL_m, FR_m, RL_m, RR_m, s_cmd_m, v_cmd_mps, vx_cmd_mps, vy_cmd_mps,
        omega_cmd_rads`` (docs/formats.md, "Results" and "Motion capture, JointState logs, mecanum robots"): per-wheel displacement ``r_k * (angle - angle
        at the first sample)`` (m); the commanded body velocity in the body frame; for
        skid-steer ``s_cmd_m`` is the wheels' mean displacement and ``v_cmd_mps`` its rate, for
        mecanum ``v_cmd_mps = |(vx, vy)|`` (the commanded speed over the ground, whatever the
        direction) and ``s_cmd_m`` its integral (the commanded path length); followed by the
        optional ``*_vel_rads``, ``*_torque_Nm``, ``*_cmd_rads`` columns of the log, unchanged,
        and, when ``*_vel_rads`` is present, ``v_wheels_mps`` (mean of ``r_k * *_vel_rads``,
        the controller's own speed).
    """
    from pipeline.kinematics import body_from_wheels

    radius = ({w: float(wheel_radius_m[w]) for w in WHEELS} if isinstance(wheel_radius_m, Mapping)
              else {w: float(wheel_radius_m) for w in WHEELS})
    t = log_df["t_s"].to_numpy(dtype=float)
    out = {"t_s": t}
    for w in WHEELS:
        angle = log_df[f"{w}_rad"].to_numpy(dtype=float)
        out[f"{w}_m"] = radius[w] * (angle - angle[0]) if angle.size else angle
    bx, by, byaw = body_from_wheels(out["FL_m"], out["FR_m"], out["RL_m"], out["RR_m"],
                                    kinematics=kinematics, lever_m=lever_m or 1.0)
    vx = rate_of(t, bx, window_s=window_s)
    vy = rate_of(t, by, window_s=window_s) if kinematics == "mecanum" else np.zeros_like(vx)
    omega = rate_of(t, byaw, window_s=window_s) if lever_m else np.full(vx.shape, np.nan)
    if kinematics == "mecanum":
        v_cmd = np.hypot(vx, vy)
        s_cmd = np.concatenate([[0.0], np.cumsum(0.5 * (v_cmd[1:] + v_cmd[:-1]) * np.diff(t))])
    else:
        s_cmd = (out["FL_m"] + out["FR_m"] + out["RL_m"] + out["RR_m"]) / 4.0
        v_cmd = rate_of(t, s_cmd, window_s=window_s)
    out["s_cmd_m"] = s_cmd
    out["v_cmd_mps"] = v_cmd
    out["vx_cmd_mps"], out["vy_cmd_mps"], out["omega_cmd_rads"] = vx, vy, omega
    frame = pd.DataFrame(out)
    extra = [c for c in log_df.columns if c not in frame.columns and not c.endswith("_rad")]
    for c in extra:
        frame[c] = log_df[c].to_numpy()
    if all(f"{w}_vel_rads" in log_df.columns for w in WHEELS):
        frame["v_wheels_mps"] = sum(radius[w] * log_df[f"{w}_vel_rads"].to_numpy(dtype=float)
                                    for w in WHEELS) / 4.0
    return frame


def main(argv: Sequence[str] | None = None) -> None:
    from pipeline.config import read_yaml
    from pipeline.io import write_csv

    parser = stage_parser(__doc__)
    parser.add_argument("--meta", required=True)
    parser.add_argument("--wheel-log", required=True)
    parser.add_argument("--out-commanded", required=True)
    args = parser.parse_args(argv)
    meta = read_yaml(Path(args.meta)) or {}
    robot = args.params.get("robot") or {}
    if "wheel_radius_m" not in robot:
        raise PipelineError("no robot wheel radius in the stage parameters",
                            drive=args.drive, key="robots.<robot>.wheel_radius_m")
    from pipeline.kinematics import kinematics_of, yaw_lever_m

    log_df = read_wheel_log(args.wheel_log, meta, drive=args.drive)
    lever = yaw_lever_m(robot) if "track_m" in robot else None
    commanded = commanded_from_angles(log_df, robot["wheel_radius_m"],
                                      kinematics=kinematics_of(robot), lever_m=lever)
    log.info("%s: %d samples over %.3f s, s_cmd(end) = %.4f m", args.drive, len(commanded),
             commanded["t_s"].iloc[-1] - commanded["t_s"].iloc[0], commanded["s_cmd_m"].iloc[-1])
    write_csv(args.out_commanded, commanded, float_format=None)  # shortest exact repr


if __name__ == "__main__":
    run_stage(main, stage="wheels")
