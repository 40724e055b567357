"""DIR/report.md: the run's tables laid out like the paper's, the paper's numbers beside ours."""

from __future__ import annotations

from pathlib import Path

# Lim & Yang, Tables II-IV and Fig. 9
PAPER_TABLE2 = {("X", "smc"): (-0.0331, 1.7486, 4605, 81.02), ("X", "smc-ft"): (-0.0217, 1.0553, 5684, 100.0),
                ("Y", "smc"): (0.2947, 1.5438, 4856, 85.43), ("Y", "smc-ft"): (0.2153, 1.1228, 5684, 100.0)}
PAPER_TABLE3 = {"pid": (12, 1.2), "smc-ft": (0, 0.0)}
PAPER_TABLE4 = {"I": ("10x", "1 x 0.75", "10 x 7.5", 98, 51), "II": ("5x", "2 x 1.5", "20 x 15", 96, 58),
                "III": ("2x", "5 x 3.75", "50 x 37.5", 100, 67)}
PAPER_FIG9 = {"frictionless_final_um": 150, "friction_final_um": 6, "friction_peak_um": 12}
CONTROLLER_LABEL = {"pid": "PID (original)", "smc": "SMC", "smc-ft": "SMC + fine tuning"}


def write_report(directory: Path, summary: dict) -> Path:
    path = Path(directory) / "report.md"
    path.write_text(render(summary))
    return path


def render(summary: dict) -> str:
    plan = summary["plan"]
    lines = [f"# {plan}: {summary.get('outcome', summary['verdict']).upper()}", ""]
    lines += [f"- stage time {summary.get('stage_time_s', 0):.1f} s, wall time {summary.get('wall_time_s', 0):.1f} s, "
              f"seed {summary.get('seed')}, station {summary.get('station', {}).get('name', '?')}", ""]
    body = {"fig11": _table2, "random": _table3, "tile-scan": _table4, "impulse": _fig9, "profile": _fig13}[plan](summary)
    lines += body + ["", "## Measurements", "", "| controller | measurement | value | limit | result |", "|---|---|---|---|---|"]
    for controller, measurements in summary.get("measurements", {}).items():
        for m in measurements:
            value = f"{m['value']:.3f}" if isinstance(m["value"], float) else str(m["value"])
            lines.append(f"| {controller} | {m['name']} | {value} {m['unit']} | {m.get('limit', '')} | "
                         f"{'pass' if m['passed'] else 'FAIL'} |")
    return "\n".join(lines) + "\n"


def _table2(summary: dict) -> list[str]:
    lines = ["## Table II: Fig. 11 step sweep", "",
             "| stage | controller | n | mean (um) | std (um) | within +-2 um | % | paper mean | paper std | paper within | paper % |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for axis in ("X", "Y"):
        for controller, per_axis in summary["controllers"].items():
            s = per_axis.get(axis)
            if not s:
                continue
            p = PAPER_TABLE2.get((axis, controller))
            paper = f"{p[0]:+.4f} | {p[1]:.4f} | {p[2]} | {p[3]:.2f}" if p else "- | - | - | -"
            lines.append(f"| {axis} | {CONTROLLER_LABEL.get(controller, controller)} | {s['n']} | {s['mean_um']:+.4f} | "
                         f"{s['std_um']:.4f} | {s['within_2um']} | {s['pct_within_2um']:.2f} | {paper} |")
    return lines


def _table3(summary: dict) -> list[str]:
    lines = ["## Table III: failures of random X movements", "",
             "| controller | n | failures | % | paper failures | paper % |", "|---|---|---|---|---|---|"]
    details = []
    for controller, per_axis in summary["controllers"].items():
        s = per_axis["X"]
        fails = s["failures"]
        p = PAPER_TABLE3.get(controller)
        paper = f"{p[0]} | {p[1]:.1f}" if p else "- | -"
        lines.append(f"| {CONTROLLER_LABEL.get(controller, controller)} | {s['n']} | {len(fails)} | "
                     f"{100.0 * len(fails) / max(s['n'], 1):.1f} | {paper} |")
        if fails:
            details += ["", f"{CONTROLLER_LABEL.get(controller, controller)}: failed targets", "",
                        "| target (mm) | error (um) |", "|---|---|"]
            details += [f"| {f['target_mm']:.3f} | {f['error_um']:+.1f} |" for f in fails]
    return lines + details


def _table4(summary: dict) -> list[str]:
    controllers = list(summary["controllers"])
    head = " | ".join(f"{CONTROLLER_LABEL.get(c, c)} (s)" for c in controllers)
    lines = ["## Table IV: tile scan time (stage time)", "",
             f"| case | zoom | FOV X x Y (mm) | scan area (mm) | {head} | paper PID (s) | paper SMC (s) |",
             "|---|---|---|---|" + "---|" * len(controllers) + "---|---|"]
    for case in summary.get("cases", []):
        zoom, fov, area, p_pid, p_smc = PAPER_TABLE4.get(case["case"], ("", "", "", "", ""))
        times = " | ".join(f"{case['time_s'].get(c, float('nan')):.1f}" for c in controllers)
        lines.append(f"| {case['case']} | {zoom} | {fov} | {area} | {times} | {p_pid} | {p_smc} |")
    return lines


def _fig9(summary: dict) -> list[str]:
    lines = ["## Fig. 9: open-loop impulse (12 V for one Ts)", "", "| figure | ours (um) | paper (um) |", "|---|---|---|"]
    for key, label in (("frictionless_final_um", "final, frictionless (Eq. 7)"),
                       ("friction_final_um", "final, with friction (median of places)"),
                       ("friction_peak_um", "peak, with friction (median of places)")):
        lines.append(f"| {label} | {summary.get(key, float('nan')):.2f} | {PAPER_FIG9[key]} |")
    return lines


def _fig13(summary: dict) -> list[str]:
    lines = ["## Fig. 13: following the trapezoid profile, 0 -> 20 mm", "",
             "| controller | peak tracking error (um) | rms (um) | speed ripple at cruise (mm/s) | final error (um) |",
             "|---|---|---|---|---|"]
    for controller, s in summary["controllers"].items():
        lines.append(f"| {CONTROLLER_LABEL.get(controller, controller)} | {s.get('peak_tracking_error_um', float('nan')):.2f} | "
                     f"{s.get('rms_tracking_error_um', float('nan')):.2f} | {s.get('speed_ripple_mm_s', float('nan')):.2f} | "
                     f"{s['X']['mean_um']:+.2f} |")
    return lines
