"""The reproduction report (issue 6): figures, claims, faults, errata, provenance and performance from saved results.

``build_report(results_dir, out_dir)`` reads ``results_dir/<study>/`` (``results.parquet``,
``config.json``, ``manifest.json``; written by the study scripts through :mod:`tdoa.io`) and
writes ``out_dir/index.html`` (self-contained: figures embedded as base64 PNG),
``out_dir/report.md`` (its Markdown twin) and ``out_dir/figures/*.png``. It never simulates;
a study without results shows "not run" in its figures and claims. Command line:
``python -m tdoa.report --results results --out reports/out``.

Modules: :mod:`.data` (loading), :mod:`.metrics` (RMSE, bearings, orbit onset),
:mod:`.figures_mc` / :mod:`.figures_static` (matplotlib on Agg canvases), :mod:`.claims`,
:mod:`.claims_sim`, :mod:`.theory` (the claims table), :mod:`.provenance` (parameters,
manifests, benchmarks), :mod:`.faults` (numerical faults per study and policy),
:mod:`.render_html` / :mod:`.render_md`, :mod:`.build`.
"""

from .build import build_report
from .data import STUDIES, load_studies
from .model import VERDICTS, Claim, Report

__all__ = ["STUDIES", "VERDICTS", "Claim", "Report", "build_report", "load_studies"]
