"""Render the report model once, to Markdown (jinja2), and convert that Markdown to the HTML page (markdown-it-py).

``report.md`` is :data:`Report` through ``templates/report.md.j2``. ``index.html`` is the same
Markdown parsed by markdown-it-py (CommonMark + tables) with four render rules: figures are
embedded as base64 PNG (``figures/*.png``; the page stays self-contained), every table
sits in a horizontally scrollable wrapper, the claims table gets a class for its column
widths, and a bold verdict gets its colour class. ``templates/page.html.j2`` adds the head,
the CSS (responsive: no horizontal page overflow at desktop or phone widths) and the navigation.
"""

from __future__ import annotations

import base64
import os
import re
from pathlib import Path

from jinja2 import Environment, PackageLoader, StrictUndefined
from markdown_it import MarkdownIt

from .model import VERDICTS, Link, Report, Table

__all__ = ["link_href", "markdown_text", "markdown_to_html", "render_html", "render_markdown"]

_MD_SPECIAL = str.maketrans({c: "\\" + c for c in "\\`*<|"})
#: ``_`` starts emphasis only at a word boundary, ``]`` a link only when ``(`` or ``[`` follows.
_MD_CONTEXT = re.compile(r"(?<!\w)_|_(?!\w)|\](?=[(\[])")


def link_href(target: str, out_dir: Path, repo_root: Path | None) -> str | None:
    """``#key`` stays an anchor; a repository path becomes relative to ``out_dir`` (None if the file is absent)."""
    if target.startswith("#"):
        return target
    if repo_root is None or not (repo_root / target).exists():
        return None
    return Path(os.path.relpath(repo_root / target, out_dir)).as_posix()


def markdown_text(value: object) -> str:
    """Plain text as Markdown: the characters Markdown would interpret are escaped."""
    return _MD_CONTEXT.sub(lambda m: "\\" + m.group(0), str(value).translate(_MD_SPECIAL))


def _cell(value: object) -> str:
    """A table cell: escaped text on one line."""
    return markdown_text(value).replace("\n", " ")


def _environment(out_dir: Path, repo_root: Path | None) -> Environment:
    env = Environment(
        loader=PackageLoader("tdoa.report", "templates"),
        autoescape=False,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
        undefined=StrictUndefined,
    )

    def link(target: str, label: str) -> str:
        href = link_href(target, out_dir, repo_root)
        shown = (
            f"{markdown_text(label)} (`{target}`)" if not target.startswith("#") and label != target else f"`{target}`"
        )
        if target.startswith("#"):
            shown = markdown_text(label)
        return f"[{shown}]({href})" if href else shown

    def links(items: tuple[Link, ...]) -> str:
        return ", ".join(link(lk.target, lk.label) for lk in items)

    def table(t: Table) -> str:
        lines = [f"*{_cell(t.caption)}*", ""] if t.caption else []
        lines.append("| " + " | ".join(_cell(c) for c in t.columns) + " |")
        lines.append("|" + "---|" * len(t.columns))
        for row in t.rows:
            cells = [links(v) if isinstance(v, tuple) else _cell(v) for v in row]
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"

    env.filters["text"] = markdown_text
    env.filters["cell"] = _cell
    env.globals.update(link=link, links=links, table=table)
    return env


def _shift_headings(markdown: str, by: int) -> str:
    """Demote every ATX heading of an included Markdown file by ``by`` levels (outside code fences)."""
    out, fence = [], False
    for line in markdown.splitlines():
        if line.lstrip().startswith("```"):
            fence = not fence
        if not fence and line.startswith("#"):
            hashes = len(line) - len(line.lstrip("#"))
            if line[hashes : hashes + 1] == " ":
                line = "#" * min(6, hashes + by) + line[hashes:]
        out.append(line)
    return "\n".join(out)


def render_markdown(report: Report, out_dir: Path, repo_root: Path | None) -> str:
    """``report.md``: the whole report as Markdown (figures as ``figures/<key>.png`` references)."""
    env = _environment(Path(out_dir), repo_root)
    errata = _shift_headings(report.errata_md.strip(), 2)
    return env.get_template("report.md.j2").render(report=report, errata=errata)


def _markdown_parser(out_dir: Path) -> MarkdownIt:
    md = MarkdownIt("commonmark", {"html": True}).enable("table")
    verdict_class = {v: "v-" + v.replace(" ", "-") for v in VERDICTS}

    def image(self, tokens, idx, options, env):
        tok = tokens[idx]
        src = str(tok.attrGet("src") or "")
        path = out_dir / src
        if src.startswith("figures/") and path.is_file():
            tok.attrSet("data-file", src)
            tok.attrSet("src", "data:image/png;base64," + base64.b64encode(path.read_bytes()).decode("ascii"))
        else:  # a screenshot: linked, shown as a thumbnail, not embedded
            tok.attrSet("loading", "lazy")
            tok.attrSet("class", "shot")
        return self.image(tokens, idx, options, env)

    def table_open(self, tokens, idx, options, env):
        head = [t.content for t in tokens[idx : idx + 12] if t.type == "inline"]
        if head[:1] == ["where"]:
            tokens[idx].attrSet("class", "claims")
        return '<div class="table-wrap">' + self.renderToken(tokens, idx, options, env)

    def table_close(self, tokens, idx, options, env):
        return self.renderToken(tokens, idx, options, env) + "</div>\n"

    def strong_open(self, tokens, idx, options, env):
        nxt = tokens[idx + 1] if idx + 1 < len(tokens) else None
        if nxt is not None and nxt.type == "text" and nxt.content in verdict_class:
            tokens[idx].attrSet("class", "verdict " + verdict_class[nxt.content])
        return self.renderToken(tokens, idx, options, env)

    md.add_render_rule("image", image)
    md.add_render_rule("table_open", table_open)
    md.add_render_rule("table_close", table_close)
    md.add_render_rule("strong_open", strong_open)
    return md


def markdown_to_html(markdown: str, out_dir: Path) -> str:
    """Markdown (CommonMark + pipe tables + inline HTML anchors) to an HTML fragment, figures embedded."""
    return _markdown_parser(Path(out_dir)).render(markdown)


def render_html(report: Report, out_dir: Path, repo_root: Path | None, markdown: str | None = None) -> str:
    """``index.html``: the Markdown of :func:`render_markdown` (or ``markdown``) converted and framed."""
    md_text = render_markdown(report, out_dir, repo_root) if markdown is None else markdown
    nav = [("claims", "Claims"), ("figures", "Figures")]
    nav += [("screenshots", "Screenshots")] if report.screenshots else []
    nav += [("faults", "Numerical faults")] if report.faults is not None else []
    nav += [("errata", "Errata"), ("provenance", "Provenance"), ("performance", "Performance")]
    nav += [("definitions", "Definitions")]
    env = Environment(loader=PackageLoader("tdoa.report", "templates"), autoescape=True, undefined=StrictUndefined)
    body = markdown_to_html(md_text, Path(out_dir))
    return env.get_template("page.html.j2").render(title=report.title, nav=nav, body=body)
