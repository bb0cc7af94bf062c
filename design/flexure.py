r"""Flexure sizing: hinge stiffnesses by a convex program, hinge dimensions by a geometric one.

Model (rigid-body replacement)
------------------------------
Every joint ``theta_j`` of the mechanism (the named joint variables ``u``; for
the 3-US the six rotations ``t1i, t2i`` of the universal joints) is a compliant
hinge acting as a linear torsion spring of stiffness ``k_j`` about its neutral
(as-fabricated) angle ``theta_j0``; the links are rigid. Along a stroke
``lam in [lo, hi]`` of a branch, through the working point ``lam_w``, the
elastic energy is

.. math::

    E(\lambda) = \tfrac12 \sum_j k_j\, (\theta_j(\lambda) - \theta_{j0})^2 ,

with ``theta_j0 = theta_j(lam_w)`` unless given. The joint angles and their
derivatives come from the branch's Taylor segments (``dtheta/dlam =
theta_s / lam_s`` and ``d2theta/dlam2 = (theta_ss - theta_lam lam_ss) /
lam_s^2`` from the derivatives of the segment polynomials in the
pseudo-arc-length ``s``).

*Actuation effort* (``effort="actuators"``, the default). With the actuated
joints ``a`` (an :class:`design.Actuation`) holding the mechanism
quasi-statically at the configuration ``u(lam)`` and no external load, virtual
work over every motion of the ``m``-dof mechanism gives ``tau_a . dtheta_a =
dE``. The constraint Jacobians ``R_p dp + R_a da + R_X dX = 0`` (by automatic
differentiation, :class:`design.ConstraintJacobians`) give every joint's motion
per actuator motion, ``du = G da`` with ``G`` (n x m) the identity on the rows
of ``a`` and ``-[R_p R_X]^{-1} R_a`` (its ``p`` block) on the passive rows, so

.. math::

    \tau_a(\lambda) = G(\lambda)^T \operatorname{diag}(k)\,
                      (\theta(\lambda) - \theta_0) ,\qquad
    \tau_{a,i} = \sum_j k_j\, (\theta_j - \theta_{j0})\, G_{ji},

linear in ``k`` (``G`` exists where ``[R_p R_X]`` is regular: a stroke that
contains a parallel singularity of the actuation is refused). Along the path
``du/dlam = G dtheta_a/dlam``, hence ``tau_a . dtheta_a/dlam = dE/dlam``: the
power balance, checked by the tests. With one actuator and a 1-dof motion this
is the brief's ``dE/dtheta_a = sum_j k_j (theta_j - theta_j0) dtheta_j /
dtheta_a``. ``effort="path"`` instead uses the generalised force in the path
coordinate, ``F(lam) = dE/dlam = sum_j k_j (theta_j - theta_j0)
dtheta_j/dlam`` (the force of an actuator driving the output along the path;
independent of the actuation choice).

*Output stiffness* at the working point: the stiffness felt by the output moved
along the path, with the actuators free (back-drivable),

.. math::

    K_\text{out} = \frac{d^2E}{d\lambda^2}(\lambda_w) =
       \sum_j k_j \left[\theta_j'^2 + (\theta_j - \theta_{j0})\,\theta_j''\right],

linear in ``k`` (``= sum_j k_j theta_j'^2`` when ``theta_0`` is the working
configuration). With the actuators locked the rigid-body model has no mobility
left and its output stiffness is infinite (away from parallel singularities),
so that stiffness is not a design requirement of this model.
``stiffness="output"`` requires instead the stiffness in every direction of
the output, ``lambda_min(H^T diag(k) H) >= K_min`` with ``H = du/dX =
-R_u^{-1} R_X`` (every joint free; at the working configuration, where the
term in ``theta - theta_0`` vanishes): a linear matrix inequality in ``k``
(the program becomes an SDP, solved by CLARABEL); ``d2E/dlam2 = dX^T (H^T
diag(k) H) dX`` is its value along the path.

Convex program: minimise the peak effort ``max over samples (and actuators)
|tau|`` subject to ``K_out >= K_min`` and ``k_lo(j) <= k_j <= k_hi(j)`` (an LP;
``effort_norm="2"`` takes the Euclidean norm of ``tau_a`` per sample, an SOCP),
solved by cvxpy with CLARABEL or HiGHS. Among the optimal ``k`` the softest
(smallest ``sum k_j / k_hi(j)``, peak effort within ``1e-7`` relative of the
optimum) is returned, which makes the answer unique where joints take no part
in either requirement (e.g. a joint that does not move on the stroke).

Hinge models
------------
``delta_j = max over the stroke |theta_j - theta_j0|`` is the largest
deflection of hinge ``j`` from its neutral angle (sampled on 401 points of the
stroke and at the LP samples; under 1e-10 rad it is 0, a joint that does not
rotate); the hinge's *rotation range* ``max - min`` is reported too.

* Leaf (blade) hinge of length ``l``, width ``w``, thickness ``t``
  (Euler-Bernoulli beam in pure bending, e.g. L. L. Howell, *Compliant
  Mechanisms*, Wiley 2001): ``k = E w t^3 / (12 l)``, surface stress ``sigma = E t delta /
  (2 l)``; ``sigma <= sigma_allow`` is ``t <= 2 l sigma_allow / (E delta)``.
* Right-circular notch hinge of notch radius ``r``, neck thickness ``t``, width
  ``w``: the simplified Paros-Weisbord stiffness (J. M. Paros and L. Weisbord,
  "How to design flexure hinges", *Machine Design* 37, 151-156, 1965; their
  simplified form for ``t << r``, as also given by S. T. Smith, *Flexures:
  Elements of Elastic Mechanisms*, Gordon and Breach 2000) ``k = 2 E w t^(5/2) /
  (9 pi r^(1/2))``; the peak stress is taken (derived here) as the beam stress
  at the neck, ``sigma = K_t 6 M / (w t^2)`` with ``M = k delta``: ``sigma =
  K_t (4 / (3 pi)) E delta (t / r)^(1/2)`` (``K_t`` = ``stress_concentration``,
  default 1). The model is used where ``t <= notch_ratio * r`` (default 0.2).

Both stiffnesses and both stresses are monomials in the dimensions: the
realisable stiffnesses of a hinge under the size and stress limits form an
interval ``[k_lo(j), k_hi(j)]`` (closed forms below), the LP's bounds; each
``k_j`` is then realised by a geometric program (cvxpy, ``gp=True``): the
hinge's stiffness equal to ``k_j``, the stress under ``sigma_allow`` for its
deflection, the size limits, minimising the hinge's length (``l``, or ``2 r``;
``hinge_objective="length"``, ties broken towards the narrowest hinge) or its
stress ratio (``"stress"``: the largest margin).

Closed forms of the bounds (leaf): ``k_hi = E w_max t^3 / (12 l)`` at ``l =
clip(t_max E delta / (2 sigma_allow), l_min, l_max)``, ``t = min(t_max, 2 l
sigma_allow / (E delta))``; ``k_lo = E w_min t_min^3 / (12 l_max)``; the hinge
cannot be made when ``t_min > 2 l_max sigma_allow / (E delta)``. Notch, with
``rho = min(notch_ratio, (3 pi sigma_allow / (4 K_t E delta))^2)`` the largest
``t / r``: ``k_hi`` at ``w_max``, ``t = min(t_max, rho r_max)``, ``r = max(r_min,
t / rho)``; ``k_lo`` at ``w_min, t_min, r_max``; not realisable when ``t_min >
rho r_max``. A hinge that does not deflect (``delta = 0``, e.g. a joint of a
self-motion that stays constant) has no stress limit: its bounds come from the
size limits only.

Units are the caller's consistent system: with lengths in mm and forces in N,
``E`` and ``sigma_allow`` are in MPa (N/mm^2), ``k`` in N mm/rad, the actuator
efforts in N mm (N for ``effort="path"`` on a path in mm) and ``K_min`` in
N/mm (energy per path unit squared). The defaults are a Ti-6Al-4V part (E =
114 GPa, sigma_allow = 400 MPa, about 45 % of its yield stress) of a few mm.

Notes
-----
The peak effort is taken over the samples (``samples`` equally spaced values of
``lam`` on the stroke, the working point added): between samples it can be
slightly larger. Only the named joint variables are springs; joints without a
variable (the 3-US's spherical joints at the platform) are ideal. The model is
linear (small strains, the springs' rest angles fixed, no link compliance).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, fields

import numpy as np

from ..errors import InputError, InputTypeError, NumericalError
from .actuation import Actuation, actuation_choices

__all__ = ["FlexureOptions", "FlexureResult", "InfeasibleDesignError", "size_flexures",
           "plot_flexure", "hinge_stiffness", "hinge_stress", "hinge_bounds", "stroke_data",
           "StrokeData"]

log = logging.getLogger(__name__)

_HINGES = ("leaf", "notch")
_EFFORTS = ("actuators", "path")
_STIFFNESS = ("path", "output")
_NORMS = ("max", "2")
_SOLVERS = ("CLARABEL", "HIGHS")
_OBJECTIVES = ("length", "stress")
_DENSE = 401          # samples of the stroke for the hinges' deflections
_SOFT_RTOL = 1e-7     # relative slack on the optimal peak in the second (softest) stage
_BIND_RTOL = 1e-6     # relative slack under which a constraint is reported binding
_PARALLEL_RATIO = 1e-8  # normalised det [R_p R_X] under which the effort is unbounded
_ZERO_ROTATION = 1e-10  # rad: a hinge deflecting less does not rotate (no stress limit)


class InfeasibleDesignError(InputError):
    """The flexure requirements cannot all be met; the message names the binding one.

    Attributes
    ----------
    requirement : str
        ``"output stiffness"`` or ``"hinge <joint>"``.
    reachable : float or None
        The best value of that requirement that can be reached (e.g. the largest
        output stiffness with every hinge at its upper bound).
    """

    def __init__(self, message, requirement="", reachable=None):
        super().__init__(message)
        self.requirement = requirement
        self.reachable = reachable

    def __reduce__(self):
        return (type(self), (str(self), self.requirement, self.reachable))


def _positive(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise InputTypeError(f"`{name}` must be a number, got {v!r}")
    v = float(v)
    if not (math.isfinite(v) and v > 0):
        raise InputError(f"`{name}` must be a finite number > 0, got {v!r}")
    return v


@dataclass(frozen=True)
class FlexureOptions:
    """Options of :func:`size_flexures`, validated at construction.

    Attributes
    ----------
    stroke : (float, float)
        The stroke ``[lo, hi]`` in the path parameter (required; ``lo < hi``).
    work : float, optional
        Working point inside the stroke (default: its midpoint).
    K_min : float
        Required output stiffness ``d2E/dlam2`` at the working point, >= 0.
    E, sigma_allow : float
        Young's modulus and allowable stress of the material (> 0).
    hinge : {"leaf", "notch"}
        Hinge model (see the module notes).
    t_min, t_max, l_min, l_max, w_min, w_max, r_min, r_max : float
        Size limits: thickness, leaf length, width, notch radius (0 < min <= max).
    notch_ratio : float
        Largest ``t / r`` of a notch hinge (the simplified Paros-Weisbord formula
        needs ``t << r``), in (0, 1].
    stress_concentration : float
        ``K_t`` of the notch stress (>= 1).
    samples : int
        Samples of the stroke for the effort (>= 3; the working point is added).
    effort : {"actuators", "path"}
        Actuator torques holding the springs, or the generalised force along the path.
    effort_norm : {"max", "2"}
        Peak over the actuators of ``|tau_i|`` (LP) or ``||tau||_2`` (SOCP) per sample.
    theta0 : tuple of float, optional
        Neutral angles of the hinges (default: the working configuration).
    solver : {"CLARABEL", "HIGHS"}
        Solver of the stiffness program (HIGHS: LP only).
    hinge_objective : {"length", "stress"}
        Objective of the dimension program.
    stiffness : {"path", "output"}
        The stiffness requirement: ``d2E/dlam2`` along the path (an LP), or the
        smallest eigenvalue of the ``m x m`` output stiffness matrix ``H^T diag(k) H``
        (``H = du/dX`` with every joint free: all directions of the output; a linear
        matrix inequality, an SDP for CLARABEL; needs ``theta0`` = the working
        configuration).
    """

    stroke: tuple | None = None
    work: float | None = None
    K_min: float = 1.0
    E: float = 114e3
    sigma_allow: float = 400.0
    hinge: str = "leaf"
    t_min: float = 0.05
    t_max: float = 1.0
    l_min: float = 0.5
    l_max: float = 10.0
    w_min: float = 1.0
    w_max: float = 5.0
    r_min: float = 0.5
    r_max: float = 5.0
    notch_ratio: float = 0.2
    stress_concentration: float = 1.0
    samples: int = 41
    effort: str = "actuators"
    effort_norm: str = "max"
    theta0: tuple | None = None
    solver: str = "CLARABEL"
    hinge_objective: str = "length"
    stiffness: str = "path"

    def __post_init__(self):
        if self.stroke is None:
            raise InputError("`stroke` must be given as (lo, hi) in the path parameter, got None")
        try:
            lo, hi = (float(x) for x in self.stroke)
        except (TypeError, ValueError):
            raise InputError(f"`stroke` must be (lo, hi), two numbers, got {self.stroke!r}") \
                from None
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise InputError(f"`stroke` must be finite (lo, hi) with lo < hi, got {self.stroke!r}")
        object.__setattr__(self, "stroke", (lo, hi))
        if self.work is not None:
            w = self.work
            if isinstance(w, bool) or not isinstance(w, (int, float, np.integer, np.floating)) \
                    or not math.isfinite(float(w)):
                raise InputError(f"`work` must be a finite number, got {w!r}")
            if not lo <= float(w) <= hi:
                raise InputError(f"`work` must lie inside the stroke [{lo:g}, {hi:g}], got {w!r}")
            object.__setattr__(self, "work", float(w))
        k = self.K_min
        if isinstance(k, bool) or not isinstance(k, (int, float, np.integer, np.floating)) or \
                not (math.isfinite(float(k)) and float(k) >= 0):
            raise InputError(f"`K_min` must be a finite number >= 0, got {k!r}")
        object.__setattr__(self, "K_min", float(k))
        for name in ("E", "sigma_allow", "t_min", "t_max", "l_min", "l_max", "w_min", "w_max",
                     "r_min", "r_max", "notch_ratio", "stress_concentration"):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        for a, b in (("t_min", "t_max"), ("l_min", "l_max"), ("w_min", "w_max"),
                     ("r_min", "r_max")):
            if getattr(self, a) > getattr(self, b):
                raise InputError(f"`{a}` must be <= `{b}`, got {a} = {getattr(self, a):g} > "
                                 f"{b} = {getattr(self, b):g}")
        if self.notch_ratio > 1.0:
            raise InputError(f"`notch_ratio` must be in (0, 1], got {self.notch_ratio:g}")
        if self.hinge == "notch" and self.t_min > self.notch_ratio * self.r_max:
            raise InputError(f"no notch hinge fits the size limits: `t_min` = {self.t_min:g} "
                             f"must be <= `notch_ratio` * `r_max` = "
                             f"{self.notch_ratio * self.r_max:g}")
        if self.stress_concentration < 1.0:
            raise InputError(f"`stress_concentration` must be >= 1, got "
                             f"{self.stress_concentration:g}")
        n = self.samples
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 3 <= n <= 100000:
            raise InputError(f"`samples` must be an integer in [3, 100000], got {n!r}")
        object.__setattr__(self, "samples", int(n))
        for name, allowed in (("hinge", _HINGES), ("effort", _EFFORTS),
                              ("effort_norm", _NORMS), ("solver", _SOLVERS),
                              ("hinge_objective", _OBJECTIVES), ("stiffness", _STIFFNESS)):
            v = getattr(self, name)
            if v not in allowed:
                raise InputError(f"`{name}` must be one of {', '.join(map(repr, allowed))}, "
                                 f"got {v!r}")
        if self.solver == "HIGHS" and self.effort_norm == "2":
            raise InputError("`solver` 'HIGHS' solves LPs only: `effort_norm` '2' (an SOCP) "
                             "needs 'CLARABEL'")
        if self.solver == "HIGHS" and self.stiffness == "output":
            raise InputError("`solver` 'HIGHS' solves LPs only: `stiffness` 'output' (a "
                             "matrix inequality) needs 'CLARABEL'")
        if self.stiffness == "output" and self.theta0 is not None:
            raise InputError("`stiffness` 'output' is the stiffness matrix at the working "
                             "configuration: `theta0` must be None (the working pose), got "
                             f"{self.theta0!r}")
        if self.theta0 is not None:
            try:
                th = tuple(float(x) for x in self.theta0)
            except (TypeError, ValueError):
                raise InputError(f"`theta0` must be a sequence of numbers, got "
                                 f"{self.theta0!r}") from None
            if not all(math.isfinite(x) for x in th):
                raise InputError(f"`theta0` must be finite, got {self.theta0!r}")
            object.__setattr__(self, "theta0", th)

    @classmethod
    def from_dict(cls, d, where: str = "flexure") -> "FlexureOptions":
        """Options from a mapping (e.g. a study's ``[flexure]`` table); an unknown key or a
        bad value raises an :class:`InputError` naming ``where.key``."""
        if not isinstance(d, dict):
            raise InputTypeError(f"`{where}` must be a table (mapping), got {type(d).__name__}")
        allowed = [f.name for f in fields(cls)]
        unknown = sorted(k for k in d if k not in allowed)
        if unknown:
            raise InputError(f"unknown key `{where}.{unknown[0]}`; the allowed keys are "
                             f"{', '.join(allowed)}")
        try:
            return cls(**d)
        except (InputError, InputTypeError) as exc:
            raise type(exc)(f"`{where}`: {exc}") from None

    def to_dict(self) -> dict:
        """The options as a JSON-safe mapping (``from_dict(to_dict())`` round-trips)."""
        return {f.name: (list(getattr(self, f.name)) if isinstance(getattr(self, f.name), tuple)
                         else getattr(self, f.name)) for f in fields(self)}

    @property
    def work_point(self) -> float:
        """The working point (``work``, or the stroke's midpoint)."""
        return self.work if self.work is not None else 0.5 * (self.stroke[0] + self.stroke[1])


# --- hinge models -------------------------------------------------------------------------
def hinge_stiffness(hinge: str, E: float, dims: dict) -> float:
    """Rotational stiffness of a hinge from its dimensions (closed form).

    ``"leaf"``: ``E w t^3 / (12 l)``; ``"notch"``: ``2 E w t^(5/2) / (9 pi r^(1/2))``
    (simplified Paros-Weisbord). ``dims`` has ``t, l, w`` or ``t, r, w``.
    """
    if hinge == "leaf":
        return E * dims["w"] * dims["t"] ** 3 / (12.0 * dims["l"])
    if hinge == "notch":
        return 2.0 * E * dims["w"] * dims["t"] ** 2.5 / (9.0 * math.pi * math.sqrt(dims["r"]))
    raise InputError(f"`hinge` must be one of {', '.join(map(repr, _HINGES))}, got {hinge!r}")


def hinge_stress(hinge: str, E: float, dims: dict, delta: float, K_t: float = 1.0) -> float:
    """Peak bending stress of a hinge deflected by ``delta`` (rad, closed form).

    ``"leaf"``: ``E t delta / (2 l)``; ``"notch"``: ``K_t (4 / (3 pi)) E delta (t/r)^(1/2)``.
    """
    if hinge == "leaf":
        return E * dims["t"] * abs(delta) / (2.0 * dims["l"])
    if hinge == "notch":
        return K_t * 4.0 / (3.0 * math.pi) * E * abs(delta) * math.sqrt(dims["t"] / dims["r"])
    raise InputError(f"`hinge` must be one of {', '.join(map(repr, _HINGES))}, got {hinge!r}")


def hinge_bounds(options: FlexureOptions, delta: float):
    """``(k_lo, k_hi, dims_lo, dims_hi)``: the realisable stiffnesses of a hinge deflected by
    ``delta`` under the options' size and stress limits (closed forms, module notes), or
    ``None`` when no hinge within the size limits survives the deflection."""
    o = options
    delta = abs(float(delta))
    if o.hinge == "leaf":
        # t <= 2 l sigma / (E delta): the stress limit on the thickness
        if delta > 0 and o.t_min > 2.0 * o.l_max * o.sigma_allow / (o.E * delta):
            return None
        lc = o.t_max * o.E * delta / (2.0 * o.sigma_allow)
        l_hi = min(max(lc, o.l_min), o.l_max)
        t_hi = o.t_max if delta == 0 else min(o.t_max, 2.0 * l_hi * o.sigma_allow / (o.E * delta))
        hi = {"t": t_hi, "l": l_hi, "w": o.w_max}
        lo = {"t": o.t_min, "l": o.l_max, "w": o.w_min}
    else:
        rho = o.notch_ratio
        if delta > 0:
            rho = min(rho, (3.0 * math.pi * o.sigma_allow /
                            (4.0 * o.stress_concentration * o.E * delta)) ** 2)
        if o.t_min > rho * o.r_max:
            return None
        t_hi = min(o.t_max, rho * o.r_max)
        hi = {"t": t_hi, "r": max(o.r_min, t_hi / rho), "w": o.w_max}
        lo = {"t": o.t_min, "r": o.r_max, "w": o.w_min}
    return hinge_stiffness(o.hinge, o.E, lo), hinge_stiffness(o.hinge, o.E, hi), lo, hi


def _hinge_limit_message(options, joint, delta):
    o = options
    if o.hinge == "leaf":
        need = o.t_min * o.E * delta / (2.0 * o.sigma_allow)
        return (f"hinge {joint} cannot deflect {delta:.6g} rad within sigma_allow = "
                f"{o.sigma_allow:g}: a leaf of the thinnest allowed t_min = {o.t_min:g} needs "
                f"l >= {need:.6g}, above l_max = {o.l_max:g}")
    rho = (3.0 * math.pi * o.sigma_allow / (4.0 * o.stress_concentration * o.E * delta)) ** 2
    return (f"hinge {joint} cannot deflect {delta:.6g} rad within sigma_allow = "
            f"{o.sigma_allow:g}: a notch of the thinnest allowed t_min = {o.t_min:g} needs "
            f"r >= {o.t_min / min(rho, o.notch_ratio):.6g}, above r_max = {o.r_max:g}")


def _realise(options, k, delta):
    """Hinge dimensions of stiffness ``k`` for a deflection ``delta`` (a geometric program)."""
    import cvxpy as cp

    o = options
    t = cp.Variable(pos=True, name="t")
    w = cp.Variable(pos=True, name="w")
    if o.hinge == "leaf":
        x = cp.Variable(pos=True, name="l")
        k_expr = (o.E / 12.0) * w * t ** 3 * x ** -1
        s_expr = (o.E * delta / 2.0) * t * x ** -1
        bounds = [x >= o.l_min, x <= o.l_max]
        length = x
    else:
        x = cp.Variable(pos=True, name="r")
        k_expr = (2.0 * o.E / (9.0 * math.pi)) * w * t ** 2.5 * x ** -0.5
        s_expr = (o.stress_concentration * 4.0 * o.E * delta / (3.0 * math.pi)) * \
            t ** 0.5 * x ** -0.5
        bounds = [x >= o.r_min, x <= o.r_max, t <= o.notch_ratio * x]
        length = 2.0 * x
    cons = [k_expr == k, t >= o.t_min, t <= o.t_max, w >= o.w_min, w <= o.w_max, *bounds]
    if delta > 0:
        cons.append(s_expr <= o.sigma_allow)
    x_ref = o.l_max if o.hinge == "leaf" else o.r_max
    if o.hinge_objective == "length":
        obj = x / x_ref + 1e-3 * w / o.w_max
    else:
        obj = (s_expr / o.sigma_allow if delta > 0 else t ** -1 * o.t_min) + 1e-3 * x / x_ref
    prob = cp.Problem(cp.Minimize(obj), cons)
    if not prob.is_dgp():
        raise NumericalError("the hinge dimension program is not a geometric program (DGP)")
    try:
        prob.solve(gp=True, solver=cp.CLARABEL)
    except cp.error.SolverError as exc:
        raise NumericalError(f"CLARABEL failed on the hinge dimension program for k = "
                             f"{k:.6g}: {exc}") from exc
    if prob.status not in ("optimal", "optimal_inaccurate"):
        raise NumericalError(f"the hinge dimension program ended {prob.status!r} for k = {k:.6g}")
    dims = {"t": float(t.value), "w": float(w.value),
            ("l" if o.hinge == "leaf" else "r"): float(x.value)}
    dims["length"] = float(length.value)
    return dims, prob.status


# --- sampling the stroke --------------------------------------------------------------------
@dataclass
class StrokeData:
    """The sampled kinematics of a stroke (the data of the convex program).

    Attributes
    ----------
    joints : tuple of str
    lam : ndarray (N,)
        Samples of the path parameter (increasing; the working point included).
    i_work : int
        Index of the working point in ``lam``.
    theta : ndarray (N, n)
        Joint angles at the samples.
    dtheta : ndarray (N, n)
        ``dtheta/dlam`` at the samples.
    d2theta_work : ndarray (n,)
        ``d2theta/dlam2`` at the working point.
    G : ndarray (N, n, m) or None
        ``du/dtheta_a`` (every joint's motion per actuator motion), for
        ``effort="actuators"``.
    actuated : tuple of int
        Indices of the actuated joints.
    s : ndarray (N,)
        Pseudo-arc-lengths of the samples on the branch.
    dense_lam, dense_theta : ndarray
        401 samples of the stroke (for the hinges' deflections).
    lam_name : str
        Name of the path parameter.
    dense_dtheta, dense_G : ndarray
        ``dtheta/dlam`` and ``G`` at the 401 samples (the effort between the samples).
    H : ndarray (n, m) or None
        ``du/dX`` at the working point with every joint free (``-R_u^{-1} R_X``), for
        ``stiffness="output"``.
    dX : ndarray (m,) or None
        ``dX/dlam`` of the path at the working point (with ``H``).
    """

    joints: tuple
    lam: np.ndarray
    i_work: int
    theta: np.ndarray
    dtheta: np.ndarray
    d2theta_work: np.ndarray
    G: np.ndarray | None
    actuated: tuple
    s: np.ndarray
    dense_lam: np.ndarray
    dense_theta: np.ndarray
    lam_name: str = "lam"
    dense_dtheta: np.ndarray | None = None
    dense_G: np.ndarray | None = None
    H: np.ndarray | None = None
    dX: np.ndarray | None = None


class _Curve:
    """A branch seen in the base unknowns ``(u, lam)``: a regular :class:`continuation.Branch`,
    or a :class:`continuation.DiagramBranch` (a curve of singular points traced on an
    augmented system included, through its ``columns``)."""

    def __init__(self, branch):
        from ..continuation import Branch, DiagramBranch

        if isinstance(branch, DiagramBranch):
            self.br, self.cols = branch.branch, branch.columns
        elif isinstance(branch, Branch):
            self.br, self.cols = branch, None
        else:
            raise InputTypeError(f"`branch` must be a continuation.Branch or DiagramBranch, "
                                 f"got {type(branch).__name__}")
        if not self.br.segments:
            raise InputError("`branch` has no segments")
        self.length = float(self.br.length)
        self.names = self.br.names if self.cols is None else \
            tuple(self.br.names[c] for c in self.cols)

    def __call__(self, s):
        U = self.br(s)
        return U if self.cols is None else U[..., self.cols]

    def deriv(self, s, order):
        """``d^order U / ds^order`` (base unknowns) at the arc-lengths ``s``, (k, n + 1)."""
        br = self.br
        s = np.atleast_1d(np.asarray(s, dtype=float))
        idx = br._locate_s(s)
        out = np.empty((s.size, br.n + 1))
        for i in np.unique(idx):
            sel = idx == i
            seg = br.segments[i]
            out[sel] = seg.derivative(s[sel] - seg.s0, order)
        return out if self.cols is None else out[:, self.cols]

    def pieces(self, k=12):
        """Arc-length intervals between the folds (sign changes of ``dlam/ds``)."""
        from scipy.optimize import brentq

        x = 0.5 * (1 - np.cos(np.pi * np.arange(k) / (k - 1)))
        s = np.unique(np.concatenate([seg.s0 + seg.a_max * x for seg in self.br.segments]))
        s = s[(s >= 0) & (s <= self.length)]
        d = self.deriv(s, 1)[:, -1]
        cuts = [0.0]
        for i in range(s.size - 1):
            if d[i] * d[i + 1] < 0:
                cuts.append(float(brentq(lambda y: float(self.deriv(y, 1)[0, -1]), s[i],
                                         s[i + 1], xtol=1e-14)))
        cuts.append(self.length)
        return [(a, b) for a, b in zip(cuts[:-1], cuts[1:]) if b > a]

    def s_at(self, lam, a, b):
        """Arc-length in ``[a, b]`` (``lam`` monotone there) where the curve has ``lam``."""
        from scipy.optimize import brentq

        f = lambda y: float(self(y)[-1]) - lam  # noqa: E731
        fa, fb = f(a), f(b)
        if fa == 0:
            return a
        if fb == 0:
            return b
        return float(brentq(f, a, b, xtol=1e-15, rtol=4 * np.finfo(float).eps))


def stroke_data(mechanism, branch, actuation, options: FlexureOptions, path=None) -> StrokeData:
    """Sample the stroke of ``options`` on ``branch``: angles, their derivatives, ``G``.

    Parameters
    ----------
    mechanism : models.Mechanism
    branch : continuation.Branch or continuation.DiagramBranch
        A regular branch of ``mechanism.problem(path)`` on which ``lam`` is monotone
        over the stroke (no fold inside it).
    actuation : design.Actuation, str or sequence
        One actuation choice (as :func:`design.actuation_choices` takes it).
    options : FlexureOptions
    path : models.Path, optional
        Default: the path of ``branch.problem``.

    Returns
    -------
    StrokeData

    Raises
    ------
    InputError
        If no monotone piece of the branch covers the stroke, or the stroke holds a
        parallel singularity of the actuation (the efforts are unbounded there).
    """
    from .singularities import ConstraintJacobians

    br = _Curve(branch)
    names = tuple(mechanism.joint_names)
    if len(br.names) != len(names) + 1:
        raise InputError(f"`branch` has unknowns {br.names}, not the joints of "
                         f"{type(mechanism).__name__} {names} and lam")
    if path is None:
        func = getattr(br.br.problem, "func", None)
        func = getattr(func, "residual", func)  # an ArrayResidual wraps the model's residual
        path = getattr(func, "path", None)
        if path is None:
            raise InputError("`path` must be given: the branch's problem does not hold one")
    acts = actuation_choices(mechanism, actuation) if not isinstance(actuation, Actuation) \
        else [actuation]
    if len(acts) != 1:
        raise InputError(f"`actuation` must be one choice, got {len(acts)}: "
                         f"{', '.join(a.label for a in acts)}")
    act = acts[0]
    lo, hi = options.stroke
    work = options.work_point
    lam_name = br.names[-1]
    piece = None
    spans = []
    for a, b in br.pieces():
        la, lb = float(br(a)[-1]), float(br(b)[-1])
        spans.append((min(la, lb), max(la, lb)))
        tol = 1e-12 * max(1.0, abs(lo), abs(hi))
        if min(la, lb) <= lo + tol and max(la, lb) >= hi - tol:
            piece = (a, b)
            break
    if piece is None:
        raise InputError(f"no fold-free piece of the branch covers the stroke {lam_name} in "
                         f"[{lo:g}, {hi:g}]; its pieces span "
                         + ", ".join(f"[{x:.6g}, {y:.6g}]" for x, y in spans))
    lam = np.unique(np.concatenate([np.linspace(lo, hi, options.samples), [work]]))
    i_work = int(np.argmin(np.abs(lam - work)))
    lam[0], lam[-1] = lo, hi
    s = np.array([br.s_at(x, *piece) for x in lam])
    D1 = br.deriv(s, 1)
    lam_s = D1[:, -1]
    if np.any(lam_s == 0) or np.any(np.sign(lam_s) != np.sign(lam_s[0])):
        raise InputError(f"the stroke {lam_name} in [{lo:g}, {hi:g}] holds a fold of the branch")
    U = br(s)
    U[:, -1] = lam
    theta = U[:, :-1]
    dtheta = D1[:, :-1] / lam_s[:, None]
    D2 = br.deriv(s[i_work], 2)[0]
    d2theta = (D2[:-1] - dtheta[i_work] * D2[-1]) / lam_s[i_work] ** 2
    s_lo, s_hi = sorted((s[0], s[-1]))
    ds = np.linspace(s_lo, s_hi, _DENSE)
    dU = br(ds)
    dD1 = br.deriv(ds, 1)
    dense_dtheta = dD1[:, :-1] / dD1[:, -1:]
    G = dense_G = H = dX = None
    if options.effort == "actuators" or options.stiffness == "output":
        jac = ConstraintJacobians(mechanism, path)
    if options.effort == "actuators":
        G = _joint_motions(jac, act, U, lam, lam_name, (lo, hi))
        dense_G = _joint_motions(jac, act, dU, dU[:, -1], lam_name, (lo, hi))
    if options.stiffness == "output":
        from .singularities import _det_ratio

        Ru, RX, dX = jac.jacobians(U[i_work])
        if _det_ratio(Ru[None])[1][0] < _PARALLEL_RATIO:
            raise InputError(f"the working point {lam_name} = {work:g} is a serial "
                             f"singularity (R_u singular): the output stiffness matrix with "
                             f"every joint free is not defined there")
        H = -np.linalg.solve(Ru, RX)
    return StrokeData(names, lam, i_work, theta, dtheta, d2theta, G, tuple(act.actuated), s,
                      dU[:, -1].copy(), dU[:, :-1].copy(), lam_name, dense_dtheta, dense_G,
                      H, dX)


def _joint_motions(jac, act, U, lam, lam_name, stroke):
    """``G = du/dtheta_a`` (k, n, m) at the states ``U`` (k, n + 1) from ``[R_p R_X] [dp; dX]
    = -R_a da``; an :class:`InputError` where ``[R_p R_X]`` is singular (a parallel
    singularity: at a sample, or between two, where its determinant changes sign)."""
    from .singularities import _det_ratio

    n, m = jac.n, jac.m
    M = jac.stacked(U)                                        # (k, n, n + m) = [R_u R_X]
    p, a = list(act.passive), list(act.actuated)
    A = np.concatenate([M[:, :, p], M[:, :, n:]], axis=2)     # [R_p R_X]
    det, ratio = _det_ratio(A)
    bad = np.flatnonzero(ratio < _PARALLEL_RATIO)
    flips = np.flatnonzero(np.sign(det[:-1]) != np.sign(det[1:]))
    if bad.size or flips.size:
        where = f"near {lam_name} = {lam[bad[0]]:.6g}" if bad.size else \
            f"between {lam_name} = {lam[flips[0]]:.6g} and {lam[flips[0] + 1]:.6g}"
        raise InputError(f"the stroke {lam_name} in [{stroke[0]:g}, {stroke[1]:g}] holds a "
                         f"parallel singularity of actuation {act.label} ({where}): the "
                         f"actuator efforts are unbounded there")
    Y = np.linalg.solve(A, -M[:, :, a])                       # (k, n, m): d(p, X)/da
    G = np.zeros((U.shape[0], n, m))
    G[:, a, :] = np.eye(m)[None]
    G[:, p, :] = Y[:, : n - m, :]
    return G


def _effort_matrix(data: StrokeData, theta0, effort, dense=False):
    """Rows ``A`` (N, q, n) with effort ``A[i] @ k`` at sample ``i`` (``q`` actuators, or 1);
    ``dense``: at the 401 samples instead."""
    theta, dtheta, G = (data.dense_theta, data.dense_dtheta, data.dense_G) if dense else \
        (data.theta, data.dtheta, data.G)
    d = theta - theta0[None, :]
    if effort == "path":
        return (d * dtheta)[:, None, :]
    return np.transpose(G, (0, 2, 1)) * d[:, None, :]


def _stiffness_matrices(data: StrokeData):
    """``(n, m, m)``: the output stiffness matrix is ``sum_j k_j h_j h_j^T`` (``h_j`` the
    row ``j`` of ``H = du/dX``) at the working configuration."""
    return np.einsum("ja,jb->jab", data.H, data.H)


def _stiffness_row(data: StrokeData, theta0):
    i = data.i_work
    return data.dtheta[i] ** 2 + (data.theta[i] - theta0) * data.d2theta_work


# --- the result -----------------------------------------------------------------------------
@dataclass
class FlexureResult:
    """The result of :func:`size_flexures`.

    Attributes
    ----------
    joints : tuple of str
        The hinges (the mechanism's joints).
    k : ndarray (n,)
        Optimal stiffnesses.
    k_lo, k_hi : ndarray (n,)
        Their realisable bounds (size and stress limits).
    lam : ndarray (N,)
        Stroke samples.
    effort : ndarray (N, q)
        Effort at the samples: the ``q = m`` actuator torques, or (``effort="path"``)
        the generalised force along the path (``q = 1``).
    effort_curve : ndarray (N,)
        The peak measure per sample (max ``|.|`` or Euclidean norm over the actuators).
    peak_effort : float
        ``max(effort_curve)``: the objective.
    stiffness : float
        The output stiffness ``d2E/dlam2`` at the working point reached by ``k``.
    deflection : ndarray (n,)
        ``max |theta_j - theta_j0|`` over the stroke.
    rotation_range : ndarray (n,)
        ``max - min`` of each joint over the stroke.
    binding : list of str
        The constraints active at the optimum.
    hinges : list of dict
        Per joint: the dimensions of the hinge (``t, l, w`` or ``t, r, w``, ``length``), its
        stiffness from them (closed form), its peak stress and stress ratio.
    theta0 : ndarray (n,)
    data : StrokeData
        The sampled kinematics (the program's data).
    options : FlexureOptions
    actuation : str
    info : dict
        ``solver``, ``status`` and ``status_softest`` (of the two stages), ``branch`` (the
        diagram branch id, if any), ``peak_stage1``, ``peak_dense`` (the peak effort of
        ``k`` over 401 samples of the stroke as well: the sampling error of the
        objective), ``stiffness_row`` and ``effort_rows``.
    """

    joints: tuple
    k: np.ndarray
    k_lo: np.ndarray
    k_hi: np.ndarray
    lam: np.ndarray
    effort: np.ndarray
    effort_curve: np.ndarray
    peak_effort: float
    stiffness: float
    deflection: np.ndarray
    rotation_range: np.ndarray
    binding: list
    hinges: list
    theta0: np.ndarray
    data: StrokeData
    options: FlexureOptions
    actuation: str
    info: dict = field(default_factory=dict)

    def table(self):
        """One row per hinge: ``joint, k, k_lo, k_hi, deflection, rotation_range`` and
        the dimensions, as a pandas DataFrame."""
        import pandas as pd

        rows = []
        for j, nm in enumerate(self.joints):
            r = {"joint": nm, "k": float(self.k[j]), "k_lo": float(self.k_lo[j]),
                 "k_hi": float(self.k_hi[j]), "deflection": float(self.deflection[j]),
                 "rotation_range": float(self.rotation_range[j])}
            r.update({key: v for key, v in self.hinges[j].items() if key != "joint"})
            rows.append(r)
        return pd.DataFrame(rows)

    def to_dict(self) -> dict:
        """JSON-safe summary (lists and floats)."""
        o = self.options
        return {
            "joints": list(self.joints), "actuation": self.actuation,
            "k": self.k.tolist(), "k_lo": self.k_lo.tolist(), "k_hi": self.k_hi.tolist(),
            "lam": self.lam.tolist(), "effort": self.effort.tolist(),
            "effort_curve": self.effort_curve.tolist(), "peak_effort": float(self.peak_effort),
            "stiffness": float(self.stiffness), "K_min": o.K_min,
            "deflection": self.deflection.tolist(),
            "rotation_range": self.rotation_range.tolist(), "binding": list(self.binding),
            "hinges": [dict(h) for h in self.hinges], "theta0": self.theta0.tolist(),
            "options": o.to_dict(),
            "info": dict(self.info),
        }


# --- the programs ---------------------------------------------------------------------------
def _peak_expr(cp, Ax, norm):
    """cvxpy expression list of the peak measure per sample (``Ax`` list of (q,) exprs)."""
    if norm == "max":
        return [cp.norm(e, "inf") for e in Ax]
    return [cp.norm(e, 2) for e in Ax]


def _solve(prob, solver):
    import cvxpy as cp

    try:
        prob.solve(solver=getattr(cp, solver))
    except cp.error.SolverError as exc:
        raise NumericalError(f"{solver} failed on the flexure program: {exc}") from exc
    return prob.status


def size_flexures(mechanism, branch, actuation, options: FlexureOptions, *, path=None,
                  ) -> FlexureResult:
    """Hinge stiffnesses minimising the peak actuation effort over a stroke, then dimensions.

    Parameters
    ----------
    mechanism : models.Mechanism
    branch : continuation.Branch, continuation.DiagramBranch or continuation.Diagram
        A branch of ``mechanism.problem(path)`` covering ``options.stroke`` without a
        fold (a curve of singular points of a diagram included). Given a diagram, the
        first of its branches (in id order) on which the stroke is usable (covered
        without a fold or a parallel singularity of the actuation) is taken; its id is
        ``result.info["branch"]``.
    actuation : design.Actuation, str or sequence
        One actuation choice (``"first"``, ``"t11,t12,t13"``, ...).
    options : FlexureOptions
    path : models.Path, optional
        Default: the branch's problem's path (required for a diagram's curves of
        singular points, traced on an augmented problem).

    Returns
    -------
    FlexureResult

    Raises
    ------
    InfeasibleDesignError
        The output stiffness ``K_min`` cannot be reached with every hinge at its upper
        bound (the message gives the largest reachable), or a hinge cannot be made for
        its deflection within the size limits.
    InputError
        Bad input; the stroke not covered by the branch; a parallel singularity inside it.
    NumericalError
        The solver failed.

    Examples
    --------
    >>> import numpy as np
    >>> from flexkin.continuation import continue_branch
    >>> from flexkin.models import ThreeUS, vertical, screw_motion_branches, screw_motion_state
    >>> m = ThreeUS(10.0, np.pi / 2)
    >>> u = screw_motion_state(*screw_motion_branches(3.0, 10.0, np.pi / 2)["plus_zero"])
    >>> b = continue_branch(m.problem(vertical()), u, 3.0, lam_range=(3.0, 7.0))
    >>> r = size_flexures(m, b, "first", FlexureOptions(stroke=(3.0, 7.0), K_min=5.0))
    >>> bool(r.stiffness >= 5.0 * (1 - 1e-6))
    True
    """
    import cvxpy as cp

    if not isinstance(options, FlexureOptions):
        raise InputTypeError(f"`options` must be a FlexureOptions, got {type(options).__name__}")
    data, bid = _stroke_on(mechanism, branch, actuation, options, path)
    act_label = ",".join(data.joints[i] for i in data.actuated)
    n = len(data.joints)
    if options.theta0 is None:
        theta0 = data.theta[data.i_work].copy()
    else:
        if len(options.theta0) != n:
            raise InputError(f"`theta0` must give {n} angles (one per joint "
                             f"{', '.join(data.joints)}), got {len(options.theta0)}")
        theta0 = np.array(options.theta0)
    dev = np.abs(np.vstack([data.theta, data.dense_theta]) - theta0[None, :])
    deflection = dev.max(axis=0)
    deflection[deflection <= _ZERO_ROTATION] = 0.0  # a joint constant on the stroke
    allt = np.vstack([data.theta, data.dense_theta])
    rotation_range = allt.max(axis=0) - allt.min(axis=0)
    rotation_range[rotation_range <= _ZERO_ROTATION] = 0.0

    k_lo, k_hi = np.empty(n), np.empty(n)
    for j in range(n):
        b = hinge_bounds(options, deflection[j])
        if b is None:
            raise InfeasibleDesignError(_hinge_limit_message(options, data.joints[j],
                                                             deflection[j]),
                                        requirement=f"hinge {data.joints[j]}")
        k_lo[j], k_hi[j] = b[0], b[1]

    A = _effort_matrix(data, theta0, options.effort)      # (N, q, n)
    c = _stiffness_row(data, theta0)                       # (n,)
    # scaled variables x = k / k_hi in [k_lo / k_hi, 1]; efforts and stiffness normalised
    As = A * k_hi[None, None, :]
    cs = c * k_hi
    tau_ref = float(np.max(np.abs(As).sum(axis=2))) or 1.0
    s_ref = float(np.sum(np.abs(cs))) or 1.0
    As = As / tau_ref
    cs = cs / s_ref
    K = options.K_min / s_ref
    x = cp.Variable(n, name="x")
    tpk = cp.Variable(name="peak")
    Ax = [As[i] @ x for i in range(As.shape[0])]
    if options.effort_norm == "max":
        A2 = As.reshape(-1, n)
        cons_peak = [A2 @ x <= tpk, -A2 @ x <= tpk]
    else:
        cons_peak = [cp.norm(e, 2) <= tpk for e in Ax]
    cons_box = [x >= k_lo / k_hi, x <= 1.0]
    if options.stiffness == "output":
        Kj = _stiffness_matrices(data) * k_hi[:, None, None]    # (n, m, m)
        s_out = float(np.sum(np.trace(Kj, axis1=1, axis2=2))) or 1.0
        S = sum(x[j] * (Kj[j] / s_out) for j in range(n))
        cons_stiff = [0.5 * (S + S.T) - (options.K_min / s_out) * np.eye(Kj.shape[1]) >> 0]
    else:
        cons_stiff = [cs @ x >= K]
    prob = cp.Problem(cp.Minimize(tpk), cons_peak + cons_box + cons_stiff)
    status = _solve(prob, options.solver)
    if status in ("infeasible", "infeasible_inaccurate"):
        _diagnose(options, c, k_lo, k_hi, data)
        raise NumericalError(f"{options.solver} reports the flexure program {status!r} though "
                             f"every requirement is reachable on its own")
    if status in ("unbounded", "unbounded_inaccurate"):
        raise NumericalError(f"{options.solver} reports the flexure program {status!r}: the "
                             f"peak effort is bounded below by 0, a solver failure")
    if status not in ("optimal", "optimal_inaccurate"):
        raise NumericalError(f"{options.solver} ended the flexure program with status {status!r}")
    if status == "optimal_inaccurate":
        log.warning("%s: the flexure program is solved to reduced accuracy", options.solver)
    peak1 = float(tpk.value)
    # second stage: the softest hinges among the optimal ones
    soft = cp.Problem(cp.Minimize(cp.sum(x)),
                      [c_ for c_ in cons_box + cons_stiff] +
                      ([A2 @ x <= peak1 * (1 + _SOFT_RTOL) + 1e-12,
                        -A2 @ x <= peak1 * (1 + _SOFT_RTOL) + 1e-12]
                       if options.effort_norm == "max" else
                       [cp.norm(e, 2) <= peak1 * (1 + _SOFT_RTOL) + 1e-12 for e in Ax]))
    status2 = _solve(soft, options.solver)
    xv = x.value if status2 in ("optimal", "optimal_inaccurate") and x.value is not None \
        else None
    if xv is None:
        raise NumericalError(f"{options.solver} ended the softest-hinge stage with status "
                             f"{status2!r}")
    k = np.clip(np.asarray(xv, dtype=float), k_lo / k_hi, 1.0) * k_hi
    effort = A @ k                                          # (N, q)
    curve = np.max(np.abs(effort), axis=1) if options.effort_norm == "max" else \
        np.linalg.norm(effort, axis=1)
    stiffness = float(c @ k)
    extra = {}
    if options.stiffness == "output":
        KX = np.einsum("j,jab->ab", k, _stiffness_matrices(data))
        stiffness = float(np.linalg.eigvalsh(KX)[0])
        extra = {"stiffness_matrix": KX.tolist(), "path_stiffness": float(c @ k)}
    binding = []
    if options.K_min > 0 and stiffness <= options.K_min * (1 + _BIND_RTOL):
        binding.append(f"output stiffness >= {options.K_min:g}" +
                       (" in every direction" if options.stiffness == "output" else ""))
    for j, nm in enumerate(data.joints):
        if k[j] >= k_hi[j] * (1 - _BIND_RTOL):
            binding.append(f"k_{nm} <= k_hi (stress and size limits)")
        elif k[j] <= k_lo[j] * (1 + _BIND_RTOL):
            binding.append(f"k_{nm} >= k_lo (size limits)")
    peak = float(curve.max())
    dense = _effort_matrix(data, theta0, options.effort, dense=True) @ k
    dense_curve = np.max(np.abs(dense), axis=1) if options.effort_norm == "max" else \
        np.linalg.norm(dense, axis=1)
    at = data.lam[curve >= peak * (1 - _BIND_RTOL)]
    binding.append("peak effort at " + ", ".join(f"{v:.6g}" for v in at))
    hinges = []
    for j, nm in enumerate(data.joints):
        dims, st = _realise(options, float(k[j]), float(deflection[j]))
        model_k = hinge_stiffness(options.hinge, options.E, dims)
        stress = hinge_stress(options.hinge, options.E, dims, deflection[j],
                              options.stress_concentration)
        hinges.append({"joint": nm, **dims, "k_model": float(model_k), "stress": float(stress),
                       "stress_ratio": float(stress / options.sigma_allow), "gp_status": st})
    log.debug("flexure sizing: peak %.6g, stiffness %.6g, binding %s", peak, stiffness, binding)
    return FlexureResult(
        data.joints, k, k_lo, k_hi, data.lam.copy(), effort, curve, peak, stiffness,
        deflection, rotation_range, binding, hinges, theta0, data, options, act_label,
        {"solver": options.solver, "status": status, "status_softest": status2,
         "branch": bid, "peak_stage1": peak1 * tau_ref,
         "peak_dense": float(max(dense_curve.max(), peak)), "stiffness_row": c.tolist(),
         "effort_rows": int(A.shape[0] * A.shape[1]), **extra})


def _stroke_on(mechanism, branch, actuation, options, path):
    """``(StrokeData, branch id or None)``; a diagram's first usable branch."""
    from ..continuation import Diagram

    if not isinstance(branch, Diagram):
        return stroke_data(mechanism, branch, actuation, options, path=path), \
            getattr(branch, "id", None)
    why = []
    for b in branch.branches:
        if not b.branch.segments:
            continue
        try:
            return stroke_data(mechanism, b, actuation, options, path=path), int(b.id)
        except InputError as exc:
            if "`path` must be given" in str(exc):
                raise
            why.append(f"branch {b.id}: {exc}")
    raise InputError(f"no branch of the diagram has a usable stroke "
                     f"{list(options.stroke)}: " + "; ".join(why or ["the diagram is empty"]))


def _diagnose(options, c, k_lo, k_hi, data=None):
    """Raise the :class:`InfeasibleDesignError` naming the unreachable requirement: the
    largest output stiffness over the hinge bounds (a small LP; with ``stiffness="output"``
    the largest smallest eigenvalue, a small SDP) against ``K_min``."""
    import cvxpy as cp

    n = c.size
    if options.stiffness == "output":
        Kj = _stiffness_matrices(data) * k_hi[:, None, None]
        scale = float(np.sum(np.trace(Kj, axis1=1, axis2=2))) or 1.0
        x, t = cp.Variable(n), cp.Variable()
        S = sum(x[j] * (Kj[j] / scale) for j in range(n))
        prob = cp.Problem(cp.Maximize(t), [0.5 * (S + S.T) - t * np.eye(Kj.shape[1]) >> 0,
                                           x >= k_lo / k_hi, x <= 1.0])
        _solve(prob, options.solver)
        best = float(prob.value) * scale
        if best < options.K_min:
            raise InfeasibleDesignError(
                f"output stiffness >= {options.K_min:g} in every direction cannot be reached: "
                f"the largest reachable smallest eigenvalue of the output stiffness matrix at "
                f"the working point is {best:.6g}, with the hinges within their stress and "
                f"size limits (sigma_allow = {options.sigma_allow:g}, {options.hinge} hinges)",
                requirement="output stiffness", reachable=best)
        return
    x = cp.Variable(n)
    cs = c * k_hi
    scale = float(np.sum(np.abs(cs))) or 1.0
    prob = cp.Problem(cp.Maximize((cs / scale) @ x), [x >= k_lo / k_hi, x <= 1.0])
    _solve(prob, options.solver)
    best = float(prob.value) * scale if prob.value is not None else float(
        np.sum(np.maximum(c * k_hi, c * k_lo)))
    if best < options.K_min:
        raise InfeasibleDesignError(
            f"output stiffness >= {options.K_min:g} cannot be reached: the largest reachable "
            f"at the working point is {best:.6g} with every hinge at its stress and size "
            f"limit (sigma_allow = {options.sigma_allow:g}, {options.hinge} hinges)",
            requirement="output stiffness", reachable=best)


# --- figure ---------------------------------------------------------------------------------
def _stored_view(rec: dict):
    """What :func:`plot_flexure` shows, from the JSON record of a sizing (as
    :mod:`flexkin.studies.optimise_run` writes and stores it)."""
    from types import SimpleNamespace

    try:
        joints = tuple(rec["k"])
        act = [a.strip() for a in str(rec["actuation"]).split(",")]
        return SimpleNamespace(
            joints=joints, k=np.array([rec["k"][j] for j in joints], float),
            k_lo=np.array([rec["k_lo"][j] for j in joints], float),
            k_hi=np.array([rec["k_hi"][j] for j in joints], float),
            lam=np.asarray(rec["lam"], float),
            effort=np.asarray(rec["efforts"], float).reshape(len(rec["lam"]), -1),
            effort_curve=np.asarray(rec["effort_curve"], float),
            peak_effort=float(rec["peak_effort"]), stiffness=float(rec["stiffness"]),
            options=FlexureOptions.from_dict(rec["options"], "result.options"),
            data=SimpleNamespace(lam_name=str(rec["lam_name"]),
                                 actuated=[joints.index(a) for a in act if a in joints]))
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"`result` is not the record of a flexure sizing ({exc!r} missing or "
                         f"malformed)") from None


def plot_flexure(result: FlexureResult, path=None):
    """Effort against ``lam`` over the stroke, and the stiffnesses with their bounds.

    Parameters
    ----------
    result : FlexureResult or dict
        A sizing, or its JSON record as :mod:`flexkin.studies.optimise_run` writes and
        stores it (``k``, ``k_lo``, ``k_hi`` per joint, ``lam``, ``efforts``,
        ``effort_curve``, ``peak_effort``, ``stiffness``, ``options``, ``lam_name``,
        ``actuation``): a sizing taken from a study's store is drawn without being
        computed again.
    path : str or os.PathLike, optional
        Save the figure there (format from the suffix).

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib
    if path is not None:
        matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    if isinstance(result, dict):
        result = _stored_view(result)
    elif not isinstance(result, FlexureResult):
        raise InputTypeError(f"`result` must be a FlexureResult or the record of one (a "
                             f"dict), got {type(result).__name__}")
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    lam_name = result.data.lam_name
    q = result.effort.shape[1]
    if result.options.effort == "actuators":
        names = [result.joints[i] for i in result.data.actuated]
        for i in range(q):
            ax1.plot(result.lam, result.effort[:, i], lw=1.2, label=f"tau {names[i]}")
        ax1.plot(result.lam, result.effort_curve, "k--", lw=1.0, label="peak measure")
    else:
        ax1.plot(result.lam, result.effort[:, 0], lw=1.4, label="dE/dlam")
    ax1.axhline(0.0, color="0.7", lw=0.6)
    ax1.axvline(result.options.work_point, color="0.5", lw=0.8, ls=":")
    ax1.set_xlabel(lam_name)
    ax1.set_ylabel("actuator torques" if result.options.effort == "actuators" else
                   "generalised force dE/dlam")
    ax1.set_title(f"effort over the stroke (peak {result.peak_effort:.4g})")
    ax1.legend(fontsize=8)
    xs = np.arange(len(result.joints))
    ax2.bar(xs, result.k, color="C0", label="k")
    ax2.scatter(xs, result.k_hi, marker="_", s=400, color="C3", label="k_hi")
    ax2.scatter(xs, result.k_lo, marker="_", s=400, color="C2", label="k_lo")
    ax2.set_yscale("log")
    ax2.set_xticks(xs, result.joints)
    ax2.set_ylabel("hinge stiffness")
    ax2.set_title(f"stiffness (output {result.stiffness:.4g} >= {result.options.K_min:g})")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig


# --- demo -----------------------------------------------------------------------------------
def _demo_case(K_min=5.0, stroke=(3.0, 7.0), **kw):
    """The 3-US (R = 10, alpha = 90 deg) on its vertical path, plus_zero family, stroke
    ``z in [3, 7]`` around ``z = 5``, the first joints actuated."""
    from ..continuation import continue_branch
    from ..models import ThreeUS, screw_motion_branches, screw_motion_state, vertical

    m = ThreeUS(10.0, math.pi / 2)
    lo, hi = stroke
    u = screw_motion_state(*screw_motion_branches(lo, 10.0, math.pi / 2)["plus_zero"])
    b = continue_branch(m.problem(vertical()), u, lo, lam_range=(lo, hi), eps=1e-10)
    return m, b, FlexureOptions(stroke=stroke, K_min=K_min, **kw)


def main(argv=None) -> int:
    """``python -m flexkin.design.flexure``: the sizing table of the 3-US default case."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m flexkin.design.flexure",
                                 description="Flexure sizing of the 3-US (R=10, alpha=90deg) on "
                                             "its vertical path, stroke z in [3, 7].")
    ap.add_argument("--K-min", type=float, default=5.0, help="output stiffness (N/mm)")
    ap.add_argument("--hinge", choices=_HINGES, default="leaf")
    ap.add_argument("--figure", default=None, help="save the figure to this file")
    args = ap.parse_args(argv)
    try:
        m, b, opts = _demo_case(args.K_min, hinge=args.hinge)
        r = size_flexures(m, b, "first", opts)
    except InputError as exc:
        print(f"error: {exc}")
        return 2
    print(f"3-US R=10 alpha=90deg, vertical path, stroke z in {list(opts.stroke)}, "
          f"work z = {opts.work_point:g}, actuation {r.actuation}, {opts.hinge} hinges")
    print(f"peak actuator effort {r.peak_effort:.6g} N mm; output stiffness "
          f"{r.stiffness:.6g} N/mm (K_min {opts.K_min:g})")
    print("binding: " + "; ".join(r.binding))
    cols = ["joint", "k", "k_lo", "k_hi", "deflection", "rotation_range", "t",
            "l" if opts.hinge == "leaf" else "r", "w", "stress_ratio"]
    print(r.table()[cols].to_string(index=False, float_format=lambda v: f"{v:.5g}"))
    if args.figure:
        plot_flexure(r, args.figure)
        print(f"figure: {args.figure}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
