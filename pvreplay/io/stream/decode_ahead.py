"""Images decoded on a helper thread a few messages before the synchroniser asks for them.

The reader thread of ``io.stream.prefetch`` reads, synchronises and decodes each frame while the
pipeline runs the previous one; with JPEG colour and PNG depth (``cv2.imdecode``, about
1.5 ms each for 640x480 here) that thread is the slower of the two. ``cv2.imdecode``
releases the GIL, so a second thread can decode the next images meanwhile:
``DecodeAhead.messages`` passes the message stream on a few images late and hands each
colour and depth message to a decoding thread as it enters that window; the synchroniser
then asks ``DecodeAhead.color`` / ``depth`` (the same calls as ``MessageDecoder``'s), which
return the decoded image, or raise what decoding raised, exactly as the call would have.

Depth images are decoded only when a frame matches them, so one decoded ahead may go unused
(a depth rate above the colour rate); the futures kept are bounded (``max_kept``), and one
evicted is decoded on demand as before. Only compressed images go ahead (raw ones are a
view or a byte swap: nothing to gain).
"""

from __future__ import annotations

from collections import OrderedDict, deque
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, TypeVar

from pvreplay.io.formats.base import LostMessage
from pvreplay.io.messages.decoder import COMPRESSED  # the one type whose images are worth decoding ahead
from pvreplay.io.messages.typestore import normalize_msgtype
from pvreplay.records import RawMessage

_T = TypeVar("_T")


class DecodeAhead:
    """A ``MessageDecoder`` whose ``color`` / ``depth`` results are computed ahead on a thread.

    Args:
        decoder: the log's ``MessageDecoder`` (every other call goes to it).
        color: the colour topic; ``depth``: the depth topic (None: none).
        images: how many images may be decoding or decoded ahead of the stream.
        max_kept: futures kept for messages the synchroniser has not asked for yet.
    """

    def __init__(
        self, decoder: Any, color: str, depth: str | None, *, images: int = 2, max_kept: int = 32
    ) -> None:
        self._decoder = decoder
        self._roles: dict[str, Callable[[RawMessage], Any]] = {color: decoder.color}
        if depth:
            self._roles[depth] = decoder.depth
        self._images = max(1, images)
        self._max_kept = max(self._images, max_kept)
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="pvreplay-decode")
        self._ahead: OrderedDict[int, tuple[RawMessage, Future[Any]]] = OrderedDict()
        self._compressed: dict[str, bool] = {}

    def __getattr__(self, name: str) -> Any:
        return getattr(self._decoder, name)

    def messages(self, messages: Iterator[RawMessage]) -> Iterator[RawMessage]:
        """``messages`` unchanged, each passed on once ``images`` later images were handed out to decode."""
        window: deque[tuple[RawMessage, bool]] = deque()
        queued = 0  # images in the window
        done = False
        try:
            for raw in messages:
                decode = self._roles.get(raw.topic)
                if decode is not None and (
                    isinstance(raw, LostMessage) or not self._is_compressed(raw.msgtype)
                ):
                    decode = None  # raw images decode in place; a lost one has nothing to decode
                if decode is not None:
                    self._submit(raw, decode)
                    queued += 1
                window.append((raw, decode is not None))
                while queued > self._images or len(window) > self._max_kept:
                    out, image = window.popleft()
                    queued -= image
                    yield out
            for out, _ in window:
                yield out
            done = True
        finally:
            # at the end, the last images are still to be asked for: let them finish
            self._pool.shutdown(wait=True, cancel_futures=not done)
            if not done:
                self._ahead.clear()

    def color(self, raw: RawMessage) -> Any:
        return self._result(raw, self._decoder.color)

    def depth(self, raw: RawMessage) -> Any:
        return self._result(raw, self._decoder.depth)

    def close(self) -> None:
        """Drop what was decoded ahead and stop the thread (after the image it is decoding)."""
        self._ahead.clear()
        self._pool.shutdown(wait=True, cancel_futures=True)

    def _is_compressed(self, msgtype: str) -> bool:
        known = self._compressed.get(msgtype)
        if known is None:
            known = self._compressed[msgtype] = normalize_msgtype(msgtype) == COMPRESSED
        return known

    def _submit(self, raw: RawMessage, decode: Callable[[RawMessage], Any]) -> None:
        self._ahead[id(raw)] = (raw, self._pool.submit(decode, raw))
        while len(self._ahead) > self._max_kept:  # never asked for (an unmatched depth image)
            _, (_, old) = self._ahead.popitem(last=False)
            old.cancel()

    def _result(self, raw: RawMessage, decode: Callable[[RawMessage], _T]) -> _T:
        got = self._ahead.pop(id(raw), None)
        if got is None or got[0] is not raw or got[1].cancelled():
            return decode(raw)
        return got[1].result()  # raises what decoding raised
