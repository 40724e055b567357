"""`rig`: run the paper's test plans against the simulated stage or a real one.

    rig run fig11 --controller smc,smc-ft        # against the simulated stage
    rig run random --station bench.toml          # against real hardware
    rig resume runs/20261212-101500-fig11        # finish an interrupted run
    rig report runs/...                          # rebuild summary.json and report.md
    rig view runs/...                            # open the Rerun recording (--web: in a browser)
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from drivers import StageError
from test_plans import PLANS

from . import runner
from .connection import StageDied
from .recording import NoDisplay
from .recording import view as view_recording
from .simulator import SimulatorError
from .station import Station, StationError
from .telemetry_tap import TelemetryTimeout

app = typer.Typer(add_completion=False, no_args_is_help=True, help=__doc__.splitlines()[0])
console = Console(stderr=True)
CONTROLLERS = ("pid", "smc", "smc-ft")
EXIT_INTERRUPTED, EXIT_STAGE = 130, 3


def _parse_options(pairs: list[str]) -> dict:
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep:
            raise typer.BadParameter(f"--option takes KEY=VALUE, not {pair!r}")
        try:
            out[key.replace("-", "_")] = int(value) if value.lstrip("-").isdigit() else float(value)
        except ValueError:
            out[key.replace("-", "_")] = value
    return out


def _rerun_mode(rerun: str) -> tuple[str, str | None]:
    """save | spawn | serve[=HOST[:PORT]] | connect=URL | off; the second part is the
    address to serve on (127.0.0.1:9876 unless given) or the viewer's URL."""
    mode, _, url = rerun.replace("=", " ", 1).partition(" ")
    url = url.strip()
    if mode not in ("save", "spawn", "serve", "connect", "off"):
        raise typer.BadParameter("--rerun is save, spawn, serve[=HOST[:PORT]], connect=URL or off")
    if mode == "connect" and not url:
        raise typer.BadParameter("--rerun connect needs a URL: --rerun connect=rerun+http://host:9876/proxy")
    host, _, port = url.partition(":")
    if mode == "serve" and url and (not host or (port and not port.isdigit())):
        raise typer.BadParameter(f"--rerun serve takes HOST or HOST:PORT (e.g. serve=0.0.0.0:9876), not {url!r}")
    if mode not in ("serve", "connect") and url:
        raise typer.BadParameter(f"--rerun {mode} takes no address")
    return mode, url or None


def _execute(call, directory: Path) -> dict:
    """Run with a progress bar; turn the ways a run can end badly into clear messages."""
    columns = (TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn())
    try:
        with Progress(*columns, console=console, transient=False) as bar:
            task = bar.add_task(directory.name, total=None)
            summary = call(lambda done, total: bar.update(task, completed=done, total=total))
    except KeyboardInterrupt:
        console.print(f"[yellow]interrupted: the stage was stopped; what finished is in {directory}.[/]\n"
                      f"continue with: rig resume {directory}")
        raise typer.Exit(EXIT_INTERRUPTED)
    except StageDied as err:
        console.print(f"[red]the stage died: {err}.[/] Finished targets are in {directory}/results.csv; "
                      f"continue with: rig resume {directory}")
        raise typer.Exit(EXIT_STAGE)
    except (StageError, SimulatorError, TelemetryTimeout, StationError, runner.RunError) as err:
        console.print(f"[red]{type(err).__name__}: {err}[/]\nFinished targets are in {directory}; "
                      f"continue with: rig resume {directory}")
        raise typer.Exit(EXIT_STAGE)
    verdict = summary["verdict"]
    colour = "green" if verdict == "pass" else "red"
    console.print(f"[{colour}]{summary['plan']}: {verdict}[/] "
                  f"({', '.join(f'{c} {v}' for c, v in summary['verdicts'].items())}); "
                  f"stage time {summary['stage_time_s']:.1f} s, wall {summary['wall_time_s']:.1f} s -> {directory}/report.md")
    return summary


@app.command("run")
def run_command(
    plan: str = typer.Argument(..., help=f"one of: {', '.join(PLANS)}"),
    controller: str = typer.Option("smc-ft", help="pid, smc, smc-ft, or a comma list: the plan runs once per controller"),
    seed: int = typer.Option(0, help="seed of the simulated stage and of random targets"),
    out: Optional[Path] = typer.Option(None, help="run directory (default runs/<time>-<plan>/)"),
    station: Optional[Path] = typer.Option(None, help="station.toml of a real stage (default: the simulated one)"),
    rerun: str = typer.Option("save", help="save | spawn | serve[=HOST[:PORT]] (127.0.0.1:9876 by default) | connect=URL | off"),
    option: list[str] = typer.Option([], "--option", "-o", help="plan option KEY=VALUE, e.g. -o count=100"),
    max_multiple: Optional[int] = typer.Option(None, help="fig11: run k = 1..K only"),
    count: Optional[int] = typer.Option(None, help="random: number of targets"),
    plant_sim_arg: list[str] = typer.Option([], help="extra plant-sim option for the simulated stage, e.g. --plant-sim-arg=--drop-rate=0.01"),
):
    """Run PLAN once per controller and write its results, summary, report, CAN trace and Rerun recording."""
    if plan not in PLANS:
        raise typer.BadParameter(f"no plan {plan!r}; plans: {', '.join(PLANS)}")
    controllers = [c.strip() for c in controller.split(",") if c.strip()]
    for c in controllers:
        if c not in CONTROLLERS:
            raise typer.BadParameter(f"controller {c!r} is not one of {', '.join(CONTROLLERS)}")
    given = _parse_options(option)
    if max_multiple is not None:
        given["max_multiple"] = max_multiple
    if count is not None:
        given["count"] = count
    try:
        options = runner.plan_options(plan, given)
        where = Station.load(station) if station else Station(simulator_args=tuple(plant_sim_arg))
    except (runner.RunError, StationError) as err:
        console.print(f"[red]{err}[/]")
        raise typer.Exit(2)
    mode, url = _rerun_mode(rerun)
    directory = out or runner.new_run_directory(Path("runs"), plan)
    if (directory / "run.json").exists():
        console.print(f"[red]{directory} already holds a run: continue it with `rig resume {directory}` or choose another --out[/]")
        raise typer.Exit(2)
    spec = runner.RunSpec(plan=plan, controllers=controllers, seed=seed, options=options,
                          station=where.describe() | {"simulator_args": list(where.simulator_args)})
    summary = _execute(lambda progress: runner.run(spec, where, directory, mode, url, progress), directory)
    raise typer.Exit(0 if summary["verdict"] == "pass" else 1)


@app.command("resume")
def resume_command(
    directory: Path = typer.Argument(..., help="the run directory to finish"),
    station: Optional[Path] = typer.Option(None, help="station.toml, for a run on a real stage"),
    rerun: str = typer.Option("save", help="save | spawn | serve[=HOST[:PORT]] (127.0.0.1:9876 by default) | connect=URL | off"),
):
    """Finish an interrupted run: finished targets are kept, the rest are run."""
    mode, url = _rerun_mode(rerun)
    try:
        spec = runner.RunSpec.load(directory)
        where = Station.load(station) if station else Station(simulator_args=tuple(spec.station.get("simulator_args", ())))
    except (runner.RunError, StationError) as err:
        console.print(f"[red]{err}[/]")
        raise typer.Exit(2)
    summary = _execute(lambda progress: runner.run(spec, where, directory, mode, url, progress), directory)
    raise typer.Exit(0 if summary["verdict"] == "pass" else 1)


@app.command("report")
def report_command(directory: Path = typer.Argument(..., help="a run directory")):
    """Rebuild summary.json and report.md from what the run directory holds."""
    try:
        summary = runner.summarize(directory, runner.RunSpec.load(directory))
    except runner.RunError as err:
        console.print(f"[red]{err}[/]")
        raise typer.Exit(2)
    sys.stdout.write((Path(directory) / "report.md").read_text())
    raise typer.Exit(0 if summary["verdict"] == "pass" else 1)


@app.command("view")
def view_command(
    directory: Path = typer.Argument(..., help="a run directory"),
    web: bool = typer.Option(False, "--web", help="serve Rerun's web viewer on 127.0.0.1 and print its URL; "
                                                  "runs until Ctrl-C (for a machine without a display)"),
    port: int = typer.Option(9090, help="--web: the web viewer's HTTP port"),
    grpc_port: int = typer.Option(9877, help="--web: the port of the gRPC server the web viewer reads from"),
):
    """Open the run's Rerun recording in the viewer (exit 2: no recording, or no display without --web)."""
    try:
        code = view_recording(directory, web=web, web_port=port, grpc_port=grpc_port)
    except (FileNotFoundError, NoDisplay) as err:
        console.print(f"[red]{err}[/]", soft_wrap=True)
        raise typer.Exit(2)
    except OSError as err:  # no viewer executable
        console.print(f"[red]cannot start the Rerun viewer: {err}[/]", soft_wrap=True)
        raise typer.Exit(3)
    raise typer.Exit(0 if code in (0, -2, 130) else 3)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
