"""The shared fixed-step classical Runge-Kutta 4 integrator of every model in :mod:`pipeline.models`.

* :func:`rk4_step`, :func:`integrate_rk4`: the method from its Butcher tableau for any pure Python
  ``rhs(t, y)`` (reference implementation, tests, the numpy peer of the benchmark);
* :func:`integrate_inputs`, :func:`integrate_inputs_batch`, :func:`integrate_inputs_limited` (its step
  also bounded by the model's stiffness at the state, and stretches where the model's rest rule holds
  skipped): the compiled (numba) loop for models driven by
  sampled inputs (wheel speeds): ``rhs(t, y, u, p, dy)`` is a compiled function of the time, the state,
  the inputs linearly interpolated at ``t``, the packed parameters and the output buffer;
  :func:`integrate_inputs_tangent`: the same run with the exact derivatives of its discrete states
  with respect to parameters (tangent-linear RK4, a fit's Jacobian without finite differences);
* the compiled building blocks of hand-fused kernels (the paper model's :func:`pipeline.models.paper._integrate`):
  the tableau as scalars (``_A10 ... _C1``), fused multiply-add :func:`_fma`, the carried heading
  :func:`_cos_sin_near`, the numba options :data:`_JIT`.

Every output interval ``[t_out[j], t_out[j+1]]`` is split into ``ceil(dt / h_max)`` equal steps: the
step never exceeds ``h_max`` and every output time is hit exactly.
"""
from __future__ import annotations

from typing import Callable

import numpy as np
from llvmlite import ir as llvm_ir
from numba import njit, types
from numba.extending import intrinsic

from pipeline import kernel_cache  # noqa: F401  (the kernels' cache folder, set before any is defined)

#: largest ``h * k`` allowed for the linear part of the regularised friction (stiffness ``k``, 1/s);
#: RK4 is stable on the negative real axis up to 2.785 and its amplification factor
#: ``1 + z + z^2/2 + z^3/6 + z^4/24`` has no real root, so a friction force never reverses a velocity
#: within a step (at 2.5 it damps by 0.65 a step). 2.5 leaves 10 % for the stiffness growing within
#: a step (the slip model's bound is the exact largest eigenvalue of its tyres' linear damping, so it
#: has no slack of its own; 2.0 took 20 % more steps on the example drives, paths within 1 um but
#: low_friction's 0.015 mm)
STABILITY_HK = 2.5

#: classical Runge-Kutta 4 Butcher tableau (A: stage weights, B: output weights, C: stage times)
RK4_A = np.array([[0.0, 0.0, 0.0, 0.0],
                  [0.5, 0.0, 0.0, 0.0],
                  [0.0, 0.5, 0.0, 0.0],
                  [0.0, 0.0, 1.0, 0.0]])
RK4_B = np.array([1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0])
RK4_C = np.array([0.0, 0.5, 0.5, 1.0])
RK4_N_STAGES = 4

#: numba options of every kernel: on-disk cache; numpy error model (no ZeroDivision checks); no
#: bounds checks. No fastmath: IEEE semantics, so NaN/inf propagate (the fit relies on a non-finite
#: residual being seen) and exact cancellations stay exact (rest stays rest bit for bit). Fused
#: multiply-adds are placed by hand (:func:`_fma`) on the dependency chain of the RK4 stages.
_JIT = dict(cache=True, error_model="numpy", inline="always", boundscheck=False)


@intrinsic
def _fma(typingctx, a, b, c):
    """``a * b + c`` with one rounding (LLVM ``llvm.fma.f64``; a single instruction with FMA3)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        dbl = llvm_ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [dbl], llvm_ir.FunctionType(dbl, [dbl] * 3))
        return builder.call(fn, [context.cast(builder, v, t, types.float64)
                                 for v, t in zip(args, signature.args)])

    return sig, codegen


# ---------------------------------------------------------------------------------------------
# Generic RK4 (any rhs)
# ---------------------------------------------------------------------------------------------

def rk4_step(rhs: Callable[[float, np.ndarray], np.ndarray], t: float, y: np.ndarray,
             h: float) -> np.ndarray:
    """One classical Runge-Kutta 4 step from the Butcher tableau :data:`RK4_A`, :data:`RK4_B`, :data:`RK4_C`.

    Parameters
    ----------
    rhs : callable ``rhs(t, y) -> dy/dt``
        Pure right-hand side; ``y`` and the result have shape ``(n,)``.
    t : float
        Time at the start of the step.
    y : ndarray, shape (n,)
        State at ``t``.
    h : float
        Step size.

    Returns
    -------
    ndarray, shape (n,)
        State at ``t + h``.
    """
    y = np.asarray(y, dtype=float)
    k = np.empty((RK4_N_STAGES, y.size))
    for s in range(RK4_N_STAGES):
        dy = RK4_A[s, :s] @ k[:s] if s else 0.0
        k[s] = rhs(t + RK4_C[s] * h, y + h * dy)
    return y + h * (RK4_B @ k)


def _substeps(dt: float, h_max: float) -> int:
    return max(1, int(np.ceil(dt / h_max - 1e-9)))


def integrate_rk4(rhs: Callable[[float, np.ndarray], np.ndarray], t_out: np.ndarray,
                  y0: np.ndarray, h_max: float) -> np.ndarray:
    """Integrate ``rhs`` with fixed-step RK4 and return the states at the times ``t_out``.

    Each output interval ``[t_out[j], t_out[j+1]]`` is split into ``ceil(dt / h_max)`` equal steps, so
    the step never exceeds ``h_max`` and every output time is hit exactly (uniform ``t_out`` gives a
    uniform step).

    Parameters
    ----------
    t_out : ndarray, shape (n_out,)
        Increasing output times; the integration starts at ``t_out[0]`` with state ``y0``.
    y0 : ndarray, shape (n,)
    h_max : float
        Largest step.

    Returns
    -------
    ndarray, shape (n_out, n)
    """
    t_out = np.asarray(t_out, dtype=float)
    y = np.asarray(y0, dtype=float).copy()
    out = np.empty((t_out.size, y.size))
    out[0] = y
    for j in range(t_out.size - 1):
        n = _substeps(t_out[j + 1] - t_out[j], h_max)
        h = (t_out[j + 1] - t_out[j]) / n
        for m in range(n):
            y = rk4_step(rhs, t_out[j] + m * h, y, h)
        out[j + 1] = y
    return out




@njit(**_JIT)
def _cos_sin_near(c0, s0, d):
    """cos and sin of (beta0 + d) from c0 = cos(beta0), s0 = sin(beta0): angle addition with Taylor
    series of cos d, sin d for |d| <= 0.02 (truncation < 1e-18); libm otherwise."""
    d2 = d * d
    if abs(d) <= 0.002:
        # |d| <= 2 mrad (a yaw rate up to 4 rad/s at 1 ms): truncation < 1e-19
        cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0))
        sd = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0)))
        return c0 * cd - s0 * sd, s0 * cd + c0 * sd
    if abs(d) > 0.02:
        b = np.arctan2(s0, c0) + d
        return np.cos(b), np.sin(b)
    cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0)))
    sd = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 * (1.0 / 5040.0))))
    return c0 * cd - s0 * sd, s0 * cd + c0 * sd


# Hand-fused kernels write the tableau out stage by stage; they rely on it being explicit with one
# non-zero entry per row of A, and on C[1] == C[2] (checked at import).
assert np.count_nonzero(np.tril(RK4_A, -2)) == 0 and np.count_nonzero(np.triu(RK4_A)) == 0
assert RK4_C[0] == 0.0 and RK4_C[1] == RK4_C[2] and RK4_C[3] == 1.0
_A10, _A21, _A32 = float(RK4_A[1, 0]), float(RK4_A[2, 1]), float(RK4_A[3, 2])
_B0, _B1, _B2, _B3 = (float(b) for b in RK4_B)
_C1 = float(RK4_C[1])
#: the heading's cos/sin are carried by angle addition and recomputed from the heading (libm) at the
#: first output time after this many steps (the carried values drift by ~1e-16 a step)
_RESYNC_STEPS = 1000



# ---------------------------------------------------------------------------------------------
# Compiled RK4 of input-driven models
# ---------------------------------------------------------------------------------------------

@njit(**_JIT)
def _inputs_at(t, t_u, U, lo, u):
    """Linear interpolation of the input samples ``U`` (n_u, m) at ``t`` into ``u`` (m,), constant
    outside ``t_u``; the search starts at ``lo`` (times increase along a run). Returns the new ``lo``."""
    n = t_u.size
    m = U.shape[1]
    if t <= t_u[0]:
        for i in range(m):
            u[i] = U[0, i]
        return 0
    if t >= t_u[n - 1]:
        for i in range(m):
            u[i] = U[n - 1, i]
        return lo
    if t_u[lo] > t:
        lo = 0
    while t_u[lo + 1] <= t:
        lo += 1
    w = (t - t_u[lo]) / (t_u[lo + 1] - t_u[lo])
    for i in range(m):
        u[i] = U[lo, i] + w * (U[lo + 1, i] - U[lo, i])
    return lo


@njit(**_JIT)
def _no_rate(t, y, u, p):
    """The stiffness of a model that has none (the step is ``h_max``)."""
    return 0.0


@njit(**_JIT)
def _no_rest(y, u, p, keep):
    """The rest rule of a model that has none: never at rest (every step is integrated)."""
    return False


@njit(**_JIT)
def _rest_until(rest, t, t_end, y, p, t_u, U, lo, u, keep):
    """How far from ``t`` (at most ``t_end``) the model's rest rule holds for the state ``y``:
    ``rest(y, u, p, keep)`` at the inputs at ``t``, at every input sample after ``t`` and before
    ``t_end``, and at the inputs at ``t_end``; the time of the last point where it holds before the
    first where it does not (``t``: not at rest; ``t_end``: all the way). The rule must hold on the
    segment between two points where it holds (a convex set of inputs, e.g. wheels at exactly 0), so
    it holds at every linearly interpolated input up to the time returned. ``keep`` (n,) receives
    the rule's snap: the state at rest is ``keep * y``. Returns ``(tau, lo)``, ``lo`` the inputs'
    search start at ``t``."""
    lo = _inputs_at(t, t_u, U, lo, u)
    if not rest(y, u, p, keep):
        return t, lo
    n = t_u.size
    k = lo
    while k < n and t_u[k] <= t:
        k += 1
    tau = t
    while k < n and t_u[k] < t_end:
        if not rest(y, U[k], p, keep):
            return tau, lo
        tau = t_u[k]
        k += 1
    _inputs_at(t_end, t_u, U, lo, u)
    if rest(y, u, p, keep):
        return t_end, lo
    return tau, lo


@njit(**_JIT)
def integrate_inputs(rhs, t_out, y0, h_max, p, t_u, U, out):
    """Fixed-step RK4 of ``dy/dt = rhs(t, y, u(t), p)`` onto ``t_out``, compiled.

    Parameters
    ----------
    rhs : numba-compiled function ``rhs(t, y, u, p, dy)``
        Writes dy/dt (shape (n,)) into ``dy`` for the state ``y`` (n,), the inputs ``u`` (m,) at ``t``
        and the packed parameters ``p``.
    t_out : ndarray, shape (n_out,)
        Increasing output times; the run starts at ``t_out[0]`` from ``y0`` (n,).
    h_max : float
        Largest step.
    p : ndarray, shape (n_p,)
    t_u, U : ndarray, shapes (n_u,) and (n_u, m)
        Input samples, linearly interpolated (constant outside ``t_u``).
    out : ndarray, shape (n_out, n)
        Filled with the states at ``t_out``. A state that turns non-finite stops the run; the rows
        after it are NaN.

    Returns
    -------
    int
        The number of RK4 steps taken.
    """
    return integrate_inputs_limited(rhs, _no_rate, _no_rest, t_out, y0, h_max, p, t_u, U, out)


@njit(**_JIT)
def _limited_step(rate, t, t_end, y, h_max, p, t_u, U, lo, u):
    """The next step of :func:`integrate_inputs_limited` from ``t`` in the output interval ending at
    ``t_end``: ``(h, last, lo)``, ``last`` when the step ends the interval (then ``h = t_end - t``
    exactly); ``u`` holds the inputs at ``t`` on return, ``lo`` the inputs' search start."""
    rest = t_end - t
    ns = int(np.ceil(rest / h_max - 1e-9))
    if ns < 1:
        ns = 1
    h = rest / ns
    _inputs_at(t + h, t_u, U, lo, u)
    k = rate(t, y, u, p)
    lo = _inputs_at(t, t_u, U, lo, u)
    k = max(k, rate(t, y, u, p))
    if k * h > STABILITY_HK:
        ns = int(np.ceil(rest * k / STABILITY_HK - 1e-9))
        h = rest / ns
    if ns == 1:
        h = rest
    return h, ns == 1, lo


@njit(**_JIT)
def integrate_inputs_limited(rhs, rate, rest, t_out, y0, h_max, p, t_u, U, out):
    """:func:`integrate_inputs` whose step also keeps ``h * rate <= STABILITY_HK``, and that skips
    the stretches where the model is at rest.

    ``rate(t, y, u, p)`` (1/s) bounds the magnitude of the rhs Jacobian's eigenvalues at a state (a
    stiff tyre at low speed); it is evaluated at the start of every step with the inputs at the
    start and at the end of the step, and the step is the largest ``<= h_max`` that keeps the bound
    and divides the rest of the output interval into equal steps (output times are hit exactly).
    A model without stiffness passes a rate of 0: fixed steps of ``ceil(dt / h_max)`` per interval.

    ``rest(y, u, p, keep) -> bool``, the model's rest rule, is asked at the start of every step
    (:func:`_rest_until`): where it holds at the state for the inputs from ``t`` on, the state is
    set to its rest ``keep * y`` (``keep`` (n,), written by the rule: 1 or 0 per state, e.g. a
    regularised Coulomb friction's stick: the velocities to 0) and the run jumps, without
    integrating, to the end of the output interval or to the last input sample where the rule holds
    (the rest must be an equilibrium of ``rhs`` at those inputs, as exact rest is: then the jump is
    what RK4 steps would give, bit for bit). A model without one passes :func:`_no_rest`.
    Returns the number of RK4 steps taken (int; a jump is none).
    """
    n = y0.size
    m = U.shape[1]
    y = y0.copy()
    yt = np.empty(n)
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    u = np.empty(m)
    keep = np.ones(n)
    out[0] = y
    lo = 0
    steps = 0
    for j in range(t_out.size - 1):
        t = t_out[j]
        t_end = t_out[j + 1]
        while t < t_end:
            tau, lo = _rest_until(rest, t, t_end, y, p, t_u, U, lo, u, keep)
            if tau > t:
                for i in range(n):
                    if keep[i] == 0.0:
                        y[i] = 0.0
                t = tau
                continue
            h, last, lo = _limited_step(rate, t, t_end, y, h_max, p, t_u, U, lo, u)
            rhs(t, y, u, p, k1)
            for i in range(n):
                yt[i] = y[i] + h * _A10 * k1[i]
            lo = _inputs_at(t + _C1 * h, t_u, U, lo, u)
            rhs(t + _C1 * h, yt, u, p, k2)
            for i in range(n):
                yt[i] = y[i] + h * _A21 * k2[i]
            rhs(t + _C1 * h, yt, u, p, k3)
            for i in range(n):
                yt[i] = y[i] + h * _A32 * k3[i]
            lo = _inputs_at(t + h, t_u, U, lo, u)
            rhs(t + h, yt, u, p, k4)
            for i in range(n):
                y[i] += h * (_B0 * k1[i] + _B1 * k2[i] + _B2 * k3[i] + _B3 * k4[i])
            t = t_end if last else t + h
            steps += 1
        out[j + 1] = y
        if not np.all(np.isfinite(y)):
            out[j + 2:] = np.nan
            return steps
    return steps


@njit(**_JIT)
def integrate_inputs_tangent(rhs_tangent, rate, rest, t_out, y0, S0, h_max, p, t_u, U, out, dout):
    """:func:`integrate_inputs_limited` and, alongside, the exact derivatives of its discrete RK4
    states with respect to some parameters (the tangent-linear RK4: every stage differentiated, the
    step sizes held as taken: a step size is a function of the state only through the stiffness
    bound, a piecewise-constant choice; likewise whether the rest rule holds). A jump at rest
    snaps the derivatives as it snaps the state (``keep * S``: the derivative of ``keep * y``) and
    leaves them otherwise unchanged (the rest is an equilibrium, so ``rhs_tangent`` gives 0 there).

    Parameters
    ----------
    rhs_tangent : numba-compiled function ``rhs_tangent(t, y, S, u, p, dy, dS)``
        Writes dy/dt (n,) into ``dy`` -- the same numbers as the model's rhs -- and its derivative
        ``dS = f_y S + f_q`` (n, n_q) for the state's derivatives ``S`` (n, n_q) with respect to the
        n_q parameters.
    S0 : ndarray, shape (n, n_q)
        Derivatives of the initial state ``y0``.
    out, dout : ndarray, shapes (n_out, n) and (n_out, n, n_q)
        Filled with the states at ``t_out`` and their derivatives. A state that turns non-finite
        stops the run; the rows after it are NaN in both.

    Returns
    -------
    int
        The number of RK4 steps taken.
    """
    n = y0.size
    m = U.shape[1]
    q = S0.shape[1]
    y = y0.copy()
    S = S0.copy()
    yt = np.empty(n)
    St = np.empty((n, q))
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    K1 = np.empty((n, q))
    K2 = np.empty((n, q))
    K3 = np.empty((n, q))
    K4 = np.empty((n, q))
    u = np.empty(m)
    keep = np.ones(n)
    out[0] = y
    dout[0] = S
    lo = 0
    steps = 0
    for j in range(t_out.size - 1):
        t = t_out[j]
        t_end = t_out[j + 1]
        while t < t_end:
            tau, lo = _rest_until(rest, t, t_end, y, p, t_u, U, lo, u, keep)
            if tau > t:
                for i in range(n):
                    if keep[i] == 0.0:
                        y[i] = 0.0
                        for c in range(q):
                            S[i, c] = 0.0
                t = tau
                continue
            h, last, lo = _limited_step(rate, t, t_end, y, h_max, p, t_u, U, lo, u)
            rhs_tangent(t, y, S, u, p, k1, K1)
            for i in range(n):
                yt[i] = y[i] + h * _A10 * k1[i]
                for c in range(q):
                    St[i, c] = S[i, c] + h * _A10 * K1[i, c]
            lo = _inputs_at(t + _C1 * h, t_u, U, lo, u)
            rhs_tangent(t + _C1 * h, yt, St, u, p, k2, K2)
            for i in range(n):
                yt[i] = y[i] + h * _A21 * k2[i]
                for c in range(q):
                    St[i, c] = S[i, c] + h * _A21 * K2[i, c]
            rhs_tangent(t + _C1 * h, yt, St, u, p, k3, K3)
            for i in range(n):
                yt[i] = y[i] + h * _A32 * k3[i]
                for c in range(q):
                    St[i, c] = S[i, c] + h * _A32 * K3[i, c]
            lo = _inputs_at(t + h, t_u, U, lo, u)
            rhs_tangent(t + h, yt, St, u, p, k4, K4)
            for i in range(n):
                y[i] += h * (_B0 * k1[i] + _B1 * k2[i] + _B2 * k3[i] + _B3 * k4[i])
                for c in range(q):
                    S[i, c] += h * (_B0 * K1[i, c] + _B1 * K2[i, c] + _B2 * K3[i, c] + _B3 * K4[i, c])
            t = t_end if last else t + h
            steps += 1
        out[j + 1] = y
        dout[j + 1] = S
        if not np.all(np.isfinite(y)):
            out[j + 2:] = np.nan
            dout[j + 2:] = np.nan
            return steps
    return steps


@njit(**_JIT)
def integrate_inputs_batch(rhs, t_out, y0, h_max, P, t_u, U, out):
    """:func:`integrate_inputs` for a batch of parameter vectors: P (nb, n_p), out (nb, n_out, n)."""
    for b in range(P.shape[0]):
        integrate_inputs(rhs, t_out, y0, h_max, P[b], t_u, U, out[b])


def check_grid(t_out: np.ndarray, y0: np.ndarray, h_max: float, n_state: int) -> tuple[np.ndarray, np.ndarray]:
    """Contiguous float copies of the output times and the initial state, checked.

    Raises
    ------
    PipelineError
        Times not finite and strictly increasing, a state of the wrong size or not finite, a step
        that is not a positive number.
    """
    from pipeline.errors import PipelineError

    t_out = np.ascontiguousarray(t_out, dtype=float)
    y0 = np.ascontiguousarray(y0, dtype=float)
    if t_out.ndim != 1 or t_out.size < 1 or not np.all(np.isfinite(t_out)) or np.any(np.diff(t_out) <= 0):
        raise PipelineError("simulation times must be a finite, strictly increasing 1-D array")
    if y0.shape != (n_state,) or not np.all(np.isfinite(y0)):
        raise PipelineError(f"initial state must be {n_state} finite numbers")
    if not (h_max > 0 and np.isfinite(h_max)):
        raise PipelineError("the RK4 step must be a positive number", key="model.rk4_step_s")
    return t_out, y0
