"""`rig`: run the paper's test plans against the simulated stage or a real one.

    rig run fig11 --controller smc,smc-ft        # against the simulated stage
    rig run random --station bench.toml          # against real hardware
    rig run random -o count=100                  # a plan's options: `rig plans` lists them
    rig resume runs/20261212-101500-fig11        # finish an interrupted run
    rig report runs/...                          # rebuild summary.json and report.md
    rig compare runs/A runs/B [--pair smc=smc-ft] # did B's accuracy change from A's?
    rig view runs/...                            # open the Rerun recording (--web: in a browser)

Exit codes: 0 pass, 1 fail, 2 bad usage (one line says what), 3 the station or stage failed or
died, 4 no verdict (`rig report` of a run that is incomplete or was aborted), 130 interrupted
(Ctrl-C or SIGTERM: the stage is stopped first).
"""

from __future__ import annotations

if __name__ == "__main__":  # `python -m rig.cli`: signals handled during the imports too, as by rig.entry
    from rig.entry import handle_signals_until_started

    _START_UP_SIGINT = handle_signals_until_started()

import dataclasses
import errno
import functools
import os
import signal
import socket
import sys
from pathlib import Path
from types import ModuleType
from typing import Optional

import typer
from rich.console import Console
from rich.markup import escape as escape_markup
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from drivers import StageError
from test_plans import OptionError, installed_plans, plan_names
from test_plans.options import COMMON, GAINS, gains

from . import compare, runner
from .errors import (EXIT_STAGE, EXIT_USAGE, BadInput, BeyondTravel, RigError, RunDirectoryError, SettingRefused, StageDied, StationError,
                     failed_write)
from .rerun_address import check_can_serve, check_connect_url, serve_address
from .junit import check_target as check_junit_target, compare_junit, run_junit, stopped_junit, write_junit
from .report import printable, render, run_info, stage_time, telemetry_losses, unchecked_rows, verdict_line
from .results import RunFolderLock
from .simulator import params_inlined, plant_sim_refuses
from .station import Station

click_exceptions: ModuleType  # typer's click or click itself, whichever this typer raises
try:  # typer >= 0.20 carries its own copy of click
    from typer._click import exceptions as click_exceptions
except ImportError:
    from click import exceptions as click_exceptions

app = typer.Typer(add_completion=False, no_args_is_help=True, help=__doc__.splitlines()[0])
console = Console(stderr=True, soft_wrap=True)  # a message is one line, whatever the terminal width
EXIT_PASS, EXIT_FAIL, EXIT_NO_VERDICT, EXIT_INTERRUPTED = 0, 1, 4, 130  # EXIT_USAGE 2, EXIT_STAGE 3: rig.errors
OUTCOME_EXIT = {"pass": EXIT_PASS, "fail": EXIT_FAIL, "incomplete": EXIT_NO_VERDICT, "aborted": EXIT_NO_VERDICT}
BAD_INPUT = (OptionError, BadInput)  # exit 2 and one line (a plan's options are checked in test_plans)


def escape(text) -> str:
    """Text for the console: Rich's markup escaped, control characters shown as escapes (rig.report.printable)."""
    return escape_markup(printable(text))


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled like Ctrl-C: the stage is stopped, what finished is kept."""


def _usage(message: str) -> typer.Exit:
    console.print(f"[red]rig: {escape(message)}[/]", highlight=False, soft_wrap=True)  # one line, unwrapped
    return typer.Exit(EXIT_USAGE)


def option_pairs(pairs: list[str]) -> dict[str, str]:
    """-o KEY=VALUE ... -> {key: "value"}; the plan's option types parse the values."""
    out: dict[str, str] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise OptionError(f"-o takes KEY=VALUE, not {pair!r}")
        name = key.strip().replace("-", "_")
        if name in out and out[name] != value:  # which one was meant?
            raise OptionError(f"-o {name} is given twice ({out[name]!r} and {value!r}): give it once")
        out[name] = value
    return out


def _rerun_mode(rerun: str) -> tuple[str, str | None]:
    """save | spawn | serve[=HOST[:PORT]] | connect=URL | off; the second part is the
    address to serve on (127.0.0.1:9876 unless given) or the viewer's URL. Checked before
    anything is created: the address's syntax, its port (1..65535) and, for serve, that the
    port can be listened on here."""
    mode, _, url = rerun.replace("=", " ", 1).partition(" ")
    url = url.strip()
    if mode not in ("save", "spawn", "serve", "connect", "off"):
        raise OptionError("--rerun is save, spawn, serve[=HOST[:PORT]], connect=URL or off")
    if mode == "connect" and not url:
        raise OptionError("--rerun connect needs a URL: --rerun connect=rerun+http://host:9876/proxy")
    if mode not in ("serve", "connect") and url:
        raise OptionError(f"--rerun {mode} takes no address")
    try:
        if mode == "serve":
            host, port = serve_address(url)
            check_can_serve(host, port)
        elif mode == "connect":
            check_connect_url(url)
    except ValueError as err:
        raise OptionError(str(err)) from None
    return mode, url or None


def _exists(path: Path, what: str) -> bool:
    """Whether `path` exists; a path the system cannot even look at (a name too long, a loop of
    links) is bad usage, one line naming the argument (`what`, e.g. "--out"), not the machine's exit 3."""
    try:
        exists = path.exists()
    except OSError as err:
        raise RunDirectoryError(f"{what} {path}: {err.strerror or err}") from None
    if not exists and any(ord(c) < 32 or ord(c) == 127 for c in str(path)):  # a name the rig is to make
        raise OptionError(f"{what} {str(path)!r}: a name with a control character (a line break, a tab) "
                          "would split every line that names it")
    return exists


def _execute(call, directory: Path, discard: bool = False, remove_folder: bool = False) -> dict:
    """Run with a progress bar; turn the ways a run can end badly into clear messages.
    `discard`: a new run whose station cannot be reached leaves nothing behind (nor the folder,
    with `remove_folder`)."""
    columns = (TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn())
    bar = Progress(*columns, console=console, transient=False)
    task = bar.add_task(directory.name, total=None)

    def progress(done: int, total: int) -> None:
        bar.start()  # at the first step, so a run that cannot start prints only why
        bar.update(task, completed=done, total=total)

    try:
        try:
            summary = call(progress)
        finally:
            if bar.live.is_started:
                bar.stop()
    except KeyboardInterrupt as err:
        how = "terminated (SIGTERM)" if isinstance(err, Terminated) else "interrupted"
        console.print(f"[yellow]{how}: the stage was stopped; what finished is in {escape(str(directory))}.[/]\n"
                      f"continue with: rig resume {escape(str(directory))}")
        raise typer.Exit(EXIT_INTERRUPTED)
    except runner.NOTHING_MEASURED as err:  # nothing was measured: no resume to advise
        if discard and runner.discard_unused(directory, remove_folder):
            kept = ""
        elif isinstance(err, SettingRefused):  # a resume would send the same setting again
            kept = f"; {directory} is kept, but a resume would send the same setting"
        elif isinstance(err, BeyondTravel):
            kept = f"; {directory} is kept, but a resume would meet the same target"
        elif isinstance(err, StationError):
            kept = f"; {directory} is kept, but a resume on this station would meet the same"
        else:
            kept = f"; {directory} is kept: continue with rig resume {directory}"
        console.print(f"[red]rig: {escape(str(err))}{escape(kept)}[/]", highlight=False, soft_wrap=True)
        raise typer.Exit(err.exit_code)
    except BAD_INPUT as err:
        raise _usage(str(err))
    except StageDied as err:
        console.print(f"[red]the stage died: {escape(str(err))}.[/] Finished targets are in {escape(str(directory))}/results.csv; "
                      f"continue with: rig resume {escape(str(directory))}")
        raise typer.Exit(err.exit_code)
    except (RigError, StageError, OSError) as err:  # the drivers' errors are the stage's: exit 3
        if (written := failed_write(err)) is not None:
            console.print(f"[red]rig: {escape(str(directory))}: a file could not be written: "
                          f"{escape(written.strerror or str(written))}.[/] What was written before is kept; "
                          f"{_once_fixed(written)}, continue with: rig resume {escape(str(directory))}", highlight=False, soft_wrap=True)
            raise typer.Exit(EXIT_STAGE)
        console.print(f"[red]{type(err).__name__}: {escape(str(err))}.[/] Finished targets are in {escape(str(directory))}; "
                      f"continue with: rig resume {escape(str(directory))}")
        raise typer.Exit(getattr(err, "exit_code", EXIT_STAGE))
    colour = "green" if summary["outcome"] == "pass" else "red"
    for caution in (telemetry_losses(summary), unchecked_rows(summary)):
        if caution:
            console.print(f"[yellow]{escape(caution)}[/]", highlight=False, soft_wrap=True)
    console.print(f"[{colour}]{escape(verdict_line(summary))}[/]; {stage_time(summary)}, "
                  f"wall {summary['wall_time_s']:.1f} s -> {escape(str(directory))}/report.html")
    return summary


def _check_junit(junit: Path | None, run_folders=(), also=()) -> None:
    """Before anything runs: a JUnit file that cannot be written would end a finished run in an error,
    and one that is a file the rig keeps (results.csv of a run folder, ...) would ruin it."""
    if junit is None:
        return
    _exists(junit, "--junit")
    if not junit.parent.is_dir():
        raise OptionError(f"--junit {junit}: no directory {junit.parent}")
    if junit.is_dir():
        raise OptionError(f"--junit {junit} is a folder: give the XML file's name, e.g. --junit {junit / 'junit.xml'}")
    if not os.access(junit if junit.exists() else junit.parent, os.W_OK):
        raise OptionError(f"--junit {junit}: cannot write there")
    check_junit_target(junit, run_folders, also)


def _run_and_finish(call, directory: Path, spec: runner.RunSpec, junit: Path | None, **kwargs) -> None:
    """Run; JUnit if asked (also when the run stops early); exit by the outcome, which follows
    the spec verdict (the paper verdict is information, it does not change the exit code)."""
    try:
        summary = _execute(call, directory, **kwargs)
    except typer.Exit as stop:
        if junit is not None:
            write_junit(stopped_junit(spec.plan, spec.controllers, stop.exit_code, directory), junit)
        raise
    if junit is not None:
        write_junit(run_junit(summary, spec.controllers), junit)
    raise typer.Exit(OUTCOME_EXIT[summary["outcome"]])


def _campaign_unit(ref: str, plan: str) -> tuple[int, dict, list[str]]:
    from . import campaign  # Dask and pyarrow only for campaigns

    try:
        return campaign.unit_replay(ref, plan)
    except campaign.CampaignError as err:
        raise OptionError(str(err)) from None


def _station_with(where: Station, plant_sim_args: list[str], unit: str | None) -> Station:
    """The station with the extra plant-sim arguments (--plant-sim-arg, a --unit's parameters),
    which only a stage the rig simulates takes; a campaign unit is a DC stage (friction, motor, gains)."""
    if plant_sim_args and not where.simulated:
        given = "--unit" if unit else "--plant-sim-arg"
        raise OptionError(f"{given} is for a stage the rig simulates: station {where.name} is not one")
    where = dataclasses.replace(where, simulator_args=(*where.simulator_args, *plant_sim_args))
    if not where.simulated:
        return where
    where.check_controllers([])  # a stage plant-sim does not have: said as the station's, before its arguments
    stage = where.simulated_stage
    if unit and stage != "dc":
        raise OptionError(f"--unit {unit}: a campaign unit is a DC stage (its friction, motor and gains); "
                          f"the simulated {stage} stage of station {where.name} cannot take it")
    params = [a for a in where.simulator_args if a == "--params-json" or a.startswith("--params-json=")]
    if unit and len(params) > 1:  # plant-sim takes the last: one of the two would be dropped, unsaid
        raise OptionError(f"--unit {unit} gives the stage its parameters (--params-json): other parameters from "
                          f"--plant-sim-arg or the station file clash with them; vary them in the campaign spec instead")
    if why := plant_sim_refuses(where.simulator_args):  # before anything is made
        raise OptionError(why)
    return dataclasses.replace(where, simulator_args=params_inlined(where.simulator_args))


@app.command("run")
def run_command(
    plan: str = typer.Argument(..., help=f"one of: {', '.join(plan_names())} (`rig plans` lists their options)"),
    controller: Optional[str] = typer.Option(None, help="pid, smc, smc-ft (the default), stepper (the stepper stage's one, "
                                             "its default), or a comma list: the plan runs once per controller"),
    seed: Optional[int] = typer.Option(None, help="seed of the simulated stage and of random targets (default 0; "
                                       "a --unit's own)"),
    out: Optional[Path] = typer.Option(None, help="run directory (default runs/<time>-<plan>/)"),
    station: Optional[Path] = typer.Option(None, help="station.toml of a real stage or of a simulated one ([simulator] "
                                           "stage = \"stepper\"); default: the simulated DC stage"),
    rerun: str = typer.Option("save", help="save | spawn | serve[=HOST[:PORT]] (127.0.0.1:9876 by default) | connect=URL | off"),
    option: list[str] = typer.Option([], "--option", "-o", help="plan option KEY=VALUE, e.g. -o count=100 (`rig plans` lists them)"),
    plant_sim_arg: list[str] = typer.Option([], help="extra plant-sim option for the simulated stage, e.g. --plant-sim-arg=--drop-rate=0.01"),
    junit: Optional[Path] = typer.Option(None, help="also write the verdicts as JUnit XML to this file"),
    unit: Optional[str] = typer.Option(None, help="replay unit N of a campaign, SPEC.toml:N: its parameters, seed and plan options"),
    jobs: Optional[int] = typer.Option(None, min=1, help="controllers run side by side, each on a simulated stage of its "
                                       "own (default: one per core); a --station runs them one after the other"),
):
    """Run PLAN once per controller and write its results, summary, report, CAN trace and Rerun recording."""
    try:
        if seed is not None:
            runner.check_seed(seed)
        _check_junit(junit, [out])
        from_campaign: dict = {}
        if unit:
            units_seed, from_campaign, unit_args = _campaign_unit(unit, plan)
            if seed is not None and seed != units_seed:
                raise OptionError(f"--seed {seed} and --unit {unit} (whose stage is drawn from seed {units_seed}) disagree: "
                                  f"give one of them")
            seed, plant_sim_arg = units_seed, [*plant_sim_arg, *unit_args]
        seed = 0 if seed is None else seed
        where = _station_with(Station.load(station) if station else Station(), plant_sim_arg, unit)
        named = where.default_controller if controller is None else controller  # --controller "" names none
        controllers = [c.strip() for c in named.split(",") if c.strip()]
        runner.check_controllers(controllers)
        where.check_controllers(controllers)
        runner.check_stage(plan, controllers)
        given = dict(where.controller) | from_campaign | option_pairs(option)  # -o overrides the station file
        options = runner.plan_options(plan, given)
        where.check_settings(gains(options))
        mode, url = _rerun_mode(rerun)
        spec = runner.RunSpec(plan=plan, controllers=controllers, seed=seed, options=options,
                              station=where.describe() | {"simulator_args": list(where.simulator_args)})
        made = out is None or not _exists(out, "--out")  # a folder made here goes again if the run never starts
        directory, spec, fresh = runner.claim_run_directory(out, spec)
    except BAD_INPUT as err:
        raise _usage(str(err))
    if not fresh:
        try:
            finished = all(c in runner.read_extras(directory, spec) for c in spec.controllers)
        except BAD_INPUT:
            finished = False  # the run itself says what is wrong with the folder
        how = "finished then: nothing is measured again, its results are scored as they are" if finished else "continuing it"
        console.print(f"{escape(str(directory))} holds this same run (begun {spec.created or 'at a time not recorded'}): {how}")
    _run_and_finish(lambda progress: runner.run(spec, where, directory, mode, url, progress, jobs), directory, spec,
                    junit, discard=fresh, remove_folder=made)


@app.command("plans")
def plans_command():
    """List the installed plans (the `stagerig.plans` entry points) and their -o options; exit 2 if one cannot be loaded."""
    out = Console(width=None if sys.stdout.isatty() else 200, highlight=False)
    broken = []
    for name, plan in installed_plans().items():
        if isinstance(plan, Exception):
            broken.append(str(plan))
            continue
        out.print(f"[bold]{escape(name)}[/]: {escape(plan.description)}")
        for key, option in plan.options.items():
            out.print(f"  -o {escape(key)}=...  {escape(option.summary_line())}")
    out.print("[bold]every plan[/] also takes:")
    for key, option in (COMMON | GAINS).items():
        out.print(f"  -o {escape(key)}=...  {escape(option.summary_line())}")
    for why in broken:
        console.print(f"[red]rig: {escape(why)}[/]", highlight=False)
    raise typer.Exit(EXIT_USAGE if broken else EXIT_PASS)


@app.command("campaign")
def campaign_command(
    spec: Path = typer.Argument(..., help="the campaign spec (TOML, see docs/campaign.md)"),
    out: Optional[Path] = typer.Option(None, help="campaign directory (default campaigns/<spec name>/); an existing one is continued"),
    scheduler: Optional[str] = typer.Option(None, help="a running Dask scheduler, tcp://HOST:8786 (default: a cluster of this machine's cores)"),
    workers: Optional[int] = typer.Option(None, min=1, help="workers of the embedded cluster (default: one per core)"),
):
    """Run the plans on many simulated units (parameters within tolerance) on Dask; yield per controller."""
    from . import campaign

    raise typer.Exit(campaign.main(spec, out, scheduler, workers, console))


@app.command("resume")
def resume_command(
    directory: Path = typer.Argument(..., help="the run directory to finish"),
    station: Optional[Path] = typer.Option(None, help="station.toml, for a run on a real stage (a simulated one is "
                                           "resumed as run.json recorded it)"),
    rerun: Optional[str] = typer.Option(None, help="save | spawn | serve[=HOST[:PORT]] | connect=URL | off (default: "
                                        "as the run began: save if it left a run.rrd, else off)"),
    junit: Optional[Path] = typer.Option(None, help="also write the verdicts as JUnit XML to this file"),
    jobs: Optional[int] = typer.Option(None, min=1, help="controllers run side by side, each on a simulated stage of its "
                                       "own (default: one per core); a --station runs them one after the other"),
):
    """Finish an interrupted run: finished targets are kept, the rest are run."""
    try:
        _check_junit(junit, [directory])
        _exists(directory, "rig resume")
        if rerun is None:  # a run begun with --rerun off is not given a recording (and the disk it fills) on resume
            rerun = "save" if any(Path(directory).glob("run*.rrd")) else "off"
        mode, url = _rerun_mode(rerun)
        spec = runner.check_run_directory(directory)
        if station is None and not spec.station.get("simulated", True):
            raise RunDirectoryError(f"{directory} was run on a real station: give its station file again (--station)")
        where = _resume_station(directory, spec.station, Station.load(station) if station else None)
        _same_station(directory, spec.station, where.describe() | {"simulator_args": list(where.simulator_args)})
    except BAD_INPUT as err:
        raise _usage(str(err))
    _run_and_finish(lambda progress: runner.run(spec, where, directory, mode, url, progress, jobs), directory, spec, junit)


def _resume_station(directory: Path, recorded: dict, given: Station | None) -> Station:
    """The station a resume measures on: a simulated one as run.json recorded it (its name, its plant-sim
    arguments with those the run added: --plant-sim-arg, a --unit's), else the station file given again."""
    if given is None or (given.simulated and recorded.get("simulated", True)):
        args = tuple(recorded.get("simulator_args", ()))
        own = params_inlined(given.simulator_args) if given else args
        if given and args[:len(own)] != own:
            raise RunDirectoryError(f"{directory} was measured with plant-sim arguments {list(args)}, station "
                                    f"{given.name} starts it with {list(own)}: finish the run on the station it began "
                                    "on (rig resume needs no --station for a simulated one), or start a new run")
        limit = recorded.get("soft_limit_mm")
        return Station(name=str(recorded.get("name", Station.name)), simulator_args=args,
                       reference=str(recorded.get("reference", Station.reference)),
                       controller=dict(recorded.get("controller", {})),
                       soft_limit_mm=float(limit) if isinstance(limit, (int, float)) else None)
    return given


def _same_station(directory: Path, recorded: dict, now: dict) -> None:
    """A resume measures the rest on the station the run began on (its ports may have moved):
    rows of two stages in one run would be credited to the first."""
    keys = ("name", "simulated", "plant_sim", "reference") + (("simulator_args",) if now.get("simulated") else ())
    for key in keys:  # (the simulated stage's arguments make it: its parameters, a --unit's, its faults)
        if key in recorded and recorded.get(key) != now.get(key):
            raise RunDirectoryError(f"{directory} was measured on station {recorded.get('name')!r} ({key} "
                                    f"{recorded.get(key)!r}); this station has {key} {now.get(key)!r}: finish the run "
                                    "on the station it began on, or start a new run")


@app.command("report")
def report_command(directory: Path = typer.Argument(..., help="a run directory")):
    """Rebuild summary.json, report.md and report.html from what the run directory holds."""
    read_only = False
    try:
        spec = runner.check_run_directory(directory)  # first: a folder that is no run gets no lock file
        if not os.access(directory, os.W_OK):  # an archived run on a read-only disk (or folder): no rig writes there
            read_only, summary = True, runner.score(directory, spec)
            text = render(summary, run_info(directory))
        else:
            with RunFolderLock(directory):  # not while another rig writes in it
                summary = runner.summarize(directory, runner.check_run_directory(directory))
            text = (Path(directory) / "report.md").read_text()
    except BAD_INPUT as err:
        raise _usage(str(err))
    except OSError as err:
        if failed_write(err):
            raise  # a full or read-only disk: one line and exit 3, as everywhere
        raise _usage(f"cannot write the report in {directory}: {err.strerror or err}")
    sys.stdout.write(text)
    if read_only:
        console.print(f"[yellow]{escape(str(directory))} is read-only: its report files are left as they are; the report "
                      "above is made from its results (without figures)[/]", highlight=False, soft_wrap=True)
    if summary["outcome"] in ("incomplete", "aborted"):
        why = f": {summary['aborted']}" if summary["aborted"] else ""
        note = f"{directory}: {summary['outcome']}{why}; no verdict. Continue with: rig resume {directory}"
        console.print(f"[yellow]{escape(note)}[/]", highlight=False)
    raise typer.Exit(OUTCOME_EXIT[summary["outcome"]])


@app.command("compare")
def compare_command(
    runs: list[Path] = typer.Argument(..., help="run directories; per plan the first is the baseline A"),
    pair: list[str] = typer.Option([], help="A_CONTROLLER=B_CONTROLLER, e.g. smc=smc-ft (default: same names)"),
    alpha: float = typer.Option(compare.ALPHA, help="significance level of the tests"),
    out: Optional[Path] = typer.Option(None, help="write compare.md, compare.html and compare.png to this directory"),
    junit: Optional[Path] = typer.Option(None, help="also write the comparisons as JUnit XML to this file"),
    partial: bool = typer.Option(False, "--partial", help="compare runs that did not finish too (what they hold, with "
                                                          "a caution); without it such a run is refused, exit 2"),
):
    """Compare runs target by target: exit 1 if any accuracy regressed, 2 on bad input, else 0."""
    try:
        _check_junit(junit, runs, [out / name for name in compare.FILES] if out else [])
        found = compare.compare_runs(runs, compare.parse_pairs(pair), alpha, partial=partial)
    except BAD_INPUT as err:  # CompareError, OptionError, a run folder that cannot be trusted
        raise _usage(str(err))
    Console(width=None if sys.stdout.isatty() else 200).print(compare.rich_table(found, alpha))
    try:
        for path in compare.write_files(found, out, alpha) if out else []:
            console.print(f"wrote {path}")
        if junit is not None:
            write_junit(compare_junit(found), junit)
    except OSError as err:
        if failed_write(err):
            raise  # a full or read-only disk: one line and exit 3, as everywhere
        raise _usage(f"cannot write the comparison: {err}")
    raise typer.Exit(EXIT_FAIL if compare.any_regression(found) else EXIT_PASS)


@app.command("view")
def view_command(
    directory: Path = typer.Argument(..., help="a run directory"),
    web: bool = typer.Option(False, "--web", help="serve Rerun's web viewer on 127.0.0.1 and print its URL; "
                                                  "runs until Ctrl-C (for a machine without a display)"),
    port: int = typer.Option(9090, min=1, max=65535, help="--web: the web viewer's HTTP port"),
    grpc_port: int = typer.Option(9877, min=1, max=65535, help="--web: the port of the gRPC server the web viewer reads from"),
):
    """Open the run's Rerun recording in the viewer (exit 2: no recording, or no display without --web)."""
    if web and port == grpc_port:
        raise _usage(f"--port and --grpc-port must differ (both are {port})")
    for option, number in (("--port", port), ("--grpc-port", grpc_port)) if web else ():
        if _port_taken(number):
            raise _usage(f"{option} {number}: something on this machine listens there already: choose another")
    try:
        # rerun takes seconds to import: only for the command that needs it
        from .recording import NoDisplay, view

        code = view(directory, web=web, web_port=port, grpc_port=grpc_port)
    except (FileNotFoundError, NoDisplay) as err:
        raise _usage(str(err))
    except OSError as err:  # no viewer executable
        console.print(f"[red]rig: cannot start the Rerun viewer: {escape(str(err))}[/]", highlight=False, soft_wrap=True)
        raise typer.Exit(EXIT_STAGE)
    raise typer.Exit(0 if code in (0, -2, 130) else EXIT_STAGE)


def _port_taken(port: int) -> bool:
    """Whether a server listens on `port` (on any address: the viewer's URL would reach it instead)."""
    with socket.socket() as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # a closed viewer's TIME_WAIT is no listener
        try:
            probe.bind(("", port))
        except OSError:
            return True
    return False


def _on_sigterm(signum, frame):
    raise Terminated("terminated (SIGTERM)")


def _says_why_when_stopped(command):
    """A Ctrl-C or SIGTERM outside a run (a run says more itself) is one line and exit 130;
    left to typer it would be a silent exit 130."""

    @functools.wraps(command)
    def wrapped(*args, **kwargs):
        try:
            return command(*args, **kwargs)
        except KeyboardInterrupt as err:
            console.print("[yellow]rig: terminated (SIGTERM)[/]" if isinstance(err, Terminated) else "[yellow]rig: interrupted[/]")
            raise typer.Exit(EXIT_INTERRUPTED) from None
        except OSError as err:  # the machine's, not the stage's nor the user's: a full disk, a folder gone read-only
            line = unwritable_line(err) if failed_write(err) else f"{err.strerror or err}{f' ({err.filename})' if err.filename else ''}"
            console.print(f"[red]rig: {escape(line)}[/]", highlight=False, soft_wrap=True)
            raise typer.Exit(EXIT_STAGE) from None

    return wrapped


def unwritable_line(err: OSError) -> str:
    """One line for a file the rig could not write or read (what it was doing is lost with the traceback)."""
    where = f" {err.filename}" if err.filename else ""
    return (f"a file{where} could not be written or read: {err.strerror or err}; what was written before is kept: "
            f"{_once_fixed(err)}, give the command again (a run that had begun: rig resume DIR)")


def _once_fixed(err: OSError) -> str:
    """When to try again after a failed write: a read-only disk does not get room by waiting."""
    if err.errno == errno.EROFS:
        return "once the file system is writable again"
    return "once the disk works again" if err.errno == errno.EIO else "once there is room"


for _command in app.registered_commands:
    _command.callback = _says_why_when_stopped(_command.callback)


def main(argv: list[str] | None = None) -> None:
    """The `rig` command. Usage errors are one line and exit 2, never a traceback."""
    signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        code = app(args=argv, prog_name="rig", standalone_mode=False)
    except click_exceptions.NoArgsIsHelpError:  # the help is printed already
        code = EXIT_USAGE
    except click_exceptions.UsageError as err:
        console.print(f"[red]rig: {escape(err.format_message())}[/]", highlight=False)
        code = EXIT_USAGE
    except typer.Abort:  # Ctrl-C or SIGTERM before a command started
        console.print("[yellow]rig: interrupted[/]")
        code = EXIT_INTERRUPTED
    if argv is None:  # the command itself (not called in-process): the verdict is out, a SIGTERM now keeps its code
        signal.signal(signal.SIGTERM, functools.partial(_exit_now, code or 0))
    sys.exit(code or 0)


def _exit_now(code: int, signum, frame) -> None:
    sys.stdout.flush()
    os._exit(code)


if __name__ == "__main__":
    if _START_UP_SIGINT:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    main()
