"""The Asymptotic Numerical Method: a branch as a string of Taylor series.

From a regular point ``U0`` with unit tangent ``U1`` (``J U1 = 0``), the branch
is the power series ``U(a) = sum_k a^k U_k`` in the pseudo-arc-length
``a = <U(a) - U0, U1>``. Order by order, ``k = 2 .. K``::

    [ J    ] U_k = [ -R_k(U_0 .. U_{k-1}, U_k = 0) ]
    [ U1^T ]       [  0                          ]

with one LU factorisation of the bordered matrix per step (the bordering row is
the previous tangent; the component along ``U1`` is removed after each solve)
and ``R_k`` from the Taylor-mode tape of the residual. The step length comes
from the series itself, ``a* = (eps ||U_1|| / ||U_K||)^(1/(K-1))``, shortened
until the residual max-norm of the polynomial, sampled inside the step and at
its end, is at most ``residual_tol`` (the accuracy guarantee of every segment,
default 1e-10); the step end is corrected by Newton's method when its residual
exceeds ``tol``.

:class:`ANMContinuer` is an iterator over steps with explicit state;
:func:`continue_branch` drives it and returns a :class:`~continuation.branch.Branch`.
"""

from __future__ import annotations

import logging
import math
import numbers
from dataclasses import asdict, dataclass

import numpy as np

from . import _kernels as K
from ._workspace import STATUS_NOT_CONVERGED, STATUS_OK, STATUS_SINGULAR, _Workspace
from .bifurcation import bordered_det_sign, bordered_det_sign_logdet  # noqa: F401
from .branch import Branch, Counters, Segment, SpecialPoint, Termination
from .detectors import (Detection, Detector, DipDetector, SeriesDetector,  # noqa: F401
                        SINGULAR_END_DROP, SignChangeDetector, StepContext, default_detectors)
from .errors import ConvergenceError, SingularJacobianError, TaylorDomainError
from .problem import Problem, solve
from ..errors import FlexkinError, InputError, InputTypeError

log = logging.getLogger("flexkin.continuation")


#: Fractions of a step at which the residual bound ``residual_tol`` is checked
#: (the truncation error grows like ``a^(K+1)``, so the end dominates; the
#: interior points catch residuals that are not monotone along the step).
RESIDUAL_SAMPLES = np.array([0.25, 0.5, 0.75, 0.9, 1.0])  # (the end last)


#: Largest truncation order accepted. Measured on the 3-US vertical diagram at the
#: default settings: correct (17 branches, 2 multiple points, 16 folds) up to K = 45,
#: wrong from K = 50 (18 branches at 50, 2 at 60; at K = 100 coefficients of 1e103,
#: at K = 200 a special point at lam = 1.4e45); the Taylor arithmetic is tested
#: against mpmath to order 30.
ORDER_MAX = 40
#: Largest ``eps`` accepted (with the residual bound on, ``eps`` only gives the
#: first estimate of each step, which the bound then shortens; measured robust on
#: the 3-US vertical diagram from 1e-12 to 10).
EPS_MAX = 1.0
#: A failed correction whose residual is within this factor of the rounding level of the
#: residual (``eps_mach * max_i sum_j |J_ij| |U_j|``) says so in its message.
ROUNDING_HINT_FACTOR = 100.0
#: Largest ``eps`` accepted with ``residual_tol=None``.
EPS_MAX_UNBOUNDED = 1e-4

# --- named thresholds of the step control (their values are part of the method's
# --- tested behaviour: change them only with the tests that measure them)

#: Floor that keeps logarithms (of row norms, of LU pivots) and divisions finite.
TINY = 1e-300
#: The start point is corrected by Newton at least this tightly (whatever ``tol``).
START_TOL = 1e-12
#: A unit tangent whose ``lam`` component is at most this is at a fold: the initial
#: tangent is then oriented on its largest component instead of on ``lam``.
FOLD_TANGENT_TOL = 1e-12
#: :func:`step_length`: the estimate from ``U_K`` is replaced by that from ``U_{K-1}``
#: when it is more than this factor longer (an anomalously small last coefficient).
LAST_COEFF_FACTOR = 10.0
#: Default ``closed_tol`` (with the residual bound; its floor without it).
CLOSED_TOL = 1e-6
#: Without the residual bound, ``closed_tol`` defaults to ``max(CLOSED_TOL, this * eps)``.
CLOSED_TOL_EPS_FACTOR = 10.0
#: Polynomial samples per order of the series at which a step is tested for leaving
#: the window or the box (the exit itself is then bisected)...
EXIT_SAMPLES_PER_ORDER = 4
#: ...with at most this many bisection steps, down to this relative bracket width.
EXIT_BISECTIONS = 200
EXIT_RTOL = 1e-15
#: More window and box bounds than this are screened per step by one numpy test.
VECTOR_BOUNDS = 16
#: Steps taken before a segment may close the branch on its start point.
CLOSURE_AFTER_STEPS = 2
#: Relative and absolute slack by which a return to the start point may lie beyond a
#: bound the same step reaches and still count as closed.
CLOSURE_BOUND_RTOL = 1e-9
CLOSURE_BOUND_ATOL = 1e-12
#: A step that would end on a bound or on the start point but is at most this times
#: ``max(1, max |U|)`` long is not taken: the branch stops where it is.
NEGLIGIBLE_STEP = 1e-14
#: Steps taken before the collapse test (a step shorter than ``collapse`` times the
#: longest one stops the branch) applies.
COLLAPSE_AFTER_STEPS = 3
#: With the residual bound, a step end is corrected when its residual exceeds
#: ``min(tol, END_MARGIN * residual_tol)``, to ``END_MARGIN`` times that.
END_MARGIN = 0.1
#: Shortenings of one step (domain errors, failed corrections) before the branch
#: stops with ``CORRECTION_FAILED``.
MAX_STEP_RETRIES = 60
#: Factor by which a step is shortened after a domain error or a failed correction
#: (and after a residual sample outside the domain, in the residual bound).
STEP_CUT = 0.5
#: A corrected end that moved more than ``CORRECTION_MAX_MOVE * a +
#: CORRECTION_MOVE_TOL * tol`` from the polynomial has jumped (towards another
#: branch): the step is shortened.
CORRECTION_MAX_MOVE = 1e-2
CORRECTION_MOVE_TOL = 1e3
#: Residual bound: a step over the bound is shortened by the truncation-model factor
#: times ``RESIDUAL_SAFETY``, clipped into ``[RESIDUAL_CUT_MIN, RESIDUAL_CUT_MAX]``.
RESIDUAL_SAFETY = 0.95
RESIDUAL_CUT_MIN = 0.1
RESIDUAL_CUT_MAX = 0.9
#: A singular bordered matrix: Ruiz equilibration sweeps before its rcond is re-measured...
RUIZ_SWEEPS = 20
#: ...and the equilibrated rcond above which it is badly scaled, not singular.
SCALED_RCOND_MIN = 1e-10
#: The growth of ``max |U|`` reported with a badly scaled stop is over this many steps;
#: the branch "runs off towards infinity" when it grew by more than ``RUN_OFF_GROWTH``.
GROWTH_STEPS = 10
RUN_OFF_GROWTH = 2.0


def _real(name, v, *, positive=False, allow_inf=False):
    if isinstance(v, bool) or not isinstance(v, numbers.Real) or math.isnan(v) \
            or (not allow_inf and math.isinf(v)):
        raise InputError(f"`{name}` must be a {'positive ' if positive else ''}finite number, got {v!r}")
    if positive and not v > 0:
        raise InputError(f"`{name}` must be > 0, got {v!r}")
    return float(v)


@dataclass(frozen=True)
class ANMOptions:
    """Options of the ANM continuer (validated at construction).

    Parameters
    ----------
    order : int
        Truncation order ``K`` of the series, in [2, 40] (:data:`ORDER_MAX`:
        higher orders leave the range where the double-precision Taylor
        coefficients are trustworthy).
    eps : float
        Accuracy threshold of the step length formula, in (0, 1]: the first
        estimate of each step, ``a* = (eps ||U_1|| / ||U_K||)^(1/(K-1))``,
        which the residual bound shortens where needed, so that the diagram
        does not depend on ``eps`` in kind (only in the number of step-length
        trials). With ``residual_tol=None`` the steps are the ``a*`` themselves
        and ``eps`` must be <= 1e-4: beyond, the truncation error reaches the
        bifurcation detectors (e.g. a spurious bifurcation point at eps = 1e-3).
    tol : float
        Residual max-norm above which a step end is corrected by Newton (> 0),
        and the tolerance of that correction.
    residual_tol : float or None
        The accuracy guarantee of the branch: the residual max-norm
        ``max_i |R_i(U(a))|`` of every segment polynomial, sampled at the
        fractions :data:`RESIDUAL_SAMPLES` of the step (its end included, before
        any correction), is at most ``residual_tol``; a step that exceeds it is
        shortened before it is taken. ``None`` switches the bound off (steps
        from ``eps`` alone, the polynomial then being only as accurate as the
        series truncation at ``a*``). Default 1e-10. The pieces that are not ANM
        steps are held to it as well (:mod:`continuation._pieces`): the end piece
        of a branch cut at a located bifurcation point (on the series re-expanded
        near it) is checked like a step and, beyond the longest step that passes,
        replaced by a connector; a connector (also the one from a bifurcation
        point to the first corrected point of a branch leaving it, in
        :func:`~continuation.explore`) is a piecewise cubic Hermite curve through
        Newton-corrected points of the branch, halved until the residual sampled
        at 7 interior points of every piece is at most ``residual_tol / 2``. The
        curve is continuous with a continuous tangent where connector pieces
        join. A located bifurcation point is first put back onto ``R = 0``
        (:func:`~continuation._pieces.settle_point`: it is located on a
        polynomial or at a corrected end, whose residual alone can exceed the
        bound), so the connectors start and the branch ends at a point with the
        residual minimum-norm Gauss-Newton leaves (below 1e-14 on the 3-US from
        a point off by 1e-8; problems of more than 400 unknowns keep the point
        as located). A connector that cannot be brought within the
        bound (12 halvings, or no corrected interior point) is kept and
        reported with its sampled residual (``meta["unbounded_connectors"]`` of
        the diagram; ``info["end_pieces"]`` of the located point in
        ``branch.bifurcations``).
        The one exception is the step across a bifurcation point found from the
        series with ``bifurcations="record"`` (its cleaned series is only checked
        to 1e-6 at its end). The bound is on the residual: near a singular point,
        where the Jacobian is nearly singular, the distance to the true branch
        can be much larger than the residual.
    max_steps : int
        Maximum number of steps.
    lam_range : (float, float) or None
        Stop when ``lam`` leaves this closed interval (the last segment is cut
        exactly at the bound).
    box : (array_like, array_like) or None
        Lower and upper bounds of the state ``u``; stop when it leaves the box.
    max_step, min_step : float
        Bounds of the step length ``a``.
    max_newton : int
        Newton iterations allowed per correction.
    closed_tol : float, optional
        Distance to the start point under which the branch is closed (default
        1e-6; ``max(1e-6, 10 eps)``, the accuracy of the series, when
        ``residual_tol`` is ``None``).
    collapse : float
        Stop (``STEP_TOO_SMALL``) when a step is shorter than ``collapse`` times
        the longest step of the branch: the series radius collapsing onto a
        singular point that was not crossed (continuing would risk a silent
        jump onto another branch).
    bifurcations : {"record", "stop", "off"}
        What to do when a bifurcation is detected (sign change of the bordered
        determinant, confirmed and located; see :mod:`continuation.bifurcation`):
        locate it and go on along the same smooth branch, locate it and stop
        the branch there (used by :func:`continuation.explore`), or ignore.
    """

    order: int = 20
    eps: float = 1e-6
    tol: float = 1e-10
    residual_tol: float | None = 1e-10
    max_steps: int = 1000
    lam_range: tuple | None = None
    box: tuple | None = None
    max_step: float = 1e3
    min_step: float = 1e-12
    max_newton: int = 10
    closed_tol: float | None = None
    bifurcations: str = "record"
    collapse: float = 1e-6

    def __post_init__(self):
        if self.bifurcations not in ("record", "stop", "off"):
            raise InputError(f"`bifurcations` must be 'record', 'stop' or 'off', got {self.bifurcations!r}")
        o = self.order
        if isinstance(o, bool) or not isinstance(o, (int, np.integer)) or not 2 <= o <= ORDER_MAX:
            raise InputError(f"`order` must be an integer in [2, {ORDER_MAX}], got {o!r} (beyond "
                             f"{ORDER_MAX} the Taylor coefficients leave the range where double "
                             "precision is trustworthy)")
        _real("eps", self.eps, positive=True)
        if self.residual_tol is None and self.eps > EPS_MAX_UNBOUNDED:
            raise InputError(
                f"`eps` must be <= {EPS_MAX_UNBOUNDED:g} when `residual_tol` is None, got "
                f"{self.eps!r}: without the residual bound the steps are as long as eps "
                "allows, and beyond that the truncation error of the series (residual "
                "~1e-2 at eps = 1e-3 on the 3-US) reaches the bifurcation detectors "
                "(spurious, duplicated or missed points); keep the residual bound on")
        if self.eps > EPS_MAX:
            raise InputError(f"`eps` must be in (0, {EPS_MAX:g}], got {self.eps!r}")
        _real("tol", self.tol, positive=True)
        if self.residual_tol is not None:
            _real("residual_tol", self.residual_tol, positive=True)
        ms = self.max_steps
        if isinstance(ms, bool) or not isinstance(ms, (int, np.integer)) or ms < 1:
            raise InputError(f"`max_steps` must be an integer >= 1, got {ms!r}")
        mn = self.max_newton
        if isinstance(mn, bool) or not isinstance(mn, (int, np.integer)) or mn < 1:
            raise InputError(f"`max_newton` must be an integer >= 1, got {mn!r}")
        _real("max_step", self.max_step, positive=True)
        _real("min_step", self.min_step, positive=True)
        if self.min_step >= self.max_step:
            raise InputError(f"`min_step` must be < `max_step`, got {self.min_step} >= {self.max_step}")
        if self.closed_tol is None:
            object.__setattr__(self, "closed_tol", CLOSED_TOL if self.residual_tol is not None
                               else max(CLOSED_TOL, CLOSED_TOL_EPS_FACTOR * float(self.eps)))
        _real("closed_tol", self.closed_tol, positive=True)
        if not (isinstance(self.collapse, (int, float)) and 0 <= self.collapse < 1):
            raise InputError(f"`collapse` must be a number in [0, 1), got {self.collapse!r}")
        if self.lam_range is not None:
            lr = tuple(self.lam_range)
            if len(lr) != 2:
                raise InputError(f"`lam_range` must be a pair (lo, hi), got {self.lam_range!r}")
            lo = _real("lam_range[0]", lr[0], allow_inf=True)
            hi = _real("lam_range[1]", lr[1], allow_inf=True)
            if not lo < hi:
                raise InputError(f"`lam_range` must satisfy lo < hi, got {self.lam_range!r}")
            object.__setattr__(self, "lam_range", (lo, hi))
        if self.box is not None:
            if len(self.box) != 2:
                raise InputError(f"`box` must be a pair (lower, upper), got {self.box!r}")
            lo = np.asarray(self.box[0], dtype=float)
            hi = np.asarray(self.box[1], dtype=float)
            if lo.shape != hi.shape or lo.ndim != 1 or np.any(np.isnan(lo)) or np.any(np.isnan(hi)) \
                    or np.any(lo >= hi):
                raise InputError(f"`box` must be two 1-D arrays of the same size with lower < upper, "
                                 f"got {self.box!r}")
            object.__setattr__(self, "box", (tuple(lo.tolist()), tuple(hi.tolist())))

    def as_dict(self) -> dict:
        return asdict(self)


def step_length(coeffs, eps: float) -> float:
    """Validity range of a series: ``a* = (eps ||U_1|| / ||U_K||)^(1/(K-1))``.

    When the last coefficient is anomalously small (the estimate from
    ``U_{K-1}`` is over ten times shorter, e.g. an odd series whose even
    coefficients vanish), the ``U_{K-1}`` estimate is used instead, so that a
    vanishing coefficient never gives an unbounded step.
    """
    K_ = coeffs.shape[0] - 1
    # (math.sqrt of the dot product: what np.linalg.norm computes for a vector, without
    # its overhead; this runs at every step)
    u1 = math.sqrt(float(np.dot(coeffs[1], coeffs[1])))

    def est(k):
        c = coeffs[k]
        d = float(np.dot(c, c)) if float(np.max(np.abs(c))) < 1e150 else math.inf
        if d == math.inf:  # (huge coefficients: the norm without overflowing its square)
            m = float(np.max(np.abs(c)))
            uk = m * math.sqrt(float(np.dot(c / m, c / m))) if math.isfinite(m) else math.inf
        else:
            uk = math.sqrt(d)
        return (eps * u1 / uk) ** (1.0 / (k - 1)) if uk > 0 else math.inf

    a = est(K_)
    if K_ >= 3:
        b = est(K_ - 1)
        if a > LAST_COEFF_FACTOR * b:
            a = b
    return a


def _ruiz_rcond(A) -> float:
    """``sv_min / sv_max`` of the finite dense matrix ``A`` after :data:`RUIZ_SWEEPS`
    Ruiz equilibrations by row and column max-norms (the dense counterpart of
    :func:`continuation._sparse.scaled_rcond`)."""
    S = np.array(A, dtype=float)
    for _ in range(RUIZ_SWEEPS):
        r = np.sqrt(np.max(np.abs(S), axis=1))
        c = np.sqrt(np.max(np.abs(S), axis=0))
        S /= np.where(r > 0, r, 1.0)[:, None] * np.where(c > 0, c, 1.0)[None, :]
    sv = np.linalg.svd(S, compute_uv=False)
    return float(sv[-1] / sv[0]) if sv[0] > 0 else 0.0


def initial_tangent(problem: Problem, U, direction: int = 1) -> np.ndarray:
    """Unit null vector of ``dR/dU`` at ``U``, oriented so that ``sign(dlam) = direction``.

    Dense problems: the last right singular vector of ``J``. Sparse problems
    (``problem.sparse``): the solution of ``[J; c^T] t = e_(n+1)`` by a sparse LU,
    ``c = e_lam`` or, where that bordered matrix is singular (a fold), a fixed
    pseudo-random ``c``, with one step of refinement
    (:func:`continuation._sparse.null_vector`).
    """
    if getattr(problem, "sparse", False):
        from ._sparse import null_vector
        t = null_vector(problem, U)
    else:
        _, J = problem.jacobian_U(U)
        _, sv, vt = np.linalg.svd(J)
        t = vt[-1]
    if abs(t[-1]) > FOLD_TANGENT_TOL:
        t = t * np.sign(t[-1]) * direction
    else:  # at a fold: orient on the largest component
        j = int(np.argmax(np.abs(t)))
        t = t * np.sign(t[j]) * direction
    return t / np.linalg.norm(t)


@dataclass
class ContState:
    """Explicit state of the continuer between steps."""

    U: np.ndarray
    tangent: np.ndarray
    s: float = 0.0
    step: int = 0
    termination: Termination = Termination.RUNNING
    message: str = ""


# --- the continuer -------------------------------------------------------------------------

@dataclass
class _StepEnd:
    """Where the step being taken ends: at ``a`` on the polynomial, or (``final``) on
    a bound (``hit = (a, component, value)``) or back on the start point
    (``closed_point``)."""

    a: float
    final: Termination | None = None
    hit: tuple | None = None
    closed_point: np.ndarray | None = None


class ANMContinuer:
    """Iterator over the ANM steps of one branch.

    Each ``next()`` computes one segment; iteration ends when a stop criterion
    is met, with ``self.state.termination`` saying which.

    A step (:meth:`step`) computes the series at the current point, lets the
    bifurcation detectors (:class:`Detector`: determinant sign changes,
    determinant dips, series analysis) look at it, chooses the step length
    (from the series, then shortened to the residual bound), cuts it at the
    window, the box or the start point (closed branch), and corrects its end.

    Parameters
    ----------
    problem : Problem
    u0 : (n,) array_like
        Start state (corrected by Newton at fixed ``lam0``).
    lam0 : float
        Start parameter value.
    direction : {+1, -1}
        Initial direction in ``lam``.
    options : ANMOptions
    tangent : (n+1,) array_like, optional
        Initial tangent (for starting on a given branch, e.g. after a
        bifurcation); default the null vector of the Jacobian.
    correct_start : bool
        Correct the start point by Newton at fixed ``lam0`` (default).

    Attributes
    ----------
    state : ContState
        The explicit state between steps.
    segments : list of Segment
        The segments taken so far.
    bifurcations : list of SpecialPoint
        The bifurcation points the detectors recorded.
    detectors : list of Detector
        The bifurcation detectors the steps call, in order (:func:`~continuation.detectors.default_detectors`:
        none with ``bifurcations="off"``); a detector may be replaced or wrapped
        before the first step.
    """

    def __init__(self, problem: Problem, u0, lam0, direction=1, options: ANMOptions | None = None,
                 tangent=None, correct_start=True):
        if not isinstance(problem, Problem):
            raise InputTypeError(f"`problem` must be a continuation.Problem, got {type(problem).__name__}")
        if direction not in (1, -1):
            raise InputError(f"`direction` must be +1 or -1, got {direction!r}")
        self.problem = problem
        self.options = options or ANMOptions()
        self.direction = direction
        self.counters = Counters()
        opts = self.options
        if correct_start:
            u0 = solve(problem, lam0, u0, tol=min(opts.tol, START_TOL))
        U = problem._U(u0, lam0)
        if tangent is None:
            t = initial_tangent(problem, U, direction)
        else:
            t = np.asarray(tangent, dtype=float).copy()
            if t.shape != U.shape or not np.all(np.isfinite(t)) or np.linalg.norm(t) == 0:
                raise InputError(f"`tangent` must be a nonzero finite vector of size {U.size}")
            t /= np.linalg.norm(t)
        self.start = U.copy()
        self.state = ContState(U.copy(), t)
        self.ws = _Workspace(problem, opts.order)
        self._probe = _Workspace(problem, 2)  # for determinant probes inside segments
        self._U_work = np.empty(problem.n + 1)  # (work array of the residual bound)
        self._reach_work = np.empty(problem.n + 1)
        self.segments: list[Segment] = []
        if opts.box is not None and len(opts.box[0]) != problem.n:
            raise InputError(f"`box` bounds must have n = {problem.n} entries, got {len(opts.box[0])}")
        self._box = None if opts.box is None else (np.asarray(opts.box[0]), np.asarray(opts.box[1]))
        self._bounds = self._exit_bounds()
        self._bounds_arrays = (np.array([bd[0] for bd in self._bounds], dtype=np.int64),
                               np.array([bd[1] for bd in self._bounds], dtype=float),
                               np.array([bd[2] for bd in self._bounds], dtype=float))
        self._periodic = bool(np.any(problem.periods > 0))
        self.bifurcations: list[SpecialPoint] = []
        self.detectors: list[Detector] = default_detectors(self)
        self._det_sign = 0
        self._logdet: list[float] = []  # log|det| of the bordered matrix at step starts,
        self._rows = None                # relative to its row norms at the branch start
        self._longest = 0.0
        self._skip_sign_once = False
        self._sizes = [float(np.max(np.abs(U)))]  # max |U| at the step starts

    def __iter__(self):
        return self

    def __next__(self) -> Segment:
        if self.state.termination is not Termination.RUNNING:
            raise StopIteration
        seg = self.step()
        if seg is None:
            raise StopIteration
        return seg

    def _stop(self, term: Termination, message: str = ""):
        self.state.termination = term
        self.state.message = message or term.value
        log.debug("branch stops: %s", self.state.message)

    def _exit_bounds(self) -> list:
        """The finite bounds of the window and the box: ``(component, value, side)``
        (component -1 is lam; side +1 an upper bound, -1 a lower one)."""
        opts = self.options
        bounds = []
        if opts.lam_range is not None:
            lo, hi = opts.lam_range
            if np.isfinite(lo):
                bounds.append((-1, lo, -1))
            if np.isfinite(hi):
                bounds.append((-1, hi, 1))
        if self._box is not None:
            for j in range(self.problem.n):
                if np.isfinite(self._box[0][j]):
                    bounds.append((j, self._box[0][j], -1))
                if np.isfinite(self._box[1][j]):
                    bounds.append((j, self._box[1][j], 1))
        return bounds

    def _first_exit(self, seg: Segment, a_max: float):
        """First ``a`` in (0, a_max] where the segment leaves the lam range or the box."""
        bounds = self._bounds
        if not bounds:
            return None
        # |U_j(a) - U_j(0)| <= sum_k |c_kj| a^k on [0, a_max]: a bound farther than that from
        # the start cannot be reached in this step (no sampling needed; the same answer)
        reach = self._reach(seg.coeffs, a_max)
        start = seg.coeffs[0]
        if len(bounds) > VECTOR_BOUNDS:  # (a box on a large state: one numpy test)
            comp, val, side = self._bounds_arrays
            near = np.flatnonzero((val - start[comp]) * side <= reach[comp])
            bounds = [bounds[i] for i in near]
        else:
            bounds = [bd for bd in bounds if (bd[1] - start[bd[0]]) * bd[2] <= reach[bd[0]]]
        if not bounds:
            return None
        a = np.linspace(0.0, a_max, EXIT_SAMPLES_PER_ORDER * seg.order + 1)
        V = seg(a)
        best = None
        for comp, val, side in bounds:
            outside = (V[:, comp] - val) * side > 0
            if not outside.any():
                continue
            j = int(np.argmax(outside))
            lo_a, hi_a = a[max(j - 1, 0)], a[j]
            c = seg.coeffs[:, comp].copy()
            c[0] -= val
            # bisection on the polynomial (monotone bracket; compiled)
            root = K.poly_bisect(c, float(lo_a), float(hi_a), EXIT_RTOL, EXIT_BISECTIONS)
            if best is None or root < best[0]:
                best = (root, comp, val)
        return best

    def _reach(self, coeffs, a_max):
        """``sum_{k >= 1} |coeffs[k]| a_max^k`` per component, with a relative slack
        of 1e-12 for rounding: the most a component can move from the segment start
        over ``[0, a_max]``."""
        out = self._reach_work
        K.poly_reach(np.ascontiguousarray(coeffs, dtype=float), float(a_max), out)
        return out * (1.0 + 1e-12)

    def _observe(self, ctx: StepContext) -> Detection | None:
        """Run the detectors on one phase of the step; the first detection that
        stops the branch or steps over a point is returned (the others have
        only recorded their points)."""
        for det in self.detectors:
            try:
                found = det.observe(ctx)
            except TaylorDomainError:  # probing left the residual's domain: nothing confirmed
                found = None
            if found is not None and (found.stop or found.step_over is not None):
                return found
        return None

    def step(self) -> Segment | None:
        """Compute one segment and advance the state. Returns ``None`` when stopped."""
        st = self.state
        if st.termination is not Termination.RUNNING:
            return None
        opts = self.options
        if st.step >= opts.max_steps:
            self._stop(Termination.MAX_STEPS)
            return None
        coeffs = self._predict_series()
        if coeffs is None:
            return None
        if self.detectors and self._monitor_start():
            return None
        chosen = self._choose_step(coeffs)
        if chosen is None:
            return None
        coeffs, a = chosen
        seg = Segment(coeffs, a, st.s)
        end = self._bound_or_closure(seg, a)
        if end is None:
            return None
        corrected = self._correct_end(coeffs, end)
        if corrected is None:
            return None
        seg, Ue, te, final = corrected
        self._advance(seg, Ue, te)
        if final is not None or st.step >= opts.max_steps:
            # last segment: compare the determinant sign at its end as well
            if self.detectors and self._det_sign and self._monitor_end(Ue, te):
                return seg
        if final is not None:
            self._stop(final)
        elif st.step >= opts.max_steps:
            self._stop(Termination.MAX_STEPS)
        return seg

    def _predict_series(self):
        """The series of the branch at the current point (``None`` after stopping
        the branch: a singular or badly scaled bordered matrix, a domain error)."""
        st = self.state
        c = self.counters
        ws = self.ws
        coeffs = ws.series(st.U, st.tangent)
        c.jacobian_evaluations += 1
        c.residual_evaluations += 1
        c.factorisations += 1
        if coeffs is None:
            if ws.status == STATUS_SINGULAR:
                self._singular_stop(ws.rcond)
            else:
                err = ws.domain_error()
                self._stop(Termination.DOMAIN, f"{Termination.DOMAIN.value}: {err}")
            return None
        c.series_orders += self.options.order - 1
        return coeffs

    def _monitor_start(self) -> bool:
        """The bordered determinant at the step start (from the LU of the series)
        and the detectors of phase ``"start"``. Returns whether the branch stops."""
        ws = self.ws
        if ws.sparse:  # (from the step's sparse factors: O(n))
            sign, logdet = ws.sign_logdet()
            if self._rows is None:
                self._rows = ws.row_norms_logsum()
        else:
            sign, logdet = bordered_det_sign_logdet(ws.LU, ws.piv)  # (one compiled call)
        if self._rows is None:  # fixed reference scale: the rows at the branch start
            rows = np.linalg.norm(np.vstack([ws.J, self.state.tangent]), axis=1)
            self._rows = float(np.sum(np.log(np.maximum(rows, TINY))))
        g = logdet - self._rows
        self._logdet.append(g)
        if self._skip_sign_once:
            self._skip_sign_once = False  # (stepped over a point found from the series)
        else:
            changed = bool(self._det_sign and sign and sign != self._det_sign and self.segments)
            found = self._observe(StepContext("start", sign, g, sign_changed=changed))
            if found is not None and found.stop:
                return True
        if sign:
            self._det_sign = sign
        return False

    def _monitor_end(self, Ue, te) -> bool:
        """The detectors of phase ``"end"`` on the last segment of the branch (a sign
        change over it, an end point that is itself singular, e.g. a bound placed
        exactly on a bifurcation point, or an interior dip). Returns whether the
        branch stopped at a point found there."""
        if self.ws.sparse:
            sign, logdet = self.ws.sign_logdet_at(Ue, te)
        else:
            _, J = self.problem.jacobian_U(Ue)
            sign, logdet = np.linalg.slogdet(np.vstack([J, te]))
        singular_end = logdet - self._rows < min(self._logdet) - SINGULAR_END_DROP
        changed = bool(sign and sign != self._det_sign)
        found = self._observe(StepContext("end", int(sign), float(logdet - self._rows),
                                          sign_changed=changed, singular_end=bool(singular_end)))
        return found is not None and found.stop

    def _choose_step(self, coeffs):
        """The step length: from the series (``eps``, ``max_step``), over a point
        the series detector confirms (on its cleaned series), else shortened to
        the residual bound; checked against ``min_step`` and the collapse test.
        Returns ``(coeffs, a)``, or ``None`` after stopping the branch."""
        st = self.state
        opts = self.options
        a = step_length(coeffs, opts.eps)
        a = min(a, opts.max_step)
        stepping_over = False
        if self.detectors:
            found = self._observe(StepContext("series", coeffs=coeffs, a=a))
            if found is not None and found.stop:
                return None
            if found is not None:  # step over the point on the cleaned series
                coeffs, a = found.step_over
                stepping_over = True
                self._skip_sign_once = True  # the determinant changes sign over the jump
        if opts.residual_tol is not None and not stepping_over:
            a = self._residual_bounded(coeffs, a)
            if a is None:
                return None
        longest = self._longest
        collapse = st.step >= COLLAPSE_AFTER_STEPS and a < opts.collapse * longest
        self._longest = max(longest, a)
        if a < opts.min_step or collapse:
            why = (f"a* = {a:.3e}" if not collapse else
                   f"a* = {a:.3e} collapsed (longest step of the branch {longest:.3e})")
            self._stop(Termination.STEP_TOO_SMALL,
                       f"{Termination.STEP_TOO_SMALL.value}: {why} at "
                       f"{self.problem.lam_name} = {st.U[-1]:.10g}")
            return None
        return coeffs, a

    def _bound_or_closure(self, seg: Segment, a: float) -> _StepEnd | None:
        """Where the step ends: cut at the first exit from the window or the box,
        or at the start point when the segment passes through it (or through one
        of its images, for periodic components; a return that coincides with a
        bound counts as closed). ``None`` after stopping the branch on a bound or
        the start point already reached."""
        st = self.state
        opts = self.options
        coeffs = seg.coeffs
        end = _StepEnd(a)
        hit = self._first_exit(seg, a)
        if st.step >= CLOSURE_AFTER_STEPS:
            img = (coeffs[0] + self.problem.wrap(self.start - coeffs[0]) if self._periodic
                   else self.start)
            a_s = float(np.dot(img - coeffs[0], coeffs[1]))
            a_lim = a if hit is None else hit[0] * (1 + CLOSURE_BOUND_RTOL) + CLOSURE_BOUND_ATOL
            if 0.0 < a_s <= a_lim and np.max(np.abs(seg(a_s) - img)) < opts.closed_tol:
                end = _StepEnd(a_s, Termination.CLOSED, closed_point=img)
                hit = None
        if hit is not None:
            end = _StepEnd(hit[0], Termination.LAM_RANGE if hit[1] == -1 else Termination.BOX, hit)
        if end.final is not None and end.a <= NEGLIGIBLE_STEP * max(1.0, float(np.max(np.abs(st.U)))):
            self._stop(end.final)
            return None
        return end

    def _correct_end(self, coeffs, end: _StepEnd):
        """The end point of the step and its Newton correction.

        A step end whose residual exceeds ``tol`` (and :data:`END_MARGIN` times
        ``residual_tol``, so that the next segment starts well inside the bound)
        is corrected, to :data:`END_MARGIN` times that threshold. A step whose
        end leaves the residual's domain, or whose correction fails or moves
        the point too far from the polynomial (a jump to another branch), is
        halved (at most :data:`MAX_STEP_RETRIES` times, not below ``min_step``).
        Returns ``(segment, U_end, t_end, final)``, or ``None`` after stopping
        the branch.
        """
        st = self.state
        opts = self.options
        c = self.counters
        ws = self.ws
        a, final, hit, closed_point = end.a, end.final, end.hit, end.closed_point
        if opts.residual_tol is None:
            trigger = target = opts.tol
        else:
            trigger = min(opts.tol, END_MARGIN * opts.residual_tol)
            target = END_MARGIN * trigger
        cc = np.ascontiguousarray(coeffs, dtype=float)
        for attempt in range(MAX_STEP_RETRIES):
            Ue = np.empty(cc.shape[1])
            te = np.empty(cc.shape[1])
            K.poly_point_tangent(cc, float(a), Ue, te)  # seg(a), seg.unit_tangent(a)
            if final is Termination.CLOSED:
                Ue = closed_point.copy()
            try:
                res0 = ws.residual(Ue)
            except TaylorDomainError as err:  # the step end left the residual's domain
                if a * STEP_CUT >= opts.min_step:
                    a *= STEP_CUT
                    final = None if final is not Termination.CLOSED else final
                    continue
                self._stop(Termination.DOMAIN, f"{Termination.DOMAIN.value}: {err}")
                return None
            c.residual_evaluations += 1
            corr = 0.0
            if not res0 <= trigger:  # (a NaN residual is corrected too)
                border = te
                if final is Termination.LAM_RANGE:
                    border = np.zeros_like(te)
                    border[-1] = 1.0  # keep lam on the bound
                    Ue[-1] = hit[2]
                U_before = Ue.copy()
                status, its, res, _ = ws.correct(Ue, border, target, opts.max_newton)
                if status == STATUS_NOT_CONVERGED and res <= trigger:
                    status = STATUS_OK  # (the tighter target is a margin, not a requirement)
                c.corrections += 1
                c.newton_iterations += its
                c.jacobian_evaluations += its + 1
                c.residual_evaluations += its + 1
                c.factorisations += its
                corr = float(np.max(np.abs(Ue - U_before)))
                moved = corr > CORRECTION_MAX_MOVE * max(a, TINY) + CORRECTION_MOVE_TOL * opts.tol
                if status != STATUS_OK or moved:
                    if a * STEP_CUT >= opts.min_step and final is not Termination.CLOSED:
                        a *= STEP_CUT  # a shorter step (also one that was to end on a bound)
                        final = None
                        continue
                    why = (f"the corrected point moved {corr:.3e} from the series, beyond "
                           f"{CORRECTION_MAX_MOVE * a + CORRECTION_MOVE_TOL * opts.tol:.3e}"
                           if status == STATUS_OK else
                           f"Newton did not converge: residual {res:.3e}"
                           f"{self._rounding_hint(Ue, res, trigger)}")
                    self._stop(Termination.CORRECTION_FAILED,
                               f"{Termination.CORRECTION_FAILED.value} at {self.problem.lam_name} "
                               f"= {st.U[-1]:.10g}: {why}")
                    return None
            break
        else:
            self._stop(Termination.CORRECTION_FAILED,
                       f"{Termination.CORRECTION_FAILED.value} at {self.problem.lam_name} = "
                       f"{st.U[-1]:.10g} (residual {res0:.3e})")
            return None
        seg = Segment(coeffs, a, st.s, ws.rcond, res0, corr, Ue.copy())
        return seg, Ue, te, final

    def _rounding_hint(self, U, res, target) -> str:
        """A note for a failed correction whose residual is at the rounding level of the
        residual itself (empty otherwise).

        Evaluating ``R`` in floating point at ``U`` is exact only to about
        ``eps_mach * max_i sum_j |dR_i/dU_j| |U_j|``; when the correction stalls within
        :data:`ROUNDING_HINT_FACTOR` of that level, no step can reach the absolute
        tolerance, and the cure is to scale the residual (or loosen the tolerance), not a
        shorter step. Computed only after a failure (one Jacobian).
        """
        try:
            if not (math.isfinite(res) and np.all(np.isfinite(U))):
                return ""
            if getattr(self.problem, "sparse", False):
                J = abs(self.problem.jacobian_sparse(U[:-1], U[-1]))
                rows = np.asarray(J @ np.abs(U)).ravel()
            else:
                _, J = self.problem.jacobian_U(U)
                rows = np.abs(J) @ np.abs(U)
        except (FlexkinError, ValueError, ArithmeticError):
            return ""
        floor = float(np.finfo(float).eps * np.max(rows)) if rows.size else 0.0
        if not (floor > 0.0 and res <= ROUNDING_HINT_FACTOR * floor):
            return ""
        return (f" (the residual cannot be evaluated much more accurately than about "
                f"{floor:.1e} here: its Jacobian times |U| reaches {np.max(rows):.1e}, so the "
                f"correction's tolerance {target:.1e} is at or below the rounding level; scale the "
                f"residual to entries of order one, or raise `tol` and `residual_tol`)")

    def _advance(self, seg: Segment, Ue, te):
        """Take the step: store the segment and move the state to its end."""
        st = self.state
        self.segments.append(seg)
        st.U = Ue
        st.tangent = te
        self._sizes.append(float(np.max(np.abs(Ue))))
        st.s += seg.a_max
        st.step += 1
        self.counters.steps += 1

    def _singular_stop(self, rcond):
        """Stop on a bordered matrix the series could not factor: a singular point
        (``SINGULAR``), or, when the matrix equilibrated by rows and columns is
        far from singular, a badly scaled one (``BADLY_SCALED``), with the growth
        of the state over the last steps (a branch running off to infinity)."""
        st = self.state
        lam = f"{self.problem.lam_name} = {st.U[-1]:.10g}"
        if self.problem.sparse:  # (the same test from sparse factors, O(nnz))
            from ._sparse import equilibrated_rcond
            try:
                scaled_rcond, cols = equilibrated_rcond(self.problem, st.U, st.tangent, RUIZ_SWEEPS)
            except TaylorDomainError:
                scaled_rcond, cols = math.nan, np.zeros(1)
        else:
            scaled_rcond, cols = self._dense_scaled_rcond()
        regular_u = ""
        if not scaled_rcond > SCALED_RCOND_MIN:
            ru = self._ru_scaled_rcond()
            if not ru > SCALED_RCOND_MIN:
                self._stop(Termination.SINGULAR, f"{Termination.SINGULAR.value} at {lam} (rcond {rcond:.2e})")
                return
            # R_u regular: [R_u R_lam] has full rank, so this is neither a fold nor a
            # bifurcation point; the bordering (lam scaled far from u) is what fails
            regular_u = (f"; R_u is regular ({ru:.2e} after equilibration), so no singular "
                         f"point of the branch is here")
        size = self._sizes
        k = min(len(size) - 1, GROWTH_STEPS)
        grown = (f", max |U| = {size[-1]:.4g}, {size[-1] / size[-1 - k]:.3g} times its value "
                 f"{k} steps before" if k > 0 and size[-1 - k] > 0 else "")
        runs_off = k > 0 and size[-1] >= max(size) and size[-1] > RUN_OFF_GROWTH * size[-1 - k]
        self._stop(Termination.BADLY_SCALED,
                   f"{Termination.BADLY_SCALED.value} at {lam}: rcond {rcond:.2e}, but "
                   f"{scaled_rcond:.2e} after equilibration by rows and columns (column norms "
                   f"from {float(np.min(cols)):.3g} to {float(np.max(cols)):.3g}){regular_u}{grown}"
                   + ("; the branch runs off towards infinity" if runs_off else ""))

    def _ru_scaled_rcond(self) -> float:
        """Reciprocal condition of ``R_u`` at the current point after Ruiz equilibration
        (NaN where it cannot be evaluated): a regular ``R_u`` rules out a fold and a
        bifurcation point whatever the bordered matrix says."""
        st = self.state
        n = self.problem.n
        try:
            if self.problem.sparse:
                from ._sparse import scaled_rcond
                A = self.problem.jacobian_sparse(st.U[:n], st.U[-1])[:, :n]
                return scaled_rcond(A, RUIZ_SWEEPS)
            _, J = self.problem.jacobian_U(st.U)
            return _ruiz_rcond(J[:, :n]) if np.all(np.isfinite(J)) else math.nan
        except (TaylorDomainError, np.linalg.LinAlgError, ValueError):
            return math.nan

    def _dense_scaled_rcond(self):
        """``(rcond, column norms)`` of the bordered matrix at the current point after
        Ruiz equilibration (``sv_min / sv_max``; NaN where it cannot be evaluated)."""
        st = self.state
        scaled_rcond = math.nan
        cols = np.zeros(1)
        try:
            _, J = self.problem.jacobian_U(st.U)
            B = np.vstack([J, st.tangent])
            if np.all(np.isfinite(B)):
                cols = np.linalg.norm(B, axis=0)
                scaled_rcond = _ruiz_rcond(B)
        except (TaylorDomainError, np.linalg.LinAlgError):
            pass
        return scaled_rcond, cols

    def _residual_bounded(self, coeffs, a):
        """The longest step ``<= a`` whose polynomial satisfies the residual bound.

        The residual max-norm ``|R(U(a'))|`` is evaluated at the fractions
        :data:`RESIDUAL_SAMPLES` of the step (compiled Horner evaluation and the
        compiled order-0 residual); while one of them exceeds
        ``options.residual_tol`` the step is shortened with the truncation model
        ``|R(U(a'))| ~ C a'^(K+1)`` (by a factor in [:data:`RESIDUAL_CUT_MIN`,
        :data:`RESIDUAL_CUT_MAX`]). A sample outside
        the residual's domain halves the step. Returns the step, or ``None``
        after stopping the branch (``STEP_TOO_SMALL``) when the bound needs a
        step below ``min_step``.
        """
        opts = self.options
        rtol = opts.residual_tol
        probe = self._probe
        if probe.sparse:
            a, ok, evals, short, worst = probe.residual_bounded_step(
                coeffs, float(a), RESIDUAL_SAMPLES, float(rtol), float(opts.min_step),
                float(opts.order + 1), RESIDUAL_CUT_MIN, RESIDUAL_CUT_MAX, RESIDUAL_SAFETY,
                STEP_CUT)
        else:
            a, ok, evals, short, worst = K.residual_bounded_step(
                probe.T, *probe.args, probe.out, np.ascontiguousarray(coeffs, dtype=float),
                float(a), RESIDUAL_SAMPLES, float(rtol), float(opts.min_step),
                float(opts.order + 1), RESIDUAL_CUT_MIN, RESIDUAL_CUT_MAX, RESIDUAL_SAFETY,
                STEP_CUT, self._U_work, probe.r)
        self.counters.residual_evaluations += evals
        self.counters.residual_shortenings += short
        if ok:
            return a
        self._stop(Termination.STEP_TOO_SMALL,
                   f"{Termination.STEP_TOO_SMALL.value}: the residual bound residual_tol = "
                   f"{rtol:.1e} needs a step below min_step = {opts.min_step:.1e} at "
                   f"{self.problem.lam_name} = {self.state.U[-1]:.10g} (residual {worst:.2e})")
        return None

    def _end_at(self, U, t, s_end) -> bool:
        """Stop the branch at the bifurcation point ``U`` (the segments already end there)."""
        self.state.U = U.copy()
        self.state.tangent = t.copy()
        self.state.s = s_end
        self._stop(Termination.BIFURCATION,
                   f"{Termination.BIFURCATION.value} at {self.problem.lam_name} = {U[-1]:.12g}")
        return True

    def run(self, callback=None) -> Branch:
        """Iterate to the end and return the :class:`Branch`.

        ``callback(segment, continuer)`` is called after each step; returning
        ``False`` stops the run.
        """
        for seg in self:
            if callback is not None and callback(seg, self) is False:
                self._stop(Termination.CALLBACK)
                break
        return self.branch()

    def branch(self, events=()) -> Branch:
        return Branch(self.problem, self.segments, self.state.termination, self.counters,
                      self.options, events=events, direction=self.direction,
                      message=self.state.message, bifurcations=self.bifurcations)


def continue_branch(problem: Problem, u0, lam0, direction=1, *, order=20, eps=1e-6, tol=1e-10,
                    max_steps=1000, lam_range=None, box=None, events=(), callback=None,
                    tangent=None, **kwargs) -> Branch:
    """Trace one branch of ``R(u, lam) = 0`` by the ANM.

    Parameters
    ----------
    problem : Problem
    u0 : (n,) array_like
        Start state; corrected by Newton's method at ``lam0``.
    lam0 : float
        Start parameter value; inside ``lam_range`` if one is given (else
        :class:`~flexkin.errors.InputError`).
    direction : {+1, -1}
        Initial direction in ``lam``.
    order, eps, tol, max_steps, lam_range, box
        See :class:`ANMOptions`; further options (``residual_tol``, the residual
        bound along every segment, ...) as keyword arguments.
    events : sequence of callables ``g(u, lam)``
        Located on the branch (:attr:`Branch.events`).
    callback : callable, optional
        ``callback(segment, continuer)`` after each step (progress bars);
        return ``False`` to stop.
    tangent : (n+1,) array_like, optional
        Initial tangent.

    Returns
    -------
    Branch

    Examples
    --------
    >>> import numpy as np
    >>> from continuation import Problem, continue_branch
    >>> circle = Problem(lambda u, lam: [u[0] ** 2 + lam ** 2 - 1.0], 1)
    >>> b = continue_branch(circle, [1.0], 0.0, lam_range=(-2, 2))
    >>> b.termination.name, round(b.folds[0].lam, 12)
    ('CLOSED', 1.0)
    """
    opts = ANMOptions(order=order, eps=eps, tol=tol, max_steps=max_steps, lam_range=lam_range,
                      box=box, **kwargs)
    lam0 = _real("lam0", lam0)
    if opts.lam_range is not None and not opts.lam_range[0] <= lam0 <= opts.lam_range[1]:
        raise InputError(f"`lam0` must lie in `lam_range` = [{opts.lam_range[0]:g}, "
                         f"{opts.lam_range[1]:g}], got {lam0!r}")
    for g in events:
        if not callable(g):
            raise InputTypeError(f"`events` must be callables g(u, lam), got {type(g).__name__}")
    cont = ANMContinuer(problem, u0, lam0, direction, opts, tangent=tangent)
    cont.run(callback)
    return cont.branch(events)


__all__ = ["ANMOptions", "ANMContinuer", "ContState", "Detection", "Detector", "DipDetector",
           "SeriesDetector", "SignChangeDetector", "StepContext", "continue_branch",
           "initial_tangent", "ConvergenceError", "SingularJacobianError"]
