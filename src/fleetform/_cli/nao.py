"""``fleetform nao check URL``: first contact with a NAO (or a virtual one) before a mission."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import typer

nao_app = typer.Typer(help="Real NAOs over NAOqi.", no_args_is_help=True)


def register(app: typer.Typer) -> None:
    """Add the ``nao`` group to ``app``."""
    app.add_typer(nao_app, name="nao")


@nao_app.command("check")
def check_cmd(
    url: Annotated[str, typer.Argument(help="tcp://HOST:PORT or a host name (port 9559).")],
    out: Annotated[
        Path, typer.Option("-o", "--output", help="Where to save the picture (.png or .jpg).")
    ] = Path("nao-check.png"),
    timeout: Annotated[
        float, typer.Option("--timeout", min=0.1, max=3600.0, help="Seconds every call may take.")
    ] = 5.0,
) -> None:
    """Connect, print the robot's name, NAOqi version and battery, read its inertial yaw, take a picture and save it, turn the head by +-10 degrees and back; say what failed.

    Exit 0 when all worked (name, version and battery count only where the robot offers them), 1 otherwise, 2 for bad input or without the naoqi extra.
    """
    import cv2

    from fleetform._io import (
        check_one_on_stdout,
        check_writable,
        picture_suffix,
        write_bytes_atomic,
    )
    from fleetform.errors import FleetformError, InputError
    from fleetform.naoqi import NaoqiRobot, normalize_url
    from fleetform.naoqi._robot import IMU_YAW_KEY, _quiet_qi
    from fleetform.robot import check_head_yaw

    target = normalize_url(url)
    _quiet_qi()  # a missing extra is a setup error (exit 2), as for `mission --naoqi`, not a robot's
    encoding = picture_suffix(out)  # as `sim view`: PNG or JPEG as the name says, else refused
    quiet = check_one_on_stdout(o=out)  # -o -: the picture alone on stdout, the lines on stderr
    check_writable(out)
    failed: list[str] = []

    def line(step: str, ok: bool, text: str) -> None:
        mark = "ok" if ok else "FAILED"
        typer.echo(f"{step:>10}: {mark:6} {text}", err=quiet)
        if not ok:
            failed.append(step)

    if not math.isfinite(timeout):  # (typer's range lets NaN through; it read as a failed connect)
        raise InputError(f"--timeout {timeout}: must be a finite number of seconds")
    try:
        robot = NaoqiRobot(
            target, timeout_s=timeout, stand=False, services=("ALMotion", "ALVideoDevice")
        )
    except InputError:
        raise  # bad input (exit 2), not a robot that failed
    except FleetformError as exc:
        line("connect", False, str(exc))
        raise typer.Exit(1) from None
    line("connect", True, target)
    try:
        for step, service, method in (
            ("name", "ALSystem", "robotName"),
            ("version", "ALSystem", "systemVersion"),
            ("battery", "ALBattery", "getBatteryCharge"),
        ):
            try:
                value: Any = robot._call(service, method)
                line(step, True, f"{value}{' %' if step == 'battery' else ''}")
            except FleetformError as exc:
                if "Cannot find service" in str(exc):
                    typer.echo(f"{step:>10}: -      this NAOqi offers no {service}", err=quiet)
                else:
                    line(step, False, str(exc))
        try:
            yaw = robot._call("ALMemory", "getData", IMU_YAW_KEY)
            line("inertial", True, f"yaw {float(yaw):+.3f} rad ({IMU_YAW_KEY})")
        except (FleetformError, TypeError, ValueError) as exc:
            line("inertial", False, f"{exc} (the mission needs the inertial yaw)")
        try:
            img = robot.capture()
            ok, encoded = cv2.imencode(encoding, img)
            if not ok:  # pragma: no cover
                raise FleetformError("cannot encode the picture")
            write_bytes_atomic(out, encoded.tobytes())
            line("picture", True, f"{img.shape[1]}x{img.shape[0]}, saved to {out}")
        except FleetformError as exc:
            line("picture", False, str(exc))
        try:
            robot._call("ALMotion", "setStiffnesses", "Head", 1.0)
            start = robot.head_yaw
            up, down = (check_head_yaw(start + d, strict=False) for d in (10.0, -10.0))
            for target_yaw in (up, down, start):
                robot.set_head_yaw(target_yaw)
            line("head", True, f"turned to {up:+.0f}, {down:+.0f} and back to {start:+.0f} deg")
        except FleetformError as exc:
            line("head", False, str(exc))
        finally:
            try:
                robot._call("ALMotion", "setStiffnesses", "Head", 0.0)
            except FleetformError:
                pass
    finally:
        robot.close()
    if failed:
        typer.echo(f"failed: {', '.join(failed)}", err=True)
        raise typer.Exit(1)
    typer.echo("all checks passed: ready for `fleetform mission --naoqi ...`", err=quiet)
