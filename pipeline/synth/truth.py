"""Truth simulator of the synthetic drives: a LEO Rover richer than the paper's model.

Independent of :mod:`pipeline.models` (the model under test) by construction: it shares no code
and makes different modelling choices.

* Planar rigid body (x, y, yaw, body-frame vx, vy, yaw rate) on four wheels with their own spin
  degrees of freedom (wheel inertia ``J``).
* Each wheel's motor follows a commanded wheel speed with a PI controller (as the LEO Rover
  firmware does), smoothly saturated at a torque limit, with back-calculation anti-windup.
* Tyre forces from the Pacejka magic formula on the combined theoretical slip vector
  ``(kappa, s_y)``; the force points along the slip vector and its magnitude never exceeds
  ``mu * N`` (a friction circle). Lateral friction is part of it (skid-steer turns scrub).
* Rolling resistance as a force on the body at each contact, opposing the contact's rolling
  velocity (so the tyre must carry a small traction force even when cruising).
* A loaded rolling radius ``r_e`` below the nominal 0.064 m: the wheels "run ahead" of the
  body when the displacement is computed from wheel angles with the nominal radius.
* Integrated with :func:`scipy.integrate.solve_ivp` (LSODA, stiff-aware, tight tolerances),
  piecewise between the breakpoints of the command profile.

State vector (18): ``x_m, y_m, yaw_rad, vx_mps, vy_mps, r_rads, omega[4] (rad/s), theta[4] (rad),
z[4] (rad, PI integrator)``, wheels in the order FL, FR, RL, RR.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy.integrate import solve_ivp

G_MPS2 = 9.81
WHEELS = ("FL", "FR", "RL", "RR")
N_STATE = 18
# Integration tolerances (issue 3: tight, not the project's RK4).
RTOL = 1e-8
ATOL = 1e-10
MAX_STEP_S = 0.01


@dataclass(frozen=True)
class VehicleParams:
    """LEO Rover body, wheels, motors and tyres (SI units)."""

    weight_N: float = 61.0
    wheelbase_m: float = 0.305
    track_m: float = 0.358
    body_length_m: float = 0.414
    body_width_m: float = 0.438
    nominal_wheel_radius_m: float = 0.064     # what the firmware and the log assume
    rolling_radius_m: float = 0.0605          # true loaded (effective) rolling radius
    wheel_inertia_kgm2: float = 3e-3          # wheel + reflected motor rotor inertia
    bearing_damping_Nms: float = 1e-4         # viscous friction in the drive train
    com_x_m: float = 0.0                      # centre of mass ahead of the geometric centre
    # tyre: Pacejka magic formula F = N * mu * sin(C atan(B s - E (B s - atan(B s))))
    mu: float = 0.7
    pacejka_B: float = 10.0
    pacejka_C: float = 1.9
    pacejka_E: float = 0.97
    slip_speed_floor_mps: float = 0.01        # v0 in the slip denominator (regularises rest)
    rolling_resistance: float = 0.03          # force coefficient f: F_rr = f N per wheel
    rolling_speed_scale_mps: float = 0.005    # smoothing of sign(v) of rolling resistance
    # wheel-speed PI controller (per wheel)
    kp_Nms: float = 0.15                      # N m per rad/s
    ki_Nm: float = 1.5                        # N m per rad
    torque_limit_Nm: float = 0.4
    antiwindup_s: float = 0.05

    @property
    def mass_kg(self) -> float:
        return self.weight_N / G_MPS2

    @property
    def yaw_inertia_kgm2(self) -> float:
        return self.mass_kg * (self.body_length_m ** 2 + self.body_width_m ** 2) / 12.0

    def wheel_positions_m(self) -> np.ndarray:
        """Contact points in the body frame (x forward, y left), shape (4, 2), FL FR RL RR,
        relative to the centre of mass."""
        a, b = self.wheelbase_m / 2, self.track_m / 2
        xy = np.array([[a, b], [a, -b], [-a, b], [-a, -b]], dtype=float)
        xy[:, 0] -= self.com_x_m
        return xy

    def normal_loads_N(self) -> np.ndarray:
        """Static normal loads of FL FR RL RR, shape (4,) (moment balance about the CoM)."""
        a = self.wheelbase_m / 2
        front = self.weight_N * (a + self.com_x_m) / (2 * a) / 2
        rear = self.weight_N / 2 - front
        return np.array([front, front, rear, rear])


@dataclass(frozen=True)
class CommandProfile:
    """Commanded wheel speeds as piecewise-linear breakpoints.

    ``t_s`` increasing (s); ``left_mps`` / ``right_mps`` the commanded ground speed of each side
    at those times; the firmware turns it into a wheel speed with the nominal radius. Before the
    first and after the last breakpoint the command holds the end values.
    """

    t_s: tuple[float, ...]
    left_mps: tuple[float, ...]
    right_mps: tuple[float, ...]

    def __post_init__(self):
        if not (len(self.t_s) == len(self.left_mps) == len(self.right_mps) >= 2):
            raise ValueError("command profile needs >= 2 breakpoints of equal length")
        if np.any(np.diff(self.t_s) <= 0):
            raise ValueError("command profile times must increase")

    @staticmethod
    def trapezoid(t_start_s: float, ramp_up_s: float, cruise_s: float, ramp_down_s: float,
                  left_mps: float, right_mps: float | None = None) -> "CommandProfile":
        """Ramp up, cruise, ramp down (one side may differ for a turn)."""
        right_mps = left_mps if right_mps is None else right_mps
        t0 = t_start_s
        t = (0.0, t0, t0 + ramp_up_s, t0 + ramp_up_s + cruise_s,
             t0 + ramp_up_s + cruise_s + ramp_down_s)
        return CommandProfile(t_s=t, left_mps=(0.0, 0.0, left_mps, left_mps, 0.0),
                              right_mps=(0.0, 0.0, right_mps, right_mps, 0.0))

    def scaled(self, factor: float) -> "CommandProfile":
        """The same profile with all times multiplied by ``factor``."""
        return CommandProfile(tuple(t * factor for t in self.t_s), self.left_mps, self.right_mps)

    @property
    def motion_span_s(self) -> tuple[float, float]:
        """First and last time at which a command is non-zero (ramps included)."""
        v = np.abs(np.array(self.left_mps)) + np.abs(np.array(self.right_mps))
        nz = np.flatnonzero(v > 0)
        if nz.size == 0:
            return (self.t_s[0], self.t_s[0])
        i0, i1 = max(nz[0] - 1, 0), min(nz[-1] + 1, len(v) - 1)
        return (self.t_s[i0], self.t_s[i1])

    def side_speeds_mps(self, t_s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        return (np.interp(t_s, self.t_s, self.left_mps), np.interp(t_s, self.t_s, self.right_mps))

    def wheel_cmd_rads(self, t_s: np.ndarray | float, radius_m: float) -> np.ndarray:
        """Commanded wheel speeds FL FR RL RR, shape (4,) or (4, n), rad/s."""
        left, right = self.side_speeds_mps(t_s)
        return np.stack([left, right, left, right]) / radius_m


@dataclass(frozen=True)
class InitialPose:
    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0


def magic_formula(s: np.ndarray, B: float, C: float, E: float) -> np.ndarray:
    """Pacejka's magic formula normalised to a peak of 1 (multiply by mu N)."""
    bs = B * s
    return np.sin(C * np.arctan(bs - E * (bs - np.arctan(bs))))


def wheel_quantities(t_s: float | np.ndarray, y: np.ndarray, params: VehicleParams,
                     profile: CommandProfile) -> dict[str, np.ndarray]:
    """Everything the right-hand side computes, for states ``y`` of shape (18,) or (18, n).

    Returns a dict of arrays of shape (4,) or (4, n) (per wheel FL FR RL RR) unless noted:
    ``cmd_rads``, ``torque_Nm``, ``torque_unsat_Nm``, ``kappa`` (longitudinal slip),
    ``s_y`` (lateral slip), ``Fx_N``, ``Fy_N`` (tyre forces in the body frame),
    ``Frr_N`` (rolling resistance on the body), ``vx_contact_mps``, ``vy_contact_mps``.
    """
    p = params
    vx, vy, r = y[3], y[4], y[5]
    omega, z = y[6:10], y[14:18]
    pos = p.wheel_positions_m()
    xk = pos[:, 0].reshape((4,) + (1,) * (np.ndim(vx)))
    yk = pos[:, 1].reshape((4,) + (1,) * (np.ndim(vx)))
    if np.ndim(vx) == 0:
        xk, yk = pos[:, 0], pos[:, 1]
    normal = p.normal_loads_N().reshape(xk.shape)
    # contact-point velocities in the body frame
    vxc = vx - r * yk
    vyc = vy + r * xk
    # theoretical slip: rolling speed difference over a smooth reference speed
    roll = omega * p.rolling_radius_m
    ref = np.sqrt(0.5 * (roll ** 2 + vxc ** 2) + p.slip_speed_floor_mps ** 2)
    kappa = (roll - vxc) / ref
    s_y = -vyc / ref
    s_mag = np.sqrt(kappa ** 2 + s_y ** 2 + 1e-18)
    f_mag = normal * p.mu * magic_formula(s_mag, p.pacejka_B, p.pacejka_C, p.pacejka_E)
    fx = f_mag * kappa / s_mag
    fy = f_mag * s_y / s_mag
    frr = -p.rolling_resistance * normal * vxc / np.sqrt(vxc ** 2 + p.rolling_speed_scale_mps ** 2)
    # PI wheel-speed controller with smooth saturation
    cmd = profile.wheel_cmd_rads(t_s, p.nominal_wheel_radius_m)
    err = cmd - omega
    tau_u = p.kp_Nms * err + p.ki_Nm * z
    tau = p.torque_limit_Nm * np.tanh(tau_u / p.torque_limit_Nm)
    return dict(cmd_rads=cmd, err_rads=err, torque_Nm=tau, torque_unsat_Nm=tau_u, kappa=kappa,
                s_y=s_y, Fx_N=fx, Fy_N=fy, Frr_N=frr, vx_contact_mps=vxc, vy_contact_mps=vyc,
                xk=xk, yk=yk)


def rhs(t_s: float, y: np.ndarray, params: VehicleParams, profile: CommandProfile) -> np.ndarray:
    """Time derivative of the 18-state vector (see module docstring)."""
    p = params
    q = wheel_quantities(t_s, y, p, profile)
    yaw, vx, vy, r = y[2], y[3], y[4], y[5]
    omega = y[6:10]
    fx_body = q["Fx_N"] + q["Frr_N"]
    fy_body = q["Fy_N"]
    m = p.mass_kg
    dy = np.empty_like(y)
    c, s = np.cos(yaw), np.sin(yaw)
    dy[0] = vx * c - vy * s
    dy[1] = vx * s + vy * c
    dy[2] = r
    dy[3] = fx_body.sum(axis=0) / m + r * vy
    dy[4] = fy_body.sum(axis=0) / m - r * vx
    dy[5] = (q["xk"] * fy_body - q["yk"] * fx_body).sum(axis=0) / p.yaw_inertia_kgm2
    dy[6:10] = (q["torque_Nm"] - q["Fx_N"] * p.rolling_radius_m
                - p.bearing_damping_Nms * omega) / p.wheel_inertia_kgm2
    dy[10:14] = omega
    # back-calculation anti-windup: the integrator stops growing while the torque saturates
    dy[14:18] = q["err_rads"] + (q["torque_Nm"] - q["torque_unsat_Nm"]) / (p.ki_Nm * p.antiwindup_s)
    return dy


@dataclass
class TruthSolution:
    """Dense truth over ``[0, t_end_s]`` of simulation time (s).

    ``state(t)`` gives shape (18, n) for an array ``t`` (or (18,) for a scalar).
    """

    params: VehicleParams
    profile: CommandProfile
    t_end_s: float
    segments: list = field(repr=False)
    breaks_s: np.ndarray = field(repr=False)
    n_rhs: int = 0

    def state(self, t_s: np.ndarray | float) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        if np.any(t < -1e-12) or np.any(t > self.t_end_s + 1e-9):
            raise ValueError(f"truth requested outside [0, {self.t_end_s}] s")
        out = np.empty((N_STATE, t.size))
        idx = np.clip(np.searchsorted(self.breaks_s, t, side="right") - 1, 0, len(self.segments) - 1)
        for i in np.unique(idx):
            sel = idx == i
            out[:, sel] = self.segments[i](t[sel])
        return out[:, 0] if np.ndim(t_s) == 0 else out

    def quantities(self, t_s: np.ndarray) -> dict[str, np.ndarray]:
        """Per-wheel forces, slips, torques at times ``t_s`` (see :func:`wheel_quantities`)."""
        return wheel_quantities(np.asarray(t_s, float), self.state(np.asarray(t_s, float)),
                                self.params, self.profile)

    def point_world(self, t_s: np.ndarray, body_xy_m: Sequence[float]) -> dict[str, np.ndarray]:
        """World position and velocity of a body point given relative to the geometric centre.

        Returns ``x_m, y_m, vx_mps, vy_mps, yaw_rad`` arrays of shape (n,).
        """
        y = self.state(np.asarray(t_s, float))
        bx = body_xy_m[0] - self.params.com_x_m
        by = body_xy_m[1]
        yaw, vx, vy, r = y[2], y[3], y[4], y[5]
        c, s = np.cos(yaw), np.sin(yaw)
        # body-frame velocity of the point, then rotate to the world
        pvx, pvy = vx - r * by, vy + r * bx
        return dict(x_m=y[0] + c * bx - s * by, y_m=y[1] + s * bx + c * by,
                    vx_mps=c * pvx - s * pvy, vy_mps=s * pvx + c * pvy, yaw_rad=yaw)


def simulate_truth(params: VehicleParams, profile: CommandProfile, t_end_s: float,
                   pose: InitialPose = InitialPose(), *, method: str = "LSODA",
                   rtol: float = RTOL, atol: float = ATOL) -> TruthSolution:
    """Integrate the truth model from rest at ``pose`` over ``[0, t_end_s]`` seconds.

    The geometric centre of the robot starts at ``pose``; integration restarts at every
    breakpoint of the command profile (where the command has a kink).
    """
    y0 = np.zeros(N_STATE)
    c, s = np.cos(pose.yaw_rad), np.sin(pose.yaw_rad)
    y0[0] = pose.x_m + c * params.com_x_m
    y0[1] = pose.y_m + s * params.com_x_m
    y0[2] = pose.yaw_rad
    breaks = sorted({0.0, float(t_end_s), *[t for t in profile.t_s if 0.0 < t < t_end_s]})
    segments, n_rhs = [], 0
    for t0, t1 in zip(breaks[:-1], breaks[1:]):
        sol = solve_ivp(rhs, (t0, t1), y0, method=method, rtol=rtol, atol=atol,
                        max_step=MAX_STEP_S, dense_output=True, args=(params, profile))
        if not sol.success:
            raise RuntimeError(f"truth integration failed on [{t0}, {t1}] s: {sol.message}")
        segments.append(sol.sol)
        n_rhs += sol.nfev
        y0 = sol.y[:, -1]
    return TruthSolution(params=params, profile=profile, t_end_s=float(t_end_s), segments=segments,
                         breaks_s=np.array(breaks[:-1]), n_rhs=n_rhs)
