"""Synthetic images for the vision tests that need no simulated world."""

from __future__ import annotations

import math
from collections.abc import Callable

import cv2
import numpy as np
import pytest

from fleetform.vision import MBase, segment

_HSV = np.uint8([[[6, 230, 220]]])
ORANGE_BGR = tuple(int(c) for c in cv2.cvtColor(_HSV, cv2.COLOR_HSV2BGR)[0, 0])

DrawNao = Callable[..., np.ndarray]


def draw_nao(img: np.ndarray, cx: float, top: float, scale: float, theta_deg: float) -> np.ndarray:
    """A cartoon NAO: an orange head band and two shoulder caps whose spacing and size change with
    the orientation (enough to tell orientations 0-80 degrees apart)."""
    t = math.radians(theta_deg)
    s = scale
    hw = int(30 * s * (0.6 + 0.4 * abs(math.cos(t))))
    hh = int(14 * s)
    cv2.ellipse(img, (int(cx), int(top + hh)), (hw, hh), 0, 0, 360, ORANGE_BGR, -1)
    sep = 55 * s * abs(math.cos(t)) + 8 * s
    for side in (-1, 1):
        x = cx + side * sep
        axes = (int(12 * s * (1 + 0.5 * side * math.sin(t))), int(17 * s))
        cv2.ellipse(img, (int(x), int(top + 55 * s)), axes, 0, 0, 360, ORANGE_BGR, -1)
    return img


def grey(value: int = 90) -> np.ndarray:
    return np.full((240, 320, 3), value, np.uint8)


def _mask_of(theta: float) -> tuple[np.ndarray, float]:
    img = draw_nao(grey(), 160, 60, 1.0, theta)
    seg = segment(img)
    x0, y0 = seg.stats[:, 0].min(), seg.stats[:, 1].min()
    x1 = (seg.stats[:, 0] + seg.stats[:, 2]).max()
    y1 = (seg.stats[:, 1] + seg.stats[:, 3]).max()
    return (seg.binary[y0:y1, x0:x1] > 0).astype(np.uint8), float((160 - x0) / (x1 - x0))


@pytest.fixture(scope="session")
def synth_mbase() -> MBase:
    """An M-base of the cartoon NAO at orientations 0, 10, ..., 80 degrees (scale 1 = 0.6 m)."""
    thetas = np.arange(0.0, 90.0, 10.0)
    cut = [_mask_of(t) for t in thetas]
    return MBase(
        masks=tuple(m for m, _ in cut),
        orientations_deg=thetas,
        head_yaw_deg=np.zeros(thetas.size),
        side=np.zeros(thetas.size, dtype=bool),
        axis_frac=np.array([a for _, a in cut]),
        image_size=(320, 240),
        hfov_deg=60.9,
        distance_m=0.6,
    )


@pytest.fixture()
def draw() -> DrawNao:
    return draw_nao


@pytest.fixture()
def nao_image() -> DrawNao:
    def make(
        cx: float = 160,
        top: float = 70,
        scale: float = 0.8,
        theta: float = 30,
        background: int = 90,
    ) -> np.ndarray:
        return draw_nao(grey(background), cx, top, scale, theta)

    return make
