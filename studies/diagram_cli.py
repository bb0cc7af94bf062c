"""``flexkin diagram``: the whole bifurcation diagram of a model along a path.

From a start point, :func:`flexkin.continuation.explore` traces every branch
reachable through the bifurcation points it meets; the command writes

* ``DIR/diagram.json`` -- the diagram (:meth:`Diagram.save`: every Taylor
  coefficient, the points, their tangent rays, the meta data and the command
  line; :meth:`Diagram.load` reads it back losslessly),
* ``DIR/diagram.csv`` -- samples of every branch (the columns of :meth:`Diagram.samples_frame`),
* ``DIR/diagram.png`` -- the projected bifurcation diagram (the paper's Figs. 3a, 4a),
* ``DIR/poses.png`` -- the mechanism at the labelled states (Figs. 3c, 4b),

and prints a summary. With no options it explores the screw motion of the 3-US
of the seed paper (vertical path through the axis, from the Appendix B closed
form at z = 5, z in [-20, 20]): 17 branches, 2 multiple bifurcation points at
z = 0 and 16 folds at z = +-L.

Options are those of ``flexkin trace`` (parsed by the same helpers of
:mod:`studies.cli`), plus ``--max-branches``. Exit codes: 0 success, 1 the
computation failed, 2 bad input.
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys

import numpy as np

# The helpers and exception types of ``flexkin trace``. Under ``python -m flexkin.studies.cli`` the
# running command line is the module ``__main__``, not ``studies.cli``: take them from it,
# so that its ``main`` catches the errors raised here (exit code 2 / 1, one line).
_main = sys.modules.get("__main__")
if getattr(getattr(_main, "__spec__", None), "name", None) == "flexkin.studies.cli":
    _cli = _main
else:
    from . import cli as _cli
ANGLE_COORDS, PATHS, PROG = _cli.ANGLE_COORDS, _cli.PATHS, _cli.PROG
ComputationError, UsageError = _cli.ComputationError, _cli.UsageError
_json_ready, _setup, _start, version = _cli._json_ready, _cli._setup, _cli._start, _cli.version
add_engine_options, add_path_options = _cli.add_engine_options, _cli.add_path_options
parse_int, prepare_run = _cli.parse_int, _cli.prepare_run

__all__ = ["add_diagram_parser", "cmd_diagram", "DIAGRAM_RANGES"]

# default range of the path parameter for a diagram (both sides of the start)
DIAGRAM_RANGES = {"vertical": "-20:20", "circle": "-720deg:720deg", "radial": "-20:20"}

DIAGRAM_EPILOG = """\
paths (the centroid G in cylindrical coordinates (rho, phi, z)):
  vertical  lam = z    fixed --rho (0), --phi (0)      default --lam0 5, --lam=-20:20
  circle    lam = phi  fixed --rho, --z (required)     default --lam0 30deg, --lam=-720deg:720deg
  radial    lam = rho  fixed --phi (0), --z (required) default --lam0 0, --lam=-20:20
four-bar: --path input, lam = the crank angle t2 (periodic), default --lam0 0.
a user model FILE.py:ClassName: the paths of its class attribute `paths` (fixed
parameters: --path-param NAME=VALUE), see studies.registry.

units: z, rho and the 3-US's R are lengths (any unit, the same for all); phi,
alpha and the joint angles are in radians, or in degrees with a 'deg' suffix.
--lam LO:HI: an empty end is unbounded (--lam=: for both); a 'deg' suffix on HI
applies to both ends; negative values need no '=' (--lam -20:20).
The default z and rho ranges scale with the model (3-US: the reach |z| <= L,
rho <= R + L, widened by sqrt 2; the values above are for R = 10, alpha = 90deg).

start: --guess, corrected by Newton's method at LAM0; without it the model's
default: for the 3-US on the axis the Appendix B screw motion rising from the
planar configuration; on the circle (rho, z) = (L2, L1) (= (10, 10) for R = 10,
alpha = 90deg) the closed-form gyration models.ThreeUS.gyration(LAM0) (all legs in mode 1)
(a singular start: every point of that circle is singular); elsewhere the
screw-motion pose continued along the radial line (as flexkin trace).

outputs: DIR/diagram.json (Diagram.save, lossless), DIR/diagram.csv (branch
samples), DIR/diagram.png (projected diagram, legs shifted by 2 pi), DIR/poses.png
(poses at the labelled points A, B, C, ...).

examples:
  flexkin diagram                                   # 3-US screw motion, Fig. 3
  flexkin diagram three-us --param alpha=90deg --path vertical --lam=-20:20 --out out/v
  flexkin diagram --path circle --rho 10 --z 10     # Fig. 4 (self-motion)

exit codes: 0 success; 1 the computation failed, or a tangent ray at a
bifurcation point could not be followed (the diagram is incomplete: the files
are written, stderr says so); 2 bad input.
"""


def add_diagram_parser(sub) -> argparse.ArgumentParser:
    """Register ``diagram`` on the subparsers ``sub`` of :func:`studies.cli.build_parser`."""
    from .registry import MODELS

    models_help = "; ".join(f"{k}: {v.summary}" for k, v in MODELS.items())
    d = sub.add_parser(
        "diagram", help="explore the whole bifurcation diagram of a model along a path",
        description="Explore every branch of MODEL reachable from a start point along an\n"
                    "end-effector path, through its bifurcation points; write DIR/diagram.json,\n"
                    "DIR/diagram.csv, DIR/diagram.png and DIR/poses.png. Angles are in radians,\n"
                    "or in degrees with a 'deg' suffix, e.g. alpha=90deg.",
        epilog=DIAGRAM_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    d.add_argument("model", metavar="MODEL", nargs="?", default="three-us",
                   help=f"model name, or a user model FILE.py:ClassName (a flexkin.models."
                        f"Mechanism subclass declaring its paths) (default: %(default)s; "
                        f"{models_help})")
    add_path_options(d, branch_word="branches stop",
                     lam_defaults="per path, see 'paths' below)")
    add_engine_options(d, max_steps_help="maximum number of steps per branch, an integer >= 1 "
                                         "(default: %(default)s)")
    d.add_argument("--max-branches", metavar="N", default=200,
                   help="budget of traced branches, an integer >= 1 (default: %(default)s)")
    d.add_argument("--samples", metavar="N", default=200,
                   help="samples per branch in DIR/diagram.csv, an integer >= 2 "
                        "(default: %(default)s)")
    d.add_argument("--out", metavar="DIR", default="out",
                   help="output directory, created if needed and checked to be writable "
                        "before computing (default: %(default)s)")
    d.add_argument("--png", action=argparse.BooleanOptionalAction, default=True,
                   help="write DIR/diagram.png and DIR/poses.png (default: on; --no-png: off)")
    d.add_argument("--labels", choices=("auto", "none"), default="auto",
                   help="label points A, B, C, ... in both figures (default: %(default)s)")
    d.add_argument("--lam-axis", choices=("x", "y"), default="x",
                   help="axis of the path parameter in DIR/diagram.png: x or y (the paper's "
                        "orientation, joint angles horizontal) (default: %(default)s)")
    d.add_argument("-q", "--quiet", action="store_true",
                   help="no progress bar and no compile notice on stderr (the bar is also off "
                        "when stderr is not a terminal) (default: off)")
    d.set_defaults(func=cmd_diagram)
    return d


# --- start -------------------------------------------------------------------------
def _self_motion_start(mechanism, path, lam0):
    """The closed-form self-motion state if ``path`` is its circle, else ``None``."""
    if not hasattr(mechanism, "self_motion") or path.name != "circle":
        return None
    rho, z = float(path.params["rho"]), float(path.params["z"])
    L1, L2 = float(mechanism.L1), float(mechanism.L2)
    scale = max(abs(L1), abs(L2), 1.0)
    if abs(rho - abs(L2)) <= 1e-12 * scale and abs(z - L1) <= 1e-12 * scale:
        # a generic point of the sinusoidal curve (all legs in the second mode):
        # the self-motion and the other curves are found from it by branch switching
        return np.asarray(mechanism.gyration(lam0, (1, 1, 1)), dtype=float)
    return None


def _diagram_setup(args):
    """``_setup`` of ``flexkin trace`` with the diagram's defaults (validation only).

    Returns
    -------
    spec, mechanism, path, lam0, options
    """
    a = argparse.Namespace(**vars(args))
    # the diagram's default window (both sides of the start): the model's, else its path's
    # (studies.registry.PathSpec.diagram_range; the 3-US's are DIAGRAM_RANGES)
    a.diagram_window = True
    if a.lam0 is None and a.path == "circle":
        a.lam0 = "30deg"  # not one of the crossings phi = k pi / 3 of the self-motion circle
    args.max_branches = parse_int(args.max_branches, "--max-branches", lo=1)
    result = _setup(a)
    args.samples = a.samples
    args.path, args.lam_angle = a.path, a.lam_angle
    return result


def _diagram_start(args, spec, mechanism, path, lam0):
    """The start guess ``(u0, how)``: ``--guess``, the closed-form self-motion on its
    circle, else the model's default start (as ``flexkin trace``)."""
    if args.guess is None:
        u0 = _self_motion_start(mechanism, path, lam0)
        if u0 is not None:
            return u0, (f"closed-form gyration, legs in mode 1 "
                        f"({type(mechanism).__name__}.gyration)")
    return _start(args, spec, mechanism, path, lam0)


def _progress(args):
    """A tqdm bar on stderr (one tick per branch) and the ``explore`` callback."""
    from tqdm import tqdm

    disable = args.quiet or not (hasattr(sys.stderr, "isatty") and sys.stderr.isatty())
    bar = tqdm(total=None, unit=" branches", desc="exploring", file=sys.stderr,
               disable=disable, leave=False, dynamic_ncols=True)

    def callback(diagram, n_pending):
        bar.update(1)
        if not disable:
            bar.set_postfix_str(f"{len(diagram.points)} points, {n_pending} rays queued",
                                refresh=False)

    return bar, callback


# --- summary -----------------------------------------------------------------------
def _lam_values(values, lam_name, scale) -> str:
    """``"z = -14.1421356237 (x8), 14.1421356237 (x8)"``: grouped, round-off zeros as 0."""
    groups = {}
    for v in values:
        v = 0.0 if abs(v) <= 1e-9 * scale else float(v)
        key = round(v, 9)
        groups.setdefault(key, []).append(v)
    parts = []
    for key in sorted(groups):
        vs = groups[key]
        text = f"{float(np.mean(vs)):.12g}" if key != 0 else "0"
        parts.append(text + (f" (x{len(vs)})" if len(vs) > 1 else ""))
    return f"{lam_name} = " + ", ".join(parts)


def _engine_reasons(bounds) -> str:
    from ..continuation import Termination

    parts = []
    for name, count in sorted(bounds.items()):
        try:
            msg = Termination[name].value
        except KeyError:
            msg = name
        parts.append(f"{name} x{count} ({msg})")
    return "; ".join(parts)


def write_samples_csv(dg, file, per_branch: int) -> None:
    """``per_branch`` samples of every branch of ``dg`` as CSV (the csv module, no pandas):
    columns ``branch, kind, s`` and the diagram's names, floats written with ``repr``
    (lossless), as :meth:`Diagram.samples_frame` would give them."""
    import csv

    with open(file, "w", encoding="utf-8", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["branch", "kind", "s", *dg.names])
        for b in dg.branches:
            s, U = b.sample(per_branch)
            for si, row in zip(s.tolist(), U.tolist()):
                w.writerow([b.id, b.kind, repr(si), *map(repr, row)])


def cmd_diagram(args, argv) -> int:
    prog = f"{PROG} diagram"
    timings = args.timings
    with timings.phase("import"):
        from ..continuation.exploration import explore
        from ..errors import NumericalError
    with timings.phase("setup"):
        spec, mechanism, path, lam0, options = _diagram_setup(args)
    prepare_run(args, prog, timings)
    with timings.phase("setup"):
        u0, start = _diagram_start(args, spec, mechanism, path, lam0)
        problem = mechanism.problem(path)
    lam_name = problem.lam_name
    out = args.out_dir

    lam_range = options.lam_range
    bar, callback = _progress(args)
    try:
        with timings.phase("explore"):
            dg = explore(problem, u0, lam0, lam_range=lam_range,
                         max_branches=args.max_branches, callback=callback,
                         order=options.order, eps=options.eps, tol=options.tol,
                         max_steps=options.max_steps)
    except NumericalError as e:
        raise ComputationError(f"exploration from {lam_name} = {lam0:g} ({start}) failed: {e}"
                               ) from None
    finally:
        bar.close()
    if not dg.branches:
        raise ComputationError(
            f"no branch could be traced from {lam_name} = {lam0:g} ({start}): "
            f"{_engine_reasons(dg.meta.get('bounds', {})) or 'no reason reported'}; "
            f"nothing written")

    dg.meta.update(_json_ready({
        "flexkin_version": version(),
        "command": [PROG, *argv],
        "command_line": shlex.join([PROG, *argv]),
        "model": args.model,
        "path": {"kind": path.name, "lam_name": lam_name, **path.params},
        "start": {"lam0": lam0, "guess": np.asarray(u0, float).tolist(), "source": start},
        "time_explore_s": timings.phases["explore"],
    }))
    json_file = out / "diagram.json"
    csv_file = out / "diagram.csv"
    files = [json_file, csv_file]
    with timings.phase("write"):
        try:
            write_samples_csv(dg, csv_file, args.samples)
        except OSError as e:
            raise ComputationError(f"cannot write {str(csv_file)!r}: {e.strerror or e}"
                                   ) from None
    labels = {}
    if args.png:
        with timings.phase("import"):
            from .figures import diagram_figure
        with timings.phase("figures"):
            try:
                written = diagram_figure(dg, mechanism, path, out,
                                         labels="auto" if args.labels == "auto" else None,
                                         lam_axis=args.lam_axis)
            except OSError as e:
                raise ComputationError(f"cannot write the figures into {str(out)!r}: "
                                       f"{e.strerror or e}") from None
        files += [f for f in (written["diagram"], written["poses"]) if f is not None]
        labels = written["labels"]
    with timings.phase("write"):
        # the timings of this run, up to the JSON file itself
        dg.meta["timings_s"] = _json_ready(timings.as_dict())
        try:
            dg.save(json_file)
        except OSError as e:
            raise ComputationError(f"cannot write {str(json_file)!r}: {e.strerror or e}"
                                   ) from None

    # --- summary ---------------------------------------------------------------------
    lo, hi = lam_range
    scale = max([1.0, *(abs(v) for v in (lo, hi) if math.isfinite(v))])
    kinds = {}
    for p in dg.points:
        kinds.setdefault(p.kind, []).append(p.lam)
    order = ["start", "simple bifurcation", "multiple bifurcation", "crossing of singular curves"]
    kinds_sorted = sorted(kinds, key=lambda k: (order.index(k) if k in order else len(order), k))
    n_by_kind = {}
    for b in dg.branches:
        n_by_kind[b.kind] = n_by_kind.get(b.kind, 0) + 1
    unit = " rad" if getattr(args, "lam_angle", lam_name in ANGLE_COORDS) else ""
    print(f"{PROG} {version()}: {problem.name}")
    print(f"start     {lam_name} = {lam0:.6g}{unit} ({start}), range {lam_name} in "
          f"[{lo:g}, {hi:g}]")
    print(f"diagram   {len(dg.branches)} branches ("
          + ", ".join(f"{v} {k}" for k, v in sorted(n_by_kind.items()))
          + f"), {len(dg.points)} points")
    for i, k in enumerate(kinds_sorted):
        extra = ""
        if k.endswith("bifurcation") or k == "crossing of singular curves":
            pts = [p for p in dg.points if p.kind == k]
            extra = "; kernel dim " + ", ".join(sorted({str(p.kernel_dim) for p in pts})) + \
                    ", tangent rays " + ", ".join(str(len(p.rays)) for p in pts)
        print(f"{'points' if i == 0 else '':<9} {k} {len(kinds[k])}: "
              f"{_lam_values(kinds[k], lam_name, scale)}{extra}")
    bounds = dg.meta.get("bounds", {})
    print("ends      " + (", ".join(f"{k} x{v}" for k, v in sorted(bounds.items()))
                          if bounds else "every branch ends at a bifurcation point (no bound hit)"))
    print(f"rays      {dg.meta.get('pending', 0)} pending, {dg.meta.get('failed_rays', 0)} "
          f"failed; budget {args.max_branches} branches"
          + (" EXHAUSTED" if dg.meta.get("budget_exhausted") else ""))
    print("counters  " + ", ".join(f"{k}={v}" for k, v in dg.counters.as_dict().items()))
    if labels:
        print("labels    " + ", ".join(f"{k}: {lam_name} = {float(U[-1]):.6g}"
                                       if abs(U[-1]) > 1e-9 * scale else f"{k}: {lam_name} = 0"
                                       for k, U in labels.items()))
    print(f"time      {timings.line('explore')}")
    for file in files:
        print(f"wrote     {file}")
    failures = dg.meta.get("failures") or []
    n_failed = max(len(failures), int(dg.meta.get("failed_rays", 0) or 0))
    if n_failed:  # the diagram is incomplete: say where and why, exit 1
        where = sorted({(f["point"], f["lam"], f["kernel_dim"]) for f in failures})
        at = (", at " + ", ".join(f"point {p} ({lam_name} = {lam:.6g}, kernel dim {k})"
                                  for p, lam, k in where)
              + f" ({failures[0]['reason']})") if failures else " (warnings above)"
        raise ComputationError(
            f"{n_failed} tangent ray{'s' if n_failed > 1 else ''} at the bifurcation points "
            f"could not be followed{at}: the diagram is incomplete; the files are written")
    return 0
