"""The common interface of the models fitted across the drives of one robot/surface.

A model is an object of a :class:`Model` subclass, registered by name in :data:`pipeline.models.MODELS`:

* ``applies(robot) -> str | None``: why the model does not apply to a robot (``None``: it applies);
* ``fit(drives, robot, settings) -> FitOutcome``: the parameters shared by all the drives (a failure is
  an outcome with ``ok = False`` and a message, never an exception for a drive the model cannot
  represent);
* ``simulate(outcome, wheels, pose0, t_s, robot, settings) -> path``: the marked point's path
  predicted from a drive's wheel log and its initial pose alone.

The inputs of one drive are a :class:`DriveData`: its wheel log (:class:`WheelLog`, from
``commanded.csv``) and its tracked motion (:class:`Tracked`, from ``trajectory.csv``), both on the log
clock. A predicted path is a DataFrame with :data:`PATH_COLUMNS`.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from pipeline.drives import TAPE_UNCERTAINTY_M
from pipeline.errors import PipelineError

#: wheel order of every per-wheel array
WHEELS = ("FL", "FR", "RL", "RR")
#: columns of a predicted path (the marked point, world frame; yaw of the body)
PATH_COLUMNS = ["t_s", "x_m", "y_m", "v_mps", "yaw_rad"]
#: optional commanded body velocity of commanded.csv (body frame)
BODY_CMD_COLUMNS = ("vx_cmd_mps", "vy_cmd_mps", "omega_cmd_rads")
#: a tracked point that never gets this far from its start gives no initial heading, m
MIN_HEADING_DISTANCE_M = 0.01


@dataclass(frozen=True)
class Settings:
    """Tunables of the models fitted across drives (config sections ``prediction:`` and ``model:``).

    Attributes
    ----------
    rk4_step_s : float
        Largest RK4 step, s.
    heading_distance_m : float
        Initial heading of a prediction: the direction from the first tracked sample to the first one
        this far away, compared with the direction the model predicts there.
    max_nfev : int
        Evaluations of a joint fit (at most).
    slip_speed_floor_mps : float
        Reference-speed floor of the slip model's slips (regularises rest).
    slip_max_step_s : float
        Largest RK4 step of the slip model, s (it shrinks further where the tyres are stiff).
    """

    rk4_step_s: float = 0.001
    heading_distance_m: float = 0.10
    max_nfev: int = 200
    slip_speed_floor_mps: float = 0.01
    slip_max_step_s: float = 0.005

    @classmethod
    def from_params(cls, prediction: Mapping, model: Mapping) -> "Settings":
        from pipeline.config import params_from_section

        return params_from_section(cls, prediction, rk4_step_s=float(model.get("rk4_step_s", cls.rk4_step_s)))


@dataclass(frozen=True)
class WheelLog:
    """A drive's wheel log as a model input (log clock).

    Attributes
    ----------
    t_s : ndarray, shape (n,)
    wheel_m : ndarray, shape (n, 4)
        Wheel displacement ``r_nominal * (angle - angle at start)`` of FL, FR, RL, RR, m.
    speed_mps : ndarray, shape (n, 4)
        Its rate (wheel ground speed at the nominal radius), m/s.
    body_cmd : ndarray, shape (n, 3), or None
        ``vx_cmd_mps, vy_cmd_mps, omega_cmd_rads`` when ``commanded.csv`` has them.
    """

    t_s: np.ndarray
    wheel_m: np.ndarray
    speed_mps: np.ndarray
    body_cmd: np.ndarray | None = None


@dataclass(frozen=True)
class Tracked:
    """A drive's measured motion of the marked point (``trajectory.csv``), log clock.

    ``yaw_rad`` only where the motion source measures a heading (else ``None``).
    """

    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    v_mps: np.ndarray
    s_m: np.ndarray
    yaw_rad: np.ndarray | None = None


@dataclass(frozen=True)
class DriveData:
    """One drive: id, wheel log and tracked motion, cut to the span both cover.

    ``scale_rel_uncertainty``: the relative uncertainty of the tracked path's scale (a video's
    calibration, ``track.json``); ``None`` where the scale is exact (motion capture) or unknown.
    ``marker``: the kind of the tracked point (:func:`pipeline.drives.marker_kind`): drives with the
    same marker share its place on the body.
    ``marker_body_xy_m``: the tracked point's tape-measured place on the body (drive.yaml
    ``marker.body_xy_m``: x forward, y left of the geometric centre, m), ``None`` where not given;
    ``marker_body_xy_uncertainty_m`` its standard deviation per axis (a prior in the fits).
    """

    drive_id: str
    wheels: WheelLog
    tracked: Tracked
    scale_rel_uncertainty: float | None = None
    marker: str = ""
    marker_body_xy_m: tuple[float, float] | None = None
    marker_body_xy_uncertainty_m: float = TAPE_UNCERTAINTY_M
    sync_uncertainty_s: float | None = None


@dataclass(frozen=True)
class Pose:
    """Initial pose of a prediction: the marked point's position (m) and the body's heading (rad)."""

    x_m: float
    y_m: float
    yaw_rad: float


@dataclass
class FitOutcome:
    """The result of a joint fit: parameters shared by the drives, or why there are none.

    Attributes
    ----------
    model : str
    ok : bool
        False when the model does not apply or the fit failed (``message`` says why).
    values, stderr : dict name -> float
        Fitted parameters and their standard errors (``nan`` for a fixed parameter).
    units : dict name -> str
    drives : list of str
        Ids of the drives fitted on.
    n_samples : int
        Tracked samples used.
    residual_rms_m : float
        RMS distance between the modelled and the tracked point over those samples, m.
    message : str
    extra : dict
        Model-specific diagnostics (JSON-serialisable).
    """

    model: str
    ok: bool
    values: dict = field(default_factory=dict)
    stderr: dict = field(default_factory=dict)
    units: dict = field(default_factory=dict)
    drives: list = field(default_factory=list)
    n_samples: int = 0
    residual_rms_m: float = float("nan")
    message: str = ""
    extra: dict = field(default_factory=dict)

    @classmethod
    def from_json(cls, entry: Mapping) -> "FitOutcome":
        """The outcome :meth:`to_json` wrote (``None`` stderr/residual back to ``nan``)."""
        known = {"model", "ok", "message", "parameters", "drives", "n_samples", "residual_rms_m"}
        nan = float("nan")
        params = entry.get("parameters") or []
        return cls(model=str(entry["model"]), ok=bool(entry["ok"]), message=str(entry.get("message", "")),
                   values={p["name"]: float(p["value"]) for p in params},
                   stderr={p["name"]: nan if p.get("stderr") is None else float(p["stderr"]) for p in params},
                   units={p["name"]: p.get("unit", "") for p in params}, drives=list(entry.get("drives") or []),
                   n_samples=int(entry.get("n_samples") or 0),
                   residual_rms_m=nan if entry.get("residual_rms_m") is None else float(entry["residual_rms_m"]),
                   extra={k: v for k, v in entry.items() if k not in known})

    def to_json(self) -> dict:
        params = [{"name": k, "value": float(v), "stderr": _finite_or_none(self.stderr.get(k)),
                   "unit": self.units.get(k, "")} for k, v in self.values.items()]
        return {"model": self.model, "ok": self.ok, "message": self.message, "parameters": params,
                "drives": list(self.drives), "n_samples": int(self.n_samples),
                "residual_rms_m": _finite_or_none(self.residual_rms_m), **self.extra}


def _finite_or_none(x):
    return float(x) if x is not None and np.isfinite(x) else None


class Model(ABC):
    """One model fitted across drives (see the module docstring)."""

    #: the model's name in prediction.csv / prediction.json
    name: str = ""
    #: fitted across drives (False: nominal parameters, nothing to fit)
    fitted: bool = True

    def applies(self, robot: Mapping) -> str | None:
        """Why the model does not apply to ``robot`` (``None``: it applies)."""
        return None

    @abstractmethod
    def fit(self, drives: Sequence[DriveData], robot: Mapping, settings: Settings) -> FitOutcome:
        """Parameters shared by ``drives`` (never raises for a drive the model cannot represent)."""

    @abstractmethod
    def simulate(self, outcome: FitOutcome, wheels: WheelLog, pose0: Pose, t_s: np.ndarray,
                 robot: Mapping, settings: Settings) -> pd.DataFrame:
        """The marked point's path (:data:`PATH_COLUMNS`) at ``t_s`` from the wheel log and ``pose0``."""

    def for_drive(self, outcome: FitOutcome, d: DriveData) -> FitOutcome:
        """The outcome to predict drive ``d`` with (a model whose parameters depend on the drive's
        marker picks them here); the outcome itself by default."""
        return outcome

    def initial_pose(self, outcome: FitOutcome, d: DriveData, robot: Mapping, settings: Settings) -> Pose:
        """A drive's initial pose for a prediction: its first tracked point, and the heading that
        aligns the predicted early path with the tracked one (:func:`heading_alignment`; the measured
        yaw where the motion source has one). The models are invariant under a rotation about the
        start point, so one run from heading 0 gives the alignment."""
        tr = d.tracked
        x0, y0 = float(tr.x_m[0]), float(tr.y_m[0])
        if tr.yaw_rad is not None:
            return Pose(x0, y0, float(tr.yaw_rad[0]))
        p = self.simulate(outcome, d.wheels, Pose(x0, y0, 0.0), tr.t_s, robot, settings)
        return Pose(x0, y0, heading_alignment(tr, p["x_m"].to_numpy(), p["y_m"].to_numpy(),
                                              settings.heading_distance_m))


# ---------------------------------------------------------------------------------------------
# Drive data from the stage tables
# ---------------------------------------------------------------------------------------------

def drive_data(drive_id: str, trajectory: pd.DataFrame, commanded: pd.DataFrame) -> DriveData:
    """A :class:`DriveData` from ``trajectory.csv`` and ``commanded.csv``, cut to their shared span.

    Raises
    ------
    PipelineError
        A missing column, non-finite values, or fewer than 4 tracked samples inside the wheel log.
    """
    for frame, cols, name in ((trajectory, ("t_s", "x_m", "y_m", "s_m", "v_mps"), "trajectory.csv"),
                              (commanded, ("t_s", *(f"{w}_m" for w in WHEELS)), "commanded.csv")):
        for c in cols:
            if c not in frame.columns:
                raise PipelineError(f"{name}: column missing", key=c, drive=drive_id)
    tc = commanded["t_s"].to_numpy(float)
    wheel = np.column_stack([commanded[f"{w}_m"].to_numpy(float) for w in WHEELS])
    if tc.size < 3 or np.any(np.diff(tc) <= 0) or not np.all(np.isfinite(wheel)):
        raise PipelineError("commanded.csv: t_s must increase over >= 3 rows of finite wheel displacements",
                            key="t_s", drive=drive_id)
    speed = np.column_stack([np.gradient(wheel[:, i], tc) for i in range(4)])
    body = None
    if all(c in commanded.columns for c in BODY_CMD_COLUMNS):
        body = np.column_stack([commanded[c].to_numpy(float) for c in BODY_CMD_COLUMNS])
    t = trajectory["t_s"].to_numpy(float)
    inside = (t >= tc[0]) & (t <= tc[-1])
    if inside.sum() < 4:
        raise PipelineError("trajectory.csv and commanded.csv share fewer than 4 samples", key="t_s",
                            drive=drive_id)
    col = lambda c: trajectory[c].to_numpy(float)[inside]  # noqa: E731
    yaw = col("yaw_rad") if "yaw_rad" in trajectory.columns else None
    if yaw is not None and not np.all(np.isfinite(yaw)):
        yaw = None
    tracked = Tracked(t_s=t[inside], x_m=col("x_m"), y_m=col("y_m"), v_mps=col("v_mps"), s_m=col("s_m"),
                      yaw_rad=yaw)
    for name in ("x_m", "y_m"):
        if not np.all(np.isfinite(getattr(tracked, name))):
            raise PipelineError("trajectory.csv: non-finite values", key=name, drive=drive_id)
    return DriveData(drive_id=drive_id, wheels=WheelLog(t_s=tc, wheel_m=wheel, speed_mps=speed, body_cmd=body),
                     tracked=tracked)


# ---------------------------------------------------------------------------------------------
# The initial pose of a prediction
# ---------------------------------------------------------------------------------------------

def rotate_about(x_m: np.ndarray, y_m: np.ndarray, x0: float, y0: float, angle_rad: float):
    """Points rotated by ``angle_rad`` about ``(x0, y0)``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    dx, dy = x_m - x0, y_m - y0
    return x0 + c * dx - s * dy, y0 + s * dx + c * dy


def heading_alignment(tracked: Tracked, x_m: np.ndarray, y_m: np.ndarray, distance_m: float) -> float:
    """The rotation (rad) about the start that turns a predicted path onto the tracked one's early part.

    The predicted path ``x_m, y_m`` (at the tracked times, same start point) was made with heading 0;
    the returned angle is the initial heading that makes its displacement at the first tracked
    sample ``distance_m`` from the start point the same direction as the tracked one (half the
    largest distance from the start where the point never gets that far, e.g. a marker off the centre
    of a robot turning on the spot). A drive with a
    measured heading (``yaw_rad``) needs no alignment: its first yaw is the heading.

    Raises
    ------
    PipelineError
        The tracked point never moves :data:`MIN_HEADING_DISTANCE_M` from its start.
    """
    if tracked.yaw_rad is not None:
        return float(tracked.yaw_rad[0])
    d = np.hypot(tracked.x_m - tracked.x_m[0], tracked.y_m - tracked.y_m[0])
    if d.max() < MIN_HEADING_DISTANCE_M:
        raise PipelineError(f"the tracked point never moves {MIN_HEADING_DISTANCE_M} m from its start: no "
                            "initial heading", key="prediction.heading_distance_m")
    far = np.flatnonzero(d >= min(distance_m, 0.5 * d.max()))
    k = far[0]
    a_track = np.arctan2(tracked.y_m[k] - tracked.y_m[0], tracked.x_m[k] - tracked.x_m[0])
    a_pred = np.arctan2(y_m[k] - y_m[0], x_m[k] - x_m[0])
    return float(np.angle(np.exp(1j * (a_track - a_pred))))


def combine_measurements(a: float, sd_a: float, b: float, sd_b: float) -> float:
    """Inverse-variance mean of two measurements ``a`` and ``b`` of one quantity. An uncertainty
    that is not a finite positive number is unknown: the other measurement alone then (``a`` where
    both are unknown). A fit's standard error of exactly 0 means its data did not determine the
    quantity (the pseudo-inverse's null space), not that it is exact."""
    known_a, known_b = np.isfinite(sd_a) and sd_a > 0.0, np.isfinite(sd_b) and sd_b > 0.0
    if not known_a:
        return float(b) if known_b else float(a)
    if not known_b:
        return float(a)
    wa, wb = sd_a ** -2, sd_b ** -2
    return float((wa * a + wb * b) / (wa + wb))


def path_frame(t_s: np.ndarray, x_m: np.ndarray, y_m: np.ndarray, yaw_rad: np.ndarray) -> pd.DataFrame:
    """A predicted path with its speed (central differences of the positions)."""
    vx = np.gradient(x_m, t_s) if t_s.size > 1 else np.zeros_like(x_m)
    vy = np.gradient(y_m, t_s) if t_s.size > 1 else np.zeros_like(y_m)
    return pd.DataFrame({"t_s": t_s, "x_m": x_m, "y_m": y_m, "v_mps": np.hypot(vx, vy),
                         "yaw_rad": yaw_rad}, columns=PATH_COLUMNS)
