"""NEES and the chi-square bands of tdoa.consistency, checked against numpy and Monte Carlo draws."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from tdoa.consistency import chi2_band, median_band, median_per_step, nees


def test_nees_equals_the_quadratic_form():
    """nees(e, P) = e^T P^-1 e (rel 1e-10: P's condition number is below ~1e3) for random SPD P; singular P: inf."""
    rng = np.random.default_rng(0)
    for _ in range(20):
        s = rng.uniform(1, 1e4)
        A = rng.normal(size=(2, 2)) * s
        P, e = A @ A.T + 0.05 * s**2 * np.eye(2), rng.normal(size=2) * 100
        assert nees(e, P) == pytest.approx(e @ np.linalg.solve(P, e), rel=1e-10)
    assert nees(np.ones(2), np.ones((2, 2))) == np.inf


def test_chi2_band_is_the_central_interval():
    """chi2_band(2) is the 2.5% and 97.5% points of chi-square(2): -2 ln(0.975) and -2 ln(0.025)."""
    lo, hi = chi2_band(2, 0.95)
    assert lo == pytest.approx(-2 * np.log(0.975), rel=1e-12) and hi == pytest.approx(-2 * np.log(0.025), rel=1e-12)


@pytest.mark.parametrize("n", [1, 7, 50, 150])
def test_median_band_covers_simulated_medians(n):
    """The median of n chi-square(2) draws falls inside median_band(n) in 95% of 4000 trials, at 3 seeds
    (binomial sd of the coverage 0.34%: margin 1.5% is 4.4 sd; even n uses the continuous interpolation)."""
    lo, hi = median_band(n)
    for seed in range(3):
        med = np.median(np.random.default_rng(seed).chisquare(2, size=(4000, n)), axis=1)
        assert abs(np.mean((med >= lo) & (med <= hi)) - 0.95) <= 0.015


def test_median_per_step_groups_and_bands():
    """median_per_step: the median over the finite values per (policy, step), n the finite count, the band for n."""
    df = pd.DataFrame({
        "policy": ["a"] * 6, "step": [1, 1, 1, 2, 2, 2], "t": [0.0] * 3 + [1.0] * 3,
        "nees": [1.0, 3.0, np.nan, 2.0, 5.0, np.inf],
    })  # fmt: skip
    out = median_per_step(df)
    assert out["median"].tolist() == [2.0, 5.0] and out["n"].tolist() == [2, 3]
    (lo2, hi2), (lo3, hi3) = median_band(2), median_band(3)
    assert out["lo"].tolist() == [lo2, lo3] and out["hi"].tolist() == [hi2, hi3]
    with pytest.raises(ValueError, match="missing columns"):
        median_per_step(df.drop(columns="t"))


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: chi2_band(0), "dof must be an integer >= 1"),
        (lambda: chi2_band(2, 1.5), "level must be a probability"),
        (lambda: median_band(0), "n must be an integer >= 1"),
    ],
)
def test_bad_input(call, match):
    """Bad arguments raise ValueError naming the parameter."""
    with pytest.raises(ValueError, match=match):
        call()


def test_recording_logs_the_consistency_series(tmp_path):
    """log_study writes consistency/P/{nees,nis,lo,hi}: log10 of median_per_step's median and band (float32)."""
    import dataclasses

    from rerun.chunk import RrdReader

    from tdoa.rerun_log import close_file_recording, log_study, open_file_recording, study_blueprint
    from tdoa.scenario import paper_scenario
    from tdoa.simulate import run_monte_carlo

    sc = dataclasses.replace(paper_scenario(), n_steps=6)
    df = run_monte_carlo(sc, ("straight",), n_runs=3, seed=0, executor="serial", progress=False)
    path = tmp_path / "c.rrd"
    rec = open_file_recording("tdoa_test", "c", path, study_blueprint(["straight"]))
    log_study(rec, df, description_md="x")
    close_file_recording(rec, path)
    logged = {}
    for c in RrdReader(path).stream().to_chunks():
        if c.entity_path.startswith("/consistency/") and not c.is_static:
            b = c.to_record_batch()
            logged[c.entity_path] = dict(zip(b.column("step").to_pylist(), b.column("Scalars:scalars").to_pylist(),
                                             strict=True))  # fmt: skip
    assert set(logged) == {f"/consistency/straight/{s}" for s in ("nees", "nis", "lo", "hi")}
    for col, key in (("nees", "median"), ("nis", "median"), ("nees", "lo"), ("nees", "hi")):
        m = median_per_step(df, col).dropna(subset=[key])
        got = logged[f"/consistency/straight/{col if key == 'median' else key}"]
        assert sorted(got) == m["step"].tolist()
        np.testing.assert_allclose([got[s][0] for s in sorted(got)], np.log10(m[key]), rtol=1e-6)


def test_consistency_figure(tmp_path):
    """consistency_figure draws a PNG from a frame with nees/nis; without them it says why ("not available")."""
    import dataclasses

    from tdoa.report.data import STUDIES, StudyData
    from tdoa.report.figures_consistency import consistency_figure
    from tdoa.scenario import paper_scenario
    from tdoa.simulate import run_monte_carlo

    sc = dataclasses.replace(paper_scenario(), n_steps=5)
    df = run_monte_carlo(sc, ("straight",), n_runs=2, seed=1, executor="serial", progress=False)
    spec = next(iter(STUDIES.values()))
    kw = dict(key="consistency", title="t", caption="c")
    item = consistency_figure(StudyData(spec, tmp_path, df=df), tmp_path, **kw)
    assert item.status == "ok" and (tmp_path / item.file).stat().st_size > 1000
    item = consistency_figure(StudyData(spec, tmp_path, df=df.drop(columns=["nees"])), tmp_path, **kw)
    assert item.status == "not available" and "nees" in item.note
