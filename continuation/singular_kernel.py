"""Kernel analysis at one point: singular values and null spaces of ``[R_u R_lam]`` and ``R_u``.

Part of the continuation along curves of singular points (see :mod:`continuation.singular`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .problem import Problem, _check_positive
from ..errors import InputError

__all__ = ["KernelAnalysis", "kernel_analysis"]


# --------------------------------------------------------------------------------------
# kernel analysis
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class KernelAnalysis:
    """Singular values and null spaces of ``J = [R_u R_lam]`` and ``R_u`` at one point.

    Attributes
    ----------
    U : (n+1,) ndarray
        The point ``(u, lam)``.
    residual : float
        ``max |R(U)|``.
    sv : (n,) ndarray
        Singular values of ``J`` (n x (n+1)), decreasing.
    sv_u : (n,) ndarray
        Singular values of ``R_u`` (n x n), decreasing.
    rank, rank_u : int
        Numerical ranks: the number of singular values ``> rtol * sv[0]``.
    right_kernel : (n + 1 - rank, n+1) ndarray
        Orthonormal basis (rows) of the right kernel of ``J``; ``rank = n``
        (a regular point or a fold) leaves the tangent only.
    left_kernel : (n - rank, n) ndarray
        Orthonormal basis (rows) of the left kernel of ``J`` (empty at a regular point).
    kernel_u : (n - rank_u, n) ndarray
        Right kernel of ``R_u`` (rows).
    left_kernel_u : (n - rank_u, n) ndarray
        Left kernel of ``R_u`` (rows).
    null_u, left_null_u : (n,) ndarray
        The right / left singular vectors of the smallest singular value of
        ``R_u`` (the best approximate null vectors, even at a regular point).
    rtol : float
    """

    U: np.ndarray
    residual: float
    sv: np.ndarray
    sv_u: np.ndarray
    rank: int
    rank_u: int
    right_kernel: np.ndarray
    left_kernel: np.ndarray
    kernel_u: np.ndarray
    left_kernel_u: np.ndarray
    null_u: np.ndarray
    left_null_u: np.ndarray
    rtol: float

    @property
    def n(self) -> int:
        return int(self.sv_u.size)

    @property
    def corank(self) -> int:
        """``n - rank(J)``: 0 at regular points and folds, >= 1 at singular points."""
        return self.n - self.rank

    @property
    def singular(self) -> bool:
        """``rank(J) < n``: the bordered Jacobian of the continuation is singular here
        (a bifurcation point or a point of a singular curve)."""
        return self.rank < self.n

    @property
    def fold(self) -> bool:
        """``R_u`` singular but ``J`` of full rank (a turning point in ``lam``)."""
        return self.rank_u < self.n and self.rank == self.n

    @property
    def kernel_condition(self) -> float:
        """``sv[n-2] / sv[n-1]`` of ``J``: how well separated a corank-1 kernel is
        (large on a singular curve, ~1 at a regular point)."""
        return float(self.sv[-2] / self.sv[-1]) if self.sv[-1] > 0 else math.inf

    def as_dict(self) -> dict:
        return {"residual": self.residual, "rank": self.rank, "rank_u": self.rank_u,
                "sv_min": float(self.sv[-1]), "sv_u_min": float(self.sv_u[-1]),
                "sv_gap": float(self.sv[-2]) if self.n > 1 else math.nan}


def kernel_analysis(problem: Problem, U, rtol: float = 1e-8) -> KernelAnalysis:
    """Ranks and null spaces of ``[R_u R_lam]`` and ``R_u`` at ``U = (u, lam)``.

    Parameters
    ----------
    problem : Problem
    U : (n+1,) array_like
    rtol : float
        Relative threshold of the numerical rank (``sv > rtol * sv_max``).

    Returns
    -------
    KernelAnalysis

    Notes
    -----
    The numerical rank is only as good as the point: near a double root a
    point computed by Newton's method on ``R`` alone to ``max|R| = r`` lies
    ``~ sqrt(r)`` off the curve and its smallest singular value is ``~ sqrt(r)``
    too (a point with ``r = 1e-10`` looks regular at ``rtol = 1e-8``). Polish
    such points with :func:`solve_singular` first.
    """
    rtol = _check_positive("rtol", rtol)
    U = np.asarray(U, dtype=float).reshape(-1)
    n = problem.n
    if U.shape != (n + 1,):
        raise InputError(f"`U` must have shape ({n + 1},), got {U.shape}")
    r, J = problem.jacobian_U(U)
    uu, sv, vt = np.linalg.svd(J)
    uj, svu, vtu = np.linalg.svd(J[:, :n])
    top = sv[0] if sv[0] > 0 else 1.0
    rank = int(np.sum(sv > rtol * top))
    rank_u = int(np.sum(svu > rtol * top))
    return KernelAnalysis(U=U.copy(), residual=float(np.max(np.abs(r))), sv=sv, sv_u=svu,
                          rank=rank, rank_u=rank_u, right_kernel=vt[rank:].copy(),
                          left_kernel=uu[:, rank:].T.copy(), kernel_u=vtu[rank_u:].copy(),
                          left_kernel_u=uj[:, rank_u:].T.copy(), null_u=vtu[-1].copy(),
                          left_null_u=uj[:, -1].copy(), rtol=rtol)
