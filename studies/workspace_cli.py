"""``flexkin workspace``: the reachable workspace of a model's output point.

Computes :func:`design.reachable.workspace` (a grid of vertical lines over the
fundamental domain of the model's symmetries, exact ``z`` intervals from the
folds of each line's diagram, adaptive bisection in ``rho``) and writes

* ``DIR/workspace.json`` -- volume, its error estimate, ``z_max``, ``rho_max`` and
  where they are attained, the number of lines, the time, the parts in both
  senses (``"G"``: connected sets of G in ``z > 0``; ``"assembly"``: connected
  sets of configurations) and the command line;
* ``DIR/lines.csv`` -- one row per line and interval;
* ``DIR/section.png`` -- the section ``(rho, z)`` at ``--section`` (G parts coloured);
* ``DIR/top.png`` -- the top view (the height of reach of every line, all the
  symmetric images drawn).

Exit codes: 0 success, 1 the computation failed, 2 bad input.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import shlex
import sys
import time
from pathlib import Path as FsPath

import numpy as np

_main = sys.modules.get("__main__")
if getattr(getattr(_main, "__spec__", None), "name", None) == "flexkin.studies.cli":
    _cli = _main
else:
    from . import cli as _cli

__all__ = ["add_workspace_parser", "cmd_workspace"]

WORKSPACE_EPILOG = """\
grid: --grid is the azimuth step over the fundamental domain (3-US: 0 <= phi <= 60deg,
z >= 0, times 12); in rho a uniform grid of --n-rho steps up to the model's radial reach,
bisected down to --rho-tol where the number of z intervals changes between neighbours.
The volume error estimate compares with the coarse level (every second azimuth, one
bisection level fewer); --tol is the relative error asked for: the result says
"converged": false when the estimate exceeds it.

examples:
  flexkin workspace three-us --param R=10 --param alpha=90deg --grid 10deg --out out/ws
  flexkin workspace three-us --grid 2deg --workers 2 --out out/ws2

exit codes: 0 success, 1 the computation failed, 2 bad input.
"""


def add_workspace_parser(sub) -> argparse.ArgumentParser:
    """Register ``workspace`` on the subparsers ``sub`` of :func:`studies.cli.build_parser`."""
    from .registry import MODELS

    models_help = "; ".join(f"{k}: {v.summary}" for k, v in MODELS.items())
    w = sub.add_parser(
        "workspace", help="reachable workspace of the output point: volume, parts, figures",
        description="Compute the reachable workspace of MODEL's output point on a grid of\n"
                    "vertical lines and write DIR/workspace.json, DIR/lines.csv,\n"
                    "DIR/section.png and DIR/top.png.",
        epilog=WORKSPACE_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    w.add_argument("model", metavar="MODEL", nargs="?", default="three-us",
                   help=f"model name (default: %(default)s; {models_help})")
    w.add_argument("--param", metavar="NAME=VALUE", action="append", default=[],
                   help="model parameter, repeatable (e.g. --param R=10 --param alpha=90deg)")
    w.add_argument("--grid", default="2deg", help="azimuth step (default: %(default)s)")
    w.add_argument("--n-rho", type=int, default=16,
                   help="initial uniform steps in rho (default: %(default)s)")
    w.add_argument("--rho-tol", default="0.02",
                   help="smallest rho cell of the bisection (default: %(default)s)")
    w.add_argument("--tol", default="0.005",
                   help="relative volume error asked for (default: %(default)s)")
    w.add_argument("--workers", type=int, default=1,
                   help="processes (default: %(default)s)")
    w.add_argument("--seed", type=int, default=0, help="seed of the multi-start guesses")
    w.add_argument("--section", default="30deg",
                   help="azimuth of the section figure, the nearest grid azimuth is drawn "
                        "(default: %(default)s)")
    w.add_argument("--out", metavar="DIR", default="out",
                   help="output directory (default: %(default)s)")
    w.add_argument("--png", action=argparse.BooleanOptionalAction, default=True,
                   help="write the figures (default: on)")
    w.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    w.set_defaults(func=cmd_workspace)
    return w


def _mechanism(args):
    from .registry import MODELS

    if args.model not in MODELS:
        raise _cli.UsageError(f"unknown model {args.model!r} (known models: "
                              f"{', '.join(MODELS)})")
    spec = MODELS[args.model]
    params = dict(_cli.parse_param(p, spec, args.model) for p in args.param)
    try:
        return spec.cls(**params)
    except ValueError as e:
        raise _cli.UsageError(str(e)) from None


def _options(args):
    from ..design.reachable import WorkspaceOptions
    from ..errors import InputError

    dphi = _cli.parse_number(args.grid, "--grid", angle=True)
    rho_tol = _cli.parse_number(args.rho_tol, "--rho-tol")
    tol = _cli.parse_number(args.tol, "--tol")
    if not tol > 0:
        raise _cli.UsageError(f"--tol must be > 0, got {args.tol!r}")
    try:
        opts = WorkspaceOptions(dphi=dphi, n_rho=args.n_rho, rho_tol=rho_tol,
                                workers=args.workers, seed=args.seed)
    except InputError as e:
        raise _cli.UsageError(str(e)) from None
    return opts, tol


def _write_lines(ws, file):
    g_of = {}
    for k, p in enumerate([p for p in ws.parts if p.sense == "G"]):
        for key, iv in p.members:
            g_of[(key, iv)] = k
    with open(file, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["phi", "rho", "depth", "interval", "z_lo", "z_hi", "g_part",
                    "n_curves", "seconds", "failures"])
        for ln in ws.lines:
            rows = ln.intervals or [(math.nan, math.nan)]
            for i, iv in enumerate(rows):
                part = g_of.get((ln.key, iv), "") if ln.intervals else ""
                w.writerow([repr(ln.phi), repr(ln.rho), ln.depth, i if ln.intervals else "",
                            repr(iv[0]) if ln.intervals else "",
                            repr(iv[1]) if ln.intervals else "", part, len(ln.components),
                            f"{ln.seconds:.4f}", len(ln.failures)])


def _figures(ws, mech, section_phi, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    j = int(np.argmin(np.abs(ws.phis - section_phi)))
    phi = float(ws.phis[j])
    col = sorted((ln for ln in ws.lines if ln.phi == phi), key=lambda ln: ln.rho)
    g_parts = [p for p in ws.parts if p.sense == "G"]
    colour = {}
    for k, p in enumerate(g_parts):
        for key, iv in p.members:
            colour[(key, iv)] = k
    fig, ax = plt.subplots(figsize=(7, 5))
    cmap = plt.get_cmap("tab10")
    for ln in col:
        for iv in ln.intervals:
            k = colour.get((ln.key, iv), 9)
            ax.plot([ln.rho, ln.rho], iv, color=cmap(k % 10), lw=2.5, solid_capstyle="butt")
    t = np.linspace(0, math.pi / 2, 200)
    if hasattr(mech, "L"):
        ax.plot(mech.L * np.cos(t), mech.L * np.sin(t), "k--", lw=0.8,
                label=f"sphere of radius L = {mech.L:.4g}")
        ax.legend(loc="upper right")
    ax.set_xlabel(r"$\rho_G$")
    ax.set_ylabel(r"$z_G$")
    ax.set_title(f"{mech.label()}: section at phi = {math.degrees(phi):.4g} deg "
                 "(colour: G part)")
    ax.set_aspect("equal")
    f1 = out / "section.png"
    fig.savefig(f1, dpi=120, bbox_inches="tight")
    plt.close(fig)
    files.append(f1)
    fig, ax = plt.subplots(figsize=(6, 6))
    sym = mech.symmetry()
    mats = sym.matrices if sym is not None else (np.eye(3),)
    P = np.array([[ln.rho * math.cos(ln.phi), ln.rho * math.sin(ln.phi), 0.0]
                  for ln in ws.lines if ln.intervals])
    h = np.array([ln.intervals[-1][1] for ln in ws.lines if ln.intervals])
    for M in mats:
        if M[2, 2] < 0:
            continue
        Q = P @ M.T
        sc = ax.scatter(Q[:, 0], Q[:, 1], c=h, s=6, cmap="viridis", vmin=0, vmax=ws.z_max)
    fig.colorbar(sc, ax=ax, label="highest reachable z")
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_title(f"{mech.label()}: top view of the reachable lines")
    f2 = out / "top.png"
    fig.savefig(f2, dpi=120, bbox_inches="tight")
    plt.close(fig)
    files.append(f2)
    return files


def cmd_workspace(args, argv) -> int:
    from ..design.reachable import workspace
    from ..errors import InputError, NumericalError

    mech = _mechanism(args)
    opts, tol = _options(args)
    section = _cli.parse_number(args.section, "--section", angle=True)
    out = FsPath(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise _cli.UsageError(f"cannot create the output directory {str(out)!r}: {e}") from None
    from tqdm import tqdm

    disable = args.quiet or not (hasattr(sys.stderr, "isatty") and sys.stderr.isatty())
    bar = tqdm(total=None, unit=" lines", desc="workspace", file=sys.stderr, disable=disable,
               leave=False, dynamic_ncols=True)

    def callback(done, n_phi):
        bar.update(done - bar.n)

    t0 = time.perf_counter()
    try:
        ws = workspace(mech, opts, callback=callback)
    except InputError as e:
        raise _cli.UsageError(str(e)) from None
    except NumericalError as e:
        raise _cli.ComputationError(f"the workspace computation failed: {e}") from None
    finally:
        bar.close()
    d = ws.to_dict()
    d["converged"] = bool(not ws.empty and ws.volume_error <= tol * ws.volume)
    d["tol"] = tol
    d["command_line"] = shlex.join([_cli.PROG, *argv])
    d["model"] = args.model
    d["params"] = mech.params
    d["seconds"] = time.perf_counter() - t0
    d["grid"] = {"dphi": opts.dphi, "n_rho": opts.n_rho, "rho_tol": opts.rho_tol,
                 "workers": opts.workers, "seed": opts.seed}
    files = [out / "workspace.json", out / "lines.csv"]
    with open(files[0], "w") as f:
        json.dump(_cli._json_ready(d), f, indent=1)
    _write_lines(ws, files[1])
    if args.png and not ws.empty:
        files += _figures(ws, mech, section, out)
    print(f"{_cli.PROG} {_cli.version()}: workspace of {mech.label()}")
    if ws.empty:
        print("EMPTY     no line holds a reachable point: the volume 0 is not a measurement "
              "of a workspace")
    print(f"volume    {ws.volume:.6g} +- {ws.volume_error:.3g} "
          f"({100 * ws.volume_error / ws.volume if ws.volume else math.nan:.3g} %, "
          f"{'converged' if d['converged'] else 'NOT converged'} to {tol:g})")
    print(f"z_max     {ws.z_max:.12g} at (phi, rho) = {tuple(round(v, 6) for v in ws.z_max_at)}")
    print(f"rho_max   {ws.rho_max:.6g} in [{ws.rho_max_bracket[0]:.6g}, "
          f"{ws.rho_max_bracket[1]:.6g}] at (phi, z) = "
          f"{tuple(round(v, 6) for v in ws.rho_max_at)}")
    for sense in ("G", "assembly"):
        ps = [p for p in ws.parts if p.sense == sense]
        big = ", ".join(f"{p.volume:.4g}{' (upper)' if p.upper else ''}" for p in ps[:4])
        print(f"parts {sense:<8s}{len(ps)}: largest volumes {big}")
    n_fail = d["failures"]
    print(f"lines     {ws.n_lines} in {d['seconds']:.1f} s"
          + (f", {n_fail} failed explorations (see lines.csv)" if n_fail else ""))
    for f in files:
        print(f"wrote     {f}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    from .cli import main
    sys.exit(main(["workspace", *sys.argv[1:]]))
