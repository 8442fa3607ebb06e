"""ROS bags (ROS 1, ROS 2 sqlite3 / mcap folders, bare .mcap) written with rosbags, read back,
and compared with their CSV twin: the same commanded.csv, exactly."""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin, Writer as Writer2

from pipeline.errors import PipelineError
from pipeline.leo_msgs import (JOINT_STATES_TOPIC, WHEEL_STATES_ORDER, WHEEL_STATES_TOPIC,
                               WHEEL_STATES_TYPE, typestore_with_leo_msgs)
from pipeline.wheels import WHEELS, commanded_from_angles, read_wheel_log

R = 0.064


def _drive_samples(n=120, seed=1):
    """Float32 wheel states of a short drive, at ~20 Hz with jitter, log clock from 1700000000 s."""
    rng = np.random.default_rng(seed)
    t_ns = 1_700_000_000 * 10**9 + np.cumsum(rng.integers(45_000_000, 55_000_000, n))
    tau = (t_ns - t_ns[0]) * 1e-9
    omega = np.clip(tau, 0, 1) * 5.0  # ramp to 5 rad/s
    base = np.cumsum(omega * 0.05)
    pos = np.stack([base * (1 + 0.01 * k) + 0.7 * k for k in range(4)], axis=1).astype(np.float32)
    vel = np.stack([omega * (1 + 0.01 * k) for k in range(4)], axis=1).astype(np.float32)
    trq = (0.1 + 0.01 * rng.standard_normal((n, 4))).astype(np.float32)
    return t_ns, pos, vel, trq  # arrays indexed [sample, wheel in WHEELS order]


def _csv_twin(path: Path, t_ns, pos, vel, trq):
    t_s = [int(t) // 10**9 + (int(t) % 10**9) * 1e-9 for t in t_ns]
    frame = pd.DataFrame({"t_s": t_s})
    for k, w in enumerate(WHEELS):
        frame[f"{w}_rad"] = pos[:, k].astype(np.float64)
    for k, w in enumerate(WHEELS):
        frame[f"{w}_vel_rads"] = vel[:, k].astype(np.float64)
    for k, w in enumerate(WHEELS):
        frame[f"{w}_torque_Nm"] = trq[:, k].astype(np.float64)
    frame.to_csv(path, index=False, float_format="%.17g")


def _wheel_states_msgs(store, t_ns, pos, vel, trq):
    Msg = store.types[WHEEL_STATES_TYPE]
    Time = store.types["builtin_interfaces/msg/Time"]
    order = [WHEELS.index(w) for w in WHEEL_STATES_ORDER]  # firmware order FL, RL, FR, RR
    for i, t in enumerate(t_ns):
        yield int(t) + 3_000_000, Msg(  # received 3 ms after the stamp
            stamp=Time(sec=int(t) // 10**9, nanosec=int(t) % 10**9),
            position=pos[i, order].astype(np.float32), velocity=vel[i, order].astype(np.float32),
            torque=trq[i, order].astype(np.float32), pwm_duty_cycle=np.zeros(4, np.float32))


def write_ros2_bag(path: Path, samples, storage: StoragePlugin, *, joint_states=False):
    store = typestore_with_leo_msgs(2)
    with Writer2(path, version=9, storage_plugin=storage) as writer:
        other = writer.add_connection("/battery", "std_msgs/msg/Float32", typestore=store)
        writer.write(other, 1, store.serialize_cdr(store.types["std_msgs/msg/Float32"](data=12.0),
                                                   "std_msgs/msg/Float32"))
        if joint_states:
            conn = writer.add_connection(JOINT_STATES_TOPIC, "sensor_msgs/msg/JointState",
                                         typestore=store)
            for ts, msg in _joint_state_msgs(store, *samples):
                writer.write(conn, ts, store.serialize_cdr(msg, "sensor_msgs/msg/JointState"))
        else:
            conn = writer.add_connection(WHEEL_STATES_TOPIC, WHEEL_STATES_TYPE, typestore=store)
            for ts, msg in _wheel_states_msgs(store, *samples):
                writer.write(conn, ts, store.serialize_cdr(msg, WHEEL_STATES_TYPE))


def write_ros1_bag(path: Path, samples):
    store = typestore_with_leo_msgs(1)
    with Writer1(path) as writer:
        conn = writer.add_connection(WHEEL_STATES_TOPIC, WHEEL_STATES_TYPE, typestore=store)
        for ts, msg in _wheel_states_msgs(store, *samples):
            writer.write(conn, ts, store.serialize_ros1(msg, WHEEL_STATES_TYPE))


def _joint_state_msgs(store, t_ns, pos, vel, trq):
    Msg = store.types["sensor_msgs/msg/JointState"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    names = ["wheel_RR_joint", "wheel_FL_joint", "wheel_RL_joint", "wheel_FR_joint"]
    idx = [WHEELS.index(n.split("_")[1]) for n in names]
    for i, t in enumerate(t_ns):
        header = Header(stamp=Time(sec=int(t) // 10**9, nanosec=int(t) % 10**9), frame_id="")
        yield int(t), Msg(header=header, name=names,
                          position=pos[i, idx].astype(np.float64),
                          velocity=vel[i, idx].astype(np.float64),
                          effort=trq[i, idx].astype(np.float64))


@pytest.fixture(scope="module")
def samples():
    return _drive_samples()


@pytest.fixture(scope="module")
def csv_commanded(tmp_path_factory, samples):
    p = tmp_path_factory.mktemp("csv") / "wheels.csv"
    _csv_twin(p, *samples)
    return commanded_from_angles(read_wheel_log(p, {}), R)


def _commanded_text(frame: pd.DataFrame) -> str:
    return frame.to_csv(index=False, float_format="%.17g")


@pytest.mark.parametrize("kind", ["ros2_sqlite3", "ros2_mcap", "bare_mcap", "ros1"])
def test_bag_and_csv_twin_give_the_same_commanded(tmp_path, samples, csv_commanded, kind):
    if kind == "ros1":
        path = tmp_path / "wheels.bag"
        write_ros1_bag(path, samples)
    else:
        folder = tmp_path / "wheels"
        storage = StoragePlugin.SQLITE3 if kind == "ros2_sqlite3" else StoragePlugin.MCAP
        write_ros2_bag(folder, samples, storage)
        path = folder
        if kind == "bare_mcap":
            inner = next(folder.glob("*.mcap"))
            path = tmp_path / "wheels.mcap"
            shutil.move(inner, path)
            shutil.rmtree(folder)
    log = read_wheel_log(path, {})
    assert list(log.columns[:5]) == ["t_s", "FL_rad", "FR_rad", "RL_rad", "RR_rad"]
    assert "FL_vel_rads" in log.columns and "RR_torque_Nm" in log.columns
    commanded = commanded_from_angles(log, R)
    pd.testing.assert_frame_equal(commanded, csv_commanded, check_exact=True)
    assert _commanded_text(commanded) == _commanded_text(csv_commanded)


def test_joint_states_map_by_name(tmp_path, samples, csv_commanded):
    folder = tmp_path / "wheels"
    write_ros2_bag(folder, samples, StoragePlugin.SQLITE3, joint_states=True)
    commanded = commanded_from_angles(read_wheel_log(folder, {}), R)
    pd.testing.assert_frame_equal(commanded, csv_commanded, check_exact=True)


def test_bag_without_wheel_topic_lists_topics(tmp_path):
    store = typestore_with_leo_msgs(2)
    folder = tmp_path / "wheels"
    with Writer2(folder, version=9) as writer:
        conn = writer.add_connection("/battery", "std_msgs/msg/Float32", typestore=store)
        writer.write(conn, 1, store.serialize_cdr(store.types["std_msgs/msg/Float32"](data=1.0),
                                                  "std_msgs/msg/Float32"))
    with pytest.raises(PipelineError, match=r"topics found: /battery \(std_msgs/msg/Float32\)"):
        read_wheel_log(folder, {}, drive="d")


def test_bag_with_decreasing_stamps_refused(tmp_path, samples):
    t_ns, pos, vel, trq = samples
    t_ns = t_ns.copy()
    t_ns[10] = t_ns[9]
    folder = tmp_path / "wheels"
    write_ros2_bag(folder, (t_ns, pos, vel, trq), StoragePlugin.SQLITE3)
    with pytest.raises(PipelineError, match="strictly increasing.*number 11"):
        read_wheel_log(folder, {})


def test_unreadable_bag(tmp_path):
    p = tmp_path / "wheels.bag"
    p.write_bytes(b"not a bag at all")
    with pytest.raises(PipelineError, match="cannot open"):
        read_wheel_log(p, {})
