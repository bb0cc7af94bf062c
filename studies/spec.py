r"""Studies: a design-of-experiment (and optimisation) run described by a TOML file.

A study names a model, its fixed parameters, the *factors* that vary, the
actuation choices, the paths and the metrics; :func:`load_study` reads and
validates it into a :class:`Study`, whose :meth:`Study.designs` are the
:class:`design.evaluation.Design` points to evaluate, in a fixed order.

The format
----------
::

    [study]
    name = "actuation_ranking"          # required: a name (letters, digits, _ - .)
    model = "three-us"                  # required: a registry model or FILE.py:ClassName
                                        # (a relative FILE is taken from the TOML's folder)
    description = "..."                 # optional
    actuation = "all"                   # "all" (default) or a list of choices:
                                        #   ["t11,t12,t13", "second", ["t21", "t12", "t13"]]
    metrics = ["amplification", "rank"] # names of design.evaluation.METRICS
                                        # (default: every per-row metric)

    [params]                            # fixed model parameters (default: the model's)
    R = 10.0
    alpha = "90deg"                     # angles: radians, or a "deg" suffix

    [factors.alpha]                     # a factor: a model parameter that varies
    levels = ["45deg", "60deg", "90deg"]

    [factors.height]                    # or a range, sampled
    target = "paths.circle.z"           # what it sets (default: the model parameter NAME);
                                        # paths.NAME.KEY or paths.INDEX.KEY, KEY a path
                                        # parameter (rho, phi, z, ...) or lam0 / work
    range = [4.0, 12.0]
    n = 5
    sampler = "grid"                    # "grid" (default; linspace, ends included;
                                        # n = 1: the middle),
                                        # "lhs" or "sobol" (scipy.stats.qmc, scrambled;
                                        # sobol needs n a power of 2)
    seed = 0                            # of lhs / sobol (default 0)

    [[paths]]                           # as flexkin diagram takes a path
    name = "vertical"                   # a path of the model
    rho = 0.0                           # its fixed parameters: rho, phi, z (the 3-US) ...
    params = {}                         # ... or any, by name (a user model's path)
    lam = [-20.0, 20.0]                 # window (default: the model's)
    lam0 = 5.0                          # start value (default: the path's)
    work = 5.0                          # working value (default: lam0)
    stroke = [2.0, 12.0]                # required stroke (default: the usable one)

    [settings]                          # design.evaluation.Settings
    order = 20
    eps = 1e-6
    residual_tol = 1e-10
    workspace_grid = "10deg"

    [optimise]                          # optional: see OptimiseSpec
    algorithm = "COBYLA"
    variables = ["alpha"]
    objective = {metric = "amplification", sense = "max"}
    constraints = [{metric = "stroke_length", op = ">=", value = 8.0}]
    max_evals = 60

    [flexure]                           # optional: options of design.flexure, passed on
    apply_to = "best"                   # which optima are sized: "best" (default), "all"

``actuation`` and ``metrics`` may also be written as top-level keys (before the
first table). Angles take the ``deg`` suffix wherever the quantity is an angle
(the model's angle parameters, ``phi``, the path parameter of the circle).

How the designs are formed
--------------------------
Each factor gives its own values (its ``levels`` in the order written, or
``n`` samples of its ``range``: the grid in increasing order, an LHS or Sobol
sample in its drawing order, with ``seed``), and the factors combine as a
**full factorial**: every combination, the first factor varying slowest.
Alternatively a ``[doe]`` table (``sampler = "lhs"`` or ``"sobol"``, ``n``,
``seed``) samples all the range factors *jointly* (``n`` points of the
d-dimensional unit cube scaled to the ranges; those factors then give no
``n``/``sampler``/``seed`` of their own), crossed with the levels factors.
Every design carries all the actuation choices, paths and metrics of the study.

Validation
----------
Every error is an :class:`flexkin.errors.InputError` (or ``InputTypeError``)
naming the key path (``factors.alpha.n``), the bad value and what is allowed:
unknown keys (with the allowed keys), wrong types, out-of-range values,
unknown models, metrics, paths, path parameters and joints.
"""

from __future__ import annotations

import itertools
import math
import os
import re
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path as FsPath

import numpy as np

from ..design.evaluation import METRICS, Design, PathChoice, Settings
from ..errors import InputError, InputTypeError

__all__ = ["load_study", "Study", "Factor", "OptimiseSpec", "Objective", "Constraint",
           "BUNDLED", "DEFAULT_STUDY", "ALGORITHMS", "LOCAL_ALGORITHMS", "RefineSpec"]

FLEXURE_APPLY_TO = ("best", "all")
"""The values of ``[flexure] apply_to``: the optima whose flexures are sized (see
:class:`Study`'s ``flexure``)."""

_HERE = FsPath(__file__).resolve().parent

BUNDLED: dict[str, FsPath] = {
    "quickstart": _HERE / "quickstart.toml",
    "actuation_ranking": _HERE / "actuation_ranking.toml",
    "alpha_sweep": _HERE / "alpha_sweep.toml",
    "optimise_amplification": _HERE / "optimise_amplification.toml",
}
"""The studies shipped with flexkin, by name (TOML files in ``flexkin/studies``)."""

DEFAULT_STUDY: str = "quickstart"
"""The bundled study the README's main job runs (a few seconds serial, warm)."""

SAMPLERS = ("grid", "lhs", "sobol")

#: NLopt's derivative-free algorithms a study may name, short name ->
#: (NLopt name, "global" | "local", handles inequality constraints, needs a local one).
ALGORITHMS = {
    "DIRECT": ("GN_DIRECT", "global", False, False),
    "DIRECT_L": ("GN_DIRECT_L", "global", False, False),
    "DIRECT_L_RAND": ("GN_DIRECT_L_RAND", "global", False, False),
    "ORIG_DIRECT": ("GN_ORIG_DIRECT", "global", True, False),
    "ORIG_DIRECT_L": ("GN_ORIG_DIRECT_L", "global", True, False),
    "CRS2_LM": ("GN_CRS2_LM", "global", False, False),
    "ISRES": ("GN_ISRES", "global", True, False),
    "ESCH": ("GN_ESCH", "global", False, False),
    "MLSL_LDS": ("G_MLSL_LDS", "global", False, True),
    "COBYLA": ("LN_COBYLA", "local", True, False),
    "BOBYQA": ("LN_BOBYQA", "local", False, False),
    "NELDERMEAD": ("LN_NELDERMEAD", "local", False, False),
    "SBPLX": ("LN_SBPLX", "local", False, False),
    "PRAXIS": ("LN_PRAXIS", "local", False, False),
    "NEWUOA_BOUND": ("LN_NEWUOA_BOUND", "local", False, False),
    "AUGLAG": ("AUGLAG", "global", True, True),
}
#: Algorithms allowed as ``local`` (the subsidiary of AUGLAG and MLSL_LDS).
LOCAL_ALGORITHMS = tuple(k for k, v in ALGORITHMS.items() if v[1] == "local")

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")


# --- small validators -------------------------------------------------------------
def _keys(where: str, table, allowed) -> None:
    """Unknown keys of a TOML table -> InputError listing the allowed ones."""
    if not isinstance(table, dict):
        raise InputTypeError(f"`{where}` must be a table, got {_show(table)}")
    for k in table:
        if k not in allowed:
            raise InputError(f"unknown key `{_join(where, k)}` (allowed in "
                             f"{'the top level' if not where else f'`{where}`'}: "
                             f"{', '.join(allowed)})")


def _join(where: str, key) -> str:
    if isinstance(key, int):
        return f"{where}[{key}]"
    return f"{where}.{key}" if where else str(key)


def _show(v) -> str:
    kind = {bool: "a boolean", int: "an integer", float: "a number", str: "a string",
            list: "a list", dict: "a table"}.get(type(v), type(v).__name__)
    return f"{v!r} ({kind})"


def _number(where: str, v, *, angle: bool = False) -> float:
    """A finite float from a TOML number, or for angles a ``"90deg"`` string."""
    if isinstance(v, bool) or not isinstance(v, (int, float, str)):
        unit = " (rad, or a string with deg)" if angle else ""
        raise InputTypeError(f"`{where}` must be a number{unit}, got {_show(v)}")
    if isinstance(v, str):
        from . import cli  # the command line's parser of "90deg" (lazy: cli imports us)
        try:
            return cli.parse_number(v, f"`{where}`", angle=angle)
        except cli.UsageError as e:
            raise InputError(str(e)) from None
    x = float(v)
    if not math.isfinite(x):
        raise InputError(f"`{where}` must be finite, got {v!r}")
    return x


def _int(where: str, v, lo: int, hi: int | None = None) -> int:
    allowed = f"an integer in [{lo}, {hi}]" if hi is not None else f"an integer >= {lo}"
    if isinstance(v, bool) or not isinstance(v, int):
        raise InputTypeError(f"`{where}` must be {allowed}, got {_show(v)}")
    if v < lo or (hi is not None and v > hi):
        raise InputError(f"`{where}` must be {allowed}, got {v!r}")
    return v


def _str(where: str, v, choices=None) -> str:
    if not isinstance(v, str):
        allowed = f"one of {', '.join(map(repr, choices))}" if choices else "a string"
        raise InputTypeError(f"`{where}` must be {allowed}, got {_show(v)}")
    if choices is not None and v not in choices:
        raise InputError(f"`{where}` must be one of {', '.join(map(repr, choices))}, got {v!r}")
    return v


def _pair(where: str, v, *, angle: bool = False) -> tuple:
    if not isinstance(v, list) or len(v) != 2:
        raise InputTypeError(f"`{where}` must be a list [lo, hi] of two numbers, got {_show(v)}")
    lo = _number(f"{where}[0]", v[0], angle=angle)
    hi = _number(f"{where}[1]", v[1], angle=angle)
    if not lo < hi:
        raise InputError(f"`{where}` must satisfy lo < hi, got {v!r}")
    return (lo, hi)


# --- factors ------------------------------------------------------------------------
@dataclass(frozen=True)
class Factor:
    """One factor of a study: what varies, and its values.

    Attributes
    ----------
    name : str
        The key of ``[factors.NAME]``.
    target : tuple
        What it sets: ``("param", NAME)`` (a model parameter) or
        ``("path", INDEX, KEY)`` (a fixed parameter of the INDEX-th path, or its
        ``lam0`` / ``work``).
    levels : tuple of float or None
        The values given as ``levels`` (radians for angles).
    range : (float, float) or None
        The interval given as ``range`` (then ``levels`` is ``None``); also the
        bounds of an optimisation variable.
    n : int or None
        Samples of the range (``None`` when sampled jointly by ``[doe]``).
    sampler : {"grid", "lhs", "sobol"} or None
    seed : int
    angle : bool
        Whether its values are angles (``deg`` accepted in the TOML).
    """

    name: str
    target: tuple
    levels: tuple | None = None
    range: tuple | None = None
    n: int | None = None
    sampler: str | None = None
    seed: int = 0
    angle: bool = False

    def values(self) -> tuple:
        """The factor's own values (its levels, or its samples; see the module notes).

        Raises
        ------
        InputError
            For a range factor sampled jointly by ``[doe]`` (no values of its own).
        """
        if self.levels is not None:
            return self.levels
        if self.n is None:
            raise InputError(f"factor {self.name!r} is sampled jointly by [doe]")
        return tuple(float(x) for x in _scale(_unit_sample(self.sampler, 1, self.n,
                                                            self.seed), [self.range])[:, 0])


def _unit_sample(sampler: str, d: int, n: int, seed: int) -> np.ndarray:
    """``(n, d)`` points of the unit cube: grid (1-D: linspace, ends included), LHS or
    scrambled Sobol' (``scipy.stats.qmc``)."""
    if sampler == "grid":
        if d != 1:  # pragma: no cover - [doe] allows lhs and sobol only
            raise InputError("a joint grid is the full factorial of the factors' grids")
        return np.linspace(0.0, 1.0, n)[:, None] if n > 1 else np.full((1, 1), 0.5)
    from scipy.stats import qmc
    if sampler == "lhs":
        return qmc.LatinHypercube(d=d, seed=seed).random(n)
    return qmc.Sobol(d=d, scramble=True, seed=seed).random_base2(int(round(math.log2(n))))


def _scale(unit: np.ndarray, ranges) -> np.ndarray:
    lo = np.array([r[0] for r in ranges])
    hi = np.array([r[1] for r in ranges])
    return lo + unit * (hi - lo)


# --- optimisation ---------------------------------------------------------------------
@dataclass(frozen=True)
class Objective:
    """The objective of an optimisation: a metric of the rows of one path.

    Attributes
    ----------
    metric : str
        A numeric metric of :data:`design.evaluation.METRICS`.
    sense : {"max", "min"}
    path : int
        Index (in ``[[paths]]``) of the path whose row gives the value; each NLopt
        run is for one actuation choice (discrete choices are enumerated around
        NLopt, so a design gives one row per run).
    """

    metric: str
    sense: str = "max"
    path: int = 0


@dataclass(frozen=True)
class Constraint:
    """An inequality constraint ``metric op value`` on the row of one path.

    Attributes
    ----------
    metric : str
        A numeric or boolean metric (``feasible``: ``>= 1`` means true).
    op : {">=", "<="}
    value : float
    path : int
        Index of the path (default: the objective's).
    """

    metric: str
    op: str
    value: float
    path: int = 0


@dataclass(frozen=True)
class OptimiseSpec:
    """The ``[optimise]`` block of a study, validated (consumed by :mod:`design.optimise`).

    Attributes
    ----------
    algorithm : str
        Short NLopt name, a key of :data:`ALGORITHMS` (``"DIRECT_L"``, ``"CRS2_LM"``,
        ``"ISRES"``, ``"COBYLA"``, ``"BOBYQA"``, ``"AUGLAG"``, ...; NLopt's own
        names such as ``"GN_DIRECT_L"`` are accepted and shortened). Only
        derivative-free ones: the metrics have no gradients. With
        ``constraints``, the algorithm must handle them (``COBYLA``, ``ISRES``,
        ``ORIG_DIRECT(_L)``, ``AUGLAG``).
    nlopt_name : str
        The NLopt constant's name (``"GN_DIRECT_L"``): ``getattr(nlopt, nlopt_name)``.
    local : str or None
        The subsidiary local algorithm of ``AUGLAG`` and ``MLSL_LDS`` (required
        for those, refused otherwise), one of :data:`LOCAL_ALGORITHMS`.
    variables : tuple of str
        Names of the study's range factors that NLopt drives (bounds: their
        ranges); the other factors keep their DOE values (one optimisation per
        combination of them and per actuation choice).
    x0 : tuple of float or None
        Start point, one value per variable, inside its bounds (``None``: the middle
        of the bounds; a variable missing from the TOML's ``x0`` table: its middle).
    objective : Objective
    constraints : tuple of Constraint
    max_evals : int
        Budget of evaluations per run, >= 1 (default 100).
    max_time : float
        Budget of wall time per run in seconds, > 0 (default 600).
    xtol_rel, ftol_rel : float
        Relative tolerances on the variables and the objective, >= 0 (defaults
        1e-4 and 1e-6; 0 disables).
    seed : int
        NLopt's random seed (``nlopt.srand``), >= 0 (default 0), so that a
        stochastic algorithm replays the same points when resumed.
    """

    algorithm: str
    variables: tuple
    objective: Objective
    constraints: tuple = ()
    local: str | None = None
    x0: tuple | None = None
    max_evals: int = 100
    max_time: float = 600.0
    xtol_rel: float = 1e-4
    ftol_rel: float = 1e-6
    seed: int = 0

    @property
    def nlopt_name(self) -> str:
        return ALGORITHMS[self.algorithm][0]

    @property
    def local_nlopt_name(self) -> str | None:
        return None if self.local is None else ALGORITHMS[self.local][0]


def _algorithm(where: str, v, pool) -> str:
    if not isinstance(v, str):
        raise InputTypeError(f"`{where}` must be a string, one of {', '.join(pool)}, "
                             f"got {_show(v)}")
    name = v.strip().upper()
    for k in pool:
        if name == ALGORITHMS[k][0]:
            name = k
    if name not in pool:
        raise InputError(f"`{where}` = {v!r} is not a derivative-free NLopt algorithm "
                         f"(allowed: {', '.join(pool)})")
    return name


_NUMERIC = tuple(k for k in METRICS if k not in ("stroke_ends", "flag", "working_branch"))


def _metric(where: str, v, numeric: bool = False) -> str:
    pool = _NUMERIC if numeric else tuple(METRICS)
    if not isinstance(v, str):
        raise InputTypeError(f"`{where}` must be a metric name, got {_show(v)}")
    if v not in pool:
        kind = "a numeric metric" if numeric and v in METRICS else "a metric"
        raise InputError(f"`{where}` = {v!r} is not {kind} (known: {', '.join(pool)})")
    return v


def _path_index(where: str, v, paths) -> int:
    """The index in ``paths`` (``PathChoice`` objects; with no [[paths]], the model's
    default path alone) of a path given by index or name."""
    if isinstance(v, bool) or not isinstance(v, (int, str)):
        raise InputTypeError(f"`{where}` must be a path index or name, got {_show(v)}")
    if isinstance(v, int):
        if not 0 <= v < len(paths):
            raise InputError(f"`{where}` must be a path index in [0, {len(paths) - 1}], got {v}")
        return v
    hits = [i for i, p in enumerate(paths) if p.name == v]
    if not hits:
        raise InputError(f"`{where}` = {v!r} is not a path of the study (paths: "
                         f"{', '.join(p.name for p in paths)})")
    if len(hits) > 1:
        raise InputError(f"`{where}` = {v!r} names {len(hits)} paths of the study: give its "
                         f"index instead (0 to {len(paths) - 1})")
    return hits[0]


def _optimise(t, factors, paths) -> OptimiseSpec:
    where = "optimise"
    _keys(where, t, ("algorithm", "local", "variables", "x0", "objective", "constraints",
                     "max_evals", "max_time", "xtol_rel", "ftol_rel", "seed"))
    for k in ("algorithm", "variables", "objective"):
        if k not in t:
            raise InputError(f"`{where}` needs `{k}`")
    algo = _algorithm(f"{where}.algorithm", t["algorithm"], tuple(ALGORITHMS))
    _, _, handles, needs_local = ALGORITHMS[algo]
    local = None
    if needs_local:
        if "local" not in t:
            raise InputError(f"`{where}.algorithm` = {algo!r} needs `{where}.local`, a local "
                             f"algorithm (allowed: {', '.join(LOCAL_ALGORITHMS)})")
        local = _algorithm(f"{where}.local", t["local"], LOCAL_ALGORITHMS)
    elif "local" in t:
        raise InputError(f"`{where}.local` is only for AUGLAG and MLSL_LDS, not {algo!r}")
    by_name = {f.name: f for f in factors}
    ranged = [f.name for f in factors if f.range is not None]
    vs = t["variables"]
    if isinstance(vs, str):
        vs = [vs]
    if not isinstance(vs, list) or not vs:
        raise InputTypeError(f"`{where}.variables` must be a non-empty list of factor names, "
                             f"got {_show(t['variables'])}")
    for i, v in enumerate(vs):
        if v not in by_name or by_name[v].range is None:
            raise InputError(f"`{where}.variables[{i}]` = {v!r} is not a factor with a range "
                             f"(range factors: {', '.join(ranged) or 'none'})")
    if len(set(vs)) != len(vs):
        raise InputError(f"`{where}.variables` names a factor twice: {vs!r}")
    x0 = None
    if "x0" in t:
        raw = t["x0"]
        if not isinstance(raw, dict):
            raise InputTypeError(f"`{where}.x0` must be a table {{variable = value}}, got "
                                 f"{_show(raw)}")
        _keys(f"{where}.x0", raw, vs)
        vals = []
        for v in vs:
            f = by_name[v]
            if v not in raw:
                vals.append(0.5 * (f.range[0] + f.range[1]))
                continue
            x = _number(f"{where}.x0.{v}", raw[v], angle=f.angle)
            if not f.range[0] <= x <= f.range[1]:
                raise InputError(f"`{where}.x0.{v}` = {raw[v]!r} is outside the range of factor "
                                 f"{v!r}, [{f.range[0]:g}, {f.range[1]:g}]")
            vals.append(x)
        x0 = tuple(vals)
    obj = t["objective"]
    _keys(f"{where}.objective", obj, ("metric", "sense", "path"))
    if "metric" not in obj:
        raise InputError(f"`{where}.objective` needs `metric`")
    metric = _metric(f"{where}.objective.metric", obj["metric"], numeric=True)
    sense = _str(f"{where}.objective.sense", obj.get("sense", "max"), ("max", "min"))
    pidx = _path_index(f"{where}.objective.path", obj.get("path", 0), paths)
    objective = Objective(metric, sense, pidx)
    cons = t.get("constraints", [])
    if not isinstance(cons, list):
        raise InputTypeError(f"`{where}.constraints` must be a list of tables, got {_show(cons)}")
    constraints = []
    for i, c in enumerate(cons):
        w = f"{where}.constraints[{i}]"
        _keys(w, c, ("metric", "op", "value", "path"))
        for k in ("metric", "op", "value"):
            if k not in c:
                raise InputError(f"`{w}` needs `{k}`")
        m = _metric(f"{w}.metric", c["metric"], numeric=True)
        op = _str(f"{w}.op", c["op"], (">=", "<="))
        val = c["value"]
        if isinstance(val, bool):
            val = float(val)
        value = _number(f"{w}.value", val, angle=METRICS[m].unit == "rad")
        constraints.append(Constraint(m, op, value,
                                      _path_index(f"{w}.path", c.get("path", pidx), paths)))
    if constraints and not handles:
        raise InputError(f"`{where}.algorithm` = {algo!r} does not handle constraints: use "
                         f"COBYLA, ISRES, ORIG_DIRECT, ORIG_DIRECT_L, or AUGLAG with a local "
                         f"algorithm")
    kw = {}
    if "max_evals" in t:
        kw["max_evals"] = _int(f"{where}.max_evals", t["max_evals"], 1)
    if "seed" in t:
        kw["seed"] = _int(f"{where}.seed", t["seed"], 0)
    if "max_time" in t:
        x = _number(f"{where}.max_time", t["max_time"])
        if not x > 0:
            raise InputError(f"`{where}.max_time` must be > 0 (seconds), got {t['max_time']!r}")
        kw["max_time"] = x
    for k in ("xtol_rel", "ftol_rel"):
        if k in t:
            x = _number(f"{where}.{k}", t[k])
            if not x >= 0:
                raise InputError(f"`{where}.{k}` must be >= 0, got {t[k]!r}")
            kw[k] = x
    return OptimiseSpec(algorithm=algo, variables=tuple(vs), objective=objective,
                        constraints=tuple(constraints), local=local, x0=x0, **kw)


# --- the study ----------------------------------------------------------------------
@dataclass(frozen=True)
class Study:
    """A validated study (see the module notes); :func:`load_study` makes one.

    Attributes
    ----------
    name, model, source : str
        ``source`` is the TOML text itself (kept in the store and ``run.json``).
    params : dict
        Fixed model parameters (floats, radians), those of ``[params]``.
    factors : tuple of Factor
    actuation : "all" or tuple of str
    paths : tuple of PathChoice
        ``()``: the model's default path.
    metrics : tuple of str
        ``()``: the default set (:data:`design.evaluation.DEFAULT_METRICS`).
    settings : Settings
    optimise : OptimiseSpec or None
    description : str
    doe : dict or None
        ``{"sampler", "n", "seed"}`` of a joint sample of the range factors.
    flexure : dict or None
        The ``[flexure]`` table as written (validated by :mod:`design.flexure`; its
        ``apply_to``, one of :data:`FLEXURE_APPLY_TO`, here: which optima are sized,
        ``"best"`` -- the default -- the best-ranked feasible optimum of each
        combination of the other factors, ties included, or ``"all"`` every feasible
        optimum, one per actuation choice and combination).
    file : pathlib.Path or None
        The TOML file, when read from one.
    refine : RefineSpec or None
        The ``[refine]`` table: transitions of a predicate along a factor, bisected.
    """

    name: str
    model: str
    source: str
    params: dict
    factors: tuple
    actuation: object
    paths: tuple
    metrics: tuple
    settings: Settings
    optimise: OptimiseSpec | None = None
    description: str = ""
    doe: dict | None = None
    flexure: dict | None = None
    file: FsPath | None = None
    refine: RefineSpec | None = None

    def _points(self) -> list[dict]:
        """The DOE points ``[{factor: value}]`` in their fixed order."""
        if not self.factors:
            return [{}]
        columns = []  # (names, rows of values)
        joint = [f for f in self.factors if f.range is not None and f.n is None]
        own = [f for f in self.factors if f not in joint]
        for f in own:
            columns.append(((f.name,), [(v,) for v in f.values()]))
        if joint:
            d = self.doe
            pts = _scale(_unit_sample(d["sampler"], len(joint), d["n"], d["seed"]),
                         [f.range for f in joint])
            columns.append((tuple(f.name for f in joint),
                            [tuple(float(x) for x in row) for row in pts]))
        out = []
        for combo in itertools.product(*(rows for _, rows in columns)):
            point = {}
            for (names, _), values in zip(columns, combo):
                point.update(zip(names, values))
            out.append({f.name: point[f.name] for f in self.factors})
        return out

    def design_at(self, values: dict) -> Design:
        """The design with the factors at ``values`` (``{factor name: value}``; missing
        factors: an error), the rest as the study says."""
        params = dict(self.params)
        paths = list(self.paths)
        for f in self.factors:
            if f.name not in values:
                raise InputError(f"no value for factor {f.name!r}")
            v = float(values[f.name])
            if f.target[0] == "param":
                params[f.target[1]] = v
            else:
                _, i, key = f.target
                p = paths[i]
                if key in ("lam0", "work"):
                    paths[i] = replace(p, **{key: v})
                else:
                    paths[i] = replace(p, params={**dict(p.params), key: v})
        return Design(model=self.model, params=params, actuation=self.actuation,
                      paths=tuple(paths), metrics=self.metrics)

    def designs(self) -> list[Design]:
        """The designs of the study: one per DOE point, in the fixed order of the module
        notes (full factorial, the first factor slowest)."""
        return [self.design_at(p) for p in self._points()]

    def factor_values(self, design: Design) -> dict:
        """``{factor name: value}`` of a design of this study (read from its fields)."""
        params = dict(design.params)
        out = {}
        for f in self.factors:
            if f.target[0] == "param":
                out[f.name] = params.get(f.target[1])
            else:
                _, i, key = f.target
                p = design.paths[i]
                out[f.name] = getattr(p, key) if key in ("lam0", "work") else \
                    dict(p.params).get(key)
        return out


@dataclass(frozen=True)
class RefineSpec:
    """The ``[refine]`` table: locate where a predicate on a metric changes along a factor.

    After the design of experiment, for every run of designs that differ only in
    ``factor`` (the other factors fixed), each pair of neighbouring values where the
    predicate ``metric op value`` changes is bisected (each step one more design,
    evaluated and stored like the others) until the bracket is at most ``tol`` wide.
    A design satisfies the predicate when any of its rows does (a per-design metric, such
    as ``lower_volume``, has one row).

    Attributes
    ----------
    factor : str
        A factor given by ``levels`` or ``range``.
    metric : str
        A numeric metric (:data:`design.evaluation.METRICS`).
    op : {">", ">=", "<", "<="}
    value : float
    tol : float
        Bracket width to reach, in the factor's unit (radians for an angle; ``"0.05deg"``
        accepted), > 0.
    max_evals : int
        Most bisection designs per bracket (default 30).
    """

    factor: str
    metric: str
    op: str
    value: float
    tol: float
    max_evals: int = 30

    def holds(self, v) -> bool | None:
        """The predicate at a metric value (``None`` for a missing or non-numeric one)."""
        if isinstance(v, bool):
            v = float(v)
        if not isinstance(v, (int, float)) or v != v:
            return None
        return {">": v > self.value, ">=": v >= self.value, "<": v < self.value,
                "<=": v <= self.value}[self.op]


def _refine(t, factors) -> RefineSpec:
    if not isinstance(t, dict):
        raise InputTypeError(f"`refine` must be a table, got {_show(t)}")
    _keys("refine", t, ("factor", "metric", "op", "value", "tol", "max_evals"))
    for k in ("factor", "metric", "op", "value", "tol"):
        if k not in t:
            raise InputError(f"`refine.{k}` is required")
    names = [f.name for f in factors]
    fac = _str("refine.factor", t["factor"], names)
    angle = next(f.angle for f in factors if f.name == fac)
    metric = _metric("refine.metric", t["metric"], numeric=True)
    op = _str("refine.op", t["op"], (">", ">=", "<", "<="))
    value = _number("refine.value", t["value"])
    tol = _number("refine.tol", t["tol"], angle=angle)
    if not tol > 0:
        raise InputError(f"`refine.tol` must be > 0, got {tol!r}")
    max_evals = _int("refine.max_evals", t.get("max_evals", 30), 1, 1000)
    return RefineSpec(fac, metric, op, value, tol, max_evals)


def _read(source) -> tuple[str, FsPath | None]:
    if isinstance(source, os.PathLike) or (isinstance(source, str) and "\n" not in source):
        file = FsPath(source).expanduser()
        if isinstance(source, str) and not file.suffix and source in BUNDLED:
            file = BUNDLED[source]
        try:
            return file.read_text(encoding="utf-8"), file
        except FileNotFoundError:
            raise InputError(f"study file {str(source)!r} not found (bundled studies: "
                             f"{', '.join(BUNDLED)})") from None
        except OSError as e:
            raise InputError(f"study file {str(source)!r} cannot be read: "
                             f"{e.strerror or e}") from None
    if isinstance(source, str):
        return source, None
    raise InputTypeError(f"`source` must be a TOML file path or TOML text, got "
                         f"{type(source).__name__}")


def load_study(source: str | os.PathLike) -> Study:
    """Read and validate a study.

    Parameters
    ----------
    source : str or os.PathLike
        A TOML file, the name of a bundled study (:data:`BUNDLED`), or TOML text
        (a string containing a newline).

    Returns
    -------
    Study

    Raises
    ------
    InputError, InputTypeError
        Naming the key path, the bad value and what is allowed (see the module notes).
    """
    from ..design.actuation import actuation_choices
    from ..models.registry import ModelLoadError, is_user_model, resolve_model

    text, file = _read(source)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        where = f" in {str(file)!r}" if file is not None else ""
        raise InputError(f"the study{where} is not valid TOML: {e}") from None
    _keys("", doc, ("study", "params", "factors", "doe", "actuation", "paths", "metrics",
                    "settings", "optimise", "flexure", "refine"))
    if "study" not in doc:
        raise InputError("a study needs a [study] table with `name` and `model`")
    st = doc["study"]
    _keys("study", st, ("name", "model", "description", "actuation", "metrics"))
    for k in ("name", "model"):
        if k not in st:
            raise InputError(f"`study.{k}` is required")
    name = _str("study.name", st["name"])
    if not _NAME.match(name):
        raise InputError(f"`study.name` must be letters, digits, '_', '-', '.' (starting with "
                         f"a letter or digit), got {name!r}")
    description = _str("study.description", st.get("description", ""))

    # --- the model -------------------------------------------------------------------
    model = _str("study.model", st["model"]).strip()
    if is_user_model(model) and file is not None:
        f_text, _, cls = model.rpartition(":")
        f_path = FsPath(f_text).expanduser()
        if not f_path.is_absolute():
            model = f"{(file.parent / f_path).resolve()}:{cls}"
    try:
        spec = resolve_model(model)
    except ModelLoadError as e:
        from ..models.registry import MODELS
        if not is_user_model(model):
            raise InputError(f"`study.model` = {st['model']!r} is not a known model (known: "
                             f"{', '.join(MODELS)}; or a user model FILE.py:ClassName)"
                             ) from None
        raise InputError(f"`study.model`: {e}") from None
    param_names = tuple(spec.cls.param_names)
    angle_params = frozenset(spec.angle_params)

    # --- params ----------------------------------------------------------------------
    raw_params = doc.get("params", {})
    _keys("params", raw_params, param_names)
    params = {k: _number(f"params.{k}", v, angle=k in angle_params)
              for k, v in raw_params.items()}
    try:
        mech = spec.cls(**params)
    except (ValueError, TypeError) as e:
        raise InputError(f"`params`: invalid parameter for model {model}: {e}") from None

    # --- actuation, metrics (top level or in [study]) -----------------------------------
    def either(key, default):
        if key in doc and key in st:
            raise InputError(f"`{key}` is given both at the top level and in [study]")
        if key in st:
            return st[key], f"study.{key}"
        return doc.get(key, default), key

    raw_act, where_act = either("actuation", "all")
    if raw_act == ["all"]:
        raw_act = "all"
    if isinstance(raw_act, str):
        if raw_act.strip() != "all":
            raw_act = [raw_act]
        else:
            raw_act = "all"
    if raw_act != "all":
        if not isinstance(raw_act, list) or not raw_act:
            raise InputTypeError(f"`{where_act}` must be \"all\" or a non-empty list of choices, "
                                 f"got {_show(raw_act)}")
        for i, c in enumerate(raw_act):
            if not (isinstance(c, str) or (isinstance(c, list) and c and
                                           all(isinstance(j, str) for j in c))):
                raise InputTypeError(f"`{where_act}[{i}]` must be a choice such as "
                                     f"\"t11,t12,t13\", \"first\" or a list of joint names, "
                                     f"got {_show(c)}")
            try:
                actuation_choices(mech, c if isinstance(c, str) else [c])
            except (InputError, InputTypeError) as e:
                raise InputError(f"`{where_act}[{i}]` = {c!r}: {e}") from None
    raw_metrics, where_m = either("metrics", [])
    if isinstance(raw_metrics, str):
        raw_metrics = [raw_metrics]
    if not isinstance(raw_metrics, list):
        raise InputTypeError(f"`{where_m}` must be a list of metric names, got "
                             f"{_show(raw_metrics)}")
    metrics = tuple(_metric(f"{where_m}[{i}]", m) for i, m in enumerate(raw_metrics))
    if len(set(metrics)) != len(metrics):
        raise InputError(f"`{where_m}` names a metric twice: {list(metrics)}")

    # --- paths -----------------------------------------------------------------------
    pspecs = spec.path_specs()
    raw_paths = doc.get("paths", [])
    if not isinstance(raw_paths, list):
        raise InputTypeError(f"`paths` must be an array of tables [[paths]], got "
                             f"{_show(raw_paths)}")
    paths, path_angles = [], []
    for i, p in enumerate(raw_paths):
        w = f"paths[{i}]"
        if not isinstance(p, dict):
            raise InputTypeError(f"`{w}` must be a table, got {_show(p)}")
        if "name" not in p:
            raise InputError(f"`{w}.name` is required (paths of model {model}: "
                             f"{', '.join(pspecs)})")
        pname = _str(f"{w}.name", p["name"])
        if pname not in pspecs:
            raise InputError(f"`{w}.name` = {pname!r} is not a path of model {model} (its "
                             f"paths: {', '.join(pspecs) or 'none'})")
        ps = pspecs[pname]
        coords = [c for c in ("rho", "phi", "z") if c in ps.fixed and c != ps.lam]
        _keys(w, p, ("name", *coords, "params", "lam", "lam0", "work", "stroke"))
        given = {}
        for c in coords:
            if c in p:
                given[c] = p[c]
        extra = p.get("params", {})
        if not isinstance(extra, dict):
            raise InputTypeError(f"`{w}.params` must be a table, got {_show(extra)}")
        allowed = [k for k in ps.fixed if k != ps.lam]
        _keys(f"{w}.params", extra, allowed)
        for k, v in extra.items():
            if k in given:
                raise InputError(f"`{w}.params.{k}` repeats `{w}.{k}`")
            given[k] = v
        # every fixed parameter written out (the path's defaults included), so that a
        # path written with or without its defaults is the same design (the same key)
        fixed = {k: float(d) for k, d in ps.fixed.items()
                 if d is not None and k != ps.lam and isinstance(d, (int, float))}
        for k, v in given.items():
            where = f"{w}.{k}" if k in coords and k in p else f"{w}.params.{k}"
            fixed[k] = _number(where, v, angle=k in ps.angle_fixed or k == "phi")
        lam_angle = _lam_is_angle(ps, pspecs, pname, fixed)
        kw = {}
        for k in ("lam0", "work"):
            if k in p:
                kw[k] = _number(f"{w}.{k}", p[k], angle=lam_angle)
        for k in ("lam", "stroke"):
            if k in p:
                kw[k] = _pair(f"{w}.{k}", p[k], angle=lam_angle)
        try:
            choice = PathChoice(pname, fixed, **kw)
        except (InputError, InputTypeError) as e:
            raise InputError(f"`{w}`: {e}") from None
        missing = [k for k, d in ps.fixed.items() if d is None and k not in given and k != ps.lam]
        if missing:
            raise InputError(f"`{w}` (path {pname}) needs `{missing[0]}` (its parameters: "
                             f"{', '.join(allowed)})")
        paths.append(choice)
        path_angles.append((ps, lam_angle))

    # --- factors ---------------------------------------------------------------------
    raw_doe = doc.get("doe")
    doe = None
    if raw_doe is not None:
        _keys("doe", raw_doe, ("sampler", "n", "seed"))
        sampler = _str("doe.sampler", raw_doe.get("sampler", "lhs"), ("lhs", "sobol"))
        if "n" not in raw_doe:
            raise InputError("`doe.n` is required (the number of joint samples)")
        n = _int("doe.n", raw_doe["n"], 1)
        if sampler == "sobol" and n & (n - 1):
            raise InputError(f"`doe.n` must be a power of 2 for the sobol sampler, got {n}")
        doe = {"sampler": sampler, "n": n, "seed": _int("doe.seed", raw_doe.get("seed", 0), 0)}
    raw_factors = doc.get("factors", {})
    if not isinstance(raw_factors, dict):
        raise InputTypeError(f"`factors` must be a table of [factors.NAME] tables, got "
                             f"{_show(raw_factors)}")
    factors, targets = [], {}
    for fname, t in raw_factors.items():
        w = f"factors.{fname}"
        if not _NAME.match(fname):
            raise InputError(f"factor name {fname!r} must be letters, digits, '_', '-', '.'")
        _keys(w, t, ("target", "levels", "range", "n", "sampler", "seed"))
        target, angle = _target(w, t.get("target", fname), fname, "target" in t, param_names,
                                angle_params, paths, path_angles, pspecs)
        if target in targets:
            raise InputError(f"`{w}` sets the same quantity as factor {targets[target]!r}")
        if target[0] == "param" and target[1] in params:
            raise InputError(f"`{w}` varies `{target[1]}`, which [params] fixes: remove one "
                             f"of them")
        targets[target] = fname
        if ("levels" in t) == ("range" in t):
            raise InputError(f"`{w}` needs either `levels = [...]` or `range = [lo, hi]`")
        if "levels" in t:
            for k in ("n", "sampler", "seed"):
                if k in t:
                    raise InputError(f"`{w}.{k}` goes with `range`, not `levels`")
            lv = t["levels"]
            if not isinstance(lv, list) or not lv:
                raise InputTypeError(f"`{w}.levels` must be a non-empty list of numbers, got "
                                     f"{_show(lv)}")
            levels = tuple(_number(f"{w}.levels[{i}]", v, angle=angle) for i, v in enumerate(lv))
            if len(set(levels)) != len(levels):
                raise InputError(f"`{w}.levels` repeats a value: {lv!r}")
            factors.append(Factor(fname, target, levels=levels, angle=angle))
            continue
        rng = _pair(f"{w}.range", t["range"], angle=angle)
        if doe is not None:
            for k in ("n", "sampler", "seed"):
                if k in t:
                    raise InputError(f"`{w}.{k}`: the range factors are sampled jointly by "
                                     f"[doe]; remove `{w}.{k}` or the [doe] table")
            factors.append(Factor(fname, target, range=rng, angle=angle))
            continue
        if "n" not in t:
            raise InputError(f"`{w}.n` is required with `range` (the number of samples)")
        n = _int(f"{w}.n", t["n"], 1)
        sampler = _str(f"{w}.sampler", t.get("sampler", "grid"), SAMPLERS)
        if sampler == "sobol" and n & (n - 1):
            raise InputError(f"`{w}.n` must be a power of 2 for the sobol sampler, got {n}")
        seed = _int(f"{w}.seed", t.get("seed", 0), 0)
        factors.append(Factor(fname, target, range=rng, n=n, sampler=sampler, seed=seed,
                              angle=angle))
    if doe is not None and not any(f.range is not None for f in factors):
        raise InputError("`doe` samples the range factors jointly, but no factor has a range")

    # --- settings ----------------------------------------------------------------------
    raw_set = doc.get("settings", {})
    fields = tuple(Settings.__dataclass_fields__)
    _keys("settings", raw_set, fields)
    skw = {}
    for k, v in raw_set.items():
        default = Settings.__dataclass_fields__[k].default
        # integers and strings are checked by Settings itself; numbers may be "NNdeg"
        skw[k] = _number(f"settings.{k}", v, angle=k == "workspace_grid") \
            if isinstance(default, float) else v
    try:
        settings = Settings(**skw)
    except (InputError, InputTypeError) as e:
        msg = str(e)
        for k in fields:
            msg = msg.replace(f"`{k}`", f"`settings.{k}`")
        raise type(e)(msg) from None

    if "optimise" in doc:
        # with no [[paths]], the designs run on the model's default path: path 0
        opt_paths = paths or [PathChoice(next(iter(pspecs)))] if pspecs else paths
        optimise = _optimise(doc["optimise"], factors, opt_paths)
    else:
        optimise = None
    flexure = doc.get("flexure")
    if flexure is not None and not isinstance(flexure, dict):
        raise InputTypeError(f"`flexure` must be a table, got {_show(flexure)}")
    if flexure is not None and "apply_to" in flexure and \
            flexure["apply_to"] not in FLEXURE_APPLY_TO:
        raise InputError(f"`flexure.apply_to` must be one of "
                         f"{', '.join(map(repr, FLEXURE_APPLY_TO))}, got "
                         f"{_show(flexure['apply_to'])}")

    study = Study(name=name, model=model, source=text, params=params, factors=tuple(factors),
                  actuation=raw_act if raw_act == "all" else tuple(
                      c if isinstance(c, str) else ",".join(c) for c in raw_act),
                  paths=tuple(paths), metrics=metrics, settings=settings, optimise=optimise,
                  description=description, doe=doe, flexure=flexure, file=file,
                  refine=_refine(doc["refine"], factors) if "refine" in doc else None)
    # every design must be well formed (e.g. a path factor's value inside its window,
    # a stroke containing the working point)
    for point in study._points():
        try:
            study.design_at(point)
        except (InputError, InputTypeError) as e:
            at = ", ".join(f"{k} = {v:.6g}" for k, v in point.items())
            raise InputError(f"the design at {at} is invalid: {e}") from None
    return study


def _lam_is_angle(ps, pspecs, pname, fixed) -> bool:
    """Whether the path parameter of path ``pname`` is an angle (``deg`` accepted)."""
    if ps.lam_angle is not None:
        return bool(ps.lam_angle)
    try:
        kwargs = {k: (fixed[k] if k in fixed else d) for k, d in ps.fixed.items()}
        if any(v is None for v in kwargs.values()):
            return False
        return ps.is_angle(ps.make(**kwargs))
    except Exception:  # noqa: BLE001  (a user's path constructor: no angle then)
        return False


def _target(w, raw, fname, explicit, param_names, angle_params, paths, path_angles, pspecs):
    """``(target, angle)`` of a factor."""
    if not isinstance(raw, str):
        raise InputTypeError(f"`{w}.target` must be a string (a model parameter or "
                             f"paths.NAME.KEY), got {_show(raw)}")
    if not raw.startswith("paths."):
        if raw not in param_names:
            what = f"`{w}.target` = {raw!r}" if explicit else f"factor {fname!r}"
            raise InputError(f"{what} is not a parameter of the model (parameters: "
                             f"{', '.join(param_names)}; or target = \"paths.NAME.KEY\" for a "
                             f"path's parameter, lam0 or work)")
        return ("param", raw), raw in angle_params
    parts = raw.split(".")
    if len(parts) != 3:
        raise InputError(f"`{w}.target` = {raw!r} must be paths.NAME.KEY or paths.INDEX.KEY")
    _, which, key = parts
    if not paths:
        raise InputError(f"`{w}.target` = {raw!r} refers to a path, but the study has no "
                         f"[[paths]]")
    i = _path_index(f"{w}.target", int(which) if which.isdigit() else which, paths)
    ps, lam_angle = path_angles[i]
    keys = [k for k in ps.fixed if k != ps.lam] + ["lam0", "work"]
    if key not in keys:
        raise InputError(f"`{w}.target` = {raw!r}: {key!r} is not a parameter of path "
                         f"{paths[i].name} (allowed: {', '.join(keys)})")
    if key in ("lam0", "work"):
        angle = lam_angle
    else:
        angle = key in ps.angle_fixed or key == "phi"
    return ("path", i, key), angle
