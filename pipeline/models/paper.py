"""The paper's planar rigid-body model of a four-wheeled skid-steer platform, on the shared RK4 integrator.

Jaskot & Posiadała (2021), eqs. (1)-(9). State ``y = [X, Y, beta, vX, vY, omega]`` (world frame:
position of the reference point C in m, heading in rad, velocity in m/s, yaw rate in rad/s).
Body axes: x forward, y left. Wheels, in this order everywhere: FL, FR, RL, RR at
``(+-wheelbase/2, +-track/2)`` relative to the geometric centre, shifted by the CoM offset.

Per wheel ``i`` with normal load ``N_i`` and contact-point velocity ``(v_w, v_p)`` in body axes:

* active force (eq. 4): ``F_c = clip(M_n / r_k, -mu_w N, +mu_w N)`` -- the torque is transmitted by
  longitudinal friction up to its limit ``mu_w N`` (the ``T_w`` of eq. 5); beyond it the wheel slips;
* motion resistance (eq. 6): ``F_o = -f N sign(v_w)``;
* transverse friction (eq. 5): ``T_p = -mu_p N sign(v_p)``.

``sign()`` is a stick-slip rule (see :data:`SIGN_STABILITY_HK` and ``docs/model.md``): a saturated linear
regularisation ``clip(S (1 - |v|/eps)+ - c N v/eps, -c N, +c N)``, where ``S`` is the *static* share
that cancels the applied (actuator) force while the contact is stuck. Hence a robot at rest with zero
torque or a torque below the resistance stays exactly at rest, and the resistance never reverses a
velocity within an RK4 step. The forces are summed in body axes and rotated to the world frame
(eqs. 7-9; the moment ``sum a_i F_y,i - b_i F_x,i`` equals the world-frame ``s_X W_Y - s_Y W_X``).

The hot path (RHS + integration loop, single run and batch of parameter sets) is compiled with
numba (``cache=True``); :func:`rhs_numpy` is an independent, vectorised numpy RHS of the same model
(the peer for ``scipy.integrate.solve_ivp`` and a cross-check in the tests).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np
from numba import njit

from pipeline.errors import PipelineError
from pipeline.models.rk4 import (_A10, _A21, _A32, _B0, _B1, _B2, _B3, _C1, _JIT, _RESYNC_STEPS,
                                 RK4_A, RK4_B, RK4_C, RK4_N_STAGES, _cos_sin_near, _fma,
                                 _substeps, integrate_rk4, rk4_step)

#: largest ``h k`` of the linear band of ``sign()`` (stiffness ``k``, 1/s, at the fixed step ``h``):
#: RK4's amplification factor is then >= 1/3 > 0, so the friction never reverses a velocity within a
#: step. The paper model's own constant, not :data:`pipeline.models.rk4.STABILITY_HK` (the slip
#: model's step rule, 2.5 since da31204): it sets this model's regularisation ``eps`` and so its
#: fitted figures, which a change of another model's integration must not move.
SIGN_STABILITY_HK = 2.0

#: standard gravity, m/s^2 (weight G in N -> mass G / g)
G_ACCEL_MPS2 = 9.80665
#: wheel order of every per-wheel array
WHEELS = ("FL", "FR", "RL", "RR")
#: True for the wheels driven by the left-side torque
LEFT_SIDE = (True, False, True, False)

# layout of the packed parameter vector used by the compiled kernels: the base parameters, then
# derived constants (reciprocals, per-wheel friction limits, the lateral split weights)
_P_MASS, _P_IZ, _P_R, _P_MUW, _P_MUP, _P_F, _P_EPS = range(7)
_P_A, _P_B, _P_N = 7, 11, 15
_P_INV_EPS, _P_INV_R, _P_INV_M, _P_INV_IZ = 19, 20, 21, 22
_P_LIM_W, _P_LIM_O, _P_LIM_P, _P_SPLIT = 23, 27, 31, 35
_P_MCAP = 39
_P_KO, _P_KP = 40, 44   # f N / eps and mu_p N / eps: slopes of the friction inside the band
N_PARAMS = 48
N_STATE = 6


# ---------------------------------------------------------------------------------------------
# Parameters and the torque input
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class RobotParams:
    """Physical parameters of the model (SI units); per-wheel arrays in :data:`WHEELS` order.

    Attributes
    ----------
    mass_kg, yaw_inertia_kgm2, wheel_radius_m : float
    mu_w, mu_p : float
        Longitudinal and transverse friction coefficients.
    rolling_resistance : float
        Motion resistance coefficient ``f`` of eq. (6).
    sign_eps_mps : float
        Velocity scale of the regularised ``sign()`` actually used (never below the stability floor,
        see :func:`stable_sign_eps`).
    wheel_x_m, wheel_y_m : tuple of 4 float
        Contact points relative to the reference point C (the CoM), body axes.
    normal_N : tuple of 4 float
        Static normal loads, summing to the weight.
    """

    mass_kg: float
    yaw_inertia_kgm2: float
    wheel_radius_m: float
    mu_w: float
    mu_p: float
    rolling_resistance: float
    sign_eps_mps: float
    wheel_x_m: tuple[float, float, float, float]
    wheel_y_m: tuple[float, float, float, float]
    normal_N: tuple[float, float, float, float]

    def __post_init__(self):
        a, b = self.wheel_x_m, self.wheel_y_m
        if not (a[0] == a[1] and a[2] == a[3] and b[0] == b[2] and b[1] == b[3]):
            raise PipelineError("the wheels must sit on a rectangle: FL/FR share x, RL/RR share x, "
                                "FL/RL share y, FR/RR share y", key="robot.wheelbase_m")

    @property
    def weight_N(self) -> float:
        return float(sum(self.normal_N))

    def vector(self) -> np.ndarray:
        """The packed parameter vector of the compiled kernels, shape ``(N_PARAMS,)``."""
        return pack_params(self.mass_kg, self.yaw_inertia_kgm2, self.wheel_radius_m, self.mu_w, self.mu_p,
                           self.rolling_resistance, self.sign_eps_mps, self.wheel_x_m, self.wheel_y_m,
                           self.normal_N)

    def max_stable_step_s(self) -> float:
        """Largest RK4 step for which the regularised friction stays stable (see :func:`stable_sign_eps`)."""
        k_coef = _stiffness_coef(self.mass_kg, self.yaw_inertia_kgm2, self.weight_N, self.wheel_x_m,
                                 self.wheel_y_m, self.normal_N, self.mu_p, self.rolling_resistance)
        return np.inf if k_coef == 0 else SIGN_STABILITY_HK * self.sign_eps_mps / k_coef * (1 + 1e-9)

    def saturation_torque_Nm(self) -> float:
        """Smallest per-wheel torque at which eq. (4) saturates, ``r_k mu_w min(N_i)``."""
        return self.wheel_radius_m * self.mu_w * min(self.normal_N)

    def with_rolling_resistance(self, f: float) -> "RobotParams":
        from dataclasses import replace
        return replace(self, rolling_resistance=float(f))


def pack_params(mass_kg, yaw_inertia_kgm2, wheel_radius_m, mu_w, mu_p, f, eps, wheel_x_m, wheel_y_m,
                normal_N) -> np.ndarray:
    """Packed parameter vector (base values and derived constants), shape ``(N_PARAMS,)``."""
    p = np.empty(N_PARAMS)
    a = np.asarray(wheel_x_m, float)
    n = np.asarray(normal_N, float)
    p[_P_MASS], p[_P_IZ], p[_P_R] = mass_kg, yaw_inertia_kgm2, wheel_radius_m
    p[_P_MUW], p[_P_MUP], p[_P_F], p[_P_EPS] = mu_w, mu_p, f, eps
    p[_P_A:_P_A + 4] = a
    p[_P_B:_P_B + 4] = wheel_y_m
    p[_P_N:_P_N + 4] = n
    p[_P_INV_EPS], p[_P_INV_R] = 1.0 / eps, 1.0 / wheel_radius_m
    p[_P_INV_M], p[_P_INV_IZ] = 1.0 / mass_kg, 1.0 / yaw_inertia_kgm2
    p[_P_LIM_W:_P_LIM_W + 4] = mu_w * n
    p[_P_LIM_O:_P_LIM_O + 4] = f * n
    p[_P_LIM_P:_P_LIM_P + 4] = mu_p * n
    d = a - a.mean()
    split = d / np.sum(d * d)
    p[_P_SPLIT:_P_SPLIT + 4] = split
    # the largest yaw moment the static transverse share can hold (its split saturates first at the
    # wheel with the smallest mu_p N / |split|)
    p[_P_MCAP] = float(np.min(mu_p * n / np.abs(split)))
    p[_P_KO:_P_KO + 4] = p[_P_LIM_O:_P_LIM_O + 4] / eps
    p[_P_KP:_P_KP + 4] = p[_P_LIM_P:_P_LIM_P + 4] / eps
    return p


def stable_sign_eps(requested_mps: float, h_s: float, *, mass_kg: float, yaw_inertia_kgm2: float,
                    weight_N: float, wheel_x_m, wheel_y_m, normal_N, mu_p: float, f: float) -> float:
    """The regularisation scale of ``sign()``: ``max(requested, k_coef h / SIGN_STABILITY_HK)``.

    In the linear band the friction acts like a damper of stiffness ``k = c_max k_coef / eps`` (1/s),
    ``k_coef = G/m + sum_i N_i (a_i^2 + b_i^2) / I_z`` (a Gershgorin bound over the translation and yaw
    of all four contacts, ``c_max = max(mu_p, f)``); choosing ``eps`` so that ``h k <= SIGN_STABILITY_HK``
    keeps RK4 stable and free of chatter at the configured step.
    """
    k_coef = _stiffness_coef(mass_kg, yaw_inertia_kgm2, weight_N, wheel_x_m, wheel_y_m, normal_N, mu_p, f)
    return max(float(requested_mps), k_coef * h_s / SIGN_STABILITY_HK)


def _stiffness_coef(mass_kg, yaw_inertia_kgm2, weight_N, wheel_x_m, wheel_y_m, normal_N, mu_p, f) -> float:
    a = np.asarray(wheel_x_m, float)
    b = np.asarray(wheel_y_m, float)
    n = np.asarray(normal_N, float)
    return max(mu_p, f) * (weight_N / mass_kg + float(np.sum(n * (a * a + b * b))) / yaw_inertia_kgm2)


def robot_params_from_config(robot: Mapping, model: Mapping, *,
                             rolling_resistance: float | None = None) -> RobotParams:
    """Build :class:`RobotParams` from the ``robot`` and ``model`` sections of ``--params``.

    Normal loads: static; with the CoM at ``(com_x_m, com_y_m)`` from the geometric centre (optional
    robot keys, default 0) the bilinear split ``N = G (1/2 +- x_c/L)(1/2 +- y_c/T)`` (front/rear,
    left/right) satisfies the vertical force and both tilt-moment balances; ``G/4`` each when centred.
    Yaw inertia: ``yaw_inertia_kgm2`` if given, else a uniform box ``m (l^2 + w^2) / 12``.
    """
    try:
        r = float(robot["wheel_radius_m"])
        weight = float(robot["weight_N"])
        L, T = float(robot["wheelbase_m"]), float(robot["track_m"])
        mu_w, mu_p = float(robot["mu_longitudinal"]), float(robot["mu_transverse"])
        body_l, body_w = float(robot["body_length_m"]), float(robot["body_width_m"])
    except KeyError as exc:
        raise PipelineError(f"missing robot parameter {exc.args[0]!r} for the model",
                            key=f"robot.{exc.args[0]}") from None
    try:
        h = float(model["rk4_step_s"])
        eps_req = float(model["sign_smoothing_mps"])
    except KeyError as exc:
        raise PipelineError(f"missing model parameter {exc.args[0]!r}", key=f"model.{exc.args[0]}") from None
    f = float(robot.get("rolling_resistance", 0.0) if rolling_resistance is None else rolling_resistance)
    xc, yc = float(robot.get("com_x_m", 0.0)), float(robot.get("com_y_m", 0.0))
    if abs(xc) >= L / 2 or abs(yc) >= T / 2:
        raise PipelineError("the centre of mass must lie inside the wheel rectangle", key="robot.com_x_m")
    m = weight / G_ACCEL_MPS2
    iz = float(robot.get("yaw_inertia_kgm2") or m * (body_l ** 2 + body_w ** 2) / 12.0)
    sx = np.array([1.0, 1.0, -1.0, -1.0])   # front +, rear -
    sy = np.array([1.0, -1.0, 1.0, -1.0])   # left +, right -
    a = sx * L / 2 - xc
    b = sy * T / 2 - yc
    normal = weight * (0.5 + sx * xc / L) * (0.5 + sy * yc / T)
    eps = stable_sign_eps(eps_req, h, mass_kg=m, yaw_inertia_kgm2=iz, weight_N=weight, wheel_x_m=a,
                          wheel_y_m=b, normal_N=normal, mu_p=mu_p, f=f)
    return RobotParams(mass_kg=m, yaw_inertia_kgm2=iz, wheel_radius_m=r, mu_w=mu_w, mu_p=mu_p,
                       rolling_resistance=f, sign_eps_mps=eps, wheel_x_m=tuple(a), wheel_y_m=tuple(b),
                       normal_N=tuple(normal))


@dataclass(frozen=True)
class TorqueProfile:
    """Per-side drive torque, piecewise linear between knots, constant outside them.

    Attributes
    ----------
    knots_t_s : ndarray, shape (K,)
        Strictly increasing knot times, s.
    left_Nm, right_Nm : ndarray, shape (K,)
        Per-wheel torque of the left (FL, RL) and right (FR, RR) wheels at the knots, N m.
    """

    knots_t_s: np.ndarray
    left_Nm: np.ndarray
    right_Nm: np.ndarray

    def __post_init__(self):
        for name in ("knots_t_s", "left_Nm", "right_Nm"):
            object.__setattr__(self, name, np.ascontiguousarray(getattr(self, name), dtype=float))
        k = self.knots_t_s
        if k.ndim != 1 or k.size < 1 or self.left_Nm.shape != k.shape or self.right_Nm.shape != k.shape:
            raise PipelineError("torque profile: knots and torques must be 1-D arrays of equal length >= 1")
        if np.any(np.diff(k) <= 0) or not np.all(np.isfinite(k)):
            raise PipelineError("torque profile: knot times must be finite and strictly increasing")

    def at(self, t_s) -> tuple[np.ndarray, np.ndarray]:
        """Left and right torque at times ``t_s`` (any shape), N m."""
        return (np.interp(t_s, self.knots_t_s, self.left_Nm),
                np.interp(t_s, self.knots_t_s, self.right_Nm))

    @classmethod
    def constant(cls, left_Nm: float, right_Nm: float | None = None) -> "TorqueProfile":
        return cls(np.array([0.0]), np.array([left_Nm]),
                   np.array([left_Nm if right_Nm is None else right_Nm]))


# ---------------------------------------------------------------------------------------------
# Compiled kernels
# ---------------------------------------------------------------------------------------------

@njit(**_JIT)
def _interp(t, kt, vals):
    """np.interp for one point (constant extension), binary search."""
    n = kt.size
    if t <= kt[0]:
        return vals[0]
    if t >= kt[n - 1]:
        return vals[n - 1]
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if kt[mid] <= t:
            lo = mid
        else:
            hi = mid
    w = (t - kt[lo]) / (kt[hi] - kt[lo])
    return vals[lo] + w * (vals[hi] - vals[lo])


@njit(**_JIT)
def _clip(x, lim):
    return min(max(x, -lim), lim)


N_DRIVE = 12


@njit(**_JIT)
def _drive_s(tau_l, tau_r, p):
    """The torque-only part of the wheel forces, 12 scalars (N), see :func:`_drive`."""
    fc0 = _clip(tau_l * p[_P_INV_R], p[_P_LIM_W])
    fc1 = _clip(tau_r * p[_P_INV_R], p[_P_LIM_W + 1])
    fc2 = _clip(tau_l * p[_P_INV_R], p[_P_LIM_W + 2])
    fc3 = _clip(tau_r * p[_P_INV_R], p[_P_LIM_W + 3])
    st0 = _clip(-fc0, p[_P_LIM_O])
    st1 = _clip(-fc1, p[_P_LIM_O + 1])
    st2 = _clip(-fc2, p[_P_LIM_O + 2])
    st3 = _clip(-fc3, p[_P_LIM_O + 3])
    m_applied = -((p[_P_B] * (fc0 + st0) + p[_P_B + 1] * (fc1 + st1)) +
                  (p[_P_B + 2] * (fc2 + st2) + p[_P_B + 3] * (fc3 + st3)))
    # -m_applied, limited to the moment the transverse friction can hold
    scale = -_clip(m_applied, p[_P_MCAP])
    return (fc0, fc1, fc2, fc3, st0, st1, st2, st3, scale * p[_P_SPLIT], scale * p[_P_SPLIT + 1],
            scale * p[_P_SPLIT + 2], scale * p[_P_SPLIT + 3])


@njit(**_JIT)
def _drive(tau_l, tau_r, p, d):
    """The torque-only part of the wheel forces into ``d`` (shape (12,), N).

    ``d[0:4]``: active force of eq. (4), ``M_n / r_k`` clipped at ``mu_w N``; ``d[4:8]``: static share
    of the rolling resistance, the part of ``-F_c`` it can hold (``|.| <= f N``); ``d[8:12]``: static
    share of the transverse friction, cancelling the remaining applied yaw moment (least-norm split
    with zero net lateral force, scaled as a whole into ``mu_p N``). ``tau_l, tau_r``: per-wheel torque
    of the left (FL, RL) and right (FR, RR) wheels, N m.
    """
    r = _drive_s(tau_l, tau_r, p)
    for i in range(N_DRIVE):
        d[i] = r[i]


@njit(**_JIT)
def _wheel_force_s(i, fc, st, sty, u, v, w, p):
    """Ground force (F_x, F_y) of wheel ``i`` in body axes, N, for the body-frame velocity (u, v) of C
    (m/s), the yaw rate w (rad/s) and the wheel's torque-only parts (active force ``fc``, static
    shares ``st``, ``sty``) from :func:`_drive_s`."""
    inv_eps = p[_P_INV_EPS]
    # longitudinal: active force (eq. 4) + resistance (eq. 6), stick-slip regularised sign;
    # fc + clip(x, lim) written as clip(x + fc, fc - lim, fc + lim) (one add fewer on the chain)
    vw = _fma(-w, p[_P_B + i], u)
    # transverse friction (eq. 5), stick-slip regularised sign
    vp = _fma(w, p[_P_A + i], v)
    return _wheel_xy_s(i, fc, st, sty, vw, max(_fma(-abs(vw), inv_eps, 1.0), 0.0),
                       vp, max(_fma(-abs(vp), inv_eps, 1.0), 0.0), p)


@njit(**_JIT)
def _wheel_force(i, d, u, v, w, p):
    """:func:`_wheel_force_s` with the torque-only parts in an array ``d`` from :func:`_drive`."""
    return _wheel_force_s(i, d[i], d[4 + i], d[8 + i], u, v, w, p)


@njit(**_JIT)
def _wheel_xy_s(i, fc, st, sty, vw, bw, vp, bp, p):
    """:func:`_wheel_force_s` from the contact velocities ``vw, vp`` and their bands ``bw, bp``."""
    lim = p[_P_LIM_O + i]
    fx = min(max(_fma(st, bw, fc - p[_P_KO + i] * vw), fc - lim), fc + lim)
    fy = _clip(_fma(sty, bp, -(p[_P_KP + i] * vp)), p[_P_LIM_P + i])
    return fx, fy


@njit(**_JIT)
def _body_forces(dr, u, v, w, p):
    """Sum of the wheel forces (F_x, F_y, N, body axes) and their moment about C (N m), eqs. (7)-(9).

    ``dr``: the 12 torque-only parts (tuple from :func:`_drive_s` or array from :func:`_drive`);
    ``u, v``: body-frame velocity of C, m/s; ``w``: yaw rate, rad/s. The wheels sit on a rectangle
    (checked by :class:`RobotParams`): the left (FL, RL) and right (FR, RR) wheels share ``b``, the
    front (FL, FR) and rear (RL, RR) wheels share ``a``, hence share their contact velocities and
    bands. Pairwise sums (short chain). Same values as :func:`_wheel_force_s` per wheel.
    """
    inv_eps = p[_P_INV_EPS]
    vw_l = _fma(-w, p[_P_B], u)
    vw_r = _fma(-w, p[_P_B + 1], u)
    vp_f = _fma(w, p[_P_A], v)
    vp_r = _fma(w, p[_P_A + 2], v)
    bw_l = max(_fma(-abs(vw_l), inv_eps, 1.0), 0.0)
    bw_r = max(_fma(-abs(vw_r), inv_eps, 1.0), 0.0)
    bp_f = max(_fma(-abs(vp_f), inv_eps, 1.0), 0.0)
    bp_r = max(_fma(-abs(vp_r), inv_eps, 1.0), 0.0)
    fx0, fy0 = _wheel_xy_s(0, dr[0], dr[4], dr[8], vw_l, bw_l, vp_f, bp_f, p)
    fx1, fy1 = _wheel_xy_s(1, dr[1], dr[5], dr[9], vw_r, bw_r, vp_f, bp_f, p)
    fx2, fy2 = _wheel_xy_s(2, dr[2], dr[6], dr[10], vw_l, bw_l, vp_r, bp_r, p)
    fx3, fy3 = _wheel_xy_s(3, dr[3], dr[7], dr[11], vw_r, bw_r, vp_r, bp_r, p)
    fx_l = fx0 + fx2
    fx_r = fx1 + fx3
    fy_f = fy0 + fy1
    fy_r = fy2 + fy3
    # moment: sum a_i F_y,i - b_i F_x,i with the shared a (front, rear) and b (left, right)
    mz = (p[_P_A] * fy_f + p[_P_A + 2] * fy_r) - (p[_P_B] * fx_l + p[_P_B + 1] * fx_r)
    return fx_l + fx_r, fy_f + fy_r, mz


@njit(**_JIT)
def _accel(dr, c, s, vx, vy, w, p):
    """Accelerations (d vX/dt, d vY/dt, d omega/dt) of eqs. (7)-(9).

    ``c, s``: cos, sin of beta; ``vx, vy``: world velocity, m/s; ``w``: yaw rate, rad/s.
    """
    sx, sy, mz = _body_forces(dr, _fma(c, vx, s * vy), _fma(c, vy, -(s * vx)), w, p)
    return (c * sx - s * sy) * p[_P_INV_M], (s * sx + c * sy) * p[_P_INV_M], mz * p[_P_INV_IZ]


@njit(**_JIT)
def _rhs(tau_l, tau_r, y, p, dy):
    """dy/dt of the state (eqs. 7-9) into ``dy`` (shape (6,)) for the given side torques."""
    ax, ay, aw = _accel(_drive_s(tau_l, tau_r, p), np.cos(y[2]), np.sin(y[2]), y[3], y[4], y[5], p)
    dy[0] = y[3]
    dy[1] = y[4]
    dy[2] = y[5]
    dy[3] = ax
    dy[4] = ay
    dy[5] = aw


@njit(**_JIT)
def _interp_sides_sl(t, kt, tl, tr, gl, gr, lo):
    """Both side torques at ``t``, piecewise linear with the slopes ``gl, gr`` (N m/s, one per knot
    interval) precomputed; the search starts at knot ``lo`` (times increase along a run, so the
    index only moves forward). Returns (tau_l, tau_r, lo)."""
    n = kt.size
    if t <= kt[0]:
        return tl[0], tr[0], 0
    if t >= kt[n - 1]:
        return tl[n - 1], tr[n - 1], lo
    if kt[lo] > t:
        lo = 0
    while kt[lo + 1] <= t:
        lo += 1
    dt = t - kt[lo]
    return _fma(dt, gl[lo], tl[lo]), _fma(dt, gr[lo], tr[lo]), lo




@njit(**_JIT)
def _integrate(t_out, y0, h_max, p, kt, tl, tr, out):
    """Fixed-step RK4 of the model onto ``t_out``; ``out`` has shape (n_out, 6).

    Scalars only inside the loop (no arrays, no allocation). The heading's cos/sin from libm every
    :data:`_RESYNC_STEPS` steps, carried from step to step (and to the stages) by angle addition
    (:func:`_cos_sin_near`); the torque-only force parts once per distinct stage time (the end of a
    step is the start of the next) and only when the side torques change; torque slopes per knot
    interval precomputed; one flat loop over all steps (see the comment below).
    """
    X, Y, B, VX, VY, W = y0[0], y0[1], y0[2], y0[3], y0[4], y0[5]
    out[0, 0], out[0, 1], out[0, 2], out[0, 3], out[0, 4], out[0, 5] = X, Y, B, VX, VY, W
    k = kt.size
    gl = np.empty(max(k - 1, 1))
    gr = np.empty(max(k - 1, 1))
    for i in range(k - 1):
        gl[i] = (tl[i + 1] - tl[i]) / (kt[i + 1] - kt[i])
        gr[i] = (tr[i + 1] - tr[i]) / (kt[i + 1] - kt[i])
    tl0, tr0, lo = _interp_sides_sl(t_out[0], kt, tl, tr, gl, gr, 0)
    d0 = _drive_s(tl0, tr0, p)
    c0 = np.cos(B)
    s0 = np.sin(B)
    since_sync = 0
    # the step schedule: n_sub[j] equal steps of h_sub[j] in output interval j
    n_int = t_out.size - 1
    if n_int < 1:
        return
    n_sub = np.empty(n_int, np.int64)
    h_sub = np.empty(n_int)
    total = 0
    for j in range(n_int):
        dt = t_out[j + 1] - t_out[j]
        n = int(np.ceil(dt / h_max - 1e-9))
        if n < 1:
            n = 1
        n_sub[j] = n
        h_sub[j] = dt / n
        total += n
    # one flat loop over all steps; the state is stored after every step into the current output
    # row (the last step of an interval leaves its value there) and the interval/sub-step counters
    # advance without a branch, so the loop has no exit per output interval to mispredict
    j = 0
    m = 0
    n_j = n_sub[0]
    h = h_sub[0]
    for _ in range(total):
        if since_sync >= _RESYNC_STEPS:
            c0 = np.cos(B)
            s0 = np.sin(B)
            since_sync = 0
        since_sync += 1
        h2 = h * _A10
        h3 = h * _A21
        h4 = h * _A32
        t = t_out[j] + m * h
        # the torque-only parts depend on the two side torques only: reused while they do not change
        tl_m, tr_m, lo = _interp_sides_sl(t + _C1 * h, kt, tl, tr, gl, gr, lo)
        dm = d0 if (tl_m == tl0 and tr_m == tr0) else _drive_s(tl_m, tr_m, p)
        tl0, tr0, lo = _interp_sides_sl(t + h, kt, tl, tr, gl, gr, lo)
        d1 = dm if (tl0 == tl_m and tr0 == tr_m) else _drive_s(tl0, tr0, p)
        # stage 1
        a1x, a1y, a1w = _accel(d0, c0, s0, VX, VY, W, p)
        # stage 2
        vx2, vy2, w2 = VX + h2 * a1x, VY + h2 * a1y, W + h2 * a1w
        c, s = _cos_sin_near(c0, s0, h2 * W)
        a2x, a2y, a2w = _accel(dm, c, s, vx2, vy2, w2, p)
        # stage 3
        vx3, vy3, w3 = VX + h3 * a2x, VY + h3 * a2y, W + h3 * a2w
        c, s = _cos_sin_near(c0, s0, h3 * w2)
        a3x, a3y, a3w = _accel(dm, c, s, vx3, vy3, w3, p)
        # stage 4
        vx4, vy4, w4 = VX + h4 * a3x, VY + h4 * a3y, W + h4 * a3w
        c, s = _cos_sin_near(c0, s0, h4 * w3)
        a4x, a4y, a4w = _accel(d1, c, s, vx4, vy4, w4, p)
        # combine
        X += h * (_B0 * VX + _B1 * vx2 + _B2 * vx3 + _B3 * vx4)
        Y += h * (_B0 * VY + _B1 * vy2 + _B2 * vy3 + _B3 * vy4)
        dB = h * (_B0 * W + _B1 * w2 + _B2 * w3 + _B3 * w4)
        B += dB
        c0, s0 = _cos_sin_near(c0, s0, dB)
        VX += h * (_B0 * a1x + _B1 * a2x + _B2 * a3x + _B3 * a4x)
        VY += h * (_B0 * a1y + _B1 * a2y + _B2 * a3y + _B3 * a4y)
        W += h * (_B0 * a1w + _B1 * a2w + _B2 * a3w + _B3 * a4w)
        d0 = d1
        out[j + 1, 0], out[j + 1, 1], out[j + 1, 2] = X, Y, B
        out[j + 1, 3], out[j + 1, 4], out[j + 1, 5] = VX, VY, W
        m += 1
        wrap = np.int64(m == n_j)
        j += wrap
        m -= wrap * n_j
        jj = min(j, n_int - 1)
        n_j = n_sub[jj]
        h = h_sub[jj]


@njit(**_JIT)
def _integrate_batch(t_out, y0, h_max, P, kt, TL, TR, out):
    """:func:`_integrate` for a batch: P (nb, N_PARAMS), TL/TR (nb, K), out (nb, n_out, 6)."""
    for b in range(P.shape[0]):
        _integrate(t_out, y0, h_max, P[b], kt, TL[b], TR[b], out[b])


@njit(**_JIT)
def _forces_along(t, Y, p, kt, tl, tr, FX, FY):
    d = np.empty(N_DRIVE)
    for j in range(t.size):
        _drive(_interp(t[j], kt, tl), _interp(t[j], kt, tr), p, d)
        c = np.cos(Y[j, 2])
        s = np.sin(Y[j, 2])
        u = c * Y[j, 3] + s * Y[j, 4]
        v = -s * Y[j, 3] + c * Y[j, 4]
        for i in range(4):
            FX[j, i], FY[j, i] = _wheel_force(i, d, u, v, Y[j, 5], p)


@njit(**_JIT)
def _rhs_alloc(t, y, p, kt, tl, tr):
    dy = np.empty(N_STATE)
    _rhs(_interp(t, kt, tl), _interp(t, kt, tr), y, p, dy)
    return dy


# ---------------------------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------------------------

def _check_grid(t_out: np.ndarray, y0: np.ndarray, h_max: float) -> tuple[np.ndarray, np.ndarray]:
    t_out = np.ascontiguousarray(t_out, dtype=float)
    y0 = np.ascontiguousarray(y0, dtype=float)
    if t_out.ndim != 1 or t_out.size < 1 or not np.all(np.isfinite(t_out)) or np.any(np.diff(t_out) <= 0):
        raise PipelineError("simulation times must be a finite, strictly increasing 1-D array")
    if y0.shape != (N_STATE,) or not np.all(np.isfinite(y0)):
        raise PipelineError("initial state must be 6 finite numbers [X, Y, beta, vX, vY, omega]")
    if not (h_max > 0 and np.isfinite(h_max)):
        raise PipelineError("the RK4 step must be a positive number", key="model.rk4_step_s")
    return t_out, y0


def simulate(params: RobotParams, torque: TorqueProfile, t_out: np.ndarray, y0: np.ndarray,
             h_max: float) -> np.ndarray:
    """Run the compiled RK4 model.

    Parameters
    ----------
    params : RobotParams
    torque : TorqueProfile
    t_out : ndarray, shape (n_out,)
        Output times, s (strictly increasing; the run starts at ``t_out[0]``).
    y0 : ndarray, shape (6,)
        Initial state ``[X_m, Y_m, beta_rad, vX_mps, vY_mps, omega_rads]``.
    h_max : float
        Largest RK4 step, s (see :func:`integrate_rk4` for how output times are hit).

    Returns
    -------
    ndarray, shape (n_out, 6)
    """
    t_out, y0 = _check_grid(t_out, y0, h_max)
    if h_max > params.max_stable_step_s():
        raise PipelineError(f"RK4 step {h_max} s is too large for the friction regularisation "
                            f"({params.sign_eps_mps:.3g} m/s, stable up to {params.max_stable_step_s():.3g} s); "
                            "build the parameters with this step", key="model.rk4_step_s")
    out = np.empty((t_out.size, N_STATE))
    _integrate(t_out, y0, float(h_max), params.vector(), torque.knots_t_s, torque.left_Nm,
               torque.right_Nm, out)
    return out


def simulate_batch(params: np.ndarray, knots_t_s: np.ndarray, left_Nm: np.ndarray, right_Nm: np.ndarray,
                   t_out: np.ndarray, y0: np.ndarray, h_max: float) -> np.ndarray:
    """Run the model for a batch of parameter sets in one compiled call.

    Parameters
    ----------
    params : ndarray, shape (nb, N_PARAMS)
        Packed parameter vectors (:meth:`RobotParams.vector`).
    knots_t_s : ndarray, shape (K,)
        Shared knot times.
    left_Nm, right_Nm : ndarray, shape (nb, K)
    t_out, y0, h_max : as :func:`simulate`

    Returns
    -------
    ndarray, shape (nb, n_out, 6)
    """
    t_out, y0 = _check_grid(t_out, y0, h_max)
    P = np.ascontiguousarray(params, dtype=float)
    TL = np.ascontiguousarray(left_Nm, dtype=float)
    TR = np.ascontiguousarray(right_Nm, dtype=float)
    out = np.empty((P.shape[0], t_out.size, N_STATE))
    _integrate_batch(t_out, y0, float(h_max), P, np.ascontiguousarray(knots_t_s, dtype=float), TL, TR, out)
    return out


def wheel_forces(params: RobotParams, torque: TorqueProfile, t_s: np.ndarray,
                 states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-wheel ground forces along a solution.

    Returns
    -------
    fx_N, fy_N : ndarray, shape (n, 4)
        Longitudinal and transverse force of each wheel (FL, FR, RL, RR) on the body, body axes, N.
    """
    t_s = np.ascontiguousarray(t_s, dtype=float)
    states = np.ascontiguousarray(states, dtype=float)
    FX = np.empty((t_s.size, 4))
    FY = np.empty((t_s.size, 4))
    _forces_along(t_s, states, params.vector(), torque.knots_t_s, torque.left_Nm, torque.right_Nm, FX, FY)
    return FX, FY


def rhs_compiled(params: RobotParams, torque: TorqueProfile) -> Callable[[float, np.ndarray], np.ndarray]:
    """``rhs(t, y)`` calling the compiled kernel (for :func:`rk4_step` or solve_ivp)."""
    p = params.vector()
    kt, tl, tr = torque.knots_t_s, torque.left_Nm, torque.right_Nm
    return lambda t, y: _rhs_alloc(float(t), np.ascontiguousarray(y, dtype=float), p, kt, tl, tr)


def _sat(x: np.ndarray, lim: np.ndarray) -> np.ndarray:
    return np.clip(x, -lim, lim)


def rhs_numpy(params: RobotParams, torque: TorqueProfile) -> Callable[[float, np.ndarray], np.ndarray]:
    """The same model as a pure numpy RHS, vectorised over the four wheels (no numba).

    Written independently of the compiled kernel: the peer for ``scipy.integrate.solve_ivp`` in the
    benchmark and a cross-check in the tests.
    """
    a = np.array(params.wheel_x_m)
    b = np.array(params.wheel_y_m)
    n = np.array(params.normal_N)
    left = np.array(LEFT_SIDE)
    eps, r = params.sign_eps_mps, params.wheel_radius_m
    lim_o = params.rolling_resistance * n
    lim_p = params.mu_p * n
    lim_w = params.mu_w * n
    d = a - a.mean()
    m, iz = params.mass_kg, params.yaw_inertia_kgm2

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        c, s = np.cos(y[2]), np.sin(y[2])
        u, v, w = c * y[3] + s * y[4], -s * y[3] + c * y[4], y[5]
        tau_l, tau_r = torque.at(t)
        fc = _sat(np.where(left, tau_l, tau_r) / r, lim_w)                      # eq. (4)
        static_x = _sat(-fc, lim_o)
        vw = u - w * b
        fx = fc + _sat(static_x * np.maximum(1 - np.abs(vw) / eps, 0) - lim_o * vw / eps, lim_o)  # eq. (6)
        m_applied = -np.sum(b * (fc + static_x))
        want = -m_applied * d / np.sum(d * d)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):   # a subnormal want: inf
            ratio = np.where(np.abs(want) > 0, lim_p / np.abs(want), np.inf)
        static_y = want * min(1.0, float(ratio.min()))
        vp = v + w * a
        fy = _sat(static_y * np.maximum(1 - np.abs(vp) / eps, 0) - lim_p * vp / eps, lim_p)  # eq. (5)
        sx, sy = fx.sum(), fy.sum()
        mz = np.sum(a * fy - b * fx)                                            # eq. (9)
        return np.array([y[3], y[4], y[5], (c * sx - s * sy) / m, (s * sx + c * sy) / m, mz / iz])

    return rhs


def kinetic_energy_J(params: RobotParams, states: np.ndarray) -> np.ndarray:
    """Translational + rotational kinetic energy, shape (n,), J."""
    states = np.atleast_2d(states)
    return 0.5 * params.mass_kg * (states[:, 3] ** 2 + states[:, 4] ** 2) + \
        0.5 * params.yaw_inertia_kgm2 * states[:, 5] ** 2

