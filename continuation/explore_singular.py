"""Diagrams made of curves of singular points (architectural singularities).

Where every solution of ``R(u, lam) = 0`` is singular (``R_u`` has a kernel all
along, the residual grows quadratically across the curve), the branches are
traced on the extended system of :mod:`continuation.singular`, driven by the
same ANM series. Two such curves cross where ``R_u`` drops to corank 2
(:meth:`SingularCurve.crossings`); there the tangents of the curves through the
point are found from the algebraic bifurcation equations of ``R`` (second
derivatives by Taylor arithmetic), a point is predicted a little way along
each of them and put back onto a singular curve by Newton's method on the
extended system, and every curve not seen before is traced in turn.
"""

from __future__ import annotations

import logging
import math
from collections import deque

import numpy as np

from .bifurcation import analyze_point, bifurcation_tangents
from .diagram import Diagram
from .errors import ConvergenceError
from .problem import Problem
from .singular import SingularCurveProblem, continue_singular, kernel_analysis, solve_singular
from ..errors import InputError

log = logging.getLogger("flexkin.continuation")


def is_singular_start(problem: Problem, U, rtol: float = 1e-8) -> bool:
    """Whether ``U`` looks like a point of a curve of singular points:
    ``[R_u R_lam]`` rank-deficient with a small residual."""
    ka = kernel_analysis(problem, U, rtol=rtol)
    return ka.rank < problem.n


def _on_curves(curves, U, tol, wrap, samples=None):
    lam = float(U[-1])
    for j, c in enumerate(curves):
        if samples is not None:  # cheap rejection on dense samples of the curve
            if j not in samples:
                samples[j] = c.states(per_segment=12)
            S = samples[j]
            if np.min(np.max(np.abs(wrap(S - U)), axis=1)) > 0.2:
                continue
        for lam_img in {lam, *(lam + k * p for p in [c.base_problem.periods[-1]] if p > 0
                               for k in (-1, 1))}:
            us = c.at_lam(lam_img)
            d = np.column_stack([us - U[:-1], np.zeros(len(us))]) if len(us) else us
            if len(us) and np.min(np.max(np.abs(wrap(d)), axis=1)) <= tol:
                return j
    return None


def explore_singular(problem: Problem, u0, lam0, *, max_curves: int = 64, delta: float = 1e-3,
                     point_tol: float = 1e-6, order: int = 20, eps: float = 1e-8,
                     tol: float = 1e-10, max_steps: int = 2000, callback=None,
                     lam_range=None, **options) -> Diagram:
    """The diagram of curves of singular points reachable from ``(u0, lam0)``.

    Parameters
    ----------
    problem : Problem
    u0, lam0
        A point on (or near) a curve of singular points; put onto it by
        :func:`~continuation.singular.solve_singular`.
    max_curves : int
        Budget of curves.
    delta : float
        Distance from a crossing at which the other curves are sought.
    point_tol : float
        Max-norm distance under which two points (or a point and a curve) coincide.
    order, eps, tol, max_steps, **options
        Passed to :func:`~continuation.singular.continue_singular`.
    callback : callable, optional
        ``callback(diagram, n_pending)`` after each curve.

    Returns
    -------
    Diagram
        Branches of kind ``"singular"`` (their ``columns`` select ``(u, lam)``
        from the extended unknowns); the crossings as bifurcation points with
        ``info["singular_curves"] = True``.
    """
    if isinstance(max_curves, bool) or not isinstance(max_curves, int) or max_curves < 1:
        raise InputError(f"`max_curves` must be an integer >= 1, got {max_curves!r}")
    sol = solve_singular(problem, float(lam0), u0, presolve=20)
    wrap = problem.wrap
    dg = Diagram(problem.names, problem, meta={
        "problem": problem.name, "params": dict(problem.params), "singular_curves": True,
        "options": {"order": order, "eps": eps, "tol": tol, "delta": delta}})
    start = dg.add_point("start", sol.U, info={"singular": True, "mu": sol.mu})
    curves = []
    samples: dict = {}
    queue = deque([(sol.U.copy(), start.id, None)])
    failed = 0
    while queue and len(curves) < max_curves:
        U, origin, ray = queue.popleft()
        k = _on_curves(curves, U, point_tol, wrap, samples)
        if k is not None:
            if ray is not None:
                dg.points[origin].explored[ray] = dg.meta["curves"][k]["branches"][0]
            continue
        curve = continue_singular(problem, U[:-1], U[-1], 1, order=order, eps=eps, tol=tol,
                                  max_steps=max_steps, correct_start=False, lam_range=lam_range,
                                  **options)
        curves.append(curve)
        n = problem.n
        ids = []
        for b in curve.branches:
            ext: SingularCurveProblem = b.problem
            cols = list(range(n)) + [ext.lam_column]
            db = dg.add_branch(b, start=origin if not ids else None, kind="singular",
                               columns=cols)
            ids.append(db.id)
        if ray is not None:
            dg.points[origin].explored[ray] = ids[0]
        dg.meta.setdefault("curves", []).append({
            "branches": ids, "termination": curve.termination.name, "closed": curve.closed,
            "period_shift": None if curve.period_shift is None else curve.period_shift.tolist(),
            "steps": curve.counters.steps})
        for x in curve.crossings(per_segment=4):
            P = dg.find_point(x["U"], point_tol, kinds=["simple bifurcation", "multiple bifurcation"])
            new = P is None
            if new:
                an = analyze_point(problem, x["U"], rtol=1e-7)
                P = dg.add_point("simple bifurcation", x["U"], kernel_dim=an.kernel_dim,
                                 info={"singular_curves": True, "sv_u": list(map(float, x["sv_u"])),
                                       "corank_u": 2})
            for bid in ids:
                if bid not in P.branches:
                    P.branches.append(bid)
            if not new:
                continue
            an = analyze_point(problem, P.U, rtol=1e-7)
            dirs = bifurcation_tangents(problem, an)
            P.rays = dirs.rays
            P.explored = [None] * len(dirs.rays)
            for j, r in enumerate(dirs.rays):
                guess = P.U + delta * r
                try:
                    s = solve_singular(problem, float(guess[-1]), guess[:-1])
                except (ConvergenceError, ValueError, np.linalg.LinAlgError):
                    P.explored[j] = -1
                    failed += 1
                    continue
                Us = s.U
                if abs(s.mu) > 1e-8 or np.max(np.abs(wrap(Us - P.U))) > 10 * delta:
                    P.explored[j] = -1
                    failed += 1
                    continue
                k = _on_curves(curves, Us, point_tol, wrap, samples)
                if k is not None:
                    P.explored[j] = dg.meta["curves"][k]["branches"][0]
                else:
                    queue.append((Us, P.id, j))
        if callback is not None:
            callback(dg, len(queue))
    dg.meta.update({"n_curves": len(curves), "pending": len(queue), "failed_rays": failed,
                    "budget_exhausted": bool(queue) and len(curves) >= max_curves,
                    "counters": dg.counters.as_dict()})
    return dg


__all__ = ["explore_singular", "is_singular_start"]
