"""Kinematic models: the body's velocity from the wheel speeds alone, integrated by the shared RK4.

* ``odometry``: plain wheel odometry -- nominal radius, no skid (yaw rate ``(v_R - v_L) / track``),
  the tracked point taken as the body's reference point;
* ``kinematic``: the skid-steer ICR model of Mandow et al. (2007): an effective rolling radius and an
  ICR expansion factor, fitted on all drives of a robot/surface, with the tracked point's place on the
  body (a nuisance parameter: the marker is not at the centre).

For a skid-steer robot, with ``v_L, v_R`` the mean ground speed of the left (FL, RL) and right (FR, RR)
wheels at the nominal radius ``r_n`` (``commanded.csv``):

    vx = (r_eff / r_n) (v_L + v_R) / 2,   vy = 0,   omega = (v_R - v_L) / (track * icr_expansion)

so ``icr_expansion`` = commanded yaw rate (nominal radius, the firmware's) / measured yaw rate -- the
LEO Rover firmware's ``angular_velocity_multiplier``. The body kinematics are a family
(:data:`BODY_KINEMATICS`, chosen by the robot's ``kinematics:`` key): a variant gives its parameter
names, start values, bounds and the body velocity (``twist``) from the wheel log; the pose integration,
the fit and the prediction are shared.

The pose ``(X, Y, yaw)`` of the geometric centre follows ``dX/dt = cos(yaw) vx - sin(yaw) vy``,
``dY/dt = sin(yaw) vx + cos(yaw) vy``, ``dyaw/dt = omega`` (:func:`pipeline.models.rk4.integrate_inputs`,
the twist linearly interpolated between the log samples); the marked point is at ``(point_x_m,
point_y_m)`` in the body frame.

The fit (``scipy.optimize.least_squares``) minimises the distance between the modelled and the
tracked point at every tracked sample of every drive, each drive from its first tracked sample with
its own initial heading (a free parameter per drive); a weak prior keeps the point near the centre
when no drive turns (:data:`POINT_PRIOR_M`), and a drive's tape-measured place of it (drive.yaml
``marker.body_xy_m``) is a prior of its uncertainty's width (the place held where no drive turns). Standard errors ``sqrt(diag((J^T J)^+) s^2)``,
``s^2 = sum(r^2) / (n_eff - p)``: the residuals of a path are correlated (the odometry's drift), so
``n_eff``, the effective number of independent residuals (``pipeline.stats``, per drive and axis),
replaces the sample count; ``stderr_autocorrelation_factor`` says how much wider that made them
than independent residuals would (``sqrt((n - p) / (n_eff - p))``).
"""
from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np
import pandas as pd
from numba import njit
from scipy.optimize import least_squares

from pipeline.errors import PipelineError
from pipeline.stats import effective_sample_fraction
from pipeline.models.base import (DriveData, FitOutcome, Model, Pose, Settings, WheelLog, heading_alignment,
                                  path_frame)
from pipeline.models.rk4 import _JIT, check_grid, integrate_inputs

#: a LEO Rover firmware's default angular_velocity_multiplier (leo_fw, diff_drive)
LEO_FIRMWARE_MULTIPLIER = 1.76
#: scale of the weak prior on the tracked point's place on the body, m (residual = offset / this *
#: POINT_PRIOR_WEIGHT_M): it matters only where the drives cannot tell the place (no turn)
POINT_PRIOR_M = 0.3
POINT_PRIOR_WEIGHT_M = 0.002
POINT_KEYS = ("point_x_m", "point_y_m")
#: commanded heading change (sum over the drives, rad) below which a mecanum fit keeps the nominal
#: yaw factor and the point at the centre (Mecanum.turns)
MIN_TURN_RAD = 2.0
#: relative forward-difference step of the kinematic parameters' derivatives
FD_REL_STEP = 1e-6
#: the tracked point lies on the robot: within this distance of the centre along each axis, m
POINT_BOUND_M = 0.25


@njit(**_JIT)
def _pose_rhs(t, y, u, p, dy):
    """Planar pose rate of a body with the body-frame twist ``u = (vx, vy, omega)``."""
    c = np.cos(y[2])
    s = np.sin(y[2])
    dy[0] = c * u[0] - s * u[1]
    dy[1] = s * u[0] + c * u[1]
    dy[2] = u[2]


_NO_PARAMS = np.zeros(1)


@njit(**_JIT)
def _integrate_pose(t_out, y0, h_max, p, t_u, U, out):
    """:func:`pipeline.models.rk4.integrate_inputs` bound to :func:`_pose_rhs`. The rhs is a global
    here, not an argument: numba's on-disk cache misses on a function-typed argument (every process
    compiled the loop again, ~4 s a job) and a cold cache could raise ``ReferenceError``."""
    integrate_inputs(_pose_rhs, t_out, y0, h_max, p, t_u, U, out)


def integrate_pose(t_u: np.ndarray, twist: np.ndarray, t_out: np.ndarray, pose0: np.ndarray,
                   h_max: float) -> np.ndarray:
    """Pose ``(X, Y, yaw)`` of the body at ``t_out`` from the twist samples ``(t_u, twist)``.

    Parameters
    ----------
    t_u : ndarray, shape (n_u,)
    twist : ndarray, shape (n_u, 3)
        Body-frame ``vx_mps, vy_mps, omega_rads`` at ``t_u``.
    t_out : ndarray, shape (n_out,)
    pose0 : ndarray, shape (3,)
        Pose at ``t_out[0]``.

    Returns
    -------
    ndarray, shape (n_out, 3)
    """
    t_out, y0 = check_grid(t_out, pose0, h_max, 3)
    out = np.empty((t_out.size, 3))
    _integrate_pose(t_out, y0, float(h_max), _NO_PARAMS, np.ascontiguousarray(t_u, float),
                     np.ascontiguousarray(twist, float), out)
    return out


# ---------------------------------------------------------------------------------------------
# Body kinematics (the family a mecanum variant joins)
# ---------------------------------------------------------------------------------------------

class SkidSteer:
    """Skid-steer ICR kinematics (see the module docstring)."""

    name = "skid_steer"
    param_names = ("effective_radius_m", "icr_expansion")
    units = {"effective_radius_m": "m", "icr_expansion": ""}

    def nominal(self, robot: Mapping) -> np.ndarray:
        """Plain odometry's values: nominal radius, no skid."""
        return np.array([float(robot["wheel_radius_m"]), 1.0])

    def start(self, robot: Mapping) -> np.ndarray:
        return np.array([float(robot["wheel_radius_m"]), 1.5])

    def bounds(self, robot: Mapping) -> tuple[np.ndarray, np.ndarray]:
        r = float(robot["wheel_radius_m"])
        return np.array([0.7 * r, 0.5]), np.array([1.3 * r, 6.0])

    def twist(self, values: np.ndarray, wheels: WheelLog, robot: Mapping) -> np.ndarray:
        """Body-frame ``(vx, vy, omega)`` at the log samples, shape (n, 3)."""
        r_eff, chi = float(values[0]), float(values[1])
        v = wheels.speed_mps
        v_l = 0.5 * (v[:, 0] + v[:, 2])
        v_r = 0.5 * (v[:, 1] + v[:, 3])
        k = r_eff / float(robot["wheel_radius_m"])
        return np.column_stack([k * 0.5 * (v_l + v_r), np.zeros_like(v_l),
                                (v_r - v_l) / (float(robot["track_m"]) * chi)])

    #: commanded heading change (sum over the drives, rad) below which the yaw factor and the point's
    #: place are not identified (straight drives): the fit keeps them nominal (``turns``)
    min_turn_rad = 0.2

    def turns(self, drives: Sequence[DriveData], robot: Mapping) -> bool:
        """Whether the wheels command at least ``min_turn_rad`` of heading change in all the drives (on
        straight drives the yaw factor has no effect: a fit returned a meaningless value, stderr 0)."""
        from pipeline.kinematics import body_from_wheels

        total = 0.0
        for d in drives:
            inc = np.diff(d.wheels.wheel_m, axis=0)
            _, _, dyaw = body_from_wheels(*inc.T, kinematics="skid_steer", lever_m=0.5 * float(robot["track_m"]))
            total += float(np.abs(dyaw).sum())
        return total >= self.min_turn_rad

    def firmware(self, values: dict, stderr: dict, robot: Mapping) -> dict:
        """What to set in a LEO Rover's firmware (``diff_drive`` parameters); the multipliers are None
        where the drives do not identify the yaw factor (no turns: its stderr is NaN)."""
        chi = float(values["icr_expansion"])
        r_eff, r_n = float(values["effective_radius_m"]), float(robot["wheel_radius_m"])
        se = stderr.get("icr_expansion")
        identified = se is not None and np.isfinite(se)
        return {
            "angular_velocity_multiplier": chi if identified else None,
            "angular_velocity_multiplier_stderr": se,
            "firmware_default": LEO_FIRMWARE_MULTIPLIER,
            "with_wheel_radius_m": r_n,
            "if_wheel_radius_set_to_effective": {"wheel_radius": r_eff,
                                                 "angular_velocity_multiplier": chi * r_eff / r_n
                                                 if identified else None},
        }


class Mecanum:
    """Mecanum kinematics (rollers at 45 degrees in an X, :mod:`pipeline.kinematics`) with an
    effective wheel radius and a yaw factor.

    With the wheel ground speeds ``v_k`` at the nominal radius and ``k = r_eff / r_n``:
    ``vx = k (FL + FR + RL + RR) / 4``, ``vy = k (-FL + FR + RL - RR) / 4``,
    ``omega = k (-FL + FR - RL + RR) / (4 L_n icr_expansion)``: the yaw factor
    ``icr_expansion`` = effective / nominal ``l + w`` (``L_n = (wheelbase + track) / 2``); the
    effective ``l + w`` is reported with it (``extra["lever"]``).
    """

    name = "mecanum"
    param_names = ("effective_radius_m", "icr_expansion")
    units = {"effective_radius_m": "m", "icr_expansion": ""}

    def nominal(self, robot: Mapping) -> np.ndarray:
        return np.array([float(robot["wheel_radius_m"]), 1.0])

    def start(self, robot: Mapping) -> np.ndarray:
        return np.array([float(robot["wheel_radius_m"]), 1.0])

    def bounds(self, robot: Mapping) -> tuple[np.ndarray, np.ndarray]:
        r = float(robot["wheel_radius_m"])
        return np.array([0.7 * r, 0.5]), np.array([1.3 * r, 2.0])

    def twist(self, values: np.ndarray, wheels: WheelLog, robot: Mapping) -> np.ndarray:
        from pipeline.kinematics import body_from_wheels, yaw_lever_m

        k = float(values[0]) / float(robot["wheel_radius_m"])
        v = wheels.speed_mps
        vx, vy, omega = body_from_wheels(v[:, 0], v[:, 1], v[:, 2], v[:, 3], kinematics="mecanum",
                                         lever_m=yaw_lever_m(robot) * float(values[1]))
        return np.column_stack([k * vx, k * vy, k * omega])

    def turns(self, drives: Sequence[DriveData], robot: Mapping) -> bool:
        """Whether the drives turn enough to identify the yaw factor and the point's place: the
        wheels command at least ``MIN_TURN_RAD`` of heading change in all (a drive of linear
        motions only leaves both unidentified, and a fit would chase noise to its bounds)."""
        from pipeline.kinematics import body_from_wheels, yaw_lever_m

        total = 0.0
        for d in drives:
            inc = np.diff(d.wheels.wheel_m, axis=0)
            _, _, dyaw = body_from_wheels(*inc.T, kinematics="mecanum", lever_m=yaw_lever_m(robot))
            total += float(np.abs(dyaw).sum())
        return total >= MIN_TURN_RAD

    def lever(self, values: dict, stderr: dict, robot: Mapping) -> dict:
        """The effective ``l + w`` (m) and its standard error."""
        from pipeline.kinematics import yaw_lever_m

        nominal = yaw_lever_m(robot)
        se = stderr.get("icr_expansion")
        return {"nominal_lever_m": nominal,
                "effective_lever_m": nominal * float(values["icr_expansion"]),
                "effective_lever_m_stderr": None if se is None else nominal * float(se)}


#: body kinematics by the robot's ``kinematics:`` key
BODY_KINEMATICS = {"skid_steer": SkidSteer(), "mecanum": Mecanum()}


def body_kinematics(robot: Mapping):
    kind = str(robot.get("kinematics", "skid_steer"))
    try:
        return BODY_KINEMATICS[kind]
    except KeyError:
        raise PipelineError(f"no kinematic model for kinematics '{kind}' (known: {', '.join(BODY_KINEMATICS)})",
                            key="robot.kinematics") from None


# ---------------------------------------------------------------------------------------------
# The marked point's path
# ---------------------------------------------------------------------------------------------

def point_path(kin, values: np.ndarray, point_m: np.ndarray, wheels: WheelLog, t_s: np.ndarray,
               start_xy_m: tuple[float, float], yaw0_rad: float, robot: Mapping,
               h_max: float) -> np.ndarray:
    """The marked point's ``(x, y)`` and the body's yaw at ``t_s``, shape (n, 3).

    The point starts at ``start_xy_m`` with the body at heading ``yaw0_rad``.
    """
    c, s = np.cos(yaw0_rad), np.sin(yaw0_rad)
    px, py = float(point_m[0]), float(point_m[1])
    body0 = np.array([start_xy_m[0] - (c * px - s * py), start_xy_m[1] - (s * px + c * py), yaw0_rad])
    pose = integrate_pose(wheels.t_s, kin.twist(values, wheels, robot), t_s, body0, h_max)
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    return np.column_stack([pose[:, 0] + c * px - s * py, pose[:, 1] + s * px + c * py, pose[:, 2]])


def _initial_yaw(kin, values, point_m, d: DriveData, robot, settings: Settings) -> float:
    tr = d.tracked
    start = (float(tr.x_m[0]), float(tr.y_m[0]))
    p0 = point_path(kin, values, point_m, d.wheels, tr.t_s, start, 0.0, robot, settings.rk4_step_s)
    return heading_alignment(tr, p0[:, 0], p0[:, 1], settings.heading_distance_m)


def _predict(kin, values, point_m, wheels: WheelLog, pose0: Pose, t_s, robot, settings) -> pd.DataFrame:
    p = point_path(kin, values, point_m, wheels, np.asarray(t_s, float), (pose0.x_m, pose0.y_m), pose0.yaw_rad,
                   robot, settings.rk4_step_s)
    return path_frame(np.asarray(t_s, float), p[:, 0], p[:, 1], p[:, 2])


class Odometry(Model):
    """Plain wheel odometry: nominal radius, no skid, the tracked point as the reference point."""

    name = "odometry"
    fitted = False

    def fit(self, drives: Sequence[DriveData], robot: Mapping, settings: Settings) -> FitOutcome:
        kin = body_kinematics(robot)
        values = dict(zip(kin.param_names, kin.nominal(robot)))
        return FitOutcome(model=self.name, ok=True, values=values, units=dict(kin.units),
                          drives=[d.drive_id for d in drives], message="nominal parameters, not fitted")

    def simulate(self, outcome, wheels, pose0, t_s, robot, settings):
        kin = body_kinematics(robot)
        values = np.array([outcome.values[k] for k in kin.param_names])
        return _predict(kin, values, np.zeros(2), wheels, pose0, t_s, robot, settings)


class Kinematic(Model):
    """The skid-steer ICR model (Mandow et al. 2007) fitted across drives (see the module docstring)."""

    name = "kinematic"

    def fit(self, drives: Sequence[DriveData], robot: Mapping, settings: Settings) -> FitOutcome:
        kin = body_kinematics(robot)
        names = list(kin.param_names)
        n_k = len(names)
        ids = [d.drive_id for d in drives]
        if not drives:
            return FitOutcome(model=self.name, ok=False, message="no drives to fit on")
        lo_k, hi_k = kin.bounds(robot)
        theta_k = kin.start(robot)
        # tape-measured places (marker.body_xy_m): rows POINT_PRIOR_WEIGHT_M (point - measured) / sd;
        # the start (and the place held where the drives do not turn) their weighted mean
        meas = [d for d in drives if d.marker_body_xy_m is not None]
        meas_xy = np.array([d.marker_body_xy_m for d in meas], float).reshape(-1, 2)
        meas_w = np.array([POINT_PRIOR_WEIGHT_M / d.marker_body_xy_uncertainty_m for d in meas], float)
        n_prior = 2 + 2 * len(meas)
        point0 = np.average(meas_xy, axis=0, weights=meas_w ** 2) if meas else np.zeros(2)
        try:
            yaw0 = [_initial_yaw(kin, theta_k, point0, d, robot, settings) for d in drives]
        except PipelineError as exc:
            return FitOutcome(model=self.name, ok=False, drives=ids, message=exc.describe())
        n_samples = sum(d.tracked.t_s.size for d in drives)

        def unpack(theta):
            return theta[:n_k], theta[n_k:n_k + 2], theta[n_k + 2:]

        def paths(values, point, yaws):
            return [point_path(kin, values, point, d.wheels, d.tracked.t_s, (d.tracked.x_m[0], d.tracked.y_m[0]),
                               yaw, robot, settings.rk4_step_s) for d, yaw in zip(drives, yaws)]

        cache = {}

        def fun(theta):
            values, point, yaws = unpack(theta)
            pp = paths(values, point, yaws)
            cache.clear()
            cache[theta.tobytes()] = pp
            res = []
            for d, p in zip(drives, pp):
                res += [p[:, 0] - d.tracked.x_m, p[:, 1] - d.tracked.y_m]
            res.append(point / POINT_PRIOR_M * POINT_PRIOR_WEIGHT_M)
            res.append(((point - meas_xy) * meas_w[:, None]).ravel())
            return np.concatenate(res)

        def jac(theta):
            """Forward differences of the kinematic parameters only; the point's place and each
            drive's initial heading exactly (the body's motion does not depend on where it starts,
            and a heading turns the whole path about the start point): 2 runs per drive, not
            ``4 + n_drives`` runs of every drive."""
            values, point, yaws = unpack(theta)
            base = cache.get(theta.tobytes()) or paths(values, point, yaws)
            n_d = len(drives)
            steps = FD_REL_STEP * np.maximum(np.abs(values), 1e-2)
            steps = np.where(values + steps > upper[:n_k], -steps, steps)
            pert = [paths(values + np.eye(n_k)[k] * steps[k], point, yaws) for k in range(n_k)]
            rows = []
            for j, (d, p, yaw) in enumerate(zip(drives, base, yaws)):
                tr = d.tracked
                J = np.zeros((2 * tr.t_s.size, theta.size))
                for k in range(n_k):
                    q = pert[k][j]
                    J[:, k] = np.concatenate([q[:, 0] - p[:, 0], q[:, 1] - p[:, 1]]) / steps[k]
                # point: P = start + (body motion) + (R(yaw(t)) - R(yaw0)) point
                c, s_ = np.cos(p[:, 2]), np.sin(p[:, 2])
                c0, s0 = np.cos(yaw), np.sin(yaw)
                J[:, n_k] = np.concatenate([c - c0, s_ - s0])
                J[:, n_k + 1] = np.concatenate([-(s_ - s0), c - c0])
                J[:, n_k + 2 + j] = np.concatenate([-(p[:, 1] - tr.y_m[0]), p[:, 0] - tr.x_m[0]])
                rows.append(J)
            prior = np.zeros((n_prior, theta.size))
            prior[0, n_k] = prior[1, n_k + 1] = POINT_PRIOR_WEIGHT_M / POINT_PRIOR_M
            for i, w in enumerate(meas_w):
                prior[2 + 2 * i, n_k] = prior[3 + 2 * i, n_k + 1] = w
            J = np.vstack(rows + [prior])
            J[:, upper - lower < 1e-6] = 0.0     # parameters held fixed (no turn): no direction to move
            return J

        theta0 = np.concatenate([theta_k, point0, yaw0])
        big = np.full(len(drives), np.inf)
        lower = np.concatenate([lo_k, [-POINT_BOUND_M, -POINT_BOUND_M], -big])
        upper = np.concatenate([hi_k, [POINT_BOUND_M, POINT_BOUND_M], big])
        fixed = hasattr(kin, "turns") and not kin.turns(drives, robot)
        if fixed:   # no turn: the yaw factor and the point's place are not identified; keep nominal
            theta0[1:n_k + 2] = np.concatenate([kin.nominal(robot)[1:], point0])
            lower[1:n_k + 2] = theta0[1:n_k + 2] - 1e-9
            upper[1:n_k + 2] = theta0[1:n_k + 2] + 1e-9
        try:
            res = least_squares(fun, theta0, jac=jac, bounds=(lower, upper), x_scale="jac", max_nfev=settings.max_nfev)
        except (ValueError, PipelineError) as exc:
            return FitOutcome(model=self.name, ok=False, drives=ids, message=f"the fit failed: {exc}")
        if not np.all(np.isfinite(res.fun)) or res.status <= 0:
            return FitOutcome(model=self.name, ok=False, drives=ids,
                              message=f"the fit did not converge (status {res.status}: {res.message})")
        J = res.jac
        # the residuals are positions along each path: neighbouring samples share the odometry's
        # drift, so N samples carry the information of far fewer independent ones. The
        # variance is scaled by N / N_eff (Bartlett, per drive and axis: pipeline.stats)
        n_data = res.fun.size - n_prior
        n_eff, start = 0.0, 0
        for d in drives:
            for _axis in range(2):
                r_axis = res.fun[start:start + d.tracked.t_s.size]
                n_eff += r_axis.size * effective_sample_fraction(r_axis)
                start += r_axis.size
        dof = max(n_eff - theta0.size, 1.0)          # SSR / N per sample, times N / N_eff
        s2 = float(res.fun @ res.fun) / dof
        cov = np.linalg.pinv(J.T @ J) * s2
        # what this changed: the standard errors against independent residuals, SSR / (N - p)
        autocorrelation_factor = math.sqrt(max(n_data - theta0.size, 1) / dof)
        se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        values, point, yaws = unpack(res.x)
        all_names = names + list(POINT_KEYS)
        vals = dict(zip(all_names, [float(v) for v in np.concatenate([values, point])]))
        ses = dict(zip(all_names, [float(v) for v in se[:n_k + 2]]))
        units = dict(kin.units, point_x_m="m", point_y_m="m")
        data_res = res.fun[:-n_prior]
        rms = float(np.sqrt(np.sum(data_res ** 2) / max(n_samples, 1)))   # RMS point distance
        if fixed:
            for k in all_names[1:]:
                ses[k] = float("nan")     # fixed, not fitted
        extra = {"kinematics": kin.name, "initial_yaw_rad": dict(zip(ids, [float(y) for y in yaws])),
                 "optimizer_status": int(res.status), "nfev": int(res.nfev),
                 "n_effective_residuals": float(n_eff),
                 "stderr_autocorrelation_factor": float(autocorrelation_factor)}
        if hasattr(kin, "firmware"):
            extra["firmware"] = kin.firmware(vals, ses, robot)
        if hasattr(kin, "lever"):
            extra["lever"] = kin.lever(vals, ses, robot)
        return FitOutcome(model=self.name, ok=True, values=vals, stderr=ses, units=units, drives=ids,
                          n_samples=n_samples, residual_rms_m=rms, message=str(res.message), extra=extra)

    def simulate(self, outcome, wheels, pose0, t_s, robot, settings):
        kin = body_kinematics(robot)
        values = np.array([outcome.values[k] for k in kin.param_names])
        point = np.array([outcome.values.get(k, 0.0) for k in POINT_KEYS])
        return _predict(kin, values, point, wheels, pose0, t_s, robot, settings)
