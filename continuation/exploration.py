"""Building the whole bifurcation diagram reachable from a start point."""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import replace

import numpy as np

from ._pieces import bounded_hermite
from ._workspace import _Workspace
from .anm import START_TOL, ANMContinuer, ANMOptions, initial_tangent
from .bifurcation import analyze_point, bifurcation_tangents, jacobian_scale, start_on_ray
from .branch import Branch, Termination
from .diagram import Diagram
from .errors import ConvergenceError, SingularJacobianError
from .exploration_singular import (explore_singular, is_singular_start, lam_window, reduce_lam,
                               singular_along)
from .problem import Problem, solve
from ..errors import InputError, InputTypeError

log = logging.getLogger("flexkin.continuation")

_BIF_KINDS = ("simple bifurcation", "multiple bifurcation", "bifurcation (unconfirmed rank)")

#: A branch is started along a tangent ray at the distance ``delta`` divided by each of
#: these in turn, until Newton puts the predicted point back onto ``R = 0``.
RAY_START_DIVISORS = (1, 10, 100)
#: Relative rank tolerance of the singular-start test when Newton at the start failed
#: (the start is then only a guess, not a solution).
GUESS_SINGULAR_RTOL = 1e-4


def _connector(ws, P, ray, U_s, t_s, rtol):
    """The connector from the bifurcation point ``P`` (tangent ``ray``) to the first
    corrected point ``U_s`` (tangent ``t_s``) of a branch leaving it: a piecewise cubic
    Hermite curve through corrected points of the branch, each piece within the
    residual bound ``rtol`` (:func:`~continuation._pieces.bounded_hermite`). Returns
    ``(segments, worst)``, ``worst`` the largest sampled residual of its pieces."""
    return bounded_hermite(ws, P, ray, U_s, t_s, rtol)


def _shifted(branch: Branch, first: list) -> Branch:
    h = first[-1].s1
    segs = list(first) + [replace(s, s0=s.s0 + h) for s in branch.segments]
    bifs = [replace(p, s=p.s + h) for p in branch.bifurcations]
    return Branch(branch.problem, segs, branch.termination, branch.counters, branch.options,
                  direction=branch.direction, message=branch.message, bifurcations=bifs)


def _outside(opts: ANMOptions, U) -> bool:
    """Whether ``U = (u, lam)`` lies outside the window ``lam_range`` or the ``box``."""
    if opts.lam_range is not None and not opts.lam_range[0] <= U[-1] <= opts.lam_range[1]:
        return True
    if opts.box is not None:
        u = U[:-1]
        return bool(np.any(u < np.asarray(opts.box[0])) or np.any(u > np.asarray(opts.box[1])))
    return False


def _failure(P, ray: int, reason: str) -> dict:
    """The record of a ray that could not be followed (``meta["failures"]``)."""
    return {"point": P.id, "kind": P.kind, "lam": P.lam, "kernel_dim": P.kernel_dim, "ray": ray,
            "degenerate_abe": bool(P.info.get("degenerate_abe", False)), "reason": reason}


def explore(problem: Problem, u0, lam0, *, lam_range=None, box=None, max_branches: int = 200,
            delta: float = 1e-3, point_tol: float = 1e-6, ray_cos: float = 0.98,
            callback=None, seed: int = 0, singular="auto", **anm_options) -> Diagram:
    """The bifurcation diagram reachable from ``(u0, lam0)``.

    Branches are traced by the ANM in both directions from the start point and
    stopped at every bifurcation point they meet. Each new bifurcation point is
    located, classified and its branch tangents computed from the algebraic
    bifurcation equations (:func:`continuation.bifurcation.bifurcation_tangents`);
    every unexplored tangent ray is queued and followed. A branch arriving at a
    known point marks the ray it arrives along as explored, so no curve is
    traced twice; points are identified modulo the problem's ``periods``.

    Parameters
    ----------
    problem : Problem
    u0, lam0
        Start point (corrected by Newton's method). A start on a bifurcation
        point (``[R_u R_lam]`` rank-deficient there only) is left along its
        tangent rays: the diagram then has that point beside the start
        (``points[0].info["bifurcation_point"]`` is its id).
    lam_range : (float, float), optional
        Window on the parameter: branches stop at its ends (reported in
        ``meta["bounds"]``). On a periodic parameter (``problem.periods[-1] > 0``,
        e.g. the angle of a circular path) a window covering at least one
        period does not cut the branches: they are followed until they close
        modulo the periods, so the diagram is the same for every such window,
        and the parameter of every point is reduced into the reference period
        ``[lo, lo + period)`` (of a wider window, the period that holds
        ``lam0``; ``[0, period)`` when unbounded and ``0 <= lam0 < period``;
        :func:`~continuation.exploration_singular.lam_window`). ``lam0`` must lie
        in the window.
    box : (lower, upper), optional
        Bounds on the state (``n`` entries each); branches stop there.
    max_branches : int
        Budget of traced branches; the queue left when it is spent is reported.
    delta : float
        Distance from a bifurcation point at which a new branch is started
        (the gap is bridged by a cubic Hermite segment).
    point_tol : float
        Max-norm distance under which two points are the same.
    ray_cos : float
        Cosine above which an arrival direction matches a tangent ray.
    callback : callable, optional
        ``callback(diagram, n_pending)`` after each branch (progress bars).
    singular : {"auto", True, False}
        Whether the start lies on a curve of singular points (every solution
        singular, as on the 3-US circle path of the paper's Section 4.3); such
        a diagram is built by :func:`continuation.exploration_singular.explore_singular`
        on the extended system. ``"auto"`` decides from the start point: Newton
        at fixed ``lam0`` fails on a singular ``R_u``, or ``[R_u R_lam]`` is
        rank-deficient there, and at the points of the singular curve at
        ``lam0 +- 1e-2`` as well
        (:func:`~continuation.exploration_singular.singular_along`; an isolated
        bifurcation point as start gives a regular diagram).
    **anm_options
        Passed to :class:`ANMOptions` (``order``, ``eps``, ``tol``, ``max_steps`` ...).

    Returns
    -------
    Diagram
        A graph: every branch has the id of the point it leaves from
        (``start``) and of the bifurcation point it arrives at (``end``), or
        ``end = None`` when it stopped otherwise (at a bound of the window or
        box, the step budget, ...: ``branch.termination`` says which; a branch
        closed on itself ends at its start). ``meta["bounds"]`` counts the
        branches stopped by each termination, ``meta["pending"]`` the rays
        left unexplored when the budget ran out (rays of a point on the window's
        end that leave the window are marked ``-1`` and listed in the point's
        ``info["rays_outside_window"]``), ``meta["failed_rays"]`` the
        number of rays along which no branch could be started and
        ``meta["failures"]`` one record for each (point id, kind, ``lam``,
        kernel dimension, ray index and the reason), ``meta["lam_period"]``
        the period of the parameter (``None``: not periodic) and
        ``meta["lam_reference"]`` the start of the period points are reduced
        into (``None``: not reduced); ``diagram.periods`` holds the period of
        every unknown.
    """
    if not isinstance(problem, Problem):
        raise InputTypeError(f"`problem` must be a continuation.Problem, got {type(problem).__name__}")
    if isinstance(max_branches, bool) or not isinstance(max_branches, int) or max_branches < 1:
        raise InputError(f"`max_branches` must be an integer >= 1, got {max_branches!r}")
    if not (isinstance(delta, (int, float)) and 0 < delta < 1):
        raise InputError(f"`delta` must be a number in (0, 1), got {delta!r}")
    if singular not in ("auto", True, False):
        raise InputError(f"`singular` must be 'auto', True or False, got {singular!r}")
    opts = ANMOptions(lam_range=lam_range, box=box, bifurcations="stop", **anm_options)
    if opts.lam_range is not None and not opts.lam_range[0] <= float(lam0) <= opts.lam_range[1]:
        raise InputError(f"`lam0` = {float(lam0)!r} is outside `lam_range` = {opts.lam_range!r}")
    if singular == "auto":
        try:
            u_s = solve(problem, lam0, u0, tol=min(opts.tol, START_TOL))
            U_s = np.append(u_s, float(lam0))
            singular = is_singular_start(problem, U_s) and singular_along(problem, U_s)
        except (SingularJacobianError, ConvergenceError):
            U_g = np.append(np.asarray(u0, float), float(lam0))
            singular = is_singular_start(problem, U_g, rtol=GUESS_SINGULAR_RTOL) and singular_along(problem, U_g)
            if not singular:
                raise
    if singular:
        kw = {k: v for k, v in anm_options.items() if k in ("order", "eps", "tol", "max_steps")}
        return explore_singular(problem, u0, lam0, max_curves=max_branches, delta=delta,
                                point_tol=point_tol, callback=callback, lam_range=lam_range,
                                box=box, **kw)
    period = float(problem.periods[-1])
    trace_range, ref = lam_window(opts.lam_range, period, float(lam0))
    if trace_range != opts.lam_range:
        opts = replace(opts, lam_range=trace_range)
    u0 = solve(problem, lam0, u0, tol=min(opts.tol, START_TOL))
    U0 = np.append(u0, float(lam0))
    dg = Diagram(problem.names, problem, meta={
        "problem": problem.name, "params": dict(problem.params), "options": opts.as_dict(),
        "lam_range": lam_range, "trace_range": trace_range, "delta": delta,
        "lam_period": period if period > 0 else None, "lam_reference": ref})
    start = dg.add_point("start", reduce_lam(U0, ref, period, point_tol))
    ws = _Workspace(problem, opts.order)
    scale = jacobian_scale(problem, U0)  # (||J||_2; no dense matrix on the sparse engine)
    an0 = analyze_point(problem, U0, scale=scale)
    if an0.kernel_dim >= 2:  # the start is a bifurcation point: leave it along its rays
        dirs = bifurcation_tangents(problem, an0, seed=seed)
        Q = dg.add_point(an0.kind, start.U, kernel_dim=an0.kernel_dim, rays=dirs.rays,
                         explored=[None] * len(dirs.rays),
                         info={"singular_values": an0.singular_values.tolist(),
                               "degenerate_abe": dirs.degenerate, "detected_by": "start point",
                               "abe_search": dirs.info()})
        start.info["bifurcation_point"] = Q.id
        jobs = deque((Q.id, j, r) for j, r in enumerate(dirs.rays))
    else:
        t0 = initial_tangent(problem, U0, 1)
        jobs = deque([(start.id, None, t0), (start.id, None, -t0)])
    bounds: dict[str, int] = {}
    messages: list[str] = []  # why branches that did not end at a bifurcation point stopped
    failures: list[dict] = []  # rays along which no branch could be started, and why
    unbounded: list[dict] = []  # connectors that could not be brought within residual_tol
    while jobs:
        if len(dg.branches) >= max_branches:
            break
        pid, ray_idx, t = jobs.popleft()
        P = dg.points[pid]
        if ray_idx is not None:
            if P.explored[ray_idx] is not None:
                continue
            if _outside(opts, P.U + delta * t):  # the ray leaves the window / box here
                P.explored[ray_idx] = -1
                P.info.setdefault("rays_outside_window", []).append(ray_idx)
                continue
            U_s = None
            for d in (delta / k for k in RAY_START_DIVISORS):
                U_try, ok = start_on_ray(ws, P.U, t, d)
                if ok:
                    U_s = U_try
                    break
            if U_s is None:
                P.explored[ray_idx] = -1
                failures.append(_failure(P, ray_idx, (
                    f"Newton's method did not put the point predicted at distance {delta:g} "
                    f"(and {', '.join(f'{delta / k:g}' for k in RAY_START_DIVISORS[1:])}) along "
                    "the ray back onto R = 0")))
                log.warning("could not leave point %d along ray %d", pid, ray_idx)
                continue
        else:
            if pid == start.id and dg.branches and dg.branches[0].branch.termination is Termination.CLOSED:
                continue  # the first branch closed on itself: the other direction is the same loop
            U_s = P.U.copy()
        cont = ANMContinuer(problem, U_s[:-1], U_s[-1], options=opts, tangent=t, correct_start=False)
        cont.run()
        br = cont.branch()
        if not br.segments:  # never stored: a branch is at least one segment
            if ray_idx is not None:
                P.explored[ray_idx] = -1
                if br.termination in (Termination.LAM_RANGE, Termination.BOX):
                    # the ray leaves the window (a point on its end): not a failure
                    P.info.setdefault("rays_outside_window", []).append(ray_idx)
                    continue
                failures.append(_failure(P, ray_idx, f"no step could be taken from the ray's "
                                                     f"start: {br.message}"))
            bounds[br.termination.name] = bounds.get(br.termination.name, 0) + 1
            messages.append(br.message)
            continue
        if ray_idx is not None:
            pieces, worst = _connector(ws, P.U, t, U_s, br.segments[0].tangent, opts.residual_tol)
            if opts.residual_tol is not None and worst > opts.residual_tol:
                unbounded.append({"point": P.id, "ray": ray_idx, "residual": worst})
                log.warning("the connector from point %d along ray %d has residual %.2e > "
                            "residual_tol", P.id, ray_idx, worst)
            br = _shifted(br, pieces)
        end_id = None
        if br.termination is Termination.BIFURCATION:
            bp = br.bifurcations[-1]
            Q = dg.find_point(bp.U, point_tol, kinds=_BIF_KINDS)
            if Q is None:
                an = analyze_point(problem, bp.U, scale=scale)
                dirs = bifurcation_tangents(problem, an, seed=seed)
                kind = an.kind if an.kernel_dim >= 2 else "bifurcation (unconfirmed rank)"
                Q = dg.add_point(kind, reduce_lam(bp.U, ref, period, point_tol),
                                 kernel_dim=an.kernel_dim, rays=dirs.rays,
                                 explored=[None] * len(dirs.rays),
                                 info={"singular_values": an.singular_values.tolist(),
                                       "degenerate_abe": dirs.degenerate,
                                       "detected_by": bp.info.get("detected_by", ""),
                                       "abe_search": dirs.info()})
                for j, r in enumerate(dirs.rays):
                    jobs.append((Q.id, j, r))
            end_id = Q.id
        else:
            bounds[br.termination.name] = bounds.get(br.termination.name, 0) + 1
            messages.append(br.message)
            if br.termination is Termination.CLOSED:
                end_id = pid  # a loop: it ends where it started
        b = dg.add_branch(br, start=pid, end=end_id)
        if ray_idx is not None:
            P.explored[ray_idx] = b.id
        if end_id is not None:
            Q = dg.points[end_id]
            back = -br.tangent(br.length)
            if Q.rays:
                cos = np.array([float(back @ r) for r in Q.rays])
                j = int(np.argmax(cos))
                if cos[j] >= ray_cos and Q.explored[j] is None:
                    Q.explored[j] = b.id
                elif cos[j] < ray_cos:
                    Q.info.setdefault("unmatched_arrivals", []).append(b.id)
        for f in br.folds:
            F = dg.find_point(f.U, point_tol, kinds=["fold"])
            if F is None:
                F = dg.add_point("fold", reduce_lam(f.U, ref, period, point_tol),
                                 info={"d2lam": f.info.get("d2", math.nan)})
            if b.id not in F.branches:
                F.branches.append(b.id)
        if callback is not None:
            callback(dg, len(jobs))
    pending = sum(1 for p in dg.points for e in p.explored if e is None)
    if not dg.branches:
        log.warning("no branch could be traced from the start point: %s", "; ".join(messages))
    dg.meta.update({"bounds": bounds, "messages": messages, "pending": pending,
                    "failed_rays": len(failures), "failures": failures,
                    "unbounded_connectors": unbounded,
                    "budget_exhausted": bool(jobs) and len(dg.branches) >= max_branches,
                    "counters": dg.counters.as_dict()})
    return dg


__all__ = ["explore"]
