"""DIR/report.html: the same document as report.md in one self-contained file (figures
embedded as base64 PNG), to mail or attach to a ticket."""

from __future__ import annotations

import base64
import html
import re
from pathlib import Path

from .figures import DrawnFigure
from .report import Document, Figure, Table, document, run_info

STYLE = """body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:0.6em 0 1.2em}td,th{border:1px solid #ccc;padding:3px 8px;text-align:left}
th{background:#f3f3f3}td.bad{color:#b00;font-weight:bold}td.good{color:#070}
figure{margin:1em 0}figure img{max-width:100%}figcaption{font-style:italic;color:#555}"""


def write_html_report(directory: Path, summary: dict, figures: dict[str, DrawnFigure] | None = None) -> Path:
    """report.html, with the figures the plan drew (rig/figures.py) embedded."""
    figures = figures or {}
    doc = document(summary, run_info(directory), {name: drawn.caption for name, drawn in figures.items()})
    path = Path(directory) / "report.html"
    path.write_text(render_html(doc, {name: drawn.png for name, drawn in figures.items()}))
    return path


def render_html(doc: Document, figures: dict[str, bytes]) -> str:
    head = (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{_text(doc.title)}</title>"
            f"<style>{STYLE}</style></head><body>")
    parts = [head, f"<h1>{_text(doc.title)}</h1>"]
    for block in doc.blocks:
        if isinstance(block, tuple):
            parts.append(f"<h{block[0]}>{_text(block[1])}</h{block[0]}>")
        elif isinstance(block, str):
            parts.append(f"<p>{_text(block)}</p>")
        elif isinstance(block, list):
            parts.append("<ul>" + "".join(f"<li>{_text(item)}</li>" for item in block) + "</ul>")
        elif isinstance(block, Table):
            parts.append(table_html(block))
        elif isinstance(block, Figure) and block.name in figures:
            data = base64.b64encode(figures[block.name]).decode("ascii")
            parts.append(f"<figure><img alt=\"{html.escape(block.caption)}\" src=\"data:image/png;base64,{data}\">"
                         f"<figcaption>{_text(block.caption)}</figcaption></figure>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def table_html(table: Table) -> str:
    head = "".join(f"<th>{_text(h)}</th>" for h in table.header)
    body = "".join("<tr>" + "".join(_cell(cell) for cell in row) + "</tr>" for row in table.rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _cell(cell: str) -> str:
    mark = {"FAIL": "bad", "fail": "bad", "not reproduced": "bad", "regressed": "bad",
            "pass": "good", "reproduced": "good", "improved": "good"}.get(cell)
    return f"<td class=\"{mark}\">{_text(cell)}</td>" if mark else f"<td>{_text(cell)}</td>"


def _text(markdown: str) -> str:
    """Escape, then the two Markdown marks the report's sentences use: **bold** and `code`."""
    text = html.escape(markdown)
    text = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", text)
    text = re.sub(r"\*(.+?)\*", r"<em>\1</em>", text)
    return re.sub(r"`(.+?)`", r"<code>\1</code>", text)
