"""Linear solves of the stiffness check: P1 by smoothed aggregation, P2 by a two-level
preconditioner whose coarse level is the P1 problem on the same mesh.

For order 2 the quadratic nodes of a straight-sided mesh contain the linear ones, so the
linear space is a subspace: with P the interpolation of corner displacements to every
node (corners 1, midpoints ½ + ½), ``A1 = Pᵀ A2 P`` is exactly the P1 stiffness matrix
(assembled directly: cheaper than the product) and ``b1 = Pᵀ b2`` its load. The
preconditioner of the P2 conjugate gradients is the symmetric two-level cycle: one
damped block-Jacobi step (3 × 3 node blocks), the P1 correction by one
smoothed-aggregation V-cycle (pyamg, six rigid-body modes), one damped block-Jacobi step.

Measured on a 52,544-tet bolt plate (232k P2 unknowns): pyamg's smoothed aggregation
on the P2 matrix alone took 97 iterations, the two-level cycle 39 (30 with an exact
coarse solve). On a 200 x 10 x 10 cantilever (90,575 tets, 489k P2 unknowns) an exact
coarse solve (SuperLU) saved 6 of 49 iterations and its factorisation cost three times
the whole solve; two Jacobi steps each side saved 3 of 50. The P2 matrix is kept as its
upper block triangle (:class:`SymmetricBlocks`, half the memory of scipy's BSR and twice
as fast a product) and the P1 V-cycle is run by hand on CSR (:class:`_VCycle`); with CG
stopped at a 1e-6 energy estimate (39 iterations) one P2 analysis of the cantilever took
9.5-11.8 s CPU against 19.5-21.8 s before (alternating runs, load 4.3-4.9), the energy
2.2e-7 from the 1e-8 solve's.
"""

from __future__ import annotations

import time
from typing import Any

import numba as nb
import numpy as np

from pipeline.tolerances import STIFFNESS_DIRECT_MAX_DOFS, STIFFNESS_ENERGY_RTOL

__all__ = ["SolveFailed", "SymmetricBlocks", "solve_linear", "solve_quadratic",
           "rigid_body_modes"]

_MAX_ITERATIONS = 1000
#: steps whose terms estimate the energy error of the iterate that many steps back
_ERROR_DELAY = 5


class SolveFailed(RuntimeError):
    """The system is singular (a body not held) or the solve gave non-finite values."""


def rigid_body_modes(points: np.ndarray) -> np.ndarray:
    """(3n, 6) translations and rotations of node-major (x, y, z per node) unknowns."""
    n = len(points)
    modes = np.zeros((3 * n, 6))
    for c in range(3):
        modes[c::3, c] = 1.0
    for k, (i, j) in enumerate(((0, 1), (1, 2), (2, 0))):  # about z, x, y
        modes[i::3, 3 + k] = -points[:, j]
        modes[j::3, 3 + k] = points[:, i]
    return modes


def _direct(a: Any, rhs: list[np.ndarray]) -> list[np.ndarray]:
    import scipy.sparse.linalg as spla

    try:
        lu = spla.splu(a.tocsc(), permc_spec="MMD_AT_PLUS_A")
    except RuntimeError as exc:  # "Factor is exactly singular": a mechanism
        raise SolveFailed(f"The stiffness matrix is singular ({exc}); "
                          "a body is not held by the supports.") from None
    xs = [lu.solve(b) for b in rhs]
    if not all(np.all(np.isfinite(x)) for x in xs):
        raise SolveFailed("The direct solve gave non-finite displacements.")
    return xs


@nb.njit(cache=True)
def _symmetric_matvec(indptr: np.ndarray, indices: np.ndarray, data: np.ndarray,
                      x: np.ndarray, y: np.ndarray) -> None:
    """y = K x from the 3 × 3 blocks on and above K's block diagonal (``data`` (9 b,)
    row-major blocks): each off-diagonal block serves its row and, transposed, its column."""
    y[:] = 0.0
    for i in range(len(indptr) - 1):
        u0, u1, u2 = x[3 * i], x[3 * i + 1], x[3 * i + 2]
        s0 = s1 = s2 = 0.0
        for t in range(indptr[i], indptr[i + 1]):
            j, o = 3 * indices[t], 9 * t
            x0, x1, x2 = x[j], x[j + 1], x[j + 2]
            s0 += data[o] * x0 + data[o + 1] * x1 + data[o + 2] * x2
            s1 += data[o + 3] * x0 + data[o + 4] * x1 + data[o + 5] * x2
            s2 += data[o + 6] * x0 + data[o + 7] * x1 + data[o + 8] * x2
            if j != 3 * i:
                y[j] += data[o] * u0 + data[o + 3] * u1 + data[o + 6] * u2
                y[j + 1] += data[o + 1] * u0 + data[o + 4] * u1 + data[o + 7] * u2
                y[j + 2] += data[o + 2] * u0 + data[o + 5] * u1 + data[o + 8] * u2
        y[3 * i] += s0
        y[3 * i + 1] += s1
        y[3 * i + 2] += s2


class SymmetricBlocks:
    """A symmetric matrix held as its 3 × 3 blocks on and above the block diagonal (a BSR
    matrix from ``stiffness_matrix(..., upper=True)``, sorted rows, the diagonal block
    first). ``@`` reads half the memory of the full BSR matrix: on the 90,575-tet
    cantilever (P2, 489k unknowns, 18.5M stored blocks of 35.5M) 15 ms against scipy's
    32 ms for the full matrix (CPU, load 4)."""

    def __init__(self, upper: Any) -> None:
        self.shape = upper.shape
        self.indptr = np.ascontiguousarray(upper.indptr, np.int64)
        self.indices = np.ascontiguousarray(upper.indices, np.int32)
        self.data = np.ascontiguousarray(upper.data, np.float64).reshape(-1)
        n = len(self.indptr) - 1
        if n and not np.array_equal(self.indices[self.indptr[:-1]], np.arange(n)):
            raise ValueError("every row must start with its diagonal block")

    def __matmul__(self, x: np.ndarray) -> np.ndarray:
        y = np.empty_like(x)
        _symmetric_matvec(self.indptr, self.indices, self.data, x, y)
        return y

    def diagonal_blocks(self) -> np.ndarray:
        return self.data.reshape(-1, 3, 3)[self.indptr[:-1]]

    def full(self) -> Any:
        """The whole matrix (CSR): upper + its transpose − the block diagonal."""
        from scipy.sparse import block_diag, bsr_matrix

        u = bsr_matrix((self.data.reshape(-1, 3, 3), self.indices, self.indptr),
                       shape=self.shape).tocsr()
        return (u + u.T - block_diag(list(self.diagonal_blocks()), format="csr")).tocsr()


class _VCycle:
    """One V-cycle of pyamg's smoothed-aggregation hierarchy (six rigid-body modes as the
    near-null space), applied by hand: one symmetric Gauss-Seidel sweep on CSR before and
    after each coarse correction, the coarsest level by sparse LU.

    pyamg's own cycle (``aspreconditioner``) smooths BSR levels by block Gauss-Seidel,
    which measured 52 ms a forward sweep on the 77k-unknown P1 level of the 90,575-tet
    cantilever against 2.7 ms for the point sweep on CSR, and checks residual norms it
    does not need: 80-95 ms a cycle against 27 ms, the same P2 iteration counts (50).
    The prolongation is smoothed with 'local' weighting (a row-sum bound of the spectral
    radius instead of pyamg's Arnoldi estimate: set-up 2.2 -> 0.9 s, 74 -> 75 iterations
    to 1e-11); the rigid-body modes are not relaxed first (``improve_candidates``: four
    block Gauss-Seidel sweeps, the same 50 iterations without). The coarsest LU is made
    here (a singular one raises RuntimeError), not pyamg's dense pseudo-inverse:
    coarsening stalled at 2442 unknowns on the knuckle, whose SVD took 10 s of a 15 s
    solve.
    """

    def __init__(self, a1: Any, points1: np.ndarray) -> None:
        import pyamg
        from pyamg.relaxation.relaxation import gauss_seidel
        from scipy.sparse.linalg import splu

        ml = pyamg.smoothed_aggregation_solver(
            a1.tobsr(blocksize=(3, 3)), B=rigid_body_modes(points1), max_coarse=500,
            smooth=("jacobi", {"omega": 4.0 / 3.0, "weighting": "local"}),
            improve_candidates=None,
            coarse_solver="splu")  # not used: the coarsest level is factorised below
        self.levels = [(lv.A.tocsr(), lv.P.tocsr(), lv.R.tocsr()) for lv in ml.levels[:-1]]
        self.coarse = splu(ml.levels[-1].A.tocsc())
        self._smooth = gauss_seidel
        self.a = self.levels[0][0] if self.levels else ml.levels[-1].A.tocsr()

    def __call__(self, b: np.ndarray, level: int = 0) -> np.ndarray:
        if level == len(self.levels):
            return self.coarse.solve(b)
        a, p, r = self.levels[level]
        x = np.zeros_like(b)
        self._smooth(a, x, b, iterations=1, sweep="symmetric")
        x += p @ self(r @ (b - a @ x), level + 1)
        self._smooth(a, x, b, iterations=1, sweep="symmetric")
        return x


def _hierarchy(a1: Any, points1: np.ndarray) -> _VCycle:
    return _VCycle(a1, points1)


def _cg(a: Any, b: np.ndarray, precondition: Any) -> tuple[np.ndarray, int]:
    """Preconditioned conjugate gradients from zero, stopped on the energy.

    The energy norm of the error of iterate k is ``‖x − xk‖²_A = Σ_{j ≥ k} αj (rj, zj)``
    (Hestenes & Stiefel; Strakoš & Tichý 2002 for its use as an estimate): once ``d`` more
    steps are done, their ``d`` terms bound it from below, and ``bᵀx`` → ``‖x‖²_A`` = 2 U.
    The iteration stops when that estimate, relative to ``bᵀx``, is below
    STIFFNESS_ENERGY_RTOL: the strain energy ``½ bᵀx`` is then that close to the
    converged one (the energy is what the check reports; its error is quadratic in the
    displacement's, so a residual test would do far more steps than the energy needs).
    """
    x = np.zeros_like(b)
    r = b.copy()
    z = precondition(r)
    p = z.copy()
    rz = float(r @ z)
    terms: list[float] = []
    for k in range(_MAX_ITERATIONS):
        q = a @ p
        alpha = rz / float(p @ q)
        x += alpha * p
        r -= alpha * q
        terms.append(alpha * rz)
        if len(terms) >= _ERROR_DELAY and (
                sum(terms[-_ERROR_DELAY:]) <= STIFFNESS_ENERGY_RTOL * float(b @ x)):
            if not np.all(np.isfinite(x)):
                break
            return x, k + 1
        z = precondition(r)
        rz_next = float(r @ z)
        if not np.isfinite(rz_next):
            break
        p = z + (rz_next / rz) * p
        rz = rz_next
    raise SolveFailed(f"conjugate gradients did not converge ({len(terms)} iterations)")


def solve_linear(a1: Any, rhs: list[np.ndarray], points1: np.ndarray
                 ) -> tuple[list[np.ndarray], dict[str, Any]]:
    """Solutions of the P1 system ``a1`` (node-major, nodes at ``points1``) for each rhs."""
    t0 = time.perf_counter()
    if a1.shape[0] <= STIFFNESS_DIRECT_MAX_DOFS:
        return _direct(a1, rhs), {"method": "superlu", "seconds": time.perf_counter() - t0}
    try:
        v_cycle = _hierarchy(a1, points1)
        out = [_cg(v_cycle.a, b, v_cycle) for b in rhs]
        return [x for x, _ in out], {"method": "pyamg-sa-cg",
                                     "iterations": [k for _, k in out],
                                     "seconds": time.perf_counter() - t0}
    except (SolveFailed, RuntimeError):  # the coarsest LU found it singular, or no convergence
        xs = _direct(a1, rhs)
        return xs, {"method": "superlu (pyamg-sa-cg did not converge)",
                    "seconds": time.perf_counter() - t0}


def _block_diagonal_inverse(a: SymmetricBlocks) -> Any:
    from scipy.sparse import bsr_matrix

    n = a.shape[0] // 3
    return bsr_matrix((np.linalg.inv(a.diagonal_blocks()), np.arange(n), np.arange(n + 1)),
                      shape=a.shape)


#: power steps of the Jacobi weight's spectral radius (15 and 5 gave the same P2
#: iteration count on the 90k-tet cantilever, 49 and 48)
_POWER_STEPS = 8


def _jacobi_weight(a: SymmetricBlocks, d_inv: Any) -> float:
    """4 / (3 ρ(D⁻¹A)), ρ by power steps (the usual damping of Jacobi smoothing)."""
    v = np.random.default_rng(0).random(a.shape[0])
    rho = 1.0
    for _ in range(_POWER_STEPS):
        w = d_inv @ (a @ v)
        rho = float(np.linalg.norm(w) / np.linalg.norm(v))
        v = w / np.linalg.norm(w)
    return 4.0 / (3.0 * rho)


def solve_quadratic(a2: Any, a1: Any, p: Any, rhs: list[np.ndarray], points1: np.ndarray
                    ) -> tuple[list[np.ndarray], dict[str, Any]]:
    """Solutions of the P2 system for each rhs: ``a2`` its blocks on and above the block
    diagonal (``stiffness_matrix(..., upper=True)``); ``a1`` the whole P1 system on the
    same corners (nodes at ``points1``), ``p`` interpolates corner displacements to every
    node (``a1 = pᵀ a2 p``)."""
    t0 = time.perf_counter()
    a2 = SymmetricBlocks(a2)
    if a2.shape[0] <= STIFFNESS_DIRECT_MAX_DOFS:
        return _direct(a2.full(), rhs), {"method": "superlu",
                                         "seconds": time.perf_counter() - t0}
    r = p.T.tocsr()
    try:
        coarse = _hierarchy(a1, points1)
    except RuntimeError:
        coarse = None  # the coarse factorisation found the linear problem singular
    if coarse is not None:
        d_inv = _block_diagonal_inverse(a2)
        omega = _jacobi_weight(a2, d_inv)

        def two_level(res: np.ndarray) -> np.ndarray:
            x = omega * (d_inv @ res)
            x += p @ coarse(r @ (res - a2 @ x))
            x += omega * (d_inv @ (res - a2 @ x))
            return x

        setup = time.perf_counter() - t0
        try:
            out = [_cg(a2, b, two_level) for b in rhs]
            return [x for x, _ in out], {
                "method": "two-level-cg (P1 smoothed aggregation, block Jacobi)",
                "iterations": [k for _, k in out], "setup_seconds": setup,
                "seconds": time.perf_counter() - t0}
        except SolveFailed:
            pass
    xs = _direct(a2.full(), rhs)
    return xs, {"method": "superlu (two-level-cg did not converge)",
                "seconds": time.perf_counter() - t0}
