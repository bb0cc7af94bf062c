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

The diagram is a graph. Its nodes are the start point and the crossings; each
traced curve is cut at its crossings, and every piece between two consecutive
nodes is one diagram branch with its ``start`` and ``end`` point ids (a closed
loop through the start alone is one branch from the start to the start). A
branch that ends because the curve left the window, the box or the step budget
has ``end = None``: its ``branch.termination`` says why. A branch leaving a
crossing starts within ``delta`` of it (the first traced point on that curve).

Periodic parameter. When the problem's parameter has a period (``problem.periods[-1]``,
e.g. the angle of a circular path) and the window ``lam_range`` covers at least
one period, the window does not bound the tracing: every curve is followed
until it closes modulo the periods, so the diagram is the same for every such
window. The parameter of every point is reported in the window's reference
period ``[lo, lo + period)`` (``[0, period)`` for an unbounded window), see
:func:`lam_window`. A window shorter than a period (or any window on a
parameter that is not periodic) bounds the curves, each traced in both
directions from its start, a little beyond the window's ends and cut where it
first leaves the window, so that a crossing lying exactly on an end is
bracketed and located like any other; the rays of such a point that leave the
window are marked ``-1`` and listed in its ``info["rays_outside_window"]``.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import replace

import numpy as np

from .anm import ANMOptions
from .bifurcation import SPARSE_ANALYSIS_MIN_N, analyze_point, bifurcation_tangents
from .branch import Branch, Counters, Segment, Termination
from .diagram import Diagram
from .errors import ConvergenceError, SingularJacobianError
from .problem import Problem
from .singular import _hermite_bridge, continue_singular, kernel_analysis, solve_singular
from ..errors import InputError

log = logging.getLogger("flexkin.continuation")

CROSSING = "crossing of singular curves"
"""Kind of the diagram points where two (or more) curves of singular points cross."""

#: Largest ``|mu|`` (the extended system's distance to ``R = 0``) of a point that counts
#: as a solution of ``R = 0`` (not a singular point off the solution set).
MU_TOL = 1e-8
#: :func:`singular_along`: rank tolerance of the test at ``U`` itself, number of fixed
#: nudges of the probe starts (at a crossing), and the largest distance, in units of
#: ``h``, of a probe point from ``U``.
ALONG_START_RTOL = 1e-4
ALONG_NUDGES = 3
ALONG_MAX_DISTANCE = 100
#: A window covers a period when it is at least ``(1 - PERIOD_RTOL)`` periods long.
PERIOD_RTOL = 1e-12
#: Rank tolerance of the analyses at a located crossing (original and extended system).
CROSSING_RTOL = 1e-7
#: A point put back onto a singular curve from a ray is accepted within this many
#: ``delta`` of the point the ray leaves.
RAY_MAX_DISTANCE = 10
#: Gaps between a crossing and the end of a piece: up to ``SNAP_GAP`` the piece's end is
#: moved onto the point (its coefficients adjusted), up to ``BRIDGE_DELTAS * delta`` a
#: Hermite bridge joins them; crossings within ``BRIDGE_DELTAS * delta`` of a cut count.
SNAP_GAP = 1e-6
BRIDGE_DELTAS = 20.0
#: Relative distance (times ``max(1, length)``) under which a crossing is on a curve's end.
END_NODE_RTOL = 1e-9
#: Margin of the traced window beyond the window's ends: ``max(MARGIN_DELTAS * delta,
#: MARGIN_FRACTION * width)``.
MARGIN_DELTAS = 50.0
MARGIN_FRACTION = 1e-3


def is_singular_start(problem: Problem, U, rtol: float = 1e-8) -> bool:
    """Whether ``U`` looks like a point of a curve of singular points:
    ``[R_u R_lam]`` rank-deficient with a small residual. On a large sparse problem
    the rank comes from the sparse point analysis (no dense SVD)."""
    if getattr(problem, "sparse", False) and problem.n >= SPARSE_ANALYSIS_MIN_N:
        return analyze_point(problem, U, rtol=rtol).rank < problem.n
    ka = kernel_analysis(problem, U, rtol=rtol)
    return ka.rank < problem.n


def singular_along(problem: Problem, U, *, h: float = 1e-2, rtol: float = 1e-6) -> bool:
    """Whether the solutions near ``U`` are singular too (a curve of singular points).

    A single singular point (a bifurcation point of a regular diagram) is
    singular alone; on a curve of singular points (an architectural
    singularity) the points at ``lam +- h`` found by :func:`solve_singular`
    from ``u`` are solutions of ``R = 0`` (``mu = 0``) with ``[R_u R_lam]``
    rank-deficient as well.

    Parameters
    ----------
    problem : Problem
    U : (n+1,) array_like
        A solution ``(u, lam)``.
    h : float
        Offset in ``lam`` of the two probe points.
    rtol : float
        Relative rank threshold at the probes (their accuracy is that of the
        extended Newton, ~1e-12).

    Returns
    -------
    bool
    """
    U = np.asarray(U, dtype=float).reshape(-1)
    if not is_singular_start(problem, U, rtol=ALONG_START_RTOL):
        return False
    n = problem.n
    # At a crossing of singular curves the kernel is two-dimensional and the extended system
    # built at ``u`` itself is singular: then start the probe Newton from ``u`` nudged along a
    # few fixed directions (deterministic), where the kernel is one-dimensional again.
    nudges = [np.zeros(n)] + [h * np.cos(np.arange(n) * (k + 1) + k) for k in range(ALONG_NUDGES)]
    for lam in (U[-1] - h, U[-1] + h):
        s = None
        for du in nudges:
            try:
                s = solve_singular(problem, float(lam), U[:n] + du, maxiter=25)
                break
            except (ConvergenceError, SingularJacobianError, InputError, np.linalg.LinAlgError):
                continue
        if s is None:
            return False
        if abs(s.mu) > MU_TOL or np.max(np.abs(problem.wrap(s.U - U)[:n])) > ALONG_MAX_DISTANCE * h:
            return False
        if not is_singular_start(problem, s.U, rtol=rtol):
            return False
    return True


def lam_window(lam_range, period: float, lam0: float | None = None):
    """How a window on the parameter is traced and reported.

    Parameters
    ----------
    lam_range : (float, float) or None
        The user's window (``None``: unbounded; ends may be infinite).
    period : float
        Period of the parameter (``0``: not periodic).
    lam0 : float, optional
        The start's parameter: of a window wider than a period, the reference
        period is the one (counted from the lower end) that contains it.

    Returns
    -------
    trace_range : (float, float) or None
        The bound passed to the continuation: ``None`` when the parameter is
        periodic and the window covers at least one period (the curves are
        followed until they close modulo the period), else the window.
    ref : float or None
        On a periodic parameter with such a window, the start of the reference
        period ``[ref, ref + period)`` into which the parameter of every point
        is reduced: ``lo + k period`` (``lo`` the window's lower end; ``k = 0``,
        or for a window wider than a period the period that holds ``lam0``),
        else ``hi - (k + 1) period`` from a finite upper end ``hi``, else the
        multiple of the period at or below ``lam0`` (0 without ``lam0``).
        ``None`` when points are not reduced.
    """
    if lam_range is None:
        lo, hi = -math.inf, math.inf
    else:
        lo, hi = (float(x) for x in lam_range)
    if not (period > 0 and hi - lo >= period * (1.0 - PERIOD_RTOL)):
        return (None if lam_range is None else (lo, hi)), None
    x = 0.0 if lam0 is None else float(lam0)
    if math.isfinite(lo):
        k = max(math.floor((x - lo) / period), 0) if lam0 is not None else 0
        if math.isfinite(hi):
            k = min(k, max(math.floor((hi - lo) / period * (1.0 + PERIOD_RTOL)) - 1, 0))
        return None, lo + k * period
    if math.isfinite(hi):
        k = max(math.floor((hi - x) / period), 0) if lam0 is not None else 0
        return None, hi - (k + 1) * period
    return None, math.floor(x / period) * period


def reduce_lam(U, ref, period: float, tol: float = 1e-9) -> np.ndarray:
    """``U`` with its parameter reduced into ``[ref, ref + period)`` (a copy).

    A parameter within ``tol`` below ``ref + period`` goes to ``ref`` (a point
    on the window's upper end is the same as on its lower end), so the result
    lies in ``[ref - tol, ref + period - tol]``. ``ref = None`` returns an
    unchanged copy.
    """
    U = np.array(U, dtype=float, copy=True)
    if ref is None or not period > 0:
        return U
    x = (U[-1] - ref) % period
    if x > period - tol:
        x -= period
    U[-1] = ref + x
    return U


# --------------------------------------------------------------------------------------
# cutting curves into diagram branches
# --------------------------------------------------------------------------------------
def _taylor_shift(c: np.ndarray, a: float) -> np.ndarray:
    """Coefficients of ``p(a + x)`` from those of ``p(x)`` (rows: orders), Ruffini-Horner."""
    q = np.array(c, dtype=float, copy=True)
    K = q.shape[0] - 1
    for i in range(K):
        for j in range(K - 1, i - 1, -1):
            q[j] += a * q[j + 1]
    return q


def _segment_part(seg: Segment, a0: float, a1: float, s0: float, shift=None) -> Segment:
    """The part ``a0 <= a <= a1`` of ``seg`` as a segment starting at arc-length ``s0``
    (its coefficients re-expanded at ``a0``; ``shift`` added to the values)."""
    c = _taylor_shift(seg.coeffs, a0) if a0 > 0.0 else seg.coeffs.copy()
    if shift is not None:
        c[0] = c[0] + shift
    h = a1 - a0
    whole_end = a1 >= seg.a_max and seg.end is not None
    # a cut segment has no corrected end point (its end is the polynomial's value)
    end = seg.end + (0.0 if shift is None else shift) if whole_end else None
    return Segment(c, h, s0, seg.rcond, seg.residual_end if whole_end else math.nan,
                   seg.correction if whole_end else 0.0, end)


def _arc_segments(curve, s_a: float, s_b: float, s_base: float = 0.0, shift=None) -> list:
    """Segments of ``curve`` between global arc-lengths ``s_a < s_b``, re-based at ``s_base``."""
    tiny = 1e-12 * max(1.0, curve.length)
    out = []
    s = s_base
    for _, g0, seg in curve.segments:
        g1 = g0 + seg.a_max
        if g1 <= s_a + tiny or g0 >= s_b - tiny:
            continue
        a0 = max(s_a - g0, 0.0)
        a1 = min(s_b - g0, seg.a_max)
        if a1 - a0 <= tiny:
            continue
        part = _segment_part(seg, a0, a1, s, shift)
        out.append(part)
        s += part.a_max
    return out


def _piece_at(curve, s: float):
    """``(piece index, local arc-length)`` of global arc-length ``s``."""
    edges = np.cumsum([0.0] + [b.length for b in curve.branches])
    i = int(np.clip(np.searchsorted(edges, s, side="right") - 1, 0, len(curve.branches) - 1))
    return i, float(np.clip(s - edges[i], 0.0, curve.branches[i].length))


def _projected_tangent(seg: Segment, a: float, cols) -> np.ndarray:
    d = seg.derivative(a)[cols]
    return d / np.linalg.norm(d)


def _classify_crossing(problem: Problem, U, curve, s):
    """Kind, info and :class:`~continuation.bifurcation.PointAnalysis` (of the
    original system) of a crossing located on ``curve`` at ``s``.

    In the original system: the kernel dimension of ``[R_u R_lam]`` and the
    corank of ``R_u`` (analysis at the located point); in the extended system
    of the curve: its kernel dimension at the curve's extended state there.
    """
    n = problem.n
    an = analyze_point(problem, U, rtol=CROSSING_RTOL)
    ka = kernel_analysis(problem, U, rtol=CROSSING_RTOL)
    piece, loc = _piece_at(curve, s)
    b = curve.branches[piece]
    Xe = b(loc)
    Xe[:n] = U[:n]
    Xe[-1] = U[-1]
    ane = analyze_point(b.problem, Xe, rtol=CROSSING_RTOL)
    corank_u = n - ka.rank_u
    kind = CROSSING if corank_u >= 2 else "singular point (corank 1, unconfirmed crossing)"
    info = {
        "singular_curves": True,
        "original": {"kernel_dim_J": an.kernel_dim, "rank_J": an.rank, "rank_Ru": ka.rank_u,
                     "corank_Ru": corank_u, "classification": an.kind,
                     "sv_J": an.singular_values.tolist(), "sv_Ru": ka.sv_u.tolist()},
        "extended": {"kernel_dim": ane.kernel_dim, "rank": ane.rank,
                     "classification": ane.kind if ane.kernel_dim >= 2 else "regular point",
                     "sv_min": ane.singular_values[-2:].tolist()},
    }
    return kind, info, an


def _match_rays(dg: Diagram, arc, cols, ray_cos: float = 0.9) -> None:
    """Mark the rays of the arc's end points along which it leaves / arrives."""
    segs = arc.branch.segments
    for pid, seg, a, sign in ((arc.start, segs[0], 0.0, 1.0),
                              (arc.end, segs[-1], segs[-1].a_max, -1.0)):
        if pid is None:
            continue
        P = dg.points[pid]
        if not P.rays:
            continue
        t = sign * _projected_tangent(seg, a, cols)
        cos = np.array([float(t @ r) for r in P.rays])
        j = int(np.argmax(cos))
        if cos[j] >= ray_cos and P.explored[j] is None:
            P.explored[j] = arc.id


class _Explorer:
    """State of one :func:`explore_singular` run."""

    def __init__(self, problem, dg, start_id, delta, point_tol, ref, period, window):
        self.problem = problem
        self.dg = dg
        self.start_id = start_id
        self.delta = delta
        self.point_tol = point_tol
        self.ref = ref
        self.period = period
        self.window = window
        self.curves = []
        self.samples: dict = {}
        self.queue = deque()
        self.failures: list[dict] = []
        n = problem.n
        self.cols = list(range(n)) + [2 * n + 1]

    # --- points -------------------------------------------------------------------------
    def crossing_point(self, x, curve):
        """The diagram point of crossing ``x`` (new: classified, rays computed)."""
        dg = self.dg
        U = reduce_lam(x["U"], self.ref, self.period, self.point_tol)
        P = dg.find_point(U, self.point_tol, kinds=None)
        if P is not None and P.kind != "start":
            return P, False
        kind, info, an = _classify_crossing(self.problem, x["U"], curve, x["s"])
        P = dg.add_point(kind, U, kernel_dim=an.kernel_dim, info=info)
        dirs = bifurcation_tangents(self.problem, an)
        P.rays = dirs.rays
        P.explored = [None] * len(dirs.rays)
        P.info["degenerate_abe"] = dirs.degenerate
        P.info["abe_search"] = dirs.info()
        return P, True

    def queue_rays(self, P) -> None:
        """Put a point on every unexplored ray of ``P`` back onto a singular curve and
        queue it (or mark the ray when it lies on a curve already traced)."""
        wrap = self.problem.wrap
        for j, r in enumerate(P.rays):
            if P.explored[j] is not None:
                continue
            guess = P.U + self.delta * r
            if self.window is not None and not (
                    self.window[0] - self.point_tol <= guess[-1] <= self.window[1] + self.point_tol):
                P.explored[j] = -1
                P.info.setdefault("rays_outside_window", []).append(j)
                continue
            try:
                s = solve_singular(self.problem, float(guess[-1]), guess[:-1])
            except (ConvergenceError, InputError, np.linalg.LinAlgError) as e:
                self.fail(P, j, f"Newton's method on the extended system from the point "
                                f"predicted at distance {self.delta:g} along the ray failed: {e}")
                continue
            if abs(s.mu) > MU_TOL or np.max(np.abs(wrap(s.U - P.U))) > RAY_MAX_DISTANCE * self.delta:
                self.fail(P, j, f"Newton's method on the extended system from the point "
                                f"predicted along the ray converged elsewhere (mu = {s.mu:.2e})")
                continue
            k = _on_curves(self.curves, s.U, 0.05 * self.delta, wrap, self.samples)
            if k is not None:
                ids = self.dg.meta["curves"][k]["branches"]
                if ids:
                    P.explored[j] = ids[0]
            else:
                self.queue.append((s.U, P.id, j))

    def attach(self, segs: list, ia, ib) -> list:
        """Make an arc start and end exactly on its points (modulo the periods).

        An end within ``1e-6`` of its point (a crossing located on the exact
        curve, the arc cut on its polynomial) is moved onto it by a quadratic
        blend that vanishes at the other end of the segment (a change of the
        order of the series accuracy); a start within ``20 delta`` (the first
        point traced from a crossing) is joined to it by a cubic Hermite
        segment along the curve's tangent.
        """
        cols = self.cols
        wrap = self.problem.wrap
        segs = list(segs)
        if ia is not None:
            first = segs[0]
            d = wrap(self.dg.points[ia].U - first.start[cols])
            gap = float(np.max(np.abs(d)))
            if 0.0 < gap <= SNAP_GAP:
                c = first.coeffs.copy()
                h = first.a_max
                c[0, cols] += d
                c[1, cols] -= 2.0 * d / h
                c[2, cols] += d / (h * h)
                segs[0] = replace(first, coeffs=c)
            elif SNAP_GAP < gap <= BRIDGE_DELTAS * self.delta:
                t = first.unit_tangent(0.0)
                XP = first.start.copy()
                XP[cols] += d
                if float(t @ (first.start - XP)) > 0.0:
                    bridge = _hermite_bridge(XP, t, first.start, t, 0.0, first.order)
                    h = bridge.a_max
                    segs = [bridge] + [replace(sg, s0=sg.s0 + h) for sg in segs]
        if ib is not None:
            last = segs[-1]
            h = last.a_max
            d = wrap(self.dg.points[ib].U - last(h)[cols])
            gap = float(np.max(np.abs(d)))
            if 0.0 < gap <= SNAP_GAP:
                c = last.coeffs.copy()
                c[2, cols] += d / (h * h)
                end = None if last.end is None else last.end.copy()
                if end is not None:
                    end[cols] += d
                segs[-1] = replace(last, coeffs=c, end=end)
        return segs

    def fail(self, P, j: int, reason: str) -> None:
        P.explored[j] = -1
        self.failures.append({"point": P.id, "kind": P.kind, "lam": P.lam,
                              "kernel_dim": P.kernel_dim, "ray": j, "reason": reason})

    # --- curves -------------------------------------------------------------------------
    def add_curve(self, curve, origin: int, from_start: bool, direction: int) -> list:
        """Cut a traced curve at its crossings and store the pieces as diagram branches."""
        dg = self.dg
        L = curve.length
        new_points = []
        nodes = []
        near = BRIDGE_DELTAS * self.delta
        cut, exit_term = L, None
        if not curve.closed and self.window is not None and L > 0.0:
            # the curve is traced a little beyond the window (so that a crossing on
            # its end is bracketed and located); it is cut where it first leaves it
            s_exit = _first_exit(curve, *self.window)
            if s_exit is not None:
                cut, exit_term = s_exit, Termination.LAM_RANGE
        for x in curve.crossings(per_segment=4):
            if x["s"] > cut + near:
                continue
            if self.window is not None and not (self.window[0] - self.point_tol <= x["lam"]
                                                <= self.window[1] + self.point_tol):
                continue
            P, new = self.crossing_point(x, curve)
            if new:
                new_points.append(P)
            nodes.append((min(float(x["s"]), cut), P.id))
        end_node = None
        if nodes and cut - nodes[-1][0] <= END_NODE_RTOL * max(1.0, L) and not curve.closed:
            end_node = nodes.pop()[1]  # a crossing on the window's end ends the curve
        if curve.closed:
            if from_start:
                nodes = [(0.0, origin)] + nodes + [(L, origin)]
                arcs = [(nodes[i], nodes[i + 1]) for i in range(len(nodes) - 1)]
                seam = None
            elif nodes:
                arcs = [(nodes[i], nodes[i + 1]) for i in range(len(nodes) - 1)]
                seam = (nodes[-1], nodes[0])
            else:  # a loop with no crossing, reached from a point it does not pass through
                arcs = [((0.0, origin), (L, origin))]
                seam = None
        else:
            head = [] if (not from_start and nodes and nodes[0][1] == origin
                          and nodes[0][0] <= near) else [(0.0, origin)]
            nodes = head + nodes + [(cut, end_node)]
            arcs = [(nodes[i], nodes[i + 1]) for i in range(len(nodes) - 1)]
            seam = None
        pieces = []
        for (sa, ia), (sb, ib) in arcs:
            pieces.append((ia, ib, sb, _arc_segments(curve, sa, sb)))
        if seam is not None:
            (sa, ia), (sb, ib) = seam
            n = self.problem.n
            shift = np.zeros(2 * n + 2)
            if curve.period_shift is not None:
                shift[:n] = curve.period_shift[:n]
                shift[-1] = curve.period_shift[-1]
            segs = _arc_segments(curve, sa, L)
            s_base = segs[-1].s1 if segs else 0.0
            segs += _arc_segments(curve, 0.0, sb, s_base, shift)
            pieces.append((ia, ib, sb, segs))
        ids = []
        counters = curve.counters
        opts = curve.branches[0].options
        names = curve.branches[0].problem.names
        for ia, ib, sb, segs in pieces:
            if not segs:
                continue
            length = segs[-1].s1
            if ia is not None and ia == ib and length <= near and not (curve.closed and len(pieces) == 1):
                continue  # a stub across the crossing the curve was started from
            if exit_term is not None and sb >= cut and ib is None:
                term, msg = exit_term, exit_term.value
            elif ib is None:
                term, msg = curve.termination, curve.message
            elif ib == self.start_id and curve.closed:
                term, msg = Termination.CLOSED, curve.message
            else:
                term, msg = Termination.BIFURCATION, f"reached a {dg.points[ib].kind}"
            segs = self.attach(segs, ia, ib)
            br = Branch(None, segs, term, counters if not ids else Counters(), opts,
                        direction=direction, message=msg, names=names)
            br._loaded_points = []  # no folds / events are located on the extended arcs
            arc = dg.add_branch(br, start=ia, end=ib, kind="singular", columns=self.cols)
            _match_rays(dg, arc, self.cols)
            ids.append(arc.id)
        dg.meta.setdefault("curves", []).append({
            "branches": ids, "termination": curve.termination.name, "closed": curve.closed,
            "direction": direction, "message": curve.message,
            "period_shift": None if curve.period_shift is None else curve.period_shift.tolist(),
            "steps": curve.counters.steps})
        for P in new_points:
            self.queue_rays(P)
        return ids


def _first_exit(curve, lo: float, hi: float):
    """Global arc-length where the curve's parameter first leaves ``[lo, hi]`` (``None``
    if it stays inside), located by bisection on the segment polynomial."""
    for piece, g0, seg in curve.segments:
        c = seg.coeffs[:, -1]
        a = np.linspace(0.0, seg.a_max, 4 * seg.order + 1)
        lam = np.polynomial.polynomial.polyval(a, c)
        out = (lam < lo) | (lam > hi)
        if not out.any():
            continue
        j = int(np.argmax(out))
        if j == 0:
            return g0
        bound = lo if lam[j] < lo else hi
        f = lambda x: float(np.polynomial.polynomial.polyval(x, c)) - bound  # noqa: E731
        a0, a1 = float(a[j - 1]), float(a[j])
        f0 = f(a0)
        for _ in range(200):
            mid = 0.5 * (a0 + a1)
            fm = f(mid)
            if fm == 0.0 or a1 - a0 <= 1e-15 * max(1.0, a1):
                break
            if (fm > 0) == (f0 > 0):
                a0, f0 = mid, fm
            else:
                a1 = mid
        return g0 + 0.5 * (a0 + a1)
    return None


def _on_curves(curves, U, tol, wrap, samples=None):
    """Index of a traced curve through the point ``U = (u, lam)`` (``None``: none).

    ``U`` is an exact point of a singular curve (:func:`solve_singular`); it lies on a
    traced curve when the curve's polynomial has, at the same ``lam`` (or ``lam`` plus or
    minus the period), a state within the accuracy the curve was traced to there: the
    tolerance of a segment is ``max(10 err, 1e-9)``, ``err`` the larger of the Newton
    corrections measured at the ends of the segment and of its predecessor (the
    polynomial's error, largest at its end; ~1e-10 under the engine's residual bound,
    up to the series truncation error without it), capped at ``tol``. The tolerance so
    follows the traced curves and not ``eps``.

    Per curve, ``samples`` caches dense samples (a cheap rejection of far curves and
    of far segments) and, per segment, ``p0 = lam(0)``, the bound ``sum_{k>=1} |lam_k| a_max^k`` of
    ``|lam(a) - p0|`` and the tolerance: the roots of ``lam(a) = lam`` are only sought
    on the segments where ``|lam - p0|`` is within the bound.
    """
    from .branch import _poly_roots_in
    lam = float(U[-1])
    n = U.size - 1
    cache = {} if samples is None else samples
    for j, c in enumerate(curves):
        if c.length <= 0.0:
            continue
        dS = None
        if samples is not None:  # cheap rejection on dense samples of the curve
            if j not in samples:
                samples[j] = c.states(per_segment=12)
            S = samples[j]
            dS = np.max(np.abs(wrap(S - U)), axis=1)
            if np.min(dS) > 0.2:
                continue
        key = ("segments", j)
        if key not in cache:
            segs = [seg for b in c.branches for seg in b.segments]
            p0 = np.array([seg.coeffs[0, -1] for seg in segs])
            bound = np.array([np.sum(np.abs(seg.coeffs[1:, -1]
                                            * seg.a_max ** np.arange(1, seg.order + 1)))
                              for seg in segs])
            err = np.array([seg.correction if math.isfinite(seg.correction) else 0.0
                            for seg in segs])
            err = np.maximum(err, np.concatenate([[0.0], err[:-1]]))
            seg_tol = np.minimum(np.maximum(10.0 * err, 1e-9), tol)
            cache[key] = (segs, p0, (1.0 + 1e-8) * bound, seg_tol)
        segs, p0, bound, seg_tol = cache[key]
        for lam_img in {lam, *(lam + k * p for p in [c.base_problem.periods[-1]] if p > 0
                               for k in (-1, 1))}:
            for i in np.flatnonzero(np.abs(lam_img - p0) <= bound):
                seg = segs[i]
                # the 13 samples of the segment (12 a segment, then the next start) are
                # a_max / 12 apart along a unit-speed curve: a point of the segment within
                # its tolerance of U has one of them within a_max / 24 + tol (x 2 here)
                if dS is not None and \
                        np.min(dS[12 * i:12 * i + 13]) > seg.a_max / 12.0 + seg_tol[i]:
                    continue
                p = seg.coeffs[:, -1].copy()
                p[0] -= lam_img
                a = _poly_roots_in(p, seg.a_max)
                if a.size == 0:
                    continue
                d = np.zeros((a.size, n + 1))
                d[:, :n] = seg(a)[:, :n] - U[:n]
                if np.min(np.max(np.abs(wrap(d)), axis=1)) <= seg_tol[i]:
                    return j
    return None


def explore_singular(problem: Problem, u0, lam0, *, max_curves: int = 64, delta: float = 1e-3,
                     point_tol: float = 1e-6, order: int = 20, eps: float = 1e-8,
                     tol: float = 1e-10, max_steps: int = 2000, callback=None,
                     lam_range=None, box=None, **options) -> Diagram:
    """The diagram of curves of singular points reachable from ``(u0, lam0)``.

    Parameters
    ----------
    problem : Problem
    u0, lam0
        A point on (or near) a curve of singular points; put onto it by
        :func:`~continuation.singular.solve_singular`.
    max_curves : int
        Budget of traced curves (each direction of an open curve counts).
    delta : float
        Distance from a crossing at which the other curves are sought.
    point_tol : float
        Max-norm distance under which two points coincide. A start point lies on
        a traced curve within the accuracy measured along that curve (ten times
        the Newton correction at its step ends, at least 1e-9 and at most
        ``delta / 20``), not within ``point_tol``.
    order, eps, tol, max_steps, **options
        Passed to :func:`~continuation.singular.continue_singular`.
    lam_range : (float, float), optional
        Window on the parameter. On a periodic parameter a window covering a
        period does not bound the curves (see the module notes and
        :func:`lam_window`); otherwise the curves stop at its ends, each traced
        in both directions from its start.
    box : (lower, upper), optional
        Bounds on the state ``u`` (``n`` entries each); the curves stop there.
    callback : callable, optional
        ``callback(diagram, n_pending)`` after each curve.

    Returns
    -------
    Diagram
        A graph: branches of kind ``"singular"`` (their ``columns`` select
        ``(u, lam)`` from the extended unknowns) between the start point and
        the crossings, points of kind :data:`CROSSING` with ``info["original"]``
        (kernel dimension and rank of ``[R_u R_lam]``, corank of ``R_u``, and
        the classification :func:`~continuation.bifurcation.analyze_point`
        gives it) and ``info["extended"]`` (kernel dimension of the extended
        system of the curve there). ``meta["curves"]`` lists the traced curves
        (their branch ids, termination, closure); ``meta["lam_period"]`` and
        ``meta["lam_reference"]`` say how the parameter of the points was
        reduced (``diagram.periods`` holds the period of every unknown);
        ``meta["failed_rays"]`` counts the rays of crossings along which no
        curve could be started, ``meta["failures"]`` says why for each;
        ``meta["bounds"]`` counts the branches that end at no point
        (``end = None``) by termination (``LAM_RANGE``, ``BOX``, ...).

    Raises
    ------
    InputError
        Bad options, or ``lam0`` outside ``lam_range``.
    ConvergenceError
        When the start does not converge to a point of a singular curve.
    """
    if isinstance(max_curves, bool) or not isinstance(max_curves, int) or max_curves < 1:
        raise InputError(f"`max_curves` must be an integer >= 1, got {max_curves!r}")
    if lam_range is not None:
        lam_range = ANMOptions(lam_range=lam_range).lam_range
        if not lam_range[0] <= float(lam0) <= lam_range[1]:
            raise InputError(f"`lam0` = {float(lam0)!r} is outside `lam_range` = {lam_range!r}")
    period = float(problem.periods[-1])
    trace_range, ref = lam_window(lam_range, period, float(lam0))
    sol = solve_singular(problem, float(lam0), u0, presolve=20)
    if abs(sol.mu) > MU_TOL:
        raise ConvergenceError(
            f"explore_singular: the start at {problem.lam_name} = {float(lam0):g}", abs(sol.mu),
            sol.iterations, math.nan,
            reason="converged to a singular point off the solution set (mu != 0)")
    dg = Diagram(problem.names, problem, meta={
        "problem": problem.name, "params": dict(problem.params), "singular_curves": True,
        "options": {"order": order, "eps": eps, "tol": tol, "delta": delta},
        "lam_range": lam_range, "trace_range": trace_range,
        "lam_period": period if period > 0 else None, "lam_reference": ref, "box": box})
    start = dg.add_point("start", reduce_lam(sol.U, ref, period, point_tol),
                         info={"singular": True, "mu": sol.mu})
    traced = trace_range
    if trace_range is not None:  # a margin beyond the window's ends (see add_curve)
        lo, hi = trace_range
        m = (max(MARGIN_DELTAS * delta, MARGIN_FRACTION * (hi - lo)) if math.isfinite(hi - lo)
             else MARGIN_DELTAS * delta)
        traced = (lo - m, hi + m)
    kw = dict(order=order, eps=eps, tol=tol, max_steps=max_steps, correct_start=False,
              lam_range=traced, box=box, **options)
    ex = _Explorer(problem, dg, start.id, delta, point_tol, ref, period, trace_range)
    ex.queue.append((sol.U.copy(), start.id, None))
    while ex.queue and len(ex.curves) < max_curves:
        U, origin, ray = ex.queue.popleft()
        if ray is not None:
            if dg.points[origin].explored[ray] is not None:
                continue
            k = _on_curves(ex.curves, U, 0.05 * delta, problem.wrap, ex.samples)
            if k is not None:
                ids = dg.meta["curves"][k]["branches"]
                dg.points[origin].explored[ray] = ids[0] if ids else -1
                continue
        n_before = len(dg.meta.get("curves", []))
        for direction in (1, -1):
            curve = continue_singular(problem, U[:-1], U[-1], direction, **kw)
            ex.curves.append(curve)
            ex.add_curve(curve, origin, ray is None, direction)
            if curve.closed:
                break
        if ray is not None and dg.points[origin].explored[ray] is None:
            ids = [i for c in dg.meta["curves"][n_before:] for i in c["branches"]]
            if ids:
                dg.points[origin].explored[ray] = ids[-1]
            elif all(c["termination"] in ("LAM_RANGE", "BOX")
                     for c in dg.meta["curves"][n_before:]):
                # the ray leaves the window or the box right away: not a failure
                dg.points[origin].explored[ray] = -1
                dg.points[origin].info.setdefault("rays_outside_window", []).append(ray)
            else:  # nothing could be traced from the ray's start
                ex.fail(dg.points[origin], ray, "no step could be taken from the ray's start: "
                        + "; ".join(c["message"] for c in dg.meta["curves"][n_before:]))
                log.warning("no branch left point %d along ray %d", origin, ray)
        if callback is not None:
            callback(dg, len(ex.queue))
    pending = sum(1 for p in dg.points for e in p.explored if e is None)
    bounds: dict[str, int] = {}
    for b in dg.branches:  # why the branches that end at no point stopped
        if b.end is None:
            bounds[b.branch.termination.name] = bounds.get(b.branch.termination.name, 0) + 1
    dg.meta.update({"bounds": bounds, "n_curves": len(ex.curves), "pending": pending, "failed_rays": len(ex.failures),
                    "failures": ex.failures,
                    "budget_exhausted": bool(ex.queue) and len(ex.curves) >= max_curves,
                    "counters": dg.counters.as_dict()})
    return dg


__all__ = ["CROSSING", "explore_singular", "is_singular_start", "lam_window", "reduce_lam",
           "singular_along"]
