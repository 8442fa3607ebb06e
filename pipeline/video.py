"""Reading the camera recording: frame count, rate, size, and frames with their times.

Frames are decoded with OpenCV's ``VideoCapture`` (FFmpeg back end, the fastest decoder at
hand); frame times come from the container's presentation timestamps, read by demuxing the
stream with PyAV (packets only, no decoding, so it costs next to nothing). ``t_video_s`` is
measured from the first frame's timestamp, so the first frame is at 0 s as in Tracker. With
``fps_override`` (``video.fps`` in ``drive.yaml``) the times are ``frame_index / fps`` instead.

A file that is not a video, cannot be opened, or holds fewer frames than its header
announces (a recording cut short) raises :class:`~pipeline.errors.PipelineError` naming it.

An image sequence (a folder of numbered images, or a Tracker project ``.trz`` holding one; see
:mod:`pipeline.image_sequence`) is read through the same three functions; its frame times are
``frame_index / fps`` with ``fps`` from ``video.fps`` or the project's ``delta_t``.
"""
from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from functools import lru_cache
from pathlib import Path
from typing import Iterator

import numpy as np

from pipeline import image_sequence as images
from pipeline.errors import PipelineError

#: A video whose header gives no frame count is considered cut short when it decodes to
#: fewer than this fraction of ``duration * fps`` frames (the duration is an estimate there).
_ESTIMATED_COUNT_SLACK = 0.98


@dataclass(frozen=True)
class VideoInfo:
    """What a video holds.

    Attributes
    ----------
    n_frames : int
        Number of frames (packets of the video stream).
    fps : float
        Mean frame rate in frames/s (``fps_override`` when given).
    width, height : int
        Frame size in pixels.
    """

    n_frames: int
    fps: float
    width: int
    height: int


@dataclass(frozen=True)
class _StreamIndex:
    t_video_s: tuple[float, ...]   # presentation times of the frames, sorted, from the first
    expected_frames: int | None    # frame count the header announces (None: unknown)
    estimated: bool                # expected_frames is an estimate from the duration
    fps: float
    width: int
    height: int


def _open_error(path: Path, what: str) -> PipelineError:
    return PipelineError(f"cannot be read as a video ({what}); expected an mp4/avi/mov/mkv "
                         f"recording that FFmpeg can decode", file=path)


@lru_cache(maxsize=16)
def _index(path_str: str, mtime_ns: int, size: int) -> _StreamIndex:
    """Demux the video stream once (no decoding) to get its timestamps and header counts."""
    import av

    path = Path(path_str)
    try:
        container = av.open(path_str)
    except Exception as exc:  # PyAV raises many FFmpeg error types; all mean "not a video"
        raise _open_error(path, str(exc).split(":")[0]) from None
    with container:
        if not container.streams.video:
            raise _open_error(path, "no video stream")
        stream = container.streams.video[0]
        width, height = stream.codec_context.width, stream.codec_context.height
        rate = stream.average_rate or stream.guessed_rate
        time_base = stream.time_base or Fraction(1, 1)
        pts: list[int] = []
        n_packets = 0
        try:
            for packet in container.demux(stream):
                if packet.size == 0:   # the flushing packet at the end
                    continue
                n_packets += 1
                if packet.pts is not None:
                    pts.append(packet.pts)
        except Exception as exc:
            raise PipelineError(f"the video stream is damaged ({exc}); the recording is cut "
                                f"or corrupt", file=path) from None
        header_frames = int(stream.frames or 0)
        duration_s = None
        if stream.duration is not None:
            duration_s = float(stream.duration * time_base)
        elif container.duration is not None:   # microseconds, counted from time 0
            duration_s = (container.duration - (container.start_time or 0)) / 1_000_000.0
    if n_packets == 0 or not width or not height:
        raise _open_error(path, "no frames")
    if len(pts) == n_packets:
        ordered = np.sort(np.asarray(pts, dtype=np.int64))
        t = (ordered - ordered[0]) * float(time_base)
        fps = (n_packets - 1) / t[-1] if n_packets > 1 and t[-1] > 0 else float(rate or 0)
    else:  # a container without timestamps (some AVI): evenly spaced at the nominal rate
        if not rate:
            raise _open_error(path, "neither frame timestamps nor a frame rate")
        fps = float(rate)
        t = np.arange(n_packets) / fps
    if not fps or not np.isfinite(fps):
        fps = float(rate) if rate else 0.0
    if header_frames > 0:
        expected, estimated = header_frames, False
    elif duration_s and fps:
        expected, estimated = int(round(duration_s * fps)), True
    else:
        expected, estimated = None, False
    return _StreamIndex(tuple(float(x) for x in t), expected, estimated, float(fps),
                        int(width), int(height))


def _stream_index(path: str | Path) -> _StreamIndex:
    path = Path(path)
    if not path.is_file():
        raise PipelineError("video file not found", file=path)
    st = path.stat()
    return _index(str(path), st.st_mtime_ns, st.st_size)


def _cut_problem(index: _StreamIndex, n_available: int) -> str | None:
    """Why a video with ``n_available`` frames is cut short, or None when it is complete."""
    if index.expected_frames is None:
        return None
    if index.estimated:
        if n_available < _ESTIMATED_COUNT_SLACK * index.expected_frames - 1:
            return (f"the recording is cut short: its duration implies about "
                    f"{index.expected_frames} frames, only {n_available} could be read")
        return None
    if n_available < index.expected_frames:
        return (f"the recording is cut short: its header announces {index.expected_frames} "
                f"frames, only {n_available} could be read")
    return None


def probe_video(path: str | Path, fps_override: float | None = None) -> VideoInfo:
    """Frame count, rate and size of a video.

    Parameters
    ----------
    path : str or Path
        The video file.
    fps_override : float, optional
        Frame rate to report instead of the container's (``video.fps`` of ``drive.yaml``).

    Returns
    -------
    VideoInfo

    Raises
    ------
    PipelineError
        If the file is missing, not a video, or shorter than its header says.
    """
    if images.is_image_sequence(path):
        seq = images.image_sequence(path)
        fps = images.require_fps(seq, fps_override)
        width, height = images.checked_size(path)
        return VideoInfo(n_frames=len(seq.names), fps=fps, width=width, height=height)
    index = _stream_index(path)
    problem = _cut_problem(index, len(index.t_video_s))
    if problem:
        raise PipelineError(problem, file=path)
    fps = float(fps_override) if fps_override else index.fps
    return VideoInfo(n_frames=len(index.t_video_s), fps=fps, width=index.width,
                     height=index.height)


def frame_times(path: str | Path, fps_override: float | None = None) -> np.ndarray:
    """Times of all frames, shape (n_frames,), seconds from the first frame."""
    if images.is_image_sequence(path):
        seq = images.image_sequence(path)
        return np.arange(len(seq.names)) / images.require_fps(seq, fps_override)
    index = _stream_index(path)
    if fps_override:
        return np.arange(len(index.t_video_s)) / float(fps_override)
    return np.asarray(index.t_video_s, dtype=float)


def iter_frames(path: str | Path, fps_override: float | None = None, start: int = 0,
                stop: int | None = None, *, threads: int | None = None
                ) -> Iterator[tuple[int, float, np.ndarray]]:
    """Decode frames ``start <= frame_index < stop`` in order.

    Parameters
    ----------
    path : str or Path
        The video file.
    fps_override : float, optional
        When given, ``t_video_s = frame_index / fps_override``; otherwise the container's
        presentation timestamps, measured from the first frame.
    start, stop : int
        Frame index range (``stop=None``: to the end).
    threads : int, optional
        FFmpeg's decoding threads (``None``: its default, one per core). The same frames either
        way; one thread spends the least CPU (paper_straight's 335 frames: 0.30 vs 0.42 CPU s)
        where other jobs keep the cores busy.

    Yields
    ------
    frame_index : int
    t_video_s : float
        Seconds on the video clock.
    bgr : ndarray, shape (height, width, 3), uint8
        The frame in OpenCV's BGR channel order.

    Raises
    ------
    PipelineError
        If the file cannot be decoded, or ends before the frames its header announces
        (raised when the iteration reaches the missing frames).
    """
    import cv2

    path = Path(path)
    if images.is_image_sequence(path):
        yield from _iter_sequence(path, fps_override, start, stop)
        return
    index = _stream_index(path)
    problem = _cut_problem(index, len(index.t_video_s))
    if problem:   # known from the demuxed packets already: fail before any work is done
        raise PipelineError(problem, file=path)
    times = frame_times(path, fps_override)
    n_total = len(times)
    stop = n_total if stop is None else min(int(stop), n_total)
    capture = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG,
                               [] if threads is None else [cv2.CAP_PROP_N_THREADS, int(threads)])
    if not capture.isOpened():
        raise _open_error(path, "OpenCV/FFmpeg cannot open it")
    try:
        i = 0
        while i < stop:
            if i < start:
                ok = capture.grab()      # decode without converting: cheaper than read()
                frame = None
            else:
                ok, frame = capture.read()
            if not ok:
                break
            if frame is not None:
                yield i, float(times[i]), frame
            i += 1
        n_read = i
    finally:
        capture.release()
    # Frames the demuxer saw but the decoder could not produce, or fewer than announced.
    if n_read < stop:
        raise PipelineError(f"the recording is cut or corrupt: frame {n_read} of {n_total} "
                            f"cannot be decoded", file=path)


def _iter_sequence(path: Path, fps_override: float | None, start: int,
                   stop: int | None) -> Iterator[tuple[int, float, np.ndarray]]:
    """:func:`iter_frames` of an image sequence (every frame's size checked first)."""
    info = probe_video(path, fps_override)
    seq = images.image_sequence(path)
    stop = info.n_frames if stop is None else min(int(stop), info.n_frames)
    for k, bgr in images.iter_images(seq, start, stop):
        if bgr.shape[:2] != (info.height, info.width):   # a header that lied
            raise PipelineError(f"frame {k} decodes to {bgr.shape[1]} x {bgr.shape[0]} px, "
                                f"expected {info.width} x {info.height}", file=seq.where(k))
        yield k, k / info.fps, bgr
