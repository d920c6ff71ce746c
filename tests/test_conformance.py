"""``pvreplay info --json`` against every entry of the shared conformance corpus.

The manifest records what reference tools read from logs written by other projects.
``storage_topics`` (counts straight from the storage files) is authoritative where the
peer is known to under-read (rosbags' QoS mismatch bug); the upstream record counts are
authoritative for the MCAP conformance suite.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

import pytest

from tests.conftest import conformance_manifest, require_conformance, run_cli

ENTRIES = conformance_manifest()


def _expected_topics(entry: dict[str, Any]) -> Counter[tuple[str, str, str]]:
    rows = entry.get("storage_topics") if entry.get("storage_topics") is not None else entry["topics"]
    counts: Counter[tuple[str, str, str]] = Counter()
    for row in rows:
        counts[(row["topic"], row["msgtype"], row["encoding"])] += row["count"]
    return counts


def _listed_topics(info: dict[str, Any]) -> Counter[tuple[str, str, str]]:
    counts: Counter[tuple[str, str, str]] = Counter()
    for row in info["topics"]:
        counts[(row["name"], row["type"], row["encoding"])] += row["count"]
    return counts


def _assert_one_error_line(result: Any, entry: dict[str, Any]) -> None:
    """Under ``--json`` an error is one JSON object on stdout (issue 12), with no ``error:`` line."""
    import json

    assert result.code == 2, f"{entry['path']}: expected exit 2, got {result.code}: {result.err}"
    out_lines = [line for line in result.out.splitlines() if line.strip()]
    assert len(out_lines) == 1, f"{entry['path']}: expected one JSON error object, got {out_lines}"
    error = json.loads(out_lines[0])
    assert error["exit_code"] == 2 and error["error"], error
    assert not any(line.startswith("error: ") for line in result.err.splitlines())
    assert "Traceback" not in result.err


@pytest.mark.parametrize("entry", ENTRIES or [None], ids=[e["path"] for e in ENTRIES] or ["absent"])
def test_info_matches_manifest(entry: dict[str, Any] | None) -> None:
    root = require_conformance()
    assert entry is not None
    result = run_cli("info", "--json", str(root / entry["path"]))
    outcome = entry["expected_outcome"]
    if outcome == "fail":
        _assert_one_error_line(result, entry)
        return
    if outcome == "read-or-fail" and result.code != 0:
        _assert_one_error_line(result, entry)
        return
    assert result.code == 0, f"{entry['path']}: exit {result.code}: {result.err}"
    info = result.json()
    assert "Traceback" not in result.err
    if outcome == "read-or-fail":
        return  # reading is acceptable; the manifest holds no authoritative counts for these layouts
    assert _listed_topics(info) == _expected_topics(entry)
    if "expected" in entry:
        assert info["message_count"] == entry["expected"]["message_count"]
    elif entry.get("storage_message_count") is not None:
        assert info["message_count"] == entry["storage_message_count"]
    else:
        assert info["message_count"] == entry["message_count"]
    if entry.get("start_ns") is not None:
        assert (info["start_ns"], info["end_ns"]) == (entry["start_ns"], entry["end_ns"])
    for key in ("format", "path", "start_ns", "end_ns", "message_count", "truncated", "topics", "selected"):
        assert key in info
    assert info["truncated"] is False


def test_realsense_recording_topics_are_auto_selected() -> None:
    root = require_conformance()
    result = run_cli("info", "--json", str(root / "ros1/librealsense/single_depth_color_640x480.bag"))
    assert result.code == 0, result.err
    selected = result.json()["selected"]
    assert selected["color"] == "/device_0/sensor_1/Color_0/image/data"
    assert selected["depth"] == "/device_0/sensor_0/Depth_0/image/data"
    assert selected["camera_info"] == "/device_0/sensor_1/Color_0/info/camera_info"
    assert selected["odom"] is None
