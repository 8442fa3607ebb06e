"""Fit the effective drive torque course of the RK4 model (fit.json).

The effective drive torque (paper Fig. 10: "the excess of drive torque over the moment of resistance
to motion") is a piecewise-linear profile per side (left: FL, RL; right: FR, RR; per wheel, N m),
with knots placed from the phases of the slip stage (``slip.csv`` column ``phase``):

* every ``accelerate`` / ``cruise`` / ``brake`` segment gets free knots at its two ends and
  ``knots_per_phase`` evenly spaced inside it;
* every ``rest`` segment gets knots fixed at zero torque one sample inside its ends (so the torque is
  switched on/off within one sample at the start/end of the motion, and zero while at rest).

``scipy.optimize.least_squares`` (trust-region reflective, bounds: the torque at which eq. (4)
saturates, ``0 <= f <= 0.5``) minimises, on the trajectory's samples,

* ``v_sim - v_track`` (m/s, every sample), and
* ``yaw_rate_weight_m * (omega_sim - omega_track)`` where ``v_track > yaw_min_speed_mps``.

``omega_track`` is the rate of the tracked course angle ``atan2(dy/dt, dx/dt)`` (the heading of a
skid-steer robot follows its course up to a small, steady side-slip angle). The tracked marker is a
body point; the model's reference point C is put at the marker (initial position = first tracked
sample, initial heading = direction from it to the first sample ``heading_distance_m`` away, initial
speed = first tracked speed along that heading). The finite-difference Jacobian is computed with one
batched, compiled simulation of all perturbed parameter sets. Standard errors:
``sqrt(diag((J^T J)^-1) * s^2)``, ``s^2 = sum(r^2) / (n - p)``.

Parameters the drive does not determine are left out, not failed on (``knot_reduction`` in
fit.json, check ``torque_knots_reduced``): a singular Jacobian (smallest/largest singular value
<= :data:`MIN_SINGULAR_RATIO`) drops the columns a rank-revealing (column-pivoted) QR names
(:func:`weakest_parameters`: a knot merged into its neighbours, a side difference fixed at 0)
and refits from the solution; a fit stopped at ``max_nfev`` drops columns with relative pivot
<= :data:`WEAK_PIVOT_RATIO` or else places one knot per phase fewer. A fit that still does not
converge, stays singular or gives non-finite residuals raises :class:`PipelineError`.
"""
from __future__ import annotations

from pathlib import Path

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np
import pandas as pd
from scipy.optimize import least_squares

from pipeline.models import paper as mdl
from pipeline.cli import run_stage, stage_parser
from pipeline.config import params_from_section
from pipeline.errors import PipelineError
from pipeline.fit_knots import (MIN_SAMPLES_PER_KNOT, drop_unsupported_knots,  # noqa: F401
                                knot_reduction_checks, phase_segments, place_knots, weakest_parameters)

PHASES = ("rest", "accelerate", "cruise", "brake")
#: upper bound of a fitted rolling-resistance coefficient
MAX_ROLLING_RESISTANCE = 0.5
#: smallest/largest singular value ratio of the Jacobian accepted as non-singular
MIN_SINGULAR_RATIO = 1e-9
#: commanded speed below which the wheels drive backwards (m/s)
REVERSE_SPEED_MPS = 0.02
#: tracked course rate above which a knot gets its own left/right difference (rad/s)
TURNING_RATE_RADS = 0.05
#: relative/absolute finite-difference step of the Jacobian (torque in N m, f dimensionless)
FD_REL_STEP = 1e-6
FD_ABS_STEP = 1e-7
#: a fit stopped at max_nfev: parameters whose relative pivot (see weakest_parameters) is at or
#: below this are dropped and the fit restarted; a fit without such parameters fails
WEAK_PIVOT_RATIO = 1e-6


@dataclass(frozen=True)
class FitSettings:
    """Tunables of the fit (config section ``fit:``) and the model step (``model:``)."""

    knots_per_phase: int = 2
    fit_rolling_resistance: bool = False
    max_nfev: int = 400
    yaw_rate_weight_m: float = 0.18
    yaw_min_speed_mps: float = 0.05
    heading_distance_m: float = 0.10
    sides: str = "auto"
    turn_min_rad: float = 0.1
    rk4_step_s: float = 0.001

    @classmethod
    def from_params(cls, fit: Mapping, model: Mapping) -> "FitSettings":
        return params_from_section(cls, {k: v for k, v in fit.items() if k != "rk4_step_s"},
                                   rk4_step_s=float(model.get("rk4_step_s", cls.rk4_step_s)))


@dataclass(frozen=True)
class FitResult:
    """The fitted torque course and its diagnostics (the content of ``fit.json``)."""

    torque: mdl.TorqueProfile
    knot_fitted: np.ndarray              # (K,) bool
    left_stderr_Nm: np.ndarray           # (K,), 0 at fixed knots
    right_stderr_Nm: np.ndarray
    rolling_resistance: float
    rolling_resistance_stderr: float | None
    y0: np.ndarray                       # (6,) initial state
    t_start_s: float
    t_end_s: float
    residual_rms_mps: float
    yaw_rate_residual_rms_rads: float | None
    n_samples: int
    n_parameters: int
    mean_torque_Nm: float
    mean_torque_stderr_Nm: float
    mean_torque_drive_Nm: float
    peak_torque_Nm: float
    phases: list = field(default_factory=list)
    message: str = ""
    status: int = 0
    nfev: int = 0
    njev: int = 0
    sign_eps_mps: float = 0.0
    rk4_step_s: float = 0.0
    sides: str = "symmetric"
    course_change_rad: float = 0.0
    diff_knots_t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    knot_reduction: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        d = {
            "knots_t_s": self.torque.knots_t_s,
            "torque_left_Nm": self.torque.left_Nm,
            "torque_right_Nm": self.torque.right_Nm,
            "torque_left_stderr_Nm": self.left_stderr_Nm,
            "torque_right_stderr_Nm": self.right_stderr_Nm,
            "knot_fitted": self.knot_fitted,
            "sides": self.sides,
            "course_change_rad": self.course_change_rad,
            "side_difference_knots_t_s": self.diff_knots_t_s,
            "rolling_resistance": self.rolling_resistance,
            "rolling_resistance_fitted": self.rolling_resistance_stderr is not None,
            "rolling_resistance_stderr": self.rolling_resistance_stderr,
            "residual_rms_mps": self.residual_rms_mps,
            "yaw_rate_residual_rms_rads": self.yaw_rate_residual_rms_rads,
            "n_samples": self.n_samples,
            "n_parameters": self.n_parameters,
            "converged": True,
            "mean_torque_Nm": self.mean_torque_Nm,
            "mean_torque_stderr_Nm": self.mean_torque_stderr_Nm,
            "mean_torque_total_Nm": 4.0 * self.mean_torque_Nm,
            "mean_torque_total_stderr_Nm": 4.0 * self.mean_torque_stderr_Nm,
            "mean_torque_drive_Nm": self.mean_torque_drive_Nm,
            "peak_torque_Nm": self.peak_torque_Nm,
            "t_start_s": self.t_start_s,
            "t_end_s": self.t_end_s,
            "x0_m": self.y0[0], "y0_m": self.y0[1], "beta0_rad": self.y0[2],
            "vx0_mps": self.y0[3], "vy0_mps": self.y0[4], "omega0_rads": self.y0[5],
            "phases": [{"phase": p, "t_start_s": a, "t_end_s": b} for p, a, b in self.phases],
            "optimizer_status": self.status,
            "optimizer_message": self.message,
            "nfev": self.nfev,
            "njev": self.njev,
            "sign_smoothing_effective_mps": self.sign_eps_mps,
            "rk4_step_s": self.rk4_step_s,
            "knot_reduction": self.knot_reduction,
            "torque_definition": "per-wheel effective drive torque, left = FL,RL, right = FR,RR; "
                                 "piecewise linear between knots, constant outside",
            "mean_torque_definition": "time average of the per-wheel (left+right)/2 over the accelerate "
                                      "phases; mean_torque_total_Nm: the same summed over the 4 wheels",
        }
        return d


# ---------------------------------------------------------------------------------------------
# Inputs: initial state, yaw rate (knots: pipeline.fit_knots)
# ---------------------------------------------------------------------------------------------

@dataclass
class _Solution:
    """One least-squares solve of :func:`fit_torque` on a set of knots and parameters."""

    res: object                 # scipy OptimizeResult
    J: np.ndarray               # Jacobian at the solution, (n_residuals, n_par)
    unpack: object              # theta -> (left_Nm, right_Nm, f)
    n_par: int
    d_idx: np.ndarray           # free knots (indices into free_idx) with a side difference
    free_idx: np.ndarray        # fitted knots (indices into knots)
    knots: np.ndarray
    fitted: np.ndarray
    fit_f: bool

    def start_from(self) -> tuple[np.ndarray, np.ndarray, float]:
        """Restart values from this solution: mean torque and side difference at the free knots,
        ``f``."""
        x = self.res.x
        n_free = self.free_idx.size
        diff = np.zeros(n_free)
        diff[self.d_idx] = x[n_free:n_free + self.d_idx.size]
        _, _, f = self.unpack(x)
        return x[:n_free].copy(), diff, f


def initial_state(t_s: np.ndarray, x_m: np.ndarray, y_m: np.ndarray, v_mps: np.ndarray,
                  heading_distance_m: float) -> np.ndarray:
    """``[X, Y, beta, vX, vY, omega]`` at the first tracked sample (omega = 0).

    Heading: direction from the first sample to the first one at least ``heading_distance_m`` away
    (the direction of early motion).
    """
    d = np.hypot(x_m - x_m[0], y_m - y_m[0])
    far = np.flatnonzero(d >= heading_distance_m)
    if far.size == 0:
        raise PipelineError(f"the tracked point never moves {heading_distance_m} m from its start; "
                            "nothing to fit", key="x_m")
    k = far[0]
    beta = float(np.arctan2(y_m[k] - y_m[0], x_m[k] - x_m[0]))
    v0 = float(v_mps[0])
    return np.array([x_m[0], y_m[0], beta, v0 * np.cos(beta), v0 * np.sin(beta), 0.0])


def course_rate(t_s: np.ndarray, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
    """Rate of the course angle ``atan2(dy/dt, dx/dt)`` of a path, shape (n,), rad/s."""
    vx = np.gradient(x_m, t_s)
    vy = np.gradient(y_m, t_s)
    chi = np.unwrap(np.arctan2(vy, vx))
    return np.gradient(chi, t_s)


# ---------------------------------------------------------------------------------------------
# The fit
# ---------------------------------------------------------------------------------------------

def _check_inputs(trajectory: pd.DataFrame, slip: pd.DataFrame) -> None:
    for col in ("t_s", "x_m", "y_m", "v_mps"):
        if col not in trajectory.columns:
            raise PipelineError("trajectory column missing", key=col)
    if "phase" not in slip.columns or "t_s" not in slip.columns:
        raise PipelineError("slip table needs columns t_s and phase", key="phase")
    if len(trajectory) < 4:
        raise PipelineError(f"the trajectory has {len(trajectory)} samples; at least 4 are needed",
                            key="t_s")
    for col in ("t_s", "x_m", "y_m", "v_mps"):
        if not np.all(np.isfinite(trajectory[col].to_numpy(float))):
            raise PipelineError("non-finite values (NaN/inf) in the trajectory", key=col)
    if np.any(np.diff(trajectory["t_s"].to_numpy(float)) <= 0):
        raise PipelineError("trajectory time is not strictly increasing", key="t_s")
    bad = sorted(set(slip["phase"].astype(str)) - set(PHASES))
    if bad:
        raise PipelineError(f"unknown phase labels {bad}; expected {list(PHASES)}", key="phase")


def fit_torque(trajectory: pd.DataFrame, slip: pd.DataFrame, robot: Mapping, model: Mapping,
               settings: FitSettings) -> FitResult:
    """Fit the per-side effective torque course (and optionally ``f``) to a tracked drive.

    Parameters
    ----------
    trajectory : DataFrame
        ``trajectory.csv``: ``t_s, x_m, y_m, v_mps`` (s, m, m/s; log clock).
    slip : DataFrame
        ``slip.csv``: ``t_s, phase`` (the phases place the knots).
    robot, model : mapping
        The ``robot`` and ``model`` sections of the stage parameters.
    settings : FitSettings

    Returns
    -------
    FitResult
    """
    _check_inputs(trajectory, slip)
    t = trajectory["t_s"].to_numpy(float)
    x = trajectory["x_m"].to_numpy(float)
    y = trajectory["y_m"].to_numpy(float)
    v = trajectory["v_mps"].to_numpy(float)
    h = settings.rk4_step_s
    params0 = mdl.robot_params_from_config(robot, model)
    # knots from the slip phases (restricted to the trajectory's span)
    st = slip["t_s"].to_numpy(float)
    inside = (st >= t[0]) & (st <= t[-1])
    if inside.sum() < 2:
        raise PipelineError("slip.csv and trajectory.csv share fewer than 2 samples", key="t_s")
    segments = phase_segments(st[inside], slip["phase"].astype(str).to_numpy()[inside])
    dt = float(np.median(np.diff(t)))
    reduction: list[dict] = []

    def place(kpp: int) -> tuple[np.ndarray, np.ndarray]:
        placed, free = place_knots(segments, kpp, dt)
        kept, kept_free = drop_unsupported_knots(placed, free, t)
        reduction.extend({"t_s": float(k), "parameter": "torque", "reason": "unsupported",
                          "knots_per_phase": kpp} for k in placed[free] if k not in set(kept))
        return kept, kept_free

    n_placed = int(place_knots(segments, settings.knots_per_phase, dt)[1].sum())
    knots, fitted = place(settings.knots_per_phase)
    n_free = int(fitted.sum())
    if n_free == 0:
        raise PipelineError("no accelerate/cruise/brake phase in slip.csv: nothing to fit", key="phase")
    y0 = initial_state(t, x, y, v, settings.heading_distance_m)
    if segments[0][0] == "rest":      # at rest: the tracked speed is smoothing noise, start from 0
        y0[3:] = 0.0
    # direction of travel from the wheels (slip.csv v_cmd_mps), +1 where unknown or at rest
    direction = np.ones(t.size)
    if "v_cmd_mps" in slip.columns:
        vc = np.interp(t, st, np.nan_to_num(slip["v_cmd_mps"].to_numpy(float)))
        direction = np.where(vc < -REVERSE_SPEED_MPS, -1.0, 1.0)
    v_signed = direction * v
    omega_track = course_rate(t, x, y)
    yaw_mask = v > settings.yaw_min_speed_mps
    w_yaw = settings.yaw_rate_weight_m

    # sides: one course for both (straight drives: a left/right difference below the turning
    # resistance has no effect at all, see model._drive) or one per side (turning drives)
    chi = np.unwrap(np.arctan2(np.gradient(y, t), np.gradient(x, t))[yaw_mask])
    # the 5-95 % range of the course angle (robust to the noisy course at low speed)
    course_change = float(np.subtract(*np.percentile(chi, [95, 5]))) if chi.size > 1 else 0.0
    if settings.sides not in ("auto", "symmetric", "independent"):
        raise PipelineError(f"unknown value {settings.sides!r}; expected auto, symmetric or independent",
                            key="fit.sides")
    independent = settings.sides == "independent" or (settings.sides == "auto" and
                                                       course_change > settings.turn_min_rad)
    # parameters: theta = [mean torque (tl+tr)/2 at the free knots, side difference tr-tl at the
    # turning knots, (f)]. A difference below the Coulomb turning resistance has no effect at all
    # (zero gradient), so differences are fitted only at knots where the tracked course turns,
    # started beyond that dead zone (r M_cap / track), and dropped again (fixed at 0) if their
    # Jacobian column still vanishes at the solution.
    sat = params0.saturation_torque_Nm() * 0.999
    f0 = params0.rolling_resistance
    a_track = trajectory["a_mps2"].to_numpy(float) if "a_mps2" in trajectory.columns else np.gradient(v, t)
    dead = 0.0
    if independent:
        pv = params0.vector()
        m_cap = float(np.sum(pv[mdl._P_LIM_P:mdl._P_LIM_P + 4] *
                             np.abs(np.asarray(params0.wheel_x_m) - np.mean(params0.wheel_x_m))))
        dead = params0.wheel_radius_m * m_cap / float(robot["track_m"])

    def start_values(knots_t):
        """Start values at free knots ``knots_t``: mean torque from the tracked acceleration, side
        difference (beyond the dead zone) where the tracked course turns."""
        a_knot = np.interp(knots_t, t, np.nan_to_num(a_track))
        mean_start = np.clip(params0.mass_kg * a_knot * params0.wheel_radius_m / 4.0, -0.9 * sat, 0.9 * sat)
        if not independent:
            return mean_start, np.zeros(knots_t.size, dtype=bool), np.zeros(knots_t.size)
        w_knot = np.interp(knots_t, t, np.where(yaw_mask, omega_track, 0.0))
        on = np.abs(w_knot) > TURNING_RATE_RADS
        return mean_start, on, np.where(on, np.sign(w_knot) * min(1.5 * dead, 1.9 * sat), 0.0)

    def pvec(f: float, fit_f: bool) -> np.ndarray:
        return params0.with_rolling_resistance(f).vector() if fit_f else params0.vector()

    def residuals_from(states: np.ndarray) -> np.ndarray:
        # speed signed by the body's forward direction, against the tracked speed signed by the
        # wheels' direction: a simulated robot that stops and reverses cannot match |v| by accident
        forward = np.cos(states[..., 2]) * states[..., 3] + np.sin(states[..., 2]) * states[..., 4]
        v_sim = np.sign(forward) * np.hypot(states[..., 3], states[..., 4])
        r_v = v_sim - v_signed
        r_w = w_yaw * (states[..., 5][..., yaw_mask] - omega_track[yaw_mask])
        return np.concatenate([r_v, r_w], axis=-1)

    def solve(knots, fitted, diff_on, mean_start, diff_start, f_start, fit_f) -> _Solution:
        free_idx = np.flatnonzero(fitted)
        n_free = free_idx.size
        K = knots.size
        n_d = int(diff_on.sum())
        d_idx = np.flatnonzero(diff_on)
        n_par = n_free + n_d + int(fit_f)
        if n_par >= t.size + int(yaw_mask.sum()):
            raise PipelineError(f"{n_par} parameters but only {t.size} samples: fewer knots needed",
                                key="fit.knots_per_phase")

        def unpack(theta):
            mean = np.zeros(K)
            diff = np.zeros(K)
            mean[free_idx] = theta[:n_free]
            diff[free_idx[d_idx]] = theta[n_free:n_free + n_d]
            f = float(theta[-1]) if fit_f else f_start
            return mean - 0.5 * diff, mean + 0.5 * diff, f

        lower = np.concatenate([np.full(n_free, -sat), np.full(n_d, -2 * sat)] + ([[0.0]] if fit_f else []))
        upper = np.concatenate([np.full(n_free, sat), np.full(n_d, 2 * sat)] +
                               ([[MAX_ROLLING_RESISTANCE]] if fit_f else []))
        theta0 = np.concatenate([mean_start, diff_start[d_idx]] + ([[f_start]] if fit_f else []))
        theta0 = np.clip(theta0, lower + 1e-12, upper - 1e-12)

        def fun(theta):
            tl, tr, f = unpack(theta)
            return residuals_from(mdl.simulate_batch(pvec(f, fit_f)[None], knots, tl[None], tr[None], t,
                                                     y0, h)[0])

        def jac(theta):
            steps = FD_REL_STEP * np.maximum(np.abs(theta), 1.0) + FD_ABS_STEP
            steps = np.where(theta + steps > upper, -steps, steps)   # never step across a bound
            P, TL, TR = [], [], []
            for th in np.vstack([theta, theta + np.diag(steps)]):
                tl, tr, f = unpack(th)
                P.append(pvec(f, fit_f))
                TL.append(tl)
                TR.append(tr)
            r = residuals_from(mdl.simulate_batch(np.array(P), knots, np.array(TL), np.array(TR), t, y0, h))
            return ((r[1:] - r[0]) / steps[:, None]).T

        r0 = fun(theta0)
        if not np.all(np.isfinite(r0)):
            raise PipelineError("the model gives non-finite residuals at the start values", key="v_mps")
        res = least_squares(fun, theta0, jac=jac, bounds=(lower, upper), method="trf",
                            x_scale="jac", max_nfev=settings.max_nfev)
        if not np.all(np.isfinite(res.fun)):
            raise PipelineError("the model gives non-finite residuals during the fit", key="v_mps")
        return _Solution(res, jac(res.x), unpack, n_par, d_idx, free_idx, knots, fitted, fit_f)

    fit_f = bool(settings.fit_rolling_resistance)
    mean0, diff_on, diff0 = start_values(knots[fitted])
    nfev = 0
    njev = 0
    kpp = int(settings.knots_per_phase)
    for _ in range(int(fitted.sum()) + int(diff_on.sum()) + kpp + 2):
        for _ in range(3):
            sol = solve(knots, fitted, diff_on, mean0, diff0, f0, fit_f)
            res, J, d_idx = sol.res, sol.J, sol.d_idx
            nfev += int(res.nfev)
            njev += int(res.njev or 0)
            if d_idx.size == 0 or res.status <= 0:
                break
            n_free = sol.free_idx.size
            norms = np.linalg.norm(J, axis=0)
            dead_cols = norms[n_free:n_free + d_idx.size] <= 1e-8 * norms.max()
            if not dead_cols.any():
                break
            # restart from the solution without the differences that have no effect
            mean0, diff0, f0 = sol.start_from()
            diff_on = diff_on.copy()
            diff_on[d_idx[dead_cols]] = False
            diff0[~diff_on] = 0.0
        sv = np.linalg.svd(J, compute_uv=False)
        ratio = float(sv[-1] / sv[0]) if np.all(np.isfinite(sv)) and sv[0] > 0 else 0.0
        if res.status > 0 and ratio > MIN_SINGULAR_RATIO:
            break
        # the rank-revealing step: the parameters the data do not determine (pivoted QR of J)
        weak = (weakest_parameters(J, MIN_SINGULAR_RATIO) if res.status > 0 else
                weakest_parameters(J, WEAK_PIVOT_RATIO, at_least_one=False))
        if res.status <= 0 and not weak:
            if kpp <= 1:
                break
            # not converging with identifiable parameters: a rough course (Coulomb kinks) with
            # too many knots; one knot per phase fewer, started from the course reached
            kpp -= 1
            reduction.append({"t_s": None, "parameter": "knots_per_phase", "reason": "not_converging",
                              "knots_per_phase": kpp, "nfev": int(res.nfev)})
            tl_now, tr_now, f0 = sol.unpack(res.x)
            fit_f = sol.fit_f
            knots, fitted = place(kpp)
            mean0, diff_on, diff0 = start_values(knots[fitted])
            diff_now = np.interp(knots[fitted], sol.knots, tr_now - tl_now)
            mean0 = np.interp(knots[fitted], sol.knots, 0.5 * (tl_now + tr_now))
            diff0 = np.where(diff_on & (diff_now != 0.0), diff_now, diff0)
            continue
        mean0, diff0, f0 = sol.start_from()
        diff_on = diff_on.copy()
        keep = np.ones(knots.size, dtype=bool)
        free_idx, n_free = sol.free_idx, sol.free_idx.size
        for j, rel in weak:
            if j < n_free:
                kind, k = "torque", free_idx[j]
                keep[k] = False
            elif j < n_free + d_idx.size:
                kind, k = "side_difference", free_idx[d_idx[j - n_free]]
                diff_on[d_idx[j - n_free]] = False
            else:
                kind, k, fit_f = "rolling_resistance", None, False
            reduction.append({"t_s": None if k is None else float(knots[k]), "parameter": kind,
                              "reason": "unidentifiable", "relative_pivot": float(rel)})
        diff0[~diff_on] = 0.0
        keep_free = keep[fitted]
        if not keep_free.any():
            break
        knots, fitted = knots[keep], fitted[keep]
        mean0, diff_on, diff0 = mean0[keep_free], diff_on[keep_free], diff0[keep_free]
    if res.status <= 0:
        raise PipelineError(f"the torque fit did not converge (status {res.status}: {res.message}; "
                            f"{res.nfev} evaluations, max_nfev {settings.max_nfev})", key="v_mps")
    if not (ratio > MIN_SINGULAR_RATIO):
        raise PipelineError(
            f"singular Jacobian (singular values {sv[0]:.3g} ... {sv[-1]:.3g}) even after dropping "
            f"{len(reduction)} of the {n_placed} torque knots and their side differences that the "
            f"data do not determine: the torque course is not identifiable from this drive; set "
            f"fit.knots_per_phase lower (1) or fit.sides: symmetric, or check the tracked motion "
            f"(track.json, trajectory.json checks)", key="fit.knots_per_phase")
    knots, fitted, fit_f = sol.knots, sol.fitted, sol.fit_f
    free_idx, n_free, d_idx, n_par, unpack = sol.free_idx, sol.free_idx.size, sol.d_idx, sol.n_par, sol.unpack
    K = knots.size
    n_res = res.fun.size
    dof = max(n_res - n_par, 1)
    s2 = float(res.fun @ res.fun) / dof
    cov = np.linalg.inv(J.T @ J) * s2
    # standard errors of the side torques: linear maps of (mean, diff)
    A_l = np.zeros((K, n_par))
    A_r = np.zeros((K, n_par))
    A_l[free_idx, np.arange(n_free)] = 1.0
    A_r[free_idx, np.arange(n_free)] = 1.0
    A_l[free_idx[d_idx], n_free + np.arange(d_idx.size)] = -0.5
    A_r[free_idx[d_idx], n_free + np.arange(d_idx.size)] = 0.5
    sel = np.sqrt(np.clip(np.einsum("ij,jk,ik->i", A_l, cov, A_l), 0.0, None))
    ser = np.sqrt(np.clip(np.einsum("ij,jk,ik->i", A_r, cov, A_r), 0.0, None))
    tl, tr, f = unpack(res.x)
    f_se = float(np.sqrt(max(cov[-1, -1], 0.0))) if fit_f else None
    profile = mdl.TorqueProfile(knots, tl, tr)
    # mean torque over the accelerate phases (linear in theta: propagate the covariance)
    mean_w, mean_drive, peak = _torque_means(profile, segments, free_idx, n_free, n_par)
    mean_torque = float(mean_w @ res.x) if mean_w is not None else float("nan")
    mean_se = float(np.sqrt(mean_w @ cov @ mean_w)) if mean_w is not None else float("nan")
    speed_res = res.fun[:t.size]   # signed speeds: equal to |v| residuals while no reversal
    yaw_res = res.fun[t.size:] / w_yaw if yaw_mask.any() else None
    params = params0.with_rolling_resistance(f)
    return FitResult(
        torque=profile, knot_fitted=fitted, left_stderr_Nm=sel, right_stderr_Nm=ser,
        rolling_resistance=f, rolling_resistance_stderr=f_se, y0=y0,
        t_start_s=float(t[0]), t_end_s=float(t[-1]),
        residual_rms_mps=float(np.sqrt(np.mean(speed_res ** 2))),
        yaw_rate_residual_rms_rads=float(np.sqrt(np.mean(yaw_res ** 2))) if yaw_res is not None else None,
        n_samples=int(t.size), n_parameters=n_par, mean_torque_Nm=mean_torque,
        mean_torque_stderr_Nm=mean_se, mean_torque_drive_Nm=mean_drive, peak_torque_Nm=peak,
        phases=segments, message=str(res.message), status=int(res.status), nfev=nfev,
        njev=njev, sign_eps_mps=params.sign_eps_mps, rk4_step_s=h,
        sides="independent" if independent else "symmetric", course_change_rad=course_change,
        diff_knots_t_s=knots[free_idx[d_idx]],
        knot_reduction={"knots_per_phase": kpp, "knots_placed": n_placed, "knots_used": n_free,
                        "side_differences_used": int(d_idx.size), "dropped": reduction,
                        "jacobian_singular_value_ratio": ratio,
                        "min_singular_value_ratio": MIN_SINGULAR_RATIO})


def _time_grid(intervals, step_s: float = 5e-4) -> tuple[np.ndarray, np.ndarray]:
    """Sample times over ``(a, b)`` intervals and their weights, each sample standing for an equal
    share of its interval: averages over them are time averages (a 4 s phase counts 4x a 1 s one)."""
    grids, weights = [], []
    for a, b in intervals:
        n = max(2, int(np.ceil((b - a) / step_s)) + 1)
        grids.append(np.linspace(a, b, n))
        weights.append(np.full(n, (b - a) / n if b > a else 1.0))
    return np.concatenate(grids), np.concatenate(weights)


def _torque_means(profile: mdl.TorqueProfile, segments, free_idx, n_free, n_par):
    """Weights w with ``mean_torque = w @ theta`` (time average over the accelerate phases), the
    time average over every non-rest phase and the peak."""
    moving = [(a, b) for ph, a, b in segments if ph != "rest"]
    accel = [(a, b) for ph, a, b in segments if ph == "accelerate"]
    if moving:
        drive_grid, drive_w = _time_grid(moving)
    else:
        drive_grid, drive_w = np.array([profile.knots_t_s[0]]), np.ones(1)
    tl, tr = profile.at(drive_grid)
    mean_drive = float(np.sum(drive_w * 0.5 * (tl + tr)) / np.sum(drive_w))
    peak = float(np.max(np.abs(np.concatenate([tl, tr]))))
    if not accel:
        return None, mean_drive, peak
    g, gw = _time_grid(accel)
    # interpolation weights of each free knot, time-averaged over the accelerate phases
    K = profile.knots_t_s.size
    basis = np.array([np.sum(gw * np.interp(g, profile.knots_t_s, np.eye(K)[k])) / np.sum(gw)
                      for k in range(K)])
    w = np.zeros(n_par)
    w[:n_free] = basis[free_idx]
    return w, mean_drive, peak


def not_applicable_fit(robot: Mapping) -> dict:
    """fit.json for a robot the paper's skid-steer model does not describe (``applies: false``,
    the reason, no numbers)."""
    kind = robot.get("kinematics")
    return {"model": "paper_skid_steer", "applies": False, "robot": robot.get("name"),
            "kinematics": kind,
            "reason": (f"the paper's skid-steer model (wheels rolling straight ahead, Coulomb "
                       f"side friction) does not apply to a {kind} robot: its rollers let the "
                       f"body move sideways with no side force; no torque fit, simulation or "
                       f"comparison is made (the kinematic calibration in kinematic.json "
                       f"applies)")}


def main(argv: Sequence[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--trajectory", required=True)
    parser.add_argument("--commanded", required=True)
    parser.add_argument("--slip-csv", required=True)
    parser.add_argument("--out-fit", required=True)
    parser.add_argument("--checks-from", nargs="*", default=[],
                        help="upstream stage JSONs whose checks explain a failed fit")
    args = parser.parse_args(argv)
    from pipeline.checks import checks_json, explain, read_checks_file
    from pipeline.io import read_csv_table, write_json

    params = args.params
    robot = params.get("robot", {})
    if robot.get("kinematics", "skid_steer") != "skid_steer":
        # the paper's model drives each wheel straight ahead with Coulomb side friction: it
        # has no rollers, so it has no numbers to give for a mecanum robot
        write_json(args.out_fit, not_applicable_fit(robot))
        return
    settings = FitSettings.from_params(params.get("fit", {}), params.get("model", {}))
    trajectory = read_csv_table(args.trajectory, columns=("t_s", "x_m", "y_m", "v_mps"), drive=args.drive)
    slip = read_csv_table(args.slip_csv, columns=("t_s", "phase"), drive=args.drive)
    try:
        result = fit_torque(trajectory, slip, params.get("robot", {}), params.get("model", {}), settings)
    except PipelineError as exc:
        f = args.slip_csv if exc.key == "phase" else args.trajectory
        upstream = [c for path in args.checks_from for c in read_checks_file(path, drive=args.drive)]
        raise PipelineError(explain(exc.problem, upstream), drive=exc.drive or args.drive,
                            file=exc.file or f, key=exc.key) from None
    out = result.to_json()
    out["robot"] = params.get("robot", {}).get("name")
    # File names only: results must not depend on where the results folder lives.
    out["inputs"] = {"trajectory": Path(args.trajectory).name, "slip": Path(args.slip_csv).name,
                     "commanded": Path(args.commanded).name, "commanded_used": False}
    out["checks"] = checks_json(knot_reduction_checks(result.knot_reduction,
                                                      knots_per_phase=settings.knots_per_phase))
    write_json(args.out_fit, out)


if __name__ == "__main__":
    run_stage(main, stage="fit")
