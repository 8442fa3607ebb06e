"""Tracker interoperability: .trk/.trz projects, exported data text, comparison."""
import json
import math
import zipfile

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings, strategies as st

from conftest import SHARED_REAL
from pipeline.errors import PipelineError
from pipeline.tracker_io import (TrackerCoords, compare_tracker_file, compare_with_marks,
                                 main as tio_main, parse_trk, read_tracker_project,
                                 read_tracker_text)

BALLTOSS = SHARED_REAL / "BallToss.trz"

TRK = """<?xml version="1.0" encoding="UTF-8"?>
<object class="org.opensourcephysics.cabrillo.tracker.TrackerPanel">
  <property name="videoclip" type="object">
  <object class="org.opensourcephysics.media.core.VideoClip">
    <property name="startframe" type="int">0</property>
    <property name="stepsize" type="int">1</property>
  </object></property>
  <property name="clipcontrol" type="object">
  <object class="org.opensourcephysics.media.core.StepperClipControl">
    <property name="delta_t" type="double">40.0</property>
  </object></property>
  <property name="coords" type="object">
  <object class="org.opensourcephysics.media.core.ImageCoordSystem">
    <property name="framedata" type="array" class="[Lorg.opensourcephysics.media.core.ImageCoordSystem$FrameData;">
      <property name="[0]" type="object">
      <object class="org.opensourcephysics.media.core.ImageCoordSystem$FrameData">
        <property name="xorigin" type="double">80.0</property>
        <property name="yorigin" type="double">60.0</property>
        <property name="angle" type="double">30.0</property>
        <property name="xscale" type="double">100.0</property>
        <property name="yscale" type="double">100.0</property>
      </object></property>
    </property>
  </object></property>
  <property name="tracks" type="collection" class="java.util.ArrayList">
    <property name="item" type="object">
    <object class="org.opensourcephysics.cabrillo.tracker.PointMass">
      <property name="name" type="string">mass A</property>
      <property name="framedata" type="array" class="[Lorg.opensourcephysics.cabrillo.tracker.PointMass$FrameData;">
        {points}
      </property>
    </object></property>
  </property>
</object>
"""


def _point(k, x, y):
    return (f'<property name="[{k}]" type="object"><object class="org.opensourcephysics.cabrillo.'
            f'tracker.PointMass$FrameData"><property name="x" type="double">{x}</property>'
            f'<property name="y" type="double">{y}</property></object></property>')


def _track(n=10):
    f = np.arange(n)
    return pd.DataFrame({"frame": f, "t_video_s": f / 25.0, "u_px": 30 + 2.0 * f,
                         "v_px": 40 + 0.5 * f, "score": 0.95, "lost": f == 4})


def test_parse_trk_frames_coords_and_pixel_convention():
    tr = _track()
    pts = "".join(_point(k, u + 0.5, v + 0.5) for k, u, v in zip(tr.frame, tr.u_px, tr.v_px)
                  if k >= 2)
    proj = parse_trk(TRK.replace("{points}", pts))
    assert proj.coords.angle_rad == pytest.approx(math.radians(30))
    assert proj.frame_interval_s == pytest.approx(0.04)
    marks = proj.tracks["mass A"]
    assert list(marks.frame) == list(range(2, 10))
    np.testing.assert_allclose(marks.u_px, tr.u_px[2:])
    res = compare_with_marks(tr, marks)
    assert res["n_frames"] == 7 and res["n_lost_on_tracker_frames"] == 1
    assert res["rmse_px"] == pytest.approx(0, abs=1e-12)


@settings(max_examples=50, deadline=None)
@given(st.floats(-3, 3), st.floats(-200, 800), st.floats(-200, 800), st.floats(1, 1000),
       st.floats(-5, 5), st.floats(-5, 5))
def test_coords_round_trip(angle, x0, y0, scale, X, Y):
    c = TrackerCoords(x0, y0, angle, scale, scale)
    x, y = c.world_to_image(X, Y)
    X2, Y2 = c.image_to_world(x, y)
    assert X2 == pytest.approx(X, abs=1e-9 * max(1, abs(X))) and Y2 == pytest.approx(Y, abs=1e-9)


def test_coords_orientation():
    c = TrackerCoords(100, 200, 0.0, 10, 10)
    x, y = c.world_to_image(1.0, 1.0)      # world y up, image y down
    assert (float(x), float(y)) == (110.0, 190.0)


def test_text_export_with_name_line_and_world_units(tmp_path):
    tr = _track()
    coords = TrackerCoords(80, 60, math.radians(10), 50, 50)
    X, Y = coords.image_to_world(tr.u_px + 0.5, tr.v_px + 0.5)
    lines = ["mass A", "t,x,y"] + [f"{t:.4f},{x:.6f},{y:.6f}"
                                   for t, x, y in zip(tr.t_video_s, X, Y)]
    p = tmp_path / "tracker.txt"
    p.write_text("\n".join(lines) + "\n")
    df = read_tracker_text(p)
    assert df.attrs["track_name"] == "mass A" and list(df.columns) == ["t", "x", "y"]
    res = compare_tracker_file(tr, p)
    assert res["kind"] == "data_text" and "similarity" in res["alignment"]
    assert res["n_frames"] == 9 and res["rmse_px"] < 1e-3


def test_text_errors(tmp_path):
    p = tmp_path / "tracker.txt"
    p.write_text("mass A\nt\ta\tb\n0\t1\t2\n")
    with pytest.raises(PipelineError, match="columns x and y"):
        read_tracker_text(p)
    p.write_text("t\tx\ty\n0\tone\t2\n")
    with pytest.raises(PipelineError, match="line 2"):
        read_tracker_text(p)
    with pytest.raises(PipelineError, match="not a Tracker project"):
        parse_trk("<html></html>")


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)), min_size=1, max_size=20),
       st.sampled_from(["\t", ",", ";"]))
def test_text_reader_property(rows, delim):
    text = "\n".join([delim.join(["t", "x", "y"])] +
                     [delim.join([f"{0.1 * i:.3f}", f"{x:.6g}", f"{y:.6g}"])
                      for i, (x, y) in enumerate(rows)])
    df = read_tracker_text(text=text)
    assert len(df) == len(rows)
    np.testing.assert_allclose(df.x, [float(f"{x:.6g}") for x, _ in rows])


@pytest.mark.skipif(not BALLTOSS.is_file(), reason="../shared/real/BallToss.trz not present")
def test_balltoss_project():
    proj = read_tracker_project(BALLTOSS)
    marks = proj.tracks["ball"]
    assert list(marks.frame) == list(range(2, 13))
    assert proj.tape["length_world"] == pytest.approx(1.0, rel=1e-6)    # a 1 m tape
    assert proj.coords.xscale == pytest.approx(398.709, rel=1e-5)
    assert proj.frame_interval_s == pytest.approx(0.066)
    # the origin was put on the ball's first mark
    assert (proj.coords.x0_px, proj.coords.y0_px) == pytest.approx(
        (marks.x_img.iloc[0], marks.y_img.iloc[0]))


def test_cli_on_trk(tmp_path):
    tr = _track()
    tr.to_csv(tmp_path / "track.csv", index=False)
    pts = "".join(_point(k, u + 0.7, v + 0.5) for k, u, v in zip(tr.frame, tr.u_px, tr.v_px))
    (tmp_path / "tracker.trk").write_text(TRK.replace("{points}", pts))
    (tmp_path / "drive.yaml").write_text("marker: {frame: 0, center_px: [30, 40], radius_px: 3}\n")
    out = tmp_path / "tracker_comparison.json"
    tio_main(["--drive", "d", "--meta", str(tmp_path / "drive.yaml"), "--track",
              str(tmp_path / "track.csv"), "--tracker", str(tmp_path / "tracker.trk"),
              "--out-comparison", str(out)])
    res = json.loads(out.read_text())
    assert res["n_frames"] == 9 and res["rmse_px"] == pytest.approx(0.2)
    assert res["mean_offset_px"] == pytest.approx([-0.2, 0.0])
