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
coarse solve); Gauss–Seidel smoothing gave the same count as block Jacobi but a sweep
cost 4–7 matrix-vector products in pyamg. On a 200 x 10 x 10 cantilever (90,575 tets)
an exact coarse solve (SuperLU) saved 6 of 49 iterations and its factorisation cost
three times the whole solve. CG stops on its estimate of the energy's error
(:func:`_cg`): 49 iterations there instead of 119 to a 1e-6 relative residual, the
energies equal to 3e-9.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from pipeline.tolerances import STIFFNESS_DIRECT_MAX_DOFS, STIFFNESS_ENERGY_RTOL

__all__ = ["SolveFailed", "solve_linear", "solve_quadratic", "rigid_body_modes"]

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


def _hierarchy(a1: Any, points1: np.ndarray) -> Any:
    import pyamg

    # The coarsest level is solved by sparse LU, not pyamg's default dense pseudo-inverse:
    # coarsening stalled at 2442 unknowns on the knuckle, whose SVD took 10 s of a 15 s
    # solve (the LU: well under 1 s; same energies to 1e-14).
    return pyamg.smoothed_aggregation_solver(a1.tobsr(blocksize=(3, 3)),
                                             B=rigid_body_modes(points1), max_coarse=500,
                                             coarse_solver="splu")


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
        ml = _hierarchy(a1, points1)
        v_cycle = ml.aspreconditioner(cycle="V")
        a = ml.levels[0].A
        out = [_cg(a, b, v_cycle) for b in rhs]
        return [x for x, _ in out], {"method": "pyamg-sa-cg",
                                     "iterations": [k for _, k in out],
                                     "seconds": time.perf_counter() - t0}
    except (SolveFailed, RuntimeError):  # the coarsest LU found it singular, or no convergence
        xs = _direct(a1, rhs)
        return xs, {"method": "superlu (pyamg-sa-cg did not converge)",
                    "seconds": time.perf_counter() - t0}


def _block_diagonal_inverse(a: Any) -> Any:
    from scipy.sparse import bsr_matrix

    a = a.tobsr(blocksize=(3, 3))
    n = a.shape[0] // 3
    rows = np.repeat(np.arange(n), np.diff(a.indptr))
    on = a.indices == rows
    diag = np.zeros((n, 3, 3))
    diag[rows[on]] = a.data[on]
    return bsr_matrix((np.linalg.inv(diag), np.arange(n), np.arange(n + 1)), shape=a.shape)


def _jacobi_weight(a: Any, d_inv: Any) -> float:
    """4 / (3 ρ(D⁻¹A)), ρ by 15 power steps (the usual damping of Jacobi smoothing)."""
    v = np.random.default_rng(0).random(a.shape[0])
    rho = 1.0
    for _ in range(15):
        w = d_inv @ (a @ v)
        rho = float(np.linalg.norm(w) / np.linalg.norm(v))
        v = w / np.linalg.norm(w)
    return 4.0 / (3.0 * rho)


def solve_quadratic(a2: Any, a1: Any, p: Any, rhs: list[np.ndarray], points1: np.ndarray
                    ) -> tuple[list[np.ndarray], dict[str, Any]]:
    """Solutions of the P2 system ``a2`` for each rhs; ``a1`` is the P1 system on the same
    corners (nodes at ``points1``), ``p`` interpolates corner displacements to every node
    (``a1 = pᵀ a2 p``)."""
    t0 = time.perf_counter()
    if a2.shape[0] <= STIFFNESS_DIRECT_MAX_DOFS:
        return _direct(a2, rhs), {"method": "superlu", "seconds": time.perf_counter() - t0}
    a2 = a2.tobsr(blocksize=(3, 3))
    r = p.T.tocsr()
    try:
        coarse = _hierarchy(a1, points1).aspreconditioner(cycle="V")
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
    xs = _direct(a2, rhs)
    return xs, {"method": "superlu (two-level-cg did not converge)",
                "seconds": time.perf_counter() - t0}
