"""The ``flexkin`` command line.

``flexkin trace`` traces one branch of a mechanism along an end-effector path
and writes ``trace.json`` (the branch: samples, special points, counters,
termination, options, and the command line) and ``trace.png`` (the projected
bifurcation diagram). With no options it traces the screw motion of the 3-US
of the seed paper (R = 10, alpha = 90 deg, vertical path through the axis,
from z = 5, z in [0, 20]), whose fold is at z = L = 10 sqrt(2).

Exit codes: 0 success, 1 the computation failed (no convergence from the
start guess, ...), 2 bad input (unknown model, malformed option, invalid
parameter value).
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
from pathlib import Path as FsPath

import numpy as np

from ..errors import InputError, InputTypeError, NumericalError

__all__ = ["main", "build_parser", "version"]

PROG = "flexkin"

# path kind -> continuation parameter, its default start and range, fixed coordinates
# (None: required), in the units of models.paths (radians for phi)
PATHS = {
    "vertical": {"lam": "z", "lam0": 5.0, "range": (0.0, 20.0),
                 "fixed": {"rho": 0.0, "phi": 0.0}},
    "circle": {"lam": "phi", "lam0": 0.0, "range": (0.0, 2.0 * math.pi),
               "fixed": {"rho": None, "z": None}},
    "radial": {"lam": "rho", "lam0": 0.0, "range": (0.0, 20.0),
               "fixed": {"phi": 0.0, "z": None}},
}
ANGLE_COORDS = frozenset({"phi"})

TRACE_EPILOG = """\
paths (the centroid G in cylindrical coordinates (rho, phi, z)):
  vertical  lam = z    fixed --rho (0), --phi (0)      default --lam0 5, --lam=0:20
  circle    lam = phi  fixed --rho, --z (required)     default --lam0 0, --lam=0:360deg
  radial    lam = rho  fixed --phi (0), --z (required) default --lam0 0, --lam=0:20

Write --lam=LO:HI with '=' when LO is negative; an empty end is unbounded; a
'deg' suffix on HI applies to both ends (--lam=0:360deg). The default z and rho
ranges scale with the model (3-US: the reach |z| <= L, rho <= R + L, widened by
sqrt 2; the values above are for R = 10, alpha = 90deg).

start: --guess, corrected by Newton's method at LAM0; without it the model's
default (3-US: the Appendix B screw motion rising from the planar
configuration; off the axis, that screw-motion pose continued along the radial
line to the start point; if this fails, pass --guess).

examples:
  flexkin trace                                  # 3-US screw motion, fold at z = L
  flexkin trace --param alpha=60deg --out out/a60
  flexkin trace --path circle --rho 5 --z 10 --lam=0:360deg

exit codes: 0 success, 1 the computation failed, 2 bad input.
"""


class UsageError(Exception):
    """Bad command-line input: reported in one line, exit code 2."""


class ComputationError(Exception):
    """The computation failed: reported in one line, exit code 1."""


def version() -> str:
    """The installed flexkin version (or the one in the source tree's pyproject.toml)."""
    from importlib import metadata
    try:
        return metadata.version("flexkin")
    except metadata.PackageNotFoundError:
        pass
    try:
        import tomllib
        pyproject = FsPath(__file__).resolve().parent.parent / "pyproject.toml"
        with open(pyproject, "rb") as f:
            return str(tomllib.load(f)["project"]["version"])
    except (OSError, KeyError, ValueError):
        return "unknown"


# --- value parsing -------------------------------------------------------------------
def parse_number(text: str, what: str, *, angle: bool = False) -> float:
    """A finite float from ``text``; for angles a ``deg`` (or ``°``) suffix converts.

    Raises
    ------
    UsageError
        Naming ``what`` and the text.
    """
    s = str(text).strip()
    factor = 1.0
    for suffix in ("deg", "°"):
        if s.lower().endswith(suffix):
            if not angle:
                raise UsageError(f"{what} is not an angle, a '{suffix}' suffix is not allowed, "
                                 f"got {text!r}")
            s = s[: -len(suffix)].strip()
            factor = math.pi / 180.0
            break
    try:
        value = float(s)
    except ValueError:
        unit = " (radians, or degrees with deg)" if angle else ""
        raise UsageError(f"{what} must be a number{unit}, got {text!r}") from None
    if not math.isfinite(value):
        raise UsageError(f"{what} must be finite, got {text!r}")
    return value * factor


def parse_range(text: str, what: str, *, angle: bool = False) -> tuple[float, float]:
    """``"LO:HI"`` -> ``(lo, hi)``; an empty end is unbounded; ``"0:360deg"`` is in degrees
    at both ends (a ``deg`` suffix on the upper end applies to a lower end without unit)."""
    s = str(text).strip()
    parts = s.split(":")
    if len(parts) != 2:
        raise UsageError(f"{what} must be LO:HI, got {text!r}")
    lo_t, hi_t = (p.strip() for p in parts)
    if angle and hi_t.lower().endswith(("deg", "°")) and lo_t and \
            not lo_t.lower().endswith(("deg", "°")):
        lo_t += "deg"
    lo = -math.inf if lo_t == "" else parse_number(lo_t, f"the lower end of {what}", angle=angle)
    hi = math.inf if hi_t == "" else parse_number(hi_t, f"the upper end of {what}", angle=angle)
    if not lo < hi:
        raise UsageError(f"{what} must satisfy LO < HI, got {text!r}")
    return lo, hi


def parse_param(text: str, spec, model_name: str) -> tuple[str, float]:
    """``"NAME=VALUE"`` -> ``(name, value)``, checked against the model's parameters."""
    name, sep, value = str(text).partition("=")
    name = name.strip()
    if not sep or not name or not value.strip():
        raise UsageError(f"malformed --param {text!r}: expected NAME=VALUE, e.g. alpha=90deg")
    names = spec.cls.param_names
    if name not in names:
        raise UsageError(f"unknown parameter {name!r} for model {model_name} "
                         f"(parameters: {', '.join(names)})")
    return name, parse_number(value, f"parameter {name}", angle=name in spec.angle_params)


# --- argument parser -----------------------------------------------------------------
class _Parser(argparse.ArgumentParser):
    """argparse, with errors raised as :class:`UsageError` (one line, exit 2)."""

    def error(self, message):
        raise UsageError(f"{message} (see '{self.prog} --help')")


def add_path_options(p, branch_word: str) -> None:
    """The options shared by ``trace`` and ``diagram``: model parameters and the path."""
    p.add_argument("--param", metavar="NAME=VALUE", action="append", default=[],
                   help="model parameter, repeatable (e.g. --param R=10 --param alpha=90deg; "
                        "3-US defaults R=10, alpha=90deg)")
    p.add_argument("--path", choices=sorted(PATHS), default="vertical",
                   help="end-effector path of the centroid (default: %(default)s)")
    p.add_argument("--rho", metavar="RHO", help="fixed radius of the path")
    p.add_argument("--phi", metavar="PHI", help="fixed azimuth of the path (rad, or deg)")
    p.add_argument("--z", metavar="Z", help="fixed height of the path")
    p.add_argument("--lam0", metavar="LAM0",
                   help="start value of the path parameter (default: per path, see below)")
    p.add_argument("--lam", metavar="LO:HI", dest="lam_range",
                   help=f"range of the path parameter; {branch_word} when it leaves it "
                        "(default: per path, see below)")


def add_engine_options(p, max_steps_help: str) -> None:
    """The start guess and the ANM options shared by ``trace`` and ``diagram``."""
    p.add_argument("--guess", metavar="U1,U2,...",
                   help="comma-separated start guess for the joint variables (rad or deg), "
                        "corrected by Newton's method at LAM0 (default: from the model)")
    p.add_argument("--order", type=int, default=20,
                   help="truncation order K of the series (default: %(default)s)")
    p.add_argument("--eps", type=float, default=1e-6,
                   help="step-length accuracy threshold (default: %(default)s)")
    p.add_argument("--tol", type=float, default=1e-10,
                   help="residual tolerance of a step end (default: %(default)s)")
    p.add_argument("--max-steps", type=int, default=1000, help=max_steps_help)


def build_parser() -> argparse.ArgumentParser:
    from .registry import MODELS

    parser = _Parser(prog=PROG, description="Higher-order continuation (ANM) for the "
                     "kinematic design of compliant mechanisms.")
    parser.add_argument("--version", action="version", version=f"{PROG} {version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    models_help = "; ".join(f"{k}: {v.summary}" for k, v in MODELS.items())
    t = sub.add_parser(
        "trace", help="trace one branch of a model along an end-effector path",
        description="Trace one branch of MODEL along an end-effector path from a start\n"
                    "value of the path parameter; write DIR/trace.json and DIR/trace.png.\n"
                    "Angles (alpha, phi, the circle's parameter, --guess) are in radians,\n"
                    "or in degrees with a 'deg' suffix, e.g. alpha=90deg.",
        epilog=TRACE_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    t.add_argument("model", metavar="MODEL", nargs="?", default="three-us",
                   help=f"model name (default: %(default)s; {models_help})")
    add_path_options(t, branch_word="the branch stops")
    t.add_argument("--direction", type=int, choices=(1, -1), default=1,
                   help="initial direction of the path parameter: +1 (default) or -1")
    add_engine_options(t, max_steps_help="maximum number of steps (default: %(default)s)")
    t.add_argument("--samples", type=int, default=200,
                   help="number of samples of the branch in trace.json (default: %(default)s)")
    t.add_argument("--out", metavar="DIR", default="out",
                   help="output directory (default: %(default)s)")
    t.add_argument("--png", action=argparse.BooleanOptionalAction, default=True,
                   help="write DIR/trace.png (default: on)")
    t.add_argument("--shift", action=argparse.BooleanOptionalAction, default=True,
                   help="shift the legs' curves apart in the diagram, by 2 pi for the 3-US "
                        "(default: on)")
    t.add_argument("-q", "--quiet", action="store_true",
                   help="no progress bar (it is also off when stderr is not a terminal)")
    t.set_defaults(func=cmd_trace)

    from .diagram_cli import add_diagram_parser
    add_diagram_parser(sub)
    from .metrics_cli import add_metrics_parser
    add_metrics_parser(sub)
    from .workspace_cli import add_workspace_parser
    add_workspace_parser(sub)
    return parser


# --- trace ---------------------------------------------------------------------------
def _default_range(mechanism, path, trace_range, diagram_range=None):
    """The default window of the path parameter: the mechanism's own
    (:meth:`models.Mechanism.default_lam_range`, scaled with it; for ``trace``
    from the table's lower end upwards), else the path table's."""
    fallback = trace_range if diagram_range is None else diagram_range
    rng = mechanism.default_lam_range(path) if hasattr(mechanism, "default_lam_range") else None
    if rng is None or path.lam_period is not None:
        return fallback
    if diagram_range is None:
        rng = (max(rng[0], trace_range[0]), rng[1])
    return rng


def _setup(args):
    """Model, path, start and options from the parsed arguments (UsageError if bad)."""
    from ..continuation import ANMOptions
    from ..models import circle, radial, vertical

    from .registry import MODELS

    name = args.model
    if name not in MODELS:
        raise UsageError(f"unknown model {name!r} (known models: {', '.join(MODELS)})")
    spec = MODELS[name]
    params = dict(parse_param(p, spec, name) for p in args.param)
    try:
        mechanism = spec.cls(**params)
    except ValueError as e:
        raise UsageError(f"invalid parameter for model {name}: {e}") from None

    info = PATHS[args.path]
    lam_name = info["lam"]
    given = {"rho": args.rho, "phi": args.phi, "z": args.z}
    if given[lam_name] is not None:
        raise UsageError(f"--{lam_name} is the continuation parameter of --path {args.path}; "
                         f"use --lam0 and --lam instead")
    fixed = {}
    for coord, default in info["fixed"].items():
        if given[coord] is None:
            if default is None:
                raise UsageError(f"--path {args.path} needs --{coord}")
            fixed[coord] = default
        else:
            fixed[coord] = parse_number(given[coord], f"--{coord}", angle=coord in ANGLE_COORDS)
    maker = {"vertical": vertical, "circle": circle, "radial": radial}[args.path]
    try:
        path = maker(**fixed)
    except ValueError as e:
        raise UsageError(f"invalid path: {e}") from None

    lam_angle = lam_name in ANGLE_COORDS
    lam0 = info["lam0"] if args.lam0 is None else parse_number(args.lam0, "--lam0",
                                                               angle=lam_angle)
    lam_range = _default_range(mechanism, path, info["range"], getattr(
        args, "diagram_range", None)) if args.lam_range is None else parse_range(
        args.lam_range, "--lam", angle=lam_angle)
    if not lam_range[0] <= lam0 <= lam_range[1]:
        raise UsageError(f"--lam0 {lam0:g} is outside the range --lam="
                         f"{lam_range[0]:g}:{lam_range[1]:g}")
    try:
        options = ANMOptions(order=args.order, eps=args.eps, tol=args.tol,
                             max_steps=args.max_steps, lam_range=lam_range)
    except ValueError as e:
        raise UsageError(f"invalid option: {e}") from None
    if args.samples < 2:
        raise UsageError(f"--samples must be an integer >= 2, got {args.samples}")

    n = mechanism.n
    if args.guess is not None:
        items = [t for t in args.guess.split(",")]
        if len(items) != n:
            raise UsageError(f"--guess must have {n} comma-separated values "
                             f"({', '.join(mechanism.joint_names)}), got {len(items)}: "
                             f"{args.guess!r}")
        u0 = np.array([parse_number(t, f"--guess value for {jn}", angle=spec.angle_joints)
                       for t, jn in zip(items, mechanism.joint_names)])
        start = "--guess"
    elif spec.start is not None:
        from .registry import NoStartError
        try:
            u0, start = spec.start(mechanism, path, lam0)
        except NoStartError as e:
            raise UsageError(str(e)) from None
        u0 = np.asarray(u0, dtype=float)
    else:
        raise UsageError(f"model {name} has no default start: pass --guess")
    return spec, mechanism, path, lam0, options, u0, start


def _progress(args, lam_name):
    """A tqdm bar on stderr and the continuation callback that advances it."""
    from tqdm import tqdm

    disable = args.quiet or not (hasattr(sys.stderr, "isatty") and sys.stderr.isatty())
    bar = tqdm(total=None, unit=" steps", desc="tracing", file=sys.stderr, disable=disable,
               leave=False)

    def callback(segment, continuer):
        bar.update(1)
        if not disable:
            bar.set_postfix_str(f"{lam_name} = {continuer.state.U[-1]:.6g}", refresh=False)
        return None

    return bar, callback


def _json_ready(obj):
    """Strict JSON: numpy scalars and arrays to Python, non-finite floats to None."""
    if isinstance(obj, dict):
        return {str(k): _json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_ready(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _json_ready(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        return x if math.isfinite(x) else None
    return obj


def _count_kinds(branch) -> str:
    """``"1 fold, 2 simple bifurcations"`` (``"no special point"``)."""
    counts: dict[str, int] = {}
    for p in branch.special_points:
        counts[p.kind] = counts.get(p.kind, 0) + 1
    if not counts:
        return "no special point"
    return ", ".join(f"{k} {kind}{'s' if k > 1 else ''}" for kind, k in counts.items())


def _plot(branch, spec, mechanism, path, file, shift: bool):
    from matplotlib.figure import Figure
    from matplotlib.ticker import MultipleLocator
    from .figures import pi_formatter

    from ..continuation.plotting import plot_branch

    # the object-oriented API only (Figure, no pyplot): no backend is selected or needed
    fig = Figure(figsize=(8.0, 5.6), layout="constrained")
    ax = fig.add_subplot()
    shifts = spec.shifts() if shift else None
    ax = plot_branch(branch, ax=ax, shift=shifts, lw=1.6)
    # colour by group (leg), line style by position in the group (joint)
    palette = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown"]
    group_of = {nm: (k, i) for k, g in enumerate(spec.groups) for i, nm in enumerate(g)}
    styles = ["-", "--", ":", "-."]
    for line, name in zip(ax.lines, branch.problem.state_names):
        if name in group_of:
            k, i = group_of[name]
            line.set_color(palette[k % len(palette)])
            line.set_linestyle(styles[i % len(styles)])
    lam_name = branch.problem.lam_name
    for f in branch.folds:
        ax.axvline(f.lam, color="0.6", lw=0.8, ls=":", zorder=0)
        ax.annotate(f"fold {lam_name} = {f.lam:.6g}", (f.lam, 1.0),
                    xycoords=("data", "axes fraction"),
                    xytext=(-4, -4), textcoords="offset points", ha="right", va="top",
                    fontsize=9, color="0.25")
    unit = " (rad)" if lam_name in ANGLE_COORDS else ""
    ax.set_xlabel(f"{lam_name}{unit}   (path parameter)")
    if spec.angle_joints:
        shifted = sorted({v for v in shifts.values() if v}) if shifts else []
        ax.set_ylabel("joint angle (rad)" + (
            "; curves shifted by " + ", ".join(pi_formatter(2)(v, None) for v in shifted)
            if shifted else ""))
        lo, hi = ax.get_ylim()
        ax.yaxis.set_major_locator(MultipleLocator(math.pi if hi - lo > 3 * math.pi
                                                   else math.pi / 2))
        ax.yaxis.set_major_formatter(pi_formatter(2))
    else:
        ax.set_ylabel("joint variable")
    if lam_name in ANGLE_COORDS:
        ax.xaxis.set_major_locator(MultipleLocator(math.pi / 2))
        ax.xaxis.set_major_formatter(pi_formatter(2))
    ax.grid(True, lw=0.4, alpha=0.5)
    U0 = branch.start
    idx = range(branch.problem.n)
    sh = np.array([(shifts or {}).get(nm, 0.0) for nm in branch.problem.state_names])
    ax.scatter(np.full(len(idx), U0[-1]), U0[:-1] + sh, s=30, marker="o", facecolors="white",
               edgecolors="black", zorder=6, label=f"start {lam_name} = {U0[-1]:.6g}")
    ax.set_title(f"{mechanism.label()} — path {path.label}\n"
                 f"{len(branch)} steps, {_count_kinds(branch)}; stopped: {branch.message}",
                 fontsize=10)
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=9, frameon=False)
    fig.savefig(file, dpi=130)


def _refuse_singular_curve(problem, u0, lam0, start) -> None:
    """ComputationError when every solution near the start is singular (a curve of
    singular points, e.g. the 3-US self-motion circle): a branch of ``R = 0`` cannot
    be traced there by ``trace``, only by ``diagram`` (on the extended system)."""
    from ..continuation import solve
    from ..continuation.explore_singular import singular_along

    try:
        U0 = np.append(solve(problem, lam0, u0, tol=1e-12), float(lam0))
    except NumericalError:
        U0 = np.append(np.asarray(u0, dtype=float), float(lam0))
    if not np.all(np.isfinite(U0)) or np.max(np.abs(problem.residual_U(U0))) > 1e-6:
        return
    if singular_along(problem, U0):
        lam_name = problem.lam_name
        raise ComputationError(
            f"every solution near the start {lam_name} = {lam0:g} ({start}) is singular: "
            f"rank [R_u R_{lam_name}] < n at the start and along the curve through it (a curve "
            f"of singular points, an architectural singularity), so there is no regular branch "
            f"to trace; 'flexkin diagram' traces such curves")


def cmd_trace(args, argv) -> int:
    from ..continuation import continue_branch
    from ..errors import NumericalError

    spec, mechanism, path, lam0, options, u0, start = _setup(args)
    problem = mechanism.problem(path)
    lam_name = problem.lam_name
    _refuse_singular_curve(problem, u0, lam0, start)
    bar, callback = _progress(args, lam_name)
    try:
        branch = continue_branch(problem, u0, lam0, args.direction, callback=callback,
                                 **options.as_dict())
    except NumericalError as e:
        raise ComputationError(f"continuation from {lam_name} = {lam0:g} ({start}) failed: {e}"
                               ) from None
    finally:
        bar.close()
    if len(branch) == 0:
        raise ComputationError(f"no step could be taken from {lam_name} = {lam0:g} ({start}): "
                               f"{branch.termination.name}: {branch.message}; nothing written")

    out = FsPath(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"cannot create the output directory {str(out)!r}: {e}") from None

    names = list(problem.names)
    record = branch.to_dict(samples=args.samples)
    record.update({
        "flexkin_version": version(),
        "command": [PROG, *argv],
        "command_line": shlex.join([PROG, *argv]),
        "model": args.model,
        "path": {"kind": path.name, "lam_name": lam_name, **path.params},
        "start": {"lam0": lam0, "direction": args.direction, "guess": u0.tolist(),
                  "source": start, "U0": branch.start.tolist()},
        "folds": [p.as_dict(names) for p in branch.folds],
    })
    json_file = out / "trace.json"
    with open(json_file, "w", encoding="utf-8") as f:
        json.dump(_json_ready(record), f, indent=1, allow_nan=False)
        f.write("\n")
    files = [json_file]
    if args.png:
        png_file = out / "trace.png"
        _plot(branch, spec, mechanism, path, png_file, args.shift)
        files.append(png_file)

    lo, hi = options.lam_range
    lams = [p.lam for p in branch.folds]  # the exact extremes at turning points
    span = (min([branch.lam_span[0], *lams]), max([branch.lam_span[1], *lams]))
    print(f"{PROG} {version()}: {problem.name}")
    print(f"start    {lam_name} = {lam0:.6g} ({start}), direction {args.direction:+d}, "
          f"range {lam_name} in [{lo:g}, {hi:g}]")
    print(f"branch   {len(branch)} steps, arc-length {branch.length:.6g}, "
          f"{lam_name} in [{span[0]:.6g}, {span[1]:.6g}]")
    print(f"folds    {len(branch.folds)}" + ("" if not branch.folds else ": " + ", ".join(
        f"{lam_name} = {p.lam:.12g}" for p in branch.folds)))
    others = [p for p in branch.special_points if p.kind != "fold"]
    if others:
        print("special  " + ", ".join(f"{p.kind} at {lam_name} = {p.lam:.12g}" for p in others))
    print(f"end      {branch.termination.name}: {branch.message}")
    print("counters " + ", ".join(f"{k}={v}" for k, v in branch.counters.as_dict().items()))
    for file in files:
        print(f"wrote    {file}")
    return 0


def main(argv=None) -> int:
    """Run the ``flexkin`` command line; returns the exit code.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name (default ``sys.argv[1:]``).

    Returns
    -------
    int
        0 on success, 1 if the computation failed, 2 for bad input. ``--help``
        and ``--version`` print and return 0.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    command = argv[0] if argv[:1] in (["trace"], ["diagram"]) else None
    prog = PROG + (f" {command}" if command else "")
    try:
        try:
            args = parser.parse_args(argv)
        except SystemExit as e:  # --help, --version
            return int(e.code or 0) if not isinstance(e.code, str) else 2
        return int(args.func(args, argv))
    except UsageError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    except ComputationError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 1
    except (InputError, InputTypeError) as e:  # bad input found by the library itself
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    except NumericalError as e:  # a numerical failure no command turned into a message
        print(f"{prog}: error: the computation failed: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
