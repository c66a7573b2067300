"""Checks of a figure a command wrote: a PNG of the expected pixel size with a drawing on it."""

from __future__ import annotations

import struct
from pathlib import Path

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def assert_png(path: Path, inches: tuple[float, float], dpi: int) -> None:
    """``path`` is a PNG of ``inches`` (width, height) at ``dpi`` (to a pixel), 10 kB to 2 MB, drawn on."""
    import matplotlib.pyplot as plt

    raw = path.read_bytes()
    assert raw[:8] == PNG_SIGNATURE, f"{path} is not a PNG"
    assert 10_000 < len(raw) < 2_000_000, f"{path}: {len(raw)} bytes"
    width, height = struct.unpack(">II", raw[16:24])  # the IHDR chunk comes first
    want = (inches[0] * dpi, inches[1] * dpi)
    assert abs(width - want[0]) <= 1 and abs(height - want[1]) <= 1, f"{path}: {width}x{height} px, not {want}"
    pixels = plt.imread(path)
    assert pixels.shape[:2] == (height, width)
    inked = float((pixels[..., :3] < 0.9).any(axis=-1).mean())  # the share of pixels that are not near-white
    assert 0.005 < inked < 0.9, f"{path}: {100 * inked:.1f}% of its pixels drawn"
