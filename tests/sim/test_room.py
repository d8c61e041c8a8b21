"""The room drawn by homography is what TinyRenderer draws for the same textured faces."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from fleetform.sim import World
from fleetform.sim._room import RoomRenderer, room_textures

pytestmark = pytest.mark.sim


def _face_obj(face) -> str:
    """A two-sided OBJ quad for ``face`` with OpenGL texture coordinates (v up)."""
    o, u, v = face.origin, face.u_axis, face.v_axis
    corners = [o, o + u, o + u + v, o + v]
    uv = [(0.0, 1.0), (1.0, 1.0), (1.0, 0.0), (0.0, 0.0)]  # texel row 0 at the origin
    lines = [f"v {c[0]:.6f} {c[1]:.6f} {c[2]:.6f}" for c in corners]
    lines += [f"vt {a} {b}" for a, b in uv]
    n = face.normal
    lines += [f"vn {n[0]} {n[1]} {n[2]}", f"vn {-n[0]} {-n[1]} {-n[2]}"]
    lines += ["f 1/1/1 4/4/1 3/3/1", "f 1/1/1 3/3/1 2/2/1"]
    lines += ["f 1/1/2 3/3/2 4/4/2", "f 1/1/2 2/2/2 3/3/2"]
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize(
    ("pose", "face_name"),
    [((1.0, -2.0, 20.0), "floor"), ((0.5, 1.0, 10.0), "north"), ((-2.0, 0.0, 80.0), "west")],
)
def test_room_matches_tinyrenderer(tmp_path, pose, face_name):
    import pybullet as pb

    faces = room_textures(10.0, 0)
    face = next(f for f in faces if f.name == face_name)
    with World(rng=0) as world:
        world.add_robot(*pose)
        eye, R = world.camera_pose(0)
        cam = world.camera
    mine = np.zeros((cam.height, cam.width, 3), np.uint8)
    RoomRenderer(
        (face,), ambient=1.0, diffuse=0.0, light_dir=np.array([0, 0, 1.0]), tint=(1, 1, 1)
    ).render(mine, eye, R, cam.focal_px)

    cv2.imwrite(str(tmp_path / "tex.png"), face.texture)
    (tmp_path / "face.obj").write_text(_face_obj(face))
    cid = pb.connect(pb.DIRECT)
    try:
        vs = pb.createVisualShape(
            pb.GEOM_MESH, fileName=str(tmp_path / "face.obj"), physicsClientId=cid
        )
        body = pb.createMultiBody(0, -1, vs, physicsClientId=cid)
        tex = pb.loadTexture(str(tmp_path / "tex.png"), physicsClientId=cid)
        pb.changeVisualShape(
            body,
            -1,
            textureUniqueId=tex,
            rgbaColor=[1, 1, 1, 1],
            specularColor=[0, 0, 0],
            physicsClientId=cid,
        )
        view = pb.computeViewMatrix(eye.tolist(), (eye + R[:, 2]).tolist(), (-R[:, 1]).tolist())
        vfov = math.degrees(2 * math.atan(cam.height / 2 / cam.focal_px))
        proj = pb.computeProjectionMatrixFOV(vfov, cam.width / cam.height, 0.01, 40.0)
        _, _, rgba, depth, _ = pb.getCameraImage(
            cam.width,
            cam.height,
            view,
            proj,
            renderer=pb.ER_TINY_RENDERER,
            shadow=0,
            lightAmbientCoeff=1.0,
            lightDiffuseCoeff=0.0,
            lightSpecularCoeff=0.0,
            physicsClientId=cid,
        )
    finally:
        pb.disconnect(cid)
    ref = cv2.cvtColor(np.asarray(rgba, np.uint8), cv2.COLOR_RGBA2BGR)
    drawn = (np.asarray(depth) < 0.99999).astype(np.uint8)
    inner = cv2.erode(drawn, np.ones((5, 5), np.uint8)) > 0
    assert inner.sum() > 0.1 * inner.size
    # same face, same place: TinyRenderer samples the nearest texel, the room its mip-mapped
    # bilinear interpolation, so compare smoothed pictures (grey levels 0-255)
    diff = np.abs(
        cv2.GaussianBlur(ref, (0, 0), 2.5).astype(float)
        - cv2.GaussianBlur(mine, (0, 0), 2.5).astype(float)
    ).mean(axis=2)[inner]
    assert np.median(diff) < 3.0
    assert diff.mean() < 8.0
    # and where TinyRenderer drew nothing, the room drew nothing of this face either
    assert not mine[cv2.dilate(drawn, np.ones((5, 5), np.uint8)) == 0].any()
