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
  symmetric images drawn);
* ``DIR/view3d.png`` -- the 3-D view (the intervals and their images in ``z >= 0``,
  coloured by G part) with every part's typical pose marked and the upper part's
  pose drawn as a mechanism.

Every part in ``workspace.json`` has a ``pose``: a configuration inside it (joint
state ``u``, ``G``, line and height) whose closed-loop residual is at most 1e-9.

With ``--scan NAME=LO:HI:N`` (e.g. ``alpha=5deg:355deg:36``) it computes
:func:`design.reachable_scan.scan_workspace` instead: the workspace at ``N``
equally spaced values of the parameter, the existence predicate of a part
separate from the upper one in both senses, bisection of every transition, and
writes ``DIR/scan.json``, ``DIR/scan.csv``, ``DIR/scan.png`` (volume against the
parameter with error bars, the ranges shaded; for alpha the seed paper's
``[pi/3, 4 pi/3]`` drawn) and ``DIR/transition_<sense>_<k>.png`` (sections
``(rho, z)`` at both ends of each transition's bracket; with ``--no-bisect``, at the
two scan values either side of each change of the predicate).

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

__all__ = ["add_workspace_parser", "cmd_workspace", "cmd_scan"]

WORKSPACE_EPILOG = """\
grid: --grid is the azimuth step over the fundamental domain (3-US: 0 <= phi <= 60deg,
z >= 0, times 12); in rho a uniform grid of --n-rho steps up to the model's radial reach,
bisected down to --rho-tol where the number of z intervals changes between neighbours;
--phi-levels N bisects in phi N times between azimuths whose lines at a common radius
differ in structure. The volume error estimate compares with the coarse level (every
second uniform azimuth, one bisection level fewer in rho and in phi); --tol is the
relative error asked for: the result says "converged": false when the estimate exceeds it.
Every part has a typical pose (joint state and G, closed-loop residual <= 1e-9), marked
in DIR/view3d.png.

examples:
  flexkin workspace three-us --param R=10 --param alpha=90deg --grid 10deg --out out/ws
  flexkin workspace three-us --grid 2deg --workers 2 --out out/ws2
  flexkin workspace three-us --param R=10 --scan alpha=5deg:355deg:36 --grid 15deg \
      --n-rho 8 --rho-tol-relative 0.015 --workers 2 --out out/scan

scan: the predicate of a sense is "a part other than the upper one holds at least
--min-fraction of the volume and crosses at least --min-lines lines"; every change of
it between consecutive values is bisected (one workspace per step) to --bisect-tol.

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
                    "DIR/section.png, DIR/top.png and DIR/view3d.png.",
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
    w.add_argument("--phi-levels", type=int, default=0,
                   help="bisection levels in phi where neighbouring azimuths differ in "
                        "structure (default: %(default)s)")
    w.add_argument("--tol", default="0.005",
                   help="relative volume error asked for (default: %(default)s)")
    w.add_argument("--workers", type=int, default=1,
                   help="processes (default: %(default)s)")
    w.add_argument("--seed", type=int, default=0, help="seed of the multi-start guesses")
    w.add_argument("--scan", metavar="NAME=LO:HI:N", default=None,
                   help="scan the parameter NAME over N equally spaced values in [LO, HI]")
    w.add_argument("--bisect-tol", default="1e-3",
                   help="width of each transition's bracket in a scan (default: %(default)s)")
    w.add_argument("--min-fraction", default="0.01",
                   help="smallest volume fraction of a separate part counted in a scan "
                        "(default: %(default)s)")
    w.add_argument("--min-lines", type=int, default=2,
                   help="fewest lines a separate part crosses to be counted in a scan "
                        "(default: %(default)s)")
    w.add_argument("--rho-tol-relative", default=None,
                   help="rho-tol as a fraction of the model's reach in z (a scan: at every "
                        "value); overrides --rho-tol")
    w.add_argument("--no-bisect", action="store_true",
                   help="a scan without the bisection of its transitions")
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
                                workers=args.workers, seed=args.seed,
                                phi_levels=args.phi_levels)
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
    files.append(_view3d(ws, mech, g_parts, colour, mats, out))
    return files


def _view3d(ws, mech, g_parts, colour, mats, out):
    """3-D view: every interval of every line, with its images in z >= 0 under the
    model's symmetries, coloured by G part; the typical pose of every part marked
    (G part: star, assembly part: cross), the upper G part's pose drawn as a mechanism."""
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(8, 7))
    ax = fig.add_subplot(projection="3d")
    cmap = plt.get_cmap("tab10")
    up = [M for M in mats if M[2, 2] > 0]
    for ln in ws.lines:
        for iv in ln.intervals:
            k = colour.get((ln.key, iv), 9)
            P = np.array([[ln.rho * math.cos(ln.phi), ln.rho * math.sin(ln.phi), z]
                          for z in iv])
            for M in up:
                Q = P @ M.T
                ax.plot(Q[:, 0], Q[:, 1], Q[:, 2], color=cmap(k % 10), lw=0.6, alpha=0.5)
    for k, p in enumerate(g_parts):
        if p.pose is not None:
            ax.scatter(*p.pose.G, marker="*", s=120, color=cmap(k % 10), edgecolor="k",
                       depthshade=False, label=f"G part {k} pose (V = {p.volume:.4g})"
                       if k < 6 else None)
    for p in ws.parts:
        if p.sense == "assembly" and p.pose is not None:
            ax.scatter(*p.pose.G, marker="x", s=30, color="k", depthshade=False)
    upper = next((p for p in g_parts if p.upper and p.pose is not None), None)
    if upper is not None and hasattr(mech, "pose"):
        dr = mech.pose(upper.pose.state)
        for leg in dr.legs:
            ax.plot(leg[:, 0], leg[:, 1], leg[:, 2], color="k", lw=1.5)
        tri = np.vstack([dr.B, dr.B[:1]])
        ax.plot(tri[:, 0], tri[:, 1], tri[:, 2], color="k", lw=1.0)
        base = np.vstack([dr.A, dr.A[:1]])
        ax.plot(base[:, 0], base[:, 1], base[:, 2], color="0.4", lw=1.0)
    ax.scatter([], [], [], marker="x", color="k", label="assembly part poses")
    ax.legend(loc="upper left", fontsize=7)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    ax.set_title(f"{mech.label()}: reachable lines (z >= 0, colour: G part) and the "
                 "typical poses;\nthe upper G part's pose drawn", fontsize=9)
    f = out / "view3d.png"
    fig.savefig(f, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return f


def cmd_workspace(args, argv) -> int:
    from ..design.reachable import workspace
    from ..errors import InputError, NumericalError

    if args.scan is not None:
        return cmd_scan(args, argv)
    mech = _mechanism(args)
    opts, tol = _options(args)
    if args.rho_tol_relative is not None:
        import dataclasses

        rel = _relative(args)
        opts = dataclasses.replace(opts, rho_tol=rel * float(_reach(mech)))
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
                 "phi_levels": opts.phi_levels, "n_azimuths": len(ws.phis),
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


def _relative(args):
    rel = _cli.parse_number(args.rho_tol_relative, "--rho-tol-relative")
    if not 0 < rel < 1:
        raise _cli.UsageError(f"--rho-tol-relative must be in (0, 1), got "
                              f"{args.rho_tol_relative!r}")
    return rel


def _reach(mech):
    from ..models.paths import vertical

    b = mech.lam_bounds(vertical(0.0, 0.0))
    if b is None:
        raise _cli.UsageError(f"--rho-tol-relative needs the reach of {mech.label()} "
                              "(lam_bounds of a vertical path)")
    return b[1]


def _parse_scan(text, spec, model_name):
    """``NAME=LO:HI:N`` -> ``(name, values)``."""
    name, sep, rng = str(text).partition("=")
    name = name.strip()
    parts = rng.split(":")
    if not sep or len(parts) != 3:
        raise _cli.UsageError(f"malformed --scan {text!r}: expected NAME=LO:HI:N, e.g. "
                              "alpha=5deg:355deg:36")
    if name not in spec.cls.param_names:
        raise _cli.UsageError(f"unknown parameter {name!r} for model {model_name} in --scan "
                              f"(parameters: {', '.join(spec.cls.param_names)})")
    angle = name in spec.angle_params
    lo, hi = _cli.parse_range(f"{parts[0]}:{parts[1]}", f"the range of --scan {name}",
                              angle=angle)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise _cli.UsageError(f"the range of --scan {name} must be bounded, got {text!r}")
    try:
        n = int(parts[2])
    except ValueError:
        raise _cli.UsageError(f"N of --scan must be an integer >= 2, got {parts[2]!r}") from None
    if n < 2:
        raise _cli.UsageError(f"N of --scan must be an integer >= 2, got {n}")
    return name, np.linspace(lo, hi, n)


def _write_scan_csv(sc, file):
    from ..design.reachable_scan import SENSES

    with open(file, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow([sc.param, "bisection", "volume", "volume_error", "empty", "n_lines",
                    "failures", "z_max", "rho_max"]
                   + [f"{k}_{s}" for s in SENSES for k in ("exists", "separate_fraction",
                                                           "separate_lines", "n_parts")]
                   + ["seconds"])
        pts = list(sc.points) + [p for s in SENSES for t in sc.bisection[s]
                                 for p in t["points"]]
        for p in sorted(pts, key=lambda p: (p.value, p.bisection)):
            w.writerow([repr(p.value), int(p.bisection), repr(p.volume), repr(p.volume_error),
                        int(p.empty), p.n_lines, p.failures, repr(p.z_max), repr(p.rho_max)]
                       + [v for s in SENSES for v in (int(p.exists[s]), repr(p.fraction(s)),
                                                      p.separate_lines[s], p.n_parts[s])]
                       + [f"{p.seconds:.2f}"])


def _section(ax, pt, phi, mech_L=None):
    import matplotlib.pyplot as plt

    cmap = plt.get_cmap("tab10")
    phis = sorted({ln[0] for ln in pt.lines})
    j = int(np.argmin(np.abs(np.array(phis) - phi)))
    phi_g = phis[j]
    for ph, rho, ivs, tags in pt.lines:
        if ph != phi_g:
            continue
        for iv, k in zip(ivs, tags["G"]):
            ax.plot([rho, rho], iv, color=cmap(k % 10) if k >= 0 else "0.6", lw=2.5,
                    solid_capstyle="butt")
    if mech_L is not None:
        t = np.linspace(0, math.pi / 2, 200)
        ax.plot(mech_L * np.cos(t), mech_L * np.sin(t), "k--", lw=0.8)
    ax.set_xlabel(r"$\rho_G$")
    ax.set_ylabel(r"$z_G$")
    ax.set_aspect("equal")
    return phi_g


def _scan_volume_figure(sc, f):
    """The volume against the scanned parameter (error bars), the ranges of a separate part
    in both senses shaded (G in the lower half, assembly in the upper half), the paper's
    interval for alpha, and the largest separate part's fraction below; saved to ``f``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..design.reachable_scan import SENSES

    angle = sc.param == "alpha"
    conv = (180.0 / math.pi) if angle else 1.0
    unit = " (deg)" if angle else ""
    x = sc.values * conv
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(8, 7), sharex=True,
                                 gridspec_kw={"height_ratios": [3, 2]})
    ax.errorbar(x, sc.volume, yerr=sc.volume_error, fmt="o-", ms=3, capsize=2, color="k",
                label="volume (error bar: two-level estimate)")
    colours = {"G": "tab:blue", "assembly": "tab:orange"}
    offs = {"G": (0.0, 0.5), "assembly": (0.5, 1.0)}
    for s in SENSES:
        for k, (lo, hi) in enumerate(sc.intervals[s]):
            ax.axvspan(lo * conv, hi * conv, ymin=offs[s][0], ymax=offs[s][1],
                       color=colours[s], alpha=0.2,
                       label=f"separate part, sense {s}" if k == 0 else None)
    if angle:
        for v in (math.pi / 3, 4 * math.pi / 3):
            ax.axvline(v * conv, color="tab:red", ls="--", lw=1.2)
        ax.axvspan(math.pi / 3 * conv, 4 * math.pi / 3 * conv, ymin=0, ymax=0.04,
                   color="tab:red", alpha=0.6, label=r"paper: lower volume for "
                                                      r"$\alpha\in[\pi/3, 4\pi/3]$")
    ax.set_ylabel("workspace volume")
    ax.legend(fontsize=8, loc="upper left")
    o = sc.options
    ax.set_title(f"workspace volume against {sc.param} (grid {math.degrees(o.dphi):.3g} deg, "
                 f"n_rho {o.n_rho}; shading: lower half G sense, upper half assembly sense)",
                 fontsize=9)
    for s in SENSES:
        bx.plot(x, [p.fraction(s) for p in sc.points], "o-", ms=3, color=colours[s],
                label=f"largest separate part / volume, {s}")
    bx.axhline(sc.min_fraction, color="0.4", ls=":", lw=1, label="min_fraction")
    bx.set_yscale("symlog", linthresh=1e-3)
    bx.set_ylim(0.0, 1.05)
    bx.set_xlabel(sc.param + unit)
    bx.set_ylabel("fraction")
    bx.legend(fontsize=8)
    fig.savefig(f, dpi=120, bbox_inches="tight")
    plt.close(fig)


def _transitions(sc, s):
    """The transitions of sense ``s`` to draw: the bisected ones or, in a scan without
    bisection (``--no-bisect``), every pair of consecutive scan values where the predicate
    differs (``{"bracket", "inside", "points"}`` as in ``sc.bisection``)."""
    if sc.bisection[s]:
        return sc.bisection[s]
    pts = list(sc.points)
    return [{"bracket": [a.value, b.value], "inside": "a" if a.exists[s] else "b", "points": []}
            for a, b in zip(pts[:-1], pts[1:]) if a.exists[s] != b.exists[s]]


def _scan_figures(sc, mech_of, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..design.reachable_scan import SENSES

    angle = sc.param == "alpha"
    conv = (180.0 / math.pi) if angle else 1.0
    unit = " (deg)" if angle else ""
    f = out / "scan.png"
    _scan_volume_figure(sc, f)
    files = [f]
    for s in SENSES:
        for k, t in enumerate(_transitions(sc, s)):
            lo, hi = t["bracket"]
            by_v = {p.value: p for p in list(sc.points) + list(t["points"])}
            ends = [by_v.get(lo), by_v.get(hi)]
            if any(e is None for e in ends):
                continue
            inside = ends[0] if t["inside"] == "a" else ends[1]
            # the azimuth where the inside end's separate G intervals are most numerous
            count = {}
            for ph, _, _, tags in inside.lines:
                count[ph] = count.get(ph, 0) + sum(1 for g in tags["G"] if g > 0)
            phi = max(count, key=count.get) if count else 0.0
            fig, axs = plt.subplots(1, 2, figsize=(11, 5))
            for a_, e in zip(axs, ends):
                L = getattr(mech_of(e.value), "L", None)
                phi_g = _section(a_, e, phi, L)
                a_.set_title(f"{sc.param} = {e.value * conv:.5g}{unit}, phi = "
                             f"{math.degrees(phi_g):.3g} deg\n{s}-part exists: "
                             f"{e.exists[s]} (separate fraction {e.fraction(s):.3g})",
                             fontsize=9)
            fig.suptitle(f"transition {k} of the {s}-sense predicate (colour: G part, blue = "
                         "upper)", fontsize=10)
            f = out / f"transition_{s}_{k}.png"
            fig.savefig(f, dpi=110, bbox_inches="tight")
            plt.close(fig)
            files.append(f)
    return files


def write_scan(sc, mech_of, out, argv=(), model=None, png=True):
    """Write ``scan.json``, ``scan.csv`` and the figures of a scan into ``out``; returns the
    files."""
    d = sc.to_dict()
    if sc.param == "alpha":
        d["paper_interval"] = [math.pi / 3, 4 * math.pi / 3]
    d["command_line"] = shlex.join([_cli.PROG, *argv])
    d["model"] = model
    files = [out / "scan.json", out / "scan.csv"]
    with open(files[0], "w") as f:
        json.dump(_cli._json_ready(d), f, indent=1)
    _write_scan_csv(sc, files[1])
    if png:
        files += _scan_figures(sc, mech_of, out)
    return files


def cmd_scan(args, argv) -> int:
    """``flexkin workspace MODEL --scan NAME=LO:HI:N``."""
    from ..design.reachable_scan import SENSES, scan_workspace
    from ..errors import InputError, NumericalError
    from .registry import MODELS

    mech = _mechanism(args)
    name, values = _parse_scan(args.scan, MODELS[args.model], args.model)
    opts, _ = _options(args)
    rel = _relative(args) if args.rho_tol_relative is not None else None
    btol = _cli.parse_number(args.bisect_tol, "--bisect-tol", angle=True)
    frac = _cli.parse_number(args.min_fraction, "--min-fraction")
    out = FsPath(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise _cli.UsageError(f"cannot create the output directory {str(out)!r}: {e}") from None
    from tqdm import tqdm

    disable = args.quiet or not (hasattr(sys.stderr, "isatty") and sys.stderr.isatty())
    bar = tqdm(total=len(values), unit=" workspaces", desc="scan", file=sys.stderr,
               disable=disable, leave=False, dynamic_ncols=True)

    def callback(done, total):
        bar.total = total
        bar.update(done - bar.n)

    try:
        sc = scan_workspace(mech, name, values, opts, bisect_tol=btol, min_fraction=frac,
                            min_lines=args.min_lines, rho_tol_relative=rel,
                            workers=args.workers, bisect=not args.no_bisect,
                            callback=callback)
    except InputError as e:
        raise _cli.UsageError(str(e)) from None
    except NumericalError as e:
        raise _cli.ComputationError(f"the scan failed: {e}") from None
    finally:
        bar.close()
    from ..design.reachable_scan import _mechanism_at

    files = write_scan(sc, lambda v: _mechanism_at(mech, name, v), out, argv, args.model,
                       args.png)
    print(f"{_cli.PROG} {_cli.version()}: workspace scan of {mech.label()} over {name}, "
          f"{len(values)} values, {sc.seconds:.0f} s")
    n_empty = sum(p.empty for p in sc.points)
    if n_empty:
        print(f"EMPTY     at {n_empty} values no line holds a reachable point (flagged in "
              "scan.json)")
    for s in SENSES:
        ivs = ", ".join(f"[{lo:.6g}, {hi:.6g}]" for lo, hi in sc.intervals[s]) or "none"
        print(f"separate part ({s}): {ivs}")
    for f in files:
        print(f"wrote     {f}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    from .cli import main
    sys.exit(main(["workspace", *sys.argv[1:]]))
