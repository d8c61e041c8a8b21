"""The room: procedural textures for floor, walls and ceiling, and their exact planar rendering.

The room is a convex box seen from inside, so every camera ray leaves it through exactly one face
and nothing in the room (robots, distractors) is ever hidden by a face. Each face is a textured
plane, and a plane maps to the image by a homography; so the room is drawn per face with
``cv2.warpPerspective`` (the same pinhole camera, the same Lambert shading TinyRenderer applies)
and the robots rendered by PyBullet are laid on top where PyBullet drew something. This gives the
picture a full TinyRenderer room would give (without its aliasing) at a fraction of the cost:
TinyRenderer spends about 12 ms filling the floor alone at 320 x 240.

Textures are generated here from a seed, with numpy and OpenCV only: multi-scale value noise and
many random posters, tiles, discs, lines and letters, so a visual compass finds many corners and no
two places look alike. No colour in them can be segmented as the NAO's orange: every texel is kept
out of H 0-14 with S >= 150 (OpenCV's scales), well beyond the paper's range H 2-10, S >= 170.
"""

from __future__ import annotations

import functools
import io
import logging
import math
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from fleetform._io import write_bytes_atomic
from fleetform.errors import FleetformError

__all__ = ["WALL_HEIGHT_M", "RoomRenderer", "room_textures"]

log = logging.getLogger(__name__)

WALL_HEIGHT_M = 2.5
_TEXELS_PER_M = 204.8  # walls: 2048 texels over the default 10 m, about 5 mm per texel
_FLOOR_TEXELS_PER_M = 128.0  # floor: 1280 texels over 10 m, about 8 mm per texel

Image = NDArray[np.uint8]


def _safe_colors(rng: np.random.Generator, n: int, *, s_max: int = 150) -> NDArray[np.uint8]:
    """``n`` random BGR colours whose hue avoids red-orange (OpenCV H 15-170, S <= s_max)."""
    h = rng.integers(16, 170, n)
    s = rng.integers(0, s_max + 1, n)
    v = rng.integers(35, 236, n)
    hsv = np.stack([h, s, v], axis=1).astype(np.uint8).reshape(1, n, 3)
    return np.asarray(cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR), np.uint8).reshape(n, 3)


def _value_noise(rng: np.random.Generator, h: int, w: int, octaves: int = 6) -> NDArray[np.float32]:
    """Fractal value noise in [0, 1], (h, w) float32."""
    acc = np.zeros((h, w), np.float32)
    total = 0.0
    for k in range(octaves):
        cells = 4 * 2**k
        small = rng.random((max(2, cells * h // w), cells)).astype(np.float32)
        up = np.asarray(cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC), np.float32)
        acc += up / np.float32(1.5**k)
        total += 1.0 / (1.5**k)
    acc /= total
    lo, hi = float(acc.min()), float(acc.max())
    return (acc - lo) / max(hi - lo, 1e-6)


_LETTERS = "ABCDEFGHJKLMNPQRSTUVWXYZ0123456789#&%@"


def _features(img: Image, rng: np.random.Generator, count: int, scale: float) -> None:
    """Draw ``count`` random posters, tiles, discs, lines and letters into ``img`` in place."""
    h, w = img.shape[:2]
    colors = _safe_colors(rng, count * 2)
    for k in range(count):
        c1 = tuple(int(v) for v in colors[2 * k])
        c2 = tuple(int(v) for v in colors[2 * k + 1])
        size = float(np.exp(rng.uniform(np.log(6.0), np.log(160.0 * scale))))
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        kind = rng.integers(0, 7)
        if kind == 0:  # poster: filled rectangle with a frame
            sw, sh = int(size * rng.uniform(0.5, 1.5)), int(size * rng.uniform(0.5, 1.5))
            cv2.rectangle(img, (x, y), (x + sw, y + sh), c1, -1)
            cv2.rectangle(img, (x, y), (x + sw, y + sh), c2, max(1, int(size / 20)))
        elif kind == 1:  # disc with a ring
            r = max(2, int(size / 2))
            cv2.circle(img, (x, y), r, c1, -1, cv2.LINE_AA)
            cv2.circle(img, (x, y), max(1, r // 2), c2, max(1, r // 6), cv2.LINE_AA)
        elif kind == 2:  # line
            ang = rng.uniform(0, np.pi)
            ln = size * 3
            p2 = (int(x + ln * np.cos(ang)), int(y + ln * np.sin(ang)))
            cv2.line(img, (x, y), p2, c1, max(1, int(size / 25)), cv2.LINE_AA)
        elif kind == 3:  # letters
            text = "".join(rng.choice(list(_LETTERS), int(rng.integers(1, 6))))
            fs = max(0.4, size / 30)
            cv2.putText(img, text, (x, y), cv2.FONT_HERSHEY_SIMPLEX, fs, c1, max(1, int(fs * 2)))
        elif kind == 4:  # small checker tile
            n = int(rng.integers(2, 5))
            cell = max(2, int(size / n))
            for i in range(n):
                for j in range(n):
                    col = c1 if (i + j) % 2 == 0 else c2
                    p1 = (x + i * cell, y + j * cell)
                    cv2.rectangle(img, p1, (p1[0] + cell, p1[1] + cell), col, -1)
        elif kind == 5:  # random polygon
            n = int(rng.integers(3, 7))
            pts = np.stack(
                [x + rng.normal(0, size / 2, n), y + rng.normal(0, size / 2, n)], axis=1
            ).astype(np.int32)
            cv2.fillPoly(img, [pts], c1, cv2.LINE_AA)
        else:  # triangle outline
            pts = np.stack(
                [x + rng.normal(0, size / 2, 3), y + rng.normal(0, size / 2, 3)], axis=1
            ).astype(np.int32)
            cv2.polylines(img, [pts], True, c1, max(1, int(size / 15)), cv2.LINE_AA)


def _make_surface(rng: np.random.Generator, w: int, h: int, *, density: float) -> Image:
    """One face's texture, (h, w, 3) uint8 BGR."""
    base = _safe_colors(rng, 2, s_max=90).astype(np.float32)
    t = _value_noise(rng, h, w)[..., None]
    img = (base[0] * (1.0 - t) + base[1] * t).astype(np.uint8)
    _features(img, rng, int(density * w * h / 10_000), scale=max(w, h) / 2048)
    grain = _value_noise(rng, h, w, octaves=3)[..., None]
    img = np.clip(img.astype(np.float32) * (0.85 + 0.3 * grain), 0, 255).astype(np.uint8)
    return _make_safe(img)


def _make_safe(img: Image) -> Image:
    """Desaturate any texel that is anywhere near the NAO's orange (H <= 14 or >= 175, S >= 150)."""
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    hue, sat = hsv[..., 0], hsv[..., 1]
    bad = ((hue <= 14) | (hue >= 175)) & (sat >= 150)
    if np.any(bad):
        hsv[..., 1] = np.where(bad, 100, sat)
        img = np.asarray(cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR), np.uint8)
    return img


@dataclass(frozen=True, slots=True)
class Face:
    """A textured rectangle of the room: ``origin + s * u_axis + t * v_axis`` for s, t in [0, 1].

    ``normal`` points into the room; ``texture`` is (h, w, 3) BGR with texel (0, 0) at the origin.
    """

    name: str
    origin: NDArray[np.float64]
    u_axis: NDArray[np.float64]
    v_axis: NDArray[np.float64]
    normal: NDArray[np.float64]
    texture: Image


_TEXTURE_VERSION = 1
_FACE_NAMES = ("floor", "north", "east", "south", "west")


def _texture_images(room_size: float, seed: int) -> dict[str, Image]:
    """Generate the faces' textures (about 2 s), or load them from the cache folder."""
    key = f"{_TEXTURE_VERSION}-{room_size:g}-{seed}"
    cache = Path(tempfile.gettempdir()) / f"fleetform-sim-room-{key}.npz"
    if cache.exists():
        try:
            with np.load(cache) as data:
                images = {k: data[k] for k in data.files}
            if set(images) == set(_FACE_NAMES):
                return images
            log.warning("ignoring incomplete texture cache %s", cache)
        except (OSError, ValueError, zipfile.BadZipFile):
            log.warning("ignoring unreadable texture cache %s", cache)
    rng = np.random.default_rng([seed, 20190517])
    n_floor = int(round(room_size * _FLOOR_TEXELS_PER_M))
    n_wall = int(round(room_size * _TEXELS_PER_M))
    n_wall_h = int(round(WALL_HEIGHT_M * _TEXELS_PER_M))
    images = {"floor": _make_surface(rng, n_floor, n_floor, density=2.0)}
    for name in ("north", "east", "south", "west"):
        tex = _make_surface(rng, n_wall, n_wall_h, density=5.0)
        # a skirting board along the floor, as in a real lab
        board = max(2, int(0.08 * _TEXELS_PER_M))
        tex[-board:] = _safe_colors(rng, 1, s_max=40)[0]
        images[name] = tex
    buf = io.BytesIO()
    np.savez(buf, **images)
    try:
        write_bytes_atomic(cache, buf.getvalue())
    except (OSError, FleetformError):
        log.warning("cannot write the texture cache %s", cache)
    return images


@functools.lru_cache(maxsize=4)
def room_textures(room_size: float, seed: int) -> tuple[Face, ...]:
    """The six faces of a room ``room_size`` metres square and WALL_HEIGHT_M high (cached).

    World frame: x east, y north, z up; the room spans [-L/2, L/2] in x and y, [0, H] in z.
    """
    images = _texture_images(room_size, seed)
    half, hgt = room_size / 2.0, WALL_HEIGHT_M
    faces: list[Face] = []
    floor = images["floor"]
    # floor seen from above: texel rows run south->north, columns west->east
    faces.append(
        Face(
            "floor",
            np.array([-half, half, 0.0]),
            np.array([room_size, 0.0, 0.0]),
            np.array([0.0, -room_size, 0.0]),
            np.array([0.0, 0.0, 1.0]),
            floor,
        )
    )
    walls = {
        # name: (top-left corner as seen from inside, direction along the wall, inward normal)
        "north": ((-half, half), (1.0, 0.0), (0.0, -1.0)),
        "east": ((half, half), (0.0, -1.0), (-1.0, 0.0)),
        "south": ((half, -half), (-1.0, 0.0), (0.0, 1.0)),
        "west": ((-half, -half), (0.0, 1.0), (1.0, 0.0)),
    }
    for name, ((x0, y0), (dx, dy), (nx, ny)) in walls.items():
        tex = images[name]
        faces.append(
            Face(
                name,
                np.array([x0, y0, hgt]),
                np.array([dx * room_size, dy * room_size, 0.0]),
                np.array([0.0, 0.0, -hgt]),
                np.array([nx, ny, 0.0]),
                tex,
            )
        )
    ceil = np.full((512, 512, 3), 215, np.uint8)
    for i in range(1, 5):
        for j in range(1, 5):
            c = (i * 512 // 5, j * 512 // 5)
            cv2.rectangle(ceil, (c[0] - 30, c[1] - 12), (c[0] + 30, c[1] + 12), (250, 250, 250), -1)
            cv2.rectangle(ceil, (c[0] - 30, c[1] - 12), (c[0] + 30, c[1] + 12), (150, 150, 150), 2)
    for k in range(0, 512, 64):
        cv2.line(ceil, (k, 0), (k, 511), (185, 185, 185), 1)
        cv2.line(ceil, (0, k), (511, k), (185, 185, 185), 1)
    faces.append(
        Face(
            "ceiling",
            np.array([-half, -half, hgt]),
            np.array([room_size, 0.0, 0.0]),
            np.array([0.0, room_size, 0.0]),
            np.array([0.0, 0.0, -1.0]),
            ceil,
        )
    )
    for f in faces:
        f.texture.setflags(write=False)
    return tuple(faces)


class RoomRenderer:
    """Draws the room's faces for a pinhole camera, lit like TinyRenderer lights the robots.

    Parameters
    ----------
    faces : the room's faces (see :func:`room_textures`).
    ambient, diffuse : float
        TinyRenderer's coefficients; a face's colour is texture * (ambient + diffuse * tint *
        max(0, n . l)), clipped to 255.
    light_dir : (3,) array, unit vector from the scene towards the light, world frame.
    tint : (3,) array, RGB light colour multiplying the diffuse term.
    """

    def __init__(
        self,
        faces: tuple[Face, ...],
        *,
        ambient: float,
        diffuse: float,
        light_dir: NDArray[np.float64],
        tint: tuple[float, float, float],
    ) -> None:
        self._faces = faces
        self._levels: list[list[Image]] = []
        tint_bgr = np.array([tint[2], tint[1], tint[0]], np.float32)
        for f in faces:
            lam = max(0.0, float(f.normal @ light_dir))
            gain = ambient + diffuse * lam * tint_bgr
            lit = np.clip(f.texture.astype(np.float32) * gain, 0, 255).astype(np.uint8)
            pyramid = [lit]
            while min(pyramid[-1].shape[:2]) > 64:
                pyramid.append(np.asarray(cv2.pyrDown(pyramid[-1]), np.uint8))
            for level in pyramid:
                level.setflags(write=False)  # shared between worlds
            self._levels.append(pyramid)

    def render(
        self,
        out: Image,
        eye: NDArray[np.float64],
        R_world_from_cam: NDArray[np.float64],
        focal_px: float,
        near: float = 0.01,
    ) -> None:
        """Draw the room into ``out`` ((H, W, 3) uint8 BGR) in place.

        ``R_world_from_cam`` has the camera's x (right), y (down) and z (forward) axes as columns;
        pixel (i, j) sees the ray through (j + 0.5 - W/2, i + 0.5 - H/2, focal_px).
        """
        h, w = out.shape[:2]
        K = np.array([[focal_px, 0.0, w / 2.0 - 0.5], [0.0, focal_px, h / 2.0 - 0.5], [0, 0, 1.0]])
        R_cam_from_world = R_world_from_cam.T
        for face, pyramid in zip(self._faces, self._levels, strict=True):
            corners = np.array(
                [
                    face.origin,
                    face.origin + face.u_axis,
                    face.origin + face.u_axis + face.v_axis,
                    face.origin + face.v_axis,
                ]
            )
            cam = (corners - eye) @ R_cam_from_world.T
            poly = _clip_near(cam, near)
            if len(poly) < 3:
                continue
            img_pts = poly[:, :2] / poly[:, 2:3] * focal_px + np.array([w / 2.0, h / 2.0])
            if (
                img_pts[:, 0].max() < 0
                or img_pts[:, 0].min() > w
                or img_pts[:, 1].max() < 0
                or img_pts[:, 1].min() > h
            ):
                continue
            x0 = max(0, int(math.floor(img_pts[:, 0].min())))
            x1 = min(w, int(math.ceil(img_pts[:, 0].max())))
            y0 = max(0, int(math.floor(img_pts[:, 1].min())))
            y1 = min(h, int(math.ceil(img_pts[:, 1].max())))
            if x1 <= x0 or y1 <= y0:
                continue
            # mip level from the footprint of a pixel where the face's middle pixel meets it
            u, v = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
            ray = R_world_from_cam @ np.array(
                [(u - w / 2.0) / focal_px, (v - h / 2.0) / focal_px, 1]
            )
            denom = float(ray @ face.normal)
            depth = float((face.origin - eye) @ face.normal) / denom if denom < -1e-9 else near
            tex0 = pyramid[0]
            texel_m = float(np.linalg.norm(face.u_axis)) / tex0.shape[1]
            footprint = (max(depth, near) / focal_px) / texel_m
            level = int(np.clip(math.floor(math.log2(max(footprint, 1e-6))), 0, len(pyramid) - 1))
            tex = pyramid[level]
            th, tw = tex.shape[:2]
            # texel centre (a + 0.5, b + 0.5) / size -> world point -> image, shifted to the bbox
            A = face.u_axis / tw
            B = face.v_axis / th
            P0 = face.origin + 0.5 * A + 0.5 * B - eye
            shift = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
            H_img_from_tex = shift @ K @ R_cam_from_world @ np.stack([A, B, P0], axis=1)
            patch = cv2.warpPerspective(
                tex,
                H_img_from_tex,
                (x1 - x0, y1 - y0),
                flags=cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_REPLICATE,
            )
            mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
            pts = np.round((img_pts - np.array([x0, y0])) * 16).astype(np.int32)
            cv2.fillConvexPoly(mask, pts, 255, cv2.LINE_8, 4)
            # copy through the mask on a contiguous block (OpenCV cannot write into a view)
            block = np.ascontiguousarray(out[y0:y1, x0:x1])
            cv2.copyTo(patch, mask, block)
            out[y0:y1, x0:x1] = block


def _clip_near(poly: NDArray[np.float64], near: float) -> NDArray[np.float64]:
    """Clip a convex polygon in camera coordinates (z forward) to z >= near (Sutherland-Hodgman)."""
    out: list[NDArray[np.float64]] = []
    n = len(poly)
    for k in range(n):
        a, b = poly[k], poly[(k + 1) % n]
        ina, inb = a[2] >= near, b[2] >= near
        if ina:
            out.append(a)
        if ina != inb:
            t = (near - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out) if out else np.zeros((0, 3))
