"""Generated docs blocks on the fits across drives (``study/surfaces.json``), registered in
:data:`pipeline.docs.GENERATORS`; kept apart from :mod:`pipeline.docs`, which holds the others."""
from __future__ import annotations

import json


def _ms(value_s: float | None) -> float | None:
    return None if value_s is None else 1000.0 * value_s


def clock_shifts(src) -> str:
    """docs/model.md: each example drive's sync (``sync.json``) against the clock shift the slip fit
    of its robot/surface applied (``study/surfaces.json`` ``models.slip.clock_shift_s``), in the sync's
    uncertainties with the fit's verdict, and the sync's error against the truth (``validation.json``
    ``sync_error_s``): the fitted shift should be about −1 × that error.

    ``src``: a :class:`pipeline.docs.Sources`.
    """
    from pipeline.docs import _num, _table, settings_line
    from pipeline.models.slip_checks import CLOCK_SHIFT_SIGMAS, clock_shift_rows

    path = src.results_dir / "study" / "surfaces.json"
    if not path.is_file():
        raise SystemExit(f"slipstudy docs error: {path} missing (the clock_shifts block needs the study's fits)")
    surfaces = json.loads(path.read_text(encoding="utf-8"))
    fits = [(key, "study/surfaces.json", entry) for key, entry in surfaces.items()]
    rows, shifted = [], []
    for d in src.drives():
        error_s = (src.json(d, "validation.json") or {}).get("sync_error_s")
        for r in clock_shift_rows(d, src.json(d, "sync.json") or {}, fits):
            shift_s = r["clock_shift_s"]
            left_s = None if shift_s is None or error_s is None else shift_s + error_s
            if shift_s is not None:
                shifted.append((r["sigmas"], d, abs(error_s) if error_s is not None else None,
                                abs(left_s) if left_s is not None else None))
            rows.append([d, r["fit"], _num(_ms(r["uncertainty_s"]), 1), _num(_ms(error_s), 1, signed=True),
                         _num(_ms(shift_s), 1, signed=True), _num(_ms(left_s), 1, signed=True),
                         _num(r["sigmas"], 1), r["verdict"] if r["verdict"] != "none" else r["note"]])
    table = _table(["drive", "robot/surface", "sync `uncertainty_s` (ms)", "sync error against the truth (ms)",
                    "fitted `clock_shift_s` (ms)", "shift + error (ms)", "shift in sync uncertainties (σ)",
                    "verdict"], rows)
    lines = [table, ""]
    if shifted:
        sig, d, _, _ = max(shifted)
        errors = [e for _, _, e, _ in shifted if e is not None]
        left = [v for _, _, _, v in shifted if v is not None]
        lines.append(f"The largest shift is {_num(sig, 1)} of its sync's uncertainties ({d}; the warning "
                     f"`clock_shift_disagrees` beyond {CLOCK_SHIFT_SIGMAS:g})"
                     + (f"; the sync's errors reach {_num(1000 * max(errors), 1)} ms, the clock errors left after "
                        f"the shift (shift + error) {_num(1000 * max(left), 1)} ms" if errors and left else "")
                     + ".")
        lines.append("")
    lines.append(settings_line(src.config))
    return "\n".join(lines) + "\n"
