"""Generated docs blocks on real data (not in the repository), registered in
:data:`pipeline.docs.REAL_GENERATORS`: ``real_drives`` from the results of a run on the polimi_omni
bags, ``real_footage`` from ``footage.json`` (:mod:`pipeline.real_footage`), both in the folder given
to ``pipeline.docs --real-results-dir``; each is left as committed where that folder lacks its input.
Kept apart from :mod:`pipeline.docs`, which holds the example study's blocks."""
from __future__ import annotations

import json

#: the tracking settings named for a clip tracked with the defaults
_NAMED_DEFAULTS = ("lk_model", "centre", "subpixel")


def _settings_text(settings: dict) -> str:
    """The settings a clip was tracked with: those beyond the defaults, or the main defaults."""
    from pipeline.tracking import TrackingParams

    if settings:
        return "tracked with " + ", ".join(f"`{k}: {v}`" for k, v in settings.items()) + " (the rest the defaults)"
    default = TrackingParams()
    return ("tracked with the defaults of `pipeline.tracking.TrackingParams` ("
            + ", ".join(f"`{k}: {getattr(default, k)}`" for k in _NAMED_DEFAULTS) + ")")


def real_footage(src) -> str | None:
    """README.md, docs/tracking.md: the tracker on Tracker's BallToss project against its hand marks
    and on the pendulum film (lost frames, swing periods), with the settings of each; None (the
    block left as committed) without ``footage.json`` in ``src.results_dir``.

    ``src``: a :class:`pipeline.docs.Sources`.
    """
    from pipeline.docs import _num
    from pipeline.real_footage import FOOTAGE_JSON

    path = src.results_dir / FOOTAGE_JSON
    if not path.is_file():
        return None
    figures = json.loads(path.read_text(encoding="utf-8"))
    lines = []
    b = figures.get("balltoss")
    if b:
        first, last = b["scored_frames"]
        step = b.get("mark_step_median_px")
        moving = "" if step is None else f", moving {step:.0f} px per frame (median between its marks)"
        lines.append(f"- `{b['file']}` (Tracker's example project, a ball marked by hand{moving}), "
                     f"{_settings_text(b['settings'])} "
                     f"from Tracker's own mark at frame {b['click_frame']} (radius {b['click_radius_px']:g} px): "
                     f"{_num(b['rmse_px'], 2, 'px')} RMS from Tracker's hand marks on frames {first}–{last} "
                     f"(max {_num(b['max_error_px'], 2, 'px')}, {b['n_frames']} marks; frame {b['click_frame']}, "
                     "the click itself, is not scored).")
    p = figures.get("pendulum")
    if p:
        frame, u, v, r = p["marker"]
        lines.append(f"- `{p['file']}` ({p['n_frames']} frames at {p['fps']:.1f} fps, a globe-printed ball of "
                     f"radius {r:g} px at ({u:g}, {v:g}) px in frame {frame:g}, read off that frame), "
                     f"{_settings_text(p['settings'])}: {p['n_lost']} of {p['n_frames']} frames lost; "
                     f"{p['n_periods']} swing periods (between upward crossings of the median horizontal "
                     f"position) of {p['period_mean_s']:.3f} s with {1000 * p['period_std_s']:.1f} ms "
                     f"standard deviation (range {1000 * p['period_range_s']:.1f} ms).")
    if not lines:
        return None
    return ("Measured by `tests/test_track_real.py` (`pipeline/real_footage.py`, on `../shared/real`; "
            "the test fails when this block differs and skips where the footage is absent):\n\n"
            + "\n".join(lines) + "\n")


def _pct_from(value, nominal) -> str:
    """``value`` off ``nominal``, signed %, one decimal."""
    from pipeline.docs import _num

    if value is None or not nominal:
        return "—"
    return _num(100.0 * (value / nominal - 1.0), 1, "%", signed=True)


def _pose_stamps(src, drive: str) -> dict | None:
    """Header-stamp regularity of a real drive's pose and wheel topics (from its bag)."""
    from pipeline.motion.capture import pose_topic_stamps, stamp_regularity
    from pipeline.yaml_safe import read_yaml_file

    folder = src.raw_dir / drive
    bag = folder / "wheels.bag"
    meta_path = folder / "drive.yaml"
    if not bag.exists() or not meta_path.is_file():
        return None
    meta = read_yaml_file(meta_path) or {}
    out = {}
    for name, topic in (("pose", (meta.get("motion") or {}).get("topic")),
                        ("wheels", (meta.get("wheels") or {}).get("topic"))):
        if topic:
            out[name] = stamp_regularity(*pose_topic_stamps(bag, topic))
    return out


def real_drives(src) -> str | None:
    """README: the real motion-capture drives (polimi_omni bags): clocks, calibration, slip,
    odometry calibrated on the other bag, and the header stamps' regularity; None (the block left
    as committed) when no drive in the results has a ``kinematic.json``.

    ``src``: a :class:`pipeline.docs.Sources`.
    """
    from pipeline.docs import _num, _table
    drives = sorted(p.parent.name for p in src.results_dir.glob("*/kinematic.json"))
    if not drives:
        return None
    out, rows = [], []
    for d in drives:
        sync = src.json(d, "sync.json") or {}
        cands = ", ".join(f"{c['method']} {_num(1e3 * c['offset_s'], 1, signed=True)} ± "
                          f"{_num(1e3 * c['uncertainty_s'], 1, 'ms')}"
                          for c in sync.get("candidates") or [])
        spread = sync.get("onset_window_spread_s")
        rows.append([d, f"{_num(1e3 * sync['offset_s'], 1, signed=True)} ± {_num(1e3 * sync['uncertainty_s'], 1, 'ms')}",
                     str(sync.get("method")), cands, _num(None if spread is None else 1e3 * spread, 1, "ms")])
    out.append(_table(["drive", "pose − wheel clock offset", "method", "candidates (offset ± uncertainty)",
                       "start of motion's `onset_window_spread_s`"], rows))
    rows, nominal = [], set()
    for d in drives:
        k, slip = src.json(d, "kinematic.json") or {}, src.json(d, "slip.json") or {}
        if k.get("nominal_radius_m") is not None:
            nominal.add(k["nominal_radius_m"])
        ph = slip.get("phases") or {}
        slips = " / ".join(_num((ph.get(n) or {}).get("mean_slip_ratio"), 3, signed=True)
                           for n in ("accelerate", "cruise", "brake"))
        lever = ("not identified (no turn)" if k.get("effective_lever_m") is None else
                 f"{_num(k['effective_lever_m'], 4)} ± {_num(k['effective_lever_m_stderr'], 4, 'm')} "
                 f"({_pct_from(k['effective_lever_m'], k.get('nominal_lever_m'))}; yaw factor "
                 f"{_num(k.get('yaw_ratio'), 3)} ± {_num(k.get('yaw_ratio_stderr'), 3)})")
        rows.append([d, f"{_num(k.get('effective_radius_m'), 4)} ± "
                        f"{_num(k.get('effective_radius_m_stderr'), 4, 'm')} "
                        f"({_pct_from(k.get('effective_radius_m'), k.get('nominal_radius_m'))})", lever, slips])
    radius = ("effective radius (nominal " + ", ".join(f"{r:g}" for r in sorted(nominal)) + " m)"
              if nominal else "effective radius")
    out.append(_table(["drive", radius, "effective l + w",
                       "slip per phase (mean slip ratio: accelerate / cruise / brake)"], rows))
    rows = []
    for d in drives:
        tj = src.json(d, "trajectory.json") or {}
        traj, slip_csv = src.results_dir / d / "trajectory.csv", src.results_dir / d / "slip.csv"
        no_a = no_slip = None
        if traj.is_file() and slip_csv.is_file():
            import pandas as pd

            no_a = float(pd.read_csv(traj, usecols=["a_mps2"])["a_mps2"].isna().mean())
            no_slip = float(pd.read_csv(slip_csv, usecols=["slip_ratio"])["slip_ratio"].isna().mean())
        rows.append([d, _num(tj.get("max_speed_mps"), 3, "m/s"), _num(tj.get("max_accel_mps2"), 2, "m/s²"),
                     _num(None if no_a is None else 100 * no_a, 1, "%"),
                     _num(None if no_slip is None else 100 * no_slip, 1, "%")])
    out.append(_table(["drive", "peak speed", "peak tangential acceleration",
                       "samples without acceleration (segments shorter than the window)",
                       "slip ratio not measured (turns on the spot)"], rows))
    rows = []
    for d in drives:
        pred = src.json(d, "prediction.json") or {}
        nom, cal = pred.get("odometry") or {}, pred.get("kinematic") or {}
        rows.append([d, ", ".join(cal.get("fitted_on") or []),
                     f"{_num(nom.get('final_position_error_pct'), 2, '%')} / {_num(nom.get('path_rmse_pct'), 2, '%')}",
                     f"{_num(cal.get('final_position_error_pct'), 2, '%')} / {_num(cal.get('path_rmse_pct'), 2, '%')}",
                     _num(cal.get("distance_m"), 2, "m")])
    out.append(_table(["drive", "calibrated on", "odometry, nominal: final error / path RMSE (% of path)",
                       "calibrated (kinematic): final error / path RMSE", "path length"], rows))
    joint = next(iter((json.loads((src.results_dir / "study" / "odometry.json").read_text())
                       if (src.results_dir / "study" / "odometry.json").is_file() else {}).values()),
                 None)
    if joint and joint.get("ok"):
        lever = joint.get("lever") or {}
        out.append(f"Both bags fitted together (`study/odometry.json`): effective radius "
                   f"{_num(joint['effective_radius_m'], 5)} ± {_num(joint['effective_radius_m_stderr'], 5, 'm')}, "
                   f"l + w {_num(lever.get('effective_lever_m'), 4)} ± "
                   f"{_num(lever.get('effective_lever_m_stderr'), 4, 'm')}; the standard errors count "
                   f"the residuals' autocorrelation ({joint.get('n_effective_residuals', 0):.0f} "
                   f"effectively independent of {2 * joint['n_samples']} position residuals: "
                   f"×{_num(joint.get('stderr_autocorrelation_factor'), 1)} wider than for "
                   f"independent ones).")
    rows = [[d, name, _num(st["rate_hz"], 1, "Hz"), _num(st["median_interval_ms"], 2, "ms"),
             _num(100 * st["burst_fraction"], 1, "%"), _num(st["jitter_mad_ms"], 1, "ms"),
             _num(st["envelope_wander_ms"], 1, "ms")]
            for d in drives for name, st in (_pose_stamps(src, d) or {}).items()]
    if rows:
        out.append("Header stamps of the bags (`pipeline.motion.capture.stamp_regularity`):\n\n"
                   + _table(["drive", "topic", "rate (from seq)", "median interval", "bursts (< ¼ median)",
                             "jitter against seq (MAD)", "latency envelope wander"], rows))
    sy, tr = src.config["sync"], src.config["trajectory"]
    return ("\n\n".join(out) + f"\n\nSettings: `config/config.yaml` as committed — "
            f"`sync.edge_tolerance_s: {sy.get('edge_tolerance_s')}`, `sync.refine_range_s: "
            f"{sy.get('refine_range_s')}`, `trajectory.savgol_window_s: {tr['savgol_window_s']}`; "
            f"drive folders as tests/test_real_bags.py builds them.\n")
