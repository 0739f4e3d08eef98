"""Estimator efficiency (paper §3.2; issue 3): RMSE of the single-snapshot fixes against the CRLB over σ0.

Runs :func:`tdoa.estimators.estimator_efficiency` (SDP, Chan-Ho closed form, global ML)
for σ0 ∈ {1, 3, 10, 30, 100} m in two geometries, the paper's initial cluster (the far field:
emitter 11 km away, the threshold region, where the mean-only fixes collapse and only the ML
uses the range information in J2) and a UAA of M = 4 at 3 km (the asymptotic regime). The
frame keeps both bounds per cell (``crlb_rmse`` for J1 + J2, ``crlb_rmse_j1``) and names the
one each estimator targets (``bound``: J1 for the closed form and the SDP, J1 + J2 for the ML),
with RMSEs over the OK fixes and over all fixes (``rmse_all``). ``--runs`` is the number of
TDOA snapshots per (geometry, σ0) cell (default 1000); ``--steps`` does not apply. The 10 cells
run in local processes, one per core (``--executor serial``, or ``--smoke``, runs them in this
process); the frame is the same.

Writes ``OUT/estimator_efficiency/``: ``results.parquet`` (the estimator_efficiency frame),
``config.json``, ``manifest.json`` and ``estimator_efficiency.rrd``.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence

from tdoa.estimators.efficiency import estimator_efficiency
from tdoa.io import manifest, save_results
from tdoa.rerun_log import efficiency_blueprint, log_efficiency

from ._cli import build_parser, parse_args, record

STUDY = "estimator_efficiency"
SIGMA0S = (1.0, 3.0, 10.0, 30.0, 100.0)
ESTIMATORS = ("sdp", "closed_form", "ml")
RUNS = 1000
SMOKE_TRIALS = 20

DESCRIPTION = """# Estimator efficiency against the CRLB (paper §3.2)

**Setup.** One TDOA snapshot per trial, distance-dependent noise (σ0 at r ≤ r0 = 1 km,
SNR0 = 30 dB), σ0 ∈ {{1, 3, 10, 30, 100}} m; geometries: the paper's initial cluster
(`table1_start`, emitter at 11 km) and a UAA of M = 4 at 3 km (`uaa_3km`). Estimators:
the SDP relaxation (`sdp`), Chan-Ho closed form (`closed_form`), and the global ML (`ml`, the
SDP fix one of its starts); {trials} trials per cell, seed {seed}.

**What to look at.** The x axis is the timeline `log10_sigma0_mm_x1000` = 1000·log10(σ0 / 1 mm), a
logarithmic σ0 axis: 3000 is σ0 = 1 m, 3477 is 3 m, 4000 is 10 m, 4477 is 30 m, 5000 is 100 m (the
timeline `sigma0_mm`, σ0 in millimetres, gives the linear axis).
- *RMSE / sqrt(tr CRLB)*, over every finite fix, each estimator against the bound it targets: 1 is
  efficient. In the UAA all three sit near 1. In the far-field cluster the closed form and the SDP use
  the TDOA mean alone and target the J1 bound (they cannot exploit the variance term J2); the ML uses
  the full likelihood and targets J1 + J2. Few far-field fixes pass the estimators' checks (their
  status says the data admit an emitter far from the fix), and at σ0 = 100 m neither do the UAA's:
  the noise then grows to 3 km per range at 30 km, enough to explain its TDOAs from far away.
- *RMSE and sqrt(tr CRLB)* (J1 + J2) in metres, over every finite fix.
- *log10 RMSE and both bounds*: the same RMSEs with sqrt(tr CRLB) of J1 + J2 (black) and of J1 alone
  (grey), as log10 of metres (3 is 1 km, 5 is 100 km). In the far field the two bounds are {far_lo:.0f} to
  {far_hi:.0f} times apart. The ML's RMSE stays near J1 + J2 (below it at large σ0, where the search's
  range limit R_h = 30 km truncates the error and the unbiased bound does not apply); the SDP and
  closed-form fixes, far below the J1 bound, are not efficient estimates but fixes that collapse
  into the swarm: their error is about the emitter's distance (11 km) at small σ0.
"""


def main(argv: Sequence[str] | None = None) -> int:
    """Run the study (``python -m studies.estimator_efficiency --help``)."""
    parser = build_parser(f"python -m studies.{STUDY}", __doc__, runs=RUNS, steps=1)
    args = parse_args(parser, argv)
    trials = args.runs if (not args.smoke or args.rerun.runs is not None) else SMOKE_TRIALS
    t0 = time.perf_counter()
    df = estimator_efficiency(  # executor None: local processes, one per core
        sigma0s=SIGMA0S, n_trials=trials, seed=args.seed, estimators=ESTIMATORS, executor=args.executor
    )
    wall = time.perf_counter() - t0
    config = {"study": STUDY, "sigma0s": list(SIGMA0S), "estimators": list(ESTIMATORS), "n_trials": trials}
    folder = args.out / STUDY
    meta = manifest(seed=args.seed, wall_time_s=wall, study=STUDY, runs=trials, steps=1, smoke=args.smoke)
    save_results(folder, df, config, meta)
    far = df[df["geometry"] == "table1_start"]
    ratio = (far["crlb_rmse_j1"] / far["crlb_rmse"]).to_numpy(dtype=float)
    text = DESCRIPTION.format(trials=trials, seed=args.seed, far_lo=ratio.min(), far_hi=ratio.max())
    geometries = list(dict.fromkeys(df["geometry"].tolist()))
    blueprint = efficiency_blueprint(geometries, sorted(set(df["sigma0"])))
    record(STUDY, args, blueprint, lambda rec: log_efficiency(rec, df, description_md=text))
    print(f"{STUDY}: wrote {folder}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
