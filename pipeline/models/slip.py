"""The dynamic slip model: a planar rigid body driven by the measured wheel speeds (encoders in, forces out).

State ``y = [X, Y, yaw, u, v, r]``: position of the geometric centre (world, m), heading (rad), body-frame
velocity (forward ``u``, left ``v``, m/s) and yaw rate (rad/s). Inputs: the four wheel speeds
``omega_i`` (rad/s) from the wheel log. Per wheel ``i`` at ``(a_i, b_i)`` with its static load ``N_i``:

* contact velocity ``v_x = u - r b_i``, ``v_y = v + r a_i``; rolling speed ``w = r_e omega_i``;
* longitudinal slip ``kappa = (w - v_x) / V`` and lateral slip ``s_y = -v_y / V`` on the reference speed
  ``V = sqrt(max(w^2, v_x^2) + v_0^2)`` (``v_0`` regularises rest: ``prediction.slip_speed_floor_mps``,
  raised where needed so that RK4 stays stable at the configured step, see :func:`stable_floor`);
* a simplified Pacejka law on the combined slip ``s = |(kappa, s_y)|``: ``|F| = mu N sin(C atan(B s))``
  along the slip vector, so ``|F| <= mu N`` (the friction limit; ``C > 1`` gives the peak and the fall
  beyond it of a spinning tyre);
* rolling resistance ``-f N tanh(v_x / v_rr)`` along the wheel.

Newton-Euler in body axes: ``du/dt = Fx/m + r v``, ``dv/dt = Fy/m - r u``, ``dr/dt = Mz/I_z``.
Static loads from the weight and the centre of mass as in the paper's model. Integrated by the
shared compiled RK4 (:func:`pipeline.models.rk4.integrate_inputs`).

Fitted per robot/surface on all its drives jointly (``scipy.optimize.least_squares``): ``mu``, ``B``,
``C``, ``r_e``, ``f`` and the tracked point's place on the body, with each drive's initial heading
(a rotation of its simulated path about the start point: the model is invariant under it, so those
derivatives are exact and cost no simulation). Residual: the distance between the modelled and the
tracked point at every tracked sample. The cost has several local minima (the lab floor's drives hardly
saturate the tyres, so ``mu`` is weakly identified): a deterministic multi-start (:data:`START_TYRES`,
chosen a priori from the robot's configured friction, never from a drive) runs each start
:data:`START_NFEV` evaluations, continues the best one, and records every start's cost. A fit that fails or a simulation that diverges is reported in
the outcome, never raised. A mecanum robot's rollers do not drive straight ahead: the model does not
apply (``kinematics: mecanum``).
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
import pandas as pd
from numba import njit
from scipy.optimize import least_squares

from pipeline.errors import PipelineError
from pipeline.models.base import (DriveData, FitOutcome, Model, Pose, Settings, WheelLog, path_frame,
                                  rotate_about)
from pipeline.models.rk4 import _JIT, STABILITY_HK, check_grid, integrate_inputs

G_MPS2 = 9.80665
#: fitted parameters, their units, start values (or None: from the robot) and bounds
PARAM_NAMES = ("mu", "pacejka_B", "pacejka_C", "effective_radius_m", "rolling_resistance", "point_x_m",
               "point_y_m")
UNITS = {"mu": "", "pacejka_B": "", "pacejka_C": "", "effective_radius_m": "m", "rolling_resistance": "",
         "point_x_m": "m", "point_y_m": "m"}
#: speed scale of the rolling resistance's sign, m/s
ROLLING_SPEED_MPS = 0.02
#: weak prior on the tracked point's place (as in the kinematic model), m
POINT_PRIOR_M = 0.3
POINT_PRIOR_WEIGHT_M = 0.002
#: the multi-start's tyre curves (the other parameters start at the nominal radius, f 0.02, the point at
#: the centre): a middling floor (the former single start), a grippy one at the robot's configured
#: friction ``mu_longitudinal`` (``mu`` here is a factor of it) with a sharp peak, a slippery hard one
#: with a stiff tread. A priori, from the robot's configuration only (never from a drive).
START_TYRES = {
    "middling": {"mu": 5 / 7, "pacejka_B": 10.0, "pacejka_C": 1.5},
    "grippy": {"mu": 1.0, "pacejka_B": 10.0, "pacejka_C": 1.9},
    "slippery": {"mu": 0.1, "pacejka_B": 40.0, "pacejka_C": 1.9},
}
#: evaluations each start gets before the best one (lowest cost) is continued
START_NFEV = 5
#: configured friction when the robot names none
DEFAULT_MU = 0.7
#: relative finite-difference step of the Jacobian
FD_REL_STEP = 1e-5

# packed parameter vector of the kernel
_MU, _B, _C, _RE, _F, _V0, _INV_M, _INV_IZ = range(8)
_A, _BY, _N = 8, 12, 16
N_P = 20
N_STATE = 6


@njit(**_JIT)
def _rhs(t, y, u, p, dy):
    """dy/dt of the slip model; ``u`` = the four wheel speeds (rad/s), FL FR RL RR."""
    yaw, uu, vv, rr = y[2], y[3], y[4], y[5]
    c = np.cos(yaw)
    s = np.sin(yaw)
    fx = 0.0
    fy = 0.0
    mz = 0.0
    v0sq = p[_V0] * p[_V0]
    for i in range(4):
        a = p[_A + i]
        b = p[_BY + i]
        n = p[_N + i]
        vx = uu - rr * b
        vy = vv + rr * a
        w = p[_RE] * u[i]
        vref = np.sqrt(max(w * w, vx * vx) + v0sq)
        kx = (w - vx) / vref
        ky = -vy / vref
        sm = np.sqrt(kx * kx + ky * ky)
        if sm > 1e-12:
            f = p[_MU] * n * np.sin(p[_C] * np.arctan(p[_B] * sm)) / sm
        else:
            f = p[_MU] * n * p[_C] * p[_B]
        wx = f * kx - p[_F] * n * np.tanh(vx / ROLLING_SPEED_MPS)
        wy = f * ky
        fx += wx
        fy += wy
        mz += a * wy - b * wx
    dy[0] = c * uu - s * vv
    dy[1] = s * uu + c * vv
    dy[2] = rr
    dy[3] = fx * p[_INV_M] + rr * vv
    dy[4] = fy * p[_INV_M] - rr * uu
    dy[5] = mz * p[_INV_IZ]


@njit(**_JIT)
def _integrate_batch(t_out, Y0, h_max, P, t_u, U, out):
    """:func:`pipeline.models.rk4.integrate_inputs` bound to :func:`_rhs`, for the parameter sets
    ``P`` (nb, N_P) from the initial states ``Y0`` (nb, 6) into ``out`` (nb, n_out, 6). The rhs is a
    global here, not an argument: numba's on-disk cache misses on a function-typed argument (every
    process compiled the loop again, ~5 s a job)."""
    for b in range(P.shape[0]):
        integrate_inputs(_rhs, t_out, Y0[b], h_max, P[b], t_u, U, out[b])


class Geometry:
    """Mass, yaw inertia, contact points and static loads of a robot (config ``robots:`` entry)."""

    def __init__(self, robot: Mapping):
        try:
            weight = float(robot["weight_N"])
            L, T = float(robot["wheelbase_m"]), float(robot["track_m"])
            body_l, body_w = float(robot["body_length_m"]), float(robot["body_width_m"])
            self.r_nominal_m = float(robot["wheel_radius_m"])
        except KeyError as exc:
            raise PipelineError(f"missing robot parameter {exc.args[0]!r} for the slip model",
                                key=f"robot.{exc.args[0]}") from None
        xc, yc = float(robot.get("com_x_m", 0.0)), float(robot.get("com_y_m", 0.0))
        self.mass_kg = weight / G_MPS2
        self.yaw_inertia_kgm2 = float(robot.get("yaw_inertia_kgm2") or self.mass_kg * (body_l ** 2 + body_w ** 2) / 12)
        sx = np.array([1.0, 1.0, -1.0, -1.0])
        sy = np.array([1.0, -1.0, 1.0, -1.0])
        # contact points about the centre of mass; the reference point is the geometric centre
        # (the same when the CoM is centred, the default)
        self.a_m = sx * L / 2 - xc
        self.b_m = sy * T / 2 - yc
        self.normal_N = weight * (0.5 + sx * xc / L) * (0.5 + sy * yc / T)

    def stiffness_coef(self) -> float:
        """``G/m + sum N_i (a_i^2 + b_i^2) / I_z`` (1/s^2 per unit of force slope per load, see stable_floor)."""
        return float(np.sum(self.normal_N) / self.mass_kg
                     + np.sum(self.normal_N * (self.a_m ** 2 + self.b_m ** 2)) / self.yaw_inertia_kgm2)


def stable_floor(mu: float, B: float, C: float, geometry: Geometry, h_s: float, requested_mps: float) -> float:
    """The reference-speed floor ``v_0``: at least ``requested_mps``, and large enough that the tyre
    forces' largest slope at rest, ``mu B C N / v_0`` per wheel, keeps ``h k <= STABILITY_HK`` for the
    body's translation and yaw together (a Gershgorin bound, as in the paper model's friction)."""
    return max(float(requested_mps), mu * B * C * geometry.stiffness_coef() * h_s / STABILITY_HK)


def pack(values: Mapping, geometry: Geometry, settings: Settings) -> np.ndarray:
    p = np.empty(N_P)
    p[_MU], p[_B], p[_C] = values["mu"], values["pacejka_B"], values["pacejka_C"]
    p[_RE], p[_F] = values["effective_radius_m"], values["rolling_resistance"]
    p[_V0] = stable_floor(p[_MU], p[_B], p[_C], geometry, settings.rk4_step_s, settings.slip_speed_floor_mps)
    p[_INV_M], p[_INV_IZ] = 1.0 / geometry.mass_kg, 1.0 / geometry.yaw_inertia_kgm2
    p[_A:_A + 4], p[_BY:_BY + 4], p[_N:_N + 4] = geometry.a_m, geometry.b_m, geometry.normal_N
    return p


def _initial_state(start_xy, point, yaw0, v0_mps) -> np.ndarray:
    c, s = np.cos(yaw0), np.sin(yaw0)
    px, py = point
    return np.array([start_xy[0] - (c * px - s * py), start_xy[1] - (s * px + c * py), yaw0, v0_mps, 0.0, 0.0])


def simulate_batch(P: np.ndarray, point: np.ndarray, wheels: WheelLog, t_s: np.ndarray, start_xy, yaw0: float,
                   v0_mps: float, h_s: float, geometry: Geometry) -> np.ndarray:
    """The marked point's path for a batch of packed parameter vectors, shape (nb, n, 3) (x, y, yaw).

    ``point``: (nb, 2) body-frame place of the tracked point per set. Non-finite where a run diverged.
    """
    omega = np.ascontiguousarray(wheels.speed_mps / geometry.r_nominal_m)
    nb = P.shape[0]
    # the initial state depends on the point only through the body's start
    Y0 = np.array([_initial_state(start_xy, point[b], yaw0, v0_mps) for b in range(nb)])
    t_s, _ = check_grid(t_s, Y0[0], h_s, N_STATE)
    if not np.all(np.isfinite(Y0)):
        raise PipelineError("initial state must be finite numbers")
    out = np.empty((nb, t_s.size, N_STATE))
    _integrate_batch(t_s, Y0, float(h_s), np.ascontiguousarray(P, float), np.ascontiguousarray(wheels.t_s, float),
                     omega, out)
    yaw = out[:, :, 2]
    c, s = np.cos(yaw), np.sin(yaw)
    px, py = point[:, 0:1], point[:, 1:2]
    return np.stack([out[:, :, 0] + c * px - s * py, out[:, :, 1] + s * px + c * py, yaw], axis=-1)


def _start_speed(d: DriveData) -> float:
    """Forward speed at the first tracked sample: 0 when the drive starts at rest."""
    v = float(d.tracked.v_mps[0])
    return 0.0 if v < 0.02 else v


class Slip(Model):
    """The dynamic slip model (see the module docstring)."""

    name = "slip"

    def applies(self, robot: Mapping) -> str | None:
        if str(robot.get("kinematics", "skid_steer")) == "mecanum":
            return ("kinematics: mecanum -- the rollers do not drive straight ahead; the slip model is a "
                    "skid-steer model")
        return None

    def starts(self, robot: Mapping) -> dict[str, dict]:
        """The multi-start's start points (:data:`START_TYRES`), from the robot's configuration alone."""
        mu_cfg = float(robot.get("mu_longitudinal") or DEFAULT_MU)
        rest = {"effective_radius_m": float(robot["wheel_radius_m"]), "rolling_resistance": 0.02,
                "point_x_m": 0.0, "point_y_m": 0.0}
        return {name: {**tyre, "mu": tyre["mu"] * mu_cfg, **rest} for name, tyre in START_TYRES.items()}

    def start(self, robot: Mapping) -> dict:
        """The first start point (a single-start fit's default)."""
        return next(iter(self.starts(robot).values()))

    def bounds(self, robot: Mapping) -> tuple[np.ndarray, np.ndarray]:
        r = float(robot["wheel_radius_m"])
        lo = {"mu": 0.005, "pacejka_B": 1.0, "pacejka_C": 1.0, "effective_radius_m": 0.8 * r,
              "rolling_resistance": 0.0, "point_x_m": -0.25, "point_y_m": -0.25}
        hi = {"mu": 2.0, "pacejka_B": 200.0, "pacejka_C": 1.99, "effective_radius_m": 1.2 * r,
              "rolling_resistance": 0.3, "point_x_m": 0.25, "point_y_m": 0.25}
        return np.array([lo[k] for k in PARAM_NAMES]), np.array([hi[k] for k in PARAM_NAMES])

    # --- fit ---------------------------------------------------------------------------------------
    def fit(self, drives: Sequence[DriveData], robot: Mapping, settings: Settings,
            start: Mapping | None = None) -> FitOutcome:
        ids = [d.drive_id for d in drives]
        why = self.applies(robot)
        if why is not None:
            return FitOutcome(model=self.name, ok=False, drives=ids, message=f"does not apply: {why}")
        try:
            return self._fit(drives, robot, settings, start)
        except (PipelineError, ValueError, np.linalg.LinAlgError, FloatingPointError) as exc:
            msg = exc.describe() if isinstance(exc, PipelineError) else str(exc)
            return FitOutcome(model=self.name, ok=False, drives=ids, message=f"the slip fit failed: {msg}")

    def _fit(self, drives, robot, settings, start):
        from pipeline.models.base import heading_alignment

        geom = Geometry(robot)
        ids = [d.drive_id for d in drives]
        n_p = len(PARAM_NAMES)
        lo, hi = self.bounds(robot)
        # work in scaled coordinates z = theta / scale (the parameters differ by orders of magnitude)
        starts = {"given": start} if start is not None else self.starts(robot)
        h = settings.rk4_step_s

        def paths0(theta, extra=None):
            """Heading-0 paths (x, y, yaw) of every drive for theta and its perturbations, or for the
            perturbations alone (``theta`` None): list of (nb, n, 3)."""
            thetas = ([] if theta is None else [theta]) + ([] if extra is None else list(extra))
            vals = [dict(zip(PARAM_NAMES, th)) for th in thetas]
            P = np.array([pack(v, geom, settings) for v in vals])
            pts = np.array([[v["point_x_m"], v["point_y_m"]] for v in vals])
            out = []
            for d in drives:
                tr = d.tracked
                out.append(simulate_batch(P, pts, d.wheels, tr.t_s, (tr.x_m[0], tr.y_m[0]), 0.0, _start_speed(d),
                                          h, geom))
            return out

        # start headings: align each drive's heading-0 path with its early tracked path
        def start_point(theta0):
            """theta0 and each drive's start heading: its heading-0 path aligned with its early track."""
            base = paths0(theta0)
            return np.concatenate([theta0, [heading_alignment(d.tracked, p[0, :, 0], p[0, :, 1],
                                                              settings.heading_distance_m)
                                            for d, p in zip(drives, base)]])
        cache = {}

        def residuals(z):
            key = z.tobytes()
            if key not in cache:
                theta, yaws = z[:n_p], z[n_p:]
                cache.clear()
                cache[key] = (theta, yaws, paths0(theta))
            theta, yaws, pp = cache[key]
            res = []
            for d, p, yaw in zip(drives, pp, yaws):
                tr = d.tracked
                x, y = rotate_about(p[0, :, 0], p[0, :, 1], tr.x_m[0], tr.y_m[0], yaw)
                res += [x - tr.x_m, y - tr.y_m]
            res.append(theta[-2:] / POINT_PRIOR_M * POINT_PRIOR_WEIGHT_M)
            r = np.concatenate(res)
            return np.where(np.isfinite(r), r, 10.0)   # a diverged run: a large, finite residual

        n_phys = n_p - 2          # the last two parameters: the point's place on the body

        def jacobian(z):
            theta, yaws = z[:n_p], z[n_p:]
            steps = FD_REL_STEP * np.maximum(np.abs(theta), 1e-2)
            steps = np.where(theta + steps > hi, -steps, steps)
            # forward differences of the physical parameters only, from the base run the residuals
            # just made at z (least_squares evaluates them first)
            pert = [theta + np.eye(n_p)[k] * steps[k] for k in range(n_phys)]
            hit = cache.get(z.tobytes())
            base = hit[2] if hit is not None else paths0(theta)
            pp = [np.concatenate([b[:1], q]) for b, q in zip(base, paths0(None, pert))]
            rows = []
            n_d = len(drives)
            for j, (d, p, yaw) in enumerate(zip(drives, pp, yaws)):
                tr = d.tracked
                x0, y0 = rotate_about(p[0, :, 0], p[0, :, 1], tr.x_m[0], tr.y_m[0], yaw)
                J = np.zeros((2 * tr.t_s.size, n_p + n_d))
                for k in range(n_phys):
                    xk, yk = rotate_about(p[k + 1, :, 0], p[k + 1, :, 1], tr.x_m[0], tr.y_m[0], yaw)
                    J[:, k] = np.concatenate([xk - x0, yk - y0]) / steps[k]
                # the point's place, exactly: the body's motion does not depend on where it starts, so
                # the point's heading-0 path moves by (R(yaw(t)) - I) dp, then turns with the drive's yaw
                c_t, s_t = np.cos(p[0, :, 2]), np.sin(p[0, :, 2])
                cy, sy = np.cos(yaw), np.sin(yaw)
                for k, (dx, dy) in enumerate(((c_t - 1.0, s_t), (-s_t, c_t - 1.0))):
                    J[:, n_phys + k] = np.concatenate([cy * dx - sy * dy, sy * dx + cy * dy])
                # d/dyaw of a rotation about the start: the perpendicular of the offset
                J[:, n_p + j] = np.concatenate([-(y0 - tr.y_m[0]), x0 - tr.x_m[0]])
                rows.append(J)
            prior = np.zeros((2, n_p + n_d))
            prior[0, n_p - 2] = prior[1, n_p - 1] = POINT_PRIOR_WEIGHT_M / POINT_PRIOR_M
            rows.append(prior)
            J = np.vstack(rows)
            return np.where(np.isfinite(J), J, 0.0)

        big = np.full(len(drives), np.inf)

        def solve(z0, max_nfev):
            return least_squares(residuals, z0, jac=jacobian, bounds=(np.r_[lo, -big], np.r_[hi, big]),
                                 x_scale="jac", max_nfev=max_nfev)

        # deterministic multi-start: every start a few evaluations, then the best one to convergence
        tried, nfev = [], 0
        for name, st in starts.items():
            z0 = start_point(np.clip(np.array([st[k] for k in PARAM_NAMES], float), lo, hi))
            r = solve(z0, min(START_NFEV, settings.max_nfev) if len(starts) > 1 else settings.max_nfev)
            nfev += r.nfev
            tried.append((float(r.cost) if np.isfinite(r.cost) else np.inf, name, r))
        _, best_start, res = min(tried, key=lambda c: c[0])
        if len(starts) > 1 and res.status == 0:       # its budget used up: continue the best start
            res = solve(res.x, max(settings.max_nfev - nfev, 1))
            nfev += res.nfev
        starts_json = [{"start": name, "cost_m2": c, "nfev": int(r.nfev),
                        "values": {k: float(v) for k, v in zip(PARAM_NAMES, r.x[:n_p])}} for c, name, r in tried]
        theta, yaws = res.x[:n_p], res.x[n_p:]
        final = paths0(theta)
        if not all(np.all(np.isfinite(p)) for p in final):
            return FitOutcome(model=self.name, ok=False, drives=ids,
                              message="the slip model diverges at the fitted parameters")
        n_samples = sum(d.tracked.t_s.size for d in drives)
        J = res.jac
        dof = max(res.fun.size - res.x.size, 1)
        s2 = float(res.fun @ res.fun) / dof
        cov = np.linalg.pinv(J.T @ J) * s2
        se = np.sqrt(np.clip(np.diag(cov), 0.0, None))[:n_p]
        data_res = res.fun[:-2]
        values = {k: float(v) for k, v in zip(PARAM_NAMES, theta)}
        per_drive = {}
        off = 0
        for d in drives:
            n = d.tracked.t_s.size
            dx, dy = data_res[off:off + n], data_res[off + n:off + 2 * n]
            per_drive[d.drive_id] = float(np.sqrt(np.mean(dx ** 2 + dy ** 2)))
            off += 2 * n
        floor = stable_floor(values["mu"], values["pacejka_B"], values["pacejka_C"], geom, h,
                             settings.slip_speed_floor_mps)
        at_bound = [k for k, v, a, b in zip(PARAM_NAMES, theta, lo, hi) if np.isclose(v, a) or np.isclose(v, b)]
        return FitOutcome(
            model=self.name, ok=bool(res.status >= 0), values=values,
            stderr={k: float(v) for k, v in zip(PARAM_NAMES, se)}, units=dict(UNITS), drives=ids,
            n_samples=n_samples, residual_rms_m=float(np.sqrt(np.sum(data_res ** 2) / max(n_samples, 1))),
            message=str(res.message),
            extra={"tyre_law": "simplified Pacejka on the combined slip: |F| = mu N sin(C atan(B s))",
                   "residual_rms_m_per_drive": per_drive, "initial_yaw_rad": dict(zip(ids, map(float, yaws))),
                   "speed_floor_effective_mps": floor, "parameters_at_bounds": at_bound,
                   "converged": bool(res.status > 0), "optimizer_status": int(res.status), "nfev": int(nfev), "starts": starts_json, "best_start": best_start,
                   "cost_m2": float(res.cost),
                   "njev": int(res.njev or 0),
                   "rk4_step_s": h})

    # --- simulate ----------------------------------------------------------------------------------
    def simulate(self, outcome: FitOutcome, wheels: WheelLog, pose0: Pose, t_s: np.ndarray, robot: Mapping,
                 settings: Settings, v0_mps: float = 0.0) -> pd.DataFrame:
        geom = Geometry(robot)
        vals = outcome.values
        P = pack(vals, geom, settings)[None]
        point = np.array([[vals["point_x_m"], vals["point_y_m"]]])
        t_s = np.asarray(t_s, float)
        p = simulate_batch(P, point, wheels, t_s, (pose0.x_m, pose0.y_m), pose0.yaw_rad, v0_mps,
                           settings.rk4_step_s, geom)[0]
        return path_frame(t_s, p[:, 0], p[:, 1], p[:, 2])


def rhs_numpy(values: Mapping, robot: Mapping, settings: Settings, t_u: np.ndarray, omega_rads: np.ndarray):
    """The same model as a pure numpy ``rhs(t, y)`` vectorised over the wheels (no numba).

    Written independently of the compiled kernel: the peer for ``scipy.integrate.solve_ivp`` in the
    benchmark and a cross-check in the tests. ``omega_rads``: (n_u, 4) wheel speeds at ``t_u``.
    """
    g = Geometry(robot)
    mu, B, C = values["mu"], values["pacejka_B"], values["pacejka_C"]
    r_e, f = values["effective_radius_m"], values["rolling_resistance"]
    v0 = stable_floor(mu, B, C, g, settings.rk4_step_s, settings.slip_speed_floor_mps)
    a, b, n = g.a_m, g.b_m, g.normal_N
    m, iz = g.mass_kg, g.yaw_inertia_kgm2

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        w = r_e * np.array([np.interp(t, t_u, omega_rads[:, i]) for i in range(4)])
        vx = y[3] - y[5] * b
        vy = y[4] + y[5] * a
        vref = np.sqrt(np.maximum(w * w, vx * vx) + v0 * v0)
        kx, ky = (w - vx) / vref, -vy / vref
        sm = np.hypot(kx, ky)
        with np.errstate(invalid="ignore", divide="ignore"):
            gain = np.where(sm > 1e-12, mu * n * np.sin(C * np.arctan(B * sm)) / sm, mu * n * C * B)
        fx = gain * kx - f * n * np.tanh(vx / ROLLING_SPEED_MPS)
        fy = gain * ky
        c, s = np.cos(y[2]), np.sin(y[2])
        return np.array([c * y[3] - s * y[4], s * y[3] + c * y[4], y[5],
                         fx.sum() / m + y[5] * y[4], fy.sum() / m - y[5] * y[3], np.sum(a * fy - b * fx) / iz])

    return rhs
