"""``summary.json``'s input size and sha256: computed while the replay goes on, same value as hashlib."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from pvreplay.commands._files import DigestInBackground, input_digest


def test_digest_of_a_file_is_its_sha256(tmp_path: Path) -> None:
    data = bytes(range(256)) * 9000  # over two read blocks
    f = tmp_path / "log.mcap"
    f.write_bytes(data)
    want = (len(data), hashlib.sha256(data).hexdigest())
    assert input_digest(f) == want
    assert DigestInBackground(f).result() == want


def test_digest_of_a_bag_directory_covers_names_and_contents(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "b.db3").write_bytes(b"second")
    (bag / "a.yaml").write_bytes(b"first")
    h = hashlib.sha256()
    for name, body in (("a.yaml", b"first"), ("b.db3", b"second")):
        h.update(name.encode() + b"\0" + body)
    assert DigestInBackground(bag).result() == (11, h.hexdigest())
    (bag / "a.yaml").rename(bag / "c.yaml")  # same bytes, another name: another digest
    assert input_digest(bag)[1] != h.hexdigest()


def test_a_failing_digest_raises_in_the_caller(tmp_path: Path) -> None:
    with pytest.raises(OSError):
        DigestInBackground(tmp_path / "missing.mcap").result()
