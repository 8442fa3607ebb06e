"""The measured motion of a drive (measured.csv), from its motion source (``pipeline.motion``).

``--track`` (with the drive's calibration) for a video drive; ``--motion-file`` (motion.csv)
or ``--bag`` (the drive's ROS bag with ``motion.topic``) for motion capture. The output is the
same for every source: ``t_source_s, x_m, y_m`` and ``yaw_rad`` where the source has a heading,
on the source's own clock, one row per real sample (gaps stay gaps).
"""
from __future__ import annotations

import logging
from typing import Sequence

from pipeline.cli import run_stage, stage_parser
from pipeline.errors import PipelineError

log = logging.getLogger("slipstudy.measured")


def main(argv: Sequence[str] | None = None) -> None:
    from pipeline.io import read_csv_table, read_yaml_object, write_csv
    from pipeline.motion.capture import read_capture
    from pipeline.motion.video import measured_from_track

    parser = stage_parser(__doc__)
    parser.add_argument("--meta", required=True)
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--track")
    source.add_argument("--motion-file")
    source.add_argument("--bag")
    parser.add_argument("--out-measured", required=True)
    args = parser.parse_args(argv)
    meta = read_yaml_object(args.meta, drive=args.drive)
    if args.track:
        track = read_csv_table(args.track, columns=("t_video_s", "u_px", "v_px", "lost"),
                               drive=args.drive)
        try:
            measured = measured_from_track(track, meta, drive=args.drive, file=args.meta)
        except PipelineError as exc:
            raise exc.with_context(drive=args.drive, file=args.track) from None
        if len(measured) < 2:
            raise PipelineError(f"only {len(measured)} visible frames: the marker was lost in "
                                f"(nearly) all of the video", drive=args.drive, file=args.track,
                                key="lost")
    else:
        measured = read_capture(meta, motion_file=args.motion_file, bag=args.bag,
                                drive=args.drive)
    span = measured["t_source_s"].iloc[-1] - measured["t_source_s"].iloc[0]
    log.info("%s: %d samples over %.3f s%s", args.drive, len(measured), span,
             ", with heading" if "yaw_rad" in measured.columns else "")
    write_csv(args.out_measured, measured, float_format=None)  # shortest exact repr (bag stamps)


if __name__ == "__main__":
    run_stage(main, stage="measured")
