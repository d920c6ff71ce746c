"""Guards around image decoding: the size bound read from the header, and the codecs' own text.

A 100 KB PNG can claim 30000 x 30000 pixels and inflate to gigabytes, so the size a PNG
(``IHDR``) or JPEG (``SOFn``) header declares is read and checked against
``sync.max_image_mpx`` before ``cv2.imdecode`` allocates anything (``header_size``,
``check_size``); a raw ``Image``'s width x height is checked the same way.

libjpeg decodes a damaged JPEG as far as it can, fills the rest, and only prints "Corrupt
JPEG data: ..." on the process's stderr (file descriptor 2, bypassing Python): OpenCV keeps
libjpeg's default message handler. ``codec_messages`` points descriptor 2 at a private file
while one image decodes and hands back what the codec said, so the caller can turn damage
into a ``decode_error`` and the rest into ``warning:`` lines. Measured at about 10 us per
image (header walk and four system calls), against 1.2-2 ms for decoding a 640 x 480 JPEG.
"""

from __future__ import annotations

import os
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from pvreplay.errors import DecodeError

#: ``sync.max_image_mpx``'s default (50 megapixels) in pixels.
DEFAULT_MAX_IMAGE_PX = 50_000_000
#: How libjpeg's warnings about damaged data begin (jerror.h: JWRN_*).
LIBJPEG_DAMAGE = ("Corrupt JPEG data", "Premature end of JPEG file", "Invalid SOS parameters")
#: Lines pvreplay itself prints; one written by another thread while an image decodes goes back.
_OWN_PREFIXES = ("warning: ", "error: ", "info: ", "debug: ")

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
#: JPEG start-of-frame markers (baseline, extended, progressive, lossless, arithmetic); not DHT/JPG/DAC.
_SOF = frozenset({0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF})
#: Markers without a length field (TEM, RST0-7, SOI).
_STANDALONE = frozenset({0x01, 0xD8, *range(0xD0, 0xD8)})


def _png_size(b: memoryview) -> tuple[int, int] | None:
    if len(b) < 24 or bytes(b[12:16]) != b"IHDR":
        return None
    return int.from_bytes(b[16:20], "big"), int.from_bytes(b[20:24], "big")


def _jpeg_size(b: memoryview) -> tuple[int, int] | None:
    """Width and height from the first SOFn, walking the marker segments from SOI."""
    i, n = 2, len(b)
    while i + 1 < n:
        if b[i] != 0xFF:
            return None  # libjpeg would skip junk here only with a "Corrupt JPEG data" warning
        marker = b[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in _STANDALONE:
            i += 2
            continue
        if marker in (0xD9, 0xDA) or i + 4 > n:  # EOI or SOS before any frame header
            return None
        if marker in _SOF:
            if i + 9 > n:
                return None
            return (b[i + 7] << 8) | b[i + 8], (b[i + 5] << 8) | b[i + 6]
        i += 2 + ((b[i + 2] << 8) | b[i + 3])
    return None


def header_size(data: Any) -> tuple[int, int] | None:
    """(width, height) a PNG or JPEG payload declares; None when its header does not say."""
    b = memoryview(data).cast("B") if not isinstance(data, memoryview) or data.format != "B" else data
    if bytes(b[:8]) == _PNG_MAGIC:
        return _png_size(b)
    if bytes(b[:2]) == b"\xff\xd8":
        return _jpeg_size(b)
    return None


def check_size(size: tuple[int, int] | None, max_px: int) -> None:
    """Raise ``DecodeError`` for an image above ``max_px`` pixels or one whose size is unknown."""
    if size is None:
        raise DecodeError(
            "compressed image payload could not be decoded: its header declares no size"
            " (no PNG IHDR or JPEG frame header before the image data)"
        )
    width, height = size
    if width * height > max_px:
        raise DecodeError(
            f"image of {width}x{height} = {width * height / 1e6:.1f} megapixels exceeds"
            f" sync.max_image_mpx = {max_px / 1e6:g}; not decoded"
        )


_LOCK = threading.Lock()
_sink: dict[int, int] = {}  # pid -> descriptor of this process's private file (a fork gets its own)


def _sink_fd() -> int:
    fd = _sink.get(os.getpid())
    if fd is None:
        with tempfile.TemporaryFile() as handle:  # unlinked at once: only the descriptor names it
            fd = _sink[os.getpid()] = os.dup(handle.fileno())
    return fd


@contextmanager
def codec_messages() -> Iterator[list[str]]:
    """What C code wrote to stderr inside the block, one stripped line per entry (filled on exit).

    Descriptor 2 is shared by the whole process, so blocks run one at a time (a lock); a line
    of pvreplay's own written by another thread meanwhile is passed on to the real stderr.
    Without a usable descriptor 2 (closed) the block runs unwatched and says nothing.
    """
    said: list[str] = []
    with _LOCK:
        try:
            sink = _sink_fd()
            saved = os.dup(2)
        except OSError:
            yield said
            return
        try:
            os.dup2(sink, 2)
            try:
                yield said
            finally:
                os.dup2(saved, 2)
            size = os.lseek(sink, 0, os.SEEK_CUR)
            if size:
                os.lseek(sink, 0, os.SEEK_SET)
                text = os.read(sink, size).decode("utf-8", "replace")
                os.lseek(sink, 0, os.SEEK_SET)
                os.ftruncate(sink, 0)
                for line in text.splitlines():
                    if line.startswith(_OWN_PREFIXES):
                        os.write(saved, (line + "\n").encode())
                    elif line.strip():
                        said.append(line.strip())
        finally:
            os.close(saved)
