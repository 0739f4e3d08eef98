"""Plain data the renderers consume: claims, tables, and the report as a whole."""

from __future__ import annotations

from dataclasses import dataclass, field

from .plotting import FigureItem

__all__ = ["VERDICTS", "Claim", "Link", "Table", "Section", "Report"]

#: The allowed verdicts, strongest agreement first. "inconclusive": the 95% interval straddles the rule's
#: threshold; "inconclusive across seeds": the seeds of a study give different verdicts.
VERDICTS = (
    "holds",
    "holds with correction",
    "inconclusive",
    "inconclusive across seeds",
    "differs",
    "false",
    "not run",
)


@dataclass(frozen=True)
class Link:
    """A link: ``target`` is a repository path (``tests/...``) or ``#<figure key>``."""

    label: str
    target: str


@dataclass(frozen=True)
class Claim:
    """One row of the claims table.

    ``measured`` holds the numbers (with their 95% intervals for Monte Carlo rows), ``rule`` the
    stated rule that turns them into ``verdict``; ``links`` the tests and figures behind it;
    ``seeds`` the root seeds of the results the row was measured on (empty: no simulation).
    """

    key: str
    where: str
    statement: str
    measured: str
    verdict: str
    links: tuple[Link, ...] = ()
    runs: int | None = None
    rule: str = ""
    seeds: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(f"verdict must be one of {VERDICTS}; got {self.verdict!r}")
        object.__setattr__(self, "links", tuple(lk if isinstance(lk, Link) else Link(*lk) for lk in self.links))


@dataclass(frozen=True)
class Table:
    """A table of plain-text cells (a cell may also be a tuple of :class:`Link`)."""

    columns: tuple[str, ...]
    rows: tuple[tuple[object, ...], ...]
    caption: str = ""


@dataclass(frozen=True)
class Section:
    """A group of figures under one heading (one paper section)."""

    key: str
    title: str
    intro: str
    figures: tuple[FigureItem, ...]


@dataclass(frozen=True)
class Report:
    """Everything the HTML and Markdown renderers need."""

    title: str
    built: str  # UTC time stamp and build duration
    results_dir: str
    banner: tuple[str, ...]  # warnings at the top (missing studies, smoke results)
    missing: tuple[tuple[str, str, str], ...]  # (study, section, reason)
    claims: tuple[Claim, ...]
    sections: tuple[Section, ...]
    errata_md: str
    provenance: tuple[Table, ...]
    performance: Table | None
    performance_note: str
    definitions: tuple[str, ...] = field(default_factory=tuple)
    faults: Table | None = None  # the "Numerical faults" table (tdoa.report.faults)
    fault_notes: tuple[tuple[str, str], ...] = ()  # (fault kind, what it counts)
    screenshots: tuple[str, ...] = ()  # screenshots/*.png under the output folder (nox -s screenshots)
