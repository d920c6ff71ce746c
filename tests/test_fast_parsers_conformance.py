"""The hand-written message parsers against the generated deserializers on real logs of other tools.

Every message of the conformance corpus whose type has a hand-written parser (odometry, camera
info, twist, labelled float64 arrays) is decoded twice: by the parser the decoder picks for
its definition and by the log's own definition through rosbags. The records must be identical
(NaN compared as text), and a message one path refuses the other must refuse too.
"""

from __future__ import annotations

from typing import Any

import pytest

from pvreplay.errors import PvreplayError
from pvreplay.io.formats.open import open_log
from pvreplay.io.messages.decoder import (
    CAMERA_INFO,
    FLOAT64_ARRAY,
    ODOMETRY,
    TWIST,
    TWIST_STAMPED,
    MessageDecoder,
)
from pvreplay.io.messages.typestore import normalize_msgtype
from tests.conftest import conformance_manifest, require_conformance

DECODE = {
    ODOMETRY: "odometry",
    CAMERA_INFO: "camera_info",
    TWIST_STAMPED: "twist",
    TWIST: "twist",
    FLOAT64_ARRAY: "float64_array",
}
ENTRIES = [
    e
    for e in conformance_manifest()
    if e["expected_outcome"] == "read"
    and any(normalize_msgtype(t["msgtype"]) in DECODE for t in e.get("topics", []))
]


def _decoded(decoder: MessageDecoder, method: str, raw: Any) -> str:
    try:
        return repr(getattr(decoder, method)(raw))
    except PvreplayError as exc:
        return f"refused: {type(exc).__name__}"


@pytest.mark.parametrize("entry", ENTRIES or [None], ids=[e["path"] for e in ENTRIES] or ["absent"])
def test_fast_parsers_agree_with_the_generated_deserializers(entry: dict[str, Any] | None) -> None:
    root = require_conformance()
    assert entry is not None
    path = root / entry["path"]
    with open_log(path) as reader:
        topics = reader.topics()
        wanted = {
            t.name: DECODE[normalize_msgtype(t.msgtype)]
            for t in topics
            if normalize_msgtype(t.msgtype) in DECODE
        }
        fast, generic = MessageDecoder(topics, path=path), MessageDecoder(topics, path=path)
        compared = 0
        for raw in reader.messages(list(wanted)):
            method = wanted[raw.topic]
            a = _decoded(fast, method, raw)
            # the same message through the log's own definition (rosbags' generated code)
            generic._fast[(raw.topic, normalize_msgtype(raw.msgtype), raw.encoding)] = False
            b = _decoded(generic, method, raw)
            assert a == b, f"{entry['path']} {raw.topic}: {a} != {b}"
            compared += 1
    assert compared > 0
    assert any(fast._fast.values()), "no topic was read by a hand-written parser"
