"""Image-sequence videos: a drive's ``video/`` folder of numbered frames, and Tracker projects whose
video is an ``ImageVideo`` (images inside the ``.trz``). Real frames written with OpenCV, read
back through :mod:`pipeline.video` as a movie would be; every guard has its error test."""
from __future__ import annotations

import zipfile

import cv2
import numpy as np
import pytest
import yaml

from pipeline.drives import discover_drives
from pipeline.errors import PipelineError
from pipeline.video import frame_times, iter_frames, probe_video
from tests.conftest import MINIMAL_META, write_drive_folder


def _frame(k: int, w: int = 40, h: int = 30) -> np.ndarray:
    """Frame ``k``: grey level 20 k with a bright square moving 2 px per frame."""
    img = np.full((h, w, 3), (20 * k) % 200, np.uint8)
    img[10:16, 2 + 2 * k:8 + 2 * k] = 255
    return img


def _write_series(folder, n=6, *, name="frame_{:04d}.png", first=1, skip=(), sizes=None):
    folder.mkdir(parents=True, exist_ok=True)
    for k in range(n):
        if k in skip:
            continue
        w, h = (sizes or {}).get(k, (40, 30))
        cv2.imwrite(str(folder / name.format(first + k)), _frame(k, w, h))
    return folder


def test_folder_reads_in_number_order_with_fps(tmp_path):
    # 9 and 10 would sort wrongly as text (frame_10 < frame_9): order is by number
    seq = _write_series(tmp_path / "video", 12, name="frame_{}.png", first=0)
    (seq / ".DS_Store").write_bytes(b"junk")   # hidden files are not frames
    info = probe_video(seq, fps_override=240.0)
    assert (info.n_frames, info.width, info.height, info.fps) == (12, 40, 30, 240.0)
    frames = list(iter_frames(seq, fps_override=240.0))
    assert [k for k, _, _ in frames] == list(range(12))
    np.testing.assert_allclose([t for _, t, _ in frames], np.arange(12) / 240.0)
    for k, _, bgr in frames:   # PNG is lossless: each frame is the one written at its number
        np.testing.assert_array_equal(bgr, _frame(k))
    np.testing.assert_allclose(frame_times(seq, 240.0), np.arange(12) / 240.0)
    part = list(iter_frames(seq, fps_override=240.0, start=3, stop=5))
    assert [k for k, _, _ in part] == [3, 4]


@pytest.mark.parametrize("ext", ["jpg", "tif"])
def test_jpeg_and_tiff_frames(tmp_path, ext):
    seq = _write_series(tmp_path / "video", 4, name="img{:03d}." + ext)
    frames = list(iter_frames(seq, fps_override=10.0))
    assert len(frames) == 4 and frames[0][2].shape == (30, 40, 3)
    # JPEG is lossy; the grey level still identifies the frame
    assert [int(round(f[2][25, 30].mean() / 20)) for f in frames] == [0, 1, 2, 3]


def test_missing_fps_is_named(tmp_path):
    seq = _write_series(tmp_path / "video", 3)
    with pytest.raises(PipelineError, match="set video.fps") as exc:
        probe_video(seq)
    assert exc.value.key == "video.fps"
    with pytest.raises(PipelineError, match="video.fps"):
        list(iter_frames(seq))


def test_gap_in_numbering_names_the_missing_frames(tmp_path):
    seq = _write_series(tmp_path / "video", 8, skip=(3, 4))
    with pytest.raises(PipelineError, match=r"2 frame\(s\) missing between 1 and 8 \(numbers 4, 5\)"):
        probe_video(seq, fps_override=30.0)


def test_mixed_sizes_name_the_odd_frame(tmp_path):
    seq = _write_series(tmp_path / "video", 5, sizes={3: (42, 30)})
    with pytest.raises(PipelineError, match="frame 3 is 42 x 30 px, frame 0 .* 40 x 30 px") as exc:
        probe_video(seq, fps_override=30.0)
    assert "frame_0004.png" in exc.value.file


def test_two_series_duplicates_unnumbered_empty_undecodable(tmp_path):
    seq = _write_series(tmp_path / "a" / "video", 3)
    cv2.imwrite(str(seq / "other_0001.png"), _frame(0))
    with pytest.raises(PipelineError, match="2 numbered series"):
        probe_video(seq, fps_override=30.0)
    seq = _write_series(tmp_path / "b" / "video", 3)
    cv2.imwrite(str(seq / "frame_01.png"), _frame(0))
    with pytest.raises(PipelineError, match="two images with frame number 1"):
        probe_video(seq, fps_override=30.0)
    seq = _write_series(tmp_path / "c" / "video", 2)
    cv2.imwrite(str(seq / "cover.png"), _frame(0))
    with pytest.raises(PipelineError, match="without a frame number: cover.png"):
        probe_video(seq, fps_override=30.0)
    empty = tmp_path / "d" / "video"
    empty.mkdir(parents=True)
    with pytest.raises(PipelineError, match="no frames"):
        probe_video(empty, fps_override=30.0)
    seq = _write_series(tmp_path / "e" / "video", 3)
    (seq / "frame_0002.png").write_bytes(b"not an image")
    with pytest.raises(PipelineError, match="frame 1 cannot be read as an image"):
        probe_video(seq, fps_override=30.0)


_TRK = """<?xml version="1.0" encoding="UTF-8"?>
<object class="org.opensourcephysics.cabrillo.tracker.TrackerPanel">
  <property name="videoclip" type="object">
  <object class="org.opensourcephysics.media.core.VideoClip">
    <property name="video" type="object">
    <object class="org.opensourcephysics.media.core.{cls}">
      <property name="path" type="string">{path}</property>
      <property name="delta_t" type="double">{dt_ms}</property>
    </object>
    </property>
    <property name="startframe" type="int">0</property>
    <property name="stepsize" type="int">1</property>
  </object>
  </property>
  <property name="tracks" type="collection" class="java.util.ArrayList">
    <property name="item" type="object">
    <object class="org.opensourcephysics.cabrillo.tracker.PointMass">
      <property name="name" type="string">square</property>
      <property name="framedata" type="array" class="[Lorg.opensourcephysics.cabrillo.tracker.PointMass$FrameData;">
        {marks}
      </property>
    </object>
    </property>
  </property>
</object>
"""
_MARK = """<property name="[{k}]" type="object">
        <object class="org.opensourcephysics.cabrillo.tracker.PointMass$FrameData">
          <property name="x" type="double">{x}</property>
          <property name="y" type="double">{y}</property>
        </object>
        </property>"""


def _write_trz(path, n=5, *, cls="ImageVideo", dt_ms=4.0, first="videos/run_00.png"):
    marks = "\n".join(_MARK.format(k=k, x=5.5 + 2 * k, y=13.5) for k in range(n))
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("run.trk", _TRK.format(cls=cls, path=first, dt_ms=dt_ms, marks=marks))
        for k in range(n):
            ok, data = cv2.imencode(".png", _frame(k))
            z.writestr(f"videos/run_{k:02d}.png", data.tobytes())
        z.writestr("videos/thumbnail.png", b"")   # not part of the numbered series
    return path


def test_tracker_project_image_video(tmp_path):
    trz = _write_trz(tmp_path / "tracker.trz", 5, dt_ms=4.0)
    info = probe_video(trz)
    assert (info.n_frames, info.width, info.height) == (5, 40, 30)
    assert info.fps == pytest.approx(250.0)      # 1 / delta_t
    frames = list(iter_frames(trz))
    np.testing.assert_allclose([t for _, t, _ in frames], np.arange(5) * 0.004)
    assert probe_video(trz, fps_override=100.0).fps == 100.0
    movie = _write_trz(tmp_path / "movie.trz", 2, cls="FFMPegVideo")
    with pytest.raises(PipelineError, match="not an image sequence .*FFMPegVideo.*video.mp4"):
        probe_video(movie)


def _drive(raw, name, meta_extra=None, **kw):
    meta = dict(MINIMAL_META, **(meta_extra or {}))
    return write_drive_folder(raw, name, meta, **kw)


def test_discovery_of_image_sequence_drives(tmp_path):
    raw = tmp_path / "raw"
    _write_series(_drive(raw, "seq", {"video": {"fps": 240.0}}, video="") / "video", 3)
    folder = _drive(raw, "project", video="")
    _write_trz(folder / "tracker.trz", 3)
    drives = discover_drives(raw)
    assert drives["seq"].video.name == "video" and drives["seq"].video.is_dir()
    assert drives["project"].video == folder / "tracker.trz"
    assert drives["project"].tracker_file == folder / "tracker.trz"


def test_discovery_refuses_missing_fps_and_two_videos(tmp_path):
    raw = tmp_path / "raw"
    _write_series(_drive(raw, "nofps", video="") / "video", 3)
    _write_series(_drive(raw, "both") / "video", 3)   # video.mp4 and video/
    movie = _drive(raw, "movieproject", video="")
    _write_trz(movie / "tracker.trz", 2, cls="XuggleVideo")
    with pytest.raises(PipelineError) as exc:
        discover_drives(raw)
    text = str(exc.value)
    assert "nofps/drive.yaml: key 'video.fps': required with an image-sequence video" in text
    assert "both: expected exactly one video" in text and "got video.mp4, video/" in text
    assert "movieproject: expected exactly one video" in text and "got none" in text


def test_cupsclips_frames(shared_real):
    cups = shared_real / "CupsClips.zip"
    if not cups.is_file():
        pytest.skip("../shared/real/CupsClips.zip not present")
    info = probe_video(cups)
    assert (info.n_frames, info.width, info.height) == (17, 320, 240)
    assert info.fps == pytest.approx(1000.0 / 99.0)   # Tracker's delta_t = 99 ms
    frames = list(iter_frames(cups))
    assert [k for k, _, _ in frames] == list(range(17))
    assert frames[16][1] == pytest.approx(16 * 0.099)
