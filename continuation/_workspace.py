"""Work arrays of one problem at one truncation order, and the compiled step kernels.

:class:`_Workspace` wraps the compiled kernels of :mod:`continuation._kernels`
that one ANM step calls (the series of the branch at a point, the bordered
Newton correction, the order-0 residual) with the arrays they work in, so that
a step allocates nothing. It is shared by the continuer
(:mod:`continuation.anm`), the branch's point refinement
(:mod:`continuation.branch`), the diagram builder and the singular curves; it
lives in its own module so that none of them imports it back from another.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from . import _kernels as K

if TYPE_CHECKING:  # (type hints only: problem.py does not need this module)
    from .problem import Problem

#: Kernel status: success (the series was computed; Newton converged). Any value
#: ``>= 0`` is instead the index of the tape node where the residual left its
#: domain (see :meth:`continuation.tape.Tape.domain_error`).
STATUS_OK = -1
#: Kernel status: the bordered matrix is singular (or the series coefficients
#: overflowed: the radius of convergence is about zero).
STATUS_SINGULAR = -2
#: Kernel status of the Newton correction: the residual did not reach the
#: tolerance within the allowed iterations (or grew, or became non-finite).
STATUS_NOT_CONVERGED = -3


class _Workspace:
    """Work arrays of one problem at one order, and the compiled step kernels.

    For a problem on the sparse engine (``problem.sparse``), ``_Workspace(problem,
    order)`` is a :class:`continuation._sparse._SparseWorkspace` (same interface,
    sparse Jacobians and a sparse bordered LU).
    """

    sparse = False

    def __new__(cls, problem=None, order=None):
        if cls is _Workspace and getattr(problem, "sparse", False):
            from ._sparse import _SparseWorkspace
            return object.__new__(_SparseWorkspace)
        return object.__new__(cls)

    def __init__(self, problem: Problem, order: int):
        tape = problem.tape
        self.problem = problem
        self.tape = tape
        self.args = tape.args()
        self.out = tape.out
        m = problem.n + 1
        self.m = m
        self.K = order
        self.T = np.zeros((tape.n_nodes, order + 1))
        self.G = np.zeros((tape.n_nodes, m))
        self.coeffs = np.zeros((order + 1, m))
        self.LU = np.zeros((m, m))
        self.piv = np.zeros(m, dtype=np.int64)
        self.r = np.zeros(m - 1)
        self.J = np.zeros((m - 1, m))
        self.status = STATUS_OK
        self.rcond = math.nan

    def series(self, U, t):
        """Series at ``U`` (bordering ``t``); ``None`` if singular/domain error
        (then :attr:`status` says which: :data:`STATUS_SINGULAR` or a node index)."""
        st, rc = K.anm_series(self.T, self.G, *self.args, self.out, np.ascontiguousarray(U, float),
                              np.ascontiguousarray(t, float), self.K, self.coeffs, self.LU,
                              self.piv, self.r, self.J)
        self.status, self.rcond = st, rc
        if st != STATUS_OK:
            return None
        return self.coeffs.copy()

    def correct(self, U, t, tol, maxit):
        """Newton correction of ``U`` in place; returns (status, its, res, step),
        status one of :data:`STATUS_OK`, :data:`STATUS_NOT_CONVERGED`,
        :data:`STATUS_SINGULAR` or a domain-error node index ``>= 0``."""
        return K.newton_bordered(self.T, self.G, *self.args, self.out, U,
                                 np.ascontiguousarray(t, float), tol, maxit, self.LU, self.piv,
                                 self.r, self.J)

    def domain_error(self):
        """The typed error of the last status ``>= 0`` (a domain error at that node)."""
        return self.tape.domain_error(self.status)

    def residual(self, U):
        """Residual max-norm ``max_i |R_i(U)|`` (compiled order-0 evaluation);
        raises :class:`~continuation.errors.TaylorDomainError` outside the domain."""
        f = K.eval_values(self.T, *self.args, self.m, self.out, np.ascontiguousarray(U, float), self.r)
        if f >= 0:
            raise self.tape.domain_error(f)
        return float(np.max(np.abs(self.r)))


__all__ = ["STATUS_NOT_CONVERGED", "STATUS_OK", "STATUS_SINGULAR"]
