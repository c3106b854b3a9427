"""The proximity graph's connectivity and Fiedler value lambda_2 (pure numpy/scipy).

The graph has the pairs the sensor sees (d <= R_s), listed both ways; its
Laplacian is unweighted. :func:`fiedler_value` computes lambda_2 of one graph
from nothing; :class:`GraphMetrics` follows a run's graphs, one per state, and
spends on each only what is new in it (docs/performance.md has the profiles).
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix, diags, identity
from scipy.sparse.csgraph import connected_components

# Up to this many agents a dense eigensolve is cheapest; above it, a sparse
# shift-invert Lanczos on the Laplacian (O(edges) per iteration, not O(N^3)).
DENSE_FIEDLER_MAX = 64
# The run's lambda_2 (GraphMetrics): LOBPCG on a block of the lowest non-constant
# eigenvectors (a square grid's lambda_2 is double: a block of one would crawl),
# stopped at this residual per unit of the Laplacian's scale (its largest degree); the
# eigenvalue's error is of the order of the residual squared.
BLOCK = 3
TOLERANCE = 1e-8
MAX_ITERATIONS = 40
# A solve that took more iterations than this says the preconditioner's graph is too
# far from the current one: the next graph gets a new factorisation.
STALE_AFTER = 12
SHIFT = 1e-3


def fiedler_value(n: int, pi: np.ndarray, pj: np.ndarray) -> float:
    """lambda_2 of the Laplacian of the graph with directed pairs (pi, pj) listed both ways."""
    if n < 2:
        return 0.0
    if n <= DENSE_FIEDLER_MAX:
        lap = np.zeros((n, n))
        lap[pi, pj] = -1.0
        lap[np.arange(n), np.arange(n)] = -lap.sum(axis=1)
        return float(np.linalg.eigvalsh(lap)[1])
    if not is_connected(n, pi, pj):
        return 0.0  # exact: lambda_2 = 0 iff the graph is disconnected
    from scipy.sparse.linalg import LinearOperator, eigsh

    # Shift-invert about -s: the two largest eigenvalues of (L + sI)^-1 are 1/s (the
    # constant vector) and 1/(lambda_2 + s). A symmetric minimum-degree ordering makes
    # the factorisation ~2x cheaper than SuperLU's default; a fixed start vector keeps
    # the iteration (and so the last bits) reproducible.
    shift = SHIFT
    lu = shifted_lu(laplacian(n, pi, pj))
    inverse = LinearOperator((n, n), matvec=lu.solve, dtype=np.float64)
    values = eigsh(inverse, k=2, which="LM", v0=np.linspace(1.0, 2.0, n),
                   return_eigenvectors=False)
    return float(np.sort(1.0 / values)[1] - shift)


def is_connected(n: int, pi: np.ndarray, pj: np.ndarray) -> bool:
    """Whether the graph is connected, by its components (exact, unlike lambda_2 > 0 in floats)."""
    if n < 2:
        return True
    if n <= DENSE_FIEDLER_MAX:
        # Reachability by repeated squaring: log2(n) small matrix products.
        reach = np.eye(n)
        reach[pi, pj] = 1.0
        while True:
            grown = ((reach @ reach) > 0).astype(np.float64)
            if np.array_equal(grown, reach):
                return bool(reach[0].all())
            reach = grown
    graph = coo_matrix((np.ones(len(pi)), (pi, pj)), shape=(n, n))
    count, _ = connected_components(graph, directed=False)
    return bool(count == 1)


def laplacian(n: int, pi: np.ndarray, pj: np.ndarray) -> csr_matrix:
    adj = coo_matrix((np.ones(len(pi)), (pi, pj)), shape=(n, n)).tocsr()
    return (diags(np.asarray(adj.sum(axis=1)).ravel()) - adj).tocsr()


def shifted_lu(lap: csr_matrix) -> Any:
    """SuperLU of L + sI (s = SHIFT): symmetric positive definite, so no pivoting is
    needed; a symmetric minimum-degree ordering makes it ~2x cheaper than the default."""
    from scipy.sparse.linalg import splu

    n = lap.shape[0]
    return splu((lap + SHIFT * identity(n)).tocsc(), permc_spec="MMD_AT_PLUS_A",
                options={"SymmetricMode": True})


class GraphMetrics:
    """Connectivity and lambda_2 of a run's proximity graphs, one state after another.

    Both are functions of the graph alone, and from one state to the next the graph
    mostly stays the same, or changes by a few pairs crossing R_s:

    * an unchanged graph costs one comparison of its pairs: the same numbers;
    * a changed one is solved by LOBPCG from the last graph's eigenvectors, with the
      factorisation of a recent graph's L + sI as preconditioner (for that graph
      the exact inverse, for its neighbours in time nearly): a few iterations of
      O(edges) each, where a factorisation from nothing costs ~5x more at 10,000
      agents. A preconditioner that needed many iterations is renewed; a solve
      that does not converge is done again from nothing (:func:`fiedler_value`).

    Up to DENSE_FIEDLER_MAX agents the dense solve is exact and cheap: it is used
    as it is. Above, lambda_2 agrees with :func:`fiedler_value` to ~1e-13
    (relative) and its last bits depend on the graphs before it (the warm start):
    the run computes the same graphs in the same order in either mode, so both
    modes log the same bits.
    """

    def __init__(self, n: int) -> None:
        self.n = n
        self._graph: tuple[np.ndarray, np.ndarray] | None = None
        self._connected = False
        self._fiedler: float | None = None  # of the last graph, once asked for
        self._lu: Any = None  # the preconditioner
        self._block: np.ndarray | None = None  # the last graph's eigenvectors (n, BLOCK)
        self.computed = 0  # graphs whose lambda_2 was computed (the rest were reused)
        self.factorised = 0  # preconditioners built

    def connected(self, pi: np.ndarray, pj: np.ndarray) -> bool:
        self._see(pi, pj)
        return self._connected

    def fiedler(self, pi: np.ndarray, pj: np.ndarray) -> float:
        """lambda_2, exactly 0.0 for a disconnected graph."""
        self._see(pi, pj)
        if self._fiedler is None:
            self.computed += 1
            self._fiedler = self._lambda_2(pi, pj) if self._connected else 0.0
        return self._fiedler

    def _see(self, pi: np.ndarray, pj: np.ndarray) -> None:
        last = self._graph
        if last is not None and ((pi is last[0] and pj is last[1]) or (
                np.array_equal(pi, last[0]) and np.array_equal(pj, last[1]))):
            return  # the same arrays again (connected, then fiedler), or the same graph
        self._graph = (pi, pj)  # the sensor's, never written to
        self._connected = is_connected(self.n, pi, pj)
        self._fiedler = None
        if not self._connected:
            # Reconnected, the graph's lowest modes need not be near the old ones (its
            # Fiedler vector becomes the cut between the parts): start afresh then.
            self._block = None

    def _lambda_2(self, pi: np.ndarray, pj: np.ndarray) -> float:
        if self.n <= DENSE_FIEDLER_MAX:
            return fiedler_value(self.n, pi, pj)
        lap = laplacian(self.n, pi, pj)
        if self._lu is None:
            self._factor(lap)
        solved = self._solve(lap)
        if solved is None:  # the preconditioner is too far off: one more try on this graph
            self._factor(lap)
            solved = self._solve(lap)
        if solved is None:
            self._block = None
            return fiedler_value(self.n, pi, pj)
        value, iterations = solved
        if iterations > STALE_AFTER:
            self._lu = None
        return value

    def _factor(self, lap: csr_matrix) -> None:
        self.factorised += 1
        self._lu = shifted_lu(lap)

    def _solve(self, lap: csr_matrix) -> tuple[float, int] | None:
        """(lambda_2, iterations) by LOBPCG, or None if it did not converge."""
        from scipy.sparse.linalg import LinearOperator, lobpcg

        n = self.n
        lu = self._lu
        start = self._block
        if start is None:  # fixed, so that the run is reproducible
            start = np.random.default_rng(0).standard_normal((n, BLOCK))
        tol = TOLERANCE * float(lap.diagonal().max())
        precondition = LinearOperator((n, n), matvec=lu.solve, matmat=lu.solve,
                                      dtype=np.float64)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # not converging is checked below
            values, vectors, history = lobpcg(
                lap, start, M=precondition, Y=np.ones((n, 1)), tol=tol,
                maxiter=MAX_ITERATIONS, largest=False, retResidualNormsHistory=True)
        k = int(np.argmin(values))
        x = vectors[:, k]
        residual = float(np.linalg.norm(lap @ x - values[k] * x) / np.linalg.norm(x))
        if not residual <= tol:
            return None
        self._block = vectors
        return float(values[k]), len(history)
