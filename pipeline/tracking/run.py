"""The tracker over a sequence of frames: key frame, backward and forward passes, decoding in
a background thread."""
from __future__ import annotations

import logging
import math
import queue
import sys
import threading
import time
from typing import Iterable, Iterator

import numpy as np
import pandas as pd

from pipeline.errors import PipelineError
from pipeline.tracking.centre import locate_mark_centre
from pipeline.tracking.lens import Lens, read_patch, to_gray
from pipeline.tracking.params import Marker, TrackingParams
from pipeline.tracking.motion import MotionModel
from pipeline.tracking.params import LOST_REASONS
from pipeline.tracking.step import StepContext, track_step, update_template
from pipeline.tracking.subpixel import snap_to_symmetry_centre
from pipeline.tracking.template import Template

log = logging.getLogger("slipstudy.track")


def template_size(radius_px: float, params: TrackingParams) -> int:
    half = max(3, int(math.ceil(params.template_scale * radius_px)))
    return 2 * half + 1


class Progress:
    """A one-line progress bar on stderr for long videos (no dependency)."""

    def __init__(self, total: int | None, enabled: bool, stream=sys.stderr):
        self.total, self.enabled, self.stream = total, enabled and bool(total), stream
        self.n, self.t0, self.last = 0, time.perf_counter(), 0.0

    def tick(self) -> None:
        self.n += 1
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self.last < 0.5 and self.n < self.total:
            return
        self.last = now
        frac = min(self.n / self.total, 1.0)
        bar = "#" * int(30 * frac)
        fps = self.n / max(now - self.t0, 1e-9)
        self.stream.write(f"\rtracking [{bar:<30}] {self.n}/{self.total} frames {fps:7.0f} fps")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def track_frames(frames: Iterable[tuple[int, float, np.ndarray]], marker: Marker,
                 params: TrackingParams, *, n_frames: int | None = None,
                 camera_matrix=None, dist_coeffs=None, plane_homography=None) -> pd.DataFrame:
    """Track the marker through a sequence of frames.

    Parameters
    ----------
    frames : iterable of (frame_index, t_video_s, bgr)
        As yielded by :func:`pipeline.video.iter_frames`, in order from frame 0.
    marker : Marker
        The marked point in its key frame (raw pixels).
    params : TrackingParams
    n_frames : int, optional
        Number of frames (for the progress bar).
    camera_matrix : array (3, 3), optional
    dist_coeffs : array (4..8,), optional
        The lens model of ``calibration``; when both are given the marker is tracked in the
        undistorted image (see :class:`Lens`); positions are always reported in raw pixels.
    plane_homography : array (3, 3), optional
        Ideal (undistorted) pixel -> the marker's plane (``Calibration.H`` of a homography
        calibration). With ``params.lk_plane`` the sub-pixel alignment runs in that plane
        (see :class:`Template`), which models the view's perspective exactly.

    Returns
    -------
    DataFrame
        ``frame, t_video_s, u_px, v_px, score, lost`` (track.csv), one row per frame; lost
        frames have NaN ``u_px, v_px``.

    Raises
    ------
    PipelineError
        If the marker's centre is outside the image (key ``marker.center_px``), the marker is
        larger than the image (key ``marker.radius_px``) or the video ends before
        ``marker.frame`` (key ``marker.frame``).
    """
    rows: dict[int, tuple[float, float, float, float, bool]] = {}
    before: list[tuple[int, float, np.ndarray]] = []  # grey frames before the key frame
    tmpl: Template | None = None
    lens: Lens | None = None
    progress = Progress(n_frames, n_frames is not None and n_frames >= params.progress_min_frames)
    t0 = time.perf_counter()
    n_seen = 0

    reasons: dict[int, str] = {}
    # per pass: the last frame seen, where the target was (or was predicted), whether found
    prev: dict[int, tuple[np.ndarray, tuple[float, float], bool]] = {}

    def run(i: int, t: float, gray: np.ndarray, p: MotionModel) -> None:
        u, v, radius = p.predict(i, params)
        gate = p.gate_px(i, params)
        moving = p.moving(i, params)
        before = prev.get(id(p))
        f1, u1, v1 = p.last_position()
        ctx = StepContext(prev_gray=None if before is None else before[0],
                          prev_uv=None if before is None else before[1],
                          prev_found=before is not None and before[2],
                          last_uv=(u1, v1), expected_px=math.hypot(u - u1, v - v1), moving=moving)
        res = track_step(gray, tmpl, u, v, radius, params, lens, after_loss=p.lost_since_found,
                         gate_px=gate, context=ctx)
        if res.ok:
            p.found(i, res.u_px, res.v_px, params)
            update_template(tmpl, res.score, params)
            prev[id(p)] = (gray, (res.u_px, res.v_px), True)
        else:
            p.lost(i)
            reasons[i] = res.reason
            log.debug("frame %d lost: %s (score %.2f)", i, res.reason, res.score)
            prev[id(p)] = (gray, (u, v), False)
        rows[i] = (t, res.u_px, res.v_px, res.score, not res.ok)

    for i, t, bgr in frames:
        n_seen += 1
        gray = to_gray(bgr)
        if i < marker.frame:
            before.append((i, t, gray))
        elif i == marker.frame:
            h, w = gray.shape
            if not (0 <= marker.u_px <= w - 1 and 0 <= marker.v_px <= h - 1):
                raise PipelineError(f"the marker centre ({marker.u_px}, {marker.v_px}) is outside "
                                    f"the {w}x{h} image; expected 0 <= u <= {w - 1}, "
                                    f"0 <= v <= {h - 1}", key="marker.center_px")
            if marker.radius_px > min(w, h) / 2:
                raise PipelineError(f"a marker of radius {marker.radius_px} px does not fit in the "
                                    f"{w}x{h} image (at most {min(w, h) / 2:g} px); give the "
                                    f"marker's radius in pixels of this video", key="marker.radius_px")
            lens = Lens((w, h), camera_matrix, dist_coeffs)
            u0, v0 = lens.to_ideal(marker.u_px, marker.v_px)
            size = template_size(marker.radius_px, params)
            contrast = float(np.std(read_patch(gray, size, u0, v0, lens)))
            if contrast < params.min_template_contrast:
                raise PipelineError(
                    f"no marker at ({marker.u_px}, {marker.v_px}) in frame {marker.frame}: the "
                    f"patch there is featureless (grey-level spread {contrast:.1f}, expected >= "
                    f"{params.min_template_contrast:g}); check marker.center_px and marker.frame "
                    f"against the video (python -m pipeline.frame)", key="marker.center_px")
            plane = None
            if plane_homography is not None and params.lk_plane:
                m = lens.m   # canvas -> ideal pixels -> plane
                plane = np.asarray(plane_homography, float) @ np.array(
                    [[1.0, 0, -m], [0, 1.0, -m], [0, 0, 1.0]])
            radial = params.centre == "mark" and plane is not None
            if radial:
                u1, v1, found = locate_mark_centre(gray, lens, u0, v0, marker.radius_px, size,
                                                   plane)
                what = "the centre of the round mark"
            elif params.centre == "mark" or params.snap_start:
                u1, v1, found = snap_to_symmetry_centre(gray, u0, v0, marker.radius_px,
                                                        lens=lens)
                what = "the marker's centre of point symmetry"
            else:
                u1, v1, found = u0, v0, None
            if found:
                log.info("marker click (%.2f, %.2f): %s is %.3f px from it", marker.u_px,
                         marker.v_px, what, math.hypot(u1 - u0, v1 - v0))
            elif found is not None:
                log.warning("marker click (%.2f, %.2f): no %s found near it; tracking the "
                            "clicked point", marker.u_px, marker.v_px,
                            "round mark" if radial else "point-symmetric marker")
                radial = False
            u0, v0 = u1, v1
            key_patch = read_patch(gray, size, u0, v0, lens)
            source = read_patch(gray, 2 * size + 1, u0, v0, lens)

            def key_template() -> Template:
                return Template(key_patch, marker.radius_px, source, centre_px=(u0, v0),
                                plane=plane, radial=radial)

            tmpl = key_template()
            rows[i] = (t, u0, v0, 1.0, False)
            pred = MotionModel(i, u0, v0, marker.radius_px)
            back = MotionModel(i, u0, v0, marker.radius_px)
            prev[id(pred)] = prev[id(back)] = (gray, (u0, v0), True)
            if before:
                for j, tj, gj in reversed(before):   # frames before the key frame: backwards
                    run(j, tj, gj, back)
                # The backward pass reshaped the template towards the first frame; the forward
                # pass starts again from the key frame's own template.
                tmpl = key_template()
            before.clear()
        else:
            run(i, t, gray, pred)
        progress.tick()
    progress.close()
    if tmpl is None:
        raise PipelineError(f"the video has only {n_seen} frames, so the marker's frame "
                            f"{marker.frame} does not exist", key="marker.frame")
    dt = time.perf_counter() - t0
    idx = sorted(rows)
    data = np.array([rows[i] for i in idx], dtype=float)
    u_raw, v_raw = lens.to_raw(data[:, 1], data[:, 2])
    key = idx.index(marker.frame)
    if params.centre == "click" and not params.snap_start:
        u_raw[key], v_raw[key] = marker.u_px, marker.v_px   # the user's click, exactly
    track = pd.DataFrame({
        "frame": np.asarray(idx, dtype=int),
        "t_video_s": data[:, 0],
        "u_px": u_raw,
        "v_px": v_raw,
        "score": data[:, 3],
        "lost": data[:, 4].astype(bool),
    })
    counts = {r: sum(1 for x in reasons.values() if x == r) for r in LOST_REASONS}
    counts = {r: n for r, n in counts.items() if n}
    track.attrs["lost_reasons"] = {int(k): v for k, v in sorted(reasons.items())}
    track.attrs["lost_reason_counts"] = counts
    log.info("tracked %d frames in %.2f s (%.0f frames/s, decoding included); %d lost%s",
             len(track), dt, len(track) / max(dt, 1e-9), int(track["lost"].sum()),
             (" (" + ", ".join(f"{n} {r}" for r, n in counts.items()) + ")") if counts else "")
    for r, frames_ in _runs_by_reason(reasons).items():
        log.info("lost (%s: %s): frames %s", r, LOST_REASONS[r], frames_)
    return track


def _runs_by_reason(reasons: dict[int, str]) -> dict[str, str]:
    """``reason -> "3-7, 12"``: the lost frames of each reason as runs, for the log."""
    out: dict[str, list[list[int]]] = {}
    for i in sorted(reasons):
        runs = out.setdefault(reasons[i], [])
        if runs and runs[-1][1] == i - 1:
            runs[-1][1] = i
        else:
            runs.append([i, i])
    return {r: ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in runs)
            for r, runs in out.items()}


def gray_frames(frames: Iterable[tuple[int, float, np.ndarray]]) -> Iterator[tuple[int, float, np.ndarray]]:
    """The frames converted to grey; run inside :func:`prefetch`'s thread, the conversion
    (a whole-frame ``cv2.cvtColor``, which releases the GIL) overlaps with the tracking."""
    for i, t, frame in frames:
        yield i, t, to_gray(frame)


def prefetch(iterator: Iterator, depth: int = 16) -> Iterator:
    """Run ``iterator`` (frame decoding) in a background thread, ``depth`` items ahead.

    OpenCV releases the GIL while decoding, so decoding and tracking overlap on two cores.
    Exceptions of the producer are re-raised in the consumer.
    """
    q: queue.Queue = queue.Queue(maxsize=depth)
    done = object()
    stop = threading.Event()

    def produce() -> None:
        try:
            for item in iterator:
                if stop.is_set():
                    return
                q.put(item)
            q.put(done)
        except BaseException as exc:  # handed to the consumer
            q.put(exc)

    th = threading.Thread(target=produce, daemon=True)
    th.start()
    try:
        while True:
            item = q.get()
            if item is done:
                break
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        while th.is_alive():   # drain so the producer can finish
            try:
                q.get_nowait()
            except queue.Empty:
                th.join(timeout=0.05)


def track_video(path, marker: Marker, params: TrackingParams, *,
                fps_override: float | None = None, camera_matrix=None,
                dist_coeffs=None, plane_homography=None) -> pd.DataFrame:
    """Decode ``path`` (in a background thread) and track the marker (:func:`track_frames`)."""
    from pipeline.video import iter_frames, probe_video

    info = probe_video(path, fps_override)
    return track_frames(prefetch(gray_frames(iter_frames(path, fps_override))), marker, params,
                        n_frames=info.n_frames, camera_matrix=camera_matrix,
                        dist_coeffs=dist_coeffs, plane_homography=plane_homography)
