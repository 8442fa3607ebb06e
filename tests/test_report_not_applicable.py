"""Where the paper's model does not apply (a mecanum robot), the report says why in place of
its figures instead of showing placeholder images (pipeline.report.figure_sections)."""
from __future__ import annotations

from pipeline.figures import FIGURES, MODEL_FIGURES
from pipeline.report import figure_sections

PNG = b"\x89PNG\r\n\x1a\n" + b"\0" * 16


def test_model_figures_are_replaced_by_a_sentence():
    figures = {n: PNG for n in FIGURES}
    html = "".join(body for _, _, body in figure_sections(
        figures, FIGURES, not_applicable="mecanum kinematics: the skid-steer model does not apply"))
    for name in MODEL_FIGURES:
        assert f'<figure id="{name}"' not in html            # no placeholder image
        assert f'<span id="{name}">{FIGURES[name]}</span>' in html   # named, an anchor
    assert html.count("Not drawn") == 1 and html.count("mecanum kinematics") == 1   # said once
    for name in set(FIGURES) - set(MODEL_FIGURES) - {"prediction"}:
        assert f'<figure id="{name}"' in html                # the measured figures stay


def test_model_figures_are_shown_where_the_model_applies():
    figures = {n: PNG for n in FIGURES}
    html = "".join(body for _, _, body in figure_sections(figures, FIGURES))
    assert "Not drawn" not in html
    assert all(f'<figure id="{n}"' in html for n in MODEL_FIGURES)
