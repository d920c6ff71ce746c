"""Topic selection: command line, reference names, RealSense layout, then type and encoding."""

from __future__ import annotations

import pytest

from pvreplay.errors import TopicError
from pvreplay.io.stream.select import image_kind, select_topics
from pvreplay.records import TopicInfo

IMG = "sensor_msgs/msg/Image"
CIMG = "sensor_msgs/msg/CompressedImage"


def _t(name: str, msgtype: str, count: int = 10) -> TopicInfo:
    return TopicInfo(name=name, msgtype=msgtype, encoding="cdr", count=count)


def test_reference_topics_win() -> None:
    topics = [
        _t("/camera/color/image_raw", IMG),
        _t("/camera/aligned_depth_to_color/image_raw", IMG),
        _t("/other/image", IMG, 100),
        _t("/dji_sdk/odometry", "nav_msgs/msg/Odometry", 50),
        _t("/odom2", "nav_msgs/msg/Odometry", 500),
        _t("/camera/color/camera_info", "sensor_msgs/msg/CameraInfo"),
        _t("/m100/velocityControl", "geometry_msgs/msg/TwistStamped"),
    ]
    sel = select_topics(topics)
    assert sel.color == "/camera/color/image_raw"
    assert sel.depth == "/camera/aligned_depth_to_color/image_raw"
    assert sel.odom == "/dji_sdk/odometry"
    assert sel.camera_info == "/camera/color/camera_info"
    assert sel.cmd == "/m100/velocityControl"
    assert all(
        sel.reasons[r] == "reference topic name" for r in ("color", "depth", "odom", "camera_info", "cmd")
    )


def test_renamed_topics_are_told_apart_by_encoding() -> None:
    topics = [_t("/uav/front", IMG), _t("/uav/range", IMG), _t("/uav/state", "nav_msgs/Odometry")]
    encodings = {"/uav/front": "rgb8", "/uav/range": "32FC1"}
    sel = select_topics(topics, probe=lambda t: encodings[t.name])
    assert (sel.color, sel.depth, sel.odom) == ("/uav/front", "/uav/range", "/uav/state")
    assert "encoding" in sel.reasons["color"]


def test_compressed_topics_by_format() -> None:
    topics = [_t("/a/compressed", CIMG), _t("/b/compressedDepth", CIMG)]
    formats = {
        "/a/compressed": "bgr8; jpeg compressed bgr8",
        "/b/compressedDepth": "16UC1; compressedDepth png",
    }
    sel = select_topics(topics, probe=lambda t: formats[t.name])
    assert (sel.color, sel.depth) == ("/a/compressed", "/b/compressedDepth")


def test_name_guess_without_probe_and_missing_roles() -> None:
    sel = select_topics([_t("/cam/rgb", IMG), _t("/cam/depth", IMG)])
    assert (sel.color, sel.depth, sel.odom, sel.cmd) == ("/cam/rgb", "/cam/depth", None, None)
    assert "no_odom" in sel.reasons["odom"]


def test_no_color_topic_is_reported_not_raised() -> None:
    sel = select_topics([_t("/chatter", "std_msgs/msg/String")])
    assert sel.color is None
    assert sel.reasons["color"] == "no color image topic in the log"


def test_override_must_exist_and_lists_topics() -> None:
    with pytest.raises(TopicError, match=r"'/nope' does not exist; topics in the log: /a, /b"):
        select_topics([_t("/a", IMG), _t("/b", IMG)], overrides={"color": "/nope"})


def test_override_must_have_a_usable_type() -> None:
    with pytest.raises(TopicError, match="not usable as odom"):
        select_topics([_t("/a", IMG)], overrides={"odom": "/a"})


def test_override_is_used_and_other_roles_still_chosen() -> None:
    topics = [_t("/camera/color/image_raw", IMG), _t("/mine", IMG), _t("/d", IMG)]
    sel = select_topics(
        topics, overrides={"color": "/mine"}, probe=lambda t: "16UC1" if t.name == "/d" else "bgr8"
    )
    assert sel.color == "/mine"
    assert sel.reasons["color"] == "named on the command line"
    assert sel.depth == "/d"


def test_camera_info_beside_the_color_topic() -> None:
    topics = [
        _t("/left/image", IMG),
        _t("/left/camera_info", "sensor_msgs/CameraInfo", 1),
        _t("/right/camera_info", "sensor_msgs/CameraInfo", 5),
    ]
    assert select_topics(topics).camera_info == "/left/camera_info"


@pytest.mark.parametrize(
    ("encoding", "kind"),
    [
        ("bgr8", "color"),
        ("RGB8", "color"),
        ("mono8", "color"),
        ("16UC1", "depth"),
        ("32FC1", "depth"),
        ("mono16", "depth"),
        ("16UC1; compressedDepth", "depth"),
        ("jpeg", "color"),
        ("bayer_rggb8", None),
        (None, None),
    ],
)
def test_image_kind(encoding: str | None, kind: str | None) -> None:
    assert image_kind(encoding) == kind
