"""The minimally extended system ``F(u, v, mu; lam)`` whose regular solution curve is a curve
of singular points of ``R`` (see :mod:`continuation.singular`).
"""

from __future__ import annotations

import inspect
from dataclasses import replace

import numpy as np

from . import _kernels as K

from .dual import Dual, deriv_part, value_part
from .problem import Problem
from .singular_kernel import kernel_analysis
from .tape import trace
from ..errors import InputError, InputTypeError

__all__ = ["SingularCurveProblem", "singular_curve_problem"]


# --------------------------------------------------------------------------------------
# the extended problem
# --------------------------------------------------------------------------------------
class _ExtendedResidual:
    """``F(u, v, mu; lam)`` of the minimally extended system (picklable)."""

    def __init__(self, func, n, psi, c):
        self.func = func
        self.n = n
        self.psi = tuple(float(x) for x in psi)
        self.c = tuple(float(x) for x in c)
        self.__name__ = f"singular curve of {getattr(func, '__name__', 'residual')}"

    def __call__(self, w, lam):
        n = self.n
        u = [Dual(w[i], w[n + i]) for i in range(n)]
        out = self.func(u, Dual(lam, 0.0))
        out = list(np.ravel(np.asarray(out, dtype=object)))
        if len(out) != n:
            raise InputError(f"the residual must return n = {n} values, got {len(out)}")
        mu = w[2 * n]
        first = [value_part(y) + mu * p if p != 0.0 else value_part(y)
                 for y, p in zip(out, self.psi)]
        second = [deriv_part(y) for y in out]
        norm = None
        for ci, vi in zip(self.c, w[n:2 * n]):
            if ci != 0.0:
                term = vi * ci
                norm = term if norm is None else norm + term
        if norm is None:
            raise InputError("`c` must not be the zero vector")
        return first + second + [norm - 1.0]


_SENTINELS = 0.7318259217 + 0.0131 * np.arange(64)


def _patched_tape(base: Problem, psi, c):
    """The tape of the extended residual for anchors ``psi``, ``c``.

    The extended residual is traced once per base problem with distinct
    sentinel values in place of the anchors; every new pair of anchors only
    copies that tape and writes their values into the constant slots, instead
    of tracing the residual again (re-anchoring happens often along a curve).
    """
    n = base.n
    tmpl = getattr(base, "_extended_template", None)
    if tmpl is None:
        if 2 * n > _SENTINELS.size:
            return None
        sp, sc = _SENTINELS[:n], _SENTINELS[n:2 * n]
        res = _ExtendedResidual(base.func, n, sp, sc)
        tape = trace(res, 2 * n + 2, call=lambda x: res(x[:-1], x[-1]))
        idx = []
        for val in np.concatenate([sp, sc]):
            hit = np.flatnonzero((tape.ops == K.MULC) & (tape.pc == val))
            if hit.size != 1 or np.count_nonzero(tape.pc == val) != 1:
                base._extended_template = False
                return None
            idx.append(int(hit[0]))
        tmpl = (tape, np.asarray(idx))
        base._extended_template = tmpl
    if tmpl is False:
        return None
    tape, idx = tmpl
    pc = tape.pc.copy()
    pc[idx] = np.concatenate([psi, c])
    return replace(tape, pc=pc)


class SingularCurveProblem(Problem):
    r"""The minimally extended system of a curve of singular points, as a :class:`Problem`.

    State ``X = (u (n), v (n), mu)`` (size ``2 n + 1``), same parameter ``lam``;
    residual ``F = [R + mu psi; R_u v; c^T v - 1]``.

    Attributes
    ----------
    base_problem : Problem
        The original problem ``R(u, lam) = 0``.
    psi, c : (n,) ndarray
        Fixed anchors (unit vectors): approximate left and right null vectors of ``R_u``.
    anchor : (n+1,) ndarray
        The point ``(u, lam)`` where they were computed.
    u_columns, v_columns : slice
        Columns of ``u`` and ``v`` in the extended ``(X, lam)`` (size ``2 n + 2``).
    mu_column, lam_column : int
    """

    def __init__(self, base: Problem, psi, c, anchor=None):
        if not isinstance(base, Problem):
            raise InputTypeError(f"`base` must be a continuation.Problem, got {type(base).__name__}")
        n = base.n
        psi = np.asarray(psi, dtype=float).reshape(-1)
        c = np.asarray(c, dtype=float).reshape(-1)
        for name, x in (("psi", psi), ("c", c)):
            if x.shape != (n,) or not np.all(np.isfinite(x)) or not np.linalg.norm(x) > 0:
                raise InputError(f"`{name}` must be a nonzero finite vector of size {n}, got {x}")
        psi = psi / np.linalg.norm(psi)
        c = c / np.linalg.norm(c)
        self.base_problem = base
        self.psi = psi
        self.c = c
        self.anchor = None if anchor is None else np.asarray(anchor, dtype=float).copy()
        names = tuple(base.state_names) + tuple(f"v_{s}" for s in base.state_names) + ("mu",)
        res = _ExtendedResidual(base.func, n, psi, c)
        kw = {"_tape": _patched_tape(base, psi, c)}
        base_per = getattr(base, "periods", None)
        if base_per is not None and "periods" in inspect.signature(Problem.__init__).parameters:
            per = [float(p) if p > 0 else None for p in base_per]
            kw["periods"] = per[:n] + [None] * (n + 1) + per[n:]
        super().__init__(res, 2 * n + 1, lam_name=base.lam_name, state_names=names,
                         params=dict(base.params), name=res.__name__ if base.name is None
                         else f"singular curve of {base.name}", **kw)
        self.u_columns = slice(0, n)
        self.v_columns = slice(n, 2 * n)
        self.mu_column = 2 * n
        self.lam_column = 2 * n + 1

    def project(self, X) -> np.ndarray:
        """``(u, lam)`` of extended points ``X`` (..., 2n+2) -> (..., n+1)."""
        X = np.asarray(X, dtype=float)
        n = self.base_problem.n
        return np.concatenate([X[..., :n], X[..., -1:]], axis=-1)

    def lift(self, u, v) -> np.ndarray:
        """The extended state ``(u, v / (c^T v), 0)`` (size 2n+1)."""
        u = np.asarray(u, dtype=float).reshape(-1)
        v = np.asarray(v, dtype=float).reshape(-1)
        cv = float(self.c @ v)
        if cv == 0.0:
            raise InputError("`v` is orthogonal to the anchor `c`: c^T v = 0")
        return np.concatenate([u, v / cv, [0.0]])


def singular_curve_problem(problem: Problem, U0, *, psi=None, c=None, v0=None,
                           rtol: float = 1e-8):
    """The extended problem of the singular curve through (or near) ``U0``.

    Parameters
    ----------
    problem : Problem
        The original problem.
    U0 : (n+1,) array_like
        A point ``(u, lam)`` on (or near) the curve of singular points.
    psi, c : (n,) array_like, optional
        Anchors; default the left and right singular vectors of the smallest
        singular value of ``R_u(U0)``.
    v0 : (n,) array_like, optional
        Guess of the kernel vector (default ``c``); scaled so that ``c^T v0 = 1``.
    rtol : float
        Relative threshold: if the two smallest singular values of ``R_u`` are
        both below ``rtol * sv_max`` (corank >= 2, e.g. a crossing of two
        singular curves), the extended system is singular there and
        ``ValueError`` is raised.

    Returns
    -------
    problem_ext : SingularCurveProblem
    X0 : (2n+1,) ndarray
        The extended start state ``(u0, v0, mu = 0)``; ``lam`` is ``U0[-1]``.
    """
    U0 = np.asarray(U0, dtype=float).reshape(-1)
    n = problem.n
    if U0.shape != (n + 1,):
        raise InputError(f"`U0` must have shape ({n + 1},), got {U0.shape}")
    ka = kernel_analysis(problem, U0, rtol)
    if n >= 2 and ka.sv_u[-2] <= rtol * ka.sv[0]:
        raise InputError(
            f"R_u has corank >= 2 at {problem.lam_name} = {U0[-1]:.10g} (singular values "
            f"{ka.sv_u[-2]:.2e}, {ka.sv_u[-1]:.2e}): two singular curves cross here and the "
            "extended system is singular; start from a nearby point")
    psi = ka.left_null_u if psi is None else psi
    c = ka.null_u if c is None else c
    ext = SingularCurveProblem(problem, psi, c, anchor=U0)
    v = ext.c.copy() if v0 is None else np.asarray(v0, dtype=float)
    return ext, ext.lift(U0[:n], v)
