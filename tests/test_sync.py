"""Synchronisation: matching rules, interpolation against hand computation, defects, memory bound."""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Iterator

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from pvreplay.io.messages.decoder import MessageDecoder
from pvreplay.io.stream.sync import interpolate_odometry, synchronise
from pvreplay.records import CameraIntrinsics, Odometry, RawMessage, TopicInfo

STORE = get_typestore(Stores.ROS2_HUMBLE)
T = STORE.types
IMAGE = "sensor_msgs/msg/Image"
ODOM = "nav_msgs/msg/Odometry"
TWIST = "geometry_msgs/msg/TwistStamped"
INFO = "sensor_msgs/msg/CameraInfo"
MS = 1_000_000
BASE = 1_700_000_000 * 1_000_000_000

TOPICS = [
    TopicInfo("/color", IMAGE, "cdr", 0),
    TopicInfo("/depth", IMAGE, "cdr", 0),
    TopicInfo("/odom", ODOM, "cdr", 0),
    TopicInfo("/cmd", TWIST, "cdr", 0),
    TopicInfo("/info", INFO, "cdr", 0),
]
DEFAULT_CAM = CameraIntrinsics(640, 480, 204.0, 204.0, 318.0, 238.69, source="webots")


def _header(t_ns: int, frame_id: str = "f"):
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000),
        frame_id=frame_id,
    )


def _image(t_ns: int, encoding: str, value: int, *, short: bool = False) -> bytes:
    bpp = 2 if encoding == "16UC1" else 1
    pixels = np.full(4 * bpp, value % 256, dtype=np.uint8)
    msg = T[IMAGE](
        header=_header(t_ns),
        height=2,
        width=2,
        encoding=encoding,
        is_bigendian=0,
        step=2 * bpp,
        data=pixels[:-1] if short else pixels,
    )
    return bytes(STORE.serialize_cdr(msg, IMAGE))


def color(t_ns: int, log_ns: int | None = None, *, short: bool = False) -> RawMessage:
    return RawMessage(
        "/color", IMAGE, "cdr", t_ns if log_ns is None else log_ns, _image(t_ns, "mono8", 7, short=short)
    )


def depth(t_ns: int, log_ns: int | None = None, *, short: bool = False) -> RawMessage:
    return RawMessage(
        "/depth", IMAGE, "cdr", t_ns if log_ns is None else log_ns, _image(t_ns, "16UC1", 1, short=short)
    )


def odom(
    t_ns: int, *, x: float = 0.0, yaw: float = 0.0, u: float = 0.0, log_ns: int | None = None
) -> RawMessage:
    quat = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
    vec = T["geometry_msgs/msg/Vector3"]
    msg = T[ODOM](
        header=_header(t_ns),
        child_frame_id="base",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=x, y=2 * x, z=1.0), orientation=quat
            ),
            covariance=np.zeros(36),
        ),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](
                linear=vec(x=u, y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=0.1)
            ),
            covariance=np.zeros(36),
        ),
    )
    return RawMessage(
        "/odom", ODOM, "cdr", t_ns if log_ns is None else log_ns, bytes(STORE.serialize_cdr(msg, ODOM))
    )


def cmd(t_ns: int, vx: float) -> RawMessage:
    vec = T["geometry_msgs/msg/Vector3"]
    msg = T[TWIST](
        header=_header(t_ns),
        twist=T["geometry_msgs/msg/Twist"](linear=vec(x=vx, y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=0.0)),
    )
    return RawMessage("/cmd", TWIST, "cdr", t_ns, bytes(STORE.serialize_cdr(msg, TWIST)))


def info(t_ns: int, fx: float) -> RawMessage:
    msg = T[INFO](
        header=_header(t_ns),
        height=480,
        width=640,
        distortion_model="plumb_bob",
        d=np.zeros(5),
        k=np.array([fx, 0, 320, 0, fx, 240, 0, 0, 1], dtype=float),
        r=np.eye(3).ravel(),
        p=np.zeros(12),
        binning_x=0,
        binning_y=0,
        roi=T["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        ),
    )
    return RawMessage("/info", INFO, "cdr", t_ns, bytes(STORE.serialize_cdr(msg, INFO)))


def by_log_time(msgs: Iterable[RawMessage]) -> list[RawMessage]:
    return sorted(msgs, key=lambda m: m.log_time_ns)


def run(msgs: Iterable[RawMessage], **kwargs):
    kwargs.setdefault("depth", "/depth")
    kwargs.setdefault("odom", "/odom")
    kwargs.setdefault("cmd", None)
    kwargs.setdefault("camera_info", None)
    kwargs.setdefault("camera_default", DEFAULT_CAM)
    sync = synchronise(iter(msgs), MessageDecoder(TOPICS), color="/color", **kwargs)
    return list(sync), sync.stats


# -- depth ------------------------------------------------------------------------------------


def test_exact_depth_match_and_indices() -> None:
    stamps = [BASE + k * 33 * MS for k in range(5)]
    frames, stats = run(by_log_time([*map(color, stamps), *map(depth, stamps)]), odom=None)
    assert [f.index for f in frames] == [0, 1, 2, 3, 4]
    assert [f.t_ns for f in frames] == stamps
    assert all(f.depth is not None and f.depth.t_ns == f.t_ns and f.depth_dt_ns == 0 for f in frames)
    assert all(f.issues == () for f in frames)
    assert frames[0].depth.depth_mm.dtype == np.uint16
    assert stats.depth_matched == 5 and stats.depth_unmatched == 0 and stats.color_frames == 5
    assert stats.explain() == []


def test_depth_within_and_outside_slop() -> None:
    colors = [BASE, BASE + 100 * MS, BASE + 200 * MS]
    depths = [BASE + 15 * MS, BASE + 100 * MS - 20 * MS, BASE + 200 * MS + 21 * MS]
    frames, stats = run(by_log_time([*map(color, colors), *map(depth, depths)]), odom=None)
    assert frames[0].depth_dt_ns == 15 * MS
    assert frames[1].depth_dt_ns == -20 * MS  # the slop is inclusive
    assert frames[2].depth is None and frames[2].depth_dt_ns is None
    assert stats.depth_matched == 2 and stats.depth_unmatched == 1


def test_nearest_depth_of_two_and_tie_takes_earlier() -> None:
    t = BASE + 500 * MS
    frames, _ = run(by_log_time([color(t), depth(t - 8 * MS), depth(t + 5 * MS)]), odom=None)
    assert frames[0].depth_dt_ns == 5 * MS
    frames, _ = run(by_log_time([color(t), depth(t - 6 * MS), depth(t + 6 * MS)]), odom=None)
    assert frames[0].depth_dt_ns == -6 * MS


def test_depth_arriving_late_in_log_time_still_matches() -> None:
    """Depth recorded 300 ms after the color it belongs to (slower pipeline) is waited for."""
    stamps = [BASE + k * 50 * MS for k in range(6)]
    msgs = [color(t) for t in stamps] + [depth(t, log_ns=t + 300 * MS) for t in stamps]
    frames, stats = run(by_log_time(msgs), odom=None)
    assert [f.depth_dt_ns for f in frames] == [0] * 6
    assert stats.depth_matched == 6


def test_no_depth_topic_and_time_offset_explained() -> None:
    colors = [BASE + k * 100 * MS for k in range(4)]
    frames, stats = run(map(color, colors), depth=None, odom=None)
    assert all(f.depth is None and f.odom is None and f.issues == () for f in frames)
    offset = 12_300 * MS
    msgs = by_log_time([*map(color, colors), *(depth(t + offset, log_ns=t) for t in colors)])
    frames, stats = run(msgs, odom=None)
    assert all(f.depth is None for f in frames)
    assert stats.depth_unmatched == 4
    assert stats.explain() == ["no color frame got a depth image: depth stamps are 12.3 s after color stamps"]
    early = by_log_time([*map(color, colors), *(depth(t - 5_000 * MS, log_ns=t) for t in colors)])
    _, stats = run(early, odom=None)
    assert stats.explain() == ["no color frame got a depth image: depth stamps are 5.0 s before color stamps"]
    near = by_log_time([*map(color, colors), *(depth(t + 50 * MS) for t in colors)])
    _, stats = run(near, odom=None)
    assert stats.explain() == ["no color frame got a depth image: depth stamps are 50 ms after color stamps"]
    # stamps scattered around the color stamps: no common offset, none close enough
    scattered = by_log_time(
        [
            *map(color, colors),
            depth(colors[1] - 30 * MS, colors[1] + 1),
            depth(colors[2] + 40 * MS, colors[2] + 1),
        ]
    )
    _, stats = run(scattered, odom=None)
    assert stats.explain() == [
        "no color frame got a depth image: depth and color stamps overlap but none is within 20 ms; "
        "the closest is 40 ms away"
    ]


# -- odometry -----------------------------------------------------------------------------------


def test_odometry_interpolation_by_hand() -> None:
    t0, t1 = BASE, BASE + 100 * MS
    tc = BASE + 25 * MS
    msgs = by_log_time([odom(t0, x=0.0, yaw=3.0, u=1.0), odom(t1, x=1.0, yaw=-3.0, u=2.0), color(tc)])
    frames, stats = run(msgs, depth=None)
    o = frames[0].odom
    assert o is not None
    # by hand: alpha = 0.25; yaw goes +0.2832 rad across +pi (unwrapped), not -6 rad
    assert o.x == pytest.approx(0.25)
    assert o.y == pytest.approx(0.5)
    assert o.u == pytest.approx(1.25)
    assert o.r == pytest.approx(0.1)
    assert o.yaw == pytest.approx(3.0 + 0.25 * (2 * math.pi - 6.0))
    assert o.t_ns == tc
    assert frames[0].odom_dt_ns == -25 * MS
    assert stats.odom_interpolated == 1 and stats.odom_matched == 1
    # across the wrap: 0.75 of the way gives 3.0 + 0.2124 -> wrapped to -3.0708
    frames, _ = run(by_log_time([odom(t0, yaw=3.0), odom(t1, yaw=-3.0), color(BASE + 75 * MS)]), depth=None)
    assert frames[0].odom.yaw == pytest.approx(3.0 + 0.75 * (2 * math.pi - 6.0) - 2 * math.pi)


def test_interpolate_odometry_function_matches_numpy() -> None:
    a = Odometry(0, 10, 1.0, 2.0, 3.0, 0.5, 0.1, 0.2, 0.3, 0.0, 0.0, 0.4)
    b = Odometry(200, 30, 3.0, -2.0, 4.0, 1.5, 0.5, 0.6, 0.7, 1.0, 2.0, 0.8)
    m = interpolate_odometry(a, b, 50)
    want = np.interp(50, [0, 200], [1.0, 3.0]), np.interp(50, [0, 200], [-0.0 + 2.0, -2.0])
    assert (m.x, m.y) == pytest.approx(want)
    assert m.yaw == pytest.approx(0.75)
    assert m.record_ns == 15
    assert m.state8()[4:] == pytest.approx([0.2, 0.3, 0.4, 0.5])


def test_odometry_nearest_mode() -> None:
    msgs = by_log_time([odom(BASE, x=0.0), odom(BASE + 100 * MS, x=1.0), color(BASE + 70 * MS)])
    frames, stats = run(msgs, depth=None, odom_mode="nearest")
    assert frames[0].odom.x == 1.0
    assert frames[0].odom.t_ns == BASE + 100 * MS
    assert frames[0].odom_dt_ns == 30 * MS
    assert stats.odom_nearest == 1 and stats.odom_interpolated == 0


def test_odometry_gap_rules() -> None:
    gap = 200 * MS
    a, b = BASE, BASE + 300 * MS
    # 150 ms from each side: both within the gap -> interpolated
    frames, _ = run(by_log_time([odom(a, x=0.0), odom(b, x=3.0), color(BASE + 150 * MS)]), depth=None)
    assert frames[0].odom.x == pytest.approx(1.5)
    # 50 ms after a, 250 ms before b: no interpolation, nearest within the gap
    frames, _ = run(by_log_time([odom(a, x=0.0), odom(b, x=3.0), color(BASE + 50 * MS)]), depth=None)
    assert frames[0].odom.x == 0.0 and frames[0].odom_dt_ns == -50 * MS
    # only a sample before, 100 ms earlier -> nearest; 250 ms earlier -> none
    frames, stats = run(
        by_log_time([odom(a, x=0.0), color(BASE + 100 * MS), color(BASE + 450 * MS)]),
        depth=None,
        odom_max_gap_ns=gap,
        lookahead_ns=0,
    )
    assert frames[0].odom.x == 0.0
    assert frames[1].odom is None and frames[1].odom_dt_ns is None
    assert stats.odom_matched == 1
    # exact stamp
    frames, _ = run(by_log_time([odom(a, x=5.0), color(a)]), depth=None)
    assert frames[0].odom.x == 5.0 and frames[0].odom_dt_ns == 0


def test_nan_odometry_is_kept_and_tagged() -> None:
    msgs = by_log_time([odom(BASE, x=float("nan")), odom(BASE + 20 * MS), color(BASE + 10 * MS)])
    frames, stats = run(msgs, depth=None)
    assert frames[0].odom is not None and math.isnan(frames[0].odom.x)
    assert frames[0].issues == ("nan_odom",)
    assert stats.nan_odom == 1


# -- commands, camera -----------------------------------------------------------------------------


def test_command_zero_order_hold() -> None:
    colors = [BASE - 50 * MS, BASE + 50 * MS, BASE + 100 * MS, BASE + 150 * MS]
    msgs = by_log_time([cmd(BASE, 0.1), cmd(BASE + 100 * MS, 0.2), *map(color, colors)])
    frames, _ = run(msgs, depth=None, odom=None, cmd="/cmd")
    assert frames[0].cmd is None
    assert [f.cmd.vx for f in frames[1:]] == [0.1, 0.2, 0.2]


def test_camera_default_then_camera_info() -> None:
    msgs = by_log_time([color(BASE), info(BASE + 10 * MS, 600.0), color(BASE + 20 * MS)])
    frames, stats = run(msgs, depth=None, odom=None, camera_info="/info", lookahead_ns=0)
    assert frames[0].camera == DEFAULT_CAM
    assert frames[1].camera.fx == 600.0 and frames[1].camera.source == "camera_info"
    assert stats.camera_info_messages == 1


# -- defects ---------------------------------------------------------------------------------------


def test_time_backwards_and_out_of_order_depth() -> None:
    colors = [BASE, BASE + 100 * MS, BASE + 50 * MS, BASE + 150 * MS]
    depths = [BASE + 100 * MS, BASE, BASE + 150 * MS, BASE + 50 * MS]  # stamps out of order
    msgs = [color(t, log_ns=BASE + k * MS) for k, t in enumerate(colors)]
    msgs += [depth(t, log_ns=BASE + k * MS) for k, t in enumerate(depths)]
    frames, stats = run(by_log_time(msgs), odom=None)
    assert [f.t_ns for f in frames] == colors
    assert [f.index for f in frames] == [0, 1, 2, 3]
    assert [f.issues for f in frames] == [(), (), ("time_backwards",), ()]
    assert all(f.depth is not None and f.depth.t_ns == f.t_ns for f in frames)
    assert stats.time_backwards == 1


def test_decode_failures_become_issues() -> None:
    msgs = by_log_time(
        [
            color(BASE),
            color(BASE + 50 * MS, short=True),
            color(BASE + 100 * MS),
            depth(BASE),
            depth(BASE + 50 * MS),
            depth(BASE + 100 * MS, short=True),
        ]
    )
    frames, stats = run(msgs, odom=None)
    assert len(frames) == 3
    assert frames[1].color is None and frames[1].t_ns == BASE + 50 * MS
    assert len(frames[1].issues) == 1 and frames[1].issues[0].startswith("decode_error:/color: ")
    assert "shorter than height*step" in frames[1].issues[0]
    assert frames[1].depth is not None
    assert frames[2].color is not None and frames[2].depth is None
    assert frames[2].issues[0].startswith("depth_decode_error:/depth: ")
    assert stats.color_decode_errors == 1 and stats.depth_decode_errors == 1


# -- streaming and memory ----------------------------------------------------------------------------


def _patched(template: bytes, t_ns: int) -> bytes:
    buf = bytearray(template)
    struct.pack_into("<iI", buf, 4, t_ns // 1_000_000_000, t_ns % 1_000_000_000)
    return bytes(buf)


def long_stream(n_frames: int, *, depth_offset_ns: int = 0, with_odom: bool = True) -> Iterator[RawMessage]:
    """A 30 Hz color + depth, 200 Hz odometry stream generated lazily in log-time order."""
    c_tpl, d_tpl, o_tpl = _image(0, "mono8", 1), _image(0, "16UC1", 1), odom(0).data
    rng = np.random.default_rng(3)
    period, odom_period = 33_333_333, 5 * MS
    odom_t = BASE - 20 * MS
    for k in range(n_frames):
        t = BASE + k * period
        while with_odom and odom_t <= t + 10 * MS:
            yield RawMessage("/odom", ODOM, "cdr", odom_t, _patched(bytes(o_tpl), odom_t))
            odom_t += odom_period
        yield RawMessage("/color", IMAGE, "cdr", t + 2 * MS, _patched(c_tpl, t))
        jitter = int(rng.integers(-3 * MS, 3 * MS))
        yield RawMessage("/depth", IMAGE, "cdr", t + 4 * MS, _patched(d_tpl, t + jitter + depth_offset_ns))


@pytest.mark.parametrize(("offset", "with_odom"), [(0, True), (0, False), (12_300 * MS, True)])
def test_memory_bounded_over_long_stream(offset: int, with_odom: bool) -> None:
    peaks = []
    for n in (300, 3000):
        sync = synchronise(
            long_stream(n, depth_offset_ns=offset, with_odom=with_odom),
            MessageDecoder(TOPICS),
            color="/color",
            depth="/depth",
            odom="/odom",
            cmd=None,
            camera_info=None,
            camera_default=None,
        )
        count = sum(1 for _ in sync)
        assert count == n
        peaks.append((sync.stats.peak_buffered_images, sync.stats.peak_buffered_odometry))
        if offset == 0:
            assert sync.stats.depth_matched == n
        else:
            assert sync.stats.explain()[0].endswith("depth stamps are 12.3 s after color stamps")
        if with_odom:
            assert sync.stats.odom_interpolated >= n - 1
    assert peaks[0] == peaks[1]  # the window does not grow with the log
    assert peaks[1][0] <= 32 + 64 + 1
    if offset == 0 and with_odom:
        assert peaks[1][0] <= 6  # settled frames leave at once: a handful of images in flight


def test_frames_stream_before_input_ends() -> None:
    consumed = 0

    def counting() -> Iterator[RawMessage]:
        nonlocal consumed
        for msg in long_stream(1000):
            consumed += 1
            yield msg

    sync = synchronise(
        counting(),
        MessageDecoder(TOPICS),
        color="/color",
        depth="/depth",
        odom="/odom",
        cmd=None,
        camera_info=None,
        camera_default=None,
    )
    first = next(iter(sync))
    assert first.index == 0
    assert consumed < 50


def test_iterating_twice_and_bad_mode() -> None:
    sync = synchronise(
        iter([]),
        MessageDecoder(TOPICS),
        color="/color",
        depth=None,
        odom=None,
        cmd=None,
        camera_info=None,
        camera_default=None,
    )
    assert list(sync) == []
    with pytest.raises(RuntimeError):
        list(sync)
    with pytest.raises(ValueError, match="odom_mode"):
        synchronise(iter([]), MessageDecoder(TOPICS), color="/color", odom_mode="cubic")


def test_every_color_message_yields_one_frame_random_stream() -> None:
    rng = np.random.default_rng(11)
    msgs = []
    for k in range(200):
        t = BASE + int(rng.integers(0, 10_000)) * MS
        topic = rng.choice(["c", "d", "o"], p=[0.4, 0.3, 0.3])
        log_ns = BASE + k * 10 * MS
        if topic == "c":
            msgs.append(color(t, log_ns))
        elif topic == "d":
            msgs.append(depth(t, log_ns))
        else:
            msgs.append(odom(t, x=float(k), log_ns=log_ns))
    frames, stats = run(msgs, max_pending=4, max_depth_buffer=5, max_odom_buffer=6)
    n_color = sum(m.topic == "/color" for m in msgs)
    assert len(frames) == n_color == stats.color_frames
    assert [f.record_ns for f in frames] == [m.log_time_ns for m in msgs if m.topic == "/color"]
    assert stats.peak_buffered_images <= 4 + 1 + 5
    for f in frames:
        if f.depth is not None:
            assert abs(f.depth.t_ns - f.t_ns) <= 20 * MS == stats.depth_slop_ns


def _with_encoding(raw: RawMessage, encoding: str) -> RawMessage:
    msg = STORE.deserialize_cdr(raw.data, IMAGE)
    msg.encoding = encoding
    return RawMessage(
        raw.topic, raw.msgtype, raw.encoding, raw.log_time_ns, bytes(STORE.serialize_cdr(msg, IMAGE))
    )


def test_unsupported_encoding_fatal_first_then_an_issue() -> None:
    from pvreplay.errors import UnsupportedEncodingError

    bad = _with_encoding(color(BASE), "bayer_rggb8")
    with pytest.raises(UnsupportedEncodingError, match="bayer_rggb8"):
        run([bad, color(BASE + 10 * MS)], depth=None, odom=None)
    frames, stats = run(
        [color(BASE), _with_encoding(color(BASE + 10 * MS), "bayer_rggb8"), color(BASE + 20 * MS)],
        depth=None,
        odom=None,
    )
    assert [f.color is None for f in frames] == [False, True, False]
    assert frames[1].issues[0].startswith("decode_error:") and "bayer_rggb8" in frames[1].issues[0]
    assert stats.color_decode_errors == 1
    with pytest.raises(UnsupportedEncodingError, match="'bgr8' is not supported for depth"):
        run([color(BASE), _with_encoding(depth(BASE), "bgr8")], odom=None)


def test_unsupported_encoding_after_a_failed_first_message_is_an_issue() -> None:
    """One rule: fatal only when the topic's first message has an unsupported encoding."""
    frames, stats = run(
        [color(BASE, short=True), _with_encoding(color(BASE + 10 * MS), "bayer_rggb8")], depth=None, odom=None
    )
    assert [f.issues[0].split(":")[0] for f in frames] == ["decode_error", "decode_error"]
    assert "bayer_rggb8" in frames[1].issues[0] and stats.color_decode_errors == 2


def _sync_warnings(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [
        r.getMessage()
        for r in caplog.records
        if r.name == "pvreplay.io.stream.sync" and r.levelname == "WARNING"
    ]


def test_decode_errors_warn_once_per_kind_with_a_count(caplog: pytest.LogCaptureFixture) -> None:
    msgs = [color(BASE + k * 10 * MS, short=k % 2 == 1) for k in range(7)]
    msgs.append(_with_encoding(color(BASE + 70 * MS), "bayer_rggb8"))
    with caplog.at_level("WARNING", logger="pvreplay"):
        frames, _ = run(msgs, depth=None, odom=None)
    assert len(frames) == 8
    warnings = _sync_warnings(caplog)
    assert len(warnings) == 2, warnings  # short data (3 frames) and the unsupported encoding (1)
    assert any(
        w.startswith("3 color messages could not be decoded") and "decode_error" in w for w in warnings
    )
    assert any(w.startswith("1 color messages") and "bayer_rggb8" in w for w in warnings)


@pytest.mark.parametrize("fx", [0.0, math.nan])
def test_uncalibrated_camera_info_warns_and_keeps_the_preset(
    caplog: pytest.LogCaptureFixture, fx: float
) -> None:
    msgs = [info(BASE, fx), color(BASE + 10 * MS), info(BASE + 15 * MS, fx), color(BASE + 20 * MS)]
    with caplog.at_level("WARNING", logger="pvreplay"):
        frames, stats = run(msgs, depth=None, odom=None, camera_info="/info", lookahead_ns=0)
    assert all(f.camera == DEFAULT_CAM for f in frames) and stats.camera_info_errors == 2
    (warning,) = _sync_warnings(caplog)
    assert warning.startswith("2 camera info messages could not be decoded") and "preset" in warning
