"""`rig`: run the paper's test plans against the simulated stage or a real one.

    rig run fig11 --controller smc,smc-ft        # against the simulated stage
    rig run random --station bench.toml          # against real hardware
    rig resume runs/20261212-101500-fig11        # finish an interrupted run
    rig report runs/...                          # rebuild summary.json and report.md
    rig compare runs/A runs/B [--pair smc=smc-ft] # did B's accuracy change from A's?
    rig view runs/...                            # open the Rerun recording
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

from . import compare, runner
from .connection import StageDied
from .junit import compare_junit, run_junit, stopped_junit, write_junit
from .recording import view as view_recording
from .report import verdict_line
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
    mode, _, url = rerun.replace("=", " ", 1).partition(" ")
    if mode not in ("save", "spawn", "serve", "connect", "off"):
        raise typer.BadParameter("--rerun is save, spawn, serve, connect URL or off")
    if mode == "connect" and not url:
        raise typer.BadParameter("--rerun connect needs a URL: --rerun 'connect rerun+http://host:9876/proxy'")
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
    colour = "green" if summary["verdict"] == "pass" else "red"
    console.print(f"[{colour}]{verdict_line(summary)}[/]; stage time {summary['stage_time_s']:.1f} s, "
                  f"wall {summary['wall_time_s']:.1f} s -> {directory}/report.html")
    return summary


def _check_junit(junit: Path | None) -> None:
    if junit is not None and not junit.parent.is_dir():
        console.print(f"[red]--junit {junit}: no directory {junit.parent}[/]")
        raise typer.Exit(2)


def _run_and_finish(call, directory: Path, spec: runner.RunSpec, junit: Path | None) -> None:
    """Run; JUnit if asked (also when the run stops early); exit 0 when every spec limit holds,
    else 1 (the paper verdict is information, it does not change the exit code)."""
    try:
        summary = _execute(call, directory)
    except typer.Exit as stop:
        if junit is not None:
            write_junit(stopped_junit(spec.plan, spec.controllers, stop.exit_code, directory), junit)
        raise
    if junit is not None:
        write_junit(run_junit(summary, spec.controllers), junit)
    raise typer.Exit(0 if summary["verdict"] == "pass" else 1)


@app.command("run")
def run_command(
    plan: str = typer.Argument(..., help=f"one of: {', '.join(PLANS)}"),
    controller: str = typer.Option("smc-ft", help="pid, smc, smc-ft, or a comma list: the plan runs once per controller"),
    seed: int = typer.Option(0, help="seed of the simulated stage and of random targets"),
    out: Optional[Path] = typer.Option(None, help="run directory (default runs/<time>-<plan>/)"),
    station: Optional[Path] = typer.Option(None, help="station.toml of a real stage (default: the simulated one)"),
    rerun: str = typer.Option("save", help="save | spawn | serve | 'connect URL' | off"),
    option: list[str] = typer.Option([], "--option", "-o", help="plan option KEY=VALUE, e.g. -o count=100"),
    max_multiple: Optional[int] = typer.Option(None, help="fig11: run k = 1..K only"),
    count: Optional[int] = typer.Option(None, help="random: number of targets"),
    plant_sim_arg: list[str] = typer.Option([], help="extra plant-sim option for the simulated stage, e.g. --plant-sim-arg=--drop-rate=0.01"),
    junit: Optional[Path] = typer.Option(None, help="also write the verdicts as JUnit XML to this file"),
):
    """Run PLAN once per controller and write its results, summary, report, CAN trace and Rerun recording."""
    if plan not in PLANS:
        raise typer.BadParameter(f"no plan {plan!r}; plans: {', '.join(PLANS)}")
    controllers = [c.strip() for c in controller.split(",") if c.strip()]
    for c in controllers:
        if c not in CONTROLLERS:
            raise typer.BadParameter(f"controller {c!r} is not one of {', '.join(CONTROLLERS)}")
    _check_junit(junit)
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
    _run_and_finish(lambda progress: runner.run(spec, where, directory, mode, url, progress), directory, spec, junit)


@app.command("resume")
def resume_command(
    directory: Path = typer.Argument(..., help="the run directory to finish"),
    station: Optional[Path] = typer.Option(None, help="station.toml, for a run on a real stage"),
    rerun: str = typer.Option("save", help="save | spawn | serve | 'connect URL' | off"),
    junit: Optional[Path] = typer.Option(None, help="also write the verdicts as JUnit XML to this file"),
):
    """Finish an interrupted run: finished targets are kept, the rest are run."""
    _check_junit(junit)
    mode, url = _rerun_mode(rerun)
    try:
        spec = runner.RunSpec.load(directory)
        where = Station.load(station) if station else Station(simulator_args=tuple(spec.station.get("simulator_args", ())))
    except (runner.RunError, StationError) as err:
        console.print(f"[red]{err}[/]")
        raise typer.Exit(2)
    _run_and_finish(lambda progress: runner.run(spec, where, directory, mode, url, progress), directory, spec, junit)


@app.command("report")
def report_command(directory: Path = typer.Argument(..., help="a run directory")):
    """Rebuild summary.json, report.md and report.html from what the run directory holds."""
    try:
        summary = runner.summarize(directory, runner.RunSpec.load(directory))
    except runner.RunError as err:
        console.print(f"[red]{err}[/]")
        raise typer.Exit(2)
    sys.stdout.write((Path(directory) / "report.md").read_text())
    raise typer.Exit(0 if summary["verdict"] == "pass" else 1)


@app.command("compare")
def compare_command(
    runs: list[Path] = typer.Argument(..., help="run directories; per plan the first is the baseline A"),
    pair: list[str] = typer.Option([], help="A_CONTROLLER=B_CONTROLLER, e.g. smc=smc-ft (default: same names)"),
    alpha: float = typer.Option(compare.ALPHA, help="significance level of the tests"),
    out: Optional[Path] = typer.Option(None, help="write compare.md, compare.html and compare.png to this directory"),
    junit: Optional[Path] = typer.Option(None, help="also write the comparisons as JUnit XML to this file"),
):
    """Compare runs target by target: exit 1 if any accuracy regressed, 2 on bad input, else 0."""
    _check_junit(junit)
    try:
        found = compare.compare_runs(runs, compare.parse_pairs(pair), alpha)
    except compare.CompareError as err:
        console.print(f"[red]{err}[/]")
        raise typer.Exit(2)
    Console(width=None if sys.stdout.isatty() else 200).print(compare.rich_table(found, alpha))
    try:
        for path in compare.write_files(found, out, alpha) if out else []:
            console.print(f"wrote {path}")
        if junit is not None:
            write_junit(compare_junit(found), junit)
    except OSError as err:
        console.print(f"[red]cannot write the comparison: {err}[/]")
        raise typer.Exit(2)
    raise typer.Exit(1 if compare.any_regression(found) else 0)


@app.command("view")
def view_command(directory: Path = typer.Argument(..., help="a run directory")):
    """Open the run's Rerun recording in the viewer."""
    try:
        view_recording(directory)
    except FileNotFoundError as err:
        console.print(f"[red]{err}[/]")
        raise typer.Exit(2)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
