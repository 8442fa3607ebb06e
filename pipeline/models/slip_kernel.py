"""The compiled kernel of the dynamic slip model (:mod:`pipeline.models.slip`): its right-hand side,
its stiffness bound, and their tangent-linear run for the fit's Jacobian.

* :func:`_rhs`: dy/dt of the state ``[X, Y, yaw, u, v, r]`` for the four wheel speeds (the physics:
  :mod:`pipeline.models.slip`'s docstring, docs/model.md);
* :func:`_rate`: the bound of its stiffness that limits the RK4 step (``h k <=``
  :data:`pipeline.models.rk4.STABILITY_HK`, 2.5; a change of that module alone is compiled
  afresh: :mod:`pipeline.kernel_cache` names the cache folder by every kernel source); :func:`_rest`: its rest rule
  (still wheels and a body within a hair of rest: the velocities snap to 0, the loop skips ahead);
* :func:`_rhs_tangent`: the same dy/dt (the same numbers) and its derivative with respect to the
  :data:`N_TANGENT` physical parameters ``mu, B, C, E, r_e, f`` along a state's derivatives, written
  out by the chain rule;
* :func:`_integrate_batch`, :func:`_integrate_tangent`: the shared RK4 loops
  (:func:`pipeline.models.rk4.integrate_inputs_limited`, :func:`pipeline.models.rk4.integrate_inputs_tangent`)
  bound to them.

The packed parameter vector ``p`` (:data:`N_P` numbers) is made by :func:`pipeline.models.slip.pack`.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from pipeline.models.rk4 import _JIT, integrate_inputs_limited, integrate_inputs_tangent

#: speed scale of the rolling resistance's sign, m/s
ROLLING_SPEED_MPS = 0.02
#: the rest rule's band (:func:`_rest`): every wheel contact speed of the body at most this fraction
#: of the speed floor ``v_0`` (1e-6 m/s at 0.01 m/s). With the wheels still the tyres damp the body
#: at the rate ``mu g B C / v_0`` or faster (the translation's, the slowest mode), so the snap to rest
#: leaves out at most ``REST_SPEED_FRACTION v_0^2 / (mu g B C)`` of travel per stop: 1e-11 m on the
#: lab floor, 2e-7 m at the fit's softest bounds (mu 0.005, B = C = 1)
REST_SPEED_FRACTION = 1e-4
#: a wheel is still for the rest rule when its rolling speed ``|r_e omega|`` is at most this, m/s: a
#: standing wheel's logged angle is constant, but its speed (``np.gradient`` on jittery log times) is
#: float noise of ~1e-15 m/s, not 0. Ignoring such a speed moves the body by at most this times the
#: standing time: 1 um in 1000 s.
WHEEL_STILL_MPS = 1e-9

# packed parameter vector of the kernel
_MU, _B, _C, _RE, _F, _V0, _INV_M, _INV_IZ, _E = range(9)
_A, _BY, _N = 9, 13, 17
N_P = 21
N_STATE = 6
#: the parameters the tangent-linear run differentiates, in this order (columns of its derivatives):
#: mu, pacejka_B, pacejka_C, pacejka_E, effective_radius_m, rolling_resistance
TANGENT_PARAMS = (_MU, _B, _C, _E, _RE, _F)
N_TANGENT = len(TANGENT_PARAMS)
# the columns of the derivatives
_Q_MU, _Q_B, _Q_C, _Q_E, _Q_RE, _Q_F = range(N_TANGENT)


@njit(**_JIT)
def _rhs(t, y, u, p, dy):
    """dy/dt of the slip model; ``u`` = the four wheel speeds (rad/s), FL FR RL RR."""
    uu, vv, rr = y[3], y[4], y[5]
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
            bs = p[_B] * sm
            f = p[_MU] * n * np.sin(p[_C] * np.arctan(bs - p[_E] * (bs - np.arctan(bs)))) / sm
        else:
            f = p[_MU] * n * p[_C] * p[_B]
        wx = f * kx - p[_F] * n * np.tanh(vx / ROLLING_SPEED_MPS)
        wy = f * ky
        fx += wx
        fy += wy
        mz += a * wy - b * wx
    _body_rates(y, fx, fy, mz, p, dy)


@njit(**_JIT)
def _body_rates(y, fx, fy, mz, p, dy):
    """dy/dt into ``dy`` from the tyres' summed force ``(fx, fy)`` (body frame, N) and moment ``mz``
    (N m about the centre of mass); returns the heading's cos and sin."""
    yaw, uu, vv, rr = y[2], y[3], y[4], y[5]
    c = np.cos(yaw)
    s = np.sin(yaw)
    dy[0] = c * uu - s * vv
    dy[1] = s * uu + c * vv
    dy[2] = rr
    dy[3] = fx * p[_INV_M] + rr * vv
    dy[4] = fy * p[_INV_M] - rr * uu
    dy[5] = mz * p[_INV_IZ]
    return c, s


@njit(**_JIT)
def _rhs_tangent(t, y, S, u, p, dy, dS):
    """:func:`_rhs` into ``dy`` (the same operations, so the same numbers) and its derivative along
    ``S`` (6, :data:`N_TANGENT`), the state's derivatives with respect to :data:`TANGENT_PARAMS`,
    into ``dS``: ``dS = (d rhs / d y) S + d rhs / d theta``.

    Per wheel the force is ``g(s) (kx, ky)`` with ``g = mu N sin(C phi) / s``, ``phi = atan(psi)``,
    ``psi = B s - E (B s - atan(B s))``; its slope with respect to the slips is
    ``g I + (dF/ds - g) e e^T`` (``e`` the slip's direction, ``F = g s``), bounded as ``s -> 0``
    (there ``g = mu N C B`` and the second term vanishes)."""
    uu, vv, rr = y[3], y[4], y[5]
    fx, fy, mz = 0.0, 0.0, 0.0
    v0sq = p[_V0] * p[_V0]
    mu, bb, cc, ee, re, ff = p[_MU], p[_B], p[_C], p[_E], p[_RE], p[_F]
    for q in range(N_TANGENT):     # dS[3:6] accumulate the forces' derivatives first
        dS[3, q] = 0.0
        dS[4, q] = 0.0
        dS[5, q] = 0.0
    for i in range(4):
        a = p[_A + i]
        b = p[_BY + i]
        n = p[_N + i]
        om = u[i]
        vx = uu - rr * b
        vy = vv + rr * a
        w = re * om
        w2 = w * w
        vx2 = vx * vx
        vref = np.sqrt(max(w2, vx2) + v0sq)
        # d vref = cw dw + cvx dvx (the branch of the max that is taken)
        cw = w / vref if w2 >= vx2 else 0.0
        cvx = 0.0 if w2 >= vx2 else vx / vref
        kx = (w - vx) / vref
        ky = -vy / vref
        sm = np.sqrt(kx * kx + ky * ky)
        if sm > 1e-12:
            bs = bb * sm
            at = np.arctan(bs)
            psi = bs - ee * (bs - at)
            phi = np.arctan(psi)
            sn = np.sin(cc * phi)
            f = mu * n * sn / sm
            cs = np.cos(cc * phi)
            dpsi_ds_over_b = 1.0 - ee + ee / (1.0 + bs * bs)     # d psi / d(B s)
            slope = mu * n * cs * cc / (1.0 + psi * psi)          # dF / d psi
            d_minus_g = slope * bb * dpsi_ds_over_b - f           # dF/ds - g
            ex = kx / sm
            ey = ky / sm
            g_mu = n * sn / sm
            g_b = slope * dpsi_ds_over_b
            g_c = mu * n * cs * phi / sm
            g_e = -slope * (bs - at) / sm
        else:
            f = mu * n * cc * bb
            d_minus_g = 0.0
            ex = 0.0
            ey = 0.0
            g_mu = n * cc * bb
            g_b = mu * n * cc
            g_c = mu * n * bb
            g_e = 0.0
        tyre_g = (g_mu, g_b, g_c, g_e)        # indexed by _Q_MU.._Q_E
        th = np.tanh(vx / ROLLING_SPEED_MPS)
        wx = f * kx - ff * n * th
        wy = f * ky
        fx += wx
        fy += wy
        mz += a * wy - b * wx
        # the force's slope with respect to the slips, the rolling resistance's to v_x
        mxx = f + d_minus_g * ex * ex
        mxy = d_minus_g * ex * ey
        myy = f + d_minus_g * ey * ey
        roll_vx = -ff * n * (1.0 - th * th) / ROLLING_SPEED_MPS
        inv_v = 1.0 / vref
        for q in range(N_TANGENT):
            dvx = S[3, q] - b * S[5, q]
            dvy = S[4, q] + a * S[5, q]
            dw = om if q == _Q_RE else 0.0
            dvref = cw * dw + cvx * dvx
            dkx = (dw - dvx - kx * dvref) * inv_v
            dky = (-dvy - ky * dvref) * inv_v
            dwx = mxx * dkx + mxy * dky + roll_vx * dvx
            dwy = mxy * dkx + myy * dky
            if q <= _Q_E:              # a tyre-curve parameter: the force's own derivative along the slip
                g = tyre_g[q]
                dwx += g * kx
                dwy += g * ky
            elif q == _Q_F:
                dwx -= n * th
            dS[3, q] += dwx
            dS[4, q] += dwy
            dS[5, q] += a * dwy - b * dwx
    c, s = _body_rates(y, fx, fy, mz, p, dy)
    for q in range(N_TANGENT):
        syaw, su, sv, sr = S[2, q], S[3, q], S[4, q], S[5, q]
        dS[0, q] = (-s * uu - c * vv) * syaw + c * su - s * sv
        dS[1, q] = (c * uu - s * vv) * syaw + s * su + c * sv
        dS[2, q] = sr
        dS[3, q] = dS[3, q] * p[_INV_M] + rr * sv + vv * sr
        dS[4, q] = dS[4, q] * p[_INV_M] - rr * su - uu * sr
        dS[5, q] = dS[5, q] * p[_INV_IZ]


@njit(**_JIT)
def _rate(t, y, u, p):
    """Bound of the slip model's stiffness at a state (1/s): the largest eigenvalue of the velocities'
    Jacobian with every tyre at its slope at zero slip, ``c_i = mu B C N_i / V_i``, in every
    direction: ``M^-1 A``, ``A = sum_i c_i G_i^T G_i`` with ``G_i`` the wheel's contact velocity
    ``(v_x, v_y)`` from ``(u, v, r)`` and ``M = diag(m, m, I_z)``. Its symmetric twin
    ``M^-1/2 A M^-1/2`` is ``[[p, 0, x], [0, p, y], [x, y, q]]`` (``p = sum c_i / m``,
    ``q = sum c_i (a_i^2 + b_i^2) / I_z``, ``(x, y) = (-sum c_i b_i, sum c_i a_i) / sqrt(m I_z)``):
    ``(y, -x, 0)`` has the eigenvalue ``p``, the rest is a 2x2 block, so the largest is
    ``(p + q)/2 + sqrt(((q - p)/2)^2 + x^2 + y^2)`` exactly. By Cauchy-Schwarz it never exceeds the
    former bound ``p + q`` (translation and yaw added, ``sum c_i (1/m + (a_i^2 + b_i^2)/I_z)``); on a
    symmetric robot with equal ``V_i`` it is ``max(p, q)``, the yaw mode's rate, 1.5x below it.
    Exact rest (no velocity, wheels still) stays exact rest at any step: 0 there."""
    uu, vv, rr = y[3], y[4], y[5]
    if uu == 0.0 and vv == 0.0 and rr == 0.0 and u[0] == 0.0 and u[1] == 0.0 and u[2] == 0.0 and u[3] == 0.0:
        return 0.0
    v0sq = p[_V0] * p[_V0]
    s0 = 0.0
    sa = 0.0
    sb = 0.0
    s2 = 0.0
    for i in range(4):
        a = p[_A + i]
        b = p[_BY + i]
        vx = uu - rr * b
        w = p[_RE] * u[i]
        c = p[_N + i] / np.sqrt(max(w * w, vx * vx) + v0sq)
        s0 += c
        sa += c * a
        sb += c * b
        s2 += c * (a * a + b * b)
    pp = s0 * p[_INV_M]
    qq = s2 * p[_INV_IZ]
    half = 0.5 * (qq - pp)
    lam = 0.5 * (pp + qq) + np.sqrt(half * half + (sa * sa + sb * sb) * p[_INV_M] * p[_INV_IZ])
    return p[_MU] * p[_B] * p[_C] * lam


@njit(**_JIT)
def _rest(y, u, p, keep):
    """The slip model's rest rule (:func:`pipeline.models.rk4.integrate_inputs_limited`): every wheel
    still (rolling speed within :data:`WHEEL_STILL_MPS`: a log's standing wheels, constant angles)
    and every wheel's contact velocity within :data:`REST_SPEED_FRACTION` of the speed floor: the
    regularised Coulomb friction sticks, the velocities snap to 0 (``keep``: 1 for ``X, Y, yaw``, 0
    for ``u, v, r``). Rest with wheels at 0 is an equilibrium of :func:`_rhs` (zero slip, no force;
    the rolling resistance's ``tanh(0) = 0``). Without the rule a stop costs ~1000
    stiffness-limited steps (RK4 at the bound damps the velocities by a factor 2-3 a step, down to
    the last denormal), and standing wheels whose speed is float noise cost them all along."""
    keep[0] = 1.0
    keep[1] = 1.0
    keep[2] = 1.0
    keep[3] = 0.0
    keep[4] = 0.0
    keep[5] = 0.0
    for i in range(4):
        if not abs(p[_RE] * u[i]) <= WHEEL_STILL_MPS:
            return False
    lim = REST_SPEED_FRACTION * p[_V0]
    uu, vv, rr = y[3], y[4], y[5]
    for i in range(4):
        if not (abs(uu - rr * p[_BY + i]) <= lim and abs(vv + rr * p[_A + i]) <= lim):
            return False
    return True


@njit(**_JIT)
def _integrate_batch(t_out, Y0, h_max, P, t_u, U, out):
    """:func:`pipeline.models.rk4.integrate_inputs_limited` bound to :func:`_rhs`, :func:`_rate` and
    :func:`_rest`, for the parameter sets
    ``P`` (nb, N_P) from the initial states ``Y0`` (nb, 6) into ``out`` (nb, n_out, 6). The rhs is a
    global here, not an argument: numba's on-disk cache misses on a function-typed argument (every
    process compiled the loop again, ~5 s a job). Returns the number of RK4 steps of all the runs."""
    steps = 0
    for b in range(P.shape[0]):
        steps += integrate_inputs_limited(_rhs, _rate, _rest, t_out, Y0[b], h_max, P[b], t_u, U, out[b])
    return steps


@njit(**_JIT)
def _integrate_tangent(t_out, y0, h_max, p, t_u, U, out, dout):
    """:func:`pipeline.models.rk4.integrate_inputs_tangent` bound to :func:`_rhs_tangent`,
    :func:`_rate` and :func:`_rest`: one run from ``y0`` (6,) into ``out`` (n_out, 6) and the derivatives of its states
    with respect to :data:`TANGENT_PARAMS` into ``dout`` (n_out, 6, N_TANGENT); the initial state
    does not depend on them. Returns the number of RK4 steps."""
    return integrate_inputs_tangent(_rhs_tangent, _rate, _rest, t_out, y0, np.zeros((y0.size, N_TANGENT)), h_max, p, t_u, U,
                             out, dout)
