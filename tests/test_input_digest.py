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


def test_a_digest_is_cached_per_file_state(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Replaying a log again does not hash it again; any write to it does."""
    import os

    from pvreplay.commands import _files

    monkeypatch.setenv("PVREPLAY_CACHE_DIR", str(tmp_path / "cache"))
    hashed: list[Path] = []
    real = _files._hash_files
    monkeypatch.setattr(_files, "_hash_files", lambda p, fs: hashed.append(p) or real(p, fs))
    f = tmp_path / "log.mcap"
    f.write_bytes(b"a" * 1000)
    want = (1000, hashlib.sha256(b"a" * 1000).hexdigest())
    assert input_digest(f) == want and input_digest(f) == want
    assert len(hashed) == 2  # just written: not cached (it may still change within a tick)
    old = f.stat().st_mtime_ns - 10 * _files.RACY_NS
    os.utime(f, ns=(old, old))
    assert input_digest(f) == want and input_digest(f) == want
    assert len(hashed) == 3  # the second from the cache
    st = f.stat()
    f.write_bytes(b"b" * 1000)  # same size, and the old mtime put back: ctime still moves
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert input_digest(f) == (1000, hashlib.sha256(b"b" * 1000).hexdigest())
    assert len(hashed) == 4
    assert input_digest(f, cache=False)[1] == hashlib.sha256(b"b" * 1000).hexdigest() and len(hashed) == 5


def test_no_digest_cache_in_a_folder_others_can_write(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import os

    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    monkeypatch.setenv("PVREPLAY_CACHE_DIR", str(shared))
    f = tmp_path / "log.mcap"
    f.write_bytes(b"x")
    os.utime(f, ns=(0, 0))
    assert input_digest(f) == (1, hashlib.sha256(b"x").hexdigest())
    assert list(shared.iterdir()) == []  # nothing stored where others could plant a digest
