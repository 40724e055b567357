"""rig compare: did a change (a firmware build, a gain, fine tuning) move the stage's accuracy?

Per plan, controller pair and axis, run A (the baseline) against run B, from their
results.csv: the % of targets within tolerance (two-proportion z-test), the mean and the
std of the error (bootstrap intervals of B - A, 2000 resamples), and the failures.
A metric has changed when its test is significant at ALPHA = 0.01 (two-sided; many metrics
are tested at once, so a stricter alpha than 0.05) *and* the change is at least its
practical margin (1 percentage point; 0.1 um = half an encoder count for mean and std):
a real difference too small to matter is reported as no change. Worse is fewer targets
within, a mean further from zero, a larger std. The targets of a run are treated as
independent samples.

Runs are grouped by plan: the first run of each plan given is its baseline, every later one
is compared with it. Controllers are paired by name, or by position when each run has one,
or as asked (`--pair smc=smc-ft`: A's smc against B's smc-ft).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from test_plans import TOLERANCE_UM, stage_of
from test_plans.options import OptionError

from .errors import BadInput
from .report import Document, Table, printable
from .results import read_json, read_results
from .runner import RunSpec, check_rows_named, read_extras, score

ALPHA = 0.01
MARGINS = {"pct_within": 1.0, "mean_um": 0.1, "std_um": 0.1}
BOOTSTRAP_RESAMPLES = 2000
REGRESSED, NO_CHANGE, IMPROVED = "regressed", "no change", "improved"
FILES = ("compare.md", "compare.html", "compare.png")  # what --out DIR gets


class CompareError(BadInput):
    """Bad input: not a run, different plans or tolerances, nothing to pair."""


@dataclass
class Run:
    directory: Path
    plan: str
    controllers: list[str]
    tolerance_um: float
    rows: pd.DataFrame  # results.csv
    options: dict
    finished: bool  # every controller ran to the end, as far as summary.json says
    station: dict  # run.json's
    version: str  # of stagerig, run.json's ("" if not recorded)
    params_version: str | None  # of the simulated stage's parameters (None: not simulated or not recorded)
    created: str = ""  # when the run began, run.json's: two folders that share it are copies of one run
    seed: int = 0
    unchecked: dict | None = None  # per controller: rows a resume on a real stage scored as results.csv held them
    verdicts: dict | None = None  # per finished controller: its spec verdict, as rig report scores it

    @property
    def name(self) -> str:  # as shown: a control character in a folder's name cannot forge a line
        return printable(self.directory.name)


def load_run(directory: Path) -> Run:
    directory = Path(directory)
    if not (directory / "run.json").exists():
        raise CompareError(f"{directory} is not a run directory (no run.json)")
    try:
        spec = RunSpec.load(directory)  # run.json as the run began (its digest), or refused
        rows = read_results(directory)  # every row consistent with itself, or refused
        check_rows_named(directory, spec, rows)
        extras = read_extras(directory, spec)
        summary = score(directory, spec, extras)  # what the folder holds now (summary.json may be older)
    except (BadInput, OptionError) as err:
        raise CompareError(f"{directory} cannot be trusted: {err}") from None
    for controller, finished_with in extras.get("_rows", {}).items():
        if (held := int((rows["controller"] == controller).sum())) < finished_with:
            raise CompareError(f"{directory}: {controller} finished with {finished_with} rows and results.csv holds "
                               f"{held}: the file was cut (rig resume {directory} measures the rest)")
    run = read_json(directory / "run.json")
    if not len(rows):
        raise CompareError(f"{directory} has no scored targets in results.csv")
    controllers = [c for c in run.get("controllers", []) if c in set(rows["controller"])]
    finished = bool(summary.get("complete", False))
    options = dict(run.get("options", {}))  # the telemetry rate too: the reference is read from its frames
    return Run(directory, run.get("plan", "?"), controllers, float(options.get("tolerance_um", TOLERANCE_UM)), rows, options,
               finished, spec.station, spec.version, extras.get("_params_version"), spec.created, spec.seed,
               {c: n for c, n in summary.get("unchecked_rows", {}).items() if n}, summary.get("verdicts", {}))


def _shown(value) -> str:
    return "not set" if value is None else f"{value:g}" if isinstance(value, float) else str(value)


def _cautions(a: Run, b: Run) -> list[str]:
    """What makes A and B less alike than a firmware change alone would."""
    found = [f"{run.name} is not a finished run: it compares what it holds" for run in (a, b) if not run.finished]
    for run in (a, b):
        if run.unchecked:
            found.append(f"{run.name} was resumed on a real stage: " + ", ".join(f"{n} of {c}" for c, n in run.unchecked.items())
                         + " rows measured before the interruption are compared as results.csv held them, unchecked")
    if a.created and a.created == b.created:
        found.append(f"{a.name} and {b.name} are copies of one run (begun {a.created}): their likeness is no evidence")
    if a.seed != b.seed:
        found.append(f"{a.name} and {b.name} were measured with different seeds ({a.seed} vs {b.seed}): other targets"
                     + (" on another simulated stage" if a.station.get("simulated", True) else ""))
    differ = sorted(k for k in set(a.options) | set(b.options) if a.options.get(k) != b.options.get(k))
    if differ:
        found.append(f"{a.name} and {b.name} differ in plan options: " +
                     ", ".join(f"{k} {_shown(a.options.get(k))} vs {_shown(b.options.get(k))}" for k in differ))
    stages = [", ".join(sorted({stage_of(c) for c in run.controllers})) for run in (a, b)]
    if stages[0] != stages[1]:
        found.append(f"{a.name} was measured on a {stages[0]} stage and {b.name} on a {stages[1]} stage")
    station = {k: (a.station.get(k, STATION_KEYS[k]), b.station.get(k, STATION_KEYS[k])) for k in STATION_KEYS}
    if moved := {k: v for k, v in station.items() if v[0] != v[1]}:
        found.append(f"{a.name} and {b.name} were measured on different stations: " +
                     ", ".join(f"{k} {_shown(x)} vs {_shown(y)}" for k, (x, y) in moved.items()))
    for what, ours, theirs in (("stagerig", a.version, b.version), ("simulated-stage parameters", a.params_version,
                                                                     b.params_version)):
        if ours and theirs and ours != theirs:
            found.append(f"{a.name} and {b.name} were measured with different {what} versions: {ours} vs {theirs}")
    return found


# what makes a station another one, and its value in a run.json that does not record it
STATION_KEYS: dict[str, object] = {"name": None, "simulated": True, "plant_sim": False, "reference": None, "simulator_args": []}


def _left_out(a: Run, b: Run, paired: list[tuple[str, str]], asked: bool) -> list[str]:
    """Cautions for what either run measured that no comparison covers: a controller without a
    counterpart (or not --pair'ed), an axis the other run's counterpart has not."""
    out = []
    for run, side in ((a, 0), (b, 1)):
        left = [c for c in run.controllers if c not in {pair[side] for pair in paired}]
        if left:
            why = "no --pair names it" if asked else "the other run has none of that name"
            out.append(f"{', '.join(left)} of {run.name}: not compared ({why}), so not in this comparison's verdict")
    for ca, cb in paired:
        axes_a = set(a.rows.loc[a.rows["controller"] == ca, "axis"])
        axes_b = set(b.rows.loc[b.rows["controller"] == cb, "axis"])
        if axes_a != axes_b:
            out.append(f"{ca} {'->' + cb + ' ' if ca != cb else ''}axis {', '.join(sorted(axes_a ^ axes_b))}: measured in one run "
                       f"only, not compared")
    return out


def parse_pairs(pairs: list[str]) -> dict[str, str]:
    out: dict[str, str] = {}
    for pair in pairs:
        a, sep, b = pair.partition("=")
        if not sep or not a.strip() or not b.strip():
            raise CompareError(f"--pair takes A_CONTROLLER=B_CONTROLLER, not {pair!r}")
        a, b = a.strip(), b.strip()
        if out.get(a, b) != b:
            raise CompareError(f"--pair {a}={out[a]} and --pair {a}={b}: one pair per controller of the first run "
                               "(which was meant?)")
        out[a] = b
    return out


def pairing(a: Run, b: Run, pairs: dict[str, str]) -> list[tuple[str, str]]:
    if pairs:
        chosen = [(ca, cb) for ca, cb in pairs.items()]
        for ca, cb in chosen:
            if ca not in a.controllers:
                raise CompareError(f"--pair {ca}={cb}: {a.name} has no results for {ca} (it has {', '.join(a.controllers)})")
            if cb not in b.controllers:
                raise CompareError(f"--pair {ca}={cb}: {b.name} has no results for {cb} (it has {', '.join(b.controllers)})")
        return chosen
    common = [(c, c) for c in a.controllers if c in b.controllers]
    if common:
        return common
    if len(a.controllers) == 1 and len(b.controllers) == 1:
        return [(a.controllers[0], b.controllers[0])]
    raise CompareError(f"{a.name} ({', '.join(a.controllers)}) and {b.name} ({', '.join(b.controllers)}) have no "
                       f"controller in common: say which to compare, e.g. --pair {a.controllers[0]}={b.controllers[0]}")


def proportion_test(within_a: int, n_a: int, within_b: int, n_b: int) -> float:
    """Two-sided p-value of the pooled two-proportion z-test."""
    pooled = (within_a + within_b) / (n_a + n_b)
    se = math.sqrt(pooled * (1 - pooled) * (1 / n_a + 1 / n_b))
    if se == 0:
        return 1.0  # both all in or all out: no evidence of a difference
    z = (within_b / n_b - within_a / n_a) / se
    return math.erfc(abs(z) / math.sqrt(2))


def bootstrap_interval(a: np.ndarray, b: np.ndarray, statistic, alpha: float = ALPHA,
                       resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0) -> tuple[float, float]:
    """Percentile interval of statistic(B) - statistic(A), each run resampled on its own."""
    rng = np.random.default_rng(seed)
    diffs = np.empty(resamples)
    chunk = max(1, 2_000_000 // max(a.size, b.size))  # resamples per batch, bounded memory
    for start in range(0, resamples, chunk):
        k = min(chunk, resamples - start)
        sa = statistic(a[rng.integers(0, a.size, (k, a.size))], axis=1)
        sb = statistic(b[rng.integers(0, b.size, (k, b.size))], axis=1)
        diffs[start:start + k] = sb - sa
    return float(np.quantile(diffs, alpha / 2)), float(np.quantile(diffs, 1 - alpha / 2))


def _judge(significant: bool, change: float, margin: float, better_when_up: bool) -> str:
    if not significant or abs(change) < margin:
        return NO_CHANGE
    return IMPROVED if (change > 0) == better_when_up else REGRESSED


def compare_errors(a: np.ndarray, b: np.ndarray, tolerance_um: float = TOLERANCE_UM, alpha: float = ALPHA) -> dict:
    """Every metric of B against A, with its test and verdict, and the overall verdict."""
    check_alpha(alpha)
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.size < 2 or b.size < 2:
        raise CompareError(f"too few targets to compare ({a.size} and {b.size})")
    in_a, in_b = int(np.sum(np.abs(a) <= tolerance_um)), int(np.sum(np.abs(b) <= tolerance_um))
    pct_a, pct_b = 100.0 * in_a / a.size, 100.0 * in_b / b.size
    p = proportion_test(in_a, a.size, in_b, b.size)
    metrics = {"pct_within": {"a": pct_a, "b": pct_b, "change": pct_b - pct_a, "p": p,
                              "verdict": _judge(p < alpha, pct_b - pct_a, MARGINS["pct_within"], better_when_up=True)}}
    low, high = bootstrap_interval(a, b, np.mean, alpha)
    # a mean further from zero is worse: judge the change of |mean| once the difference is significant
    mean_change = abs(b.mean()) - abs(a.mean())
    metrics["mean_um"] = {"a": float(a.mean()), "b": float(b.mean()), "change": float(b.mean() - a.mean()),
                          "low": low, "high": high,
                          "verdict": _judge(low > 0 or high < 0, mean_change, MARGINS["mean_um"], better_when_up=False)}
    low, high = bootstrap_interval(a, b, np.std, alpha)
    metrics["std_um"] = {"a": float(a.std()), "b": float(b.std()), "change": float(b.std() - a.std()),
                         "low": low, "high": high,
                         "verdict": _judge(low > 0 or high < 0, b.std() - a.std(), MARGINS["std_um"], better_when_up=False)}
    verdicts = [m["verdict"] for m in metrics.values()]
    overall = REGRESSED if REGRESSED in verdicts else IMPROVED if IMPROVED in verdicts else NO_CHANGE
    return {"n_a": int(a.size), "n_b": int(b.size), "failures_a": int(a.size - in_a), "failures_b": int(b.size - in_b),
            "metrics": metrics, "verdict": overall}


def unproven_worsening(result: dict, alpha: float) -> list[str]:
    """The metrics of a comparison that got worse by at least their margin without the change being
    significant at alpha: with too few targets a regression reads "no change", and must not pass unsaid."""
    m = result["metrics"]
    worse = [("% within", "pct_within", -m["pct_within"]["change"]),
             ("|mean|", "mean_um", abs(m["mean_um"]["b"]) - abs(m["mean_um"]["a"])), ("std", "std_um", m["std_um"]["change"])]
    unproven = [label for label, key, change in worse if change >= MARGINS[key] and m[key]["verdict"] == NO_CHANGE]
    if not unproven:
        return []
    return [f"{' and '.join(unproven)} worse by at least the margin but not significant at alpha {alpha:g} with "
            f"{result['n_a']} / {result['n_b']} targets: 'no change' there is too few targets to tell, not evidence"]


def check_alpha(alpha: float) -> float:
    """A significance level: 0 < alpha < 1 (0 or 1 and beyond would call nothing or everything significant)."""
    if not (math.isfinite(alpha) and 0.0 < alpha < 1.0):
        raise CompareError(f"--alpha is a significance level between 0 and 1 (e.g. 0.01), not {alpha:g}")
    return alpha


def compare_runs(directories: list[Path], pairs: dict[str, str] | None = None, alpha: float = ALPHA,
                 partial: bool = False) -> list[dict]:
    """One comparison per plan, candidate run, controller pair and axis. A run that did not finish is
    refused (a stage that died after a few targets is no evidence of no change) unless `partial`."""
    check_alpha(alpha)
    runs = [load_run(d) for d in directories]
    if not partial and (unfinished := [run for run in runs if not run.finished]):
        raise CompareError(f"{unfinished[0].name} is not a finished run ({len(unfinished[0].rows)} rows): finish it with "
                           f"rig resume {unfinished[0].directory}, or compare what it holds with --partial")
    seen: dict[tuple[int, int], Run] = {}
    for run in runs:
        held = os.stat(run.directory)
        first = seen.setdefault((held.st_dev, held.st_ino), run)
        if first is not run:
            raise CompareError(f"{first.directory} and {run.directory} are the same run folder: compare two different runs")
    baselines: dict[str, Run] = {}
    out = []
    for run in runs:
        base = baselines.setdefault(run.plan, run)
        if base is run:
            continue
        if base.tolerance_um != run.tolerance_um:
            raise CompareError(f"{base.name} and {run.name} score against different tolerances "
                               f"({base.tolerance_um:g} and {run.tolerance_um:g} um)")
        paired = pairing(base, run, pairs or {})
        cautions = _cautions(base, run) + _left_out(base, run, paired, bool(pairs))
        for ca, cb in paired:
            rows_a, rows_b = base.rows[base.rows["controller"] == ca], run.rows[run.rows["controller"] == cb]
            for axis in sorted(set(rows_a["axis"]) & set(rows_b["axis"])):
                ea = rows_a[rows_a["axis"] == axis]["error_um"].to_numpy(dtype=float)
                eb = rows_b[rows_b["axis"] == axis]["error_um"].to_numpy(dtype=float)
                result = compare_errors(ea, eb, base.tolerance_um, alpha)
                name = ca if ca == cb else f"{ca}->{cb}"
                unproven = [f"{run.plan} {base.name} -> {run.name} {name} {axis}: {n}" for n in unproven_worsening(result, alpha)]
                if (base.verdicts or {}).get(ca) == "pass" and (run.verdicts or {}).get(cb) == "fail" \
                        and result["verdict"] != REGRESSED:
                    unproven.append(f"{run.plan} {base.name} -> {run.name} {name} {axis}: {cb} of {run.name} fails its spec "
                                    f"limits where {ca} of {base.name} passed them ({result['failures_a']} -> "
                                    f"{result['failures_b']} targets out of tolerance): '{result['verdict']}' is of the "
                                    "error statistics only")
                out.append({"plan": run.plan, "run_a": base.name, "run_b": run.name, "controller_a": ca,
                            "controller_b": cb, "controller": name, "axis": axis,
                            "errors_a": ea, "errors_b": eb, "tolerance_um": base.tolerance_um,
                            "notes": cautions + unproven, **result})
    if len(baselines) == len(runs):
        raise CompareError("give at least two runs of the same plan (the first is the baseline)")
    alone = [run.name for plan, run in baselines.items() if sum(r.plan == plan for r in runs) == 1]
    if alone:  # left out, it would not be in the verdict a CI gates on
        raise CompareError(f"{', '.join(alone)}: no other run of its plan to compare with")
    if not out:
        raise CompareError("the runs have no axis in common to compare")
    return out


def any_regression(comparisons: list[dict]) -> bool:
    return any(c["verdict"] == REGRESSED for c in comparisons)


def band(comparisons: list[dict]) -> str:
    """The tolerance the runs were scored at: '+-5 um', or per plan when the plans' differ."""
    by_plan = {c["plan"]: c.get("tolerance_um", TOLERANCE_UM) for c in comparisons}
    if len(set(by_plan.values())) <= 1:
        return f"+-{next(iter(by_plan.values()), TOLERANCE_UM):g} um"
    return ", ".join(f"+-{t:g} um ({plan})" for plan, t in by_plan.items())


def header(alpha: float = ALPHA, comparisons: list[dict] | None = None) -> list[str]:
    ci = f"[{100 * (1 - alpha):g} % CI of B-A]"
    return ["plan", "A -> B", "controller", "axis", "n A / B", f"% within {band(comparisons or [])} A -> B (p)",
            f"mean um A -> B {ci}",
            f"std um A -> B {ci}", "failures A -> B", "verdict"]


def table_rows(comparisons: list[dict]) -> list[list[str]]:
    rows = []
    for c in comparisons:
        w, m, s = c["metrics"]["pct_within"], c["metrics"]["mean_um"], c["metrics"]["std_um"]
        rows.append([c["plan"], f"{c['run_a']} -> {c['run_b']}", c["controller"], c["axis"], f"{c['n_a']} / {c['n_b']}",
                     f"{w['a']:.2f} -> {w['b']:.2f} ({w['change']:+.2f}, p {w['p']:.2g}) {_mark(w)}",
                     f"{m['a']:+.3f} -> {m['b']:+.3f} [{m['low']:+.3f}, {m['high']:+.3f}] {_mark(m)}",
                     f"{s['a']:.3f} -> {s['b']:.3f} [{s['low']:+.3f}, {s['high']:+.3f}] {_mark(s)}",
                     f"{c['failures_a']} -> {c['failures_b']}", c["verdict"]])
    return rows


def _mark(metric: dict) -> str:
    return {REGRESSED: "worse", IMPROVED: "better"}.get(metric["verdict"], "")


def document(comparisons: list[dict], alpha: float = ALPHA) -> Document:
    regressions = sum(c["verdict"] == REGRESSED for c in comparisons)
    title = f"rig compare: {regressions} regression{'s' if regressions != 1 else ''}" if regressions else \
        "rig compare: no regression"
    doc = Document(title)
    method = (f"A is the baseline, B the candidate. % within tolerance: two-proportion z-test; mean and std: "
              f"bootstrap interval of B - A ({BOOTSTRAP_RESAMPLES} resamples). A metric changed when significant "
              f"at alpha = {alpha:g} and by at least {MARGINS['pct_within']:g} percentage point, "
              f"{MARGINS['mean_um']:g} um of |mean| or {MARGINS['std_um']:g} um of std. "
              f"`rig compare` exits 1 on any regression, 2 on bad input, else 0.")
    doc.blocks += [method, Table(header(alpha, comparisons), table_rows(comparisons))]
    if notes(comparisons):
        doc.blocks += ["Take care:", notes(comparisons)]
    return doc


def notes(comparisons: list[dict]) -> list[str]:
    return list(dict.fromkeys(n for c in comparisons for n in c.get("notes", [])))


def rich_table(comparisons: list[dict], alpha: float = ALPHA):
    from rich.table import Table as RichTable

    caption = "\n".join(f"[yellow]take care: {n}[/]" for n in notes(comparisons)) or None
    table = RichTable(title=document(comparisons, alpha).title, caption=caption, show_lines=False)
    for name in header(alpha, comparisons):
        table.add_column(name, overflow="fold")
    colours = {REGRESSED: "bold red", IMPROVED: "green", NO_CHANGE: ""}
    for comparison, row in zip(comparisons, table_rows(comparisons)):
        table.add_row(*row[:-1], f"[{colours[comparison['verdict']]}]{row[-1]}[/]" if colours[comparison["verdict"]] else row[-1])
    return table


def write_files(comparisons: list[dict], out: Path, alpha: float = ALPHA) -> list[Path]:
    """OUT/compare.md, OUT/compare.html (the figure embedded) and OUT/compare.png."""
    from .figures import comparison_histograms, png
    from .html_report import render_html
    from .report import Figure, to_markdown

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    doc = document(comparisons, alpha)
    figure = comparison_histograms(comparisons)
    figures = {}
    if figure is not None:
        figures["compare"] = png(figure)
        (out / "compare.png").write_bytes(figures["compare"])
        doc.blocks.append(Figure("compare", f"error histograms of run A (grey) and run B (blue); dashed: {band(comparisons)}"))
    (out / "compare.md").write_text(to_markdown(doc).replace("](figures/compare.png)", "](compare.png)"))
    (out / "compare.html").write_text(render_html(doc, figures))
    return [out / "compare.md", out / "compare.html"] + ([out / "compare.png"] if figures else [])
