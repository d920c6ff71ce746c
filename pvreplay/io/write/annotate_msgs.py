"""Message definitions of the annotated MCAP that no standard ROS 2 install ships.

``foxglove_msgs/msg/ImageAnnotations`` (with ``CircleAnnotation``, ``PointsAnnotation``,
``TextAnnotation``, ``Point2`` and ``Color``) is copied from foxglove/schemas
(``ros_foxglove_msgs/ros2``, the version shipped as ``ros-<distro>-foxglove-msgs``): Foxglove
draws a topic of that name and layout over an image. ``pvreplay_msgs/msg/FrameState`` is
pvreplay's own: one named field per ``frames.csv`` column, so Plot panels address
``/pvreplay/state.err_r`` instead of ``data.2``; it is generated from
``records.FRAME_COLUMNS``, so the message and the CSV cannot disagree.

``schema_text`` joins a definition and its dependencies the way rosbag2 stores them in a
``ros2msg`` schema: the main text, then per dependency a line of 80 ``=``, ``MSG: pkg/Type``
and its text.
"""

from __future__ import annotations

from pvreplay.records import FRAME_COLUMNS

FOXGLOVE_COLOR = """\
# foxglove_msgs/msg/Color
# A color in RGBA format

# Red value between 0 and 1
float64 r

# Green value between 0 and 1
float64 g

# Blue value between 0 and 1
float64 b

# Alpha value between 0 and 1
float64 a
"""

FOXGLOVE_POINT2 = """\
# foxglove_msgs/msg/Point2
# A point representing a position in 2D space

# x coordinate position
float64 x

# y coordinate position
float64 y
"""

FOXGLOVE_CIRCLE = """\
# foxglove_msgs/msg/CircleAnnotation
# A circle annotation on a 2D image

# Timestamp of circle
builtin_interfaces/Time timestamp

# Center of the circle in 2D image coordinates
foxglove_msgs/Point2 position

# Circle diameter
float64 diameter

# Line thickness
float64 thickness

# Fill color
foxglove_msgs/Color fill_color

# Outline color
foxglove_msgs/Color outline_color
"""

FOXGLOVE_POINTS = (
    """\
# foxglove_msgs/msg/PointsAnnotation
# An array of points on a 2D image

# Timestamp of annotation
builtin_interfaces/Time timestamp

uint8 UNKNOWN=0

# Individual points: 0, 1, 2, ...
uint8 POINTS=1

# Closed polygon: 0-1, 1-2, ..., (n-1)-n, n-0
uint8 LINE_LOOP=2

# Connected line segments: 0-1, 1-2, ..., (n-1)-n
uint8 LINE_STRIP=3

# Individual line segments: 0-1, 2-3, 4-5, ...
uint8 LINE_LIST=4

# Type of points annotation to draw
uint8 type

# Points in 2D image coordinates (pixels).
# These coordinates use the top-left corner of the top-left pixel of the image as the origin.
foxglove_msgs/Point2[] points

# Outline color
foxglove_msgs/Color outline_color

"""
    "# Per-point colors, if `type` is `POINTS`, or per-segment stroke colors, "
    "if `type` is `LINE_LIST`, `LINE_STRIP` or `LINE_LOOP`.\n"
    """foxglove_msgs/Color[] outline_colors

# Fill color
foxglove_msgs/Color fill_color

# Stroke thickness in pixels
float64 thickness
"""
)

FOXGLOVE_TEXT = """\
# foxglove_msgs/msg/TextAnnotation
# A text label on a 2D image

# Timestamp of annotation
builtin_interfaces/Time timestamp

# Bottom-left origin of the text label in 2D image coordinates (pixels)
foxglove_msgs/Point2 position

# Text to display
string text

# Font size in pixels
float64 font_size

# Text color
foxglove_msgs/Color text_color

# Background fill color
foxglove_msgs/Color background_color
"""

FOXGLOVE_IMAGE_ANNOTATIONS = """\
# foxglove_msgs/msg/ImageAnnotations
# Array of annotations for a 2D image

# Circle annotations
foxglove_msgs/CircleAnnotation[] circles

# Points annotations
foxglove_msgs/PointsAnnotation[] points

# Text annotations
foxglove_msgs/TextAnnotation[] texts
"""

BUILTIN_TIME = "int32 sec\nuint32 nanosec\n"
STD_HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"

#: ``frames.csv`` columns that hold text or integers; every other column is a float64.
TEXT_COLUMNS: tuple[str, ...] = ("status", "flags", "depth_src", "height_src", "nmpc_status")
INT_COLUMNS: tuple[str, ...] = ("t_ns", "frame", "nmpc_iters")


def frame_state_definition() -> str:
    """``pvreplay_msgs/msg/FrameState``: a header, then one field per ``frames.csv`` column."""
    lines = [
        "# pvreplay_msgs/msg/FrameState",
        "# One frame of a pvreplay replay: the frames.csv row (docs/outputs.md), NaN = not computed.",
        "",
        "# stamp: the color image's; frame_id: the camera's",
        "std_msgs/Header header",
    ]
    for name, (unit, text) in FRAME_COLUMNS.items():
        kind = "string" if name in TEXT_COLUMNS else "int64" if name in INT_COLUMNS else "float64"
        lines += ["", f"# {text}" + (f" [{unit}]" if unit else ""), f"{kind} {name}"]
    return "\n".join(lines) + "\n"


#: Every custom type: name -> (own definition, dependencies in schema order).
DEFINITIONS: dict[str, tuple[str, tuple[str, ...]]] = {
    "foxglove_msgs/msg/Color": (FOXGLOVE_COLOR, ()),
    "foxglove_msgs/msg/Point2": (FOXGLOVE_POINT2, ()),
    "foxglove_msgs/msg/CircleAnnotation": (
        FOXGLOVE_CIRCLE,
        ("builtin_interfaces/msg/Time", "foxglove_msgs/msg/Point2", "foxglove_msgs/msg/Color"),
    ),
    "foxglove_msgs/msg/PointsAnnotation": (
        FOXGLOVE_POINTS,
        ("builtin_interfaces/msg/Time", "foxglove_msgs/msg/Point2", "foxglove_msgs/msg/Color"),
    ),
    "foxglove_msgs/msg/TextAnnotation": (
        FOXGLOVE_TEXT,
        ("builtin_interfaces/msg/Time", "foxglove_msgs/msg/Point2", "foxglove_msgs/msg/Color"),
    ),
    "foxglove_msgs/msg/ImageAnnotations": (
        FOXGLOVE_IMAGE_ANNOTATIONS,
        (
            "foxglove_msgs/msg/CircleAnnotation",
            "builtin_interfaces/msg/Time",
            "foxglove_msgs/msg/Point2",
            "foxglove_msgs/msg/Color",
            "foxglove_msgs/msg/PointsAnnotation",
            "foxglove_msgs/msg/TextAnnotation",
        ),
    ),
    "pvreplay_msgs/msg/FrameState": (
        frame_state_definition(),
        ("std_msgs/msg/Header", "builtin_interfaces/msg/Time"),
    ),
}
_BASE = {"builtin_interfaces/msg/Time": BUILTIN_TIME, "std_msgs/msg/Header": STD_HEADER}


def schema_text(msgtype: str) -> str:
    """The ``ros2msg`` schema of ``msgtype``: its definition and every dependency, rosbag2-style."""
    own, deps = DEFINITIONS[msgtype]
    parts = [own.rstrip("\n")]
    for dep in deps:
        text = _BASE[dep] if dep in _BASE else DEFINITIONS[dep][0]
        pkg, _, name = dep.split("/")
        parts.append("=" * 80 + f"\nMSG: {pkg}/{name}\n" + text.rstrip("\n"))
    return "\n".join(parts) + "\n"
