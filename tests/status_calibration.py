"""Measurement behind docs/math.md §6.1's note on the goodness-of-fit test (not collected by pytest): how often an
accurate near-field ML fix is flagged ``threshold``.

``python -m tests.status_calibration``: a UAA of M = 4 on radii 1.5 and 3 km (``theta0`` 0.1), the emitter on the
bearing 0.5 rad at 0, 1/4, 1/2, 1 and 2 radii from the centre, ``paper_noise()``, 200 snapshots each (seed 1).
Prints per case the status counts of ``localize_ml``, which test flagged the ``threshold`` fixes (the
goodness-of-fit set, the likelihood-ratio tests, other) and how many fixes have a NEES above the chi2_2 99.9% point
13.82 under their own reported covariance: a flag on a fix whose error its covariance describes is a false flag.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np

from tdoa.estimators.ml import localize_ml
from tdoa.geometry import uaa
from tdoa.measurement import simulate_tdoa
from tdoa.noise import paper_noise

NOISE = paper_noise()
RADII, OFFSETS, SNAPSHOTS = (1500.0, 3000.0), (0.0, 0.25, 0.5, 1.0, 2.0), 200


def scan() -> None:
    for radius in RADII:
        sensors = uaa(4, radius, theta0=0.1)
        for off in OFFSETS:
            x = off * radius * np.array([math.cos(0.5), math.sin(0.5)])
            rng = np.random.default_rng(1)
            status, why, over = Counter(), Counter(), 0
            for _ in range(SNAPSHOTS):
                r = localize_ml(simulate_tdoa(sensors, x, NOISE, rng=rng), sensors, NOISE)
                status[r.status.code] += 1
                e = r.position - x
                over += float(e @ np.linalg.solve(r.covariance, e)) > 13.82
                if r.status.code == "threshold":
                    why["goodness-of-fit" if "goodness" in r.detail else "likelihood" if "likelihood" in r.detail
                        else "other"] += 1  # fmt: skip
            print(f"UAA {radius:.0f} m, emitter {off * radius:.0f} m from the centre: {dict(status)}; threshold by "
                  f"{dict(why)}; NEES > 13.82 in {over} of {SNAPSHOTS}")  # fmt: skip


if __name__ == "__main__":
    scan()
