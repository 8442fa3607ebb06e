"""Synthetic inputs of the report stages (plots, report, recording, study), with known content.

The other stages write these files for real; here they are built from a simple, known motion so the
report stages can be tested on their own: a straight run along a line tilted by ``HEADING_RAD``, on a
log clock that starts at ``T0_S`` (not 0), with rest / accelerate / cruise / brake / rest phases. The
wheels run ``SLIP_ACCEL`` ahead of the body while accelerating and stop ``BRAKE_LAG_S`` earlier than the
body when braking, so the final wheel path differs from the tracked one by a known amount.

Other report tests import :func:`write_drive_results` from this module.
"""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import yaml

from pipeline.io import write_csv, write_json

T0_S = 100.0             # log clock at the first sample
OFFSET_S = 100.25        # t_log - t_video
HEADING_RAD = 0.1        # direction of the straight run in the world frame
V_CRUISE_MPS = 0.4
SLIP_ACCEL = 0.12        # wheels ahead of the body by this fraction while accelerating
BRAKE_LAG_S = 0.2        # wheels stop this much earlier than the body
PHASES = (("rest", 0.5), ("accelerate", 1.5), ("cruise", 3.0), ("brake", 1.0), ("rest", 0.5))
WHEELS = ("FL", "FR", "RL", "RR")
ROBOT = {"name": "leo_rover", "wheel_radius_m": 0.064, "weight_N": 61.0, "effective_torque_Nm": 0.133,
         "mu_longitudinal": 0.7, "mu_transverse": 0.7, "rolling_resistance": 0.0,
         "reference_run_time_s": 9.141, "wheelbase_m": 0.305, "track_m": 0.358,
         "body_length_m": 0.414, "body_width_m": 0.438}


def speed_profile(t_rel_s: np.ndarray, *, lag_s: float = 0.0) -> np.ndarray:
    """Speed (m/s) of the body at ``t_rel_s`` seconds after the first sample; ``lag_s`` shifts braking earlier."""
    edges = np.cumsum([0.0] + [d for _, d in PHASES])
    t_acc0, t_acc1, t_br0, t_br1 = edges[1], edges[2], edges[3] - lag_s, edges[4] - lag_s
    v = np.zeros_like(t_rel_s, dtype=float)
    acc = (t_rel_s >= t_acc0) & (t_rel_s < t_acc1)
    v[acc] = V_CRUISE_MPS * (t_rel_s[acc] - t_acc0) / (t_acc1 - t_acc0)
    v[(t_rel_s >= t_acc1) & (t_rel_s < t_br0)] = V_CRUISE_MPS
    br = (t_rel_s >= t_br0) & (t_rel_s < t_br1)
    v[br] = V_CRUISE_MPS * (1.0 - (t_rel_s[br] - t_br0) / (t_br1 - t_br0))
    return v


def phase_of(t_rel_s: np.ndarray) -> np.ndarray:
    edges = np.cumsum([0.0] + [d for _, d in PHASES])
    idx = np.clip(np.searchsorted(edges, t_rel_s, side="right") - 1, 0, len(PHASES) - 1)
    return np.array([PHASES[i][0] for i in idx])


def _cumtrapz(y: np.ndarray, t: np.ndarray) -> np.ndarray:
    out = np.zeros_like(y)
    out[1:] = np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))
    return out


def make_tables(dt_s: float = 0.02) -> dict[str, pd.DataFrame]:
    """trajectory, commanded, slip and simulation tables (docs/formats.md, "Results" columns) of the known motion."""
    duration = sum(d for _, d in PHASES)
    t_rel = np.arange(0.0, duration + 1e-9, dt_s)
    t = T0_S + t_rel
    v_track = speed_profile(t_rel)
    s_track = _cumtrapz(v_track, t_rel)
    v_cmd = speed_profile(t_rel, lag_s=BRAKE_LAG_S)
    v_cmd = np.where(phase_of(t_rel) == "accelerate", v_cmd * (1 + SLIP_ACCEL), v_cmd)
    s_cmd = _cumtrapz(v_cmd, t_rel)
    c, s = np.cos(HEADING_RAD), np.sin(HEADING_RAD)
    x0, y0 = 0.3, 0.2
    trajectory = pd.DataFrame({"t_s": t, "x_m": x0 + c * s_track, "y_m": y0 + s * s_track,
                               "s_m": s_track, "v_mps": v_track, "a_mps2": np.gradient(v_track, t)})
    # wheels: a little spread between them so four lines are visible
    commanded = pd.DataFrame({"t_s": t})
    for k, w in enumerate(WHEELS):
        commanded[f"{w}_m"] = s_cmd * (1.0 + 0.004 * (k - 1.5))
    commanded["s_cmd_m"] = commanded[[f"{w}_m" for w in WHEELS]].mean(axis=1)
    commanded["v_cmd_mps"] = np.gradient(commanded["s_cmd_m"].to_numpy(), t)
    both_slow = (np.abs(v_cmd) < 0.02) & (np.abs(v_track) < 0.02)
    denom = np.maximum(np.maximum(np.abs(v_cmd), np.abs(v_track)), 1e-9)
    slip_ratio = np.where(both_slow, 0.0, (v_cmd - v_track) / denom)
    slip = pd.DataFrame({"t_s": t, "s_track_m": s_track, "s_cmd_m": s_cmd, "v_track_mps": v_track,
                         "v_cmd_mps": v_cmd, "slip_ratio": slip_ratio, "phase": phase_of(t_rel)})
    # simulation: the tracked motion smoothed a little and 3 % short, forces from m*a shared by 4 wheels
    v_sim = np.convolve(v_track, np.ones(9) / 9, mode="same") * 0.97
    s_sim = _cumtrapz(v_sim, t_rel)
    mass = ROBOT["weight_N"] / 9.81
    fx = mass * np.gradient(v_sim, t) / 4.0
    simulation = pd.DataFrame({"t_s": t, "x_m": x0 + c * s_sim, "y_m": y0 + s * s_sim,
                               "beta_rad": np.full_like(t, HEADING_RAD), "vx_mps": c * v_sim,
                               "vy_mps": s * v_sim, "omega_rads": np.zeros_like(t), "s_m": s_sim,
                               "v_mps": v_sim})
    for k, w in enumerate(WHEELS):
        simulation[f"Fx_{w}_N"] = fx * (1.0 + 0.05 * (k - 1.5))
    return {"trajectory": trajectory, "commanded": commanded, "slip": slip, "simulation": simulation}


def make_summaries(tables: dict[str, pd.DataFrame]) -> dict[str, dict]:
    """sync, slip, fit and comparison JSON of the known motion."""
    slip = tables["slip"]
    s_cmd_T, s_track_T = slip["s_cmd_m"].iloc[-1], slip["s_track_m"].iloc[-1]
    cruise = slip[slip["phase"] == "cruise"]
    phases = {}
    for name in ("rest", "accelerate", "cruise", "brake"):
        part = slip[slip["phase"] == name]
        phases[name] = {"duration_s": float(len(part) * 0.02),
                        "mean_slip_ratio": float(part["slip_ratio"].mean()),
                        "displacement_difference_m": float(
                            (part["s_cmd_m"].iloc[-1] - part["s_cmd_m"].iloc[0])
                            - (part["s_track_m"].iloc[-1] - part["s_track_m"].iloc[0]))}
    slip_json = {"displacement_difference_pct": float(100 * (s_cmd_T - s_track_T) / s_track_T),
                 "velocity_difference_pct": float(100 * (cruise["v_cmd_mps"].mean()
                                                         - cruise["v_track_mps"].mean())
                                                  / cruise["v_track_mps"].mean()),
                 "phases": phases}
    knots = [T0_S + 0.5, T0_S + 1.25, T0_S + 2.0, T0_S + 3.5, T0_S + 5.0, T0_S + 5.5, T0_S + 6.0]
    left = [0.15, 0.14, 0.02, 0.01, 0.02, -0.1, -0.12]
    fit = {"knots_t_s": knots, "torque_left_Nm": left,
           "torque_right_Nm": [v * 1.03 for v in left],
           "torque_left_stderr_Nm": [0.01] * len(knots), "torque_right_stderr_Nm": [0.012] * len(knots),
           "rolling_resistance": 0.0, "residual_rms_mps": 0.0123, "n_samples": len(slip),
           "converged": True, "mean_torque_Nm": 0.0571, "t_start_s": T0_S, "t_end_s": T0_S + 6.5}
    v_track = tables["trajectory"]["v_mps"].to_numpy()
    v_sim = tables["simulation"]["v_mps"].to_numpy()
    comparison = {"velocity_rel_diff_pct": float(100 * np.sqrt(np.mean((v_sim - v_track) ** 2))
                                                 / v_track.max()),
                  "displacement_rel_diff_pct": 3.0, "velocity_rmse_mps": 0.01,
                  "position_rmse_m": 0.021, "max_position_error_m": 0.05}
    sync = {"offset_s": OFFSET_S, "method": "cross-correlation of speeds", "uncertainty_s": 0.01}
    return {"sync": sync, "slip_json": slip_json, "fit": fit, "comparison": comparison}


def write_video_and_track(video_dir: Path, track_dir: Path, *, n_frames: int = 20, width: int = 64, height: int = 48,
                          fps: float = 10.0, lost_frames: tuple[int, ...] = (7, 8)) -> tuple[Path, Path]:
    """A tiny real MP4 (a white dot moving right on grey) and its track.csv (frames in ``lost_frames`` lost)."""
    video = video_dir / "video.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))
    if not writer.isOpened():
        raise RuntimeError("cv2 cannot write mp4v on this machine")
    rows = []
    for i in range(n_frames):
        u, v = 8.0 + 2.0 * i, height / 2
        img = np.full((height, width, 3), 90, np.uint8)
        cv2.circle(img, (int(round(u)), int(round(v))), 4, (255, 255, 255), -1)
        writer.write(img)
        lost = i in lost_frames
        rows.append({"frame": i, "t_video_s": i / fps, "u_px": np.nan if lost else u,
                     "v_px": np.nan if lost else v, "score": 0.0 if lost else 0.95, "lost": lost})
    writer.release()
    track = track_dir / "track.csv"
    pd.DataFrame(rows).to_csv(track, index=False)
    return video, track


def write_drive_results(results: Path, drive_id: str = "synth_a", *, with_video: bool = False,
                        with_validation: bool = False, slip_scale: float = 1.0) -> dict[str, Path]:
    """Write a drive's results folder (and a raw drive.yaml) with the known content; return the paths."""
    folder = results / drive_id
    folder.mkdir(parents=True, exist_ok=True)
    tables = make_tables()
    tables["slip"]["slip_ratio"] *= slip_scale
    summaries = make_summaries(tables)
    summaries["slip_json"]["displacement_difference_pct"] *= slip_scale
    paths = {}
    for name, fname in (("trajectory", "trajectory.csv"), ("commanded", "commanded.csv"),
                        ("slip", "slip.csv"), ("simulation", "simulation.csv")):
        paths[name] = folder / fname
        write_csv(paths[name], tables[name])
    for name, fname in (("sync", "sync.json"), ("slip_json", "slip.json"), ("fit", "fit.json"),
                        ("comparison", "comparison.json")):
        paths[name] = folder / fname
        write_json(paths[name], summaries[name])
    if with_validation:
        paths["validation"] = folder / "validation.json"
        write_json(paths["validation"], {"track_rmse_px": 0.31, "position_rmse_m": 0.0042,
                                         "sync_error_s": 0.004,
                                         "displacement_difference_error_pct": 0.21})
    raw = results.parent / "raw" / drive_id
    raw.mkdir(parents=True, exist_ok=True)
    paths["meta"] = raw / "drive.yaml"
    paths["meta"].write_text(yaml.safe_dump({
        "robot": "leo_rover", "description": f"synthetic straight run {drive_id}",
        "calibration": {"image_points": [[0, 0], [64, 0]], "world_points": [[0, 0], [1, 0]]},
        "marker": {"frame": 0, "center_px": [8, 24], "radius_px": 4}}))
    if with_video:
        paths["video"], paths["track"] = write_video_and_track(raw, folder)
    return paths


# --- the synthetic inputs themselves follow docs/formats.md (so the report tests test the real contract) ---

def test_synthetic_tables_have_spec_columns():
    tables = make_tables()
    assert list(tables["trajectory"].columns) == ["t_s", "x_m", "y_m", "s_m", "v_mps", "a_mps2"]
    assert list(tables["commanded"].columns) == ["t_s", "FL_m", "FR_m", "RL_m", "RR_m", "s_cmd_m",
                                                 "v_cmd_mps"]
    assert list(tables["slip"].columns) == ["t_s", "s_track_m", "s_cmd_m", "v_track_mps", "v_cmd_mps",
                                            "slip_ratio", "phase"]
    assert set(tables["slip"]["phase"]) == {"rest", "accelerate", "cruise", "brake"}
    sim = tables["simulation"]
    for col in ("t_s", "x_m", "y_m", "beta_rad", "vx_mps", "vy_mps", "omega_rads", "s_m", "v_mps",
                "Fx_FL_N", "Fx_FR_N", "Fx_RL_N", "Fx_RR_N"):
        assert col in sim.columns


def test_synthetic_slip_is_known():
    tables = make_tables()
    summ = make_summaries(tables)["slip_json"]
    # wheels run ahead while accelerating (+12 % over 1.5 s ramp) and stop 0.2 s early when braking
    extra_accel = SLIP_ACCEL * 0.5 * V_CRUISE_MPS * 1.5
    lost_brake = V_CRUISE_MPS * BRAKE_LAG_S
    s_track = V_CRUISE_MPS * (0.75 + 3.0 + 0.5)
    expected = 100 * (extra_accel - lost_brake) / s_track
    assert abs(summ["displacement_difference_pct"] - expected) < 0.3
    assert json.dumps(summ)  # serialisable
