"""A self-contained HTML report: headline, warnings, tables, figures, in one file.

:class:`Report` is the small API every report is built with (runs, identification,
learning, ``pmol reproduce``, sweeps). The page it renders

* is one file: figures are embedded as ``data:`` URIs (PNG or SVG), the CSS is
  inline, there is no script and nothing is fetched (works offline, no CDN);
* reads on a phone (a single column that reflows, tables scroll sideways) and
  prints (print CSS: no background, figures never split across pages).

Example::

    from pmol.reports import Report

    rep = Report("Sweep of the robust filter cutoff",
                 question="Which cutoff keeps the shift below 1 m?")
    rep.headline([("best cutoff", "4 Hz"), ("RMS error", "12 mm")])
    rep.warnings(["two runs did not converge"])
    sec = rep.section("Results")
    sec.table(["cutoff (Hz)", "RMS error (m)"], [[2, 0.02], [4, 0.012]])
    sec.figure("sweep.png", "RMS error against the cutoff")
    rep.write("out/report.html")

Text given to the API is escaped; only :meth:`Section.html` takes markup as is.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pmol.errors import InputError

_CSS = """
:root { --fg: #1d232b; --muted: #5b6573; --line: #d9dee5; --accent: #1f5fbf;
  --warn-bg: #fff6e0; --warn-line: #e0a100; --ok: #2e7d32; --bad: #b3261e; }
* { box-sizing: border-box; }
html { -webkit-text-size-adjust: 100%; }
body { margin: 0; color: var(--fg); background: #fff;
  font: 16px/1.5 system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif; }
main { max-width: 62rem; margin: 0 auto; padding: 1rem 1rem 3rem; }
h1 { font-size: 1.6rem; line-height: 1.25; margin: 0.5rem 0 0.25rem; }
h2 { font-size: 1.25rem; margin: 2rem 0 0.5rem; padding-top: 0.5rem;
  border-top: 1px solid var(--line); }
h3 { font-size: 1.05rem; margin: 1.25rem 0 0.4rem; }
p.meta { color: var(--muted); margin: 0 0 1rem; font-size: 0.9rem; }
p.question { font-size: 1.1rem; margin: 0.5rem 0 1rem; }
p.answer { font-size: 1.1rem; margin: 0 0 1rem; padding: 0.6rem 0.8rem;
  border-left: 4px solid var(--accent); background: #f3f6fb; }
nav.toc { font-size: 0.9rem; margin: 0 0 1rem; }
nav.toc a { margin-right: 0.8rem; white-space: nowrap; color: var(--accent); }
dl.headline { display: grid; grid-template-columns: repeat(auto-fit, minmax(11rem, 1fr));
  gap: 0.6rem; margin: 1rem 0; }
dl.headline div { border: 1px solid var(--line); border-radius: 6px; padding: 0.5rem 0.7rem; }
dl.headline dt { color: var(--muted); font-size: 0.8rem; }
dl.headline dd { margin: 0; font-size: 1.15rem; font-weight: 600; overflow-wrap: anywhere; }
.warnings { background: var(--warn-bg); border-left: 4px solid var(--warn-line);
  padding: 0.5rem 0.8rem 0.5rem 0.8rem; margin: 1rem 0; }
.warnings h2 { border: 0; margin: 0.2rem 0 0.3rem; padding: 0; font-size: 1.1rem; }
.warnings ul { margin: 0.2rem 0; padding-left: 1.2rem; }
.none { color: var(--ok); }
.ok { color: var(--ok); font-weight: 600; }
.bad { color: var(--bad); font-weight: 600; }
.table-wrap { overflow-x: auto; margin: 0.5rem 0 1rem; }
table { border-collapse: collapse; font-size: 0.9rem; min-width: 50%; }
caption { text-align: left; color: var(--muted); padding-bottom: 0.3rem; caption-side: top; }
th, td { border-bottom: 1px solid var(--line); padding: 0.3rem 0.6rem; text-align: left;
  vertical-align: top; }
th { background: #f5f7fa; font-weight: 600; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
figure { margin: 1rem 0 1.5rem; }
figure img { display: block; width: 100%; height: auto; max-width: 100%;
  border: 1px solid var(--line); border-radius: 4px; }
figcaption { color: var(--muted); font-size: 0.9rem; margin-top: 0.3rem; }
pre { background: #f5f7fa; padding: 0.6rem 0.8rem; overflow-x: auto; font-size: 0.8rem;
  border-radius: 4px; }
a { color: var(--accent); }
details summary { cursor: pointer; color: var(--accent); margin: 0.5rem 0; }
@media (max-width: 40rem) {
  body { font-size: 15px; } main { padding: 0.6rem; } h1 { font-size: 1.3rem; }
  th, td { padding: 0.25rem 0.4rem; }
}
@media print {
  body { font-size: 10.5pt; } main { max-width: none; padding: 0; }
  nav.toc { display: none; } a { color: inherit; text-decoration: none; }
  figure, table, .warnings, dl.headline { break-inside: avoid; page-break-inside: avoid; }
  h2 { break-after: avoid; page-break-after: avoid; }
  figure img { border: 0; }
  .table-wrap { overflow: visible; }
  pre { white-space: pre-wrap; }
  details > pre { display: block; }
}
"""

_MIME = {".png": "image/png", ".svg": "image/svg+xml", ".jpg": "image/jpeg", ".jpeg": "image/jpeg"}


def format_number(value: Any, digits: int = 4) -> str:
    """A number as text: ``digits`` significant digits, ``-`` for missing, text as is."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "n/a"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return f"{value:.{digits}g}"
    return str(value)


def figure_data_uri(
    path: str | os.PathLike | None = None, data: bytes | None = None, kind: str = "png"
) -> str:
    """A ``data:`` URI of an image file (PNG, SVG, JPEG) or of ``data`` bytes."""
    if path is not None:
        p = Path(path)
        kind = p.suffix.lower().lstrip(".")
        data = p.read_bytes()
    if data is None:
        raise ValueError("figure_data_uri needs a path or data")
    mime = _MIME.get(f".{kind}")
    if mime is None:
        raise ValueError(f"cannot embed a .{kind} figure (PNG, SVG or JPEG only)")
    return f"data:{mime};base64,{base64.b64encode(data).decode('ascii')}"


def _esc(text: Any) -> str:
    return html.escape(str(text), quote=True)


def _slug(text: str) -> str:
    s = "".join(c.lower() if c.isalnum() else "-" for c in text)
    return "-".join(p for p in s.split("-") if p) or "section"


@dataclass
class Section:
    """One ``<h2>`` section of a :class:`Report`; add content in order."""

    title: str
    id: str
    parts: list[str] = field(default_factory=list)

    def paragraph(self, text: str, css: str | None = None) -> Section:
        """A paragraph of plain text (escaped)."""
        cls = f' class="{_esc(css)}"' if css else ""
        self.parts.append(f"<p{cls}>{_esc(text)}</p>")
        return self

    def subheading(self, text: str) -> Section:
        """An ``<h3>`` inside the section."""
        self.parts.append(f"<h3>{_esc(text)}</h3>")
        return self

    def bullets(self, items: Sequence[str]) -> Section:
        """A bulleted list of plain-text items."""
        if items:
            lis = "".join(f"<li>{_esc(i)}</li>" for i in items)
            self.parts.append(f"<ul>{lis}</ul>")
        return self

    def table(
        self,
        header: Sequence[str],
        rows: Sequence[Sequence[Any]],
        caption: str | None = None,
        digits: int = 4,
    ) -> Section:
        """A table; numbers are right-aligned with ``digits`` significant digits."""
        head = "".join(f'<th scope="col">{_esc(h)}</th>' for h in header)
        body = []
        for row in rows:
            cells = []
            for v in row:
                num = isinstance(v, (int, float)) and not isinstance(v, bool)
                cls = ' class="num"' if num else ""
                cells.append(f"<td{cls}>{_esc(format_number(v, digits))}</td>")
            body.append("<tr>" + "".join(cells) + "</tr>")
        cap = f"<caption>{_esc(caption)}</caption>" if caption else ""
        self.parts.append(
            f'<div class="table-wrap"><table>{cap}<thead><tr>{head}</tr></thead>'
            f"<tbody>{''.join(body)}</tbody></table></div>"
        )
        return self

    def facts(self, rows: Sequence[tuple[str, Any]], caption: str | None = None) -> Section:
        """A two-column table of ``(name, value)`` facts (no header row)."""
        body = "".join(
            f'<tr><th scope="row">{_esc(k)}</th><td>{_esc(format_number(v))}</td></tr>'
            for k, v in rows
        )
        cap = f"<caption>{_esc(caption)}</caption>" if caption else ""
        self.parts.append(
            f'<div class="table-wrap"><table>{cap}<tbody>{body}</tbody></table></div>'
        )
        return self

    def details(self, summary: str, text: str) -> Section:
        """Preformatted text folded under a summary line (opens on click, prints open)."""
        self.parts.append(
            f"<details><summary>{_esc(summary)}</summary><pre>{_esc(text)}</pre></details>"
        )
        return self

    def figure(
        self,
        image: str | os.PathLike | bytes,
        caption: str | None = None,
        alt: str | None = None,
        kind: str = "png",
    ) -> Section:
        """An embedded figure from an image file (PNG, SVG, JPEG) or bytes of ``kind``."""
        if isinstance(image, bytes):
            uri = figure_data_uri(data=image, kind=kind)
            name = caption or "figure"
        else:
            uri = figure_data_uri(image)
            name = Path(image).name
        cap = f"<figcaption>{_esc(caption)}</figcaption>" if caption else ""
        self.parts.append(
            f'<figure><img src="{uri}" alt="{_esc(alt or caption or name)}" '
            f'loading="eager" decoding="sync">{cap}</figure>'
        )
        return self

    def code(self, text: str) -> Section:
        """Preformatted text (a scenario file, a model file)."""
        self.parts.append(f"<pre>{_esc(text)}</pre>")
        return self

    def link(self, href: str, text: str) -> Section:
        """A paragraph with one relative link (to a file beside the report)."""
        self.parts.append(f'<p><a href="{_esc(href)}">{_esc(text)}</a></p>')
        return self

    def html(self, markup: str) -> Section:
        """Raw markup, inserted as is (the caller escapes)."""
        self.parts.append(markup)
        return self

    def render(self) -> str:
        return f'<section id="{self.id}"><h2>{_esc(self.title)}</h2>{"".join(self.parts)}</section>'


class Report:
    """A report page under construction.

    Parameters
    ----------
    title
        The page's ``<h1>``.
    question
        The question the run answers, in one sentence.
    meta
        A line of small print under the title (tool version, date, folder).
    """

    def __init__(self, title: str, question: str | None = None, meta: str | None = None) -> None:
        self.title = title
        self.question = question
        self.meta = meta
        self.answer: str | None = None
        self._headline: list[tuple[str, str]] = []
        self._warnings: list[str] | None = None
        self._sections: list[Section] = []

    def set_answer(self, text: str) -> Report:
        """The short answer to :attr:`question`, shown under it."""
        self.answer = text
        return self

    def headline(self, items: Sequence[tuple[str, Any]]) -> Report:
        """The headline numbers: ``(label, value)`` pairs shown as tiles."""
        self._headline += [(str(k), format_number(v)) for k, v in items]
        return self

    def warnings(self, items: Sequence[str]) -> Report:
        """Every warning, in plain words (an empty list says "no warnings")."""
        self._warnings = (self._warnings or []) + [str(w) for w in items]
        return self

    def section(self, title: str) -> Section:
        """Add and return a new section (its anchor is made from the title)."""
        base = _slug(title)
        taken = {s.id for s in self._sections}
        sid, n = base, 2
        while sid in taken:
            sid, n = f"{base}-{n}", n + 1
        sec = Section(title, sid)
        self._sections.append(sec)
        return sec

    def render(self) -> str:
        """The complete HTML document."""
        from pmol import __version__

        meta = self.meta or (
            f"pmol {__version__}, built {_dt.datetime.now().strftime('%Y-%m-%d %H:%M')}"
        )
        out = [
            "<!DOCTYPE html>",
            '<html lang="en"><head><meta charset="utf-8">',
            '<meta name="viewport" content="width=device-width, initial-scale=1">',
            '<link rel="icon" href="data:,">',
            f"<title>{_esc(self.title)}</title><style>{_CSS}</style></head><body><main>",
            f"<h1>{_esc(self.title)}</h1>",
            f'<p class="meta">{_esc(meta)}</p>',
        ]
        if self.question:
            out.append(f'<p class="question"><strong>Question.</strong> {_esc(self.question)}</p>')
        if self.answer:
            out.append(f'<p class="answer"><strong>Answer.</strong> {_esc(self.answer)}</p>')
        if self._headline:
            tiles = "".join(
                f"<div><dt>{_esc(k)}</dt><dd>{_esc(v)}</dd></div>" for k, v in self._headline
            )
            out.append(f'<dl class="headline">{tiles}</dl>')
        if self._warnings is not None:
            if self._warnings:
                lis = "".join(f"<li>{_esc(w)}</li>" for w in self._warnings)
                out.append(
                    f'<div class="warnings" id="warnings"><h2>Warnings '
                    f"({len(self._warnings)})</h2><ul>{lis}</ul></div>"
                )
            else:
                out.append('<p class="none" id="warnings">No warnings.</p>')
        if len(self._sections) > 1:
            links = "".join(f'<a href="#{s.id}">{_esc(s.title)}</a>' for s in self._sections)
            out.append(f'<nav class="toc">{links}</nav>')
        out += [s.render() for s in self._sections]
        out.append("</main></body></html>\n")
        return "\n".join(out)

    def write(self, path: str | os.PathLike) -> Path:
        """Write the page to ``path`` atomically; returns the path."""
        from pmol.io import atomic_write_text

        path = Path(path)
        atomic_write_text(path, self.render())
        return path


_FIG_EXT = (".svg", ".png")


def figure_files(directory: Path) -> dict[str, Path]:
    """Figure stem -> file in ``directory`` (SVG preferred over PNG; PDF is not embeddable)."""
    out: dict[str, Path] = {}
    for ext in reversed(_FIG_EXT):
        for p in sorted(directory.glob(f"*{ext}")):
            out[p.stem] = p
    return out


def load_json(path: Path) -> Any:
    """A JSON file pmol wrote; an InputError naming it if it is not valid JSON."""
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(
            str(path), "a JSON file written by pmol", f"invalid JSON ({exc})"
        ) from None
