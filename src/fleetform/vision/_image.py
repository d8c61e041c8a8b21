"""Checking and reading camera images (BGR uint8, what OpenCV expects)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from fleetform.errors import InputError

__all__ = ["check_image", "read_image"]

MIN_SIDE = 32
MAX_SIDE = 8192


def check_image(image: object, name: str = "image") -> NDArray[np.uint8]:
    """Return ``image`` as a contiguous (H, W, 3) uint8 BGR array, or raise InputError.

    A 2-D grey image is accepted and expanded to three channels; 4-channel images lose alpha.
    """
    if not isinstance(image, np.ndarray):
        raise InputError(f"{name}: expected an (H, W, 3) uint8 array, got {type(image).__name__}")
    arr = image
    if arr.dtype != np.uint8:
        raise InputError(f"{name}: expected dtype uint8, got {arr.dtype}")
    if arr.ndim == 2:
        arr = np.repeat(arr[:, :, None], 3, axis=2)
    if arr.ndim != 3 or arr.shape[2] not in (3, 4):
        raise InputError(f"{name}: expected shape (H, W, 3), got {arr.shape}")
    if arr.shape[2] == 4:
        arr = arr[:, :, :3]
    h, w = arr.shape[:2]
    if min(h, w) < MIN_SIDE or max(h, w) > MAX_SIDE:
        raise InputError(
            f"{name}: image of {w} x {h} pixels is outside {MIN_SIDE}..{MAX_SIDE} pixels a side"
        )
    return np.ascontiguousarray(arr)


def read_image(path: str | Path) -> NDArray[np.uint8]:
    """Read an image file, ``-`` standard input (``sim view -o -`` writes a PNG there), into an
    (H, W, 3) uint8 BGR array; InputError if it is not one."""
    import cv2

    path = Path(path)
    stdin = str(path) == "-"
    shown = "- (standard input)" if stdin else str(path)
    try:
        data = sys.stdin.buffer.read() if stdin else path.read_bytes()
    except OSError as exc:
        raise InputError(f"{shown}: cannot read ({exc.strerror})") from None
    if not data:
        if stdin:  # (as a JSON stage's: a pipe whose stage before failed)
            raise InputError("standard input is empty (did the command before it fail?)")
        raise InputError(f"{shown}: empty file")
    buf = np.frombuffer(data, dtype=np.uint8)
    img = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(f"{shown}: not an image file OpenCV can decode")
    return check_image(img, shown)
