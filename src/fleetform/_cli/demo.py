"""``fleetform demo``: the main job on any machine, no robot, display or network needed."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    """Add ``demo`` to ``app``."""

    @app.command("demo")
    def demo_cmd(
        out: Path = typer.Option(Path("fleetform-demo"), "--out", help="Output folder."),
        robots: int = typer.Option(15, "--robots", min=1, help="Fleet size."),
        seed: int = typer.Option(0, "--seed", help="Seed of the random fleet."),
    ) -> None:
        """Plan a random fleet into a pyramid; write plan.json and plan.png; print a summary."""
        from fleetform._cli.plan import save_figure, summary_lines
        from fleetform._io import atomic_dir, write_json_atomic
        from fleetform.geometry import random_fleet
        from fleetform.plan import plan_formation, plan_to_json, plot_plan

        positions = random_fleet(robots, rng=seed)
        plan = plan_formation(positions)
        with atomic_dir(out) as tmp:
            write_json_atomic(tmp / "plan.json", plan_to_json(plan))
            save_figure(
                plot_plan(plan, title=f"fleetform demo: {robots} robots, seed {seed}"),
                tmp / "plan.png",
            )
        typer.echo(f"fleetform demo: a random fleet of {robots} robots (seed {seed}) -> pyramid")
        for line in summary_lines(plan):
            typer.echo(f"  {line}")
        typer.echo(f"wrote {out / 'plan.json'} and {out / 'plan.png'}")
        typer.echo("where to go next:")
        typer.echo(
            "  fleetform montecarlo --paper --out mc        the paper's Monte-Carlo study (Fig. 15)"
        )
        typer.echo("  fleetform obstacles --robots 8 --obstacles 7 --out obs   Fig. 17")
        typer.echo(
            "  fleetform sim view --robots 3 --seed 1 --robot 0 -o frame.png   a NAO's camera"
        )
        typer.echo("  fleetform --help                             every stage")
