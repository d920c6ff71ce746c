"""From a log path to synchronised ``Frame`` records: open, select topics, check, stream.

This is the one entry point the commands use to read a flight (``run``, ``identify``,
the read benchmark): it decides what is fatal (no color topic, an undecodable chosen
topic) before any frame is produced, and streams everything else.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING

from pvreplay.errors import TopicError
from pvreplay.io.base import LogReader
from pvreplay.io.inspect import make_probe
from pvreplay.io.open import open_log
from pvreplay.io.select import Selection, select_topics
from pvreplay.records import CameraIntrinsics, Frame

if TYPE_CHECKING:
    from pvreplay.io.sync import Synchronised, SyncStats


@dataclass(frozen=True, slots=True)
class ReadOptions:
    """How frames are assembled; defaults follow DESIGN (20 ms depth slop, interpolated odometry)."""

    depth_slop_ns: int = 20_000_000
    odom_mode: str = "interpolate"
    odom_max_gap_ns: int = 200_000_000
    odom_twist_frame: str = "auto"
    overrides: Mapping[str, str | None] = field(default_factory=dict)
    #: Check the checksums the format stores (MCAP chunk CRCs); False is faster on trusted logs.
    validate_crcs: bool = True


class FrameSource:
    """An open log ready to stream frames; use as a context manager and iterate once."""

    def __init__(
        self,
        path: str | Path,
        options: ReadOptions | None = None,
        camera_default: CameraIntrinsics | None = None,
    ) -> None:
        from pvreplay.io.messages import MessageDecoder

        self.path = Path(path)
        self.options = options or ReadOptions()
        self.camera_default = camera_default
        self.reader: LogReader = open_log(self.path, validate_crcs=self.options.validate_crcs)
        try:
            topics = self.reader.topics()
            self.decoder = MessageDecoder(
                topics, path=self.path, odom_twist_frame=self.options.odom_twist_frame
            )
            self.selection: Selection = select_topics(
                topics,
                overrides=dict(self.options.overrides),
                probe=make_probe(self.reader, self.decoder),
                path=str(self.path),
            )
            if self.selection.color is None:
                listing = ", ".join(f"{t.name} ({t.msgtype})" for t in topics) or "none"
                raise TopicError(
                    f"no color image topic (Image or CompressedImage); topics in the log: {listing}",
                    path=self.path,
                    hint="name one with --color-topic",
                )
            by_name = {t.name: t for t in topics}
            for role in ("color", "depth", "odom", "cmd", "camera_info"):
                name = getattr(self.selection, role)
                if name is not None:
                    self.decoder.check(by_name[name], role)
        except BaseException:
            self.reader.close()
            raise
        self._stream: Synchronised | None = None

    @property
    def stats(self) -> SyncStats | None:
        """The synchroniser's counts (after or during iteration), or None before it starts."""
        return None if self._stream is None else self._stream.stats

    def __iter__(self) -> Iterator[Frame]:
        from pvreplay.io.sync import synchronise

        sel = self.selection
        wanted = [name for name in (sel.color, sel.depth, sel.odom, sel.cmd, sel.camera_info) if name]
        self._stream = synchronise(
            self.reader.messages(wanted),
            self.decoder,
            color=sel.color or "",
            depth=sel.depth,
            odom=sel.odom,
            cmd=sel.cmd,
            camera_info=sel.camera_info,
            camera_default=self.camera_default,
            depth_slop_ns=self.options.depth_slop_ns,
            odom_mode=self.options.odom_mode,
            odom_max_gap_ns=self.options.odom_max_gap_ns,
        )
        return iter(self._stream)

    def close(self) -> None:
        self.reader.close()

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def iter_frames(
    path: str | Path, options: ReadOptions | None = None, camera_default: CameraIntrinsics | None = None
) -> Iterator[Frame]:
    """Stream the synchronised frames of ``path`` (closing the log at the end)."""
    with FrameSource(path, options, camera_default) as source:
        yield from source
