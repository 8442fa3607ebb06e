"""Motion sources (pipeline.motion): motion.csv and pose topics of real ROS 1 bags written with
rosbags, read back into the measured motion; held poses (dropouts) stay gaps."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.rosbag1 import Writer as Writer1

from pipeline.errors import PipelineError
from pipeline.leo_msgs import typestore_with_leo_msgs
from pipeline.motion.capture import (parse_motion_csv, read_pose_topic, tracked_point,
                                     yaw_from_quaternion)


def _quat(yaw, roll=0.0):
    """Quaternion of yaw about z, then roll about the body x axis (x, y, z, w)."""
    cy, sy, cr, sr = math.cos(yaw / 2), math.sin(yaw / 2), math.cos(roll / 2), math.sin(roll / 2)
    return (cy * sr, sy * sr, sy * cr, cy * cr)


def write_pose_bag(path, t_ns, xyz, yaws, *, msgtype="geometry_msgs/msg/PoseStamped",
                   topic="/robot/pose", lag_ns=30_000_000):
    store = typestore_with_leo_msgs(1)
    T = store.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    with Writer1(path) as writer:
        conn = writer.add_connection(topic, msgtype, typestore=store)
        for i, t in enumerate(t_ns):
            header = Header(seq=i, stamp=Time(sec=int(t) // 10**9, nanosec=int(t) % 10**9),
                            frame_id="world")
            q = T["geometry_msgs/msg/Quaternion"](*_quat(yaws[i]))
            if msgtype.endswith("PoseStamped"):
                p = T["geometry_msgs/msg/Point"](*xyz[i])
                msg = T[msgtype](header=header, pose=T["geometry_msgs/msg/Pose"](position=p,
                                                                                   orientation=q))
            elif msgtype.endswith("TransformStamped"):
                v = T["geometry_msgs/msg/Vector3"](*xyz[i])
                msg = T[msgtype](header=header, child_frame_id="robot",
                                 transform=T["geometry_msgs/msg/Transform"](translation=v,
                                                                            rotation=q))
            else:
                p = T["geometry_msgs/msg/Point"](*xyz[i])
                pose = T["geometry_msgs/msg/PoseWithCovariance"](
                    pose=T["geometry_msgs/msg/Pose"](position=p, orientation=q),
                    covariance=np.zeros(36))
                twist = T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](linear=T["geometry_msgs/msg/Vector3"](0, 0, 0),
                                                       angular=T["geometry_msgs/msg/Vector3"](0, 0, 0)),
                    covariance=np.zeros(36))
                msg = T[msgtype](header=header, child_frame_id="robot", pose=pose, twist=twist)
            writer.write(conn, int(t) + lag_ns, store.serialize_ros1(msg, msgtype))


def _pose_samples(n=200, seed=0):
    rng = np.random.default_rng(seed)
    t_ns = 1_649_348_542 * 10**9 + np.cumsum(rng.integers(4_000_000, 8_000_000, n))
    tau = (t_ns - t_ns[0]) * 1e-9
    xyz = np.stack([0.4 * tau, 0.1 * tau, 0.3 + 0 * tau], axis=1) + rng.normal(0, 2e-4, (n, 3))
    yaws = 0.5 * tau + 3.0       # passes +pi: must come out unwrapped
    return t_ns, xyz, yaws


@pytest.mark.parametrize("msgtype", ["geometry_msgs/msg/PoseStamped",
                                     "geometry_msgs/msg/TransformStamped", "nav_msgs/msg/Odometry"])
def test_pose_topic_types(tmp_path, msgtype):
    t_ns, xyz, yaws = _pose_samples()
    bag = tmp_path / "wheels.bag"
    write_pose_bag(bag, t_ns, xyz, yaws, msgtype=msgtype)
    frame, info = read_pose_topic(bag, "/robot/pose")
    assert list(frame.columns) == ["t_source_s", "x_m", "y_m", "yaw_rad"]
    stamps = np.array([int(t) // 10**9 + (int(t) % 10**9) * 1e-9 for t in t_ns])
    np.testing.assert_allclose(frame["t_source_s"], stamps, rtol=0, atol=1e-9)
    np.testing.assert_allclose(frame["x_m"], xyz[:, 0], atol=1e-12)
    np.testing.assert_allclose(frame["yaw_rad"], yaws, atol=1e-9)   # unwrapped past pi
    assert info["held"] == 0
    assert info["stamp_minus_record_s"] == pytest.approx(-0.030, abs=1e-6)


def test_held_poses_are_gaps(tmp_path):
    """A bridge that lost the body repeats its last pose: those repeats are not samples."""
    t_ns, xyz, yaws = _pose_samples()
    xyz[50:80] = xyz[49]
    yaws = yaws.copy()
    yaws[50:80] = yaws[49]
    bag = tmp_path / "wheels.bag"
    write_pose_bag(bag, t_ns, xyz, yaws)
    frame, info = read_pose_topic(bag, "/robot/pose")
    assert info["held"] == 30 and len(frame) == 170
    gap = np.diff(frame["t_source_s"].to_numpy()).max()
    assert gap == pytest.approx((t_ns[80] - t_ns[49]) * 1e-9, abs=1e-6)   # float64 epoch s: ~0.2 us


def test_pose_topic_wrong_name_or_type(tmp_path):
    t_ns, xyz, yaws = _pose_samples(10)
    bag = tmp_path / "wheels.bag"
    write_pose_bag(bag, t_ns, xyz, yaws)
    with pytest.raises(PipelineError, match=r"no topic /pose.*/robot/pose "
                                            r"\(geometry_msgs/msg/PoseStamped\)") as e:
        read_pose_topic(bag, "/pose", drive="d")
    assert e.value.key == "motion.topic"


def test_motion_csv_gaps_yaw_and_point():
    text = ("t_s,x_m,y_m,yaw_rad\n0.0,0,0,0\n0.01,0.01,0,0\n0.02,,,\n0.03,0.03,0,"
            f"{math.pi / 2}\n")
    frame = parse_motion_csv(text, point_m=[0.1, 0.0])
    assert list(frame["t_source_s"]) == [0.0, 0.01, 0.03]     # the dropout is a gap
    np.testing.assert_allclose(frame["x_m"], [0.1, 0.11, 0.03], atol=1e-12)
    np.testing.assert_allclose(frame["y_m"], [0.0, 0.0, 0.1], atol=1e-12)


@pytest.mark.parametrize("text, words", [
    ("t_s,x_m\n0,1\n", "missing column"),
    ("t_s,x_m,y_m\n0,0,0\n0,1,1\n", "strictly increasing; data row 2"),
    ("t_s,x_m,y_m\n0,0,0\n1,a,1\n", "expected a number in data row 2"),
    ("", "empty"),
])
def test_motion_csv_refusals(text, words):
    with pytest.raises(PipelineError, match=words):
        parse_motion_csv(text, path="motion.csv", drive="d")


def test_point_needs_yaw():
    with pytest.raises(PipelineError, match="needs the heading"):
        parse_motion_csv("t_s,x_m,y_m\n0,0,0\n1,1,1\n", point_m=[0.1, 0.0])


@settings(max_examples=200, deadline=None)
@given(yaw=st.floats(-math.pi + 1e-6, math.pi - 1e-6), roll=st.floats(-0.4, 0.4))
def test_yaw_of_a_tilted_body(yaw, roll):
    """A body frame rolled about its own x axis (a rigid body defined a bit tilted) keeps the
    heading of its x axis."""
    q = _quat(yaw, roll)
    assert float(yaw_from_quaternion(*q)) == pytest.approx(yaw, abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(yaw=st.floats(-4, 4), px=st.floats(-1, 1), py=st.floats(-1, 1))
def test_tracked_point_is_rigid(yaw, px, py):
    x, y = tracked_point(np.array([1.0]), np.array([2.0]), np.array([yaw]), [px, py])
    assert math.hypot(x[0] - 1.0, y[0] - 2.0) == pytest.approx(math.hypot(px, py), abs=1e-9)
