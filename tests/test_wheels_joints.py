"""JointState wheel logs with the joint mapping and tick positions of drive.yaml ``wheels:``
(``{topic, joints: {FL: ..., ...}, position: ticks|rad}``): real ROS 1 bags written with
rosbags and read back, and property tests of the joint mapping."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.rosbag1 import Writer as Writer1

from pipeline.errors import PipelineError
from pipeline.leo_msgs import typestore_with_leo_msgs
from pipeline.wheels import WHEELS, joint_indices, read_wheel_log

JOINTS = {"FL": "front_left", "FR": "front_right", "RL": "rear_left", "RR": "rear_right"}
TPR = 210


def write_joint_bag(path, t_ns, positions, names, *, topic="/wheel_states", velocity=None):
    """A ROS 1 bag of JointState messages; ``positions[i]`` in the order of ``names``."""
    store = typestore_with_leo_msgs(1)
    Msg = store.types["sensor_msgs/msg/JointState"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    with Writer1(path) as writer:
        conn = writer.add_connection(topic, "sensor_msgs/msg/JointState", typestore=store)
        other = writer.add_connection("/robot/pose", "geometry_msgs/msg/PoseStamped",
                                      typestore=store)
        del other
        for i, t in enumerate(t_ns):
            header = Header(seq=i, stamp=Time(sec=int(t) // 10**9, nanosec=int(t) % 10**9),
                            frame_id="base_link")
            vel = np.full(len(names), 999.0) if velocity is None else velocity[i]
            msg = Msg(header=header, name=list(names), position=np.asarray(positions[i], float),
                      velocity=np.asarray(vel, float), effort=np.zeros(0))
            writer.write(conn, int(t) + 1_000_000, store.serialize_ros1(msg, Msg.__msgtype__))


def _ticks(n=60, seed=3):
    rng = np.random.default_rng(seed)
    t_ns = 1_649_348_542 * 10**9 + np.cumsum(rng.integers(19_000_000, 22_000_000, n))
    steps = rng.integers(0, 5, size=(n, 4))
    steps[0] = 0
    start = np.array([17313, 11359, 15421, 13209])
    return t_ns, start + np.cumsum(steps * np.array([1, -1, 1, -1]), axis=0)


def test_ticks_with_mapping_become_radians(tmp_path):
    t_ns, ticks = _ticks()
    order = ["rear_right", "front_left", "rear_left", "front_right"]   # not the wheel order
    col = {JOINTS[w]: k for k, w in enumerate(WHEELS)}
    rows = [[ticks[i, col[name]] for name in order] for i in range(len(t_ns))]
    bag = tmp_path / "wheels.bag"
    write_joint_bag(bag, t_ns, rows, order)
    meta = {"wheels": {"topic": "/wheel_states", "joints": JOINTS, "position": "ticks"},
            "encoder": {"ticks_per_rev": TPR}}
    log = read_wheel_log(bag, meta)
    assert list(log.columns) == ["t_s", "FL_rad", "FR_rad", "RL_rad", "RR_rad"]  # RPM dropped
    for k, w in enumerate(WHEELS):
        expect = (ticks[:, k] - ticks[0, k]) * 2 * math.pi / TPR
        np.testing.assert_allclose(log[f"{w}_rad"], expect, rtol=0, atol=1e-12)
    stamps = np.array([int(t) // 10**9 + (int(t) % 10**9) * 1e-9 for t in t_ns])
    np.testing.assert_allclose(log["t_s"], stamps, rtol=0, atol=1e-9)   # header stamps, not record time


def test_radians_default_keeps_velocity(tmp_path):
    t_ns, ticks = _ticks(20)
    angles = ticks * 0.01
    bag = tmp_path / "wheels.bag"
    write_joint_bag(bag, t_ns, angles, [JOINTS[w] for w in WHEELS],
                    velocity=np.ones((len(t_ns), 4)) * 2.5)
    log = read_wheel_log(bag, {"wheels": {"topic": "/wheel_states", "joints": JOINTS}})
    np.testing.assert_allclose(log["FR_rad"], angles[:, 1])   # rad: as published
    assert np.all(log["RL_vel_rads"] == 2.5)


def test_unknown_joint_named_with_the_mapping(tmp_path):
    t_ns, ticks = _ticks(5)
    bag = tmp_path / "wheels.bag"
    write_joint_bag(bag, t_ns, ticks, [JOINTS[w] for w in WHEELS])
    joints = dict(JOINTS, RR="rear_rigth")
    with pytest.raises(PipelineError, match=r"no joint for wheel\(s\) RR.*RR: rear_rigth") as e:
        read_wheel_log(bag, {"wheels": {"joints": joints, "position": "ticks"},
                             "encoder": {"ticks_per_rev": TPR}}, drive="d")
    assert e.value.key == "wheels.joints"


def test_wrong_topic_lists_the_topics(tmp_path):
    t_ns, ticks = _ticks(5)
    bag = tmp_path / "wheels.bag"
    write_joint_bag(bag, t_ns, ticks, [JOINTS[w] for w in WHEELS])
    with pytest.raises(PipelineError, match=r"topic /joint_states.*/wheel_states "
                                            r"\(sensor_msgs/msg/JointState\)"):
        read_wheel_log(bag, {"wheels": {"topic": "/joint_states"}})
    # the pose topic is there, but it is not a wheel message
    with pytest.raises(PipelineError, match="no leo_msgs/msg/WheelStates or"):
        read_wheel_log(bag, {"wheels": {"topic": "/robot/pose"}})


def test_ticks_need_ticks_per_rev_and_integers(tmp_path):
    t_ns, ticks = _ticks(5)
    bag = tmp_path / "wheels.bag"
    write_joint_bag(bag, t_ns, ticks + 0.5, [JOINTS[w] for w in WHEELS])
    with pytest.raises(PipelineError, match="needs encoder.ticks_per_rev"):
        read_wheel_log(bag, {"wheels": {"position": "ticks"}})
    with pytest.raises(PipelineError, match="not an integer encoder count"):
        read_wheel_log(bag, {"wheels": {"position": "ticks"}, "encoder": {"ticks_per_rev": TPR}})


names_st = st.lists(st.text(alphabet="abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=12),
                    min_size=4, max_size=8, unique=True)


@settings(max_examples=200, deadline=None)
@given(names=names_st, data=st.data())
def test_mapping_finds_each_wheel_at_its_joint(names, data):
    """Whatever the order and extra joints, each wheel gets the index of its named joint."""
    chosen = data.draw(st.permutations(names))[:4]
    joints = dict(zip(WHEELS, chosen))
    idx = joint_indices(names, joints)
    assert idx == {w: names.index(joints[w]) for w in WHEELS}
    # a wheel whose joint is absent is missing, never guessed
    gone = data.draw(st.sampled_from(WHEELS))
    rest = [n for n in names if n != joints[gone]]
    assert gone not in joint_indices(rest, joints)
    assert set(joint_indices(rest, joints)) == set(WHEELS) - {gone}


@settings(max_examples=100, deadline=None)
@given(perm=st.permutations(list(range(4))))
def test_pattern_names_without_mapping(perm):
    """Without ``joints``, the usual names are recognised in any order."""
    base = ["front_left_wheel", "front_right_wheel", "rear_left_wheel", "rear_right_wheel"]
    names = [base[k] for k in perm]
    idx = joint_indices(names, None)
    assert {w: names[i] for w, i in idx.items()} == dict(zip(WHEELS, base))
