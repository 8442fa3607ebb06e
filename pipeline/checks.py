"""Named checks: what a stage saw that makes its numbers doubtful, and how to fix it.

On a real drive there is no ground truth; a user has only our numbers and our warnings. A
:class:`Check` is one such warning: a stable ``name`` (snake_case, listed in :data:`CATALOGUE`
and in ``docs/formats.md``), a ``severity`` (``info`` < ``warning`` < ``error``), a ``message``
with the figures that triggered it and a ``hint`` saying what to fix. Each stage writes the checks
it can see into its JSON output as ``checks: [...]`` (see :func:`checks_json`); the drive report
shows them on top, the study counts them per drive.

A check is not an exception: the stage still writes its result (a broken *input* raises
:class:`pipeline.errors.PipelineError` instead). A stage that fails can name the upstream checks
that explain the failure (:func:`explain`).

Usage in a stage::

    from pipeline.checks import Check, checks_json
    found = []
    if lost_run_s > limit_s:
        found.append(Check("marker_lost_run", "warning", f"marker lost for {lost_run_s:.2f} s ...",
                           "re-click marker.center_px ...", stage="track",
                           figures={"lost_run_s": lost_run_s}))
    out["checks"] = checks_json(found)
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from pipeline.errors import PipelineError

SEVERITIES = ("info", "warning", "error")
_RANK = {s: i for i, s in enumerate(SEVERITIES)}

# Every check a stage may emit: name -> (stage, what it means). A name is stable once published
# (users grep for it, tests assert on it); docs/formats.md lists the same names. Keep one block
# per stage so that helpers adding checks to different stages do not touch the same lines.
CATALOGUE: dict[str, tuple[str, str]] = {
    # track (track.json): the calibration, first seen by the track stage
    "calibration_residual": ("track", "the calibration points do not fit one plane mapping"),
    "calibration_point_order": ("track", "image and world points are not in the same order"),
    "calibration_scale_implausible": ("track", "metres per pixel do not fit the robot's size "
                                      "in the image"),

    # track (track.json): the marker's track
    "marker_lost_run": ("track", "the marker was lost for a long run of frames"),
    "marker_lost_fraction": ("track", "the marker was lost in a large part of the video"),
    "marker_jump": ("track", "the tracked point jumps further than the robot can move in a frame"),
    "marker_rejected": ("track", "matches that scored like the marker were rejected by the "
                        "lost-target tests (background, look-alikes, appearance, motion)"),

    # sync (sync.json): the first stage that sees the track and the wheels together
    "marker_static": ("sync", "the tracked point hardly moves although the wheels turn: the click "
                      "may be on the floor, not the marker"),
    "sync_uncertain": ("sync", "the clock offset is uncertain"),
    "sync_candidates_disagree": ("sync", "the offset estimates disagree"),

    # trajectory (trajectory.json)
    "speed_beyond_limit": ("trajectory", "tracked speed above the robot's limit"),
    "acceleration_beyond_limit": ("trajectory", "tracked acceleration above the robot's limit"),

    # slip (slip.json)
    "cruise_slip_constant": ("slip", "constant cruise slip with speed gain far from 1: a scale or "
                             "wheel radius error, not slip"),
    "wheels_static": ("slip", "the wheels hardly turn while the tracked body travels"),
    "wheels_backwards": ("slip", "the wheels turn backwards while the tracked body travels"),

    # surfaces (study/surfaces.json, the fold fits): the fits across drives
    "marker_place_disagrees": ("surfaces", "a drive's tape-measured marker place (marker.body_xy_m) is "
                               "more than 3 of its uncertainties from the place the fit found"),
    "clock_shift_disagrees": ("surfaces", "the fit across the drives shifts a drive's clock by more than 3 "
                              "of its sync's uncertainties (or to the fit's bound) from sync.json's offset"),

    # fit (fit.json): the paper's torque fit
    "torque_knots_reduced": ("fit", "the torque course has fewer knots or parameters than placed: "
                             "the drive does not determine the others"),

    # predict (prediction.json): a drive predicted from the other drives of its robot/surface
    "prediction_outside_training": ("predict", "the drive drives beyond its training drives' envelope "
                                    "(speed, acceleration, yaw rate, turn tightness, lateral "
                                    "acceleration from the wheels): its prediction is an extrapolation"),
}


@dataclass(frozen=True)
class Check:
    """One named finding of a stage.

    Parameters
    ----------
    name : str
        Stable identifier, a key of :data:`CATALOGUE`.
    severity : str
        ``info``, ``warning`` or ``error`` (``error``: the stage's numbers are wrong, not just
        doubtful).
    message : str
        What was seen, with its figures (``marker lost for 0.97 s (29 frames) from 1.20 s``).
    hint : str
        The likely fix (``re-click marker.center_px on the marker's centre in frame 0``).
    stage : str, optional
        The stage that emitted it; defaults to the catalogue's stage.
    figures : dict, optional
        The check's numbers, machine-readable (units in the key names).
    """

    name: str
    severity: str
    message: str
    hint: str
    stage: str | None = None
    figures: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if self.name not in CATALOGUE:
            raise ValueError(f"unknown check name {self.name!r}: add it to pipeline.checks.CATALOGUE "
                             f"and docs/formats.md")
        if self.severity not in _RANK:
            raise ValueError(f"check {self.name}: severity must be one of {SEVERITIES}, "
                             f"got {self.severity!r}")
        if not self.message or not self.hint:
            raise ValueError(f"check {self.name}: a message and a hint are required")
        if self.stage is None:
            object.__setattr__(self, "stage", CATALOGUE[self.name][0])

    def to_json(self) -> dict:
        out = {"name": self.name, "severity": self.severity, "stage": self.stage,
               "message": self.message, "hint": self.hint}
        if self.figures:
            out["figures"] = dict(self.figures)
        return out

    def line(self) -> str:
        """One line for logs and error messages: ``warning marker_lost_run (track): ... Fix: ...``."""
        return f"{self.severity} {self.name} ({self.stage}): {self.message}. Fix: {self.hint}"

    @staticmethod
    def from_json(data: Mapping, *, file: str | Path | None = None, drive: str | None = None) -> "Check":
        """A check read back from a stage JSON (names unknown to this version are kept)."""
        try:
            name, severity = str(data["name"]), str(data["severity"])
            message, hint = str(data["message"]), str(data.get("hint", ""))
        except (KeyError, TypeError):
            raise PipelineError("expected each entry of 'checks' to be an object with name, "
                                "severity, message and hint", drive=drive, file=file,
                                key="checks") from None
        if severity not in _RANK:
            raise PipelineError(f"check {name}: severity {severity!r} is not one of {SEVERITIES}",
                                drive=drive, file=file, key="checks")
        check = object.__new__(Check)
        for k, v in (("name", name), ("severity", severity), ("message", message),
                     ("hint", hint or "—"), ("stage", data.get("stage")),
                     ("figures", dict(data.get("figures") or {}))):
            object.__setattr__(check, k, v)
        return check


@dataclass(frozen=True)
class CheckParams:
    """Thresholds of the checks (config section ``checks:``; see config/schemas/config.schema.yaml)."""

    max_lost_run_s: float = 0.5
    max_lost_fraction: float = 0.2
    jump_radii: float = 2.0
    calibration_residual_px: float = 2.0
    speed_margin: float = 0.25
    accel_margin: float = 0.5
    static_fraction: float = 0.2
    sync_uncertainty_s: float = 0.05
    cruise_slip: float = 0.1
    cruise_slip_spread: float = 0.5
    speed_gain_tolerance: float = 0.1
    envelope_margin: float = 0.1

    @classmethod
    def from_config(cls, section: Mapping | None) -> "CheckParams":
        from pipeline.config import params_from_section

        return params_from_section(cls, section or {})


def sort_checks(checks: Iterable[Check]) -> list[Check]:
    """Worst first, then by stage order of the catalogue, then by name."""
    order = {s: i for i, s in enumerate(dict.fromkeys(st for st, _ in CATALOGUE.values()))}
    return sorted(checks, key=lambda c: (-_RANK[c.severity], order.get(c.stage, len(order)), c.name))


def checks_json(checks: Iterable[Check]) -> list[dict]:
    """The ``checks`` list of a stage JSON, worst first."""
    return [c.to_json() for c in sort_checks(checks)]


def read_checks(data: Mapping, *, file: str | Path | None = None,
                drive: str | None = None) -> list[Check]:
    """The checks of a stage JSON already read (an absent ``checks`` key is no checks)."""
    raw = data.get("checks", [])
    if raw is None:
        return []
    if not isinstance(raw, list):
        raise PipelineError("expected 'checks' to be a list", drive=drive, file=file, key="checks")
    return [Check.from_json(item, file=file, drive=drive) for item in raw]


def read_checks_file(path: str | Path, *, drive: str | None = None) -> list[Check]:
    """The checks of a stage JSON file (see :func:`read_checks`)."""
    from pipeline.io import read_json_object

    return read_checks(read_json_object(path, drive=drive), file=path, drive=drive)


# Stage JSONs of a drive's results folder that carry checks, in stage order.
CHECK_FILES = ("track.json", "sync.json", "trajectory.json", "slip.json", "fit.json", "comparison.json")
#: ... and with the prediction's (prediction.json): every check of a drive, for its report and the study
#: (a fit across drives cites CHECK_FILES only: a drive's prediction comes after the fits it could explain)
DRIVE_CHECK_FILES = (*CHECK_FILES, "prediction.json")


def checks_in_folder(folder: str | Path, *, drive: str | None = None,
                     names: Sequence[str] = CHECK_FILES) -> list[Check]:
    """Every check in a drive's results folder (the stage JSONs that exist there)."""
    folder = Path(folder)
    return [c for name in names if (folder / name).is_file()
            for c in read_checks_file(folder / name, drive=drive)]


def explain_drives(problem: str, folders: Mapping[str, str | Path]) -> str:
    """``problem`` with the warning/error checks of several drives (``drive id -> results folder``),
    each prefixed with its drive: for stages that fit across drives."""
    upstream = []
    for drive, folder in sorted(folders.items()):
        for c in checks_in_folder(folder, drive=drive):
            upstream.append(Check.from_json({**c.to_json(), "message": f"drive {drive}: {c.message}"}))
    return explain(problem, upstream)


def worst(checks: Iterable[Check]) -> str | None:
    """The highest severity among ``checks``, or None."""
    ranks = [_RANK[c.severity] for c in checks]
    return SEVERITIES[max(ranks)] if ranks else None


def count_by_severity(checks: Iterable[Check]) -> dict[str, int]:
    """``{"error": n, "warning": n, "info": n}``."""
    counts = {s: 0 for s in reversed(SEVERITIES)}
    for c in checks:
        counts[c.severity] += 1
    return counts


def explain(problem: str, upstream: Sequence[Check], *, at_least: str = "warning") -> str:
    """``problem`` followed by the upstream checks (of ``at_least`` that severity) that may explain it.

    A stage that fails (a fit that does not converge) uses this so that its message names the
    cause a user can fix (``marker_lost_run`` in the track stage), not only the symptom.
    """
    relevant = [c for c in sort_checks(upstream) if _RANK[c.severity] >= _RANK[at_least]]
    if not relevant:
        return problem
    return problem + "; upstream checks that may explain it: " + "; ".join(c.line() for c in relevant)


def log_checks(logger, checks: Iterable[Check]) -> None:
    """Log each check at its severity (info/warning/error) on the stage's log."""
    for c in sort_checks(checks):
        getattr(logger, c.severity)("check %s", c.line())
