"""estimator_efficiency: asymptotic efficiency against the CRLB, the tidy schema, determinism, validation."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from tdoa import uaa
from tdoa.estimators.efficiency import default_geometries, estimator_efficiency
from tdoa.estimators.result import Status

UAA = {"uaa_3km": (uaa(4, 3000.0), np.zeros(2))}


def test_asymptotic_efficiency_uaa_3km_sigma0_10():
    """UAA M = 4 at 3 km, sigma0 = 10 m, 1000 trials: RMSE/sqrt(tr CRLB) in [0.9, 1.05] (ML), [0.9, 1.25] (SDP)."""
    # With 1000 trials the MSE of a 2-D Gaussian error has a relative standard error of about
    # 1/sqrt(1000) = 3.2%, so an efficient unbiased estimator's RMSE ratio is 1 +- 0.03 at 2 sigma;
    # below 0.9 means bias (the raw relaxation, which shrinks toward its guess, scores 0.22 here).
    # At most one trial may be non-OK.
    df = estimator_efficiency(sigma0s=(10.0,), geometries=UAA, n_trials=1000, seed=20240601)
    ratio = df.set_index("estimator")["efficiency_ratio"]
    assert 0.9 <= ratio["ml"] <= 1.05, ratio.to_dict()
    assert 0.9 <= ratio["sdp"] <= 1.25, ratio.to_dict()
    assert (df["n_ok"] >= 999).all(), df[["estimator", "n_ok"]].to_dict()


def test_schema_counts_and_determinism():
    """Tidy schema, counts summing to n_trials, same seed -> same frame (timing aside) serial or in processes,
    new seed -> new RMSE."""
    kw = {"sigma0s": (10.0, 100.0), "n_trials": 6, "estimators": ("sdp", "closed_form", "ml")}
    a = estimator_efficiency(seed=3, **kw)
    b = estimator_efficiency(seed=3, executor="processes", **kw)  # the cells in 2 worker processes
    c = estimator_efficiency(seed=4, **kw)
    assert len(a) == len(default_geometries()) * 2 * 3
    counts = [f"n_{s.code}" for s in Status if s is not Status.OK]
    expected = ["geometry", "M", "sigma0", "estimator", "bound", "n_trials", "n_ok", "rmse", "bias", "crlb_rmse"]
    expected += ["crlb_rmse_j1", "efficiency_ratio", "efficiency_ratio_j1", "crlb_rmse_target"]
    expected += ["efficiency_ratio_target", "n_finite", "rmse_all", "efficiency_ratio_all", "efficiency_ratio_all_j1"]
    expected += ["efficiency_ratio_all_target", "median_solve_time_s", *counts]
    assert list(a.columns) == expected
    assert dict(zip(a["estimator"], a["bound"], strict=True)) == {"sdp": "J1", "closed_form": "J1", "ml": "J1+J2"}
    target = np.where(a["bound"] == "J1", a["crlb_rmse_j1"], a["crlb_rmse"])
    np.testing.assert_allclose(a["efficiency_ratio_all_target"], a["rmse_all"] / target)
    assert (a["n_finite"] >= a["n_ok"]).all()
    np.testing.assert_array_equal(a[["n_ok", *counts]].sum(axis=1), a["n_trials"])
    pd.testing.assert_frame_equal(a.drop(columns="median_solve_time_s"), b.drop(columns="median_solve_time_s"))
    assert not np.allclose(a["rmse"], c["rmse"], equal_nan=True)
    assert (a["crlb_rmse_j1"] >= a["crlb_rmse"]).all()  # J1 alone carries less information than J1 + J2
    np.testing.assert_allclose(a["efficiency_ratio"], a["rmse"] / a["crlb_rmse"])


def test_options_reach_the_estimators():
    """Per-estimator options are passed through: an SDP stopped after 2 Clarabel iterations counts as not converged."""
    opts = {"sdp": {"solver_options": {"max_iter": 2}}}
    df = estimator_efficiency(sigma0s=(10.0,), geometries=UAA, n_trials=3, estimators=("sdp",), options=opts)
    assert df["n_not_converged"].item() == 3 and df["n_ok"].item() == 0 and np.isnan(df["rmse"].item())


@pytest.mark.parametrize(
    ("kwargs", "param"),
    [
        ({"sigma0s": (10.0, -1.0)}, "sigma0s"),
        ({"sigma0s": ()}, "sigma0s"),
        ({"n_trials": 0}, "n_trials"),
        ({"estimators": ("sdp", "music")}, "estimators"),
        ({"geometries": {"bad": (np.zeros((4, 3)), np.zeros(2))}}, "sensors"),
        ({"geometries": {"bad": np.zeros(3)}}, r"geometries\['bad'\]"),
        ({"options": {"kalman": {}}}, "options"),
        ({"sigma0s": ("ten",)}, "sigma0s"),
        ({"geometries": [("a", (np.zeros((4, 2)), np.zeros(2)))]}, "geometries"),
        ({"options": {"ml": 3}}, "options"),
        ({"seed": -1}, "seed"),
        ({"snr0_db": "loud"}, "snr0_db"),
        ({"executor": "threads"}, "executor"),
    ],
)
def test_bad_arguments_raise_naming_the_parameter(kwargs, param):
    """Malformed arguments raise ValueError naming the parameter before any trial runs."""
    with pytest.raises(ValueError, match=rf"^{param}"):
        estimator_efficiency(**kwargs)
