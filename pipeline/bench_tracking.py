"""Tracking benchmarks for ``make bench``, and the small synthetic marker video they (and the tests) use.

``run()`` measures, on the same video in the same run: ``decode_fps`` (decoding only, the
ceiling any tracker reading this video can reach), ``track_fps`` (the full tracking stage:
decoding, search, sub-pixel refinement, template policy) and their ratio. The video is
``raw/paper_straight/video.mp4`` when the example drives exist, otherwise a synthetic one
rendered into a temporary folder by :func:`render_marker_video`.
"""
from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

REPO = Path(__file__).resolve().parent.parent
DEFAULT_VIDEO = REPO / "raw" / "paper_straight" / "video.mp4"


@dataclass(frozen=True)
class Occluder:
    """A vertical bar in front of the scene: image columns ``u0_px <= u < u0_px + width_px``."""

    u0_px: float
    width_px: float
    gray: int = 90


def _background(height: int, width: int, rng: np.random.Generator) -> np.ndarray:
    """A smooth random texture (floor-like), float32 BGR in [0, 255], shape (height, width, 3)."""
    import cv2

    base = rng.normal(0.0, 1.0, (height, width, 3)).astype(np.float32)
    fine = cv2.GaussianBlur(base, (0, 0), 1.5)
    coarse = cv2.GaussianBlur(rng.normal(0.0, 1.0, (height, width, 3)).astype(np.float32),
                              (0, 0), 6.0)
    tex = 0.6 * fine / fine.std() + 0.8 * coarse / coarse.std()
    tex = 120.0 + 18.0 * tex + np.array([0.0, 5.0, 10.0], np.float32)  # warm grey floor
    return np.clip(tex, 0, 255).astype(np.float32)


def marker_path(n_frames: int, *, width: int, height: int, fps: float) -> np.ndarray:
    """A sub-pixel path like a drive: rest, accelerate, cruise, brake; shape (n_frames, 2) px."""
    t = np.arange(n_frames) / fps
    T = t[-1] if n_frames > 1 else 1.0
    # smooth-step progress 0..1 with rests at both ends
    x = np.clip((t / T - 0.1) / 0.8, 0.0, 1.0)
    prog = x * x * (3 - 2 * x)
    u = 0.2 * width + 0.6 * width * prog + 0.137
    v = 0.55 * height - 0.12 * height * np.sin(np.pi * prog) + 0.291
    return np.column_stack([u, v])


def render_marker_video(path: str | Path, *, width: int = 160, height: int = 120,
                        n_frames: int = 60, fps: float = 30.0, radius_px: float = 7.0,
                        path_px: np.ndarray | None = None, occluder: Occluder | None = None,
                        camera_matrix: np.ndarray | None = None,
                        dist_coeffs: np.ndarray | None = None, noise_sigma: float = 2.0,
                        codec: str = "libx264", crf: int = 18, seed: int = 0) -> pd.DataFrame:
    """Render a marker (coloured disc in a white ring) moving on a textured floor, and encode it.

    The disc is anti-aliased by exact-area-like coverage ``clip(r - d + 0.5, 0, 1)`` evaluated
    on a 4x4 sub-pixel grid. Pixel centres are at integer coordinates (OpenCV's convention).
    With ``camera_matrix``/``dist_coeffs`` the scene is rendered through the lens distortion:
    every output pixel looks up its undistorted position, and the true marker position is the
    distorted projection of its centre (``cv2.projectPoints``).

    Parameters
    ----------
    path : str or Path
        Output video (``.mp4`` with ``codec`` via PyAV; ``codec="mp4v"`` uses OpenCV's writer).
    path_px : ndarray, shape (n_frames, 2), optional
        Undistorted marker centre per frame, px; default :func:`marker_path`.
    occluder : Occluder, optional
        A bar drawn in front of the marker.
    noise_sigma : float
        Gaussian sensor noise added to every frame, grey levels.

    Returns
    -------
    DataFrame
        ``frame, t_video_s, u_px, v_px, visible_fraction``: the true (distorted) centre and the
        fraction of the marker's disc+ring area not hidden by the occluder.
    """
    import cv2

    rng = np.random.default_rng(seed)
    if path_px is None:
        path_px = marker_path(n_frames, width=width, height=height, fps=fps)
    path_px = np.asarray(path_px, float)
    ss = 4  # supersampling per axis
    offs = (np.arange(ss) + 0.5) / ss - 0.5
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float64)
    # Where every output (distorted) pixel's sub-samples look in the undistorted scene.
    sub_x = (xx[..., None, None] + offs[None, None, None, :]).repeat(ss, axis=2)
    sub_y = (yy[..., None, None] + offs[None, None, :, None]).repeat(ss, axis=3)
    if camera_matrix is not None and dist_coeffs is not None:
        K = np.asarray(camera_matrix, float)
        D = np.asarray(dist_coeffs, float)
        pts = np.column_stack([sub_x.ravel(), sub_y.ravel()]).reshape(-1, 1, 2)
        und = cv2.undistortPoints(pts, K, D, P=K, criteria=(
            cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-9))
        sub_x = und[:, 0, 0].reshape(sub_x.shape)
        sub_y = und[:, 0, 1].reshape(sub_y.shape)
        # background through the lens: sample at the pixel-centre look-up
        bg_src = _background(height + 40, width + 40, rng)
        mx = (sub_x.mean(axis=(2, 3)) + 20).astype(np.float32)
        my = (sub_y.mean(axis=(2, 3)) + 20).astype(np.float32)
        background = cv2.remap(bg_src, mx, my, cv2.INTER_LINEAR)
        obj = np.column_stack([(path_px[:, 0] - K[0, 2]) / K[0, 0],
                               (path_px[:, 1] - K[1, 2]) / K[1, 1], np.ones(len(path_px))])
        truth_uv, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), K, D)
        truth_uv = truth_uv.reshape(-1, 2)
    else:
        background = _background(height, width, rng)
        truth_uv = path_px.copy()
    disc_bgr = np.array([30.0, 60.0, 220.0])     # red-orange disc
    ring_bgr = np.array([245.0, 245.0, 245.0])   # white ring
    r_ring = 1.5 * radius_px
    frames, visible = [], []
    for i in range(n_frames):
        cu, cv_ = path_px[i]
        d = np.hypot(sub_x - cu, sub_y - cv_)
        cov_disc = np.clip(radius_px - d + 0.5, 0, 1).mean(axis=(2, 3))
        cov_ring = np.clip(r_ring - d + 0.5, 0, 1).mean(axis=(2, 3)) - cov_disc
        img = (background * (1 - cov_disc - cov_ring)[..., None]
               + cov_disc[..., None] * disc_bgr + cov_ring[..., None] * ring_bgr)
        area = cov_disc + cov_ring
        vis = 1.0
        if occluder is not None:
            col = np.clip(np.minimum(xx + 0.5, occluder.u0_px + occluder.width_px)
                          - np.maximum(xx - 0.5, occluder.u0_px), 0, 1)
            hidden = (area * col).sum()
            vis = 1.0 - hidden / max(area.sum(), 1e-9)
            img = img * (1 - col[..., None]) + col[..., None] * occluder.gray
        img = img + rng.normal(0.0, noise_sigma, img.shape)
        frames.append(np.clip(np.rint(img), 0, 255).astype(np.uint8))
        visible.append(vis)
    _encode(path, frames, fps=fps, codec=codec, crf=crf)
    return pd.DataFrame({"frame": np.arange(n_frames), "t_video_s": np.arange(n_frames) / fps,
                         "u_px": truth_uv[:, 0], "v_px": truth_uv[:, 1],
                         "visible_fraction": visible})


def _encode(path: str | Path, frames: list[np.ndarray], *, fps: float, codec: str,
            crf: int) -> None:
    import cv2

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames[0].shape[:2]
    if codec == "mp4v":
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
        for f in frames:
            writer.write(f)
        writer.release()
        return
    import av
    from fractions import Fraction

    with av.open(str(path), "w") as out:
        stream = out.add_stream(codec, rate=Fraction(fps).limit_denominator(1001))
        stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
        if codec == "libx264":
            stream.options = {"crf": str(crf), "preset": "medium"}
        for f in frames:
            for packet in stream.encode(av.VideoFrame.from_ndarray(f, format="bgr24")):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)


def _bench_input(tmpdir: Path) -> tuple[Path, dict, str]:
    """The benchmark video, its drive metadata (marker, calibration) and a label."""
    from pipeline.config import read_yaml

    if DEFAULT_VIDEO.is_file() and (DEFAULT_VIDEO.parent / "drive.yaml").is_file():
        meta = read_yaml(DEFAULT_VIDEO.parent / "drive.yaml")
        return DEFAULT_VIDEO, meta, "raw/paper_straight/video.mp4"
    video = tmpdir / "bench.mp4"
    truth = render_marker_video(video, width=320, height=240, n_frames=150, radius_px=9.0)
    meta = {"marker": {"frame": 0, "center_px": [float(truth.u_px[0]), float(truth.v_px[0])],
                       "radius_px": 9.0}}
    return video, meta, "synthetic 320x240, 150 frames"


def run(repeats: int = 3) -> list[dict]:
    """``decode_fps``, ``track_fps`` and their ratio on one video, in one run.

    Each figure is the best of ``repeats`` passes (the least disturbed by other work on the
    machine); both read the file through :func:`pipeline.video.iter_frames`, the tracker with
    its decoding thread, exactly as the ``track`` stage runs.
    """
    import logging

    from pipeline.tracking import Marker, TrackingParams, plane_of, track_video
    from pipeline.video import iter_frames, probe_video
    from pipeline.config import validate_config

    logging.getLogger("slipstudy").setLevel(logging.WARNING)
    import yaml

    with open(REPO / "config" / "config.yaml", encoding="utf-8") as fh:
        config = validate_config(yaml.safe_load(fh))
    params = TrackingParams.from_config(dict(config["tracking"], progress_min_frames=10**9))
    with tempfile.TemporaryDirectory() as tmp:
        video, meta, label = _bench_input(Path(tmp))
        fps = (meta.get("video") or {}).get("fps")
        cal = meta.get("calibration") or {}
        marker = Marker.from_meta(meta)
        plane = plane_of(meta, label, video)   # as the track stage runs
        n = probe_video(video, fps).n_frames
        decode, track = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _frame in iter_frames(video, fps):
                pass
            decode.append(n / (time.perf_counter() - t0))
            t0 = time.perf_counter()
            tr = track_video(video, marker, params, fps_override=fps,
                             camera_matrix=cal.get("camera_matrix"),
                             dist_coeffs=cal.get("dist_coeffs"), plane_homography=plane)
            track.append(len(tr) / (time.perf_counter() - t0))
    d, t = max(decode), max(track)
    return [
        {"name": "decode_fps", "value": round(d, 1), "unit": f"frames/s ({label})"},
        {"name": "track_fps", "value": round(t, 1), "unit": f"frames/s ({label})"},
        {"name": "track_fps_over_decode_fps", "value": round(t / d, 3), "unit": "ratio"},
    ] + run_tag(params, repeats)


TAG_VIDEO = REPO / "raw" / "tags_turn" / "video.mp4"


def run_tag(params, repeats: int = 3) -> list[dict]:
    """The same figures for an ArUco tag (``raw/tags_turn``, when present): decoding, and the
    tag's tracking with its decoding thread (the floor-tag calibration is done once, before)."""
    from pipeline.calibration import calibration_from_meta
    from pipeline.config import read_yaml
    from pipeline.tracking.run import gray_frames, prefetch
    from pipeline.tracking.tag import TagMarker, track_tag_frames
    from pipeline.video import iter_frames, probe_video

    if not TAG_VIDEO.is_file():
        return []
    meta = read_yaml(TAG_VIDEO.parent / "drive.yaml")
    cal = calibration_from_meta(meta, file=TAG_VIDEO.parent / "drive.yaml", video=TAG_VIDEO)
    tag = TagMarker.from_meta(meta)
    n = probe_video(TAG_VIDEO).n_frames
    decode, track = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _frame in iter_frames(TAG_VIDEO):
            pass
        decode.append(n / (time.perf_counter() - t0))
        t0 = time.perf_counter()
        tr = track_tag_frames(prefetch(gray_frames(iter_frames(TAG_VIDEO))), tag, params, cal)
        track.append(len(tr) / (time.perf_counter() - t0))
    d, t = max(decode), max(track)
    label = "raw/tags_turn/video.mp4, ArUco tag"
    return [
        {"name": "tag_decode_fps", "value": round(d, 1), "unit": f"frames/s ({label})"},
        {"name": "tag_track_fps", "value": round(t, 1), "unit": f"frames/s ({label})"},
        {"name": "tag_track_fps_over_decode_fps", "value": round(t / d, 3), "unit": "ratio"},
    ]


if __name__ == "__main__":
    import json

    for record in run():
        print(json.dumps(record))
