"""Newton's method on the extended system (:func:`solve_singular`) and the plain
least-squares corrector (:func:`least_squares_corrector`), the baseline
(see :mod:`continuation.singular`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import ConvergenceError, SingularJacobianError
from .problem import Problem, _check_int, _check_positive
from .singular_kernel import kernel_analysis
from .singular_system import SingularCurveProblem, singular_curve_problem

__all__ = ["NewtonHistory", "SingularSolution", "least_squares_corrector", "solve_singular"]


# --------------------------------------------------------------------------------------
# Newton's method on the extended system, and the plain least-squares corrector
# --------------------------------------------------------------------------------------
@dataclass
class NewtonHistory:
    """Per-iteration record of a corrector.

    Attributes
    ----------
    residual : list of float
        ``max |R(u_k, lam)|`` of the *original* residual at iterate ``k``.
    residual_ext : list of float
        ``max |F|`` of the extended residual (empty for the least-squares corrector).
    step : list of float
        ``max |x_{k+1} - x_k|``.
    u : list of ndarray
        The iterates ``u_k``.
    """

    residual: list = field(default_factory=list)
    residual_ext: list = field(default_factory=list)
    step: list = field(default_factory=list)
    u: list = field(default_factory=list)

    def errors(self, u_ref) -> np.ndarray:
        """``max |u_k - u_ref|`` for every iterate."""
        return np.array([float(np.max(np.abs(u - np.asarray(u_ref)))) for u in self.u])

    def to_frame(self, u_ref=None):
        import pandas as pd
        d = {"iteration": np.arange(len(self.u)), "residual": self.residual}
        if self.residual_ext:
            d["residual_ext"] = self.residual_ext
        d["step"] = self.step + [math.nan] * (len(self.u) - len(self.step))
        if u_ref is not None:
            d["error"] = self.errors(u_ref)
        return pd.DataFrame(d)


@dataclass
class SingularSolution:
    """A point of a curve of singular points, from :func:`solve_singular`.

    Attributes
    ----------
    u : (n,) ndarray
    lam : float
    v : (n,) ndarray
        Kernel vector of ``R_u``, unit norm.
    mu : float
        Multiplier of the extended system (0 at a solution of ``R = 0``).
    psi : (n,) ndarray
        Left null vector of ``R_u`` (unit norm).
    problem : SingularCurveProblem
        The extended problem anchored at the solution.
    X : (2n+1,) ndarray
        The extended state on ``problem``.
    iterations : int
    history : NewtonHistory
    """

    u: np.ndarray
    lam: float
    v: np.ndarray
    mu: float
    psi: np.ndarray
    problem: SingularCurveProblem
    X: np.ndarray
    iterations: int
    history: NewtonHistory

    @property
    def U(self) -> np.ndarray:
        return np.append(self.u, self.lam)


def _newton_ext(ext: SingularCurveProblem, lam, X, tol, maxiter, hist, damping=True):
    """Newton on ``F(X; lam) = 0`` at fixed lam, in place; returns iterations."""
    n = ext.base_problem.n
    m = 2 * n + 1
    Xl = np.append(X, lam)
    r, J = ext.jacobian_U(Xl)
    res = float(np.max(np.abs(r)))
    # R = F[:n] - mu psi (the extended tape holds the original one), unless the problem
    # evaluates its residual its own way
    own = type(ext.base_problem).residual is not Problem.residual
    for it in range(maxiter + 1):
        hist.u.append(Xl[:n].copy())
        hist.residual_ext.append(res)
        R = (ext.base_problem.residual(Xl[:n], lam) if own
             else r[:n] - Xl[ext.mu_column] * ext.psi)
        hist.residual.append(float(np.max(np.abs(R))))
        if res <= tol:
            X[:] = Xl[:m]
            return it
        if it == maxiter or not np.isfinite(res):
            break
        A = J[:, :m]
        if not np.all(np.isfinite(A)) or np.linalg.cond(A) > 1e15:
            raise SingularJacobianError(f"solve_singular at {ext.lam_name} = {lam:g}", res, it,
                                        math.nan, reason="stopped: the extended Jacobian is singular")
        dX = np.linalg.solve(A, -r)
        if res <= 1e3 * tol and np.max(np.abs(dX)) <= 4.0 * np.finfo(float).eps * max(
                1.0, float(np.max(np.abs(Xl)))):
            X[:] = Xl[:m]  # at the rounding floor of F (e.g. angles of many turns)
            return it
        t = 1.0
        for _ in range(12 if damping else 1):  # backtracking on max|F|
            trial = Xl.copy()
            trial[:m] += t * dX
            try:
                r2, J2 = ext.jacobian_U(trial)
                res2 = float(np.max(np.abs(r2)))
            except ArithmeticError:
                res2 = math.inf
            if res2 < res or not damping or res <= 1e3 * tol:
                break
            t *= 0.5
        if not np.isfinite(res2):
            break
        hist.step.append(float(np.max(np.abs(trial[:m] - Xl[:m]))))
        Xl, r, J, res = trial, r2, J2, res2
    X[:] = Xl[:m]
    raise ConvergenceError(f"solve_singular at {ext.lam_name} = {lam:g}", res, it,
                           hist.step[-1] if hist.step else math.nan)


def solve_singular(problem: Problem, lam: float, guess, *, v_guess=None, psi=None, c=None,
                   tol: float = 1e-12, maxiter: int = 40, damping: bool = True,
                   reanchor: bool = True, presolve: int = 0) -> SingularSolution:
    r"""A point of a curve of singular points at fixed ``lam``: Newton on the extended system.

    The anchors ``psi``, ``c`` and the guess of ``v`` default to the singular
    vectors of the smallest singular value of ``R_u(guess, lam)`` (they only
    need to be transversal at the solution). Newton's method on
    ``F(u, v, mu) = 0`` converges quadratically to the double root, where
    Newton or Gauss-Newton on ``R`` alone converges linearly (see
    :func:`least_squares_corrector`).

    Parameters
    ----------
    problem : Problem
        The original problem.
    lam : float
    guess : (n,) array_like
        Guess of ``u``.
    v_guess, psi, c : (n,) array_like, optional
    tol : float
        Threshold on ``max |F|``. Convergence is also declared when the Newton
        update is at the rounding level of the iterate while ``max |F| <= 1e3 tol``
        (the floor of ``max |F|`` is ~ ``eps |u|``, e.g. for angles of many turns).
    maxiter : int
    damping : bool
        Backtracking on ``max |F|`` (helps from rough guesses; inactive near the solution).
    reanchor : bool
        After convergence, re-anchor the extended problem at the solution
        (``psi``, ``c`` = exact null vectors) and polish.
    presolve : int
        Least-squares (Gauss-Newton) iterations on ``R`` alone before the
        extended Newton (:func:`least_squares_corrector`, stopped early at
        ``max|R| <= 1e-8``). From a rough guess this steers towards a solution
        of ``R = 0``: the extended system also has solutions with ``R != 0``
        (``mu != 0``, points where ``R_u`` is singular off the solution set),
        which a bare extended Newton from a random guess often finds.

    Returns
    -------
    SingularSolution
        Check ``abs(mu)`` (0 on a solution of ``R = 0``, up to the tolerance).

    Raises
    ------
    ConvergenceError, SingularJacobianError
    """
    tol = _check_positive("tol", tol)
    maxiter = _check_int("maxiter", maxiter, 1)
    n = problem.n
    presolve = _check_int("presolve", presolve, 0)
    U = problem._U(guess, lam)
    if presolve:
        U[:n] = least_squares_corrector(problem, lam, U[:n], tol=1e-8, maxiter=presolve)[0]
    ext, X = singular_curve_problem(problem, U, psi=psi, c=c, v0=v_guess, rtol=1e-300)
    hist = NewtonHistory()
    its = _newton_ext(ext, float(lam), X, tol, maxiter, hist, damping)
    if reanchor:
        ka = kernel_analysis(problem, np.append(X[:n], lam))
        v = X[n:2 * n]
        ext2 = SingularCurveProblem(problem, ka.left_null_u, v, anchor=np.append(X[:n], lam))
        X2 = ext2.lift(X[:n], v)
        h2 = NewtonHistory()
        try:
            _newton_ext(ext2, float(lam), X2, tol, 5, h2, False)
            ext, X = ext2, X2
        except ConvergenceError:  # pragma: no cover - keep the first anchors
            pass
    v = X[n:2 * n] / np.linalg.norm(X[n:2 * n])
    psi_out = ext.psi
    return SingularSolution(u=X[:n].copy(), lam=float(lam), v=v, mu=float(X[2 * n]), psi=psi_out,
                            problem=ext, X=X.copy(), iterations=its, history=hist)


def least_squares_corrector(problem: Problem, lam: float, guess, *, tol: float = 1e-12,
                            maxiter: int = 60):
    """Plain Gauss-Newton on ``R(u, lam) = 0`` at fixed ``lam`` (minimum-norm least-squares steps).

    The baseline for :func:`solve_singular`: at a double root (``R_u`` singular,
    ``R`` quadratic along the kernel) it converges only linearly, the error
    halving per iteration along the kernel.

    Returns
    -------
    u : (n,) ndarray
        The last iterate (no exception if ``tol`` is not reached).
    history : NewtonHistory
    """
    tol = _check_positive("tol", tol)
    maxiter = _check_int("maxiter", maxiter, 1)
    n = problem.n
    U = problem._U(guess, lam)
    hist = NewtonHistory()
    for it in range(maxiter + 1):
        r, J = problem.jacobian_U(U)
        res = float(np.max(np.abs(r)))
        hist.u.append(U[:n].copy())
        hist.residual.append(res)
        if res <= tol or it == maxiter:
            break
        du = np.linalg.lstsq(J[:, :n], -r, rcond=None)[0]
        hist.step.append(float(np.max(np.abs(du))))
        U[:n] += du
    return U[:n].copy(), hist
