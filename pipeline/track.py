"""Stage ``track``: the marked body point through the video (``track.csv``, and the same track
as Tracker-importable text). The tracker itself is the :mod:`pipeline.tracking` package (see
``docs/tracking.md``).
"""
from __future__ import annotations

from typing import Sequence

from pipeline.cli import log, run_stage, stage_parser
from pipeline.errors import PipelineError
from pipeline.tracking import (Marker, TrackingParams, plane_of, to_tracker_text,
                               track_video)
from pipeline.tracking.tag import TagMarker, track_tag_frames


def track_summary(track, meta, params, *, image_size_px, drive=None, meta_path=None) -> dict:
    """``track.json``: the track's and the calibration's figures, and their checks."""
    from pipeline.calibration import calibration_from_meta
    from pipeline.checks import CheckParams, checks_json, log_checks
    from pipeline.track_checks import calibration_checks, lost_reason_checks, track_checks

    p = CheckParams.from_config(params.get("checks"))
    out, found = track_checks(track, (meta.get("marker") or {}).get("radius_px"), p)
    reasons, reason_found = lost_reason_checks(track.attrs.get("lost_reason_counts"), len(track))
    out.update(reasons)
    found += reason_found
    if meta.get("calibration"):
        cal = calibration_from_meta(meta, drive=drive, file=meta_path)
        out["calibration"], cal_found = calibration_checks(cal, meta, params.get("robot"),
                                                           image_size_px, p)
        found += cal_found
    log_checks(log, found)
    out["checks"] = checks_json(found)
    return out


def main(argv: Sequence[str] | None = None) -> None:
    from pipeline.config import read_yaml
    from pipeline.io import atomic_path, write_csv, write_json
    from pipeline.video import probe_video

    parser = stage_parser(__doc__)
    parser.add_argument("--meta", required=True)
    parser.add_argument("--video", required=True)
    parser.add_argument("--out-track", required=True)
    parser.add_argument("--out-tracker-text", required=True)
    parser.add_argument("--out-track-json", help="track.json: the track's and the calibration's "
                        "figures and checks (docs/formats.md)")
    args = parser.parse_args(argv)
    try:
        meta = read_yaml(args.meta)
        params = TrackingParams.from_config(args.params.get("tracking"))
        tag = TagMarker.from_meta(meta)
        marker = None if tag is not None else Marker.from_meta(meta)
        fps = (meta.get("video") or {}).get("fps")
        info = probe_video(args.video, fps)
        try:
            cal = meta.get("calibration") or {}
            if tag is not None:
                from pipeline.calibration import calibration_from_meta
                from pipeline.tracking.run import gray_frames, prefetch
                from pipeline.video import iter_frames

                calibration = calibration_from_meta(meta, drive=args.drive, file=args.meta,
                                                    video=args.video)
                track = track_tag_frames(prefetch(gray_frames(iter_frames(args.video, fps))), tag, params,
                                         calibration)
            else:
                track = track_video(args.video, marker, params, fps_override=fps,
                                    camera_matrix=cal.get("camera_matrix"),
                                    dist_coeffs=cal.get("dist_coeffs"),
                                    plane_homography=plane_of(meta, args.drive, args.meta,
                                                              video=args.video))
        except PipelineError as exc:
            f = args.meta if exc.key and exc.key.startswith(("marker", "calibration")) else args.video
            raise exc.with_context(drive=args.drive, file=f) from None
    except PipelineError as exc:
        raise exc.with_context(drive=args.drive, file=args.video) from None
    summary = None
    if args.out_track_json:
        summary = track_summary(track, meta, args.params, image_size_px=(info.width, info.height),
                                drive=args.drive, meta_path=args.meta)
    write_csv(args.out_track, track)
    if summary is not None:
        write_json(args.out_track_json, summary)
    with atomic_path(args.out_tracker_text) as tmp:
        tmp.write_text(to_tracker_text(track, width=info.width, height=info.height,
                                       name=f"{args.drive} marker"), encoding="utf-8")


if __name__ == "__main__":
    run_stage(main, stage="track")
