"""``fleetform sim ...``: look into the simulated world.

``sim_app`` is the Typer group; other stages may add commands to it (``@sim_app.command(...)``)
before ``register`` is called.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from fleetform.errors import InputError

if TYPE_CHECKING:
    from fleetform.sim import Scene

sim_app = typer.Typer(
    help="The simulated NAO world: what a robot's camera sees, the scene from above.",
    no_args_is_help=True,
)


def register(app: typer.Typer) -> None:
    """Add the ``sim`` group to ``app``."""
    app.add_typer(sim_app, name="sim")


SceneOpt = Annotated[
    Path | None, typer.Option("--scene", help="Scene JSON file (robots, distractors, light).")
]
RobotsOpt = Annotated[
    int | None,
    typer.Option(
        "--robots", min=1, max=60, help="Make a random fleet of this many NAOs instead (1-60)."
    ),
]
SeedOpt = Annotated[
    int | None,
    typer.Option(
        "--seed",
        min=0,
        help="Seed of the random fleet and the noise (default 0; with --scene it replaces the "
        "scene's seed, by default the scene's).",
    ),
]
#: Most orange cubes ``--distractors`` places (100000 ran over a minute; 100 take a second).
MAX_DISTRACTORS = 100
DistractorsOpt = Annotated[
    int,
    typer.Option(
        "--distractors",
        min=0,
        max=MAX_DISTRACTORS,
        help=f"Orange distractors in a random fleet's room (0-{MAX_DISTRACTORS}).",
    ),
]
LightOpt = Annotated[
    float | None, typer.Option("--light", help="Light intensity (1.0 default lab light).")
]
NoiseOpt = Annotated[
    float | None, typer.Option("--noise", help="Camera pixel noise, grey levels (std dev).")
]
ResolutionOpt = Annotated[
    str | None, typer.Option("--resolution", help="Camera resolution: 320x240 or 640x480.")
]
SaveSceneOpt = Annotated[
    Path | None, typer.Option("--save-scene", help="Also write the scene used as JSON.")
]


def _scene(
    scene: Path | None,
    robots: int | None,
    seed: int | None,
    distractors: int,
    light: float | None,
    noise: float | None,
    resolution: str | None,
) -> Scene:
    from fleetform.sim import load_scene, random_scene

    if (scene is None) == (robots is None):
        raise InputError("give exactly one of --scene FILE or --robots N")
    if scene is not None and distractors:
        # (it would change nothing: a scene's distractors are its own)
        raise InputError(
            "--distractors is for a random fleet (--robots N); a scene's distractors are in its "
            "file ('distractors')"
        )
    if scene is not None:
        sc = load_scene(scene)
        if seed is not None:
            sc = sc.model_copy(update={"seed": seed})
        elif sc.seed is None:
            # fresh noise, from a seed of its own that the run records: the scene --save-scene
            # writes (and search's --json) then gives the same pictures again (it wrote null)
            import numpy as np

            sc = sc.model_copy(update={"seed": int(np.random.SeedSequence().generate_state(1)[0])})
    else:
        assert robots is not None
        sc = random_scene(robots, seed=seed or 0, n_distractors=distractors)
    changes = {
        k: v
        for k, v in (("light", light), ("noise", noise), ("resolution", resolution))
        if v is not None
    }
    if changes:
        sc = type(sc).model_validate({**sc.to_json(), **changes})
    return sc


def check_robot(robot: int | None, n: int, scene: Path | None = None) -> None:
    """InputError unless the scene (from the file ``scene``, when given) has robots and
    ``robot`` (when given) is one of them."""
    if n == 0:
        raise InputError(
            f"{scene}: the scene has no robots" if scene else "the scene has no robots"
        )
    if robot is not None and not 0 <= robot < n:
        raise InputError(f"--robot {robot}: the scene has robots 0..{n - 1}")


def _save_scene(sc: Scene, path: Path | None) -> None:
    if path is not None:
        from fleetform.sim import save_scene

        save_scene(sc, path)


def _wrote(what: str, scene: Path | None, quiet: bool) -> None:
    """Say what was written; on stderr when ``quiet``: the picture or the scene went to standard
    output (``-``), which then holds it alone."""
    from fleetform._io import is_stdout

    typer.echo(f"wrote {what}", err=quiet)
    if scene is not None and not is_stdout(scene):
        typer.echo(f"wrote {scene}", err=quiet)


@sim_app.command("view")
def view_cmd(
    out: Annotated[Path, typer.Option("-o", "--output", help="Picture to write (.png or .jpg).")],
    scene: SceneOpt = None,
    robots: RobotsOpt = None,
    seed: SeedOpt = None,
    robot: Annotated[int, typer.Option("--robot", help="Whose camera to look through.")] = 0,
    yaw: Annotated[
        float | None, typer.Option("--yaw", help="Head yaw, degrees, left positive.")
    ] = None,
    distractors: DistractorsOpt = 0,
    light: LightOpt = None,
    noise: NoiseOpt = None,
    resolution: ResolutionOpt = None,
    save_scene: SaveSceneOpt = None,
) -> None:
    """Save what one robot's forehead camera sees."""
    import cv2

    from fleetform._io import (
        check_not_an_input,
        check_one_on_stdout,
        check_outputs,
        picture_suffix,
        write_bytes_atomic,
    )
    from fleetform.sim import World

    sc = _scene(scene, robots, seed, distractors, light, noise, resolution)
    check_robot(robot, len(sc.robots), scene)
    encoding = picture_suffix(out)
    quiet = check_one_on_stdout(o=out, save_scene=save_scene)
    check_outputs(out, save_scene)
    for option, path in (("-o", out), ("--save-scene", save_scene)):
        check_not_an_input(option, path, scene)
    with World.from_scene(sc) as world:
        if yaw is not None:
            world.robots[robot].set_head_yaw(yaw, strict=True)
        img = world.robots[robot].capture()
        sc = world.to_scene().model_copy(update={"seed": sc.seed})
    ok, png = cv2.imencode(encoding, img)
    if not ok:  # pragma: no cover
        raise InputError(f"{out}: cannot encode the image")
    write_bytes_atomic(out, png.tobytes())
    _save_scene(sc, save_scene)
    _wrote(f"{out} ({img.shape[1]}x{img.shape[0]}, robot {robot})", save_scene, quiet)


@sim_app.command("scene")
def scene_cmd(
    out: Annotated[
        Path, typer.Option("-o", "--output", help="Figure to write (.png, .jpg, .pdf or .svg).")
    ],
    scene: SceneOpt = None,
    robots: RobotsOpt = None,
    seed: SeedOpt = None,
    distractors: DistractorsOpt = 0,
    full_room: Annotated[bool, typer.Option("--full-room", help="Show the whole room.")] = False,
    save_scene: SaveSceneOpt = None,
) -> None:
    """Draw the room and the robots from above."""
    import io

    from fleetform._io import (
        check_not_an_input,
        check_one_on_stdout,
        check_outputs,
        figure_format,
        write_bytes_atomic,
    )
    from fleetform.sim import plot_scene

    sc = _scene(scene, robots, seed, distractors, None, None, None)
    fmt = figure_format(out)
    quiet = check_one_on_stdout(o=out, save_scene=save_scene)
    check_outputs(out, save_scene)
    for option, path in (("-o", out), ("--save-scene", save_scene)):
        check_not_an_input(option, path, scene)
    fig = plot_scene(sc, full_room=full_room)
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt)
    write_bytes_atomic(out, buf.getvalue())
    _save_scene(sc, save_scene)
    _wrote(f"{out} ({len(sc.robots)} robots)", save_scene, quiet)


#: Seconds ``sim serve`` waits for libqi to close before it leaves without it.
_CLOSE_WAIT_S = 10.0


def _leave_unclosed() -> None:
    """``sim serve``'s way out when libqi does not close in time: say so, exit code 0 (the
    server was asked to stop, and it has)."""
    import os

    sys.stderr.write(
        f"fleetform: warning: the virtual NAOs did not close within {_CLOSE_WAIT_S:g} s "
        "(a call still in flight?); stopped without waiting\n"
    )
    sys.stderr.flush()
    sys.stdout.flush()
    os._exit(0)


@sim_app.command("serve")
def serve_cmd(
    scene: SceneOpt = None,
    robots: RobotsOpt = None,
    seed: SeedOpt = None,
    distractors: DistractorsOpt = 0,
    host: Annotated[
        str, typer.Option("--host", help="Address to listen on (loopback by default).")
    ] = "127.0.0.1",
    base_port: Annotated[
        int,
        typer.Option(
            "--base-port",
            min=0,
            max=65535,
            help="Robot k listens on base-port + k (0: free ports).",
        ),
    ] = 9559,
    seconds: Annotated[
        float | None,
        typer.Option("--seconds", min=0.0, help="Stop by itself after this long (default: never)."),
    ] = None,
    save_scene: SaveSceneOpt = None,
    die_after_moves: Annotated[
        int | None,
        typer.Option(
            "--die-after-moves",
            min=1,
            help="For tests: exit abruptly, as if killed, on the fleet's K-th moveTo.",
        ),
    ] = None,
) -> None:
    """Serve every simulated NAO as its own NAOqi endpoint (virtual NAOs), until Ctrl-C or SIGTERM (exit code 0).

    Robot k answers on tcp://HOST:BASE_PORT+k with ALMotion, ALVideoDevice, ALMemory, ALRobotPosture, ALSystem and ALBattery, as a real NAO on port 9559 does; point `fleetform mission --naoqi` or `fleetform nao check` at them.

    As for `mission --scene`, a scene's robots must all face one way (within 1 degree) and start at least 0.4 m apart (closer, a NAO's camera does not recognise a NAO); another scene is refused.
    """
    import math
    import signal
    import threading
    import time

    from fleetform._io import check_not_an_input, check_one_on_stdout
    from fleetform.experiments import check_one_heading
    from fleetform.sim import World
    from fleetform.sim._serve import check_host, serve_world

    check_host(host)  # (before the world is built)
    check_not_an_input("--save-scene", save_scene, scene)  # (it rewrote its own --scene)
    sc = _scene(scene, robots, seed, distractors, None, None, None)
    check_robot(None, len(sc.robots), scene)  # (it served 0 virtual NAOs until stopped)
    check_one_heading(sc, scene)  # as `mission --scene`: the fleet's missions assume it
    quiet = check_one_on_stdout(save_scene=save_scene)
    done = threading.Event()
    signalled: list[int] = []

    def stop(signum: int, _frame: object) -> None:
        signalled.append(signum)
        done.set()

    old = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    watchdog: threading.Timer | None = None
    try:
        with (
            World.from_scene(sc) as world,
            serve_world(
                world, host=host, base_port=base_port, die_after_moves=die_after_moves
            ) as srv,
        ):
            _save_scene(sc, save_scene)
            # with --save-scene -, standard output holds the scene alone
            for k, url in enumerate(srv.urls):
                typer.echo(f"robot {k}: {url}", err=quiet)
            typer.echo(f"serving {len(srv.urls)} virtual NAOs; Ctrl-C to stop", err=True)
            sys.stdout.flush()
            # in short waits: a signal handed to one of libqi's threads only sets Python's
            # flag, which the main thread sees between waits, not inside a long one
            until = math.inf if seconds is None else time.monotonic() + seconds
            while not done.wait(timeout=min(0.1, max(0.0, until - time.monotonic()))):
                if time.monotonic() >= until:
                    break
            # closing waits for libqi (its sessions, the calls in flight): once in CI it did
            # not return within 30 s of a Ctrl-C; the world's state is all in memory, so after
            # a bounded wait the process leaves without it
            watchdog = threading.Timer(_CLOSE_WAIT_S, _leave_unclosed)
            watchdog.daemon = True
            watchdog.start()
    finally:
        if watchdog is not None:  # closed in time (or an error on the way: it is raised)
            watchdog.cancel()
        for sig, handler in old.items():
            signal.signal(sig, handler)
    typer.echo("stopped", err=True)
    if not srv.released or signalled:
        # libqi still holds some of the services (a call that never returned), or, after a
        # signal, may still run a thread of its own: such a thread aborts the process as Python
        # finalizes (see VirtualNaos.close; seen once in CI, under load). Everything is
        # closed and written: leave without finalizing.
        import os

        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
