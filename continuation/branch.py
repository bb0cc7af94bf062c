"""Branches as piecewise Taylor polynomials, and special points located on them."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from enum import Enum
from functools import cached_property

import numpy as np

from . import _kernels as K
from ._workspace import _Workspace
from .tape import Tape, trace
from ..errors import InputError

log = logging.getLogger("flexkin.continuation")


class Termination(str, Enum):
    """Why a branch stopped. The values are the messages."""

    LAM_RANGE = "left the parameter range"
    BOX = "left the state box"
    MAX_STEPS = "reached the maximum number of steps"
    CLOSED = "returned to its start point (closed branch)"
    SINGULAR = "the bordered Jacobian is singular (a singular point is reached)"
    BADLY_SCALED = ("the bordered Jacobian is too badly scaled to factor (not a singular "
                    "point)")
    STEP_TOO_SMALL = "the step length fell below its minimum (a singular point is near)"
    CORRECTION_FAILED = "the Newton correction of a step end failed"
    DOMAIN = "the residual is not analytic at the current point"
    CALLBACK = "stopped by the callback"
    BIFURCATION = "reached a bifurcation point"
    RUNNING = "running"


@dataclass
class Counters:
    """Work done by a continuation run."""

    steps: int = 0
    residual_evaluations: int = 0
    jacobian_evaluations: int = 0
    factorisations: int = 0
    series_orders: int = 0
    corrections: int = 0
    newton_iterations: int = 0
    residual_shortenings: int = 0

    def as_dict(self) -> dict:
        return dict(self.__dict__)


#: Gauss-Legendre nodes and weights (20 per panel) and panels per segment of the
#: true arc length quadrature (:meth:`Segment.arc_length`).
_GAUSS = np.polynomial.legendre.leggauss(20)
_PANELS = 8

# --- named thresholds of the root finding and refinement on the segments

#: Slack of the test that a pseudo-arc-length lies on the branch, ``[-S_SLACK,
#: length * (1 + S_SLACK) + S_SLACK]``.
S_SLACK = 1e-12
#: Samples per segment of :attr:`Branch.lam_span`.
LAM_SPAN_SAMPLES = 40
#: :func:`_poly_roots_in`: roots this far outside ``[0, 1]`` (the scaled step) still count...
ROOT_MARGIN = 1e-9
#: ...no root is looked for when ``|p(0)|`` exceeds ``(1 + ROOT_NONE_RTOL)`` times the
#: sum of the other coefficients' moduli (``p`` cannot vanish on the step)...
ROOT_NONE_RTOL = 1e-9
#: ...a root is real when its imaginary part is at most this times ``max(1, |root|)``...
ROOT_IMAG_RTOL = 1e-7
#: ...it is polished by this many Newton steps on the scaled polynomial...
ROOT_POLISH_STEPS = 3
#: ...and kept when the polynomial there is at most this times its largest coefficient.
ROOT_RESIDUAL_RTOL = 1e-8
#: Floor under which a scaled coefficient counts as zero.
TINY = 1e-300
#: Two roots closer than this times ``max(1, length)`` are one (:meth:`Branch.at_lam`).
SAME_S_AT_LAM = 1e-9
#: Two roots closer than this times ``max(1, length)`` are one (special points).
SAME_S_ROOTS = 1e-7
#: Residual tolerance of the Newton corrections of refined points (and of ``at_lam``
#: with ``refine``), and the iterations allowed to each correction.
REFINE_TOL = 1e-13
REFINE_NEWTON = 12
#: Newton iterations on the re-expanded polynomial's root, stopped at a relative step of
#: ``REFINE_ROOT_RTOL``; the refinement has converged when the root is within
#: ``REFINE_TOL`` of the expansion point.
REFINE_ROOT_ITERATIONS = 30
REFINE_ROOT_RTOL = 1e-16
#: A refined point is on the branch when its pseudo-arc-length lies in ``[-SLACK,
#: length * (1 + SLACK) + SLACK]`` with ``SLACK = REFINE_S_SLACK`` (times ``max(1,
#: length)`` at the start); a root within ``REFINE_S_SLACK * max(1, length)`` of an end
#: is an end point (a special point only inside a closed branch).
REFINE_S_SLACK = 1e-9


@dataclass(frozen=True, eq=False)
class Segment:
    """One ANM step: ``U(a) = sum_k coeffs[k] a^k`` for ``0 <= a <= a_max``.

    Attributes
    ----------
    coeffs : (K + 1, n + 1) ndarray
        Taylor coefficients; ``coeffs[0]`` is the expansion point, ``coeffs[1]``
        the unit tangent.
    a_max : float
        Validity range (the step length).
    s0 : float
        Pseudo-arc-length of the segment start along the branch.
    rcond : float
        Smallest pivot of the bordered Jacobian relative to its largest entry.
    residual_end : float
        Residual max-norm at ``U(a_max)`` before any correction.
    correction : float
        Max-norm of the Newton correction applied to the end point (0 if none).
    end : (n + 1,) ndarray
        The (corrected) end point, where the next segment starts.
    """

    coeffs: np.ndarray
    a_max: float
    s0: float
    rcond: float = float("nan")
    residual_end: float = float("nan")
    correction: float = 0.0
    end: np.ndarray | None = None

    @property
    def order(self) -> int:
        return self.coeffs.shape[0] - 1

    @property
    def start(self) -> np.ndarray:
        return self.coeffs[0]

    @property
    def tangent(self) -> np.ndarray:
        return self.coeffs[1]

    @property
    def s1(self) -> float:
        return self.s0 + self.a_max

    def __call__(self, a):
        """``U(a)`` by Horner's rule; ``a`` scalar -> (m,), array (p,) -> (p, m)."""
        return self.derivative(a, 0)

    def derivative(self, a, order: int = 1):
        """``d^order U / da^order`` at ``a`` (compiled Horner's rule)."""
        c = self.coeffs
        if isinstance(a, (float, np.floating)):  # (the common scalar call: fewer conversions)
            out = np.empty((1, c.shape[1]))
            K.horner(c if c.flags.c_contiguous else np.ascontiguousarray(c),
                     np.array([a], dtype=float), int(order), out)
            return out[0]
        a = np.asarray(a, dtype=float)
        flat = np.ascontiguousarray(a.reshape(-1))
        out = np.empty((flat.size, c.shape[1]))
        K.horner(np.ascontiguousarray(c), flat, int(order), out)
        return out.reshape(a.shape + (c.shape[1],))

    def unit_tangent(self, a) -> np.ndarray:
        d = self.derivative(a)
        if d.ndim == 1:  # (np.linalg.norm of a vector, without its overhead)
            return d / math.sqrt(float(np.dot(d, d)))
        return d / np.linalg.norm(d)

    def arc_length(self, a=None) -> float:
        """True (Euclidean) arc length of the curve ``U`` in ``(u, lam)`` from 0 to ``a``.

        ``int_0^a ||U'(x)||_2 dx`` by composite Gauss-Legendre quadrature (8
        panels of 20 nodes) on the segment polynomial; ``a`` defaults to
        ``a_max``. The pseudo-arc-length ``a`` itself is the projection
        ``<U(a) - U(0), U_1>`` on the start tangent, shorter than the true length
        where the branch turns within the step.
        """
        a = self.a_max if a is None else float(a)
        if a == 0.0:
            return 0.0
        x, w = _GAUSS
        edges = np.linspace(0.0, a, _PANELS + 1)
        h = np.diff(edges)
        pts = (edges[:-1, None] + 0.5 * h[:, None] * (x[None, :] + 1.0)).reshape(-1)
        speed = np.linalg.norm(self.derivative(pts), axis=1).reshape(_PANELS, -1)
        return float(np.sum(0.5 * h * (speed @ w)))


@dataclass(frozen=True)
class SpecialPoint:
    """A located point of a branch.

    Attributes
    ----------
    kind : str
        ``"fold"``, ``"event"``, ``"extremum"``, ...
    s : float
        Pseudo-arc-length along the branch.
    U : (n + 1,) ndarray
        The point ``(u, lam)``.
    tangent : (n + 1,) ndarray
        Unit tangent of the branch at the point.
    label : str
        Free text (the event name, the component of an extremum).
    info : dict
        Extra data (e.g. ``residual``, ``d2lam`` for a fold).
    """

    kind: str
    s: float
    U: np.ndarray
    tangent: np.ndarray
    label: str = ""
    info: dict = field(default_factory=dict)

    @property
    def lam(self) -> float:
        return float(self.U[-1])

    @property
    def u(self) -> np.ndarray:
        return self.U[:-1]

    def as_dict(self, names=None) -> dict:
        d = {"kind": self.kind, "label": self.label, "s": float(self.s), "lam": self.lam}
        names = names or [f"U{i}" for i in range(self.U.size)]
        d.update({nm: float(v) for nm, v in zip(names, self.U)})
        d.update({k: (float(v) if isinstance(v, (int, float, np.floating, np.integer))
                      and not isinstance(v, (bool, np.bool_)) else v)
                  for k, v in self.info.items()})
        return d


def _poly_roots_in(p, a_max, margin=ROOT_MARGIN):
    """Real roots of ``sum_k p[k] a^k`` in ``[0, a_max]`` (scaled to [0, 1])."""
    p = np.ascontiguousarray(p, dtype=float)
    if K.poly_far_from_zero(p, float(a_max), ROOT_NONE_RTOL):  # (compiled: every segment)
        return np.empty(0)  # |p(a) - p(0)| < |p(0)| on the whole interval: no root
    scale = a_max ** np.arange(p.size)
    q = p * scale
    nz = np.flatnonzero(np.abs(q) > TINY)
    if nz.size == 0 or nz[-1] == 0:
        return np.empty(0)
    q = q[: nz[-1] + 1]
    r = np.polynomial.polynomial.polyroots(q)
    mag = np.max(np.abs(q))
    real = r[np.abs(r.imag) <= ROOT_IMAG_RTOL * np.maximum(1.0, np.abs(r))].real
    real = real[(real >= -margin) & (real <= 1.0 + margin)]
    out = []
    dq = np.polynomial.polynomial.polyder(q)
    for x in np.sort(real):
        for _ in range(ROOT_POLISH_STEPS):  # polish on the scaled polynomial
            d = np.polynomial.polynomial.polyval(x, dq)
            if d == 0:
                break
            x -= np.polynomial.polynomial.polyval(x, q) / d
        if -margin <= x <= 1.0 + margin and abs(np.polynomial.polynomial.polyval(x, q)) <= ROOT_RESIDUAL_RTOL * mag:
            out.append(min(max(x, 0.0), 1.0) * a_max)
    return np.asarray(out)


class Branch:
    """A continuous branch: a string of Taylor segments.

    Positions along a branch are pseudo-arc-lengths ``s``: the sum of the
    previous step lengths plus ``a``, the projection of ``U(a) - U(0)`` on the
    step's start tangent (what the ANM expands in). ``s`` is monotone along the
    branch but is not its true length; :meth:`arc_length` gives that.

    Evaluate it at any pseudo-arc-length with ``branch(s)``, at any parameter value
    with :meth:`at_lam`; its folds (turning points, ``dlam/da = 0``) and user
    events are located by root finding on the segment polynomials, then refined
    by re-expansion of the series at the root.

    Attributes
    ----------
    problem : Problem
    segments : list of Segment
    termination : Termination
    counters : Counters
    options : ANMOptions
    """

    def __init__(self, problem, segments, termination, counters, options, events=(),
                 direction=1, message="", bifurcations=(), names=None):
        self.problem = problem
        if names is None:
            if problem is None:
                raise InputError("a Branch without a problem needs `names`")
            names = problem.names
        self.names = tuple(names)
        self.n = len(self.names) - 1
        self.name = problem.name if problem is not None else "branch"
        self._loaded_points = None
        self.segments = list(segments)
        self.termination = termination
        self.counters = counters
        self.options = options
        self.direction = direction
        self.message = message or termination.value
        self._event_specs = list(events)
        #: Candidates (roots of the segment polynomials) whose refinement did not
        #: converge: not special points, never listed by ``folds``, ``events`` or
        #: ``special_points``; kept here, kind ``"fold candidate"`` etc., for diagnosis.
        self.rejected: list[SpecialPoint] = []
        self.bifurcations: list[SpecialPoint] = list(bifurcations)
        self._s0 = np.array([seg.s0 for seg in self.segments])

    # --- geometry -------------------------------------------------------------------
    def __len__(self):
        return len(self.segments)

    def __repr__(self):
        lo, hi = self.lam_span
        return (f"Branch({self.name!r}, {len(self.segments)} segments, s in [0, "
                f"{self.length:.6g}], {self.names[-1]} in [{lo:.6g}, {hi:.6g}], "
                f"termination={self.termination.name})")

    @property
    def length(self) -> float:
        """Total pseudo-arc-length ``s`` (the sum of the step lengths ``a_max``).

        Each step's ``a`` is the projection of the chord on the step's start
        tangent, so this depends on the steps (e.g. on ``order``) and is shorter
        than the true length of the curve; the true length is
        :meth:`arc_length`.
        """
        return self.segments[-1].s1 if self.segments else 0.0

    def arc_length(self, s=None) -> float:
        """True (Euclidean) length of the branch in ``(u, lam)`` up to ``s``.

        Parameters
        ----------
        s : float, optional
            Pseudo-arc-length up to which to measure (default: the whole branch,
            ``s = length``).

        Returns
        -------
        float
            ``int ||dU/da||_2 da`` over the segments, by Gauss-Legendre
            quadrature on each segment polynomial (independent of the steps:
            the same curve gives the same length at any ``order`` or ``eps``).
            Connector segments and corrected junctions are included as they
            are (the junction jumps, below the residual bound's effect, are not
            counted).
        """
        if s is None:
            return float(sum(seg.arc_length() for seg in self.segments))
        s = float(s)
        if not (math.isfinite(s) and -S_SLACK <= s <= self.length * (1 + S_SLACK) + S_SLACK):
            raise InputError(f"`s` must lie in [0, {self.length:.6g}], got {s}")
        total = 0.0
        for seg in self.segments:
            if s >= seg.s1:
                total += seg.arc_length()
            else:
                total += seg.arc_length(max(s - seg.s0, 0.0))
                break
        return float(total)

    @property
    def start(self) -> np.ndarray:
        return self.segments[0].start if self.segments else np.full(self.n + 1, np.nan)

    @property
    def end(self) -> np.ndarray:
        if not self.segments:
            return np.full(self.n + 1, np.nan)
        last = self.segments[-1]
        return last.end if last.end is not None else last(last.a_max)

    @cached_property
    def lam_span(self) -> tuple[float, float]:
        if not self.segments:
            return (math.nan, math.nan)
        lam = self(np.linspace(0, self.length, LAM_SPAN_SAMPLES * len(self.segments) + 1))[:, -1]
        return float(lam.min()), float(lam.max())

    def _locate_s(self, s):
        i = np.searchsorted(self._s0, s, side="right") - 1
        return np.clip(i, 0, len(self.segments) - 1)

    def __call__(self, s):
        """``U(s)`` for pseudo-arc-length ``s`` (scalar -> (n+1,), array (p,) -> (p, n+1))."""
        if not self.segments:
            raise InputError("the branch has no segments")
        s = np.asarray(s, dtype=float)
        if np.any(~np.isfinite(s)) or np.any(s < -S_SLACK) \
                or np.any(s > self.length * (1 + S_SLACK) + S_SLACK):
            raise InputError(f"`s` must lie in [0, {self.length:.6g}], got {s}")
        flat = np.atleast_1d(s)
        idx = self._locate_s(flat)
        out = np.empty((flat.size, self.n + 1))
        for i in np.unique(idx):
            sel = idx == i
            seg = self.segments[i]
            out[sel] = seg(flat[sel] - seg.s0)
        return out[0] if s.ndim == 0 else out

    def tangent(self, s) -> np.ndarray:
        """Unit tangent at pseudo-arc-length ``s`` (scalar)."""
        i = int(self._locate_s(np.atleast_1d(float(s)))[0])
        seg = self.segments[i]
        return seg.unit_tangent(float(s) - seg.s0)

    def sample(self, n: int = 200):
        """``n`` points equally spaced in pseudo-arc-length: ``(s (n,), U (n, n+1))``."""
        s = np.linspace(0.0, self.length, int(n))
        return s, self(s)

    def at_lam(self, lam: float, *, refine: bool = False, return_s: bool = False):
        """Every state of the branch with parameter value ``lam``.

        Parameters
        ----------
        lam : float
        refine : bool
            Polish each state with Newton's method at fixed ``lam`` (to the
            residual tolerance 1e-13) instead of returning the polynomial value.
        return_s : bool
            Also return the pseudo-arc-lengths.

        Returns
        -------
        u : (k, n) ndarray
            The ``k`` states, in order of pseudo-arc-length (``k`` may be 0).
        s : (k,) ndarray, if ``return_s``
        """
        lam = float(lam)
        if not np.isfinite(lam):
            raise InputError(f"`lam` must be finite, got {lam}")
        found: list[float] = []
        for seg in self.segments:
            p = seg.coeffs[:, -1].copy()
            p[0] -= lam
            for a in _poly_roots_in(p, seg.a_max):
                s = seg.s0 + a
                if not found or abs(s - found[-1]) > SAME_S_AT_LAM * max(1.0, self.length):
                    found.append(s)
        s_arr = np.asarray(found)
        if s_arr.size == 0:
            u = np.empty((0, self.n))
        else:
            U = np.atleast_2d(self(s_arr))
            U[:, -1] = lam
            if refine:
                from .problem import solve
                for j in range(U.shape[0]):
                    U[j, :-1] = solve(self.problem, lam, U[j, :-1], tol=REFINE_TOL)
            u = U[:, :-1]
        return (u, s_arr) if return_s else u

    # --- special points ---------------------------------------------------------------
    def _series_at(self, U, t):
        """ANM series at ``U`` with bordering ``t`` (no step taken)."""
        ws = _Workspace(self.problem, self.options.order)
        return ws.series(U, t)

    def _refine(self, s, scalar, maxit=8, derivative=False):
        """Refine a root of ``scalar(coeffs) -> polynomial`` near pseudo-arc-length ``s``.

        The point is corrected onto ``R = 0``, the series is re-expanded there,
        the root nearest to ``a = 0`` of the new polynomial is taken by Newton's
        method, and the loop repeats until the root is at the expansion point
        (within ``REFINE_TOL``). With ``derivative`` (the polynomial is the
        derivative of a component, e.g. ``dlam/da`` for a fold), it has also
        converged when moving to the root would change that component by at most
        ``REFINE_TOL`` (``|p(0) a| / 2``): at a fold of a large problem the tangent's
        ``lam`` component is only known to about ``eps cond(J)`` and the root's
        position ``a = -p(0) / p'(0)`` wanders by that over the curvature, while the
        fold's ``lam`` is already exact.
        """
        self._need_problem("refine")
        ws = _Workspace(self.problem, self.options.order)
        U = self(s)
        t = self.tangent(s)
        shift = 0.0
        ok = False
        for _ in range(maxit):
            ws.correct(U, t, REFINE_TOL, REFINE_NEWTON)
            coeffs = ws.series(U, t)
            if coeffs is None:
                break
            p = scalar(coeffs)
            dp = np.polynomial.polynomial.polyder(p)
            a = 0.0
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                for _ in range(REFINE_ROOT_ITERATIONS):
                    d = np.polynomial.polynomial.polyval(a, dp)
                    if d == 0:
                        break
                    da = np.polynomial.polynomial.polyval(a, p) / d
                    a -= da
                    if abs(da) <= REFINE_ROOT_RTOL * max(1.0, abs(a)):
                        break
            if not np.isfinite(a):
                break  # the root iteration diverged: no root of the re-expansion here
            seg = Segment(coeffs, abs(a), 0.0)
            with np.errstate(over="ignore", invalid="ignore"):
                U_new, t_new = seg(a), seg.unit_tangent(a)
            if not (np.all(np.isfinite(U_new)) and np.all(np.isfinite(t_new))):
                break  # the re-expansion does not reach that far: keep the last point
            U, t = U_new, t_new
            shift += a
            if abs(a) < REFINE_TOL or (derivative and abs(0.5 * p[0] * a) <= REFINE_TOL):
                ok = True
                break
        ws.correct(U, t, REFINE_TOL, REFINE_NEWTON)
        if not np.all(np.isfinite(U)):
            # the correction diverged: not a point of the branch (a non-converged candidate)
            return self(s), self.tangent(s), s, False, math.inf
        res = float(np.max(np.abs(self.problem.residual_U(U))))
        if not (-REFINE_S_SLACK * max(1.0, self.length) <= s + shift
                <= self.length * (1 + REFINE_S_SLACK) + REFINE_S_SLACK):
            ok = None  # the refinement left the branch: not a point of this branch
        return U, t, s + shift, ok, res

    def _roots(self, scalar):
        """Approximate pseudo-arc-lengths where ``scalar(coeffs)`` vanishes."""
        found = []
        for seg in self.segments:
            for a in _poly_roots_in(scalar(seg.coeffs), seg.a_max):
                s = seg.s0 + a
                if not found or abs(s - found[-1]) > SAME_S_ROOTS * max(1.0, self.length):
                    found.append(s)
        return found

    def turning_points(self, component: int = -1, kind: str = "extremum") -> list[SpecialPoint]:
        """Points where ``dU[component]/da = 0``, refined to full precision.

        ``component = -1`` (the parameter) gives the folds.
        """
        m = self.n + 1
        if not -m <= component < m:
            raise InputError(f"`component` must be in [{-m}, {m - 1}], got {component}")

        def dcomp(coeffs):
            c = coeffs[:, component]
            return c[1:] * np.arange(1, c.size)

        pts = []
        self.rejected = [q for q in self.rejected if q.label != self.names[component]
                         or q.kind != kind + " candidate"]
        closed = self.termination is Termination.CLOSED
        tiny = REFINE_S_SLACK * max(1.0, self.length)
        for s in self._roots(dcomp):
            # a root at an end point is a special point only on a closed branch
            # (where the start is an interior point), and is counted once
            if s >= self.length - tiny or (s <= tiny and not closed):
                continue
            U, t, s_ref, ok, res = self._refine(s, dcomp, derivative=True)
            if ok is None:
                continue
            label = self.names[component]
            if not ok:
                self._reject(kind, s, s_ref, U, t, label, res)
                continue
            d2 = self._second_derivative(U, t, component)
            pts.append(SpecialPoint(kind, s_ref, U, t, label,
                                    {"residual": res, "converged": ok, "d2": d2}))
        return pts

    def _reject(self, kind, s, s_ref, U, t, label, res):
        """Keep a candidate whose refinement did not converge in :attr:`rejected`."""
        log.info("%s candidate at %s ~ %.6g on %s dropped: its refinement did not converge "
                 "(residual %.3e)", kind, self.names[-1], float(U[-1]), self.name, res)
        self.rejected.append(SpecialPoint(
            kind + " candidate", s, U, t, label,
            {"residual": res, "converged": False, "s_polynomial": float(s),
             "reason": "the refinement by re-expansion did not converge (a root of the "
                       "segment polynomial that is not a root on the branch)"}))

    def _second_derivative(self, U, t, component):
        coeffs = self._series_at(U, t)
        return float(2.0 * coeffs[2, component]) if coeffs is not None else math.nan

    def _need_problem(self, what):
        if self.problem is None:
            raise InputError(f"`{what}` needs the branch's problem (this branch was loaded "
                             "without one: pass `problem=` to Diagram.load)")

    @cached_property
    def folds(self) -> list[SpecialPoint]:
        """Folds (turning points in the parameter, ``dlam/da = 0``)."""
        if self._loaded_points is not None:
            return [p for p in self._loaded_points if p.kind == "fold"]
        self._need_problem("folds")
        return self.turning_points(-1, kind="fold")

    def locate(self, g, label: str = "event") -> list[SpecialPoint]:
        """Points where ``g(u, lam) = 0`` (``g`` written with numpy functions)."""
        self._need_problem("locate")
        n = self.problem.n
        tape: Tape = trace(g, n + 1, call=lambda x: g(x[:-1], x[-1]))
        if tape.n_out != 1:
            raise InputError(f"`g` must return one value, got {tape.n_out}")

        def gs(coeffs):
            return tape.series(coeffs)[:, 0]

        pts = []
        for s in self._roots(gs):
            U, t, s_ref, ok, res = self._refine(s, gs)
            if ok is None:
                continue
            if not ok:
                self._reject("event", s, s_ref, U, t, label, res)
                continue
            pts.append(SpecialPoint("event", s_ref, U, t, label,
                                    {"residual": res, "converged": ok,
                                     "g": float(tape.values(U)[0])}))
        return pts

    @cached_property
    def events(self) -> list[SpecialPoint]:
        """The events passed to :func:`continue_branch`, located."""
        if self._loaded_points is not None:
            return [p for p in self._loaded_points if p.kind == "event"]
        out = []
        for j, g in enumerate(self._event_specs):
            label = getattr(g, "__name__", f"event{j}")
            out.extend(self.locate(g, label))
        return sorted(out, key=lambda p: p.s)

    @property
    def special_points(self) -> list[SpecialPoint]:
        if self._loaded_points is not None:
            return list(self._loaded_points)
        return sorted(self.folds + self.events + self.bifurcations, key=lambda p: p.s)

    # --- tables ------------------------------------------------------------------------
    def to_frame(self, per_segment: int = 10):
        """Samples of the branch as a :class:`pandas.DataFrame`.

        ``per_segment`` points per segment (equally spaced in its pseudo-arc-length),
        plus the final end point; columns ``segment, s`` and the names of
        ``(u, lam)``.
        """
        import pandas as pd
        rows = []
        for i, seg in enumerate(self.segments):
            a = np.linspace(0.0, seg.a_max, per_segment, endpoint=False)
            rows.append(np.column_stack([np.full(a.size, i), seg.s0 + a, seg(a)]))
        if self.segments:
            last = self.segments[-1]
            rows.append(np.concatenate([[len(self.segments) - 1, last.s1], last(last.a_max)])[None])
        data = np.vstack(rows) if rows else np.empty((0, self.n + 3))
        df = pd.DataFrame(data, columns=["segment", "s", *self.names])
        df["segment"] = df["segment"].astype(int)
        return df

    def steps_frame(self):
        """One row per ANM step: start, length, residual before correction, ..."""
        import pandas as pd
        return pd.DataFrame([{
            "s0": seg.s0, "a_max": seg.a_max, "lam0": seg.start[-1],
            "lam1": float(seg(seg.a_max)[-1]), "residual_end": seg.residual_end,
            "correction": seg.correction, "rcond": seg.rcond} for seg in self.segments])

    def to_dict(self, samples: int = 200) -> dict:
        """A JSON-ready summary: samples, special points, counters, termination."""
        s, U = self.sample(samples) if self.segments else (np.empty(0), np.empty((0, self.n + 1)))
        names = list(self.names)
        return {
            "problem": self.name,
            "names": names,
            "lam_name": self.names[-1],
            "params": dict(self.problem.params) if self.problem is not None else {},
            "options": self.options.as_dict(),
            "termination": self.termination.name,
            "message": self.message,
            "length": self.length,
            "arc_length": self.arc_length() if self.segments else 0.0,
            "counters": self.counters.as_dict(),
            "samples": {"s": s.tolist(), **{nm: U[:, j].tolist() for j, nm in enumerate(names)}},
            "steps": [{"s0": seg.s0, "a_max": seg.a_max, "U0": seg.start.tolist(),
                       "residual_end": seg.residual_end, "correction": seg.correction}
                      for seg in self.segments],
            "special_points": [p.as_dict(names) for p in self.special_points],
        }
