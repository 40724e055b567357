"""DIR/report.md: a document to hand on. What was run, when, with which software, on which
station; the two verdicts; what the plan adds (the paper's tables with ours beside them,
its figures); every measurement. The document is built once as blocks, written as Markdown here and as
self-contained HTML by html_report.py."""

from __future__ import annotations

import datetime as dt
import importlib.metadata
from dataclasses import dataclass, field
from pathlib import Path

from test_plans import TOLERANCE_UM, Table, call_hook, find_plan, label

from .results import read_json

STAGE_TIME = ("stage time is the stage's own clock (its 102 us ticks): how long the moves, settling and "
              "dwells take on the stage; a simulated stage runs faster than that, wall time is what the run took here")
PAPER_BAND = f"+-{TOLERANCE_UM:g} um"


_SHOWN = {c: f"\\x{c:02x}" for c in [*range(32), 127]} | {9: "\\t", 10: "\\n", 13: "\\r"}


def printable(text) -> str:
    """`text` with its control characters shown as escapes (\\n, \\x1b, ...): a folder's name cannot
    forge a line of the rig's, or colour a terminal."""
    return str(text).translate(_SHOWN)


def band(summary: dict) -> str:
    """The band the run scored by: its -o tolerance_um, the paper's 2 um unless it set another."""
    return f"+-{float((summary.get('options') or {}).get('tolerance_um', TOLERANCE_UM)):g} um"


def _verdicts(summary: dict) -> str:
    return (f"**spec**: every limit the stage must meet (targets within {band(summary)} of the reference sensor, all "
            "targets scored); the exit code follows it. **paper**: whether the figures are within the bands of the "
            f"paper's stage (Lim & Yang, at {PAPER_BAND}); SMC alone missing {PAPER_BAND} on ~20 % of the Fig. 11 "
            "targets *is* the paper's result, so that run fails the spec and reproduces the paper.")


@dataclass
class Figure:
    name: str  # file stem under DIR/figures/
    caption: str


@dataclass
class Document:
    title: str
    blocks: list = field(default_factory=list)  # (level, heading) tuples, str paragraphs, list bullets, Table, Figure


def installed_version() -> str:
    try:
        return importlib.metadata.version("stagerig")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def write_report(directory: Path, summary: dict, figures: dict[str, str] | None = None) -> Path:
    """report.md; `figures` are the PNGs drawn under DIR/figures/ (linked): name -> caption."""
    path = Path(directory) / "report.md"
    path.write_text(render(summary, run_info(directory), figures))
    return path


def run_info(directory: Path) -> dict:
    """run.json (what was run; newer runs also record when and with which software), or {}."""
    path = Path(directory) / "run.json"
    try:
        run = read_json(path) if path.exists() else {}
    except ValueError:
        return {}
    if not run.get("created"):  # written once, when the run started (resume leaves it alone)
        started = dt.datetime.fromtimestamp(path.stat().st_mtime, dt.UTC).astimezone()
        run["created"] = f"{started.isoformat(timespec='seconds')} (run.json's file time)"
    return run


def render(summary: dict, run: dict | None = None, figures: dict[str, str] | None = None) -> str:
    """report.md's text; `figures` are those under figures/ (linked): name -> caption."""
    return to_markdown(document(summary, run or {}, figures))


def verdict_line(summary: dict) -> str:
    """The one line a run ends with: the spec verdict (the exit code's) and the paper's."""
    spec = ", ".join(f"{c} {v}" for c, v in summary.get("verdicts", {}).items())
    paper = summary.get("paper_verdict", "not compared")
    per = summary.get("paper_verdicts", {})
    paper_detail = f" ({', '.join(f'{c} {v}' for c, v in per.items())})" if paper != "not compared" else ""
    at = "" if band(summary) == PAPER_BAND else f" at {band(summary)}"  # (the paper's band goes without saying)
    return f"{summary['plan']}: spec {_outcome(summary)}{at} ({spec}); paper {paper}{paper_detail}"


def _outcome(summary: dict) -> str:
    """pass / fail, or incomplete / aborted (no verdict) for a run that did not end."""
    return summary.get("outcome") or summary["verdict"]


def document(summary: dict, run: dict, figures: dict[str, str] | None = None) -> Document:
    """The report: what every run has, with the plan's own sections and figures (name -> caption) in between."""
    plan = summary["plan"]
    paper = summary.get("paper_verdict", "not compared")
    outcome = _outcome(summary)
    doc = Document(f"{plan}: {outcome.upper()} (no verdict)" if outcome in ("incomplete", "aborted")
                   else f"{plan}: {outcome.upper()} (spec, {band(summary)}); paper {paper}")
    doc.blocks += [_about(summary, run), _verdicts(summary), _verdict_table(summary)]
    if summary.get("paper_note"):
        doc.blocks.append(f"Paper comparison: {summary['paper_note']}.")
    if summary.get("controllers"):
        owner = find_plan(plan)
        doc.blocks += call_hook(owner, "report_sections", lambda: [
            block for section in owner.report_sections(summary) for block in [(2, section.heading), *section.blocks]])
    doc.blocks += [Figure(name, caption) for name, caption in (figures or {}).items()]
    doc.blocks += [(2, "Measurements"), _measurement_table(summary)]
    return doc


def _about(summary: dict, run: dict) -> list[str]:
    now = dt.datetime.now(dt.UTC).astimezone().isoformat(timespec="seconds")
    recorded = run.get("version")
    if recorded:
        soft = f"stagerig {recorded}" + (f" (git {run['git_revision']})" if run.get("git_revision") else "")
    else:
        soft = f"not recorded by the run; this report by stagerig {installed_version()}"
    later = [s for s in summary.get("resumed", []) if isinstance(s, dict)]
    if later:
        soft += "; resumed " + ", ".join(f"{s.get('started', '?')} by stagerig {s.get('version') or '?'}"
                                         + (f" (git {s['git_revision']})" if s.get("git_revision") else "") for s in later)
    options = ", ".join(f"{k}={v}" for k, v in summary.get("options", {}).items())
    outcome = summary.get("outcome") or ("complete" if summary.get("complete", True) else "incomplete")
    return [f"run started: {run.get('created') or 'not recorded'}; report written {now}",
            f"software: {soft}; simulated-stage parameters {summary.get('params_version') or 'not recorded'}",
            f"station: {_station(summary.get('station', {}))}",
            f"seed {summary.get('seed')}; plan options: {options or 'defaults'}",
            f"controllers: {_controllers(summary, run.get('controllers', []))}",
            f"outcome: {outcome}",
            *([f"**{losses}**"] if (losses := telemetry_losses(summary)) else []),
            *([f"**{unchecked}**"] if (unchecked := unchecked_rows(summary)) else []),
            (f"{stage_time(summary)}, wall time {summary.get('wall_time_s', 0):.1f} s "
            f"(all controllers together): {STAGE_TIME}")]


def telemetry_losses(summary: dict) -> str | None:
    """What the run lost of the stage's telemetry, if anything: frames the stage sent that this
    host did not take in time (sequence gaps), or that came damaged. The scores are read from
    frames that came (a reading where frames were lost is refused: TelemetryGap); the recording
    and the telemetry file miss them."""
    lost = {c: n for c, n in summary.get("telemetry", {}).items()
            if n.get("frames_lost") or n.get("crc_errors") or n.get("ticks_rejected")}
    if not lost:
        return None
    each = "; ".join(f"{c}: {n.get('frames_lost', 0)} frames lost in sequence gaps, {n.get('crc_errors', 0)} damaged, "
                     f"{n.get('ticks_rejected', 0)} out of order, of {n.get('frames', 0) + n.get('frames_lost', 0)} sent"
                     for c, n in lost.items())
    return (f"telemetry incomplete ({each}): the recording and telemetry file miss those frames; the scores come "
            "from frames that came")


def unchecked_rows(summary: dict) -> str | None:
    """The rows a resumed run took as results.csv held them, if any: measured before an interruption
    on a stage that cannot replay them (a real one), so nothing checked that they are still what the
    rig wrote (a simulated stage replays every kept target and refuses one that differs)."""
    taken = {c: n for c, n in summary.get("unchecked_rows", {}).items() if n}
    if not taken:
        return None
    each = ", ".join(f"{n} of {c}" for c, n in taken.items())
    return (f"resumed on a real stage: {each} rows measured before the interruption are scored as results.csv "
            "held them, unchecked (a real stage cannot replay them)")


def stage_time(summary: dict) -> str:
    """'stage time 12.3 s', or what a plan that does not count its stage ticks leaves."""
    seconds = summary.get("stage_time_s", 0)
    return f"stage time {seconds:.1f} s" if seconds is not None else "stage time not reported by the plan"


def _station(station: dict) -> str:
    if station.get("simulated", True):
        extra = " ".join(station.get("simulator_args", []))
        return "simulated (plant-sim started by the rig" + (f", with {extra}" if extra else "") + ")"
    can = station.get("can", {})
    bus = ", ".join(f"{k} {v}" for k, v in can.items()) or "python-can's own configuration"
    hand = ("; a plant-sim started by hand, with this run's seed (it says its --seed; another is refused)"
            if station.get("plant_sim") else "")
    return (f"{station.get('name', '?')}: CAN {bus}; telemetry port {station.get('telemetry_port') or 'none'}; "
            f"reference from {station.get('reference', '?')}{hand}")


def _controllers(summary: dict, named=()) -> str:
    """Each controller with the gains it ran with: those the run set, else the stage's own; those
    the run named and did not finish too (`named`, run.json's)."""
    names = list(summary.get("measurements", {})) or list(summary.get("controllers", {}))
    names += [c for c in named if isinstance(c, str) and c not in names]
    given = summary.get("gains") or {}
    simulated = summary.get("station", {}).get("simulated", True)
    defaults = _simulated_gains() if simulated else {}
    parts = []
    for c in names:
        group = "pid" if c == "pid" else "smc"
        if group in given:
            gains = ", ".join(f"{k} {v:g}" for k, v in given[group].items()) + " (set by this run)"
        elif c in defaults:
            gains = f"{defaults[c]} (the simulated firmware's defaults)"
        else:
            gains = "the stage's own gains (not set by this run)"
        parts.append(f"{label(c)}: {gains}")
    if "profile" in given:
        parts.append("profile: " + ", ".join(f"{k} {v:g}" for k, v in given["profile"].items()) + " (set by this run)")
    return "; ".join(parts)


def _simulated_gains() -> dict:
    """The simulated firmware's defaults, as Section IV gives them."""
    try:  # the rig launches plant-sim: these are its gains unless the run sets them
        from plant_sim.model.params import StageParams
    except ImportError:
        return {}
    p = StageParams()
    smc = f"p1 {p.smc.p1:g}, p2 {p.smc.p2:g} s, mu {p.smc.mu:g}, d {p.smc.d * 1e6:g} um, kappa {p.smc.kappa:g}"
    ft = f"fine tuning beyond {p.firmware.fine_tune_threshold_counts} counts, up to {p.firmware.fine_tune_max_loops} loops"
    return {"pid": f"kp {p.pid.kp:g} V/um, ki {p.pid.ki:g}, kd {p.pid.kd:g}, integral within {p.pid.integral_window * 1e6:g} um",
            "smc": smc, "smc-ft": f"{smc}; {ft}"}


def _verdict_table(summary: dict) -> Table:
    rows = [[label(c), v, summary.get("paper_verdicts", {}).get(c, "not compared")]
            for c, v in summary.get("verdicts", {}).items()]
    return Table(["controller", f"spec ({band(summary)})", "paper"], rows)


def _measurement_table(summary: dict) -> Table:
    rows = []
    for controller, measurements in summary.get("measurements", {}).items():
        for m in measurements:
            value = f"{m['value']:.3f}" if isinstance(m["value"], float) else str(m["value"])
            result = ("pass" if m["passed"] else "FAIL") if m.get("limit") else "-"
            rows.append([controller, m.get("kind", "spec"), m["name"], f"{value} {m['unit']}".strip(),
                         m.get("limit", ""), result])
    return Table(["controller", "kind", "measurement", "value", "limit", "result"], rows)


def to_markdown(doc: Document) -> str:
    lines = [f"# {doc.title}", ""]
    for block in doc.blocks:
        if isinstance(block, tuple):
            lines += [f"{'#' * block[0]} {block[1]}", ""]
        elif isinstance(block, str):
            lines += [block, ""]
        elif isinstance(block, list):
            lines += [f"- {item}" for item in block] + [""]
        elif isinstance(block, Table):
            lines += ["| " + " | ".join(block.header) + " |", "|" + "---|" * len(block.header)]
            lines += ["| " + " | ".join(row) + " |" for row in block.rows] + [""]
        elif isinstance(block, Figure):
            lines += [f"![{block.caption}](figures/{block.name}.png)", "", f"*{block.caption}*", ""]
    return "\n".join(lines).rstrip() + "\n"
