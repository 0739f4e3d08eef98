"""The Markdown twin of the HTML page: same content, figures as ``figures/<key>.png`` references."""

from __future__ import annotations

import re
from pathlib import Path

from .model import Claim, Link, Report, Table
from .plotting import FigureItem
from .render_html import link_href

__all__ = ["render_markdown"]


def _esc(value: object) -> str:
    """A table cell: pipes escaped, newlines flattened."""
    return str(value).replace("|", "\\|").replace("\n", " ")


def _links(links: tuple[Link, ...], out_dir: Path, repo_root: Path | None, figs: dict[str, FigureItem]) -> str:
    out = []
    for lk in links:
        if lk.target.startswith("#"):
            f = figs.get(lk.target[1:])
            out.append(f"[{lk.label}]({f.file})" if f and f.file else f"{lk.label} ({f.status if f else 'n/a'})")
        else:
            href = link_href(lk.target, out_dir, repo_root)
            out.append(f"[{lk.label}: `{lk.target}`]({href})" if href else f"{lk.label}: `{lk.target}`")
    return ", ".join(out)


def _table(t: Table, out_dir: Path, repo_root: Path | None, figs) -> list[str]:
    lines = [f"_{_esc(t.caption)}_", ""] if t.caption else []
    lines.append("| " + " | ".join(_esc(c) for c in t.columns) + " |")
    lines.append("|" + "---|" * len(t.columns))
    for row in t.rows:
        cells = [
            _esc(_links(v, out_dir, repo_root, figs)) if isinstance(v, tuple) else _esc(v) for v in row
        ]  # links keep their own escaping
        lines.append("| " + " | ".join(cells) + " |")
    return [*lines, ""]


def _claims(claims: tuple[Claim, ...], out_dir: Path, repo_root: Path | None, figs) -> list[str]:
    lines = ["| where | the paper says | measured | verdict | runs | evidence |", "|---|---|---|---|---|---|"]
    for c in claims:
        how = f" _How: {c.definition}_" if c.definition else ""
        lines.append(
            f"| {_esc(c.where)} | {_esc(c.statement)} | {_esc(c.measured + how)} | **{c.verdict}** | "
            f"{'' if c.runs is None else c.runs} | {_esc(_links(c.links, out_dir, repo_root, figs))} |"
        )
    return [*lines, ""]


def _figure(f: FigureItem) -> list[str]:
    if f.status != "ok" or f.file is None:
        return [f"**{f.title}** — _{f.status}: {f.note}_ {f.caption}", ""]
    note = f" _{f.note}_" if f.note else ""
    return [f'<a id="{f.key}"></a>', f"![{f.title}]({f.file})", "", f"**{f.title}**. {f.caption}{note}", ""]


def render_markdown(report: Report, out_dir: Path, repo_root: Path | None) -> str:
    """The whole Markdown document as a string."""
    figs = {f.key: f for s in report.sections for f in s.figures}
    lines = [f"# {report.title}", "", f"{report.built} · results from `{report.results_dir}`", ""]
    lines += [f"> {b}" for b in report.banner] + ([""] if report.banner else [])
    lines += ["## Claims: what the paper says and what was measured", ""]
    lines += _claims(report.claims, out_dir, repo_root, figs)
    if report.missing:
        lines += ["### Studies not run", ""] + [f"- `{s}` ({sec}): {why}" for s, sec, why in report.missing] + [""]
    lines += ["## Figures", ""]
    for sec in report.sections:
        lines += [f"### {sec.title}", "", sec.intro, ""]
        for f in sec.figures:
            lines += _figure(f)
    if report.faults is not None:
        lines += ["## Numerical faults", ""] + _table(report.faults, out_dir, repo_root, figs)
        lines += [f"- `{kind}`: {what}" for kind, what in report.fault_notes] + [""]
    errata = re.sub(r"^(#{1,4}) ", lambda m: "#" * (len(m.group(1)) + 2) + " ", report.errata_md, flags=re.M)
    lines += ["## Errata", "", errata.strip(), ""]
    lines += ["## Provenance", ""]
    for t in report.provenance:
        lines += _table(t, out_dir, repo_root, figs)
    lines += ["## Performance", ""]
    if report.performance is None:
        lines += [report.performance_note, ""]
    else:
        lines += _table(report.performance, out_dir, repo_root, figs)
    lines += ["## Definitions", ""] + [f"- {d}" for d in report.definitions] + [""]
    return "\n".join(lines)
