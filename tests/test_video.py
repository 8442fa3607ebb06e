"""Video reading: container timestamps, fps override, frame ranges, broken files."""
from fractions import Fraction

import av
import numpy as np
import pytest

from pipeline.errors import PipelineError
from pipeline.video import iter_frames, probe_video


def _write(path, pts_ms=None, n=12, rate=30, options=None):
    out = av.open(str(path), "w", options=options or {})
    s = out.add_stream("libx264", rate=rate)
    s.width, s.height, s.pix_fmt = 64, 48, "yuv420p"
    if pts_ms is not None:
        s.codec_context.time_base = Fraction(1, 1000)
    rng = np.random.default_rng(0)
    for i in range(n if pts_ms is None else len(pts_ms)):
        img = np.full((48, 64, 3), (10 * i) % 250, np.uint8) + rng.integers(0, 5, (48, 64, 3), dtype=np.uint8)
        fr = av.VideoFrame.from_ndarray(img, format="bgr24")
        if pts_ms is not None:
            fr.pts, fr.time_base = pts_ms[i], Fraction(1, 1000)
        for p in s.encode(fr):
            out.mux(p)
    for p in s.encode():
        out.mux(p)
    out.close()


def test_constant_rate_timestamps_and_probe(tmp_path):
    p = tmp_path / "v.mp4"
    _write(p, n=12, rate=30)
    info = probe_video(p)
    assert (info.n_frames, info.width, info.height) == (12, 64, 48)
    assert info.fps == pytest.approx(30.0, rel=1e-6)
    frames = list(iter_frames(p))
    assert [f[0] for f in frames] == list(range(12))
    np.testing.assert_allclose([f[1] for f in frames], np.arange(12) / 30, atol=1e-9)
    assert frames[0][2].shape == (48, 64, 3)
    # content order: frame i has grey level ~10 i (no reordering by B-frames)
    assert [int(round(f[2].mean() / 10)) for f in frames] == list(range(12))


def test_one_decoding_thread_gives_the_same_frames(tmp_path):
    p = tmp_path / "v.mp4"
    _write(p, n=40)           # enough frames for FFmpeg's frame threads to overlap
    default, single = list(iter_frames(p)), list(iter_frames(p, threads=1))
    assert [(i, t) for i, t, _ in single] == [(i, t) for i, t, _ in default]
    assert all(np.array_equal(a, b) for (_, _, a), (_, _, b) in zip(default, single))
    assert len(single) == 40


def test_variable_frame_rate_uses_container_pts(tmp_path):
    pts = [0, 33, 70, 100, 140, 166, 200, 250, 266, 300]
    p = tmp_path / "vfr.mp4"
    _write(p, pts_ms=pts)
    np.testing.assert_allclose([t for _, t, _ in iter_frames(p)], np.array(pts) / 1000, atol=1e-9)


def test_fps_override_and_range(tmp_path):
    p = tmp_path / "v.mp4"
    _write(p, n=12)
    got = list(iter_frames(p, fps_override=10.0, start=3, stop=7))
    assert [i for i, _, _ in got] == [3, 4, 5, 6]
    np.testing.assert_allclose([t for _, t, _ in got], [0.3, 0.4, 0.5, 0.6])
    assert probe_video(p, fps_override=10.0).fps == 10.0


def test_cut_video_raises_naming_the_file(tmp_path):
    src = tmp_path / "full.mp4"
    _write(src, n=40, options={"movflags": "faststart"})
    cut = tmp_path / "cut.mp4"
    data = src.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(PipelineError, match="cut") as exc:
        list(iter_frames(cut))
    assert "cut.mp4" in str(exc.value)
    with pytest.raises(PipelineError):
        probe_video(cut)


def test_truncated_moov_and_non_video_raise(tmp_path):
    src = tmp_path / "full.mp4"
    _write(src, n=20)
    cut = tmp_path / "nomoov.mp4"
    cut.write_bytes(src.read_bytes()[:2000])
    with pytest.raises(PipelineError, match="nomoov.mp4"):
        probe_video(cut)
    txt = tmp_path / "video.mp4"
    txt.write_text("not a video")
    with pytest.raises(PipelineError, match="cannot be read as a video"):
        list(iter_frames(txt))
    with pytest.raises(PipelineError, match="not found"):
        probe_video(tmp_path / "missing.mp4")
