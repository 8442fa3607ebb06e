"""The dynamic slip model: a planar rigid body driven by the measured wheel speeds (encoders in, forces out).

State ``y = [X, Y, yaw, u, v, r]``: position of the geometric centre (world, m), heading (rad), body-frame
velocity (forward ``u``, left ``v``, m/s) and yaw rate (rad/s). Inputs: the four wheel speeds
``omega_i`` (rad/s) from the wheel log. Per wheel ``i`` at ``(a_i, b_i)`` with its static load ``N_i``:

* contact velocity ``v_x = u - r b_i``, ``v_y = v + r a_i``; rolling speed ``w = r_e omega_i``;
* longitudinal slip ``kappa = (w - v_x) / V`` and lateral slip ``s_y = -v_y / V`` on the reference speed
  ``V = sqrt(max(w^2, v_x^2) + v_0^2)`` (``v_0`` regularises rest: ``prediction.slip_speed_floor_mps``;
  at low speed the tyres are stiff, ``mu B C N / V``: the RK4 step shrinks there to stay stable,
  :func:`pipeline.models.slip_kernel._rate` and :func:`pipeline.models.rk4.integrate_inputs_limited`);
* Pacejka's magic formula on the combined slip ``s = |(kappa, s_y)|``:
  ``|F| = mu N sin(C atan(B s - E (B s - atan(B s))))`` along the slip vector, so ``|F| <= mu N`` (the
  friction limit; ``C > 1`` gives the peak and the fall beyond it of a spinning tyre, ``E`` how flat
  the peak is);
* rolling resistance ``-f N tanh(v_x / v_rr)`` along the wheel.

Newton-Euler in body axes: ``du/dt = Fx/m + r v``, ``dv/dt = Fy/m - r u``, ``dr/dt = Mz/I_z``.
Static loads from the weight and the centre of mass as in the paper's model. Integrated by the
shared compiled RK4 (:func:`pipeline.models.rk4.integrate_inputs_limited`; the compiled right-hand
side: :mod:`pipeline.models.slip_kernel`).

Fitted per robot/surface on all its drives jointly (``scipy.optimize.least_squares``): ``mu``, ``B``,
``C``, ``E``, ``r_e``, ``f`` and the tracked point's place on the body (per marker kind: the most
common marker's place, every other marker's deviation from it), with each drive's initial heading
(a rotation of its simulated path about the start point: the model is invariant under it, so those
derivatives are exact and cost no simulation) and each video drive's calibration scale error (a
Gaussian prior of the width its calibration reports) and each estimated sync's clock shift (``clock_shift_s``:
the path compared at ``t + dt``, to first order, with a Gaussian prior of the width ``sync.json`` reports:
a clock error and a soft tyre both make the body lag the wheels). A drive's tape-measured marker place (drive.yaml
``marker.body_xy_m``) is a Gaussian prior on its marker's place (``marker_measured``; a
``marker_place_disagrees`` warning beyond :data:`pipeline.models.slip_checks.MARKER_PLACE_SIGMAS`; a fitted clock
shift beyond the sync's uncertainty, ``clock_shift_disagrees``). Gaussian priors (:data:`PRIORS`) keep the
point near the centre and the tyre shape ``C, E`` near Pacejka's typical values. Residual: the
distance between the modelled and the tracked point at every tracked sample. The cost has several
local minima (the lab floor's drives hardly saturate the tyres, so ``mu`` is weakly identified): a
deterministic multi-start (:data:`START_TYRES`, chosen a priori from the robot's configured
friction, never from a drive) runs each start :data:`START_NFEV` evaluations, continues the best
one, and records every start's cost. The optimiser moves in :mod:`pipeline.models.slip_space`'s
coordinates (``log(mu B C)``, ``log mu``, ...; results in the physical names). A fit that fails or a
simulation that diverges is reported in the outcome, never raised. A mecanum robot's rollers do not
drive straight ahead: the model does not apply (``kinematics: mecanum``).
"""
from __future__ import annotations

from dataclasses import replace
from typing import Mapping, Sequence

import numpy as np
import pandas as pd
from scipy.optimize import least_squares

from pipeline.checks import checks_json
from pipeline.errors import PipelineError
from pipeline.models.base import (DriveData, FitOutcome, Model, Pose, Settings, WheelLog, combine_measurements,
                                  path_frame, rotate_about)
from pipeline.models import slip_space as space
from pipeline.models.slip_checks import clock_shift_checks, marker_place_checks
from pipeline.models.rk4 import check_grid
from pipeline.models.slip_kernel import (_A, _B, _BY, _C, _E, _F, _INV_IZ, _INV_M, _MU, _N, _RE, _V0, N_P,
                                         N_STATE, N_TANGENT, ROLLING_SPEED_MPS, _integrate_batch,
                                         _integrate_tangent)

G_MPS2 = 9.80665
#: fitted parameters, their units, start values (or None: from the robot) and bounds
PARAM_NAMES = ("mu", "pacejka_B", "pacejka_C", "pacejka_E", "effective_radius_m", "rolling_resistance",
               "point_x_m", "point_y_m")
UNITS = {"mu": "", "pacejka_B": "", "pacejka_C": "", "pacejka_E": "", "effective_radius_m": "m",
         "rolling_resistance": "", "point_x_m": "m", "point_y_m": "m"}
#: the tyre law (written into the fit's outcome)
TYRE_LAW = "Pacejka on the combined slip: |F| = mu N sin(C atan(B s - E (B s - atan(B s))))"
#: a prior's residual is PRIOR_NOISE_M (value - centre) / width: the prior weighs as one tracked sample
#: (position noise ~2 mm) that is one width off
PRIOR_NOISE_M = 0.002
#: prior width of a marker's place on the body relative to the most common marker's, m (two marks on
#: one robot's top plate)
MARKER_PRIOR_M = 0.1
#: Gaussian priors name -> (centre, or a function of the robot's configuration; width):
#: * the tracked point's place: a weak prior near the centre (as in the kinematic model), for drives
#:   that do not turn;
#: * the tyre curve's shape ``C`` and curvature ``E``: Pacejka's typical longitudinal values (C 1.9,
#:   E 0.97; the usual tables give C 1.9-2.3 and E 0.97-1 from dry tarmac to ice), widths 0.1 and
#:   0.05. Drives that hardly saturate the tyres do not determine the shape: without these priors
#:   the fit ran to C = 1, E = -1 (its bounds), a curve no tyre has, and predicted worse.
PRIORS = {"point_x_m": (0.0, 0.3), "point_y_m": (0.0, 0.3), "pacejka_C": (1.9, 0.1), "pacejka_E": (0.97, 0.05)}
#: the multi-start's tyre curves (the other parameters start at the nominal radius, f 0.02, the point at
#: the centre): a middling floor (the former single start), a grippy one at the robot's configured
#: friction ``mu_longitudinal`` (``mu`` here is a factor of it) with a sharp peak, a slippery hard one
#: with a stiff tread. A priori, from the robot's configuration only (never from a drive).
START_TYRES = {
    "middling": {"mu": 5 / 7, "pacejka_B": 10.0, "pacejka_C": 1.5, "pacejka_E": 0.0},
    "grippy": {"mu": 1.0, "pacejka_B": 10.0, "pacejka_C": 1.9, "pacejka_E": 0.9},
    "slippery": {"mu": 0.1, "pacejka_B": 40.0, "pacejka_C": 1.9, "pacejka_E": 0.9},
}
#: evaluations each start gets before the best one (lowest cost) is continued
START_NFEV = 5
#: configured friction when the robot names none
DEFAULT_MU = 0.7
#: largest clock shift of a drive, s: the shift is applied to first order (``p + dt dp/dt``), whose
#: error ``a dt^2 / 2`` is 0.6 mm at 0.5 m/s^2 here (the example drives' fitted shifts: <= 16 ms, some
#: of them with a sync uncertainty of 0.2-0.3 s)
MAX_CLOCK_SHIFT_S = 0.05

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


def pack(values: Mapping, geometry: Geometry, settings: Settings) -> np.ndarray:
    p = np.empty(N_P)
    p[_MU], p[_B], p[_C] = values["mu"], values["pacejka_B"], values["pacejka_C"]
    p[_RE], p[_F] = values["effective_radius_m"], values["rolling_resistance"]
    p[_E] = values.get("pacejka_E", 0.0)
    p[_V0] = settings.slip_speed_floor_mps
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


def simulate_tangent(p: np.ndarray, point, wheels: WheelLog, t_s: np.ndarray, start_xy, yaw0: float,
                     v0_mps: float, h_s: float, geometry: Geometry) -> tuple[np.ndarray, np.ndarray]:
    """The marked point's path (n, 3) (x, y, yaw) for one packed parameter vector ``p`` and its exact
    derivatives (N_TANGENT, n, 3) with respect to the physical parameters ``mu, B, C, E, r_e, f``
    (:data:`PARAM_NAMES`' first six; the tangent-linear RK4, the step sizes held as taken).

    ``point``: the tracked point's body-frame place (2,). Non-finite where the run diverged.
    """
    omega = np.ascontiguousarray(wheels.speed_mps / geometry.r_nominal_m)
    y0 = _initial_state(start_xy, point, yaw0, v0_mps)
    t_s, y0 = check_grid(t_s, y0, h_s, N_STATE)
    out = np.empty((t_s.size, N_STATE))
    dout = np.empty((t_s.size, N_STATE, N_TANGENT))
    _integrate_tangent(t_s, y0, float(h_s), np.ascontiguousarray(p, float), np.ascontiguousarray(wheels.t_s, float),
                       omega, out, dout)
    yaw = out[:, 2]
    c, s = np.cos(yaw), np.sin(yaw)
    px, py = point
    path = np.stack([out[:, 0] + c * px - s * py, out[:, 1] + s * px + c * py, yaw], axis=-1)
    dyaw = dout[:, 2, :].T
    dpath = np.stack([dout[:, 0, :].T - (s * px + c * py) * dyaw, dout[:, 1, :].T + (c * px - s * py) * dyaw, dyaw],
                     axis=-1)
    return path, dpath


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
        lo = {"mu": 0.005, "pacejka_B": 1.0, "pacejka_C": 1.0, "pacejka_E": -1.0, "effective_radius_m": 0.8 * r,
              "rolling_resistance": 0.0, "point_x_m": -0.25, "point_y_m": -0.25}
        hi = {"mu": 2.0, "pacejka_B": 200.0, "pacejka_C": 1.99, "pacejka_E": 1.0, "effective_radius_m": 1.2 * r,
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

    def priors(self, robot: Mapping) -> dict[str, tuple[float, float]]:
        """Gaussian priors ``name -> (centre, width)`` of the fitted parameters (:data:`PRIORS`)."""
        return {k: (float(c), float(w)) for k, (c, w) in PRIORS.items()}

    def _fit(self, drives, robot, settings, start):
        from pipeline.models.base import heading_alignment

        geom = Geometry(robot)
        ids = [d.drive_id for d in drives]
        n_p, n_d = len(PARAM_NAMES), len(drives)
        lo, hi = self.bounds(robot)
        starts = {"given": start} if start is not None else self.starts(robot)
        h = settings.slip_max_step_s
        # priors: rows PRIOR_NOISE_M (theta_k - centre) / width
        priors = self.priors(robot)
        prior_idx = np.array([PARAM_NAMES.index(k) for k in priors], int)
        prior_c = np.array([c for c, _ in priors.values()])
        prior_w = np.array([w for _, w in priors.values()])
        # per-drive calibration scale: a nuisance parameter where the calibration reports its uncertainty
        scaled = [j for j, d in enumerate(drives) if d.scale_rel_uncertainty]
        scale_sd = np.array([drives[j].scale_rel_uncertainty for j in scaled], float)
        scale_col = {j: k for k, j in enumerate(scaled)}
        n_s = len(scaled)
        # the tracked point: each marker kind its own place; the point_x/y_m parameters are the place of
        # the marker most drives carry, every other kind a deviation from it (a weak prior)
        kinds = sorted({d.marker for d in drives}, key=lambda k: (-sum(d.marker == k for d in drives), k))
        other_kinds = kinds[1:]
        kind_col = {k: i for i, k in enumerate(other_kinds)}
        n_m = 2 * len(other_kinds)
        # per-drive clock offset: a nuisance where the sync reports its uncertainty (its prior width)
        # (a clock error and a soft tyre both make the body lag the wheels: issue 11, docs/model.md)
        timed = [j for j, d in enumerate(drives) if d.sync_uncertainty_s]
        time_sd = np.array([drives[j].sync_uncertainty_s for j in timed], float)
        time_col = {j: k for k, j in enumerate(timed)}
        n_t = len(timed)
        at_t = n_p + n_d + n_s + n_m
        n_z = at_t + n_t
        # tape-measured places (drive.yaml marker.body_xy_m): a Gaussian prior on the place of each
        # such drive's marker, two rows PRIOR_NOISE_M (place - measured) / uncertainty per drive
        measured = [j for j, d in enumerate(drives) if d.marker_body_xy_m is not None]
        meas_xy = np.array([drives[j].marker_body_xy_m for j in measured], float).reshape(-1, 2)
        meas_sd = np.array([drives[j].marker_body_xy_uncertainty_m for j in measured], float)
        meas_dev = [kind_col.get(drives[j].marker) for j in measured]   # its deviation's index (None: the base)

        def paths0(theta):
            """Heading-0 paths (x, y, yaw) of every drive for theta: list of (1, n, 3)."""
            P = pack(dict(zip(PARAM_NAMES, theta)), geom, settings)[None]
            pts = np.asarray(theta, float)[None, n_p - 2:n_p]
            out = []
            for d in drives:
                tr = d.tracked
                out.append(simulate_batch(P, pts, d.wheels, tr.t_s, (tr.x_m[0], tr.y_m[0]), 0.0, _start_speed(d),
                                          h, geom))
            return out

        def start_point(theta0):
            """theta0, each drive's start heading (its heading-0 path aligned with its early track) and
            the calibration scales at 0."""
            base = paths0(theta0)
            return np.concatenate([theta0, [heading_alignment(d.tracked, p[0, :, 0], p[0, :, 1],
                                                              settings.heading_distance_m)
                                            for d, p in zip(drives, base)], np.zeros(n_s + n_m + n_t)])
        cache = {}

        def split(z):
            return z[:n_p], z[n_p:n_p + n_d], z[n_p + n_d:n_p + n_d + n_s], z[n_p + n_d + n_s:at_t].reshape(-1, 2)

        def timed_path(p, j, d, z):
            """Heading-0 paths ``p`` (nb, n, 3) of drive ``j`` at its clock shifted by its nuisance
            ``dt``: ``p(t + dt) ~ p(t) + dt dp/dt`` (a few ms: the second-order term is ~ a dt^2 / 2)."""
            if j not in time_col:
                return p
            return p + z[at_t + time_col[j]] * np.gradient(p, d.tracked.t_s, axis=1)

        def moved(p, d, dev):
            """Heading-0 paths ``p`` (nb, n, 3) of drive ``d`` for its own marker's place: a point
            ``delta`` off moves by ``(R(yaw(t)) - I) delta`` (the body's motion does not depend on it)."""
            if d.marker not in kind_col:
                return p
            dx, dy = dev[kind_col[d.marker]]
            c_t, s_t = np.cos(p[..., 2]), np.sin(p[..., 2])
            q = p.copy()
            q[..., 0] += (c_t - 1.0) * dx - s_t * dy
            q[..., 1] += s_t * dx + (c_t - 1.0) * dy
            return q

        def moved_tangent(base, dpath, d, dev):
            """The derivatives ``dpath`` (n_phys, n, 3) of drive ``d``'s heading-0 path ``base`` (n, 3)
            for its own marker's place (:func:`moved`: the offset turns with the path's yaw)."""
            if d.marker not in kind_col:
                return dpath
            dx, dy = dev[kind_col[d.marker]]
            c_t, s_t = np.cos(base[:, 2]), np.sin(base[:, 2])
            q = dpath.copy()
            q[..., 0] += (-s_t * dx - c_t * dy) * dpath[..., 2]
            q[..., 1] += (c_t * dx - s_t * dy) * dpath[..., 2]
            return q

        def scale_of(j, sc):
            return 1.0 + (sc[scale_col[j]] if j in scale_col else 0.0)

        def places(theta, dev):
            """The fitted place (n_measured, 2) of each measured drive's marker."""
            base = theta[n_p - 2:n_p]
            return np.array([base + (dev[k] if k is not None else 0.0) for k in meas_dev]).reshape(-1, 2)

        def runs(theta):
            """Every drive's heading-0 path (n, 3) at ``theta`` and its exact derivatives (the tangent-linear
            run), once per point: the optimiser asks for a point's residuals, then (the step taken) for its
            Jacobian there. The tangent run's path is the plain run's, bit for bit, at ~1.7 times its cost,
            so a step taken costs one run instead of two and a step refused 0.7 of a run more."""
            key = theta.tobytes()
            if key not in cache:
                cache.clear()
                P = pack(dict(zip(PARAM_NAMES, theta)), geom, settings)
                cache[key] = [simulate_tangent(P, theta[n_p - 2:n_p], d.wheels, d.tracked.t_s,
                                               (d.tracked.x_m[0], d.tracked.y_m[0]), 0.0, _start_speed(d), h, geom)
                              for d in drives]
            return cache[key]

        def residuals(z):
            theta, yaws, sc, dev = split(z)
            res = []
            for j, (d, (base, _), yaw) in enumerate(zip(drives, runs(theta), yaws)):
                tr = d.tracked
                p = timed_path(moved(base[None], d, dev), j, d, z)
                x, y = rotate_about(p[0, :, 0], p[0, :, 1], tr.x_m[0], tr.y_m[0], yaw)
                g = scale_of(j, sc)
                res += [tr.x_m[0] + g * (x - tr.x_m[0]) - tr.x_m, tr.y_m[0] + g * (y - tr.y_m[0]) - tr.y_m]
            res.append(PRIOR_NOISE_M * (theta[prior_idx] - prior_c) / prior_w)
            res.append(PRIOR_NOISE_M * sc / scale_sd)
            res.append(PRIOR_NOISE_M * dev.ravel() / MARKER_PRIOR_M)
            res.append(PRIOR_NOISE_M * ((places(theta, dev) - meas_xy) / meas_sd[:, None]).ravel())
            res.append(PRIOR_NOISE_M * z[at_t:] / time_sd)
            r = np.concatenate(res)
            return np.where(np.isfinite(r), r, 10.0)   # a diverged run: a large, finite residual

        n_phys = n_p - 2          # the last two parameters: the point's place on the body
        assert n_phys == N_TANGENT

        def jacobian(z):
            theta, yaws, sc, dev = split(z)
            # the physical parameters' derivatives exactly, from the tangent-linear run of every drive
            rows = []
            for j, (d, (base, dpath), yaw) in enumerate(zip(drives, runs(theta), yaws)):
                tr = d.tracked
                p = moved(base[None], d, dev)
                dpath = moved_tangent(base, dpath, d, dev)
                if j in time_col:             # the clock shift, to first order (timed_path) on the derivatives too
                    v = np.gradient(p[0, :, :2], tr.t_s, axis=0)
                    dpath = timed_path(dpath, j, d, z)
                    p = timed_path(p, j, d, z)
                x0, y0 = rotate_about(p[0, :, 0], p[0, :, 1], tr.x_m[0], tr.y_m[0], yaw)
                J = np.zeros((2 * tr.t_s.size, n_z))
                cy, sy = np.cos(yaw), np.sin(yaw)
                dx, dy = dpath[..., 0], dpath[..., 1]
                J[:, :n_phys] = np.concatenate([cy * dx - sy * dy, sy * dx + cy * dy], axis=1).T
                # the point's place, exactly: the body's motion does not depend on where it starts, so
                # the point's heading-0 path moves by (R(yaw(t)) - I) dp, then turns with the drive's yaw
                c_t, s_t = np.cos(p[0, :, 2]), np.sin(p[0, :, 2])
                for k, (dx, dy) in enumerate(((c_t - 1.0, s_t), (-s_t, c_t - 1.0))):
                    J[:, n_phys + k] = np.concatenate([cy * dx - sy * dy, sy * dx + cy * dy])
                    if d.marker in kind_col:   # the marker's deviation moves the point the same way
                        J[:, n_p + n_d + n_s + 2 * kind_col[d.marker] + k] = J[:, n_phys + k]
                # d/dyaw of a rotation about the start: the perpendicular of the offset
                off = np.concatenate([x0 - tr.x_m[0], y0 - tr.y_m[0]])
                J[:, n_p + j] = np.concatenate([-(y0 - tr.y_m[0]), x0 - tr.x_m[0]])
                if j in time_col:             # d/d(clock shift): the path's velocity, turned by the yaw
                    J[:, at_t + time_col[j]] = np.concatenate([cy * v[:, 0] - sy * v[:, 1], sy * v[:, 0] + cy * v[:, 1]])
                J *= scale_of(j, sc)
                if j in scale_col:            # d/dscale: the offset from the start
                    J[:, n_p + n_d + scale_col[j]] = off
                rows.append(J)
            prior = np.zeros((prior_idx.size + n_s + n_m + 2 * len(measured) + n_t, n_z))
            prior[np.arange(prior_idx.size), prior_idx] = PRIOR_NOISE_M / prior_w
            prior[prior_idx.size + np.arange(n_s), n_p + n_d + np.arange(n_s)] = PRIOR_NOISE_M / scale_sd
            prior[prior_idx.size + n_s + np.arange(n_m), n_p + n_d + n_s + np.arange(n_m)] = \
                PRIOR_NOISE_M / MARKER_PRIOR_M
            for i, (k, sd) in enumerate(zip(meas_dev, meas_sd)):
                for a in range(2):
                    row = prior_idx.size + n_s + n_m + 2 * i + a
                    prior[row, n_p - 2 + a] = PRIOR_NOISE_M / sd
                    if k is not None:
                        prior[row, n_p + n_d + n_s + 2 * k + a] = PRIOR_NOISE_M / sd
            r0 = prior_idx.size + n_s + n_m + 2 * len(measured)
            prior[r0 + np.arange(n_t), at_t + np.arange(n_t)] = PRIOR_NOISE_M / time_sd
            rows.append(prior)
            J = np.vstack(rows)
            return np.where(np.isfinite(J), J, 0.0)

        # the optimiser moves in the fit's coordinates (slip_space: log(mu B C), log mu, C, ...), the model
        # in the physical ones, to a tolerance judged against the noise (slip_space.cost_tolerance)
        inf = np.r_[np.full(n_d + n_s + n_m, np.inf), np.full(n_t, MAX_CLOCK_SHIFT_S)]
        qlo, qhi = space.fit_bounds(lo, hi)
        bounds = (np.r_[qlo, -inf], np.r_[qhi, inf])
        ftol = space.cost_tolerance(2 * sum(d.tracked.t_s.size for d in drives))

        def solve(z0, max_nfev):
            return least_squares(lambda q: residuals(space.from_fit(q)), z0, x_scale="jac", ftol=ftol, bounds=bounds,
                                 jac=lambda q: space.fit_columns(jacobian(space.from_fit(q)), q), max_nfev=max_nfev)

        # deterministic multi-start: every start a few evaluations, then the best one to convergence
        def measured_start(theta0):
            """theta0 with the point at the mean measured place of the base marker, and the
            deviations at the other kinds' mean measured places (where measured)."""
            theta0 = theta0.copy()
            by_kind = {}
            for xy, k in zip(meas_xy, meas_dev):
                by_kind.setdefault(k, []).append(xy)
            if None in by_kind:
                theta0[n_p - 2:n_p] = np.mean(by_kind[None], axis=0)
            z0 = start_point(np.clip(theta0, lo, hi))
            for k, xys in by_kind.items():
                if k is not None:
                    at = n_p + n_d + n_s + 2 * k
                    z0[at:at + 2] = np.mean(xys, axis=0) - z0[n_p - 2:n_p]
            return z0

        tried, nfev = [], 0
        for name, st in starts.items():
            theta0 = np.clip(np.array([st.get(k, 0.0) for k in PARAM_NAMES], float), lo, hi)
            z0 = start_point(theta0) if start is not None or not measured else measured_start(theta0)
            z0 = np.clip(space.to_fit(z0), *bounds)
            r = solve(z0, min(START_NFEV, settings.max_nfev) if len(starts) > 1 else settings.max_nfev)
            nfev += r.nfev
            tried.append((float(r.cost) if np.isfinite(r.cost) else np.inf, name, r))
        _, best_start, res = min(tried, key=lambda c: c[0])
        if len(starts) > 1 and res.status == 0:       # its budget used up: continue the best start
            res = solve(res.x, max(settings.max_nfev - nfev, 1))
            nfev += res.nfev
        starts_json = [{"start": name, "cost_m2": c, "nfev": int(r.nfev),
                        "values": {k: float(v) for k, v in zip(PARAM_NAMES, space.from_fit(r.x)[:n_p])}}
                       for c, name, r in tried]
        theta, yaws, sc, dev = split(space.from_fit(res.x))
        final = paths0(theta)
        if not all(np.all(np.isfinite(p)) for p in final):
            return FitOutcome(model=self.name, ok=False, drives=ids,
                              message="the slip model diverges at the fitted parameters")
        n_samples = sum(d.tracked.t_s.size for d in drives)
        J = res.jac
        dof = max(res.fun.size - res.x.size, 1)
        s2 = float(res.fun @ res.fun) / dof
        jtj_pinv = np.linalg.pinv(J.T @ J)      # in the fit's coordinates; the places' block is the same
        se = np.sqrt(np.clip(np.diag(space.physical_covariance(jtj_pinv * s2, res.x)), 0.0, None))[:n_p]
        data_res = res.fun[:2 * n_samples]
        values = {k: float(v) for k, v in zip(PARAM_NAMES, theta)}
        per_drive = {}
        off = 0
        for d in drives:
            n = d.tracked.t_s.size
            dx, dy = data_res[off:off + n], data_res[off + n:off + 2 * n]
            per_drive[d.drive_id] = float(np.sqrt(np.mean(dx ** 2 + dy ** 2)))
            off += 2 * n
        # at or beyond (B: its bounds are not the fit's box, slip_space) a physical bound
        at_bound = [k for k, v, a, b in zip(PARAM_NAMES, theta, lo, hi) if not a < v < b or np.isclose(v, a)
                    or np.isclose(v, b)]
        if np.isclose(space.stiffness(theta), space.stiffness_max(hi)):
            at_bound.append(space.STIFFNESS_NAME)
        fitted_xy = places(theta, dev)
        # each marker place's standard error per axis (the base point's plus its deviation's), in the
        # fit's own weighting, a tracked sample's noise PRIOR_NOISE_M: a place that only tape measures
        # determine has their uncertainty (the residuals' variance would shrink it with the data's fit)
        cov_w = jtj_pinv * PRIOR_NOISE_M ** 2
        place_se = {}
        for k in kinds:
            cols = ([[n_p - 2], [n_p - 1]] if k not in kind_col else
                    [[n_p - 2, n_p + n_d + n_s + 2 * kind_col[k]], [n_p - 1, n_p + n_d + n_s + 2 * kind_col[k] + 1]])
            place_se[k] = [float(np.sqrt(max(cov_w[np.ix_(c, c)].sum(), 0.0))) for c in cols]
        marker_measured = {drives[j].drive_id: {"measured": [float(v) for v in meas_xy[i]],
                                                "uncertainty_m": float(meas_sd[i]),
                                                "fitted": [float(v) for v in fitted_xy[i]],
                                                "sigmas": float(np.hypot(*(fitted_xy[i] - meas_xy[i])) / meas_sd[i])}
                           for i, j in enumerate(measured)}
        clock_shift = {drives[j].drive_id: {"value": float(res.x[at_t + k]), "prior_sd": float(time_sd[k])}
                       for k, j in enumerate(timed)}
        return FitOutcome(
            model=self.name, ok=bool(res.status >= 0), values=values,
            stderr={k: float(v) for k, v in zip(PARAM_NAMES, se)}, units=dict(UNITS), drives=ids,
            n_samples=n_samples, residual_rms_m=float(np.sqrt(np.sum(data_res ** 2) / max(n_samples, 1))),
            message=str(res.message),
            extra={"tyre_law": TYRE_LAW,
                   "priors": {k: {"centre": c, "width": w} for k, (c, w) in priors.items()},
                   "calibration_scale": {drives[j].drive_id: {"value": float(sc[k]), "prior_sd": float(scale_sd[k])}
                                         for k, j in enumerate(scaled)},
                   "clock_shift_s": clock_shift,
                   "marker_measured": marker_measured,
                   "checks": checks_json(marker_place_checks(marker_measured)
                                         + clock_shift_checks(clock_shift, MAX_CLOCK_SHIFT_S)),
                   "marker_points": {k: [values["point_x_m"] + (dev[kind_col[k]][0] if k in kind_col else 0.0),
                                         values["point_y_m"] + (dev[kind_col[k]][1] if k in kind_col else 0.0)]
                                     for k in kinds},
                   "marker_points_stderr": place_se,
                   "residual_rms_m_per_drive": per_drive, "initial_yaw_rad": dict(zip(ids, map(float, yaws))),
                   "speed_floor_mps": settings.slip_speed_floor_mps, "parameters_at_bounds": at_bound,
                   "converged": bool(res.status > 0), "optimizer_status": int(res.status), "nfev": int(nfev),
                   "starts": starts_json, "best_start": best_start, "cost_m2": float(res.cost),
                   "njev": int(res.njev or 0), "rk4_step_s": h})

    def for_drive(self, outcome: FitOutcome, d: DriveData) -> FitOutcome:
        """The outcome with drive ``d``'s marker place as the tracked point.

        Where the fit saw that marker (``marker_points``) and ``d`` has a tape-measured place
        (``marker_body_xy_m``) the fit did not use (``d`` is not one of its drives), both are
        measurements of the same place: their inverse-variance mean per axis (the fit's
        ``marker_points_stderr``, the tape's ``marker_body_xy_uncertainty_m``). Otherwise the fit's
        place of that marker; else the drive's tape; else the fit's most common marker's place."""
        point = (outcome.extra.get("marker_points") or {}).get(d.marker)
        se = (outcome.extra.get("marker_points_stderr") or {}).get(d.marker)
        tape = d.marker_body_xy_m
        if point is not None and tape is not None and se is not None and d.drive_id not in outcome.drives:
            point = [combine_measurements(p, s, t, d.marker_body_xy_uncertainty_m)
                     for p, s, t in zip(point, se, tape)]
        if point is None:
            point = tape
        if point is None:
            return outcome
        return replace(outcome, values={**outcome.values, "point_x_m": float(point[0]), "point_y_m": float(point[1])})

    # --- simulate ----------------------------------------------------------------------------------
    def simulate(self, outcome: FitOutcome, wheels: WheelLog, pose0: Pose, t_s: np.ndarray, robot: Mapping,
                 settings: Settings, v0_mps: float = 0.0) -> pd.DataFrame:
        geom = Geometry(robot)
        vals = outcome.values
        P = pack(vals, geom, settings)[None]
        point = np.array([[vals["point_x_m"], vals["point_y_m"]]])
        t_s = np.asarray(t_s, float)
        p = simulate_batch(P, point, wheels, t_s, (pose0.x_m, pose0.y_m), pose0.yaw_rad, v0_mps,
                           settings.slip_max_step_s, geom)[0]
        return path_frame(t_s, p[:, 0], p[:, 1], p[:, 2])


def rhs_numpy(values: Mapping, robot: Mapping, settings: Settings, t_u: np.ndarray, omega_rads: np.ndarray):
    """The same model as a pure numpy ``rhs(t, y)`` vectorised over the wheels (no numba).

    Written independently of the compiled kernel: the peer for ``scipy.integrate.solve_ivp`` in the
    benchmark and a cross-check in the tests. ``omega_rads``: (n_u, 4) wheel speeds at ``t_u``.
    """
    g = Geometry(robot)
    mu, B, C, E = values["mu"], values["pacejka_B"], values["pacejka_C"], values.get("pacejka_E", 0.0)
    r_e, f = values["effective_radius_m"], values["rolling_resistance"]
    v0 = settings.slip_speed_floor_mps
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
            bs = B * sm
            gain = np.where(sm > 1e-12, mu * n * np.sin(C * np.arctan(bs - E * (bs - np.arctan(bs)))) / sm,
                            mu * n * C * B)
        fx = gain * kx - f * n * np.tanh(vx / ROLLING_SPEED_MPS)
        fy = gain * ky
        c, s = np.cos(y[2]), np.sin(y[2])
        return np.array([c * y[3] - s * y[4], s * y[3] + c * y[4], y[5],
                         fx.sum() / m + y[5] * y[4], fy.sum() / m - y[5] * y[3], np.sum(a * fy - b * fx) / iz])

    return rhs
