"""Videos stored as numbered still images: a drive's ``video/`` folder, or the image sequence
inside a Tracker project (``.trz`` whose video is an ``ImageVideo``).

High-speed cameras write one image per frame (``frame_0001.tif``, ``frame_0002.tif``, ...), and
Tracker opens such a sequence natively. The frames are the files of *one* numbered series
(a common prefix, a frame number, one suffix among ``.jpg``/``.jpeg``/``.png``/``.tif``/``.tiff``)
in the order of their numbers, which must follow each other without a gap; every frame must have
the same size. A still image carries no time, so the frame rate comes from ``video.fps`` in
``drive.yaml`` (required for a ``video/`` folder) or from the project's ``delta_t``.

:func:`pipeline.video.probe_video` and :func:`pipeline.video.iter_frames` read these as they read
a movie file; this module finds the frames, checks them and decodes them.
"""
from __future__ import annotations

import io
import re
import zipfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path, PurePosixPath
from typing import Iterator

import numpy as np

from pipeline.errors import PipelineError

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff")
_NUMBERED = re.compile(r"(?P<prefix>.*?)(?P<number>\d+)(?P<suffix>\.[A-Za-z]+)")
_SHOWN = 5   # names quoted in an error message, at most


@dataclass(frozen=True)
class ImageSequence:
    """The frames of an image-sequence video.

    Attributes
    ----------
    source : Path
        The ``video/`` folder, or the Tracker project (``.trz``) holding the images.
    names : tuple of str
        The frames' file names in the folder, or member names in the project zip, in frame order.
    fps : float or None
        Frame rate the source itself states (a Tracker project's ``1 / delta_t``); None for a
        folder (the rate must come from ``video.fps``).
    in_zip : bool
        The frames are members of the ``source`` zip.
    """

    source: Path
    names: tuple[str, ...]
    fps: float | None
    in_zip: bool

    def read_bytes(self, k: int, zf: zipfile.ZipFile | None = None) -> bytes:
        """The encoded bytes of frame ``k``."""
        if self.in_zip:
            return zf.read(self.names[k])
        return (self.source / self.names[k]).read_bytes()

    def where(self, k: int) -> str:
        """Frame ``k``'s file, for messages."""
        return f"{self.source}:{self.names[k]}" if self.in_zip else str(self.source / self.names[k])


def is_image_sequence(path: str | Path) -> bool:
    """Whether ``path`` is read as an image sequence (a folder, or a Tracker project zip)."""
    path = Path(path)
    return path.is_dir() or (path.suffix.lower() in (".trz", ".zip") and path.is_file())


def numbered_series(names: list[str], *, where: str) -> list[str]:
    """Order the images of one numbered series by frame number and check the series.

    Parameters
    ----------
    names : list of str
        File names (or zip member names) of the images.
    where : str
        The folder or project, for messages.

    Returns
    -------
    list of str
        ``names`` in frame order.

    Raises
    ------
    PipelineError
        If there is no image, the names do not form one series (different prefixes or
        suffixes, a name without a number, two files with the same number), or numbers are
        missing between the first and the last.
    """
    images = [n for n in names if PurePosixPath(n).suffix.lower() in IMAGE_SUFFIXES]
    if not images:
        raise PipelineError(f"no frames: expected numbered images ({', '.join(IMAGE_SUFFIXES)}), "
                            f"e.g. frame_0001.png, frame_0002.png, ...", file=where)
    parsed, unnumbered = {}, []
    for n in images:
        m = _NUMBERED.fullmatch(PurePosixPath(n).name)
        if m is None:
            unnumbered.append(n)
        else:
            parsed[n] = (m["prefix"], m["suffix"].lower(), int(m["number"]))
    if unnumbered:
        raise PipelineError(f"image names without a frame number: {', '.join(unnumbered[:_SHOWN])}; "
                            f"expected one numbered series like frame_0001.png", file=where)
    series = sorted({(p, s) for p, s, _ in parsed.values()})
    if len(series) > 1:
        shown = ", ".join(f"{p}<number>{s}" for p, s in series[:_SHOWN])
        raise PipelineError(f"the images form {len(series)} numbered series ({shown}); expected "
                            f"one (one prefix, one file type): move the others out", file=where)
    by_number: dict[int, str] = {}
    for n, (_, _, k) in parsed.items():
        if k in by_number:
            raise PipelineError(f"two images with frame number {k}: {by_number[k]} and {n}",
                                file=where)
        by_number[k] = n
    first, last = min(by_number), max(by_number)
    missing = [k for k in range(first, last + 1) if k not in by_number]
    if missing:
        shown = ", ".join(str(k) for k in missing[:_SHOWN]) + (", ..." if len(missing) > _SHOWN else "")
        raise PipelineError(f"gap in the frame numbering: {len(missing)} frame(s) missing between "
                            f"{first} and {last} (numbers {shown}); frames must follow each other "
                            f"(a missing image would shift every later frame's time)", file=where)
    return [by_number[k] for k in range(first, last + 1)]


def _project_series(path: Path) -> ImageSequence:
    """The image sequence of a Tracker project zip whose video is an ``ImageVideo``."""
    from pipeline.tracker_io import read_tracker_project

    project = read_tracker_project(path)
    if project.video_class != "ImageVideo" or not project.video_path:
        kind = project.video_class or "no video"
        raise PipelineError(f"the Tracker project's video is not an image sequence ({kind}: "
                            f"{project.video_path}); extract a movie as video.mp4 beside "
                            f"drive.yaml", file=path)
    with zipfile.ZipFile(path) as zf:
        members = [n for n in zf.namelist() if not n.endswith("/")]
    if project.video_paths:   # an explicit list of the frames
        wanted = [str(PurePosixPath(p)) for p in project.video_paths]
        absent = [p for p in wanted if p not in members]
        if absent:
            raise PipelineError(f"the project lists frames its zip does not hold: "
                                f"{', '.join(absent[:_SHOWN])}", file=path)
        names = wanted
    else:   # Tracker's rule: the first image's numbered series, in its folder
        first = PurePosixPath(project.video_path)
        m = _NUMBERED.fullmatch(first.name)
        if str(first) not in members:
            raise PipelineError(f"the project's video {first} is not in the zip; expected the "
                                f"images saved inside the .trz", file=path)
        if m is None:
            names = [str(first)]
        else:
            pat = re.compile(re.escape(m["prefix"]) + r"\d+" + re.escape(m["suffix"]), re.I)
            names = [n for n in members if PurePosixPath(n).parent == first.parent
                     and pat.fullmatch(PurePosixPath(n).name)]
            names = numbered_series(names, where=f"{path}:{first.parent}")
            names = names[names.index(str(first)):]
    dt = project.video_delta_t_s or project.frame_interval_s
    fps = 1.0 / dt if dt else None
    return ImageSequence(path, tuple(names), fps, True)


@lru_cache(maxsize=16)
def _sequence(path_str: str, mtime_ns: int) -> ImageSequence:
    path = Path(path_str)
    if path.is_dir():
        names = sorted(p.name for p in path.iterdir() if p.is_file() and not p.name.startswith("."))
        return ImageSequence(path, tuple(numbered_series(names, where=str(path))), None, False)
    if not zipfile.is_zipfile(path):
        raise PipelineError("not a Tracker project zip (.trz) nor a folder of images", file=path)
    return _project_series(path)


def image_sequence(path: str | Path) -> ImageSequence:
    """Find and check the frames of the image sequence at ``path`` (folder or ``.trz``).

    Raises
    ------
    PipelineError
        If ``path`` is missing, holds no numbered series, or has gaps in the numbering.
    """
    path = Path(path)
    if not path.exists():
        raise PipelineError("video not found", file=path)
    return _sequence(str(path), path.stat().st_mtime_ns)


def require_fps(seq: ImageSequence, fps_override: float | None) -> float:
    """The frame rate of ``seq``: ``fps_override`` (``video.fps``), else the project's own."""
    fps = fps_override or seq.fps
    if not fps:
        raise PipelineError(f"an image-sequence video has no frame times: set video.fps (frames "
                            f"per second of the camera) in drive.yaml for {seq.source}",
                            key="video.fps")
    return float(fps)


def frame_sizes(seq: ImageSequence) -> tuple[int, int]:
    """The common (width, height) of every frame, read from the image headers only.

    Raises
    ------
    PipelineError
        Naming the first frame whose size differs from the first frame's, or a frame whose
        header cannot be read.
    """
    from PIL import Image, UnidentifiedImageError

    sizes = {}
    zf = zipfile.ZipFile(seq.source) if seq.in_zip else None
    try:
        for k in range(len(seq.names)):
            try:
                src = io.BytesIO(seq.read_bytes(k, zf)) if zf else seq.source / seq.names[k]
                with Image.open(src) as im:
                    size = im.size
            except (UnidentifiedImageError, OSError) as exc:
                raise PipelineError(f"frame {k} cannot be read as an image ({exc})",
                                    file=seq.where(k)) from None
            if sizes and size not in sizes:
                (w0, h0), = sizes
                raise PipelineError(f"frame {k} is {size[0]} x {size[1]} px, frame 0 "
                                    f"({seq.names[0]}) {w0} x {h0} px; every frame of an image "
                                    f"sequence must have the same size", file=seq.where(k))
            sizes[size] = k
    finally:
        if zf:
            zf.close()
    (w, h), = sizes
    return int(w), int(h)


@lru_cache(maxsize=16)
def _checked_size(path_str: str, mtime_ns: int) -> tuple[int, int]:
    return frame_sizes(image_sequence(path_str))


def checked_size(path: str | Path) -> tuple[int, int]:
    """:func:`frame_sizes` of the sequence at ``path``, cached per folder/project version."""
    path = Path(path)
    image_sequence(path)   # existence and numbering first
    return _checked_size(str(path), path.stat().st_mtime_ns)


def iter_images(seq: ImageSequence, start: int, stop: int) -> Iterator[tuple[int, np.ndarray]]:
    """Decode frames ``start <= k < stop`` of ``seq`` as BGR uint8 arrays (H, W, 3).

    Raises
    ------
    PipelineError
        Naming the frame's file when it cannot be decoded.
    """
    import cv2

    zf = zipfile.ZipFile(seq.source) if seq.in_zip else None
    try:
        for k in range(start, stop):
            data = np.frombuffer(seq.read_bytes(k, zf), np.uint8)
            bgr = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
            if bgr is None:
                raise PipelineError(f"frame {k} cannot be decoded as an image",
                                    file=seq.where(k))
            yield k, bgr
    finally:
        if zf:
            zf.close()
