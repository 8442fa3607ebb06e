"""Motion sources: where a drive's measured motion comes from.

Every source produces the same table, ``measured.csv`` (:data:`MEASURED_COLUMNS`): the tracked
point's position in metres on the source's own clock, one row per sample the source really
has (a lost video frame or a motion-capture dropout is a missing row, never an invented one),
plus ``yaw_rad`` where the source knows the heading. The sync, trajectory, slip and model
stages read only this table, so they are the same for every source.

Sources (one module each):

* :mod:`pipeline.motion.video` — the marker's track in the video (``track.csv``) through the
  calibration; the clock is the video's.
* :mod:`pipeline.motion.capture` — motion capture: ``motion.csv`` (``t_s, x_m, y_m``, optional
  ``yaw_rad``) or a pose topic of the drive's ROS bag (``geometry_msgs/msg/PoseStamped``,
  ``geometry_msgs/msg/TransformStamped``, ``nav_msgs/msg/Odometry``); the clock is the
  file's / the messages' header stamps.
"""
from __future__ import annotations

MEASURED_COLUMNS = ["t_source_s", "x_m", "y_m"]
YAW_COLUMN = "yaw_rad"
