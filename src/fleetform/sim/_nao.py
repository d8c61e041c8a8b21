"""NAO V4's body from boxes, in StandZero, with its orange plastic where the orange NAO has it.

Dimensions from Aldebaran's NAO V4 documentation (H25 "links" and "joints" pages, the NAO URDF):
0.574 m tall; HeadYaw at 0.4595 m in StandZero (torso origin 0.333 m + NeckOffsetZ 0.1265 m);
shoulder pitch joints 0.196 m apart (ShoulderOffsetY 0.098 m) at 0.433 m (torso + 0.100 m); hips
0.100 m apart (HipOffsetY 0.050 m) at 0.248 m (torso - HipOffsetZ 0.085 m); thigh 0.100 m, tibia
0.1029 m, foot height 0.04519 m; upper arm 0.105 m, forearm 0.05595 m, hand 0.05775 m; head 0.133 m
wide, 0.120 m deep, top 0.1145 m above the head pitch axis (which coincides with HeadYaw); forehead
camera 0.05871 m forward and 0.06364 m up from it, tilted 0.0209 rad down.

Robot frame here: x to the robot's right, y forward, z up, origin on the floor under the neck
(the local frame of the paper's Fig. 9b, lifted to 3-D). The head part is in the head frame
(origin at the neck axis, rotated by HeadYaw about z). Each box: centre, half extents, colour.
"""

from __future__ import annotations

from dataclasses import dataclass

from fleetform.robot import BODY_RADIUS_M

__all__ = [
    "CAMERA_FORWARD_M",
    "CAMERA_TILT_RAD",
    "CAMERA_UP_M",
    "HEIGHT_M",
    "NECK_Z_M",
    "COLOR_ORDER",
    "PALETTE_RGB",
    "ROBOT_RADIUS_M",
    "Box",
    "body_boxes",
    "head_boxes",
]

HEIGHT_M = 0.574
NECK_Z_M = 0.4595
HEAD_TOP_M = 0.1145
CAMERA_FORWARD_M = 0.05871
CAMERA_UP_M = 0.06364
CAMERA_TILT_RAD = 0.0209
SHOULDER_Z_M = 0.433
SHOULDER_Y_M = 0.098
#: Radius of the disc a standing NAO occupies on the floor (feet 0.16 x 0.19 m, arms held in):
#: ``fleetform.robot.BODY_RADIUS_M``. Two robots overlap when their centres are closer than twice this.
ROBOT_RADIUS_M = BODY_RADIUS_M
# How far two discs (or a disc and a wall) of a scene may overlap and still only touch: scene files
# keep six decimals, so two NAOs a walk left in contact may come back a micrometre closer.
CONTACT_SLACK_M = 1e-5

#: Material colours, RGB 0-255. The orange (H 7 on OpenCV's 0-180 scale, S 255) stays inside
#: the paper's HSV range (H 2-10, S 170-255, V 50-255) for any shading from 0.2 to 1.3.
PALETTE_RGB: dict[str, tuple[int, int, int]] = {
    "white": (228, 228, 222),
    "orange": (255, 60, 0),
    "grey": (120, 122, 126),
    "dark": (48, 48, 54),
    "black": (20, 20, 22),
}


@dataclass(frozen=True, slots=True)
class Box:
    """An axis-aligned box in a part's frame: centre, half extents (metres), colour name."""

    center: tuple[float, float, float]
    half: tuple[float, float, float]
    color: str


def _span(lo: float, hi: float) -> tuple[float, float]:
    return (lo + hi) / 2.0, (hi - lo) / 2.0


def _box(x: tuple[float, float], y: tuple[float, float], z: tuple[float, float], color: str) -> Box:
    """A box from its x, y and z intervals (lo, hi), metres."""
    (cx, hx), (cy, hy), (cz, hz) = _span(*x), _span(*y), _span(*z)
    return Box((cx, cy, cz), (hx, hy, hz), color)


def _mirror(boxes: list[Box]) -> list[Box]:
    """The boxes and their mirror images in the robot's sagittal plane (x -> -x)."""
    out = list(boxes)
    for b in boxes:
        out.append(Box((-b.center[0], b.center[1], b.center[2]), b.half, b.color))
    return out


def body_boxes() -> list[Box]:
    """Everything below the neck, robot frame (x right, y forward, z up), StandZero posture."""
    right = [
        # Foot (sole and top shell) with the orange toe cap in front.
        _box((0.008, 0.092), (-0.055, 0.068), (0.0, 0.032), "grey"),
        _box((0.012, 0.088), (-0.050, 0.060), (0.032, 0.046), "white"),
        _box((0.008, 0.092), (0.068, 0.104), (0.0, 0.036), "orange"),
        # Shin, with its orange plate wrapping the outer front edge.
        _box((0.022, 0.078), (-0.030, 0.032), (0.046, 0.150), "white"),
        _box((0.078, 0.086), (-0.024, 0.030), (0.060, 0.140), "orange"),
        _box((0.052, 0.086), (0.032, 0.040), (0.060, 0.140), "orange"),
        # Knee and thigh.
        _box((0.020, 0.080), (-0.035, 0.045), (0.140, 0.165), "grey"),
        _box((0.018, 0.082), (-0.040, 0.040), (0.165, 0.255), "white"),
        # Arm stretched forward (StandZero): upper arm, elbow, forearm, hand.
        _box((0.088, 0.138), (-0.020, 0.105), (0.408, 0.458), "white"),
        _box((0.090, 0.136), (0.105, 0.125), (0.410, 0.456), "grey"),
        _box((0.092, 0.134), (0.125, 0.170), (0.412, 0.454), "white"),
        _box((0.095, 0.131), (0.170, 0.226), (0.414, 0.452), "dark"),
        # Orange shoulder cap (about 0.056 wide, 0.08 deep, 0.06 high) over the shoulder joint.
        _box((0.074, 0.134), (-0.040, 0.040), (0.420, 0.480), "orange"),
    ]
    centre = [
        # Pelvis, torso shell (0.144 wide, 0.110 deep), chest plate, belly, back, neck.
        _box((-0.075, 0.075), (-0.050, 0.050), (0.245, 0.295), "grey"),
        _box((-0.072, 0.072), (-0.055, 0.055), (0.295, 0.455), "white"),
        _box((-0.052, 0.052), (0.055, 0.063), (0.350, 0.440), "orange"),
        _box((-0.040, 0.040), (0.055, 0.061), (0.300, 0.345), "grey"),
        _box((-0.055, 0.055), (-0.072, -0.055), (0.310, 0.440), "grey"),
        _box((-0.022, 0.022), (-0.022, 0.022), (0.455, 0.475), "dark"),
    ]
    return _mirror(right) + centre


def head_boxes() -> list[Box]:
    """The head in the head frame (origin at the neck axis, x right, y forward, z up)."""
    z_top = HEAD_TOP_M
    right = [
        # Ear (loudspeaker cover) on the side.
        _box((0.0665, 0.0725), (-0.028, 0.024), (0.005, 0.065), "grey"),
    ]
    centre = [
        _box((-0.0665, 0.0665), (-0.060, 0.060), (-0.015, 0.080), "white"),
        _box((-0.052, 0.052), (-0.054, 0.054), (0.080, 0.097), "white"),
        # Orange band (0.088 wide) over the crown, wrapping the top of the face and the back.
        _box((-0.044, 0.044), (-0.062, 0.062), (0.066, z_top), "orange"),
        # Face: dark visor band with the eyes, grey chin.
        _box((-0.055, 0.055), (0.060, 0.0625), (0.018, 0.058), "dark"),
        _box((-0.035, 0.035), (0.055, 0.061), (-0.030, -0.015), "grey"),
    ]
    return _mirror(right) + centre


#: Drawing order of the colour parts: the plates, caps and band lie on the shells, and
#: TinyRenderer tests depth before shading, so drawing them first lets it reject the shells
#: behind them cheaply.
COLOR_ORDER = ("orange", "dark", "black", "grey", "white")


_FACES = (
    ((1.0, 0.0, 0.0), ((1, -1, -1), (1, 1, -1), (1, 1, 1), (1, -1, 1))),
    ((-1.0, 0.0, 0.0), ((-1, 1, -1), (-1, -1, -1), (-1, -1, 1), (-1, 1, 1))),
    ((0.0, 1.0, 0.0), ((1, 1, -1), (-1, 1, -1), (-1, 1, 1), (1, 1, 1))),
    ((0.0, -1.0, 0.0), ((-1, -1, -1), (1, -1, -1), (1, -1, 1), (-1, -1, 1))),
    ((0.0, 0.0, 1.0), ((-1, -1, 1), (1, -1, 1), (1, 1, 1), (-1, 1, 1))),
    ((0.0, 0.0, -1.0), ((-1, 1, -1), (1, 1, -1), (1, -1, -1), (-1, -1, -1))),
)


def _inside(points: list[tuple[float, float, float]], box: Box, eps: float = 1e-9) -> bool:
    """True if every point lies in the closed box (then a flat face through them is hidden)."""
    return all(
        all(abs(p[k] - box.center[k]) <= box.half[k] + eps for k in range(3)) for p in points
    )


def boxes_to_obj(
    boxes: list[Box], *, occluders: list[Box] | None = None, skip_bottom: bool = True
) -> str:
    """A Wavefront OBJ text for ``boxes``, flat normals, one colour per file.

    Faces buried in another box of ``occluders`` (default: ``boxes``) are left out, and so are
    bottom faces (never seen from a camera above the floor) when ``skip_bottom``.
    """
    others = boxes if occluders is None else occluders
    lines = [f"vn {nx:g} {ny:g} {nz:g}" for nx, ny, nz in (f[0] for f in _FACES)]
    faces: list[str] = []
    nv = 0
    # small parts first (see COLOR_ORDER)
    for b in sorted(boxes, key=lambda q: q.half[0] * q.half[1] * q.half[2]):
        cx, cy, cz = b.center
        hx, hy, hz = b.half
        for ni, (_normal, corners) in enumerate(_FACES, start=1):
            if skip_bottom and ni == 6:
                continue
            pts = [(cx + sx * hx, cy + sy * hy, cz + sz * hz) for sx, sy, sz in corners]
            if any(_inside(pts, other) for other in others if other is not b):
                continue  # buried in another box: never visible
            lines.extend(f"v {px:.5f} {py:.5f} {pz:.5f}" for px, py, pz in pts)
            a, b2, c, d = nv + 1, nv + 2, nv + 3, nv + 4
            nv += 4
            faces.append(f"f {a}//{ni} {b2}//{ni} {c}//{ni}")
            faces.append(f"f {a}//{ni} {c}//{ni} {d}//{ni}")
    return "\n".join(lines + faces) + "\n"
