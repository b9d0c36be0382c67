"""Report folders: an HTML page with plots and tables, and ``summary.json``.

A report is a list of :class:`Section` objects; each holds paragraphs, tables and images
(paths relative to the report folder). Nothing here knows what a study computes.
"""

from __future__ import annotations

import html
import json
import math
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np


@dataclass
class Table:
    """A table: a header row and rows of cells (numbers are formatted with ``fmt``)."""

    header: list[str]
    rows: list[list[Any]]
    caption: str = ""
    fmt: str = ".4g"


@dataclass
class Section:
    """One section of the page.

    Attributes:
        title: the heading.
        paragraphs: text paragraphs (plain text, escaped; a newline starts a new line).
        tables: tables shown after the paragraphs.
        images: image paths relative to the report folder.
        links: (label, relative path) pairs, e.g. a 3-D view HTML file.
    """

    title: str
    paragraphs: list[str] = field(default_factory=list)
    tables: list[Table] = field(default_factory=list)
    images: list[str] = field(default_factory=list)
    links: list[tuple[str, str]] = field(default_factory=list)


def _cell(value: Any, fmt: str) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (float, np.floating)):
        return "n/a" if not math.isfinite(value) else format(float(value), fmt)
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return html.escape(str(value))


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, bool)


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")


def clean_for_json(value: Any) -> Any:
    """Replace non-finite floats with ``None`` (JSON has no NaN), recursively."""
    if isinstance(value, dict):
        return {k: clean_for_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean_for_json(v) for v in value]
    if isinstance(value, (float, np.floating)) and not math.isfinite(float(value)):
        return None
    return value


def write_report(folder: str | Path, title: str, sections: list[Section],
                 summary: dict[str, Any]) -> Path:
    """Write ``index.html`` and ``summary.json`` into ``folder``; return the page's path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "summary.json").write_text(
        json.dumps(clean_for_json(summary), indent=2, default=_json_default) + "\n",
        encoding="utf-8")
    stamp = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    parts = [
        "<!DOCTYPE html>", "<html><head><meta charset='utf-8'>",
        f"<title>{html.escape(title)}</title>",
        "<style>body{font-family:sans-serif;max-width:1400px;margin:2em auto;padding:0 1em}"
        "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;"
        "padding:3px 8px;text-align:right}th{background:#eee}td.text{text-align:left}"
        "img{max-width:100%;border:1px solid #ddd;margin:0.5em 0}caption{text-align:left;"
        "font-style:italic}p{line-height:1.4}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        f"<p>Generated {stamp}. Key figures: <a href='summary.json'>summary.json</a>. "
        "SI units and radians unless a column says otherwise.</p>",
    ]
    parts.append("<ul>" + "".join(f"<li><a href='#s{i}'>{html.escape(s.title)}</a></li>"
                                  for i, s in enumerate(sections)) + "</ul>")
    for i, section in enumerate(sections):
        parts.append(f"<h2 id='s{i}'>{html.escape(section.title)}</h2>")
        for paragraph in section.paragraphs:
            parts.append("<p>" + html.escape(paragraph).replace("\n", "<br>") + "</p>")
        for table in section.tables:
            parts.append("<table>")
            if table.caption:
                parts.append(f"<caption>{html.escape(table.caption)}</caption>")
            parts.append("<tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in table.header)
                         + "</tr>")
            for row in table.rows:
                parts.append("<tr>" + "".join(
                    f"<td>{_cell(c, table.fmt)}</td>" if _is_number(c)
                    else f"<td class='text'>{_cell(c, table.fmt)}</td>" for c in row)
                    + "</tr>")
            parts.append("</table>")
        for label, target in section.links:
            parts.append(f"<p><a href='{html.escape(target)}'>{html.escape(label)}</a></p>")
        for image in section.images:
            parts.append(f"<img src='{html.escape(image)}' alt='{html.escape(image)}'>")
    parts.append("</body></html>")
    page = folder / "index.html"
    page.write_text("\n".join(parts) + "\n", encoding="utf-8")
    return page
