"""The short pieces that join a branch to a bifurcation point, held to the residual bound.

Two kinds of segments of a branch are not ANM steps: the *connector* from a
bifurcation point to the first corrected point of a branch leaving it
(:func:`continuation.explore`), and the *end piece* of a branch cut at a located
bifurcation point, on the series re-expanded close to it (the bifurcation
detectors). Both are held to the residual bound ``residual_tol`` of the regular
steps:

* an end piece on a series is checked by the compiled residual check of the
  steps (:func:`continuation._kernels.residual_bounded_step`, the samples
  :data:`~continuation.anm.RESIDUAL_SAMPLES`); where it fails, the series is
  kept up to the longest step that passes, and the rest up to the point is a
  connector;
* a connector is a piecewise cubic Hermite curve through Newton-corrected points
  of the branch, halved until the residual max-norm sampled at
  :data:`PIECE_SAMPLES` of every piece is at most ``PIECE_MARGIN * residual_tol``
  (:func:`bounded_hermite`).

Both start or end at a located bifurcation point, whose own residual is that of
the polynomial or corrected end it was located on; a connector keeps that residual
however often it is halved, so the detectors first put the point back onto
``R = 0`` (:func:`settle_point`).

A piece that cannot be brought within the bound (:data:`MAX_HALVINGS` halvings,
or no corrected point found) is kept as it is and reported by the callers with
its sampled residual.
"""

from __future__ import annotations

import math

import numpy as np

from . import _kernels as K
from ._workspace import STATUS_NOT_CONVERGED, STATUS_OK
from .branch import Segment
from .errors import TaylorDomainError

#: Interior fractions of a connector piece at which its residual is sampled (the
#: error of a Hermite interpolant vanishes at both ends and peaks inside).
PIECE_SAMPLES = np.linspace(0.0, 1.0, 9)[1:-1]
#: A connector piece is accepted when its sampled residual is at most this times
#: ``residual_tol`` (a margin for the maximum between the samples).
PIECE_MARGIN = 0.5
#: Halvings of a connector piece at most (a piece ``2^-12`` of the connector).
MAX_HALVINGS = 12
#: Newton iterations at an interior point of a connector, and its tolerance relative to
#: ``residual_tol``.
PIECE_NEWTON = 12
PIECE_NEWTON_RTOL = 1e-2
#: An interior point moved by Newton more than this fraction of its piece's chord is
#: not on the branch the piece follows (the refinement stops there).
PIECE_MAX_MOVE = 0.25
#: Gauss-Newton iterations of :func:`settle_point` at most.
SETTLE_ITERATIONS = 4
#: Singular values of ``J`` at most this times the largest are dropped by
#: :func:`settle_point` (the kernel of ``J`` at the singular point and near it).
SETTLE_RCOND = 1e-6
#: :func:`settle_point` moves a point by at most this (max-norm, relative to
#: ``max(1, |U|)``): farther, it would not be the same point.
SETTLE_MAX_MOVE = 1e-6
#: Unknowns above which :func:`settle_point` leaves a point as it is (it needs a
#: dense SVD of ``J``).
SETTLE_DENSE_MAX = 400


def hermite(U0, t0, U1, t1, s0: float = 0.0) -> Segment:
    """Cubic Hermite segment from ``U0`` (unit tangent ``t0``) to ``U1`` (unit tangent
    ``t1``), parameterised on ``[0, h]``, ``h = |U1 - U0|``."""
    h = float(np.linalg.norm(U1 - U0))
    D = U1 - U0 - t0 * h
    E = t1 - t0
    c3 = (E * h - 2.0 * D) / h ** 3
    c2 = (3.0 * D - E * h) / h ** 2
    return Segment(np.stack([U0, t0, c2, c3]), h, s0, math.nan, 0.0, 0.0, U1.copy())


def sampled_residual(ws, seg: Segment, fractions=PIECE_SAMPLES) -> float:
    """Largest residual max-norm of ``seg`` at ``fractions`` of its length (``inf``
    where a sample leaves the residual's domain)."""
    worst = 0.0
    for f in fractions:
        try:
            v = ws.residual(seg(f * seg.a_max))
        except TaylorDomainError:
            return math.inf
        if not v <= worst:  # (a NaN is the worst)
            worst = v if math.isfinite(v) else math.inf
    return worst


def _maxnorm_residual(problem, U) -> float:
    try:
        v = float(np.max(np.abs(problem.residual_U(U))))
    except TaylorDomainError:
        return math.inf
    return v if math.isfinite(v) else math.inf


def settle_point(problem, U):
    """A located singular point put back onto ``R = 0``.

    A bifurcation point is located on a polynomial of the branch (a step's, a
    re-expanded or a cleaned series) or at a corrected step end, so its residual
    is that of the polynomial there: up to ``tol`` (a corrected end) or more (a
    cleaned series is checked to 1e-6). A connector from or to the point starts
    with that residual however often it is halved, so the point is first moved
    onto ``R = 0`` by minimum-norm Gauss-Newton steps ``dU = -J^+ R``, ``J^+``
    the pseudo-inverse of ``J = dR/dU`` without its singular values at most
    :data:`SETTLE_RCOND` times the largest (``J`` is singular at the point: the
    residual of a point off it by ``d`` is ``J d + O(|d|^2)``, and the steps
    remove the first term). A step is kept while it at least halves the residual
    max-norm and the point stays within :data:`SETTLE_MAX_MOVE` of where it was
    located.

    Parameters
    ----------
    problem : Problem
    U : (n+1,) ndarray
        The located point (not modified).

    Returns
    -------
    (n+1,) ndarray
        The settled point (a copy; ``U`` itself when no step lowers the
        residual, or above :data:`SETTLE_DENSE_MAX` unknowns).
    """
    U0 = np.asarray(U, dtype=float)
    if U0.shape[0] - 1 > SETTLE_DENSE_MAX:
        return U0
    r = _maxnorm_residual(problem, U0)
    if not math.isfinite(r) or r == 0.0:
        return U0
    reach = SETTLE_MAX_MOVE * max(1.0, float(np.max(np.abs(U0))))
    best, r_best = U0, r
    for _ in range(SETTLE_ITERATIONS):
        try:
            R, J = problem.jacobian_U(best)
        except TaylorDomainError:
            break
        if not (np.all(np.isfinite(R)) and np.all(np.isfinite(J))):
            break
        W, sv, Vt = np.linalg.svd(J, full_matrices=False)
        keep = sv > SETTLE_RCOND * sv[0]
        if not np.any(keep):
            break
        dU = -(Vt[keep].T @ ((W[:, keep].T @ R) / sv[keep]))
        Un = best + dU
        rn = _maxnorm_residual(problem, Un)
        if not rn <= 0.5 * r_best or float(np.max(np.abs(Un - U0))) > reach:
            break
        best, r_best = Un, rn
        if rn == 0.0:
            break
    return best if best is U0 else best.copy()


def _branch_tangent(problem, U, along):
    """Unit null vector of ``J(U)`` oriented along ``along``."""
    if problem.sparse:  # (no dense SVD on the sparse engine: the bordered sparse LU)
        from .anm import initial_tangent
        t = initial_tangent(problem, U, 1)
    else:
        _, J = problem.jacobian_U(U)
        t = np.linalg.svd(J)[2][-1]
    if float(t @ along) < 0.0:
        t = -t
    return t / np.linalg.norm(t)


def bounded_hermite(ws, U0, t0, U1, t1, rtol, s0: float = 0.0):
    """A piecewise cubic Hermite curve from ``(U0, t0)`` to ``(U1, t1)`` on the branch,
    refined until every piece satisfies the residual bound.

    A piece whose residual sampled at :data:`PIECE_SAMPLES` exceeds
    ``PIECE_MARGIN * rtol`` is split at its midpoint: the midpoint is put back onto
    ``R = 0`` by Newton's method in the hyperplane normal to the piece's tangent
    there, and the branch tangent there (the null vector of ``J``) joins the two
    halves. ``U0`` may be a singular point (a bifurcation point, ``t0`` a tangent ray):
    the corrected points are regular points of the branch.

    Parameters
    ----------
    ws : _Workspace
        Of the problem (its residual and Newton correction).
    U0, t0, U1, t1 : (n+1,) ndarray
        Ends and unit tangents.
    rtol : float or None
        The bound (``None``: one Hermite piece, not checked).
    s0 : float
        Pseudo-arc-length of the first piece's start.

    Returns
    -------
    (segments, worst)
        The pieces (consecutive ``s0``, each ending exactly where the next starts)
        and the largest sampled residual of the pieces kept.
    """
    if rtol is None:
        seg = hermite(U0, t0, U1, t1, s0)
        return [seg], sampled_residual(ws, seg)
    problem = ws.problem
    accept = PIECE_MARGIN * rtol
    out: list = []
    worst = 0.0
    # depth-first, left to right: the pieces come out in order
    todo = [(U0, t0, U1, t1, 0)]
    while todo:
        A, tA, Bp, tB, depth = todo.pop()
        seg = hermite(A, tA, Bp, tB)
        w = sampled_residual(ws, seg)
        if w <= accept or depth >= MAX_HALVINGS:
            out.append(seg)
            worst = max(worst, w)
            continue
        h = seg.a_max
        Um = seg(0.5 * h)
        tm = seg.unit_tangent(0.5 * h)
        Uc = Um.copy()
        try:
            status, _, res, _ = ws.correct(Uc, tm, PIECE_NEWTON_RTOL * rtol, PIECE_NEWTON)
        except TaylorDomainError:
            status, res = STATUS_NOT_CONVERGED, math.inf
        ok = (status == STATUS_OK or (status == STATUS_NOT_CONVERGED and res <= accept)) \
            and np.all(np.isfinite(Uc)) and float(np.max(np.abs(Uc - Um))) <= PIECE_MAX_MOVE * h
        if not ok:
            out.append(seg)
            worst = max(worst, w)
            continue
        tc = _branch_tangent(problem, Uc, tm)
        todo.append((Uc, tc, Bp, tB, depth + 1))  # (popped after the left half)
        todo.append((A, tA, Uc, tc, depth + 1))
    s = s0
    segs = []
    for seg in out:
        segs.append(Segment(seg.coeffs, seg.a_max, s, math.nan, 0.0, 0.0, seg.end))
        s += seg.a_max
    return segs, worst


def bounded_end_pieces(cont, coeffs, b: float, s0: float, U, t):
    """The end of a branch on the series ``coeffs`` up to ``a = b``, where the
    located bifurcation point ``U`` (tangent ``t``) is, held to the residual bound.

    The series piece is checked by the compiled residual check of the regular steps
    (:func:`continuation._kernels.residual_bounded_step`, at
    :data:`~continuation.anm.RESIDUAL_SAMPLES`). When it passes on the whole of
    ``[0, b]`` it is the end piece as it is; otherwise the series is kept up to the
    longest step ``a' < b`` that passes, and ``[a', b]`` is replaced by the
    connector :func:`bounded_hermite` from ``U(a')`` to ``U``.

    Parameters
    ----------
    cont : ANMContinuer
        The continuer (its options, probe workspace and counters).
    coeffs : (K+1, n+1) ndarray
    b : float
    s0 : float
        Pseudo-arc-length of the piece's start.
    U, t : (n+1,) ndarray
        The point and its unit tangent.

    Returns
    -------
    (segments, worst)
        The segments (the last ends exactly at ``U``) and the largest sampled
        residual of a connector piece kept (0 when the series piece passes).
    """
    from .anm import RESIDUAL_CUT_MAX, RESIDUAL_CUT_MIN, RESIDUAL_SAFETY, RESIDUAL_SAMPLES, STEP_CUT
    opts = cont.options
    rtol = opts.residual_tol
    whole = [Segment(coeffs, b, s0, math.nan, 0.0, 0.0, U.copy())]
    if rtol is None or not b > 0.0:
        return whole, 0.0
    probe = cont._probe
    cc = np.ascontiguousarray(coeffs, dtype=float)
    if probe.sparse:  # (the sparse workspace's port of the same compiled check)
        a, ok, evals, short, _ = probe.residual_bounded_step(
            cc, float(b), RESIDUAL_SAMPLES, float(rtol), float(opts.min_step),
            float(opts.order + 1), RESIDUAL_CUT_MIN, RESIDUAL_CUT_MAX, RESIDUAL_SAFETY, STEP_CUT)
    else:
        a, ok, evals, short, _ = K.residual_bounded_step(
            probe.T, *probe.args, probe.out, cc, float(b), RESIDUAL_SAMPLES, float(rtol),
            float(opts.min_step), float(opts.order + 1), RESIDUAL_CUT_MIN, RESIDUAL_CUT_MAX,
            RESIDUAL_SAFETY, STEP_CUT, np.empty(cc.shape[1]), probe.r)
    cont.counters.residual_evaluations += evals
    if ok and short == 0:
        return whole, 0.0
    segs = []
    if ok and a > 0.0:
        Ua = Segment(cc, a, s0)(a)
        ta = Segment(cc, a, s0).unit_tangent(a)
        segs.append(Segment(coeffs, a, s0, math.nan, 0.0, 0.0, Ua.copy()))
        s = s0 + a
    else:
        Ua, ta, s = cc[0].copy(), cc[1] / np.linalg.norm(cc[1]), s0
    if float(np.max(np.abs(U - Ua))) == 0.0:
        return segs or whole, 0.0
    pieces, worst = bounded_hermite(probe, Ua, ta, U, t, rtol, s)
    return segs + pieces, worst


__all__ = ["bounded_end_pieces", "bounded_hermite", "hermite", "sampled_residual", "settle_point"]
