"""The cached SDP relaxation for M sensors and its Clarabel solves (the machinery of :mod:`tdoa.estimators.sdp`).

The relaxation, the affine map from cvxpy Parameters to Clarabel's cone data, the per-thread
persistent solvers and the settings are described, with their measurements, in the docstring of
:mod:`tdoa.estimators.sdp`; :func:`~tdoa.estimators.sdp.localize_sdp` is the entry point.
"""

from __future__ import annotations

import functools
import threading
import warnings
from collections.abc import Mapping

import clarabel
import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from .result import Status

__all__ = ["SOLVER_DEFAULTS", "SdpModel", "check_solver_options", "sdp_model"]

_CLARABEL_STATUS = {"Solved": Status.OK, "AlmostSolved": Status.INACCURATE}
_CLARABEL_STATUS.update(dict.fromkeys(("MaxIterations", "MaxTime"), Status.NOT_CONVERGED))
#: Clarabel settings used unless ``solver_options`` overrides them. The rounding, not the interior
#: point, gives the accuracy, so the tolerances are 1e-6 (looser than Clarabel's default, which ends
#: some solves AlmostSolved) and iterative refinement of the KKT solves is off: faster calls, the same
#: fixes (docs/performance.md, "Design measurements"). Presolve and chordal decomposition off (they
#: find nothing to do here) so that a solver's data can be updated in place (tdoa.estimators.sdp).
SOLVER_DEFAULTS = {
    "tol_gap_abs": 1e-6,
    "tol_gap_rel": 1e-6,
    "tol_feas": 1e-6,
    "iterative_refinement_enable": False,
    "presolve_enable": False,
    "chordal_decomposition_enable": False,
}
#: Clarabel settings under which a solver's data cannot be updated (their defaults when not given).
_NO_UPDATES = {"presolve_enable": True, "chordal_decomposition_enable": True, "input_sparse_dropzeros": False}
_CVXPY_STATUS = {cp.OPTIMAL: Status.OK, cp.OPTIMAL_INACCURATE: Status.INACCURATE, cp.USER_LIMIT: Status.NOT_CONVERGED}


class SdpModel:
    """The relaxation for M sensors: the cvxpy problem and its cone data as an affine map.

    ``data(p) = D @ [p; 1]`` for the flat parameter vector ``p`` (see :meth:`parameters`)
    gives Clarabel's ``q`` and the values of ``A`` (fixed sparsity) and ``b``.
    """

    def __init__(self, M: int) -> None:
        n = M + 3
        self.M, self.n = M, n
        m = n * (n + 1) // 2
        rows, cols = np.triu_indices(n)
        idx = np.empty((n, n), dtype=np.intp)
        idx[rows, cols] = np.arange(m)
        idx[cols, rows] = np.arange(m)
        self.xindex = idx[:2, n - 1]  # W[i, j] = w[idx[i, j]]; x = W[:2, n-1]
        B = sp.csr_array((np.ones(n * n), (np.arange(n * n), idx.ravel())), shape=(n * n, m))
        self.w = w = cp.Variable(m)
        W = cp.reshape(B @ w, (n, n), order="C")
        iu, ju = np.triu_indices(M, 1)
        self.pairs = iu, ju
        self.pairs_list = iu.tolist(), ju.tolist()
        self.Q, self.q, self.C = cp.Parameter((M, M)), cp.Parameter(M), cp.Parameter()
        self.S, self.nsq = cp.Parameter((M, 2)), cp.Parameter(M)
        self.Ssum, self.Sdot = cp.Parameter((iu.size, 2)), cp.Parameter(iu.size)
        self.prox, self.prox_x0 = cp.Parameter(), cp.Parameter(2)
        x, r, Yrr = W[:2, n - 1], W[2 : 2 + M, n - 1], W[2 : 2 + M, 2 : 2 + M]
        tr = W[0, 0] + W[1, 1]
        constraints = [
            W >> 0,
            W[n - 1, n - 1] == 1,
            cp.diag(Yrr) == tr - 2 * (self.S @ x) + self.nsq,
            Yrr[iu, ju] >= tr - self.Ssum @ x + self.Sdot,
            r >= 0,
        ]
        objective = cp.sum(cp.multiply(self.Q, Yrr)) - 2 * (self.q @ r) + self.C * W[n - 1, n - 1]
        objective += self.prox * tr - 2 * (self.prox_x0 @ x)  # prox (E|x - x0|^2 - |x0|^2)
        self.problem = cp.Problem(cp.Minimize(objective), constraints)
        self._params = (self.Q, self.q, self.C, self.S, self.nsq, self.Ssum, self.Sdot, self.prox, self.prox_x0)
        self._probe()

    def set_parameters(self, p: np.ndarray) -> None:
        """Give every cvxpy Parameter its value from the flat vector ``p``."""
        k = 0
        for par in self._params:
            par.value = p[k : k + par.size].reshape(par.shape)
            k += par.size

    def _probe(self) -> None:
        """Read the affine map parameters -> cone data off cvxpy, one parameter entry at a time."""
        size = sum(par.size for par in self._params)
        cols = []
        for k in range(size + 1):
            p = np.zeros(size)
            if k < size:
                p[k] = 1.0
            self.set_parameters(p)
            data, _, _ = self.problem.get_problem_data(cp.CLARABEL, solver_opts={})
            cols.append((data["c"], data["A"].toarray(), data["b"]))
        c0, A0, b0 = cols[-1]
        mask = np.zeros(A0.shape, dtype=bool)
        for _, A, _ in cols:
            mask |= A != 0.0
        mask_t = mask.T  # CSC order: column-major
        jj, ii = np.nonzero(mask_t)
        self.A_struct = (ii, np.searchsorted(jj, np.arange(A0.shape[1] + 1)), A0.shape)
        blocks = [
            np.concatenate([c - c0 * (k < size), A.T[mask_t] - A0.T[mask_t] * (k < size), b - b0 * (k < size)])
            for k, (c, A, b) in enumerate(cols)
        ]
        self.D = np.stack(blocks, axis=1)  # rows: q | A values | b ; columns: parameters, then constant
        self.split = (c0.size, c0.size + ii.size)
        dims = data["dims"]
        if dims.soc or dims.exp or dims.p3d or getattr(dims, "pnd", None):
            raise RuntimeError(f"unexpected cones in the SDP relaxation: {dims}")
        self.cones = [clarabel.ZeroConeT(dims.zero), clarabel.NonnegativeConeT(dims.nonneg)]
        self.cones += [clarabel.PSDTriangleConeT(d) for d in dims.psd]
        self.P = sp.csc_matrix((c0.size, c0.size))
        self.A = sp.csc_matrix((np.zeros(ii.size), ii, self.A_struct[1]), shape=A0.shape)
        self.others = [np.delete(np.arange(self.M), k) for k in range(self.M)]
        self._lock = threading.Lock()  # guards the shared A buffer (Clarabel copies it at construction)
        self._local = threading.local()  # per-thread persistent solvers (see _persistent)

    def geometry(self, st: np.ndarray) -> np.ndarray:
        """The sensor part of the parameter vector: ``S``, ``|s_i|^2``, ``s_i + s_j``, ``s_i^T s_j`` (scaled)."""
        pts = st.tolist()  # scalar arithmetic: a few dozen numbers, several numpy calls' worth of overhead
        out = [c for p in pts for c in p]
        out += [x * x + y * y for x, y in pts]
        sdot = []
        for i, j in zip(*self.pairs_list, strict=True):
            (xi, yi), (xj, yj) = pts[i], pts[j]
            out += (xi + xj, yi + yj)
            sdot.append(xi * xj + yi * yj)
        return np.array(out + sdot + [0.0, 0.0, 0.0])

    def parameters(
        self, w: np.ndarray, zt: np.ndarray, ref: int, geometry: np.ndarray, prox: float, x0: np.ndarray
    ) -> np.ndarray:
        """Flat parameter vector for weights ``w (M,)`` (``1/sigma^2`` in scaled units) and ``zt (M-1,)``.

        ``Q = T^T Sigma^-1 T = diag(w) - w w^T / sum(w)`` (independent of ``ref``), ``q = T^T
        Sigma^-1 z``, ``C = z^T Sigma^-1 z`` with ``Sigma^-1 = diag(w') - w' w'^T / sum(w)``.
        """
        M = self.M
        p = np.empty(M * M + M + 1 + geometry.size)
        wt = float(w.sum())
        Q = p[: M * M].reshape(M, M)
        np.multiply.outer(w, w / -wt, out=Q)
        Q.flat[:: M + 1] += w
        others = self.others[ref]
        wo = w[others]
        eps = wo * zt
        eps -= wo * (float(eps.sum()) / wt)  # Sigma^-1 z
        q = p[M * M : M * M + M]
        q[others] = eps
        q[ref] = -float(eps.sum())
        p[M * M + M] = float(zt @ eps) + prox * float(x0 @ x0)
        p[M * M + M + 1 :] = geometry
        p[-3] = prox
        p[-2:] = prox * x0
        return p

    def solve(self, p: np.ndarray, settings: Mapping[str, object] | None, backend: str):
        """Solve at parameters ``p``: (x (2,) scaled or None, Status, Clarabel status string, iterations)."""
        if backend == "cvxpy":
            return self._solve_cvxpy(p, settings)
        data = self.D @ np.append(p, 1.0)
        i, j = self.split
        settings = dict(settings or {})
        iterations, retried = 0, ""
        try:
            persistent = self._persistent(settings)
            if persistent is not None:  # same KKT structure and equilibration: only the values change
                solver, A = persistent
                A.data[:] = data[i:j]
                solver.update(q=data[:i], A=A, b=data[j:])
                sol = solver.solve()
                name = str(sol.status).split(".")[-1]
                if _CLARABEL_STATUS.get(name, Status.SOLVER_FAILED) is not Status.SOLVER_FAILED:
                    return self._result(sol, name, 0, "")
                # Rare (1 of 2400 closed-loop solves): the reference equilibration did not suit this
                # problem. Solve it again with a solver equilibrated on its own data.
                iterations, retried = int(sol.iterations), f" (after {name} with updated data)"
            with self._lock:
                self.A.data[:] = data[i:j]
                solver = clarabel.DefaultSolver(self.P, data[:i], self.A, data[j:], self.cones, _options(settings))
            sol = solver.solve()
        except Exception as exc:  # Clarabel raises on internal failures (e.g. a factorisation panic)
            self._local.__dict__.pop("solvers", None)  # rebuild the persistent solvers from scratch
            return None, Status.SOLVER_FAILED, f"clarabel raised {type(exc).__name__}: {exc}", iterations
        return self._result(sol, str(sol.status).split(".")[-1], iterations, retried)

    def _result(self, sol, name: str, iterations: int, retried: str):
        status = _CLARABEL_STATUS.get(name, Status.SOLVER_FAILED)
        usable = status is Status.OK or status is Status.INACCURATE
        x = np.asarray(sol.x)[self.xindex] if usable else None
        return x, status, f"clarabel: {name}{retried}", iterations + int(sol.iterations)

    def _persistent(self, settings: dict):
        """This thread's ``(clarabel.DefaultSolver, A)`` for ``settings``, built on the canonical data; or None.

        Data updates need presolve, chordal decomposition and dropping of structural zeros off.
        The solver is built once per thread and settings from :meth:`canonical` (never from the
        first problem it meets), so its equilibration and therefore every result are the same
        whatever was solved before, in any thread or process.
        """
        if any(settings.get(key, default) for key, default in _NO_UPDATES.items()):
            return None
        cache = self._local.__dict__.setdefault("solvers", {})
        key = tuple(sorted((k, repr(v)) for k, v in settings.items()))
        if key not in cache:
            data = self.D @ np.append(self.canonical(), 1.0)
            i, j = self.split
            A = sp.csc_matrix((data[i:j], self.A_struct[0], self.A_struct[1]), shape=self.A_struct[2])
            cache[key] = clarabel.DefaultSolver(self.P, data[:i], A, data[j:], self.cones, _options(settings)), A
        return cache[key]

    def canonical(self) -> np.ndarray:
        """Parameters of a reference problem: unit-radius uniform array, equal weights, ``z = 0``, ``prox = 1e-2``."""
        M = self.M
        angles = 2.0 * np.pi * np.arange(M) / M
        st = np.stack([np.cos(angles), np.sin(angles)], axis=1)
        return self.parameters(np.ones(M), np.zeros(M - 1), 0, self.geometry(st), 1e-2, np.zeros(2))

    def _solve_cvxpy(self, p, settings):
        self.set_parameters(p)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # cvxpy warns on inaccurate solutions: that is our status
                self.problem.solve(solver=cp.CLARABEL, **dict(settings or {}))
        except cp.error.SolverError as exc:
            return None, Status.SOLVER_FAILED, f"cvxpy: {exc}", 0
        status = _CVXPY_STATUS.get(self.problem.status, Status.SOLVER_FAILED)
        usable = self.w.value is not None and (status is Status.OK or status is Status.INACCURATE)
        x = self.w.value[self.xindex] if usable else None
        return x, status, f"cvxpy: {self.problem.status}", int(self.problem.solver_stats.num_iters or 0)


def check_solver_options(options: object) -> None:
    """Raise ``ValueError`` naming the entry unless ``options`` is None or a mapping of ``clarabel.DefaultSettings``
    fields to values each field accepts (checked on a scratch settings object, before any solve)."""
    if options is None:
        return
    if not isinstance(options, Mapping):
        raise ValueError(f"solver_options must be a mapping of Clarabel settings; got {options!r}")
    scratch = clarabel.DefaultSettings()
    for key, value in options.items():
        if not isinstance(key, str) or not hasattr(scratch, key):
            raise ValueError(f"solver_options[{key!r}]: not a Clarabel setting (clarabel.DefaultSettings)")
        try:
            setattr(scratch, key, value)
        except (TypeError, ValueError, OverflowError) as exc:
            raise ValueError(f"solver_options[{key!r}] = {value!r}: {exc}") from exc


def _options(settings: Mapping[str, object]) -> clarabel.DefaultSettings:
    opts = clarabel.DefaultSettings()
    opts.verbose = False
    for key, value in settings.items():
        setattr(opts, key, value)
    return opts


@functools.cache
def sdp_model(M: int) -> SdpModel:
    """The cached relaxation for M sensors (built on first use: ~0.1-1 s)."""
    return SdpModel(M)
