"""The reproduction report: figures, claims, faults, errata, provenance and performance from saved results.

``build_report(results_dir, out_dir)`` reads ``results_dir/<study>/`` (``results.parquet``,
``config.json``, ``manifest.json``; written by the study scripts through :mod:`tdoa.io`) and
writes ``out_dir/report.md`` (the report rendered once), ``out_dir/index.html`` (that Markdown
as a self-contained page: figures embedded as base64 PNG) and ``out_dir/figures/*.png``. It never simulates;
a study without results shows "not run" in its figures and claims. Command line:
``python -m tdoa.report --results results --out reports/out``.

Modules: :mod:`.data` (loading, extra seeds), :mod:`.figures_mc` / :mod:`.figures_static`
(matplotlib on Agg canvases), :mod:`.claims` (the claims table), :mod:`.theory` (theorem
rows: engine evidence and verdict rules, shared with ``tests/theorems/``), :mod:`.claims_sim`
(§5 rows) with :mod:`.bootstrap` (intervals and the interval rule), :mod:`.provenance`
(parameters, manifests, benchmarks), :mod:`.faults` (numerical faults per study and policy),
:mod:`.render` (jinja2 Markdown, then markdown-it-py HTML; templates in ``templates/``),
:mod:`.build`. Derivations: ``docs/math.md``.
"""

from .build import build_report
from .data import STUDIES, load_studies
from .model import VERDICTS, Claim, Report

__all__ = ["STUDIES", "VERDICTS", "Claim", "Report", "build_report", "load_studies"]
