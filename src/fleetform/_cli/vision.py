"""``fleetform vision ...``: recognise NAOs in an image, the compass between two images, and the
generation of the M-base and D-base in the simulated world."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from fleetform._cli.sim import SeedOpt
from fleetform.errors import InputError

vision_app = typer.Typer(
    help="Recognise NAOs in images, measure turns between images, build the M-base and D-base.",
    no_args_is_help=True,
)

#: The part of the paper's Table 1 it prints (a, b, theta).
PAPER_TABLE1 = [
    (0.5044, 0.1095, 0),
    (0.5167, 0.09141, 5),
    (0.5146, 0.09774, 10),
    (0.5068, 0.1037, 15),
    (0.5032, 0.1053, 20),
    (0.4908, 0.1258, 25),
]


def register(app: typer.Typer) -> None:
    """Add the ``vision`` group to ``app``, and ``search`` to the ``sim`` group."""
    from fleetform._cli.sim import sim_app

    app.add_typer(vision_app, name="vision")
    sim_app.command("search")(search_cmd)


def search_cmd(
    scene: Annotated[
        Path | None, typer.Option("--scene", help="Scene JSON file (robots, distractors, light).")
    ] = None,
    robots: Annotated[
        int | None,
        typer.Option("--robots", min=1, max=60, help="Make a random fleet of this many NAOs."),
    ] = None,
    seed: SeedOpt = None,
    robot: Annotated[
        int | None, typer.Option("--robot", help="Only this robot searches (default: each).")
    ] = None,
    method: Annotated[str, typer.Option(help="Recogniser: 'fast' or 'paper'.")] = "fast",
    as_json: Annotated[bool, typer.Option("--json", help="Print the results as JSON.")] = False,
) -> None:
    """Each robot searches its neighbours; prints what it saw beside the ground truth.

    The search scans the head over [-119.5, 119.5] degrees, turns 180 degrees with the visual
    compass and scans again (paper Section 5.2.2(iii)); each robot searches in a fresh world.
    """
    from fleetform._cli.sim import _scene, check_robot
    from fleetform.vision import Recognizer, SearchParams, default_dbase

    if method not in ("fast", "paper"):
        raise InputError(f"--method: expected 'fast' or 'paper', got {method!r}")
    sc = _scene(scene, robots, seed, 0, None, None, None)
    n = len(sc.robots)
    check_robot(robot, n, scene)  # a scene without robots has nobody to search
    rec = Recognizer(dbase=default_dbase())
    params = SearchParams(method="paper" if method == "paper" else "fast")
    who = [robot] if robot is not None else list(range(n))
    results = [_search_one(sc, i, rec, params) for i in who]
    if as_json:
        typer.echo(json.dumps({"seed": sc.seed, "results": results}))
    else:
        _print_searches(results)


def _search_one(sc: Any, i: int, rec: Any, params: Any) -> dict[str, Any]:
    """Robot ``i`` searches in a fresh world of scene ``sc``: what it saw (each observation
    beside the nearest true robot), the truth, both in its fixed frame, and its compass."""
    import math

    from fleetform.geometry import turn
    from fleetform.localize._report import RANGE_SLACK
    from fleetform.robot import CAMERA_RANGE_M
    from fleetform.sim import World
    from fleetform.vision import search_neighbors

    # what a mission keeps (report_from_observations with a NAO's range): beyond, the D-base
    # extrapolates (a NAO at 1.705 m was printed as seen, and the demo's report left it out)
    far = CAMERA_RANGE_M * (1.0 + RANGE_SLACK)

    with World.from_scene(sc) as world:
        poses = world.true_poses()
        x0, y0, t0 = poses[i]
        res = search_neighbors(world.robots[i], recognizer=rec, params=params)
        turned = world.true_pose(i)[2]
    # Ground truth in robot i's fixed frame (its start orientation is its north).
    others = [j for j in range(len(poses)) if j != i]
    fixed = turn(poses[others, :2] - [x0, y0], -t0)
    truth = [(j, float(x), float(y)) for j, (x, y) in zip(others, fixed, strict=True)]
    obs = []
    for o in res.observations:
        ang = math.radians(o.orientation_deg + o.head_yaw_deg)
        px, py = -o.distance_m * math.sin(ang), o.distance_m * math.cos(ang)
        near = min(truth, key=lambda t: math.hypot(t[1] - px, t[2] - py), default=None)
        err = math.hypot(near[1] - px, near[2] - py) if near else math.inf
        obs.append(
            {
                "distance_m": round(o.distance_m, 4),
                "head_yaw_deg": round(o.head_yaw_deg, 2),
                "orientation_deg": round(o.orientation_deg, 2),
                "p_fixed": [round(px, 4), round(py, 4)],
                "nearest_robot": near[0] if near and err < 0.3 else None,
                "error_m": round(err, 4) if near else None,
                "used": bool(o.distance_m <= far),
            }
        )
    turn_err = (turned - math.degrees(t0) - res.orientation_deg + 180) % 360 - 180
    return {
        "robot": i,
        "observations": obs,
        "truth": [
            {
                "robot": j,
                "p_fixed": [round(px, 4), round(py, 4)],
                "distance_m": round(math.hypot(px, py), 4),
            }
            for j, px, py in truth
        ],
        "compass_deg": round(res.orientation_deg, 2),
        "compass_error_deg": round(turn_err, 2),
        "frames": res.frames,
        "range_m": round(far, 3),
    }


def _print_searches(results: list[dict[str, Any]]) -> None:
    for r in results:
        typer.echo(
            f"robot {r['robot']}: {len(r['observations'])} neighbour(s) found in {r['frames']}"
            f" frames; compass after the turn {r['compass_deg']:.1f} deg"
            f" (true turn differs by {r['compass_error_deg']:+.2f} deg)"
        )
        for o in r["observations"]:
            who_ = "?" if o["nearest_robot"] is None else f"robot {o['nearest_robot']}"
            typer.echo(
                f"  seen: d {o['distance_m']:.3f} m, bearing {o['head_yaw_deg']:+7.2f} deg,"
                f" orientation {o['orientation_deg']:6.1f} deg -> ({o['p_fixed'][0]:+.3f},"
                f" {o['p_fixed'][1]:+.3f}) m = {who_} (error {o['error_m']:.3f} m)"
                + ("" if o["used"] else f"; beyond {r['range_m']:.2f} m: a mission leaves it out")
            )
        for t in r["truth"]:
            typer.echo(
                f"  true: robot {t['robot']} at ({t['p_fixed'][0]:+.3f}, {t['p_fixed'][1]:+.3f})"
                f" m, {t['distance_m']:.3f} m away"
            )


def recognizer_of(mb: Any, db: Any, mbase: Path | None, dbase: Path | None) -> Any:
    """``Recognizer(mb, dbase=db)``; its refusal of a D-base that does not fit the M-base names
    the files (``mbase``, ``dbase``: the options' files, None for the shipped ones)."""
    from fleetform.vision import Recognizer

    try:
        return Recognizer(mb, dbase=db)
    except InputError as exc:
        given = f"--dbase {dbase}" if dbase is not None else "the shipped D-base"
        base = f"--mbase {mbase}" if mbase is not None else "the shipped M-base"
        raise InputError(f"{given} with {base}: {exc}") from None


#: A mission's frames/ picture is a camera picture with a caption strip above it and a key's
#: strips below (about 23 px each, three at most: ``draw_detections``); 100 px is well
#: over them, and well under the extra height of a square or a portrait picture.
_CAPTION_STRIPS_PX = 100


def _looks_like_a_frame(image: Path, w: int, h: int, aspect: float) -> bool:
    """Is a picture of ``w`` x ``h`` pixels that the recognizer refused likely a mission's frames/
    picture: named as those are, or a picture of the M-base's ``aspect`` ratio (width / height)
    with caption strips added to its height?"""
    import re

    if re.fullmatch(r"robot\d+_theta\d+_yaw[+-]\d+\.png", image.name):
        return True
    return 0 < h - w / aspect <= _CAPTION_STRIPS_PX


def _camera_picture_hint(image: Path) -> str:
    """The ``sim view`` that saves the camera picture of a mission's frame: ``DIR/frames/
    robotK_theta000_yawY.png`` is robot K's camera at head yaw Y in DIR/scene.json, the start
    (a frame taken after a turn, theta not 000, is not the scene's pose; Y +-120 is the head's
    limit, 119.5, rounded, which ``sim view --yaw`` takes and not 120)."""
    import math
    import re

    from fleetform.robot import HEAD_YAW_LIMIT_DEG

    named = re.fullmatch(r"robot(\d+)_theta000_yaw([+-]\d+)\.png", image.name)
    if named is not None and image.parent.name == "frames":
        scene = image.parent.parent / "scene.json"
        robot, yaw = int(named[1]), float(named[2])
        if abs(yaw) > HEAD_YAW_LIMIT_DEG:  # the name's +-120 is the limit, rounded
            yaw = math.copysign(HEAD_YAW_LIMIT_DEG, yaw)
        return f"`fleetform sim view --scene {scene} --robot {robot} --yaw {yaw:g} -o frame.png` saves it"
    return (
        "`fleetform sim view --scene DIR/scene.json --robot K --yaw Y -o frame.png` saves the one "
        "of DIR/frames/robotK_theta000_yawY.png (DIR the mission's --out)"
    )


@vision_app.command("recognize")
def recognize_cmd(
    image: Annotated[Path, typer.Argument(help="Image file (PNG, JPEG, ...; - for stdin).")],
    as_json: Annotated[bool, typer.Option("--json", help="Print the detections as JSON.")] = False,
    annotate: Annotated[
        Path | None,
        typer.Option("--annotate", help="Write the image with boxes, orientation and distance."),
    ] = None,
    method: Annotated[str, typer.Option(help="Recogniser: 'fast' (default) or 'paper'.")] = "fast",
    mbase: Annotated[Path | None, typer.Option(help="M-base file (default: shipped).")] = None,
    dbase: Annotated[Path | None, typer.Option(help="D-base file (default: shipped).")] = None,
) -> None:
    """Find the NAOs in one image: orientation, distance and bearing from the robot's centre
    (head at yaw 0; the D-base's on-axis distance beside), scale r_g, confidence and box."""
    from fleetform._io import (
        check_not_an_input,
        check_one_on_stdout,
        check_writable,
        picture_suffix,
    )
    from fleetform.vision import (
        default_dbase,
        default_mbase,
        load_dbase,
        load_mbase,
        read_image,
    )

    if method not in ("fast", "paper"):
        raise InputError(f"--method: expected 'fast' or 'paper', got {method!r}")
    quiet = check_one_on_stdout(annotate=annotate, json=as_json)
    if annotate is not None:
        picture_suffix(annotate)
        check_not_an_input("--annotate", annotate, image, mbase, dbase)
        check_writable(annotate)
    mb = load_mbase(mbase) if mbase else default_mbase()
    db = load_dbase(dbase) if dbase else default_dbase()
    rec = recognizer_of(mb, db, mbase, dbase)
    img = read_image(image)
    try:
        dets = rec.recognize(img, "paper" if method == "paper" else "fast")
    except InputError as exc:
        if "aspect ratio" not in str(exc):
            raise
        h, w = img.shape[:2]
        mw, mh = mb.image_size
        if not _looks_like_a_frame(image, w, h, mw / mh):
            raise InputError(
                f"{image}: {w} x {h} pixels does not have the M-base's aspect ratio "
                f"({mw} x {mh}, {mw / mh:.4g} to 1): give a camera picture of that shape"
            ) from None
        # the demo's frames/ are the likeliest pictures at hand, and they are annotated
        raise InputError(
            f"{image}: {exc}; a camera picture is needed (a mission's frames/ are annotated "
            f"pictures, enlarged and captioned): {_camera_picture_hint(image)}"
        ) from None
    polar = _polar(dets, img.shape[1], mb.hfov_deg)
    if annotate is not None:
        _annotate(img, dets, polar, annotate, image)
    # a grey picture (all three channels alike) has no orange to find: 'no NAO' said only that
    colourless = not dets and bool(
        (img[..., 0] == img[..., 1]).all() and (img[..., 1] == img[..., 2]).all()
    )
    why = "the picture has no colour: the recognizer finds NAOs by their orange"
    if as_json:
        if colourless:
            typer.echo(f"fleetform: warning: {image}: {why}", err=True)
        found = [
            d.to_json()
            | (
                {"polar_distance_m": None, "bearing_deg": None}
                if rb is None
                else {"polar_distance_m": round(rb[0], 4), "bearing_deg": round(rb[1], 2)}
            )
            for d, rb in zip(dets, polar, strict=True)
        ]
        typer.echo(json.dumps({"image": str(image), "detections": found}))
        return
    if not dets:
        typer.echo(f"{image}: no NAO" + (f" ({why})" if colourless else ""), err=quiet)
        return
    typer.echo(f"{image}: {len(dets)} NAO(s)", err=quiet)
    for i, (d, rb) in enumerate(zip(dets, polar, strict=True)):
        where = (
            f"distance n/a (the D-base reads {d.distance_m:.3f} m at this scale: none)"
            if rb is None
            else f"distance {rb[0]:.3f} m at bearing {rb[1]:+.2f} deg (on-axis, D-base: "
            f"{d.distance_m:.3f} m)"
        )
        typer.echo(
            f"  [{i}] orientation {d.orientation_deg:5.1f} deg{' (side)' if d.side else ''}, "
            f"{where}, scale {d.scale:.2f}, confidence {d.confidence:.3f}, "
            f"box {d.box}, centre ({d.centre[0]:.1f}, {d.centre[1]:.1f})",
            err=quiet,
        )


def _polar(dets: list[Any], width: int, hfov_deg: float) -> list[tuple[float, float] | None]:
    """Each detection's distance from the robot's centre and bearing, metres and degrees (left
    positive), as the search takes them with the head at yaw 0: the D-base's distance is that of
    a NAO on the optical axis, and one off it is further (a NAO 1.40 m away 15 degrees off the
    axis read 1.308 m). The camera is the M-base's (the D-base's distances assume it), its focal
    length at the picture's width. None where the D-base reads no distance (0 or less: one's own
    D-base beyond its calibration), as the search leaves such a detection out."""
    import math

    from fleetform.vision import neighbour_polar

    focal = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    return [
        neighbour_polar(d.distance_m, d.centre[0], 0.0, width, focal)
        if d.distance_m is not None and d.distance_m > 0.0
        else None
        for d in dets
    ]


def _annotate(
    img: object, dets: list[Any], polar: list[tuple[float, float] | None], out: Path, image: Path
) -> None:
    """The picture with each NAO's box, distance (from the robot's centre, as printed), bearing
    and orientation, and a key (as mission frames)."""
    import cv2

    from fleetform._io import picture_suffix, write_bytes_atomic
    from fleetform.mission import draw_detections

    n = len(dets)
    label = f"{image.name}: {n} NAO{'' if n == 1 else 's'} found"
    drawn = [
        d.to_json()
        | ({"distance_m": None} if rb is None else {"distance_m": rb[0], "bearing_deg": rb[1]})
        for d, rb in zip(dets, polar, strict=True)
    ]
    canvas = draw_detections(img, drawn, label=label)  # type: ignore[arg-type]
    ok, buf = cv2.imencode(picture_suffix(out), canvas)
    if not ok:
        raise InputError(f"{out}: could not encode the annotated image")
    write_bytes_atomic(out, buf.tobytes())


@vision_app.command("compass")
def compass_cmd(
    image_a: Annotated[Path, typer.Argument(help="The earlier image (- for stdin).")],
    image_b: Annotated[Path, typer.Argument(help="The later image, same head yaw (- for stdin).")],
    hfov: Annotated[float, typer.Option(help="Horizontal field of view, degrees.")] = 60.9,
    gyro: Annotated[
        float | None,
        typer.Option(help="The gyro's reading of the same turn, degrees (-180 to 180)."),
    ] = None,
    method: Annotated[str, typer.Option(help="'bearing' (default) or 'affine'.")] = "bearing",
    as_json: Annotated[bool, typer.Option("--json", help="Print the reading as JSON.")] = False,
) -> None:
    """The robot's turn between two images (positive = to the left), with its quality."""
    import math

    from fleetform._io import check_one_from_stdin
    from fleetform.vision import CompassParams, estimate_rotation, read_image

    check_one_from_stdin(("IMAGE_A", image_a), ("IMAGE_B", image_b))
    if not 1.0 < hfov < 179.0:
        raise InputError(f"--hfov: must be between 1 and 179 degrees, got {hfov}")
    # a turn between two pictures, wrapped as the compass wraps the inertial unit's readings
    if gyro is not None and not (math.isfinite(gyro) and -180.0 <= gyro <= 180.0):
        raise InputError(f"--gyro: must be within [-180, 180] degrees (one turn), got {gyro}")
    a = read_image(image_a)
    b = read_image(image_b)
    focal = (a.shape[1] / 2.0) / math.tan(math.radians(hfov) / 2.0)
    r = estimate_rotation(a, b, focal, gyro_deg=gyro, params=CompassParams(method=method))
    if as_json:
        typer.echo(json.dumps(r.to_json()))
        return
    vis = "none" if r.visual_deg is None else f"{r.visual_deg:+.2f} deg"
    state = "accepted" if r.accepted else "REFUSED (" + ", ".join(r.flags) + ")"
    used = "n/a" if math.isnan(r.delta_deg) else f"{r.delta_deg:+.2f} deg"
    typer.echo(
        f"turn {used} (visual {vis}, {state}); keypoints {r.keypoints}, matches {r.matches}, "
        f"inliers {r.inliers}, matched {100 * r.matched_fraction:.0f} %"
    )


@vision_app.command("mbase")
def mbase_cmd(
    output: Annotated[
        Path, typer.Option("-o", "--output", help="M-base file to write (.npz; - for stdout).")
    ],
    resolution: Annotated[
        str | None,
        typer.Option(help="Camera resolution of the masks (simulated; default 320x240)."),
    ] = None,
    pictures: Annotated[
        Path | None,
        typer.Option(
            "--pictures",
            metavar="PICTURES.json",
            help="Make it from a NAO's own pictures at 0.6 m, listed in this manifest "
            "(docs/vision.md), not in the simulated world.",
        ),
    ] = None,
) -> None:
    """Generate the M-base in the simulated world (72 masks at 0.6 m plus 2 side masks), or from
    a NAO's own pictures (--pictures)."""
    from fleetform._cli import progress_bar
    from fleetform._io import check_not_an_input, check_one_on_stdout, check_suffix, check_writable
    from fleetform.experiments import build_mbase, load_pictures, mbase_from_pictures
    from fleetform.vision import save_mbase

    quiet = check_one_on_stdout(o=output)
    check_writable(output)
    check_suffix(output, ".npz", "an M-base")
    if pictures is not None:
        if resolution is not None:
            raise InputError("--resolution: the pictures' own size makes the M-base's")
        check_not_an_input("--output", output, pictures)
        mb = mbase_from_pictures(load_pictures(pictures))
    else:
        with progress_bar() as bar:
            task = bar.add_task("M-base", total=74)
            mb = build_mbase(
                resolution=resolution or "320x240",
                progress=lambda i, n: bar.update(task, completed=i),
            )
    save_mbase(mb, output)
    typer.echo(
        f"{output}: {mb.count} masks ({int(mb.side.sum())} side), {mb.image_size} px", err=quiet
    )


@vision_app.command("dbase")
def dbase_cmd(
    output: Annotated[
        Path, typer.Option("-o", "--output", help="D-base file to write (.json; - for stdout).")
    ],
    mbase: Annotated[Path | None, typer.Option(help="M-base file (default: shipped).")] = None,
    pictures: Annotated[
        Path | None,
        typer.Option(
            "--pictures",
            metavar="PICTURES.json",
            help="Calibrate from a NAO's own pictures at known distances, listed in this "
            "manifest (docs/vision.md), not in the simulated world; with --mbase.",
        ),
    ] = None,
) -> None:
    """Calibrate the D-base in the simulated world (or from a NAO's own pictures, --pictures) and
    print Table 1 beside the paper's."""
    from fleetform._cli import progress_bar
    from fleetform._io import (
        check_not_an_input,
        check_one_on_stdout,
        check_suffix,
        check_writable,
    )
    from fleetform.experiments import build_dbase, dbase_from_pictures, load_pictures
    from fleetform.vision import default_mbase, load_mbase, save_dbase

    quiet = check_one_on_stdout(o=output)
    check_writable(output)
    check_suffix(output, ".json", "a D-base")
    check_not_an_input("--output", output, mbase, pictures)
    if pictures is not None and mbase is None:
        # (the shipped M-base is the simulated NAO's: a real NAO's D-base goes with its own)
        raise InputError(
            "--pictures: give --mbase, the M-base made from the same NAO's pictures "
            "(`fleetform vision mbase --pictures`)"
        )
    mb = load_mbase(mbase) if mbase else default_mbase()
    if pictures is not None:
        db = dbase_from_pictures(load_pictures(pictures), mb)
    else:
        with progress_bar() as bar:
            task = bar.add_task("D-base", total=mb.count)
            db = build_dbase(mb, progress=lambda i, n: bar.update(task, completed=i))
    save_dbase(db, output)
    typer.echo(f"{output}: {len(db.a)} coefficient pairs", err=quiet)
    typer.echo(table1(db), err=quiet)


def table1(db: object) -> str:
    """Our D-base's first rows beside the paper's Table 1 (a, b, theta): a row the D-base has no
    entry for (one of a coarser M-base, ``build_mbase(step_deg=10)``) says so, where the nearest
    entry's figures stood for it."""
    from fleetform.geometry import wrap_deg
    from fleetform.vision import DistanceModel

    assert isinstance(db, DistanceModel)
    lines = [
        "| theta | paper a | paper b | ours a | ours b | ours rmse (m) | n |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    main = ~db.side
    for a, b, t in PAPER_TABLE1:
        k = db.entry(float(t))  # (the nearest front entry)
        if not (main[k] and abs(wrap_deg(float(db.theta_deg[k]) - t)) <= 1e-3):
            lines.append(f"| {t} | {a:.4f} | {b:.4g} | no entry | | | |")
            continue
        lines.append(
            f"| {t} | {a:.4f} | {b:.4g} | {db.a[k]:.4f} | {db.b[k]:.4f} | {db.rmse_m[k]:.4f} |"
            f" {db.n[k]} |"
        )
    lines.append(
        f"| all {int(main.sum())} front | | | {db.a[main].mean():.4f} +- {db.a[main].std():.4f} |"
        f" {db.b[main].mean():.4f} +- {db.b[main].std():.4f} | {db.rmse_m[main].max():.4f} (max)"
        f" | {int(db.n[main].min())} (min) |"
    )
    return "\n".join(lines)
