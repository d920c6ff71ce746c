"""Image decoding under hostile payloads: size bombs bounded before decoding, damaged JPEGs.

The PNG bomb is built here (30000 x 30000 zeros deflate to about 1 MB at level 9 with a
stream of one-row blocks; far less in a crafted file): decoding it would take 0.9-2.7 GB,
so the test also checks that the process's peak memory did not grow by more than a margin.
"""

from __future__ import annotations

import resource
import struct
import zlib

import cv2
import numpy as np
import pytest

from pvreplay.errors import DecodeError
from pvreplay.io.messages.image_guard import codec_messages, header_size
from tests.test_messages import COMPRESSED, IMAGE, compressed_raw, decoder_for, image_raw


def _chunk(kind: bytes, body: bytes) -> bytes:
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))


def png_bomb(width: int, height: int, *, bit_depth: int = 8, color_type: int = 0) -> bytes:
    """A valid PNG of zeros: IHDR says width x height, IDAT inflates to every row."""
    channels = {0: 1, 2: 3}[color_type]
    row = b"\x00" * (1 + width * channels * bit_depth // 8)
    z = zlib.compressobj(9)
    parts = [z.compress(row) for _ in range(height)]
    parts.append(z.flush())
    ihdr = struct.pack(">IIBBBBB", width, height, bit_depth, color_type, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", b"".join(parts)) + _chunk(b"IEND", b"")
    )


@pytest.fixture(scope="module")
def bomb() -> bytes:
    return png_bomb(30000, 30000)


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def test_png_bomb_is_a_decode_error_without_the_memory(bomb: bytes) -> None:
    assert len(bomb) < 2_000_000
    assert header_size(bomb) == (30000, 30000)
    dec = decoder_for("cdr", ("/cam/compressed", COMPRESSED))
    before = _peak_mb()
    with pytest.raises(DecodeError, match=r"30000x30000 = 900.0 megapixels exceeds sync.max_image_mpx = 50"):
        dec.color(compressed_raw("cdr", "png", bomb))
    assert _peak_mb() - before < 300  # the decoded image alone would be 2.7 GB


def test_depth_png_and_compressed_depth_bombs_are_bounded() -> None:
    bomb16 = png_bomb(8000, 8000, bit_depth=16)  # 64 MP: above the default 50
    dec = decoder_for("cdr", ("/depth", COMPRESSED))
    before = _peak_mb()
    with pytest.raises(DecodeError, match=r"64\.0 megapixels"):
        dec.depth(compressed_raw("cdr", "png", bomb16, topic="/depth"))
    quant = struct.pack("<iff", 0, 0.0, 0.0)
    with pytest.raises(DecodeError, match=r"exceeds sync\.max_image_mpx"):
        dec.depth(compressed_raw("cdr", "16UC1; compressedDepth png", quant + bomb16, topic="/depth"))
    assert _peak_mb() - before < 100


def test_the_bound_is_the_decoders_setting_and_raw_images_obey_it() -> None:
    _ok, jpg = cv2.imencode(".jpg", np.zeros((1000, 1200, 3), np.uint8))
    dec = decoder_for("cdr", ("/cam/compressed", COMPRESSED), ("/cam/image", IMAGE), max_image_px=1_000_000)
    with pytest.raises(DecodeError, match=r"1200x1000 = 1.2 megapixels exceeds sync.max_image_mpx = 1"):
        dec.color(compressed_raw("cdr", "jpeg", jpg.tobytes()))
    raw = image_raw("cdr", "mono8", bytes(1200 * 1000), 1000, 1200, 1200)
    with pytest.raises(DecodeError, match=r"exceeds sync\.max_image_mpx"):
        dec.color(raw)
    small = decoder_for("cdr", ("/cam/image", IMAGE), max_image_px=1_200_000)
    assert small.color(raw).image.shape == (1000, 1200, 3)  # at the bound: decoded


def test_config_key_reaches_the_reader() -> None:
    from pvreplay.settings.pipeline import load_config

    assert load_config().read_options().max_image_px == 50_000_000
    cfg = load_config(overrides={"sync.max_image_mpx": 2.5})
    assert cfg.read_options().max_image_px == 2_500_000


def _damaged_jpeg() -> tuple[bytes, bytes]:
    """An intact JPEG and one whose entropy data has 15 bytes overwritten (libjpeg: corrupt)."""
    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur((rng.random((480, 640, 3)) * 255).astype(np.uint8), (9, 9), 3)
    _ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
    good = buf.tobytes()
    bad = bytearray(good)
    bad[21310 : 21310 + 15] = rng.integers(0, 256, 15, dtype=np.uint8).tobytes()
    return good, bytes(bad)


def test_damaged_jpeg_is_a_decode_error_and_libjpeg_says_nothing_raw(
    capfd: pytest.CaptureFixture[str],
) -> None:
    good, bad = _damaged_jpeg()
    assert cv2.imdecode(np.frombuffer(bad, np.uint8), cv2.IMREAD_COLOR) is not None  # decodes in part
    capfd.readouterr()
    dec = decoder_for("cdr", ("/cam/compressed", COMPRESSED))
    assert dec.color(compressed_raw("cdr", "jpeg", good)).image.shape == (480, 640, 3)
    with pytest.raises(DecodeError, match=r"damaged JPEG data.*Corrupt JPEG data"):
        dec.color(compressed_raw("cdr", "jpeg", bad))
    out, err = capfd.readouterr()
    assert "Corrupt JPEG" not in err + out


def test_codec_messages_passes_other_writers_on(capfd: pytest.CaptureFixture[str]) -> None:
    import os

    with codec_messages() as said:
        os.write(2, b"Corrupt JPEG data: 3 extraneous bytes\nwarning: from another thread\n")
    assert said == ["Corrupt JPEG data: 3 extraneous bytes"]
    assert capfd.readouterr().err == "warning: from another thread\n"
