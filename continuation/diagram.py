"""Bifurcation diagrams: a graph of special points and the branches between them."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from .branch import Branch, Counters, Segment, SpecialPoint, Termination
from ..errors import InputError

FORMAT = "flexkin-diagram/1"


@dataclass
class DiagramPoint:
    """A node of the diagram.

    Attributes
    ----------
    id : int
    kind : str
        ``"start"``, ``"simple bifurcation"``, ``"multiple bifurcation"``,
        ``"fold"``, ...
    U : (n + 1,) ndarray
        The point ``(u, lam)``.
    kernel_dim : int
        Dimension of the kernel of ``J = [R_u R_lam]`` (1 at a regular point or
        a fold, 2 at a simple bifurcation).
    rays : list of (n + 1,) ndarray
        Unit tangents of the branches leaving the point (bifurcations).
    explored : list of int or None
        For each ray, the id of the diagram branch leaving along it (``None``
        while unexplored, ``-1`` if it could not be followed).
    branches : list of int
        Ids of the branches that start, end or (folds) lie on the point.
    info : dict
    """

    id: int
    kind: str
    U: np.ndarray
    kernel_dim: int = 1
    rays: list = field(default_factory=list)
    explored: list = field(default_factory=list)
    branches: list = field(default_factory=list)
    info: dict = field(default_factory=dict)

    @property
    def lam(self) -> float:
        return float(self.U[-1])

    def to_dict(self) -> dict:
        return {"id": self.id, "kind": self.kind, "U": self.U.tolist(),
                "kernel_dim": self.kernel_dim, "rays": [r.tolist() for r in self.rays],
                "explored": list(self.explored), "branches": list(self.branches),
                "info": _jsonable(self.info)}

    @classmethod
    def from_dict(cls, d) -> "DiagramPoint":
        return cls(d["id"], d["kind"], np.asarray(d["U"], float), d["kernel_dim"],
                   [np.asarray(r, float) for r in d["rays"]], list(d["explored"]),
                   list(d["branches"]), dict(d["info"]))


@dataclass
class DiagramBranch:
    """An edge of the diagram: a traced branch between two nodes.

    Attributes
    ----------
    id : int
    branch : Branch
    start, end : int or None
        Ids of the points the branch leaves from and arrives at.
    kind : str
        ``"regular"``, or ``"singular"`` for a curve of singular points traced on
        an augmented system (its ``columns`` select ``(u, lam)``).
    columns : list of int or None
        For singular branches: which components of the traced unknown are
        ``(u, lam)`` of the base problem.
    """

    id: int
    branch: Branch
    start: int | None = None
    end: int | None = None
    kind: str = "regular"
    columns: list | None = None

    def states(self, s) -> np.ndarray:
        """``(u, lam)`` of the base problem at arc-length(s) ``s``."""
        U = self.branch(s)
        return U if self.columns is None else U[..., self.columns]

    def sample(self, n: int = 200):
        s = np.linspace(0.0, self.branch.length, int(n))
        return s, self.states(s)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, float) and not math.isfinite(x):
        return repr(x)
    return x


def _float(x):
    return float(x) if not isinstance(x, str) else float(x)


class Diagram:
    """A bifurcation diagram: special points (nodes) and branches (edges).

    Built by :func:`continuation.explore`; saved and loaded losslessly as JSON
    (every Taylor coefficient is kept, so a loaded diagram evaluates exactly
    as the original).

    Attributes
    ----------
    names : tuple of str
        Names of ``(u, lam)``.
    points : list of DiagramPoint
    branches : list of DiagramBranch
    problem : Problem or None
        The problem it was computed for (``None`` after :meth:`load` unless given).
    meta : dict
        Parameters, options, bounds hit, counters.
    """

    def __init__(self, names, problem=None, meta=None, periods=None):
        self.names = tuple(names)
        self.problem = problem
        self.points: list[DiagramPoint] = []
        self.branches: list[DiagramBranch] = []
        self.meta = dict(meta or {})
        if periods is None:
            periods = problem.periods if problem is not None else np.zeros(len(self.names))
        self.periods = np.asarray(periods, dtype=float)

    # --- construction --------------------------------------------------------------
    def wrap(self, dU):
        dU = np.array(dU, dtype=float, copy=True)
        m = self.periods > 0
        if m.any():
            dU[..., m] -= self.periods[m] * np.round(dU[..., m] / self.periods[m])
        return dU

    def find_point(self, U, tol: float = 1e-6, kinds=None):
        """The point within ``tol`` (max-norm, modulo periods) of ``U``, or ``None``."""
        for p in self.points:
            if kinds is not None and p.kind not in kinds:
                continue
            if np.max(np.abs(self.wrap(np.asarray(U) - p.U))) <= tol:
                return p
        return None

    def add_point(self, kind, U, **kw) -> DiagramPoint:
        p = DiagramPoint(len(self.points), kind, np.asarray(U, float).copy(), **kw)
        self.points.append(p)
        return p

    def add_branch(self, branch, start=None, end=None, kind="regular", columns=None) -> DiagramBranch:
        b = DiagramBranch(len(self.branches), branch, start, end, kind, columns)
        self.branches.append(b)
        for pid in (start, end):
            if pid is not None and b.id not in self.points[pid].branches:
                self.points[pid].branches.append(b.id)
        return b

    # --- queries ------------------------------------------------------------------------
    def __repr__(self):
        kinds = {}
        for p in self.points:
            kinds[p.kind] = kinds.get(p.kind, 0) + 1
        return f"Diagram({len(self.branches)} branches, points {kinds})"

    def points_of_kind(self, *kinds) -> list[DiagramPoint]:
        """Points whose kind is one of ``kinds`` (``"bifurcation"`` matches
        simple and multiple bifurcations and crossings of singular curves)."""
        out = []
        for p in self.points:
            for k in kinds:
                if p.kind == k or (k == "bifurcation" and (
                        p.kind.endswith("bifurcation") or p.kind == "crossing of singular curves")):
                    out.append(p)
                    break
        return out

    @property
    def bifurcation_points(self) -> list[DiagramPoint]:
        return self.points_of_kind("bifurcation")

    @property
    def folds(self) -> list[DiagramPoint]:
        return self.points_of_kind("fold")

    def branches_through(self, point_id: int) -> list[DiagramBranch]:
        """Branches that start or end at the point, or contain it (folds)."""
        p = self.points[point_id]
        return [self.branches[i] for i in p.branches]

    @property
    def counters(self) -> Counters:
        c = Counters()
        for b in self.branches:
            for k, v in b.branch.counters.as_dict().items():
                setattr(c, k, getattr(c, k) + v)
        return c

    def to_frame(self):
        """The special points as a :class:`pandas.DataFrame` (one row each)."""
        import pandas as pd
        rows = []
        for p in self.points:
            row = {"id": p.id, "kind": p.kind, "kernel_dim": p.kernel_dim,
                   "n_rays": len(p.rays), "branches": " ".join(map(str, p.branches))}
            row.update({nm: float(v) for nm, v in zip(self.names, p.U)})
            rows.append(row)
        return pd.DataFrame(rows)

    def samples_frame(self, per_branch: int = 200):
        """Samples of every branch: columns ``branch, kind, s`` and the names."""
        import pandas as pd
        frames = []
        for b in self.branches:
            s, U = b.sample(per_branch)
            df = pd.DataFrame(U, columns=list(self.names))
            df.insert(0, "s", s)
            df.insert(0, "kind", b.kind)
            df.insert(0, "branch", b.id)
            frames.append(df)
        if not frames:
            return pd.DataFrame(columns=["branch", "kind", "s", *self.names])
        return pd.concat(frames, ignore_index=True)

    # --- persistence ----------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {
            "format": FORMAT,
            "names": list(self.names),
            "periods": self.periods.tolist(),
            "meta": _jsonable(self.meta),
            "points": [p.to_dict() for p in self.points],
            "branches": [_branch_to_dict(b) for b in self.branches],
        }

    def save(self, path) -> None:
        """Write the diagram as JSON (lossless: floats are written with ``repr``)."""
        with open(path, "w", encoding="utf-8") as f:
            json.dump(self.to_dict(), f)

    @classmethod
    def from_dict(cls, d, problem=None) -> "Diagram":
        if d.get("format") != FORMAT:
            raise InputError(f"not a flexkin diagram (format {d.get('format')!r}, expected {FORMAT!r})")
        dg = cls(d["names"], problem=problem, meta=d["meta"], periods=d["periods"])
        dg.points = [DiagramPoint.from_dict(p) for p in d["points"]]
        dg.branches = [_branch_from_dict(b, len(dg.names), problem) for b in d["branches"]]
        return dg

    @classmethod
    def load(cls, path, problem=None) -> "Diagram":
        """Read a diagram written by :meth:`save` (attach ``problem`` to refine on it)."""
        with open(path, encoding="utf-8") as f:
            return cls.from_dict(json.load(f), problem)

    def merge(self, other: "Diagram", tol: float = 1e-6) -> "Diagram":
        """A new diagram with the points and branches of both; points closer than
        ``tol`` are identified, and a branch of ``other`` is dropped when one of
        ``self`` has the same end points and passes through its midpoint."""
        if tuple(other.names) != self.names:
            raise InputError(f"cannot merge diagrams of different unknowns: {self.names} vs {other.names}")
        out = Diagram.from_dict(self.to_dict(), self.problem)
        idmap = {}
        for p in other.points:
            q = out.find_point(p.U, tol, kinds=[p.kind])
            if q is None:
                q = out.add_point(p.kind, p.U, kernel_dim=p.kernel_dim, rays=list(p.rays),
                                  explored=[None] * len(p.rays), info=dict(p.info))
            idmap[p.id] = q.id
        for b in other.branches:
            start = idmap.get(b.start) if b.start is not None else None
            end = idmap.get(b.end) if b.end is not None else None
            if _has_same_curve(out, b, start, end, tol):
                continue
            nb = out.add_branch(b.branch, start, end, b.kind, b.columns)
            for pid in other.points:
                if nb.id not in out.points[idmap[pid.id]].branches and b.id in pid.branches:
                    out.points[idmap[pid.id]].branches.append(nb.id)
        return out


def _distance_to(dg, c, X):
    """Max-norm distance (modulo periods) from the point ``X`` to branch ``c``:
    nearest of dense samples, then refined by golden section in arc-length."""
    L = c.branch.length
    s = np.linspace(0.0, L, 801)
    d = np.max(np.abs(dg.wrap(c.states(s) - X)), axis=1)
    j = int(np.argmin(d))
    lo, hi = s[max(j - 1, 0)], s[min(j + 1, s.size - 1)]
    f = lambda x: float(np.max(np.abs(dg.wrap(c.states(x) - X))))  # noqa: E731
    g = (np.sqrt(5.0) - 1.0) / 2.0
    for _ in range(80):
        x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
        if f(x1) < f(x2):
            hi = x2
        else:
            lo = x1
    return min(d[j], f(0.5 * (lo + hi)))


def _has_same_curve(dg, b, start, end, tol):
    """Whether ``dg`` has a branch with the same end points through three interior
    points of ``b`` (within ``tol``, modulo periods)."""
    L = b.branch.length
    probes = [b.states(x * L) for x in (0.25, 0.5, 0.75)]
    for c in dg.branches:
        if {c.start, c.end} != {start, end}:
            continue
        if all(_distance_to(dg, c, X) <= tol for X in probes):
            return True
    return False


def _branch_to_dict(b: DiagramBranch) -> dict:
    br = b.branch
    return {
        "id": b.id, "start": b.start, "end": b.end, "kind": b.kind, "columns": b.columns,
        "termination": br.termination.name, "message": br.message,
        "counters": br.counters.as_dict(), "options": br.options.as_dict() if br.options else None,
        "names": list(br.names),
        "segments": [{"coeffs": seg.coeffs.tolist(), "a_max": seg.a_max, "s0": seg.s0,
                      "rcond": _jsonable(seg.rcond), "residual_end": _jsonable(seg.residual_end),
                      "correction": seg.correction,
                      "end": None if seg.end is None else seg.end.tolist()}
                     for seg in br.segments],
        "special_points": [{"kind": p.kind, "s": float(p.s), "U": p.U.tolist(),
                            "tangent": p.tangent.tolist(), "label": p.label,
                            "info": _jsonable(p.info)} for p in br.special_points],
    }


def _branch_from_dict(d, n_names, problem) -> DiagramBranch:
    from .anm import ANMOptions
    segs = [Segment(np.asarray(s["coeffs"], float), float(s["a_max"]), float(s["s0"]),
                    _float(s["rcond"]), _float(s["residual_end"]), float(s["correction"]),
                    None if s["end"] is None else np.asarray(s["end"], float))
            for s in d["segments"]]
    opts = d.get("options")
    if opts is not None:
        opts = {k: (tuple(tuple(x) for x in v) if k == "box" and v is not None else
                    tuple(v) if k == "lam_range" and v is not None else v) for k, v in opts.items()}
        opts = ANMOptions(**opts)
    names = d.get("names")
    base = problem if d["kind"] == "regular" else None
    br = Branch(base, segs, Termination[d["termination"]], Counters(**d["counters"]), opts,
                message=d["message"], names=names)
    pts = [SpecialPoint(p["kind"], p["s"], np.asarray(p["U"], float), np.asarray(p["tangent"], float),
                        p["label"], dict(p["info"])) for p in d["special_points"]]
    br._loaded_points = pts
    return DiagramBranch(d["id"], br, d["start"], d["end"], d["kind"], d["columns"])
