"""Default type stores join only when a log lacks a type; the fast parsers' standard layouts are rosbags'."""

from __future__ import annotations

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from pvreplay.io.messages import typestore as rosbags_types
from pvreplay.io.messages.decoder import MessageDecoder
from pvreplay.records import RawMessage, TopicInfo

ROS2 = get_typestore(Stores.ROS2_HUMBLE)
COMPRESSED = "sensor_msgs/msg/CompressedImage"
TWIST = "geometry_msgs/msg/TwistStamped"


@pytest.mark.parametrize("encoding", ["ros1", "cdr"])
def test_standard_layouts_are_the_default_stores(encoding: str) -> None:
    store = get_typestore(rosbags_types.DEFAULT_STORES[encoding])
    for name, layout in rosbags_types.STANDARD_LAYOUTS[encoding].items():
        assert layout == list(store.fielddefs[name][1]), name


def _topic(name: str, typename: str, *, definition: bool = True) -> TopicInfo:
    text, _ = ROS2.generate_msgdef(typename, ros_version=2)
    return TopicInfo(name, typename, "cdr", 1, text if definition else None, "msg", None)


def _twist_raw() -> RawMessage:
    t = ROS2.types
    msg = t[TWIST](
        header=t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=3, nanosec=4), frame_id="b"
        ),
        twist=t["geometry_msgs/msg/Twist"](
            linear=t["geometry_msgs/msg/Vector3"](x=1.0, y=2.0, z=3.0),
            angular=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.5),
        ),
    )
    return RawMessage("/cmd", TWIST, "cdr", 7, bytes(ROS2.serialize_cdr(msg, TWIST)))


def _compressed_raw() -> RawMessage:
    import cv2

    ok, jpeg = cv2.imencode(".jpg", np.full((8, 8, 3), 90, np.uint8))
    assert ok
    t = ROS2.types
    msg = t[COMPRESSED](
        header=t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=1, nanosec=2), frame_id="c"
        ),
        format="jpeg",
        data=jpeg.reshape(-1),
    )
    return RawMessage("/cam", COMPRESSED, "cdr", 5, bytes(ROS2.serialize_cdr(msg, COMPRESSED)))


def test_a_log_with_its_definitions_needs_no_default_store(monkeypatch: pytest.MonkeyPatch) -> None:
    loads: list[str] = []
    real = rosbags_types.default_store.__wrapped__
    monkeypatch.setattr(rosbags_types, "default_store", lambda enc: loads.append(enc) or real(enc))
    dec = MessageDecoder([_topic("/cam", COMPRESSED), _topic("/cmd", TWIST)])
    dec.check(_topic("/cam", COMPRESSED), "color")
    dec.check(_topic("/cmd", TWIST), "cmd")
    color = dec.color(_compressed_raw())
    assert color.image.shape == (8, 8, 3) and dec.stamp_ns(_compressed_raw()) == 1_000_000_002
    assert dec._is_fast(_compressed_raw(), COMPRESSED)  # the standard layout, without the store
    cmd = dec.twist(_twist_raw())
    assert (cmd.vx, cmd.vy, cmd.vz, cmd.wz) == (1.0, 2.0, 3.0, 0.5)
    assert loads == []


def test_a_type_the_log_does_not_define_comes_from_the_default_store() -> None:
    dec = MessageDecoder([_topic("/cmd", TWIST, definition=False)])
    assert dec.types.has_type(TWIST, "cdr")
    cmd = dec.twist(_twist_raw())
    assert (cmd.vx, cmd.wz) == (1.0, 0.5) and dec.stamp_ns(_twist_raw()) == 3_000_000_004
