"""The self-contained HTML page: figures embedded as base64 PNG, inline CSS, no scripts, no network.

Also a small Markdown-to-HTML converter for ``reports/errata.md`` (headings, paragraphs,
pipe tables, inline code, bold, italics, links): enough for that file, stdlib only.
"""

from __future__ import annotations

import base64
import html
import os
import re
from pathlib import Path

from .model import Claim, Link, Report, Table
from .plotting import FigureItem

__all__ = ["render_html", "markdown_to_html", "link_href"]

_CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',Roboto,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;
line-height:1.45;color:#222}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:2em}
table{border-collapse:collapse;margin:1em 0;font-size:.86em;width:100%}
th,td{border:1px solid #ccc;padding:.3em .5em;vertical-align:top;text-align:left}th{background:#f3f3f3}
code{background:#f4f4f4;padding:0 .2em;border-radius:3px;font-size:.92em}
figure{margin:1.5em 0;border:1px solid #e3e3e3;padding:.6em}figure img{max-width:100%;height:auto}
figcaption{font-size:.9em;color:#444}.banner{background:#fff4d6;border:1px solid #e0b84c;padding:.6em 1em}
.verdict{font-weight:600;white-space:nowrap}.v-holds{color:#1a7f37}.v-holds-with-correction{color:#5a7f1a}
.v-differs{color:#b35900}.v-false{color:#c62828}.v-not-run{color:#777}.notrun{color:#777;font-style:italic}
.silent{background:#fff4d6}.caption{font-size:.88em;color:#555}.meta{color:#555;font-size:.9em}
"""


def link_href(target: str, out_dir: Path, repo_root: Path | None) -> str | None:
    """``#key`` stays an anchor; a repository path becomes relative to ``out_dir`` (None if the file is absent)."""
    if target.startswith("#"):
        return target
    if repo_root is None or not (repo_root / target).exists():
        return None
    return Path(os.path.relpath(repo_root / target, out_dir)).as_posix()


def _inline(text: str) -> str:
    """Escape ``text`` and render inline Markdown: `code`, **bold**, *em*, [label](url)."""
    parts = re.split(r"(`[^`]*`)", text)
    out = []
    for part in parts:
        if part.startswith("`") and part.endswith("`") and len(part) >= 2:
            out.append(f"<code>{html.escape(part[1:-1].replace(chr(92) + '|', '|'))}</code>")
            continue
        s = html.escape(part.replace("\\|", "|"))
        s = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", s)
        s = re.sub(r"(?<![\w*])\*(?!\s)(.+?)(?<!\s)\*(?![\w*])", r"<em>\1</em>", s)
        s = re.sub(r"\[([^\]]+)\]\(([^)\s]+)\)", r'<a href="\2">\1</a>', s)
        out.append(s)
    return "".join(out)


def _split_row(line: str) -> list[str]:
    cells = re.split(r"(?<!\\)\|", line.strip())
    if cells and cells[0] == "":
        cells = cells[1:]
    if cells and cells[-1] == "":
        cells = cells[:-1]
    return [c.strip() for c in cells]


def markdown_to_html(text: str, *, heading_offset: int = 0) -> str:
    """Convert the Markdown subset of ``reports/errata.md`` to HTML."""
    blocks, para, lines = [], [], text.splitlines()

    def flush():
        if para:
            blocks.append(f"<p>{_inline(' '.join(para))}</p>")
            para.clear()

    i = 0
    while i < len(lines):
        line = lines[i]
        if m := re.match(r"^(#{1,6})\s+(.*)$", line):
            flush()
            level = min(6, len(m.group(1)) + heading_offset)
            blocks.append(f"<h{level}>{_inline(m.group(2))}</h{level}>")
        elif line.lstrip().startswith("|"):
            flush()
            rows = []
            while i < len(lines) and lines[i].lstrip().startswith("|"):
                rows.append(_split_row(lines[i]))
                i += 1
            body = [r for r in rows[1:] if not all(re.fullmatch(r":?-{3,}:?", c) for c in r)]
            head = "".join(f"<th>{_inline(c)}</th>" for c in rows[0])
            trs = "".join("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>" for r in body)
            blocks.append(f"<table><thead><tr>{head}</tr></thead><tbody>{trs}</tbody></table>")
            continue
        elif not line.strip():
            flush()
        else:
            para.append(line.strip())
        i += 1
    flush()
    return "\n".join(blocks)


def _cell(value: object, out_dir: Path, repo_root: Path | None) -> str:
    if isinstance(value, tuple) and all(isinstance(v, Link) for v in value):
        return ", ".join(_link(v, out_dir, repo_root) for v in value)
    return html.escape(str(value))


def _link(lk: Link, out_dir: Path, repo_root: Path | None) -> str:
    href = link_href(lk.target, out_dir, repo_root)
    label = html.escape(lk.label)
    shown = f"{label} (<code>{html.escape(lk.target)}</code>)" if not lk.target.startswith("#") else label
    return f'<a href="{html.escape(href)}">{shown}</a>' if href else shown


def _table(t: Table, out_dir: Path, repo_root: Path | None, *, cls: dict[int, str] | None = None) -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in t.columns)
    body = []
    for row in t.rows:
        tds = []
        for j, v in enumerate(row):
            klass = ""
            if j == 2 and t.columns[2] == "source" and v == "paper silent":
                klass = ' class="silent"'
            tds.append(f"<td{klass}>{_cell(v, out_dir, repo_root)}</td>")
        body.append("<tr>" + "".join(tds) + "</tr>")
    cap = f'<p class="caption">{html.escape(t.caption)}</p>' if t.caption else ""
    return f"{cap}<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _claims(claims: tuple[Claim, ...], out_dir: Path, repo_root: Path | None) -> str:
    rows = []
    for c in claims:
        v = html.escape(c.verdict)
        vcls = "v-" + c.verdict.replace(" ", "-")
        definition = f'<br><span class="caption">How: {html.escape(c.definition)}</span>' if c.definition else ""
        rows.append(
            f'<tr id="claim-{html.escape(c.key)}"><td>{html.escape(c.where)}</td><td>{html.escape(c.statement)}</td>'
            f"<td>{html.escape(c.measured)}{definition}</td>"
            f'<td><span class="verdict {vcls}">{v}</span></td>'
            f"<td>{'' if c.runs is None else c.runs}</td><td>{_cell(c.links, out_dir, repo_root)}</td></tr>"
        )
    head = "".join(f"<th>{h}</th>" for h in ("where", "the paper says", "measured", "verdict", "runs", "evidence"))
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table>"


def _figure(f: FigureItem, out_dir: Path) -> str:
    cap = f"<strong>{html.escape(f.title)}</strong>. {html.escape(f.caption)}"
    if f.status != "ok" or f.file is None:
        return (
            f'<figure id="{html.escape(f.key)}"><p class="notrun">{html.escape(f.status)}: {html.escape(f.note)}</p>'
            f"<figcaption>{cap}</figcaption></figure>"
        )
    data = base64.b64encode((out_dir / f.file).read_bytes()).decode("ascii")
    note = f" <em>{html.escape(f.note)}</em>" if f.note else ""
    return (
        f'<figure id="{html.escape(f.key)}" data-file="{html.escape(f.file)}">'
        f'<img src="data:image/png;base64,{data}" alt="{html.escape(f.title)}">'
        f"<figcaption>{cap}{note} <code>{html.escape(f.file)}</code></figcaption></figure>"
    )


def render_html(report: Report, out_dir: Path, repo_root: Path | None) -> str:
    """The whole page as a string."""
    e = html.escape
    nav = [("claims", "Claims"), ("figures", "Figures")]
    nav += [("faults", "Numerical faults")] if report.faults is not None else []
    nav += [("errata", "Errata"), ("provenance", "Provenance")]
    nav += [("performance", "Performance"), ("definitions", "Definitions")]
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{e(report.title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{e(report.title)}</h1>",
        f'<p class="meta">{e(report.built)} · results from <code>{e(report.results_dir)}</code></p>',
    ]
    if report.banner:
        parts.append('<div class="banner">' + "".join(f"<p>{e(b)}</p>" for b in report.banner) + "</div>")
    parts.append("<nav><ul>" + "".join(f'<li><a href="#{k}">{v}</a></li>' for k, v in nav) + "</ul></nav>")
    parts.append('<section id="claims"><h2>Claims: what the paper says and what was measured</h2>')
    parts.append(_claims(report.claims, out_dir, repo_root))
    if report.missing:
        items = "".join(f"<li><code>{e(s)}</code> ({e(sec)}): {e(why)}</li>" for s, sec, why in report.missing)
        parts.append(f'<h3 id="missing">Studies not run</h3><ul>{items}</ul>')
    parts.append("</section>")
    parts.append('<section id="figures"><h2>Figures</h2>')
    for sec in report.sections:
        parts.append(f'<h3 id="sec-{e(sec.key)}">{e(sec.title)}</h3><p>{e(sec.intro)}</p>')
        parts.extend(_figure(f, out_dir) for f in sec.figures)
    parts.append("</section>")
    if report.faults is not None:
        notes = "".join(f"<li><code>{e(kind)}</code>: {e(what)}</li>" for kind, what in report.fault_notes)
        parts.append(f'<section id="faults"><h2>Numerical faults</h2>{_table(report.faults, out_dir, repo_root)}')
        parts.append(f"<ul>{notes}</ul></section>")
    parts.append(
        f'<section id="errata"><h2>Errata</h2>{markdown_to_html(report.errata_md, heading_offset=2)}</section>'
    )
    parts.append('<section id="provenance"><h2>Provenance</h2>')
    parts.extend(_table(t, out_dir, repo_root) for t in report.provenance)
    parts.append("</section>")
    parts.append('<section id="performance"><h2>Performance</h2>')
    if report.performance is None:
        parts.append(f"<p>{_inline(report.performance_note)}</p>")
    else:
        parts.append(_table(report.performance, out_dir, repo_root))
    parts.append("</section>")
    parts.append('<section id="definitions"><h2>Definitions</h2><ul>')
    parts.extend(f"<li>{e(d)}</li>" for d in report.definitions)
    parts.append("</ul></section></body></html>")
    return "\n".join(parts) + "\n"
