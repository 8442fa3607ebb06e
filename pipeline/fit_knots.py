"""Knots of the torque fit: where they go, which the drive cannot support or determine.

:func:`place_knots` puts knots at the slip stage's phases, :func:`drop_unsupported_knots` removes
those over a gap in the track, :func:`weakest_parameters` names the parameters a fit's Jacobian
does not determine (a rank-revealing QR), :func:`knot_reduction_checks` reports what the fit
left out (``torque_knots_reduced``). Used by :mod:`pipeline.fit`.
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

def phase_segments(t_s: np.ndarray, phase: Sequence[str]) -> list[tuple[str, float, float]]:
    """Contiguous phase runs as ``[(phase, t_start_s, t_end_s)]``; a run ends where the next starts."""
    t = np.asarray(t_s, float)
    labels = [str(p) for p in phase]
    out = []
    a = 0
    for i in range(1, len(labels) + 1):
        if i == len(labels) or labels[i] != labels[a]:
            end = t[i] if i < len(labels) else t[-1]
            out.append((labels[a], float(t[a]), float(end)))
            a = i
    return out


def place_knots(segments: Sequence[tuple[str, float, float]], knots_per_phase: int,
                dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Knot times and which of them are fitted (see the module docstring).

    Returns
    -------
    knots_t_s : ndarray, shape (K,)
    fitted : ndarray of bool, shape (K,)
    """
    free, fixed = [], []
    for ph, a, b in segments:
        if ph == "rest":
            for t in (a + dt_s, b - dt_s):
                if a < t < b:
                    fixed.append(t)
        else:
            free.extend(a + (b - a) * np.arange(knots_per_phase + 2) / (knots_per_phase + 1))
    knots = np.array(sorted(free + fixed))
    kind = np.array([t in set(free) for t in knots])
    if knots.size == 0:
        return knots, kind
    # merge knots closer than half a sample (shared segment ends); a free knot wins
    keep_t, keep_f = [knots[0]], [kind[0]]
    for t, f in zip(knots[1:], kind[1:]):
        if t - keep_t[-1] < 0.5 * dt_s:
            keep_f[-1] = keep_f[-1] or f
        else:
            keep_t.append(t)
            keep_f.append(f)
    return np.array(keep_t), np.array(keep_f, dtype=bool)


#: A fitted knot needs at least this many tracked samples under its hat function (between its
#: neighbouring knots); a knot over a gap in the track (an occlusion) is not identifiable.
MIN_SAMPLES_PER_KNOT = 4


def drop_unsupported_knots(knots_t_s: np.ndarray, fitted: np.ndarray, t_samples_s: np.ndarray,
                           *, min_samples: int = MIN_SAMPLES_PER_KNOT) -> tuple[np.ndarray, np.ndarray]:
    """Remove fitted knots with fewer than ``min_samples`` samples between their neighbours.

    Parameters
    ----------
    knots_t_s : ndarray, shape (K,)
        Knot times (s), increasing.
    fitted : ndarray of bool, shape (K,)
        Which knots are free parameters (fixed rest knots are always kept).
    t_samples_s : ndarray, shape (N,)
        Times of the tracked samples the fit uses (s).

    Returns
    -------
    knots_t_s, fitted : ndarray
        The knots that the data can determine, removing the least supported first.
    """
    knots, free = np.asarray(knots_t_s, float), np.asarray(fitted, bool)
    t = np.sort(np.asarray(t_samples_s, float))
    while knots.size > 2:
        lo = np.r_[-np.inf, knots[:-1]]
        hi = np.r_[knots[1:], np.inf]
        support = np.searchsorted(t, hi, "left") - np.searchsorted(t, lo, "right")
        weak = np.flatnonzero(free & (support < min_samples))
        if weak.size == 0:
            break
        worst = weak[np.argmin(support[weak])]
        knots, free = np.delete(knots, worst), np.delete(free, worst)
    return knots, free


def weakest_parameters(J: np.ndarray, tol: float, *, at_least_one: bool = True) -> list[tuple[int, float]]:
    """The parameters (columns of ``J``) the data do not determine: a rank-revealing QR.

    Column-pivoted QR orders the columns by how much each adds to the span of those before it;
    ``|R_kk| / |R_00|`` estimates the k-th singular value ratio. Columns with that ratio at or
    below ``tol`` are returned (their effect on the residuals is, to that precision, a combination
    of the others': they are dropped, or merged into their neighbours for a knot); with
    ``at_least_one``, the last column is returned when none is that small.

    Returns
    -------
    list of (column index, relative pivot), least determined last
    """
    from scipy.linalg import qr

    if J.shape[1] == 0:
        return []
    _, R, perm = qr(np.nan_to_num(J), mode="economic", pivoting=True)
    d = np.abs(np.diag(R))
    rel = d / d[0] if d[0] > 0 else np.zeros_like(d)
    weak = [(int(perm[k]), float(rel[k])) for k in range(d.size) if rel[k] <= tol]
    if not weak and at_least_one:
        weak = [(int(perm[-1]), float(rel[-1]))]
    return weak


def knot_reduction_checks(reduction: Mapping, *, knots_per_phase: int) -> list:
    """The ``torque_knots_reduced`` check (severity info) when the fit dropped anything.

    Parameters
    ----------
    reduction : mapping
        ``fit.json``'s ``knot_reduction``.
    knots_per_phase : int
        The configured ``fit.knots_per_phase``.
    """
    from pipeline.checks import Check

    dropped = list(reduction.get("dropped", []))
    if not dropped:
        return []
    why = {}
    for d in dropped:
        why.setdefault(d["reason"], []).append(d)
    parts = []
    for reason, items in why.items():
        if reason == "not_converging":
            parts.append(f"knots per phase lowered from {knots_per_phase} to "
                         f"{items[-1]['knots_per_phase']} (no convergence within fit.max_nfev with more)")
        else:
            times = ", ".join("rolling resistance" if d["t_s"] is None else
                              f"{d['parameter'].replace('_', ' ')} at {d['t_s']:.2f} s" for d in items)
            parts.append(f"{len(items)} {reason} ({times})")
    msg = (f"{reduction['knots_used']} torque knots used ({reduction['knots_placed']} placed at "
           f"{knots_per_phase} per phase), {reduction['side_differences_used']} side differences; "
           "dropped: " + "; ".join(parts))
    hint = ("nothing to fix for the fit (fewer knots, a coarser torque course); for a finer course "
            "film a longer drive, or set fit.knots_per_phase below "
            f"{knots_per_phase} to place fewer knots from the start")
    return [Check("torque_knots_reduced", "info", msg, hint,
                  figures={"knots_placed": reduction["knots_placed"], "knots_used": reduction["knots_used"],
                           "dropped": len(dropped)})]
