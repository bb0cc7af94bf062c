r"""The evaluation of one design: a model, its parameters, actuation choices, paths, metrics.

A :class:`Design` says *what* to evaluate (a model of the registry or a user
model ``FILE.py:Class``, its parameter values, the actuation choices, the
paths and the metrics asked for); :class:`Settings` says *how* (the engine's
order, accuracy and budgets, the workspace grid). :func:`evaluate_design`
computes a :class:`DesignResult` (one row per actuation choice x path, and a
ranking of the choices per path); :func:`design_key` is the content hash of
everything that determines that result, so that a study never computes an
evaluation twice (the store of :mod:`studies` is keyed by it).

What a row describes
--------------------
For each path the diagram is explored as ``flexkin metrics`` does (same
default window, start value and start state: for the 3-US on the vertical
path the Appendix B screw motion family ``plus_zero`` rising from the planar
configuration, on the self-motion circle the closed-form gyration, elsewhere
the screw-motion pose continued along the radial line) and evaluated by
:func:`design.metrics.evaluate`. A diagram has many working configurations
(every branch crossing the working value); a row describes **one**, chosen
deterministically:

* the *start configuration* is the curve through the start state of the
  exploration, i.e. the assembly mode the designer starts from: the branch
  leaving the start point with ``lam`` increasing joined, at the start point,
  with the branch leaving it with ``lam`` decreasing (lowest branch ids if
  several leave a singular start); on a closed branch (a periodic path) the
  other direction is the branch's return to the start, followed backwards
  from its end, and the two are cut at the choice's first event inside the
  branch, so that the curve is covered once (with no event on it: cut halfway,
  the stroke is then the whole closed curve, its ends named ``"one turn"``).
  The start point is a junction, not a stroke end: the stroke through it is
  two-sided;
* the *working configuration* is the crossing of the working value ``work``
  (default: the start value ``lam0``) on that curve nearest to the start point
  in arc-length (ties: the side of increasing ``lam``), i.e. the
  configuration the mechanism reaches from its start along the path;
* its stroke is, as in :func:`design.metrics.evaluate`, the usable stroke
  between the events around the working point (folds, parallel singularities
  of the choice, bifurcation points, ends of the branches), or the given
  ``stroke`` on the monotone piece of ``lam`` through the working point
  (flagged when a fold or a branch end comes first); the actuator range is the
  largest range of an actuated joint over the stroke (801 samples per piece,
  as there), the amplification ``|dlam/ds| / max_a |dtheta_a/ds|`` at the
  working point.

Choices are ranked per path (rank 1 = best) by the criterion of
:func:`design.metrics.evaluate` (``Settings.criterion``): the feasible ones
(no flag, no parallel singularity and no bifurcation point strictly inside the
stroke) first, then the larger amplification (or the smaller actuator range),
then the smaller actuator range; equal keys (12 significant digits) share a
rank.

The workspace metrics (``per_row=False`` in :data:`METRICS`) are one value per
design (:func:`design.reachable.workspace` on the grid of ``Settings``), repeated
on every row; they are computed only when asked for. When only such metrics
are asked for, no diagram is explored and the result has one row with
``actuation = path = ""``.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path as FsPath

import numpy as np

from ._json import json_ready
from ..errors import InputError, InputTypeError, NumericalError

__all__ = ["PathChoice", "Settings", "Design", "MetricInfo", "METRICS", "DEFAULT_METRICS",
           "DesignResult", "design_key", "evaluate_design", "model_source", "workspace_values",
           "LOWER_PART_MIN_LINES"]

MAX_ORDER = 60  # as the command line


# --- metrics --------------------------------------------------------------------------
@dataclass(frozen=True)
class MetricInfo:
    """What a metric of :data:`METRICS` is.

    Attributes
    ----------
    description : str
        One line.
    unit : str
        ``"lam"`` (the path parameter's unit: a length on the vertical path,
        rad on the circle), ``"rad"``, ``"length^3"``, ``""`` (dimensionless or
        a count), ...
    better : {"max", "min", None}
        Which way is better (``None``: descriptive).
    per_row : bool
        ``True``: one value per actuation choice x path; ``False``: one value
        per design (the workspace), repeated on every row.
    """

    description: str
    unit: str = ""
    better: str | None = None
    per_row: bool = True


METRICS: dict[str, MetricInfo] = {
    "working_lam": MetricInfo("working value of the path parameter", "lam"),
    "working_branch": MetricInfo("diagram branch(es) of the working configuration's stroke, "
                                 "'a+b' when it passes the start point", ""),
    "amplification": MetricInfo("|dlam/dtheta| of the most-moving actuator at the working "
                                "point (path motion per unit actuator motion)", "lam/rad",
                                "max"),
    "stroke_lo": MetricInfo("lower end of the stroke", "lam"),
    "stroke_hi": MetricInfo("upper end of the stroke", "lam"),
    "stroke_length": MetricInfo("stroke_hi - stroke_lo", "lam", "max"),
    "stroke_ends": MetricInfo("what bounds the stroke below .. above", ""),
    "actuator_range": MetricInfo("largest range of an actuated joint over the stroke", "rad",
                                 "min"),
    "max_joint_range": MetricInfo("largest range of any joint, passive ones included, over "
                                  "the stroke (the rotation a flexure hinge must allow)", "rad",
                                  "min"),
    "stroke_ratio": MetricInfo("stroke_length / actuator_range (mean amplification over "
                               "the stroke)", "lam/rad", "max"),
    "n_parallel_singularities": MetricInfo("parallel singularities of the choice strictly "
                                           "inside the stroke", "", "min"),
    "n_bifurcations_in_stroke": MetricInfo("bifurcation points strictly inside the stroke",
                                           "", "min"),
    "feasible": MetricInfo("no flag, no parallel singularity and no bifurcation point "
                           "inside the stroke", "", "max"),
    "flag": MetricInfo("why the row is not usable: a given stroke not covered, or a branch "
                       "of the stroke parallel singular throughout ('' if none)", ""),
    "rank": MetricInfo("rank of the choice on the path (1 = best, Settings.criterion)", "",
                       "min"),
    "n_parallel_singularities_diagram": MetricInfo("parallel singularities of the choice in "
                                                   "the whole diagram", "", "min"),
    "n_turning_points": MetricInfo("turning points of the actuated joints (path-restricted "
                                   "parallel singularities) in the whole diagram", "", "min"),
    "n_bifurcations": MetricInfo("bifurcation points of the diagram (any choice)", "", "min"),
    "n_folds": MetricInfo("folds (turning points in lam) of the diagram (any choice)", ""),
    "n_branches": MetricInfo("branches of the diagram", ""),
    "range_factor": MetricInfo("on a periodic path: total joint range of the gyration with "
                               "no constant joint / that with the most (Section 4.3); None "
                               "otherwise", ""),
    # the workspace (design.reachable.workspace), one value per design
    "workspace_volume": MetricInfo("volume of the reachable workspace of the output point",
                                   "length^3", "max", per_row=False),
    "workspace_volume_error": MetricInfo("error estimate of workspace_volume (coarse level)",
                                         "length^3", "min", per_row=False),
    "z_max": MetricInfo("highest reachable z", "length", "max", per_row=False),
    "rho_max": MetricInfo("largest radius of a reachable line", "length", "max",
                          per_row=False),
    "n_parts_G": MetricInfo("connected parts of the workspace of G (z > 0)", "",
                            per_row=False),
    "n_parts_assembly": MetricInfo("connected parts in configuration space (assembly modes)",
                                   "", per_row=False),
    "lower_volume": MetricInfo("volume of the G parts not holding the highest point "
                               "(upper == False), 0 if none", "length^3", per_row=False),
    "lower_volume_share": MetricInfo("lower_volume / workspace_volume (0 on an empty "
                                     "workspace)", "", per_row=False),
    "lower_part_share": MetricInfo("volume of the largest G part not holding the highest "
                                   "point over workspace_volume, 0 if that part crosses fewer "
                                   "than LOWER_PART_MIN_LINES lines of the grid or the "
                                   "workspace is empty: `flexkin workspace --scan`'s "
                                   "separate-part fraction, so that lower_part_share >= 0.01 "
                                   "is the scan's predicate at its defaults", "",
                                   per_row=False),
}
"""Every metric a design can be asked for, by name (see :class:`MetricInfo`)."""

LOWER_PART_MIN_LINES = 2
"""Fewest grid lines the largest lower part must cross to count in ``lower_part_share``
(the ``min_lines`` default of :func:`design.reachable_scan.scan_workspace`: a part seen
on a single line is below the grid's resolution)."""

DEFAULT_METRICS: tuple = tuple(k for k, v in METRICS.items() if v.per_row)
"""The metrics of ``Design(metrics=())``: every per-row metric (the cheap ones)."""

_CRITERIA = ("amplification", "actuator range")


# --- helpers ---------------------------------------------------------------------------
def _real(where: str, v, *, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise InputTypeError(f"`{where}` must be a number, got {v!r}")
    x = float(v)
    if not math.isfinite(x):
        raise InputError(f"`{where}` must be finite, got {v!r}")
    if positive and not x > 0:
        raise InputError(f"`{where}` must be > 0, got {v!r}")
    return x


def _integer(where: str, v, lo: int, hi: int | None = None) -> int:
    allowed = f"an integer in [{lo}, {hi}]" if hi is not None else f"an integer >= {lo}"
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
        raise InputTypeError(f"`{where}` must be {allowed}, got {v!r}")
    if v < lo or (hi is not None and v > hi):
        raise InputError(f"`{where}` must be {allowed}, got {v!r}")
    return int(v)


def _pairs(where: str, v) -> tuple:
    """``{name: number}`` or ``((name, number), ...)`` -> sorted tuple of (str, float)."""
    if isinstance(v, dict):
        items = list(v.items())
    else:
        try:
            items = [tuple(x) for x in v]
        except TypeError:
            raise InputTypeError(f"`{where}` must be a mapping name -> number, got {v!r}"
                                 ) from None
    out = {}
    for item in items:
        if len(item) != 2 or not isinstance(item[0], str) or not item[0]:
            raise InputTypeError(f"`{where}` must be a mapping name -> number, got {v!r}")
        k, x = item
        if k in out:
            raise InputError(f"`{where}` gives {k!r} twice")
        out[k] = _real(f"{where}.{k}", x)
    return tuple(sorted(out.items()))


def _window(where: str, v) -> tuple | None:
    if v is None:
        return None
    try:
        lo, hi = v
    except (TypeError, ValueError):
        raise InputTypeError(f"`{where}` must be (lo, hi), got {v!r}") from None
    lo, hi = _real(f"{where}[0]", lo), _real(f"{where}[1]", hi)
    if not lo < hi:
        raise InputError(f"`{where}` must satisfy lo < hi, got {v!r}")
    return (lo, hi)


def _known_keys(what: str, d, allowed) -> None:
    if not isinstance(d, dict):
        raise InputTypeError(f"a {what} must be a dict, got {type(d).__name__}")
    bad = [k for k in d if k not in allowed]
    if bad:
        raise InputError(f"unknown key {bad[0]!r} in a {what} (allowed: {', '.join(allowed)})")


def _canonical(obj) -> str:
    """Canonical JSON: sorted keys, no spaces, floats by ``repr`` (exact), no NaN/inf."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


# --- the design ---------------------------------------------------------------------
@dataclass(frozen=True)
class PathChoice:
    """One path of a design, as ``flexkin diagram`` takes it.

    Attributes
    ----------
    name : str
        A path of the model (3-US: ``"vertical"``, ``"circle"``, ``"radial"``;
        a user model: a key of its ``paths``).
    params : tuple of (str, float)
        The fixed parameters of the path (3-US: ``rho``, ``phi``, ``z``; angles
        in radians), sorted by name; a mapping is accepted and normalised.
        Missing ones take the path's defaults.
    lam : (float, float) or None
        Window of the path parameter (``None``: the model's default diagram
        window, as ``flexkin diagram``).
    lam0 : float or None
        Start value (``None``: the path's default, as ``flexkin diagram``).
    work : float or None
        Working value (``None``: ``lam0``).
    stroke : (float, float) or None
        Required stroke containing ``work`` (``None``: the usable stroke).
    """

    name: str
    params: tuple = ()
    lam: tuple | None = None
    lam0: float | None = None
    work: float | None = None
    stroke: tuple | None = None

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.strip():
            raise InputTypeError(f"`path.name` must be a non-empty string, got {self.name!r}")
        object.__setattr__(self, "name", self.name.strip())
        object.__setattr__(self, "params", _pairs("path.params", self.params))
        object.__setattr__(self, "lam", _window("path.lam", self.lam))
        object.__setattr__(self, "stroke", _window("path.stroke", self.stroke))
        for key in ("lam0", "work"):
            v = getattr(self, key)
            if v is not None:
                object.__setattr__(self, key, _real(f"path.{key}", v))
        if self.lam is not None:
            for key in ("lam0", "work"):
                v = getattr(self, key)
                if v is not None and not self.lam[0] <= v <= self.lam[1]:
                    raise InputError(f"`path.{key}` = {v!r} is outside the window `path.lam` = "
                                     f"{list(self.lam)}")
        if self.stroke is not None:
            w = self.work if self.work is not None else self.lam0
            if w is not None and not self.stroke[0] < w < self.stroke[1]:
                raise InputError(f"`path.stroke` = {list(self.stroke)} must contain the working "
                                 f"point {w!r} strictly")

    @property
    def label(self) -> str:
        """``"vertical"`` or ``"circle(rho=5, z=8)"`` (the row's ``path`` column)."""
        if not self.params:
            return self.name
        return f"{self.name}(" + ", ".join(f"{k}={v:.6g}" for k, v in self.params) + ")"

    def to_dict(self) -> dict:
        """JSON-safe; :meth:`from_dict` inverts it."""
        return {"name": self.name, "params": dict(self.params),
                "lam": list(self.lam) if self.lam is not None else None, "lam0": self.lam0,
                "work": self.work,
                "stroke": list(self.stroke) if self.stroke is not None else None}

    @classmethod
    def from_dict(cls, d: dict) -> "PathChoice":
        _known_keys("path", d, cls.__dataclass_fields__)
        if "name" not in d:
            raise InputError("a path needs `name`")
        return cls(name=d["name"], params=d.get("params") or (), lam=d.get("lam"),
                   lam0=d.get("lam0"), work=d.get("work"), stroke=d.get("stroke"))


@dataclass(frozen=True)
class Settings:
    """Everything besides the design that determines an evaluation (validated).

    Attributes
    ----------
    order : int
        Truncation order of the ANM series, in [2, 60] (default 20).
    eps : float
        Accuracy threshold of the step length, > 0 (default 1e-6).
    residual_tol : float
        Residual max-norm above which a step end is corrected by Newton, > 0
        (default 1e-10).
    max_steps : int
        Steps per branch, >= 1 (default 1000).
    max_branches : int
        Budget of traced branches per diagram, >= 1 (default 200).
    criterion : {"amplification", "actuator range"}
        Ranking criterion (see :func:`design.metrics.evaluate`).
    workspace_grid : float
        Azimuth step of the workspace grid (rad, ``WorkspaceOptions.dphi``),
        in (0, pi] (default 10 degrees: a coarse grid, some tens of seconds
        for the 3-US; the paper's is 2 degrees).
    workspace_n_rho : int
        Initial uniform radial steps of the workspace grid, >= 2 (default 16).
    workspace_rho_tol : float
        Smallest radial cell of its bisection (length), > 0 (default 0.02).
    workspace_seed : int
        Seed of the workspace's multi-start guesses, >= 0 (default 0).
    """

    order: int = 20
    eps: float = 1e-6
    residual_tol: float = 1e-10
    max_steps: int = 1000
    max_branches: int = 200
    criterion: str = "amplification"
    workspace_grid: float = math.radians(10.0)
    workspace_n_rho: int = 16
    workspace_rho_tol: float = 0.02
    workspace_seed: int = 0

    def __post_init__(self):
        _integer("order", self.order, 2, MAX_ORDER)
        object.__setattr__(self, "order", int(self.order))
        for key in ("eps", "residual_tol", "workspace_grid", "workspace_rho_tol"):
            object.__setattr__(self, key, _real(key, getattr(self, key), positive=True))
        if self.workspace_grid > math.pi:
            raise InputError(f"`workspace_grid` must be an azimuth step in (0, pi] rad, got "
                             f"{self.workspace_grid!r}")
        for key, lo in (("max_steps", 1), ("max_branches", 1), ("workspace_n_rho", 2),
                        ("workspace_seed", 0)):
            object.__setattr__(self, key, _integer(key, getattr(self, key), lo))
        if self.criterion not in _CRITERIA:
            raise InputError(f"`criterion` must be one of {', '.join(map(repr, _CRITERIA))}, "
                             f"got {self.criterion!r}")

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}

    @classmethod
    def from_dict(cls, d: dict) -> "Settings":
        _known_keys("settings", d, cls.__dataclass_fields__)
        return cls(**d)

    def workspace_options(self):
        """The :class:`design.reachable.WorkspaceOptions` of the workspace metrics."""
        from .reachable import WorkspaceOptions
        return WorkspaceOptions(dphi=self.workspace_grid, n_rho=self.workspace_n_rho,
                                rho_tol=self.workspace_rho_tol, seed=self.workspace_seed)


def _actuation(v):
    if isinstance(v, str):
        s = v.strip()
        if not s:
            raise InputError("`actuation` must be 'all' or a list of choices, got ''")
        return "all" if s == "all" else (s,)
    try:
        items = list(v)
    except TypeError:
        raise InputTypeError(f"`actuation` must be 'all' or a list of choices, got {v!r}"
                             ) from None
    if not items:
        raise InputError("`actuation` must name at least one choice, got an empty list")
    out = []
    for c in items:
        if isinstance(c, str):
            s = ",".join(j.strip() for j in c.split(",") if j.strip())
        else:
            try:
                joints = [str(j).strip() for j in c]
            except TypeError:
                raise InputTypeError(f"`actuation` choice {c!r} must be joint names") from None
            s = ",".join(joints)
        if not s:
            raise InputError(f"`actuation` choice {c!r} is empty")
        out.append(s)
    return tuple(out)


@dataclass(frozen=True)
class Design:
    """One design to evaluate (see the module notes).

    Attributes
    ----------
    model : str
        A model name of :data:`models.registry.MODELS` (``"three-us"``,
        ``"four-bar"``) or a user model ``"FILE.py:ClassName"``.
    params : tuple of (str, float)
        Parameter values (angles in radians), sorted by name; a mapping is
        accepted and normalised. Missing ones take the model's defaults.
    actuation : "all" or tuple of str
        The actuation choices, as :func:`design.actuation.actuation_choices`
        takes them: ``"all"``, or choices such as ``"t11,t12,t13"``,
        ``"first"``, ``"second"`` (a choice given as a list of joint names is
        normalised to the comma-separated string).
    paths : tuple of PathChoice
        ``()``: the model's default path with its defaults.
    metrics : tuple of str
        Names of :data:`METRICS`; ``()``: :data:`DEFAULT_METRICS`.
    """

    model: str
    params: tuple = ()
    actuation: tuple | str = "all"
    paths: tuple = ()
    metrics: tuple = ()

    def __post_init__(self):
        if not isinstance(self.model, str) or not self.model.strip():
            raise InputTypeError(f"`model` must be a non-empty string, got {self.model!r}")
        object.__setattr__(self, "model", self.model.strip())
        object.__setattr__(self, "params", _pairs("params", self.params))
        object.__setattr__(self, "actuation", _actuation(self.actuation))
        paths = self.paths
        if isinstance(paths, (PathChoice, dict)):
            paths = (paths,)
        try:
            paths = tuple(PathChoice.from_dict(p) if isinstance(p, dict) else p for p in paths)
        except TypeError:
            raise InputTypeError(f"`paths` must be a sequence of PathChoice, got {self.paths!r}"
                                 ) from None
        for p in paths:
            if not isinstance(p, PathChoice):
                raise InputTypeError(f"`paths` must hold PathChoice objects, got {p!r}")
        labels = [p.to_dict() for p in paths]
        if len({_canonical(x) for x in labels}) != len(labels):
            raise InputError("`paths` lists the same path twice")
        object.__setattr__(self, "paths", paths)
        metrics = (self.metrics,) if isinstance(self.metrics, str) else tuple(self.metrics)
        for m in metrics:
            if m not in METRICS:
                raise InputError(f"unknown metric {m!r} in `metrics` (known: "
                                 f"{', '.join(METRICS)})")
        if len(set(metrics)) != len(metrics):
            raise InputError(f"`metrics` names a metric twice: {list(metrics)}")
        object.__setattr__(self, "metrics", metrics)

    @property
    def requested(self) -> tuple:
        """The metrics computed: :attr:`metrics`, or :data:`DEFAULT_METRICS`."""
        return self.metrics or DEFAULT_METRICS

    def to_dict(self) -> dict:
        """JSON-safe; :meth:`from_dict` inverts it."""
        return {"model": self.model, "params": dict(self.params),
                "actuation": self.actuation if isinstance(self.actuation, str)
                else list(self.actuation),
                "paths": [p.to_dict() for p in self.paths], "metrics": list(self.metrics)}

    @classmethod
    def from_dict(cls, d: dict) -> "Design":
        _known_keys("design", d, cls.__dataclass_fields__)
        if "model" not in d:
            raise InputError("a design needs `model`")
        return cls(model=d["model"], params=d.get("params") or (),
                   actuation=d.get("actuation", "all"),
                   paths=tuple(PathChoice.from_dict(p) for p in d.get("paths") or ()),
                   metrics=tuple(d.get("metrics") or ()))


# --- the key ------------------------------------------------------------------------
def _user_file(model: str) -> FsPath | None:
    from ..models.registry import is_user_model
    if not is_user_model(model):
        return None
    return FsPath(model.rpartition(":")[0]).expanduser()


def model_source(model: str) -> str:
    """The source text that defines ``model``: the module file of its mechanism class
    (a registry model), or the user's ``FILE.py``.

    Raises
    ------
    InputError
        Unknown model name (the message lists the known ones) or a missing file.
    """
    from ..models.registry import MODELS
    file = _user_file(model)
    if file is None:
        if model not in MODELS:
            raise InputError(f"unknown model {model!r} (known models: {', '.join(MODELS)}; "
                             f"or a user model FILE.py:ClassName)")
        src = inspect.getsourcefile(MODELS[model].cls)
        if src is None:  # pragma: no cover - the bundled models are source files
            raise InputError(f"the source of model {model!r} cannot be found")
        file = FsPath(src)
    try:
        return file.read_text(encoding="utf-8")
    except OSError as e:
        raise InputError(f"model file {str(file)!r} cannot be read: {e.strerror or e} "
                         f"(model {model!r})") from None


def _num(v):
    return float(v) if isinstance(v, (int, float, np.integer, np.floating)) and \
        not isinstance(v, bool) else v


def _canonical_design(design: Design) -> dict:
    """``design.to_dict()`` with what the evaluation fills in written out: every model
    parameter (given or default), the default path when none is given, every fixed path
    parameter (given or default) and the default metrics, so that a design written with
    or without its defaults has one key. A design that does not resolve (an unknown
    parameter, say) keeps its literal form: its evaluation fails and is stored as such."""
    d = design.to_dict()
    d["metrics"] = list(design.requested)
    try:
        spec, mech = _resolve(design)
        d["params"] = {str(k): _num(v) for k, v in mech.params.items()}
        pspecs = spec.path_specs()
    except (InputError, InputTypeError):
        return d
    paths = list(design.paths) or ([PathChoice(next(iter(pspecs)))] if pspecs else [])
    out = []
    for c in paths:
        pd_ = c.to_dict()
        ps = pspecs.get(c.name)
        if ps is not None:
            full = {k: _num(v) for k, v in ps.fixed.items() if v is not None}
            full.update({k: _num(v) for k, v in pd_["params"].items()})
            pd_["params"] = full
        out.append(pd_)
    d["paths"] = out
    return d


def design_key(design: Design, settings: Settings) -> str:
    """Content hash of everything that determines ``evaluate_design(design, settings)``.

    The hex SHA-256 of the canonical JSON (sorted keys, floats written by
    ``repr``, hence exact) of the design with its defaults written out (every model
    parameter, the default path, every fixed path parameter, the default metrics: the
    same design written with or without them has one key), ``settings.to_dict()``,
    ``flexkin.__version__`` and the model's source text (:func:`model_source`:
    editing a user model file changes the key).
    """
    from .. import __version__
    if not isinstance(design, Design):
        raise InputTypeError(f"`design` must be a Design, got {type(design).__name__}")
    if not isinstance(settings, Settings):
        raise InputTypeError(f"`settings` must be a Settings, got {type(settings).__name__}")
    text = _canonical({"format": "flexkin-design/1", "design": _canonical_design(design),
                       "settings": settings.to_dict(), "flexkin": __version__,
                       "model_source": model_source(design.model)})
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


# --- the result ---------------------------------------------------------------------
def _plain(v):
    """JSON-ready scalars (numpy -> Python; NaN -> None; inf kept as float)."""
    return json_ready(v)


@dataclass
class DesignResult:
    """The result of :func:`evaluate_design`.

    Attributes
    ----------
    key : str
        :func:`design_key` of the evaluation.
    rows : list of dict
        One per actuation choice x path (paths in the design's order, choices
        in :func:`design.actuation.actuation_choices` order): ``actuation``
        (``"t11,t12,t13"``), ``path`` (:attr:`PathChoice.label`) and one entry
        per requested metric (float, int, bool, str or ``None``; an unbounded
        amplification is ``inf``).
    ranking : list of dict
        One per path x choice: ``path``, ``actuation``, ``rank`` (1 = best on
        that path), ``feasible``, ``score`` (the criterion's value).
    seconds : float
        Wall time of the evaluation (the only field that varies between runs).
    meta : dict
        ``model``, ``mechanism`` (label), ``params`` (all, defaults included),
        ``flexkin``, ``paths`` (per path: the built path, window, start value,
        how the start was found, the diagram's counts), ``workspace`` (its
        summary, if computed).
    """

    key: str
    rows: list
    ranking: list
    seconds: float
    meta: dict = field(default_factory=dict)

    def to_json(self) -> str:
        """JSON text (keys sorted; ``inf`` written as ``Infinity``, which
        :meth:`from_json` and Python's :mod:`json` read back)."""
        return json.dumps({"format": "flexkin-design-result/1", "key": self.key,
                           "rows": _plain(self.rows), "ranking": _plain(self.ranking),
                           "seconds": float(self.seconds), "meta": _plain(self.meta)},
                          sort_keys=True, separators=(",", ":"))

    @classmethod
    def from_json(cls, text: str) -> "DesignResult":
        d = json.loads(text)
        if d.get("format") != "flexkin-design-result/1":
            raise InputError(f"not a flexkin design result (format {d.get('format')!r})")
        return cls(key=d["key"], rows=d["rows"], ranking=d["ranking"],
                   seconds=float(d["seconds"]), meta=d["meta"])


# --- evaluation ---------------------------------------------------------------------
def _resolve(design: Design):
    """``(spec, mechanism)``: the registry entry and the mechanism, validated."""
    from ..models.registry import ModelLoadError, resolve_model
    try:
        spec = resolve_model(design.model)
    except ModelLoadError as e:
        raise InputError(str(e)) from None
    names = tuple(spec.cls.param_names)
    bad = [k for k, _ in design.params if k not in names]
    if bad:
        raise InputError(f"unknown parameter {bad[0]!r} for model {design.model} "
                         f"(parameters: {', '.join(names) or 'none'})")
    try:
        mech = spec.cls(**dict(design.params))
    except (ValueError, TypeError) as e:
        raise InputError(f"invalid parameter for model {design.model}: {e}") from None
    return spec, mech


def _build_path(design: Design, spec, mech, choice: PathChoice):
    """``(pspec, path, window, lam0, work)`` of a :class:`PathChoice` (as ``flexkin
    diagram``'s setup)."""
    from ..models import Path

    paths = spec.path_specs()
    if choice.name not in paths:
        raise InputError(f"unknown path {choice.name!r} for model {design.model} (its paths: "
                         f"{', '.join(paths) or 'none'})")
    pspec = paths[choice.name]
    given = dict(choice.params)
    bad = [k for k in given if k not in pspec.fixed]
    if bad:
        raise InputError(f"unknown parameter {bad[0]!r} of path {choice.name} of model "
                         f"{design.model} (its parameters: {', '.join(pspec.fixed) or 'none'})")
    if pspec.lam is not None and pspec.lam in given:
        raise InputError(f"{pspec.lam!r} is the continuation parameter of path {choice.name}; "
                         f"give `lam0`/`work`/`lam` instead")
    fixed = {}
    for k, default in pspec.fixed.items():
        if k in given:
            fixed[k] = given[k]
        elif default is None:
            raise InputError(f"path {choice.name} of model {design.model} needs the parameter "
                             f"{k!r}")
        else:
            fixed[k] = default
    try:
        path = pspec.make(**fixed)
    except (ValueError, TypeError) as e:
        raise InputError(f"invalid path {choice.label}: {e}") from None
    if not isinstance(path, Path):
        raise InputError(f"path {choice.name!r} of model {design.model} must be built as a "
                         f"flexkin.models.Path, got {type(path).__name__}")
    window = choice.lam
    if window is None:
        window = pspec.default_window(mech, path, diagram=True)
        if window is None:
            raise InputError(f"path {choice.name} of model {design.model} has no default window:"
                             f" give `lam = [lo, hi]`")
        window = tuple(float(v) for v in window)
    if choice.lam0 is not None:
        lam0 = choice.lam0
    elif choice.name == "circle":
        lam0 = math.radians(30.0)  # as flexkin diagram: not a crossing phi = k pi / 3
    elif pspec.lam0 is not None:
        lam0 = float(pspec.lam0)
    else:
        lam0 = 0.0 if window[0] <= 0.0 <= window[1] else 0.5 * (window[0] + window[1])
    if not window[0] <= lam0 <= window[1]:
        raise InputError(f"`lam0` = {lam0:g} of path {choice.label} is outside its window "
                         f"[{window[0]:g}, {window[1]:g}]")
    work = lam0 if choice.work is None else choice.work
    if not window[0] <= work <= window[1]:
        raise InputError(f"`work` = {work:g} of path {choice.label} is outside its window "
                         f"[{window[0]:g}, {window[1]:g}]")
    if choice.stroke is not None and not choice.stroke[0] < work < choice.stroke[1]:
        raise InputError(f"`stroke` = {list(choice.stroke)} of path {choice.label} must contain "
                         f"the working point {path.lam_name} = {work:g}")
    return pspec, path, window, lam0, work


def _start_state(design, spec, mech, path, lam0):
    """The start state as ``flexkin diagram``: the closed-form self-motion on its
    circle, else the model's default start."""
    from ..models.registry import NoStartError
    if hasattr(mech, "self_motion") and path.name == "circle":
        rho, z = float(path.params["rho"]), float(path.params["z"])
        L1, L2 = float(mech.L1), float(mech.L2)
        scale = max(abs(L1), abs(L2), 1.0)
        if abs(rho - abs(L2)) <= 1e-12 * scale and abs(z - L1) <= 1e-12 * scale:
            return (np.asarray(mech.gyration(lam0, (1, 1, 1)), dtype=float),
                    f"closed-form gyration, legs in mode 1 ({type(mech).__name__}.gyration)")
    if spec.start is None:
        raise InputError(f"model {design.model} has no default start")
    try:
        u0, how = spec.start(mech, path, lam0)
    except NoStartError as e:
        raise NumericalError(f"no start on {path.label} at {path.lam_name} = {lam0:g}: {e}"
                             ) from None
    return np.asarray(u0, dtype=float), how


class _Piece:
    """A piece ``[s_a, s_b]`` of branch ``b`` on the start configuration's curve, with
    ``t = sign * (s - s_ref)`` (``s_ref``: where the piece touches the start point);
    ``shift`` is subtracted from the states (a closed branch's return to the start,
    modulo the periods)."""

    def __init__(self, b, s_a, s_b, s_ref, sign, shift=0.0):
        self.b, self.s_a, self.s_b = b, float(s_a), float(s_b)
        self.s_ref, self.sign = float(s_ref), int(sign)
        self.shift = np.asarray(shift, dtype=float)
        self.t_lo, self.t_hi = sorted((self.t_of(self.s_a), self.t_of(self.s_b)))

    def t_of(self, s):
        return self.sign * (s - self.s_ref)

    def s_of(self, t):
        return self.s_ref + self.sign * t

    def states(self, t):
        return self.b.states(self.s_of(np.asarray(t, dtype=float))) - self.shift


class _Chain:
    """The start configuration's curve (see the module notes), parameterised by the
    signed arc-length ``t`` from the start point (``t > 0``: lam increasing there).
    ``end_label`` names its two ends when they are not events of the branches (a
    closed branch with no event of the choice, cut halfway: ``"one turn"``)."""

    def __init__(self, pieces, label, end_label="branch end"):
        self.pieces = sorted(pieces, key=lambda p: p.t_lo)
        self.label = label
        self.end_label = end_label

    def piece(self, t):
        for p in self.pieces:
            if p.t_lo - 1e-12 <= t <= p.t_hi + 1e-12:
                return p
        return self.pieces[0] if t < self.pieces[0].t_lo else self.pieces[-1]

    def states(self, t):
        return self.piece(t).states(t)

    def lam(self, t):
        return float(self.states(t)[-1])

    @property
    def t_lo(self):
        return self.pieces[0].t_lo

    @property
    def t_hi(self):
        return self.pieces[-1].t_hi


def _start_branches(diagram):
    """``(up, down, closed)``: the branches leaving the diagram's start point with lam
    increasing and decreasing (lowest ids; ``None`` if there is none), and the one of
    them that returns to the start (a closed branch), if any."""
    from .singularities import _derivative

    starts = diagram.points_of_kind("start")
    if not starts:
        raise NumericalError("the diagram has no start point")
    pid = starts[0].id
    up = down = closed = None
    for b in diagram.branches:
        if not b.branch.segments or b.start != pid:
            continue
        d = float(_derivative(b, np.array([0.0]))[0, -1])
        if d > 0 and up is None:
            up = b
        elif d < 0 and down is None:
            down = b
        if b.end == pid and closed is None and b in (up, down):
            closed = b
    if up is None and down is None:
        raise NumericalError("no branch leaves the diagram's start point along the path")
    return up, down, closed


def _start_chain(up, down, closed, events, periods):
    """The start configuration's :class:`_Chain` for one actuation choice (see the
    module notes); ``events(b)`` are the choice's stroke-bounding events ``[(s, what)]``
    on branch ``b``."""
    if closed is not None and (up is None or down is None):
        # a closed branch through the start, traced once: the other direction is its
        # return to the start, followed backwards from its end. The two are cut at the
        # choice's first event inside the branch, so that the chain covers the closed
        # curve once and the cut is a stroke end; with no event, halfway (one turn).
        b = closed
        L = float(b.branch.length)
        sign = +1 if b is up else -1
        # the return lands on the start modulo the periods: whole periods (exactly),
        # not the difference of the traced states (which holds the closing tolerance)
        raw = b.states(L) - b.states(0.0)
        per = np.asarray(periods, dtype=float)
        shift = np.where(per > 0, np.round(raw / np.where(per > 0, per, 1.0)) * per, 0.0)
        inner = [s for s, _ in events(b) if 1e-9 * max(1.0, L) < s < L * (1 - 1e-9)]
        c = inner[0] if inner else 0.5 * L
        return _Chain([_Piece(b, 0.0, c, 0.0, sign), _Piece(b, c, L, L, sign, shift)],
                      f"{b.id}", "branch end" if inner else "one turn")
    pieces = []
    if up is not None:
        pieces.append(_Piece(up, 0.0, up.branch.length, 0.0, +1))
    if down is not None:
        pieces.append(_Piece(down, 0.0, down.branch.length, 0.0, -1))
    return _Chain(pieces, "+".join(str(p.b.id) for p in sorted(pieces, key=lambda p: p.t_lo)))


def _chain_events(chain, events_of):
    """Stroke-bounding events on the chain ``[(t, what)]``, sorted; the junctions at
    the start point are not events (unless something else lies there)."""
    out = []
    for p in chain.pieces:
        for s, what in events_of(p.b):
            if not p.s_a - 1e-12 <= s <= p.s_b + 1e-12:
                continue
            t = float(p.t_of(s))
            if abs(t) <= 1e-12 * max(1.0, p.s_b - p.s_a):
                kinds = [k for k in what.split(" & ") if k != "branch end"]
                if not kinds:
                    continue
                what = " & ".join(kinds)
            out.append((t, what))
    merged = []
    for t, what in sorted(out):
        if merged and abs(t - merged[-1][0]) <= 1e-9 * max(1.0, abs(t)):
            kinds = merged[-1][1].split(" & ")
            kinds += [k for k in what.split(" & ") if k not in kinds]
            merged[-1] = (merged[-1][0], " & ".join(kinds))
        else:
            merged.append((t, what))
    return merged


def _chain_crossings(chain, work, diagram):
    """Parameters ``t`` where the chain passes ``lam = work``."""
    from .metrics import _crossings
    from .singularities import _connector_length

    out = []
    for p in chain.pieces:
        off = float(p.shift[-1]) if p.shift.ndim else float(p.shift)
        s_min = _connector_length(diagram, p.b)
        for s in _crossings(p.b, work + off):
            if p.s_a - 1e-12 <= s <= p.s_b + 1e-12 and s >= s_min:
                out.append(float(p.t_of(s)))
    return sorted(set(out))


def _stroke_ends(chain, t_w, f_lo, f_hi, stroke, lam_name):
    """``(t_lo, t_hi, flag)`` of a given stroke on the monotone piece ``[f_lo, f_hi]``."""
    from scipy.optimize import brentq

    def g(t, target):
        return chain.lam(t) - target

    ends, flags = [], []
    for target in stroke:
        found = None
        for a, c in ((f_lo, t_w), (t_w, f_hi)):
            if c <= a:
                continue
            ga, gc = g(a, target), g(c, target)
            if ga == 0:
                found = a
            elif gc == 0:
                found = c
            elif ga * gc < 0:  # lam(t) is continuous across the start point
                found = brentq(lambda t: g(t, target), a, c, xtol=1e-14)
            if found is not None:
                break
        if found is None:
            towards = f_lo if (chain.lam(f_lo) - chain.lam(t_w)) * \
                (target - chain.lam(t_w)) > 0 else f_hi
            found = towards
            flags.append(f"stroke end {target:g} not reached: the branch turns (fold) or ends "
                         f"at {lam_name} = {chain.lam(towards):.6g}")
        ends.append(found)
    t_lo, t_hi = sorted(ends)
    return t_lo, t_hi, "; ".join(flags)


def _range_on(chain, t_lo, t_hi, cols, n=801):
    """Largest range of the unknowns ``cols`` over ``[t_lo, t_hi]`` (``n`` samples per
    piece, as :func:`design.metrics.evaluate`)."""
    if t_hi <= t_lo:
        return 0.0
    lo = hi = None
    for p in chain.pieces:
        a, c = max(t_lo, p.t_lo), min(t_hi, p.t_hi)
        if c < a:
            continue
        U = p.states(np.linspace(a, c, n))[:, cols]
        lo = U.min(axis=0) if lo is None else np.minimum(lo, U.min(axis=0))
        hi = U.max(axis=0) if hi is None else np.maximum(hi, U.max(axis=0))
    return float(np.max(hi - lo))


def _working_rows(diagram, mech, path, acts, metrics, work, stroke):
    """One dict per actuation choice: the working configuration's metrics, and where
    the working configurations are (``{choice: {"branches", "t_work"}}``)."""
    from .metrics import _events_on
    from .singularities import _derivative

    par = [p for p in metrics.singular_points if p.kind == "parallel singularity"]
    singular_whole: dict = {}
    for p in par:
        if p.detected_by == "whole branch":
            singular_whole.setdefault(p.actuation, set()).update(p.branches)
    lam_name = diagram.names[-1]
    up, down, closed = _start_branches(diagram)
    rows, where = [], {}
    for act in acts:
        def events(b, act=act):
            return _events_on(diagram, b, act, par)
        chain = _start_chain(up, down, closed, events, diagram.periods)
        ts = _chain_crossings(chain, work, diagram)
        if not ts:
            lams = [chain.lam(t) for t in np.linspace(chain.t_lo, chain.t_hi, 201)]
            raise InputError(f"`work` = {work:g} is not reached by the start configuration on "
                             f"{path.label} ({lam_name} in [{min(lams):.6g}, {max(lams):.6g}] "
                             f"on branches {chain.label}); choose `work` or `lam0` on it")
        t_w = min(ts, key=lambda t: (abs(t), -t)) + 0.0
        p_w = chain.piece(t_w)
        d_w = _derivative(p_w.b, np.array([p_w.s_of(t_w)]))[0]
        ev = _chain_events(chain, events)
        if not ev or ev[0][0] > chain.t_lo + 1e-12:
            ev.insert(0, (chain.t_lo, chain.end_label))
        if ev[-1][0] < chain.t_hi - 1e-12:
            ev.append((chain.t_hi, chain.end_label))
        cols = list(act.actuated)
        dth = float(np.max(np.abs(d_w[cols])))
        amp = math.inf if dth == 0 else float(abs(d_w[-1]) / dth)
        below = [e for e in ev if e[0] < t_w - 1e-12]
        above = [e for e in ev if e[0] > t_w + 1e-12]
        e_lo = below[-1] if below else (t_w, chain.end_label)
        e_hi = above[0] if above else (t_w, chain.end_label)
        flag = ""
        if stroke is None:
            t_lo, t_hi = e_lo[0], e_hi[0]
            ends = f"{e_lo[1]} .. {e_hi[1]}"
        else:
            folds = [e[0] for e in ev if "fold" in e[1] or "branch end" in e[1]
                     or "one turn" in e[1]]
            f_lo = max([x for x in folds if x < t_w - 1e-12], default=t_w)
            f_hi = min([x for x in folds if x > t_w + 1e-12], default=t_w)
            t_lo, t_hi, flag = _stroke_ends(chain, t_w, f_lo, f_hi, stroke, lam_name)
            ends = "given stroke"
        # a branch of the stroke on which [R_p R_X] is singular throughout (an
        # architectural singularity of the choice, e.g. the 3-US self-motion circle)
        whole = sorted({p.b.id for p in chain.pieces if p.b.id in singular_whole.get(
            act.label, ()) and min(p.t_hi, t_hi) > max(p.t_lo, t_lo)})
        if whole:
            flag = "; ".join(x for x in (flag, f"parallel singular on the whole branch "
                                               f"{','.join(map(str, whole))} (architectural)")
                             if x)
        lam_lo, lam_hi = sorted((chain.lam(t_lo), chain.lam(t_hi)))
        rng = _range_on(chain, t_lo, t_hi, cols)
        rng_all = _range_on(chain, t_lo, t_hi, list(range(len(diagram.names) - 1)))
        inside = [e for e in ev if t_lo + 1e-9 < e[0] < t_hi - 1e-9]
        n_par = sum(1 for e in inside if "parallel singularity" in e[1])
        n_bif = sum(1 for e in inside if "bifurcation" in e[1])
        rows.append({
            "working_lam": float(work), "working_branch": chain.label,
            "amplification": amp, "stroke_lo": lam_lo, "stroke_hi": lam_hi,
            "stroke_length": lam_hi - lam_lo, "stroke_ends": ends, "actuator_range": rng,
            "max_joint_range": rng_all,
            "stroke_ratio": (lam_hi - lam_lo) / rng if rng > 0 else math.inf,
            "n_parallel_singularities": n_par, "n_bifurcations_in_stroke": n_bif,
            "feasible": flag == "" and n_par == 0 and n_bif == 0, "flag": flag})
        where[act.label] = {"branches": chain.label, "t_work": t_w}
    return rows, where


def _rank(rows, criterion):
    """Ranks (1 = best) of the rows of one path, as :func:`design.metrics.evaluate`."""
    def key(r):
        score = r["amplification"] if criterion == "amplification" else -r["actuator_range"]
        return (not r["feasible"], -float(f"{score:.12g}"), float(f"{r['actuator_range']:.12g}"))
    order = sorted(range(len(rows)), key=lambda i: key(rows[i]))
    ranks, rank, prev = [0] * len(rows), 0, None
    for pos, i in enumerate(order, start=1):
        if key(rows[i]) != prev:
            rank, prev = pos, key(rows[i])
        ranks[i] = rank
    return ranks


def workspace_values(ws) -> dict:
    """The workspace metrics of :data:`METRICS` (``per_row=False``) of one computed workspace.

    Parameters
    ----------
    ws : design.reachable.Workspace
        From :func:`design.reachable.workspace`.

    Returns
    -------
    dict
        ``workspace_volume``, ``workspace_volume_error``, ``z_max``, ``rho_max``,
        ``n_parts_G``, ``n_parts_assembly``, ``lower_volume`` (all G parts but the upper
        one), ``lower_volume_share`` (``lower_volume / workspace_volume``) and
        ``lower_part_share``: the largest lower G part's volume over the total, as
        :meth:`design.reachable_scan.ScanPoint.fraction` computes it, counted only if
        that part crosses at least :data:`LOWER_PART_MIN_LINES` lines (else 0), so that
        ``lower_part_share >= f`` holds exactly when the scan's existence predicate with
        ``min_fraction = f`` and its default ``min_lines`` does. Both shares are 0 on an
        empty workspace.
    """
    g = [p for p in ws.parts if p.sense == "G"]
    others = [p for p in g if not p.upper]
    volume = float(ws.volume)
    lower = float(sum(p.volume for p in others))
    big = max(others, key=lambda p: p.volume) if others else None
    counted = (not ws.empty and volume > 0.0 and big is not None
               and big.n_lines >= LOWER_PART_MIN_LINES)
    return {
        "workspace_volume": volume, "workspace_volume_error": float(ws.volume_error),
        "z_max": float(ws.z_max), "rho_max": float(ws.rho_max), "n_parts_G": len(g),
        "n_parts_assembly": sum(1 for p in ws.parts if p.sense == "assembly"),
        "lower_volume": lower,
        "lower_volume_share": lower / volume if not ws.empty and volume > 0.0 else 0.0,
        "lower_part_share": float(big.volume) / volume if counted else 0.0}


def _workspace_metrics(mech, settings):
    from .reachable import workspace
    ws = workspace(mech, settings.workspace_options())
    values = workspace_values(ws)
    summary = ws.to_dict()
    summary.pop("seconds", None)  # not deterministic
    return values, summary


def _path_rows(design, settings, spec, mech, choice, acts, requested):
    """Rows, ranking entries and meta of one path."""
    from ..continuation.exploration import explore
    from .metrics import evaluate

    pspec, path, window, lam0, work = _build_path(design, spec, mech, choice)
    u0, how = _start_state(design, spec, mech, path, lam0)
    dg = explore(mech.problem(path), u0, lam0, lam_range=window,
                 max_branches=settings.max_branches, order=settings.order, eps=settings.eps,
                 tol=settings.residual_tol, max_steps=settings.max_steps)
    if not dg.branches:
        raise NumericalError(f"no branch could be traced on {path.label} from "
                             f"{path.lam_name} = {lam0:g} ({how})")
    met = evaluate(dg, mech, path, actuation=list(acts), work=None, stroke=None,
                   criterion=settings.criterion)
    wrows, where = _working_rows(dg, mech, path, acts, met, work, choice.stroke)
    ranks = _rank(wrows, settings.criterion)
    pts = met.points
    kinds = pts["kind"].tolist()
    n_bif = kinds.count("bifurcation")
    n_fold = kinds.count("fold")
    rf = met.range_factor.factor if met.range_factor is not None else None
    rows, ranking = [], []
    for act, w, rank in zip(acts, wrows, ranks):
        sel = pts[pts["actuation"] == act.label]
        full = dict(w)
        full.update({
            "rank": int(rank),
            "n_parallel_singularities_diagram": int((sel["kind"] == "parallel singularity").sum()),
            "n_turning_points": int((sel["kind"] == "turning point").sum()),
            "n_bifurcations": n_bif, "n_folds": n_fold, "n_branches": len(dg.branches),
            "range_factor": rf})
        row = {"actuation": act.label, "path": choice.label}
        row.update({m: full[m] for m in requested if METRICS[m].per_row})
        rows.append(row)
        score = w["amplification"] if settings.criterion == "amplification" \
            else w["actuator_range"]
        ranking.append({"path": choice.label, "actuation": act.label, "rank": int(rank),
                        "feasible": bool(w["feasible"]), "score": score})
    meta = {"path": path.label, "lam_name": path.lam_name, "window": list(window),
            "lam0": lam0, "work": work, "start": how, "start_state": np.asarray(u0).tolist(),
            "working_configuration": where, "n_branches": len(dg.branches),
            "n_points": len(dg.points),
            "points": {k: kinds.count(k) for k in sorted(set(kinds))}}
    return rows, ranking, meta


def evaluate_design(design: Design, settings: Settings | None = None) -> DesignResult:
    """Evaluate a design (see the module notes for what each row describes).

    Parameters
    ----------
    design : Design
    settings : Settings, optional
        Default ``Settings()``.

    Returns
    -------
    DesignResult
        Deterministic: the same design and settings give the same
        :meth:`DesignResult.to_json` except ``seconds``.

    Raises
    ------
    InputError
        Unknown model, parameter, path or path parameter, bad actuation
        choice, a working point the start configuration does not reach.
    NumericalError
        No start state, or the continuation failed.

    Examples
    --------
    >>> d = Design("three-us", {"alpha": 1.5707963267948966}, actuation=("first",),
    ...            paths=(PathChoice("vertical"),), metrics=("amplification",))
    >>> r = evaluate_design(d)                              # doctest: +SKIP
    >>> r.rows[0]["amplification"]                          # doctest: +SKIP
    102.90088...
    """
    from .. import __version__
    from .actuation import actuation_choices

    if settings is None:
        settings = Settings()
    key = design_key(design, settings)  # validates the types and the model name
    t0 = time.perf_counter()
    spec, mech = _resolve(design)
    requested = design.requested
    row_metrics = [m for m in requested if METRICS[m].per_row]
    ws_metrics = [m for m in requested if not METRICS[m].per_row]
    choice = "all" if design.actuation == "all" else list(design.actuation)
    try:
        acts = actuation_choices(mech, choice)
    except InputTypeError as e:
        raise InputError(f"`actuation`: {e}") from None
    paths = design.paths
    if not paths:
        names = list(spec.path_specs())
        if not names:
            raise InputError(f"model {design.model} declares no paths")
        paths = (PathChoice(names[0]),)
    meta = {"model": design.model, "mechanism": mech.label(),
            "params": {k: float(v) for k, v in mech.params.items()}, "flexkin": __version__,
            "actuation": [a.label for a in acts], "criterion": settings.criterion,
            "metrics": list(requested), "paths": []}
    rows, ranking = [], []
    if row_metrics:
        for p in paths:
            r, k, m = _path_rows(design, settings, spec, mech, p, acts, requested)
            rows += r
            ranking += k
            meta["paths"].append(m)
    else:
        rows = [{"actuation": "", "path": ""}]
    if ws_metrics:
        values, summary = _workspace_metrics(mech, settings)
        meta["workspace"] = summary
        for r in rows:
            r.update({m: values[m] for m in ws_metrics})
    return DesignResult(key=key, rows=rows, ranking=ranking,
                        seconds=time.perf_counter() - t0, meta=meta)
