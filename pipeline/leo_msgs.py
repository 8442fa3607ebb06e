"""ROS message definitions of the LEO Rover firmware, registered with ``rosbags`` from their text.

``leo_msgs/msg/WheelStates`` is published by the firmware on ``/firmware/wheel_states`` at about
20 Hz; arrays are in wheel order FL, RL, FR, RR.
"""
from __future__ import annotations

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

WHEEL_STATES_TYPE = "leo_msgs/msg/WheelStates"
WHEEL_STATES_TOPIC = "/firmware/wheel_states"
JOINT_STATES_TOPIC = "/joint_states"
# Order of the four entries of every WheelStates array.
WHEEL_STATES_ORDER = ("FL", "RL", "FR", "RR")

WHEEL_STATES_MSG = """\
builtin_interfaces/Time stamp
float32[4] position
float32[4] velocity
float32[4] torque
float32[4] pwm_duty_cycle
"""


def typestore_with_leo_msgs(ros_version: int = 2):
    """A rosbags typestore (ROS 2 Humble or ROS 1 Noetic) with ``leo_msgs/msg/WheelStates`` added."""
    store = get_typestore(Stores.ROS2_HUMBLE if ros_version == 2 else Stores.ROS1_NOETIC)
    store.register(get_types_from_msg(WHEEL_STATES_MSG, WHEEL_STATES_TYPE))
    return store
