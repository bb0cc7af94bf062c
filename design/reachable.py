r"""The reachable workspace of a mechanism's output point: a semi-discrete volume.

The reachable workspace is the set of positions ``X = (rho cos phi, rho sin phi,
z)`` of the output point (the 3-US: the platform centroid G) reached by at
least one configuration. It is computed as in the seed paper's Section 4.4, on
a grid of vertical lines ``(phi, rho)`` with a continuous exploration of ``z``
on each line.

Method
------
**Fundamental domain.** The model declares its symmetries
(:meth:`models.base.Mechanism.symmetry`, a :class:`models.base.Symmetry`: the
azimuth sector and whether ``z -> -z`` is one); lines are laid over the sector
only, ``z >= 0`` when the base plane is a mirror, and the volume is multiplied
by the multiplicity of the point group. :func:`check_symmetry` verifies the
declaration numerically (solvability at random points and at their images).
A model that declares none needs an explicit ``domain``.

**One line.** On the line ``(phi, rho)`` the path is
``models.vertical(rho, phi)`` with ``lam = z``; its solution set is a union of
closed curves (the joints are periodic and ``|z|`` is bounded), each found by
:func:`continuation.explore` from one point on it, inside the mechanism's
default window of ``z`` (wider than the reach, so no curve is cut). The
projection of a connected diagram on ``z`` is an interval whose ends are
folds of the diagram in ``z`` (``Branch.folds``, located on the Taylor
segments, not sampled); the line's reachable set is the union of these
intervals (clipped to ``z >= 0`` on a mirror domain).

**Seeding, so that no curve is missed.** Every line is seeded by

1. multi-start solves at ``n_heights`` heights spread over ``(0, z_top)``:
   ``n_starts`` random joint-angle guesses per height (a fixed random stream per
   line, so the result does not depend on the order in which lines are
   computed), each driven to a solution by a vectorised Levenberg-Marquardt
   iteration on the model's closed-loop equations and polished by
   :func:`continuation.solve`;
2. continuation from the neighbour line: states of every curve of the
   previous line of the same azimuth, at a few heights, are solved on the new
   line by :func:`continuation.solve`.

A line seeded by a neighbour (every line but the first of each azimuth) takes
fewer random guesses (``n_free_continued``, ``n_heights_continued``): the
neighbour's curves seed the curves that continue, the random guesses the new ones.
The random guesses of all lines of an azimuth's uniform grid (and of each level of
its bisection) are driven in one vectorised multi-start call
(:meth:`_LineSolver.seeds_many`; each line keeps its own random stream and its own
seeds).

A seed already on a found curve (within 0.025, modulo the joint periods, of
the curve's dense samples) is skipped, and so is a seed whose *twin* is on one:
a state with the same output point declared by the model
(``same_output_states``; the 3-US: leg flips, whose curve has the same ``z``
range) or, on a mirror domain, its ``mirror_z`` image on a curve that does not
cross ``z = 0`` (``WorkspaceOptions.twins``). Any other seed starts a new
exploration. The tests check the result
against an independent brute force (random multi-start solves of the
closed-loop equations on a grid of points, no continuation).

**Refinement and volume.** In ``rho`` each azimuth starts from a uniform grid
and bisects every cell whose two lines differ in structure (number of
intervals, or one of them empty) down to ``rho_tol``, so the boundary and the
places where intervals split or merge are resolved. In ``phi``
(``WorkspaceOptions.phi_levels``) a whole new azimuth is put halfway between
two neighbouring azimuths whose lines at a common radius differ in structure,
level by level: the inner integral ``int rho |I| drho`` is smooth in ``phi``
except where the structure changes, and on the 3-US's domain, bounded by
mirror planes, its odd derivatives vanish at both ends, so the trapezoidal rule
in ``phi`` is exact to high order away from those places. The volume is
``multiplicity * int dphi int rho drho |I(phi, rho)|`` by the trapezoidal rule
on these nodes; the error estimate is the difference from the same rule on the
coarse level (every second uniform azimuth, the phi bisection but its last
level, the rho nodes before the last bisection level).

**Parts** in two senses: (a) ``"G"``: connected sets of G in ``z > 0``, from
intervals overlapping on neighbouring lines (on an azimuth, consecutive radii;
between consecutive azimuths, lines whose rho cells overlap, so that a line of a
finer rho bisection has the coarser lines beside it as neighbours); (b)
``"assembly"``: connected sets of configurations, from the curves of
neighbouring lines joined by a verified continuation: every state of a curve at
its probe heights (all its branches; leg-flip twins once) is continued by the ANM
along the straight segment of G to the neighbour line at its height, a fold on
the way means no link from that state, and each arrival is identified with the
one curve of the neighbour line within reach of it (a continuous motion of the
mechanism joins the two curves); every curve reached is linked. So the links do
not depend on which states of a curve the random seeding happened to give (the
designs alpha and 2 pi - alpha, the same mechanism up to an isometry of the
joints, get the same parts). Both are computed on the fundamental domain.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field

import numpy as np

from ..continuation import Termination, continue_branch, explore, solve
from ..continuation.branch import _poly_roots_in
from ..errors import FlexkinError, InputError, NumericalError
from ..models.paths import Path, vertical

__all__ = ["WorkspaceOptions", "Component", "Line", "Part", "TypicalPose", "Workspace",
           "workspace", "POSE_TOL",
           "compute_line", "check_symmetry", "multistart", "reachable_bruteforce"]

log = logging.getLogger(__name__)

_TWO_PI = 2.0 * math.pi
# how a branch of a line's diagram may end without leaving its z range unknown
_COMPLETE = (Termination.CLOSED, Termination.BIFURCATION, Termination.LAM_RANGE)


@dataclass(frozen=True)
class WorkspaceOptions:
    """Options of :func:`workspace` (validated at construction).

    Attributes
    ----------
    dphi : float
        Azimuth step (rad), > 0 (default 2 degrees, as in the paper); the sector
        is divided into ``ceil(width / dphi)`` equal steps, rounded up to even.
    n_rho : int
        Number of initial uniform steps in ``rho`` over ``[0, rho_bound]``, >= 2.
    rho_tol : float
        Smallest rho cell of the bisection (length units), > 0.
    n_free : int
        Random guesses per line with ``z`` free (:func:`multistart`), >= 0.
    n_heights : int
        Stratified heights of the fixed-``z`` multi-start per line, >= 1.
    n_starts : int
        Random guesses per height, >= 1.
    lm_iterations : int
        Levenberg-Marquardt iterations of the multi-start, >= 1.
    match_tol : float
        Max-norm distance (rad) under which two states are the same, > 0.
    probes : int
        Heights per curve handed to the neighbour line, >= 1.
    seed : int
        Seed of the random guesses.
    workers : int
        Processes (>= 1; 1 = serial). Azimuths are distributed.
    n_free_continued, n_heights_continued : int
        ``n_free`` and ``n_heights`` of a line seeded by a neighbour's curves as well
        (every line but the first of each azimuth); >= 0 and >= 1.
    twins : bool
        Skip a seed whose twin lies on a curve already found: a state with the same
        output point declared by the model (``same_output_states``; the 3-US: leg
        flips, which give a curve of the same ``z`` range) or, on a mirror domain,
        the model's ``mirror_z`` image on a curve that does not cross ``z = 0``.
    phi_levels : int
        Bisection levels in ``phi`` (>= 0; 0: the uniform azimuths only): a whole new
        azimuth (its own rho grid and bisection) is put halfway between two neighbouring
        azimuths whose lines at a common radius differ in structure, level by level.
    """

    dphi: float = math.radians(2.0)
    n_rho: int = 16
    rho_tol: float = 0.02
    n_free: int = 48
    n_heights: int = 24
    n_starts: int = 3
    lm_iterations: int = 50
    match_tol: float = 1e-4
    probes: int = 3
    seed: int = 0
    workers: int = 1
    n_free_continued: int = 16
    n_heights_continued: int = 8
    twins: bool = True
    phi_levels: int = 0

    def __post_init__(self):
        def pos(name, v):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or v <= 0:
                raise InputError(f"`{name}` must be a finite number > 0, got {v!r}")

        def integer(name, v, lo):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise InputError(f"`{name}` must be an integer >= {lo}, got {v!r}")

        pos("dphi", self.dphi)
        pos("rho_tol", self.rho_tol)
        pos("match_tol", self.match_tol)
        integer("n_rho", self.n_rho, 2)
        integer("n_free", self.n_free, 0)
        integer("n_heights", self.n_heights, 1)
        integer("n_starts", self.n_starts, 1)
        integer("lm_iterations", self.lm_iterations, 1)
        integer("probes", self.probes, 1)
        integer("seed", self.seed, 0)
        integer("workers", self.workers, 1)
        integer("n_free_continued", self.n_free_continued, 0)
        integer("n_heights_continued", self.n_heights_continued, 1)
        integer("phi_levels", self.phi_levels, 0)
        if not isinstance(self.twins, bool):
            raise InputError(f"`twins` must be a bool, got {self.twins!r}")


@dataclass
class Component:
    """One connected solution curve (one explored diagram) of a line.

    Attributes
    ----------
    z_lo, z_hi : float
        Its range of ``z`` (signed, before clipping to the domain): the extreme
        folds of the diagram.
    probes : list of (float, ndarray)
        States ``(z, u)`` on it, handed to the neighbour lines.
    n_branches : int
        Branches of its diagram.
    samples : ndarray (m, n+1), optional
        A coarse sample of the curve (lines of the uniform grid only), to match
        probes from the neighbouring azimuths.
    link_states : list of (float, ndarray (k, n))
        Every state of the curve (all its branches) at each probe height: the starts of
        the verified assembly links (:func:`_link_pair`), so that a link does not depend
        on which of the curve's states at that height the exploration happened to give
        first.
    """

    z_lo: float
    z_hi: float
    probes: list = field(default_factory=list)
    n_branches: int = 0
    samples: np.ndarray | None = None
    link_states: list = field(default_factory=list)


@dataclass
class Line:
    """The reachable ``z`` set of one vertical line ``(phi, rho)``.

    Attributes
    ----------
    phi, rho : float
    intervals : list of (float, float)
        Disjoint sorted intervals of reachable ``z`` in the domain (``z >= 0`` on a
        mirror domain).
    components : list of Component
        The curves found.
    depth : int
        Bisection level of the line in ``rho`` (0: the initial uniform grid).
    phi_depth : int
        Bisection level of its azimuth (0: a uniform azimuth; see
        ``WorkspaceOptions.phi_levels``).
    seconds : float
        Time spent on the line (its share of the batched multi-start of its azimuth
        excluded: see :meth:`_LineSolver.seeds_many`).
    failures : list of str
        Explorations that failed (reported, never hidden).
    links : list of ((line key, component), component)
        Curves of neighbour lines joined to this line's curve of the given index by a
        verified continuation (:func:`_link_pair`).
    """

    phi: float
    rho: float
    intervals: list
    components: list
    depth: int = 0
    seconds: float = 0.0
    failures: list = field(default_factory=list)
    links: list = field(default_factory=list)
    phi_depth: int = 0

    @property
    def key(self) -> tuple:
        return (self.phi, self.rho)

    @property
    def length(self) -> float:
        """Total length of the intervals."""
        return float(sum(hi - lo for lo, hi in self.intervals))


#: residual 2-norm of the closed-loop equations under which a typical pose is verified
POSE_TOL = 1e-9


@dataclass(frozen=True)
class TypicalPose:
    """A configuration inside a part: a verified solution of the closed-loop equations.

    Attributes
    ----------
    phi, rho, z : float
        Its line and height (a line of the part, ``z`` inside the part's interval there).
    G : ndarray (3,)
        The output point ``(rho cos phi, rho sin phi, z)``.
    state : ndarray (n,)
        The joint state ``u``.
    residual : float
        2-norm of ``mech.constraints(state, G)`` (at most :data:`POSE_TOL`).
    distance : float
        Distance of ``G`` from the part's centroid on the fundamental domain.
    """

    phi: float
    rho: float
    z: float
    G: np.ndarray
    state: np.ndarray
    residual: float
    distance: float

    def to_dict(self) -> dict:
        return {"phi": self.phi, "rho": self.rho, "z": self.z, "G": self.G.tolist(),
                "u": self.state.tolist(), "residual": self.residual,
                "distance_to_centroid": self.distance}


@dataclass
class Part:
    """A connected part of the workspace (in one of two senses).

    Attributes
    ----------
    sense : {"G", "assembly"}
    volume : float
        Its volume (all symmetric images included).
    z_min, z_max, rho_min, rho_max : float
        Its ranges on the fundamental domain.
    upper : bool
        Whether it holds the highest reachable point.
    pose : TypicalPose or None
        A configuration inside it, verified (:func:`_typical_pose`): on the member line
        nearest the part's centroid that holds a state of the part; None only if no state
        of the part could be verified (then ``pose_failure`` says why).
    n_lines : int
        Lines it crosses.
    members : list of ((phi, rho), (z_lo, z_hi))
        Its intervals, line by line (not in :meth:`to_dict`).
    """

    sense: str
    volume: float
    z_min: float
    z_max: float
    rho_min: float
    rho_max: float
    upper: bool
    pose: TypicalPose | None
    n_lines: int
    members: list = field(default_factory=list, repr=False)
    pose_failure: str = ""

    def to_dict(self) -> dict:
        d = {"sense": self.sense, "volume": self.volume, "z_min": self.z_min,
             "z_max": self.z_max, "rho_min": self.rho_min, "rho_max": self.rho_max,
             "upper": bool(self.upper),
             "pose": self.pose.to_dict() if self.pose is not None else None,
             "n_lines": self.n_lines}
        if self.pose is None:
            d["pose_failure"] = self.pose_failure
        return d


@dataclass
class Workspace:
    """Result of :func:`workspace`.

    Attributes
    ----------
    volume, volume_error : float
        Volume (all images of the fundamental domain) and its error estimate.
    volume_coarse : float
        The same rule on the coarse level.
    z_max : float
        Highest reachable ``z``; ``z_max_at`` its line ``(phi, rho)``.
    rho_max : float
        Largest radius of a non-empty line; ``rho_max_at`` = ``(phi, z)`` there (z: the
        middle of its highest interval); ``rho_max_bracket`` the bracket of the edge.
    lines : list of Line
        Every line, by azimuth then radius.
    phis : ndarray
        The azimuth nodes.
    parts : list of Part
    multiplicity : int
    seconds : float
    empty : bool
        True when no line holds a reachable point (the volume is then 0 and flagged).
    timings : dict
        Where the time went: ``"setup"``, ``"axis"`` (the axis line), ``"pool"`` (the
        columns and cross links, on the pool if ``workers > 1``: its start-up
        ``"pool_start"`` included), ``"parts"`` (parts in both senses, typical poses,
        volumes), each ``{"wall": s, "cpu": s}`` (CPU: of this process); ``"columns"``
        and ``"cross"`` (the jobs: one per azimuth, one per pair of consecutive
        azimuths), each ``{"jobs": n, "busy": s, "cpu": s, "span": s}`` (the sums of the
        jobs' wall and CPU times, first start to last end); ``"workers"``; ``"jobs"``:
        ``(kind, start, end, cpu)`` of every job in the order they finished (seconds
        from the first job's start). ``busy / (workers * pool wall)`` is the pool's
        utilisation.
    """

    volume: float
    volume_error: float
    volume_coarse: float
    z_max: float
    z_max_at: tuple
    rho_max: float
    rho_max_at: tuple
    rho_max_bracket: tuple
    lines: list
    phis: np.ndarray
    parts: list
    multiplicity: int
    seconds: float
    empty: bool
    options: WorkspaceOptions
    timings: dict = field(default_factory=dict)

    @property
    def n_lines(self) -> int:
        return len(self.lines)

    def lines_at(self, phi_index: int) -> list:
        """The lines of the ``phi_index``-th azimuth, by radius."""
        phi = self.phis[phi_index]
        return [ln for ln in self.lines if ln.phi == phi]

    def to_dict(self) -> dict:
        return {"volume": self.volume, "volume_error": self.volume_error,
                "volume_coarse": self.volume_coarse, "z_max": self.z_max,
                "z_max_at": list(self.z_max_at), "rho_max": self.rho_max,
                "rho_max_at": list(self.rho_max_at),
                "rho_max_bracket": list(self.rho_max_bracket), "n_lines": self.n_lines,
                "seconds": self.seconds, "multiplicity": self.multiplicity,
                "empty": self.empty, "failures": sum(len(ln.failures) for ln in self.lines),
                "parts": [p.to_dict() for p in self.parts]}


# --- multi-start solves (vectorised Levenberg-Marquardt) ------------------------------
def _batch_residual(mech, U, X, free):
    n = mech.n
    cols = [X[:, k] for k in range(X.shape[1])]
    if free is not None:
        cols[free] = U[:, n]
    return np.stack(mech.constraints([U[:, j] for j in range(n)], cols), -1)


def multistart(mech, X, guesses, iterations: int = 50, tol: float = 1e-9, free=None):
    """Drive many guesses to solutions of ``C(u, X) = 0`` at once.

    A vectorised Levenberg-Marquardt iteration on the model's closed-loop
    equations, with the Jacobian by the complex step (exact to rounding).
    With ``free = k`` the output coordinate ``X[k]`` is an unknown too (its
    guess is ``X[:, k]``): the ``n`` equations in ``n + 1`` unknowns then
    drive each guess to some point of the solution curves of the line, at
    whatever height, which finds curves of small ``z`` extent as readily as
    large ones.

    Parameters
    ----------
    mech : models.Mechanism
    X : (N, 3) array_like
        Target output points.
    guesses : (N, n) array_like
        One starting state per target.
    iterations : int
    tol : float
        Residual 2-norm under which a state is a solution.
    free : int, optional
        Index of a free output coordinate.

    Returns
    -------
    U : (N, n) ndarray
        Final states.
    ok : (N,) bool ndarray
        Whether each is a solution.
    Xf : (N, 3) ndarray
        The output points (the free coordinate as solved).
    """
    X = np.array(X, dtype=float)
    U = np.array(guesses, dtype=float)
    if free is not None:
        U = np.concatenate([U, X[:, free:free + 1]], axis=1)
    N, n = U.shape
    if N == 0:
        return U[:, :mech.n], np.zeros(0, bool), X
    h = 1e-30
    mu = np.full(N, 1e-2)
    r = _batch_residual(mech, U, X, free)
    cost = np.sum(r * r, -1)
    eye = np.eye(n)
    with np.errstate(all="ignore"):
        for _ in range(iterations):
            act = cost > tol * tol
            if not act.any():
                break
            idx = np.nonzero(act)[0]
            Ua, Xa, ra = U[idx], X[idx], r[idx]
            # the n complex-step columns of the Jacobian in one residual call: the
            # guesses perturbed in each unknown in turn, stacked (n * m, n); the same
            # values as n separate calls, at the per-call cost of one
            Uc = np.repeat(Ua[None, :, :].astype(complex), n, axis=0)
            Uc[np.arange(n), :, np.arange(n)] += 1j * h
            rc = _batch_residual(mech, Uc.reshape(n * idx.size, n),
                                 np.tile(Xa, (n, 1)), free).imag / h
            J = rc.reshape(n, idx.size, r.shape[1]).transpose(1, 2, 0)
            JtJ = np.einsum("nki,nkj->nij", J, J)
            g = np.einsum("nki,nk->ni", J, ra)
            d = -np.linalg.solve(JtJ + mu[idx, None, None] * eye, g[..., None])[..., 0]
            Un = Ua + d
            rn = _batch_residual(mech, Un, Xa, free)
            cn = np.sum(rn * rn, -1)
            acc = np.isfinite(cn) & (cn < cost[idx])
            U[idx[acc]] = Un[acc]
            r[idx[acc]] = rn[acc]
            cost[idx[acc]] = cn[acc]
            mu[idx] = np.clip(np.where(acc, mu[idx] * 0.3, mu[idx] * 10.0), 1e-12, 1e8)
    if free is not None:
        X[:, free] = U[:, -1]
    return U[:, :mech.n], np.sqrt(cost) <= tol, X


def reachable_bruteforce(mech, points, n_starts: int = 200, seed: int = 0,
                         iterations: int = 80) -> np.ndarray:
    """Whether each point is reachable, by random multi-start solves only (no continuation).

    Parameters
    ----------
    mech : models.Mechanism
    points : (P, 3) array_like
        Output points ``(x, y, z)``.
    n_starts : int
        Random joint-angle guesses (uniform in ``[-pi, pi)``) per point.

    Returns
    -------
    (P,) bool ndarray
    """
    P = np.atleast_2d(np.asarray(points, float))
    rng = np.random.default_rng(seed)
    X = np.repeat(P, n_starts, axis=0)
    G = rng.uniform(-np.pi, np.pi, (X.shape[0], mech.n))
    _, ok, _ = multistart(mech, X, G, iterations=iterations)
    return ok.reshape(P.shape[0], n_starts).any(axis=1)


def check_symmetry(mech, n_points: int = 6, n_starts: int = 64, seed: int = 1,
                   box: float | None = None) -> int:
    """Check the declared symmetry at random points: solvable at X iff at its images.

    Parameters
    ----------
    mech : models.Mechanism
    n_points : int
        Random points drawn among the reachable ones (found by multi-start).
    box : float, optional
        Half-width of the sampling cube (default: the z reach of the model).

    Returns
    -------
    int
        Number of reachable points checked (all of their images solved).

    Raises
    ------
    InputError
        If the model declares no symmetry.
    NumericalError
        If an image of a reachable point is not solvable.
    """
    sym = mech.symmetry()
    if sym is None:
        raise InputError(f"the model declares no symmetry ({mech.label()}.symmetry() is None)")
    rng = np.random.default_rng(seed)
    if box is None:
        b = mech.lam_bounds(vertical(0.0, 0.0))
        box = float(b[1]) if b is not None else 1.0
    checked = 0
    for _ in range(50):
        cand = rng.uniform(-box, box, (32, 3))
        ok = reachable_bruteforce(mech, cand, n_starts=n_starts, seed=int(rng.integers(1 << 30)))
        for X in cand[ok]:
            imgs = sym.images(X)
            if not reachable_bruteforce(mech, imgs, n_starts=n_starts,
                                        seed=int(rng.integers(1 << 30))).all():
                raise NumericalError(f"the declared symmetry fails at X = {X.tolist()}: an "
                                     "image is not solvable")
            checked += 1
            if checked >= n_points:
                return checked
    return checked


# --- one line -------------------------------------------------------------------------
def _wrap(d):
    return (d + math.pi) % _TWO_PI - math.pi


class _ProblemBank:
    """Continuation problems of a mechanism on families of paths, each family traced once.

    A family maps a tuple of constants ``c`` to a path (:func:`_vertical_family`,
    :func:`_segment_family`). Its residual is traced twice, with two sets of marker
    constants; if the two tapes have the same nodes and differ exactly at one plain
    constant per marker, the tape of a member is that template with the markers'
    entries of the constant array replaced by ``c`` (``Problem(..., _tape=...)``): the
    nodes of a fresh trace, without running the Python trace again (0.13 instead of
    0.52 ms per 3-US problem, for thousands of problems per workspace: every line and
    every link attempt). Otherwise (a trace that folds a
    constant into others, a model that overrides ``problem``) every member is traced
    afresh. ``tests/test_workspace_parallel.py`` checks patched problems against fresh
    traces.
    """

    _MARKERS = (0.7390851332151607, 1.3247179572447460, 0.5671432904097838,
                1.6180339887498949, 0.4142135623730950, 1.2020569031595942)

    def __init__(self, mech):
        from ..models.base import Mechanism

        self.mech = mech
        self.templates = {}
        self.enabled = type(mech).problem is Mechanism.problem

    def _template(self, family, n_c):
        from ..continuation.tape import Tape

        ma = self._MARKERS[:n_c]
        mb = tuple(2.0 * v + 0.123 for v in ma)
        ta = self.mech.problem(family(ma)).tape
        tb = self.mech.problem(family(mb)).tape
        if not (isinstance(ta, Tape) and isinstance(tb, Tape) and ta.n_nodes == tb.n_nodes
                and all(np.array_equal(x, y) for x, y in zip(ta.args()[:4], tb.args()[:4]))
                and np.array_equal(ta.out, tb.out)):
            return ta, None
        # each marker must be one plain constant, or its negative (``t - x`` is traced
        # as the constant -x; a negation is exact)
        diff = sorted(int(d) for d in np.nonzero(ta.pc != tb.pc)[0])
        where, sign = [], []
        for va, vb in zip(ma, mb):
            w = np.nonzero(np.abs(ta.pc) == va)[0]
            if len(w) != 1:
                return ta, None
            sg = 1.0 if ta.pc[w[0]] == va else -1.0
            if tb.pc[w[0]] != sg * vb:
                return ta, None
            where.append(int(w[0]))
            sign.append(sg)
        if sorted(where) != diff:
            return ta, None
        return ta, (np.array(where), np.array(sign))

    def problem(self, kind, family, c, path=None):
        """The problem of the path ``family(c)`` (``c``: a tuple of floats; ``path``: that
        path, if made already); ``kind`` names the family."""
        path = family(c) if path is None else path
        if not self.enabled:
            return self.mech.problem(path)
        tpl = self.templates.get(kind)
        if tpl is None:
            tpl = self.templates[kind] = self._template(family, len(c))
        ta, where = tpl
        if where is None:
            return self.mech.problem(path)
        pc = ta.pc.copy()
        pc[where[0]] = where[1] * np.asarray(c, float)
        return _patched_problem(self.mech, path, dataclasses.replace(ta, pc=pc))


def _patched_problem(mech, path, tape):
    """What ``models.Mechanism.problem(path)`` returns, with a ready tape."""
    from ..continuation import Problem
    from ..models.base import _PathResidual

    residual = _PathResidual(mech, path)
    periods = list(mech.joint_periods()) + [path.lam_period]
    return Problem(residual, mech.n, lam_name=path.lam_name, state_names=mech.joint_names,
                   params={**mech.params, **path.params}, name=residual.__name__,
                   periods=periods, _tape=tape)


def _vertical_family(c):
    """:func:`models.vertical` through the point ``(x, y) = c``."""
    path = vertical(1.0, 0.0)
    return dataclasses.replace(path, func=type(path.func)(*c))


def _segment_family(c):
    """The straight path of G ``(x0 + dx s, y0 + dy s, z)``, ``c = (x0, dx, y0, dy, z)``,
    ``s`` in [0, 1] (see :func:`_segment`)."""
    x0, dx, y0, dy, z = c
    return Path.from_function(lambda s: (x0 + dx * s, y0 + dy * s, z + 0.0 * s),
                              name="segment", lam_name="s")


class _LineSolver:
    """Computes lines of one mechanism; holds what they share."""

    def __init__(self, mech, opts: WorkspaceOptions, z_mirror: bool, z_top: float, window):
        self.mech = mech
        self.opts = opts
        self.z_mirror = z_mirror
        self.z_top = z_top
        self.window = window
        self.periodic = np.array([p is not None for p in mech.joint_periods()])
        # states with the same output point, declared by the model (the 3-US: leg flips)
        self.twins = getattr(mech, "same_output_states", None) if opts.twins else None
        self.mirror = getattr(mech, "mirror_z", None) if z_mirror and opts.twins else None
        self.bank = _ProblemBank(mech)

    def vertical_problem(self, rho, phi):
        """``mech.problem(vertical(rho, phi))``, from the traced template."""
        path = vertical(rho, phi)
        return self.bank.problem("vertical", _vertical_family, (path.func.x, path.func.y),
                                 path)

    def prime(self):
        """Trace the templates of :meth:`vertical_problem` and :meth:`segment_problem`
        (before the solver is shipped to worker processes)."""
        self.vertical_problem(1.0, 0.0)
        self.bank.problem("segment", _segment_family, (1.0, 0.5, 0.0, 0.5, 1.0))

    def segment_problem(self, a, b, z):
        """``mech.problem(_segment(a, b, z))``, from the traced template."""
        x0, y0 = a.rho * math.cos(a.phi), a.rho * math.sin(a.phi)
        dx, dy = b.rho * math.cos(b.phi) - x0, b.rho * math.sin(b.phi) - y0
        return self.bank.problem("segment", _segment_family, (x0, dx, y0, dy, float(z)))

    def _same(self, u, v) -> bool:
        d = np.asarray(u, float) - np.asarray(v, float)
        d = np.where(self.periodic, _wrap(d), d)
        return float(np.max(np.abs(d))) < self.opts.match_tol

    def _samples(self, dg):
        """Dense samples ``(m, n+1)`` of a diagram's curves, spaced <= 0.02 in arc-length."""
        parts = []
        for b in dg.branches:
            br = b.branch
            if len(br.segments):
                parts.append(br.sample(max(2, int(math.ceil(br.length / 0.02)) + 1))[1])
        return np.concatenate(parts) if parts else np.empty((0, self.mech.n + 1))

    def _on_curve(self, samples, z, u) -> int | None:
        """Index of the diagram through ``(u, z)``: within 0.025 (max-norm, modulo
        the periods) of one of its dense samples (spaced <= 0.02)."""
        per = np.append(self.periodic, False)
        Uq = np.append(u, z)
        for k, S in enumerate(samples):
            S = S[np.abs(S[:, -1] - z) < 0.025]  # z is not periodic: a cheap first filter
            if not len(S):
                continue
            d = S - Uq
            d = np.where(per, _wrap(d), d)
            if float(np.min(np.max(np.abs(d), axis=1))) < 0.025:
                return k
        return None

    def _known(self, samples, sides, z, u):
        """Index of a found curve holding ``(u, z)`` or, where the model declares them,
        a state with the same output point (:meth:`same_output_states`: the same ``z``
        range, so nothing to explore), or the mirror ``(-z, mirror(u))`` of it on a curve
        that does not cross ``z = 0`` (the curve is then counted through its mirror)."""
        k = self._on_curve(samples, z, u)
        if k is not None or not samples:
            return k
        states = [u]
        if self.twins is not None:
            states += list(self.twins(u))
            k = self._on_curve_any(samples, z, states[1:])
            if k is not None:
                return k
        if self.mirror is not None:
            k = self._on_curve_any(samples, -z, [np.asarray(self.mirror(v)) for v in states])
            if k is not None and sides[k]:
                return k
        return None

    def _on_curve_any(self, samples, z, states):
        per = np.append(self.periodic, False)
        Q = np.array([np.append(v, z) for v in states])
        for k, S in enumerate(samples):
            S = S[np.abs(S[:, -1] - z) < 0.025]
            if not len(S):
                continue
            d = S[:, None, :] - Q[None, :, :]
            d = np.where(per, _wrap(d), d)
            if float(np.min(np.max(np.abs(d), axis=2))) < 0.025:
                return k
        return None

    def seeds(self, phi, rho, continued=False):
        """Multi-start seeds ``[(z, u), ...]`` for the line: ``n_free`` guesses with
        ``z`` free, and ``n_starts`` guesses at each of ``n_heights`` stratified
        heights in ``(0, z_top)`` (``n_free_continued`` and ``n_heights_continued``
        if ``continued``: the line has a neighbour's curves as seeds too)."""
        return self.seeds_many([(phi, rho, continued)])[0]

    def seeds_many(self, specs):
        """:meth:`seeds` of many lines ``[(phi, rho, continued), ...]`` at once: the same
        guesses (each line's own random stream) in two vectorised multi-start calls,
        whose cost is mostly per call, not per guess."""
        o = self.opts
        free_X, free_G, fix_X, fix_G, free_of, fix_of = [], [], [], [], [], []
        for k, (phi, rho, continued) in enumerate(specs):
            n_free = o.n_free_continued if continued else o.n_free
            n_heights = o.n_heights_continued if continued else o.n_heights
            key = (o.seed, int(round(phi * 1e9)), int(round(rho * 1e9)))
            rng = np.random.default_rng(abs(hash(key)) % (1 << 63))
            xy = [rho * math.cos(phi), rho * math.sin(phi)]
            if n_free:
                zf = rng.uniform(0.0, self.z_top, n_free)
                free_X.append(np.array([xy + [z] for z in zf]))
                free_G.append(rng.uniform(-np.pi, np.pi, (n_free, self.mech.n)))
                free_of += [k] * n_free
            heights = (np.arange(n_heights) + rng.uniform(0.0, 1.0, n_heights)) / n_heights \
                * self.z_top
            X = np.repeat(np.array([xy + [z] for z in heights]), o.n_starts, axis=0)
            fix_X.append(X)
            fix_G.append(rng.uniform(-np.pi, np.pi, (X.shape[0], self.mech.n)))
            fix_of += [k] * X.shape[0]
        free_out = [[] for _ in specs]
        fix_out = [[] for _ in specs]
        if free_X:
            X = np.concatenate(free_X)
            U, ok, zf = self._multistart(X, np.concatenate(free_G), True)
            for i in np.nonzero(ok)[0]:
                free_out[free_of[i]].append((float(zf[i]), U[i]))
        if fix_X:
            X = np.concatenate(fix_X)
            U, ok, _ = self._multistart(X, np.concatenate(fix_G), False)
            for i in np.nonzero(ok)[0]:
                fix_out[fix_of[i]].append((float(X[i, 2]), U[i]))
        return [a + b for a, b in zip(free_out, fix_out)]

    def _multistart(self, X, G, free):
        """:func:`multistart` of the guesses ``G`` at the points ``X`` (``z`` free if
        ``free``). Returns ``(U, ok, z)``."""
        U, ok, Xf = multistart(self.mech, X, G, iterations=self.opts.lm_iterations,
                               free=2 if free else None)
        return U, ok, Xf[:, 2]

    def line(self, phi, rho, neighbour_probes=(), depth=0, keep_samples=False,
             seeds=None) -> Line:
        """One line. ``neighbour_probes``: ``(z, u)`` or ``(z, u, tag)`` (seeds; the
        links between lines are made by :func:`_link_pair`, not by these Newton
        landings). ``seeds``: the line's :meth:`seeds`, ``{continued: [...]}``, when
        computed beforehand (:meth:`seeds_many`)."""
        t0 = time.perf_counter()
        problem = self.vertical_problem(rho, phi)
        diagrams, failures, links = [], [], []
        candidates = [(p[0], p[1], p[2] if len(p) > 2 else None) for p in neighbour_probes]
        continued = bool(candidates)
        own = seeds.get(continued) if seeds is not None else None
        if own is None:
            own = self.seeds(phi, rho, continued)
        candidates += [(z, u, False) for z, u in own]
        seen, samples, sides = [], [], []
        for z, u, tag in candidates:
            # an own seed is a multi-start solution (residual <= 1e-9): one already on a
            # found curve (within 0.025) is skipped before its Newton polish, which moves
            # it by about the residual
            if tag is False and samples and self._known(samples, sides, z, u) is not None:
                continue
            try:
                u = solve(problem, z, u, tol=1e-11, maxiter=20 if tag is False else 12)
            except NumericalError:
                continue
            k = self._known(samples, sides, z, u)
            if k is None:
                if any(z == zs and self._same(u, us) for zs, us in seen):
                    continue
                seen.append((z, u))
                try:
                    dg = explore(problem, u, z, lam_range=self.window)
                except FlexkinError as e:
                    failures.append(f"explore from z = {z:.6g}: {e}")
                    continue
                if not dg.branches:
                    failures.append(f"explore from z = {z:.6g}: no branch could be traced "
                                    "(the point is not counted)")
                    continue
                diagrams.append(dg)
                samples.append(self._samples(dg))
                zs = samples[-1][:, -1]
                sides.append(bool(len(zs)) and (zs.min() >= 0.0 or zs.max() <= 0.0))
                if dg.meta.get("failed_rays"):
                    failures.append(f"explore from z = {z:.6g}: {dg.meta['failed_rays']} "
                                    "tangent rays could not be followed")
                for b in dg.branches:
                    if b.branch.termination not in _COMPLETE:
                        failures.append(f"a branch from z = {z:.6g} stopped: "
                                        f"{b.branch.termination.value}")
                k = len(diagrams) - 1
        comps = [self._component(dg, failures) for dg in diagrams]
        if keep_samples:
            for c, S in zip(comps, samples):
                c.samples = S[::5].astype(np.float32)
        intervals = self._intervals(comps)
        return Line(phi=float(phi), rho=float(rho), intervals=intervals, components=comps,
                    depth=depth, seconds=time.perf_counter() - t0, failures=failures,
                    links=links)

    def _component(self, dg, failures) -> Component:
        lo, hi = math.inf, -math.inf
        cand = [p.lam for p in dg.points]
        for b in dg.branches:
            br = b.branch
            cand += [f.lam for f in br.folds]
            if len(br.segments):
                cand += [float(br.start[-1]), float(br.end[-1])]
        # the reach bounds every solution: a value beyond it is a numerical defect
        reach = self.z_top * (1.0 + 1e-9) + 1e-12
        bad = [c for c in cand if not abs(c) <= reach]
        if bad:
            failures.append(f"{len(bad)} fold/end values of z beyond the reach {self.z_top:g} "
                            f"(e.g. {bad[0]:.6g}) ignored")
        for c in cand:
            if abs(c) <= reach:
                lo, hi = min(lo, c), max(hi, c)
        probes = []
        zs = lo + (hi - lo) * (np.arange(self.opts.probes) + 0.5) / self.opts.probes \
            if lo <= hi else []
        for z in zs:
            for b in dg.branches:
                u = _first_at_lam(b.branch, float(z))
                if u is not None:
                    probes.append((float(z), u))
                    break
        return Component(z_lo=float(lo), z_hi=float(hi), probes=probes,
                         n_branches=len(dg.branches),
                         link_states=_states_at(self, dg, zs))

    def _intervals(self, comps):
        iv = []
        for c in comps:
            lo, hi = c.z_lo, c.z_hi
            if not lo <= hi:
                continue
            if self.z_mirror:
                if hi <= 0.0 and lo < 0.0:
                    lo, hi = -hi, -lo
                lo = max(lo, 0.0)
                if hi < lo:
                    continue
            iv.append((lo, hi))
        return _merge(iv)


def _first_at_lam(br, lam):
    """``br.at_lam(lam)[0]`` (the first state of the branch at ``lam`` in pseudo-arc-length),
    or None: the same root finding on the segments in order, stopping at the first
    segment with a root instead of finding every root of the branch."""
    for seg in br.segments:
        p = seg.coeffs[:, -1].copy()
        p[0] -= lam
        a = _poly_roots_in(p, seg.a_max)
        if len(a):
            U = np.atleast_2d(br(np.asarray([seg.s0 + a[0]])))
            U[:, -1] = lam
            return np.array(U[0, :-1])
    return None


def _setup(mech, opts, domain):
    """Domain, reach and z window of a workspace computation (see :func:`workspace`)."""
    if domain is None:
        sym = mech.symmetry()
        if sym is None:
            raise InputError(f"the model declares no symmetry ({mech.label()}.symmetry() is "
                             "None): pass `domain={'phi_range': (0, 2*pi), 'z_mirror': False, "
                             "'multiplicity': 1}` for the full domain")
        phi_range, z_mirror, mult = sym.phi_range, sym.z_mirror, sym.multiplicity
    else:
        try:
            phi_range = tuple(float(v) for v in domain["phi_range"])
            z_mirror = bool(domain["z_mirror"])
            mult = int(domain["multiplicity"])
        except (KeyError, TypeError, ValueError) as e:
            raise InputError(f"`domain` must have phi_range, z_mirror and multiplicity, got "
                             f"{domain!r}") from e
    bounds = mech.lam_bounds(vertical(0.0, 0.0))
    if bounds is None:
        raise InputError(f"{mech.label()} does not know its reach on a vertical path "
                         "(lam_bounds)")
    z_top = float(bounds[1])
    window = mech.default_lam_range(vertical(0.0, 0.0))
    return phi_range, z_mirror, mult, z_top, window


def compute_line(mech, phi: float, rho: float, options: WorkspaceOptions | None = None, *,
                 domain=None, neighbour_probes=()) -> Line:
    """The reachable ``z`` set of the single vertical line ``(phi, rho)``.

    Parameters
    ----------
    mech : models.Mechanism
    phi, rho : float
    options : WorkspaceOptions, optional
    domain : dict, optional
        As for :func:`workspace` (decides whether ``z`` is clipped to ``z >= 0``).
    neighbour_probes : sequence of (z, u)
        Extra seeds (states of a neighbour line).

    Returns
    -------
    Line
    """
    opts = options if options is not None else WorkspaceOptions()
    _, z_mirror, _, z_top, window = _setup(mech, opts, domain)
    return _LineSolver(mech, opts, z_mirror, z_top, window).line(float(phi), float(rho),
                                                                neighbour_probes)


def _merge(iv, tol=1e-9):
    out = []
    for lo, hi in sorted(iv):
        if out and lo <= out[-1][1] + tol:
            out[-1] = (out[-1][0], max(out[-1][1], hi))
        else:
            out.append((lo, hi))
    return out


def _structure(line: Line):
    return len(line.intervals)


def _probes(line):
    return [(z, u, (line.key, i)) for i, c in enumerate(line.components) for z, u in c.probes]


def _column(args):
    """All lines of one azimuth: the uniform rho grid, then bisection of cells
    whose lines differ in structure. Returns the lines sorted by rho."""
    solver, phi, rhos, axis = args
    lines = []
    prev = None
    # the multi-start seeds of the whole uniform grid in one vectorised call for lines
    # continued from their neighbour; those of a line that is not (its neighbour has no
    # curve: beyond the boundary) only when the first such line comes, then in one call
    # for it and every later line of the grid (each line's seeds are those of its own
    # call: its own random stream, each guess driven independently)
    todo = [float(r) for r in rhos if not (r == 0.0 and axis is not None)]
    pre = {r: {True: sd} for r, sd in zip(todo, solver.seeds_many([(phi, r, True)
                                                                  for r in todo]))}
    for rho in rhos:
        if rho == 0.0 and axis is not None:  # the axis is one line for every azimuth
            prev = dataclasses.replace(axis, phi=float(phi), links=list(axis.links))
            lines.append(prev)
            continue
        probes = _probes(prev) if prev is not None else []
        if not probes and False not in pre[float(rho)]:
            later = [r for r in todo if r >= rho]
            for r, sd in zip(later, solver.seeds_many([(phi, r, False) for r in later])):
                pre[r][False] = sd
        prev = solver.line(phi, rho, probes, keep_samples=True, seeds=pre[float(rho)])
        lines.append(prev)
    tol = solver.opts.rho_tol
    depth = 1
    while True:
        cells = [(a, b) for a, b in zip(lines[:-1], lines[1:])
                 if _structure(a) != _structure(b) and b.rho - a.rho > tol]
        mids = [0.5 * (a.rho + b.rho) for a, b in cells]
        # a bisected cell has a non-empty end: its line is continued from the neighbours
        pre = solver.seeds_many([(phi, r, True) for r in mids]) if mids else []
        new = [solver.line(phi, r, _probes(a) + _probes(b), depth=depth, keep_samples=True,
                           seeds={True: sd})
               for (a, b), r, sd in zip(cells, mids, pre)]
        if not new:
            break
        lines = sorted(lines + new, key=lambda ln: ln.rho)
        depth += 1
    # assembly links between consecutive radii, both ways, by verified continuation
    for a, b in zip(lines[:-1], lines[1:]):
        for x, (_, k) in _link_pair(solver, a, b):
            b.links.append((x, k))
        for x, (_, k) in _link_pair(solver, b, a):
            a.links.append((x, k))
    for ln in lines:
        ln.links = sorted(set(ln.links), key=repr)
    return lines


class _Union:
    def __init__(self):
        self.parent = {}

    def find(self, a):
        self.parent.setdefault(a, a)
        while self.parent[a] != a:
            self.parent[a] = self.parent[self.parent[a]]
            a = self.parent[a]
        return a

    def union(self, a, b):
        ra, rb = self.find(a), self.find(b)
        if ra != rb:
            self.parent[max(ra, rb)] = min(ra, rb)


def _cells(col):
    """The rho cell of every line of an azimuth: from halfway to the previous line to
    halfway to the next (the first from its radius, the last to its radius)."""
    r = [ln.rho for ln in col]
    mids = [0.5 * (a + b) for a, b in zip(r[:-1], r[1:])]
    return list(zip([r[0]] + mids, mids + [r[-1]]))


def _azimuth_pairs(ca, cb):
    """Neighbouring lines of two consecutive azimuths: lines whose rho cells overlap
    (by more than 1e-9 of the cell; on two equal rho grids: the lines of equal radius;
    where one azimuth is bisected finer in rho, each fine line has the coarse lines
    beside it as neighbours)."""
    pairs = []
    cells_b = _cells(cb)
    for a, (lo_a, hi_a) in zip(ca, _cells(ca)):
        for b, (lo_b, hi_b) in zip(cb, cells_b):
            if a.rho == b.rho:
                pairs.append((a, b))
            elif min(hi_a, hi_b) - max(lo_a, lo_b) > 1e-9 * max(hi_a - lo_a, hi_b - lo_b):
                pairs.append((a, b))
    return pairs


def _neighbour_pairs(columns):
    """Pairs of neighbouring lines: consecutive radii of an azimuth, and the lines of
    consecutive azimuths whose rho cells overlap (:func:`_azimuth_pairs`)."""
    pairs = []
    for col in columns:
        pairs += list(zip(col[:-1], col[1:]))
    for ca, cb in zip(columns[:-1], columns[1:]):
        pairs += _azimuth_pairs(ca, cb)
    return pairs


def _columns_differ(ca, cb) -> bool:
    """Whether two azimuths' lines at a common radius differ in structure."""
    by_rho = {ln.rho: ln for ln in cb}
    return any(a.rho in by_rho and _structure(a) != _structure(by_rho[a.rho]) for a in ca)


def _clip(solver, comp):
    iv = solver._intervals([comp])
    return iv[0] if iv else None


def _segment(a, b, z):
    """The straight path of G from line ``a`` to line ``b`` at height ``z``, ``s`` in [0, 1]."""
    x0, y0 = a.rho * math.cos(a.phi), a.rho * math.sin(a.phi)
    dx, dy = b.rho * math.cos(b.phi) - x0, b.rho * math.sin(b.phi) - y0
    return _segment_family((x0, dx, y0, dy, z))


def _queries(solver, z, states):
    """``[(height, states), ...]`` to look for on a line: ``z`` with ``states`` and, on a
    mirror domain, ``-z`` with their base-plane mirrors."""
    out = [(z, states)]
    mirror = getattr(solver.mech, "mirror_z", None)
    if solver.z_mirror and mirror is not None:
        out.append((-z, [np.asarray(mirror(w), float) for w in states]))
    return out


def _reachable_at(c, z, zq):
    """Whether curve ``c`` can hold a state queried at height ``zq`` (``zq != z``: a
    mirror image, looked for only on a curve that does not cross ``z = 0``)."""
    if not c.z_lo - 1e-9 <= zq <= c.z_hi + 1e-9:
        return False
    return zq == z or c.z_hi <= 0.0 or c.z_lo >= 0.0


def _candidates(solver, b, z) -> set:
    """The curves of line ``b`` that :func:`_identify` can return for height ``z``."""
    return {j for zq, _ in _queries(solver, z, []) for j, c in enumerate(b.components)
            if _reachable_at(c, z, zq) and c.samples is not None and len(c.samples)}


def _identify(solver, b, z, v):
    """The curve of line ``b`` holding the solution ``v`` at height ``z``, or None.

    Candidates are the curves whose ``z`` range holds ``z`` (and, on a mirror domain,
    the curves not crossing ``z = 0`` whose range holds ``-z``, through the mirror
    image); ``v`` (or a state with the same output point, or their mirror) must lie
    within 0.15 (max-norm modulo the periods) of a candidate's coarse samples, and of
    one candidate only.
    """
    per = np.append(solver.periodic, False)
    states = [np.asarray(v, float)]
    if solver.twins is not None:
        states += [np.asarray(w, float) for w in solver.twins(v)]
    close = set()
    for zq, sts in _queries(solver, z, states):
        Q = np.array([np.append(w, zq) for w in sts])
        for j, c in enumerate(b.components):
            if not _reachable_at(c, z, zq) or c.samples is None or not len(c.samples):
                continue
            S = c.samples[np.abs(c.samples[:, -1] - zq) < 0.15]  # z is not periodic
            if not len(S):
                continue
            d = S[:, None, :] - Q[None, :, :]
            d = np.where(per, _wrap(d), d)
            if float(np.min(np.max(np.abs(d), axis=2))) < 0.15:
                close.add(j)
    return close.pop() if len(close) == 1 else None


_FOLD_PROBE = np.linspace(0.0, 1.0, 9)


def _no_fold(segment, continuer) -> bool:
    """Continuation callback: stop (False) when ``s`` stops increasing on the step: a
    fold of the segment continuation (``ds/da`` checked at 9 points of the step)."""
    c = segment.coeffs[1:, -1] * np.arange(1, segment.coeffs.shape[0])
    a = _FOLD_PROBE * segment.a_max
    return bool(np.all(np.polyval(c[::-1], a) > 0.0))


def _states_at(solver, dg, zs):
    """Every state of the diagram ``dg`` at each height of ``zs``: ``[(z, (k, n)), ...]``.

    All branches; a state within 1e-7 (max-norm modulo the periods) of one kept is
    dropped, and so is one with the same output point as a state kept (the model's
    ``same_output_states``, where :class:`WorkspaceOptions` ``twins`` is on): a leg flip
    maps the curve and the segment continuation onto themselves, so the twin's motion
    reaches the flip of the same arrival, which :func:`_identify` matches to the same
    curve. Heights the curve does not reach are left out.
    """
    out = []
    for z in zs:
        kept, known = [], []
        for b in dg.branches:
            for u in b.branch.at_lam(float(z)):
                u = np.asarray(u, float)
                if known:
                    d = np.asarray(known) - u
                    d = np.where(solver.periodic, _wrap(d), d)
                    if float(np.min(np.max(np.abs(d), axis=-1))) < 1e-7:
                        continue
                kept.append(u)
                known.append(u)
                if solver.twins is not None:
                    known.extend(np.asarray(solver.twins(u), float))
        if kept:
            out.append((float(z), np.array(kept)))
    return out


def _link_starts(c):
    """The states ``(z, u)`` of curve ``c`` that links start from: every state at each
    probe height (:attr:`Component.link_states`), the middle height first; the probes
    where a component has no such states recorded."""
    if c.link_states:
        groups = [[(z, u) for u in us] for z, us in c.link_states]
    else:
        groups = [[p] for p in c.probes]
    order = sorted(range(len(groups)), key=lambda k: abs(k - (len(groups) - 1) / 2))
    return [s for k in order for s in groups[k]]


def _link_pair(solver, a, b):
    """Verified assembly links from the curves of line ``a`` to those of line ``b``.

    From a state ``(z, u)`` of a curve of ``a`` (every state of the curve at each of its
    probe heights, :func:`_link_starts`), the configuration is continued by the ANM
    (:func:`continuation.continue_branch`) along the straight segment of G from ``a`` to
    ``b`` at height ``z``; a fold on the way (the motion cannot go on along the segment)
    means no link from that state. A state that arrives at ``b`` is Newton-polished there
    and identified with a curve of ``b`` (:func:`_identify`). Every start is tried and
    every curve of ``b`` reached is linked: the links are then a property of the curves
    and the heights, not of the state of a curve the exploration happened to keep (the
    curves are found from random seeds), nor of the order of the tries.
    Every continuation is a continuous motion of the mechanism, so a link joins two
    curves of one connected set of configurations.
    """
    if not a.components or not b.components:
        return []
    links = []
    problem_b = None
    segments = {}  # the segment problem of each height (its tape traced once)
    for i, c in enumerate(a.components):
        reached = set()
        for z, u in _link_starts(c):
            if _candidates(solver, b, z) <= reached:
                continue  # every curve of b this start could be identified with is linked
            if z not in segments:
                segments[z] = solver.segment_problem(a, b, z)
            try:
                br = continue_branch(segments[z], u, 0.0, 1, lam_range=(-0.05, 1.0),
                                     max_steps=200, callback=_no_fold)
            except FlexkinError:
                continue
            if br.termination != Termination.LAM_RANGE or abs(float(br.end[-1]) - 1.0) > 1e-9:
                continue
            if problem_b is None:
                problem_b = solver.vertical_problem(b.rho, b.phi)
            try:
                v = solve(problem_b, z, br.end[:-1], tol=1e-11, maxiter=8)
            except NumericalError:
                continue
            j = _identify(solver, b, z, v)
            if j is not None and j not in reached:
                reached.add(j)
                links.append(((a.key, i), (b.key, j)))
    return links


def _cross_task(args):
    """Assembly links between two consecutive azimuths (both ways), for a process pool."""
    solver, ca, cb = args
    links = []
    for a, b in _azimuth_pairs(ca, cb):
        links += _link_pair(solver, a, b)
        links += _link_pair(solver, b, a)
    return links


def _parts(solver, columns, phis, mult, top_key, cross_links):
    """Parts in the two senses (see the module notes); ``cross_links``: the assembly
    links between consecutive azimuths (:func:`_cross_task`)."""
    lines = [ln for col in columns for ln in col]
    pairs = _neighbour_pairs(columns)
    axis = [ln for ln in lines if ln.rho == 0.0]
    out = []
    # (a) connected sets of G in z > 0
    uf = _Union()
    members = {}
    for ln in lines:
        for i, (lo, hi) in enumerate(ln.intervals):
            if hi > 0.0:
                uf.find((ln.key, i))
                members[(ln.key, i)] = (ln, (lo, hi))
    for a, b in pairs:
        for i, (lo1, hi1) in enumerate(a.intervals):
            for j, (lo2, hi2) in enumerate(b.intervals):
                if hi1 > 0 and hi2 > 0 and max(lo1, lo2) <= min(hi1, hi2):
                    uf.union((a.key, i), (b.key, j))
    for a, b in zip(axis[:-1], axis[1:]):
        for i in range(min(len(a.intervals), len(b.intervals))):
            uf.union((a.key, i), (b.key, i))
    out += _collect(solver, "G", uf, members, columns, phis, mult, top_key)
    # (b) assembly modes: curves continued into each other
    uf = _Union()
    members = {}
    for ln in lines:
        for i, c in enumerate(ln.components):
            iv = _clip(solver, c)
            if iv is not None and iv[1] > 0.0:
                uf.find((ln.key, i))
                members[(ln.key, i)] = (ln, iv)
    for ln in lines:
        for tag, k in ln.links:
            if tag in members and (ln.key, k) in members:
                uf.union(tag, (ln.key, k))
    for a, b in zip(axis[:-1], axis[1:]):
        for i in range(min(len(a.components), len(b.components))):
            if (a.key, i) in members and (b.key, i) in members:
                uf.union((a.key, i), (b.key, i))
    for x, y in cross_links:
        if x in members and y in members:
            uf.union(x, y)
    out += _collect(solver, "assembly", uf, members, columns, phis, mult, top_key)
    return out


def _pose_candidates(solver, sense, node, ln, iv):
    """States ``(z, u)`` of the part on the member ``node`` = (line key, index) with ``z``
    inside its interval ``iv``: the probes of the member's curve (assembly sense) or of
    every curve of the line inside the interval (G sense), a curve below ``z = 0`` on a
    mirror domain through its mirror image."""
    if sense == "assembly":
        comps = [ln.components[node[1]]]
    else:
        comps = []
        for c in ln.components:
            ivc = _clip(solver, c)
            if ivc is not None and max(ivc[0], iv[0]) <= min(ivc[1], iv[1]):
                comps.append(c)
    mirror = getattr(solver.mech, "mirror_z", None)
    out = []
    for c in comps:
        flip = solver.z_mirror and c.z_hi <= 0.0 and c.z_lo < 0.0
        for z, u in c.probes:
            if flip:
                if mirror is None:
                    continue
                z, u = -z, np.asarray(mirror(np.asarray(u, float)), float)
            if iv[0] - 1e-12 <= z <= iv[1] + 1e-12:
                out.append((float(z), np.asarray(u, float)))
    return out


def _typical_pose(solver, sense, nodes):
    """A verified configuration of a part near its centroid (see :class:`TypicalPose`).

    The centroid is the volume-weighted mean (weight ``rho * |interval|``) of the members'
    interval midpoints on the fundamental domain; the states of the part on its member
    lines (curve probes, see :func:`_pose_candidates`) are tried in order of their
    distance to it, each polished by Newton at its own height, and the first whose
    polish stays within 1e-6 of it, with a closed-loop residual <= :data:`POSE_TOL` at
    ``G`` inside the member's interval, is returned. Returns ``(pose or None, reason)``.
    """
    P = np.array([[ln.rho * math.cos(ln.phi), ln.rho * math.sin(ln.phi),
                   0.5 * (iv[0] + iv[1])] for _, ln, iv in nodes])
    w = np.array([ln.rho * (iv[1] - iv[0]) for _, ln, iv in nodes])
    w = w if w.sum() > 0 else np.ones(len(nodes))
    centre = (w[:, None] * P).sum(0) / w.sum()
    cands = []
    for node, ln, iv in nodes:
        for z, u in _pose_candidates(solver, sense, node, ln, iv):
            X = np.array([ln.rho * math.cos(ln.phi), ln.rho * math.sin(ln.phi), z])
            cands.append((float(np.linalg.norm(X - centre)), ln, iv, z, u, X))
    if not cands:
        return None, "no state of the part was kept on its lines (no curve probes)"
    cands.sort(key=lambda t: t[0])
    reason = ""
    for dist, ln, iv, z, u, X in cands[:12]:
        try:
            v = solve(solver.mech.problem(vertical(ln.rho, ln.phi)), z, u, tol=1e-12,
                      maxiter=8)
        except NumericalError as e:
            reason = f"Newton polish failed: {e}"
            continue
        d = np.where(solver.periodic, _wrap(v - u), v - u)
        if float(np.max(np.abs(d))) > 1e-6:
            reason = "the Newton polish left the curve's state"
            continue
        v = np.where(solver.periodic, _wrap(v), v)  # the joint angles in [-pi, pi)
        res = float(np.linalg.norm(np.asarray(solver.mech.constraints(list(v), list(X)),
                                              float)))
        if not (res <= POSE_TOL and iv[0] - 1e-12 <= z <= iv[1] + 1e-12):
            reason = f"closed-loop residual {res:.3g} > {POSE_TOL:g}"
            continue
        return TypicalPose(phi=float(ln.phi), rho=float(ln.rho), z=float(z), G=X,
                           state=np.asarray(v, float), residual=res, distance=dist), ""
    return None, reason


def _collect(solver, sense, uf, members, columns, phis, mult, top_key):
    groups = {}
    keyed = {}
    for node, (ln, iv) in members.items():
        groups.setdefault(uf.find(node), []).append((ln, iv))
        keyed.setdefault(uf.find(node), []).append((node, ln, iv))
    parts = []
    for root, nodes in groups.items():
        per_line = {}
        for ln, iv in nodes:
            per_line.setdefault(ln.key, []).append(iv)
        length = {k: sum(hi - lo for lo, hi in _merge(v)) for k, v in per_line.items()}
        inner = []
        for col in columns:
            r = np.array([ln.rho for ln in col])
            f = np.array([length.get(ln.key, 0.0) for ln in col]) * r
            inner.append(_trapezoid(r, f))
        vol = mult * _trapezoid(phis, inner) if len(phis) > 1 else 0.0
        zs = [v for _, iv in nodes for v in iv]
        rs = [ln.rho for ln, _ in nodes]
        upper = any(ln.key == top_key[0] and abs(iv[1] - top_key[1]) < 1e-12
                    for ln, iv in nodes)
        pose, why = _typical_pose(solver, sense, keyed[root])
        if pose is None:
            log.warning("%s part of volume %.4g: no verified typical pose (%s)", sense, vol,
                        why)
        parts.append(Part(sense=sense, volume=float(vol), z_min=float(min(zs)),
                          z_max=float(max(zs)), rho_min=float(min(rs)), rho_max=float(max(rs)),
                          upper=bool(upper), pose=pose, n_lines=len(per_line),
                          members=[(ln.key, iv) for ln, iv in nodes], pose_failure=why))
    parts.sort(key=lambda p: -p.volume)
    return parts


def _trapezoid_rho(lines, max_depth):
    ls = [ln for ln in lines if ln.depth <= max_depth]
    r = np.array([ln.rho for ln in ls])
    f = np.array([ln.length for ln in ls]) * r
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(r)))


def _trapezoid(x, y):
    x, y = np.asarray(x, float), np.asarray(y, float)
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(x)))


def workspace(mech, options: WorkspaceOptions | None = None, *, domain=None,
              callback=None) -> Workspace:
    """The reachable workspace of the mechanism's output point (see the module notes).

    Parameters
    ----------
    mech : models.Mechanism
        A model with the vertical path ``lam = z`` and a known reach
        (:meth:`~models.base.Mechanism.lam_bounds` of ``vertical()``).
    options : WorkspaceOptions, optional
    domain : dict, optional
        ``{"phi_range": (lo, hi), "z_mirror": bool, "multiplicity": int}``: the
        domain to compute on when the model declares no symmetry (or to
        override it).
    callback : callable, optional
        ``callback(lines_done, lines_total_estimate)`` after each azimuth (the estimate
        from the azimuths planned so far; the phi bisection adds azimuths level by level).

    Returns
    -------
    Workspace

    Raises
    ------
    InputError
        If the model declares no symmetry and no ``domain`` is given, or the
        grid is too coarse (fewer than 2 azimuths or a rho step above the reach).
    """
    opts = options if options is not None else WorkspaceOptions()
    if not isinstance(opts, WorkspaceOptions):
        raise InputError(f"`options` must be a WorkspaceOptions, got {type(opts).__name__}")
    t0, c0 = time.perf_counter(), time.process_time()
    phi_range, z_mirror, mult, z_top, window = _setup(mech, opts, domain)
    rb = mech.lam_bounds(_radial_probe())
    rho_bound = float(rb[1]) if rb is not None else 2.0 * z_top
    width = phi_range[1] - phi_range[0]
    n_phi = max(1, int(math.ceil(width / opts.dphi - 1e-9)))
    n_phi += n_phi % 2  # even: the coarse level (every second azimuth) ends on the sector's end
    if opts.dphi > width:
        raise InputError(f"`dphi` = {opts.dphi!r} is wider than the azimuth sector "
                         f"{width!r}: the grid resolves nothing")
    phis = np.linspace(phi_range[0], phi_range[1], n_phi + 1)
    rhos = np.linspace(0.0, rho_bound, opts.n_rho + 1)
    solver = _LineSolver(mech, opts, z_mirror, z_top, window)
    timings = {"workers": opts.workers,
               "setup": {"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0}}
    t1, c1 = time.perf_counter(), time.process_time()
    axis = solver.line(float(phis[0]), 0.0, keep_samples=True)
    solver.prime()
    timings["axis"] = {"wall": time.perf_counter() - t1, "cpu": time.process_time() - c1}
    t1, c1 = time.perf_counter(), time.process_time()
    with _Runner(solver, opts.workers) as runner:
        columns, cross, stats = _azimuths(runner, solver, opts, phis, rhos, axis, callback)
        timings["pool_start"] = {"wall": runner.start_seconds}
    timings["pool"] = {"wall": time.perf_counter() - t1, "cpu": time.process_time() - c1}
    for kind in ("columns", "cross"):
        spans = [sp for k, sp in stats if k == kind]
        timings[kind] = {"jobs": len(spans), "busy": sum(e - b for b, e, _ in spans),
                         "cpu": sum(c for _, _, c in spans),
                         "span": (max(e for _, e, _ in spans) - min(b for b, _, _ in spans))
                         if spans else 0.0}
    t_first = min((sp[0] for _, sp in stats), default=0.0)
    timings["jobs"] = [(k, b - t_first, e - t_first, c) for k, (b, e, c) in stats]
    t1, c1 = time.perf_counter(), time.process_time()
    for col in columns:
        for ln in col:
            for c in ln.components:
                if ln.depth > 0:
                    c.samples = None
    phis = np.array([c[0].phi for c in columns])
    lines = [ln for col in columns for ln in col]
    max_depth = max(ln.depth for ln in lines)
    inner = [_trapezoid_rho(col, max_depth) for col in columns]
    V = mult * _trapezoid(phis, inner)
    # the coarse level: every second uniform azimuth, the azimuths of the phi bisection
    # but its last level, the rho nodes but the last bisection level
    max_pd = max(c[0].phi_depth for c in columns)
    uniform_index = {float(p): i for i, p in enumerate(np.linspace(phi_range[0], phi_range[1],
                                                                   n_phi + 1))}
    coarse = [c for c in columns
              if (c[0].phi_depth == 0 and uniform_index[c[0].phi] % 2 == 0)
              or 0 < c[0].phi_depth < max_pd]
    inner_c = [_trapezoid_rho(col, max(max_depth - 1, 0)) for col in coarse]
    phis_c = np.array([c[0].phi for c in coarse])
    Vc = mult * _trapezoid(phis_c, inner_c)
    nonempty = [ln for ln in lines if ln.intervals]
    empty = not nonempty
    if empty:
        zmax, zat, rmax, rat, rbr = 0.0, (math.nan, math.nan), 0.0, (math.nan, math.nan), \
            (math.nan, math.nan)
    else:
        top = max(nonempty, key=lambda ln: ln.intervals[-1][1])
        zmax, zat = top.intervals[-1][1], (top.phi, top.rho)
        far = max(nonempty, key=lambda ln: ln.rho)
        rmax = far.rho
        rat = (far.phi, 0.5 * sum(far.intervals[-1]))
        col = next(c for c in columns if c[0].phi == far.phi)
        after = [ln.rho for ln in col if ln.rho > far.rho]
        rbr = (far.rho, min(after) if after else math.inf)
    parts = [] if empty else _parts(solver, columns, phis, mult, (zat, zmax), cross)
    timings["parts"] = {"wall": time.perf_counter() - t1, "cpu": time.process_time() - c1}
    ws = Workspace(volume=V, volume_error=abs(V - Vc), volume_coarse=Vc, z_max=zmax,
                   z_max_at=zat, rho_max=rmax, rho_max_at=rat, rho_max_bracket=rbr,
                   lines=lines, phis=phis, parts=parts, multiplicity=mult,
                   seconds=0.0, empty=empty, options=opts, timings=timings)
    ws.seconds = time.perf_counter() - t0
    return ws


# --- the azimuths on a process pool -----------------------------------------------------
_WORKER_SOLVER = None


def _init_worker(solver):
    """Pool initializer: the line solver (mechanism, options, traced templates) is
    shipped once per worker process, not with every job."""
    global _WORKER_SOLVER
    _WORKER_SOLVER = solver


def _run_job(solver, task):
    """``task = (kind, args)``: ``("column", (phi, rhos, axis))`` (:func:`_column`) or
    ``("cross", (ca, cb))`` (:func:`_cross_task`). Returns ``(result, (start, end,
    cpu))``: wall clock (``time.time()``, comparable between processes) and CPU seconds."""
    kind, args = task
    t0, c0 = time.time(), time.process_time()
    out = (_column if kind == "column" else _cross_task)((solver,) + tuple(args))
    return out, (t0, time.time(), time.process_time() - c0)


def _pool_job(task):
    return _run_job(_WORKER_SOLVER, task)


class _Runner:
    """Runs jobs in this process (``workers = 1``, at submission) or on a process pool
    whose workers hold the solver (:func:`_init_worker`); ``wait(handles)`` returns
    ``[(handle, result, span), ...]`` of the jobs finished among ``handles``."""

    def __init__(self, solver, workers):
        self.solver = solver
        self.workers = workers
        self.ex = None
        self.done = {}
        self.n = 0
        self.start_seconds = 0.0

    def __enter__(self):
        if self.workers > 1:
            t = time.perf_counter()
            self.ex = ProcessPoolExecutor(max_workers=self.workers, initializer=_init_worker,
                                          initargs=(self.solver,))
            self.start_seconds = time.perf_counter() - t
        return self

    def __exit__(self, *exc):
        if self.ex is not None:
            self.ex.shutdown(cancel_futures=exc[0] is not None)
        return False

    def submit(self, kind, args):
        self.n += 1
        if self.ex is None:
            self.done[self.n] = _run_job(self.solver, (kind, args))
            return self.n
        t = time.perf_counter()
        fut = self.ex.submit(_pool_job, (kind, args))
        if self.n == 1:  # the first submission starts the worker processes
            self.start_seconds += time.perf_counter() - t
        self.done[self.n] = fut
        return self.n

    def wait(self, handles):
        if self.ex is not None:
            futs = {self.done[h]: h for h in handles}
            finished, _ = wait(list(futs), return_when=FIRST_COMPLETED)
            out = [(futs[f],) + tuple(f.result()) for f in finished]
        else:
            out = [(h,) + tuple(self.done[h]) for h in handles]
        for h, *_ in out:
            del self.done[h]
        return sorted(out, key=lambda t: t[0])


def _azimuths(runner, solver, opts, phis, rhos, axis, callback):
    """Every azimuth's column (the uniform ones, then the phi bisection level by level)
    and the assembly links between consecutive azimuths, as jobs of ``runner``.

    A pair of consecutive azimuths is final when no azimuth can come between them (the
    last phi level, or no bisection): its cross-link job is submitted as soon as both
    columns are done, so the links overlap the remaining columns on a pool. The result
    does not depend on the order in which jobs finish: columns are sorted by azimuth,
    links concatenated in the order of the pairs.

    Returns ``(columns, cross_links, stats)``, ``stats``: ``(kind, span)`` of every job
    in the order they finished.
    """
    columns = {}
    stats = []
    cross_of = {}          # (phi_a, phi_b) -> handle or list of links
    planned = []
    level, new = 0, [float(p) for p in phis]

    def submit_ready(final_phis):
        for pa, pb in zip(final_phis[:-1], final_phis[1:]):
            if (pa, pb) not in cross_of and pa in columns and pb in columns:
                cross_of[(pa, pb)] = runner.submit("cross", (columns[pa], columns[pb]))

    while True:
        last = level == opts.phi_levels
        pending = {runner.submit("column", (phi, rhos, axis)): phi for phi in new}
        planned += new
        final = sorted(planned) if last else None
        while pending:
            for h, col, span in runner.wait(list(pending)):
                for ln in col:
                    ln.phi_depth = level
                columns[pending.pop(h)] = col
                stats.append(("columns", span))
                if callback is not None:
                    done = sum(len(c) for c in columns.values())
                    callback(done, int(round(done * len(planned) / len(columns))))
                if last:
                    submit_ready(final)
        if last:
            break
        order = sorted(columns)
        new = [0.5 * (a + b) for a, b in zip(order[:-1], order[1:])
               if _columns_differ(columns[a], columns[b])]
        if not new:
            break
        level += 1
    order = sorted(columns)
    submit_ready(order)
    pairs = list(zip(order[:-1], order[1:]))
    handles = {cross_of[p]: p for p in pairs}
    links = {}
    while handles:
        for h, lk, span in runner.wait(list(handles)):
            links[handles.pop(h)] = lk
            stats.append(("cross", span))
    cross = [x for p in pairs for x in links[p]]
    return [columns[p] for p in order], cross, stats


def _radial_probe():
    from ..models.paths import radial

    return radial(0.0, 0.0)
