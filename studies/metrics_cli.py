"""``flexkin metrics``: design metrics of a model along a path, per actuation choice.

Explores the bifurcation diagram as ``flexkin diagram`` does (same model, path
and engine options), then evaluates it with :func:`design.metrics.evaluate`
and writes

* ``DIR/points.csv``, ``DIR/points.md`` -- the special points, typed;
* ``DIR/slopes.csv``, ``DIR/slopes.md`` -- one-sided joint slopes at them;
* ``DIR/actuation.csv``, ``DIR/actuation.md`` -- amplification, stroke, actuator
  range and rank per actuation choice and branch at the working point;
* ``DIR/ranges.csv``, ``DIR/ranges.md`` -- branch lengths and joint ranges of motion;
* ``DIR/gyrations.csv``, ``DIR/gyrations.md`` -- on a periodic path: the joint
  ranges over one turn of each closed curve, and (printed, and in
  ``metrics.json`` as ``range_factor``) the factor between the total ranges of
  the gyration with the most constant joints and the one with none (Section 4.3);
* ``DIR/metrics.json`` -- all of it, with the command line;
* ``DIR/metrics.png`` -- the diagram of the actuated joints of the first
  choice, its parallel singularities marked.

Exit codes: 0 success, 1 the computation failed, 2 bad input.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path as FsPath

import numpy as np

from . import diagram_cli as _dcli

__all__ = ["add_metrics_parser", "cmd_metrics"]

METRICS_EPILOG = """\
actuation: 'all' (every choice: for the 3-US the 8 choices of one joint per leg),
'first' / 'second' (the first / second joint of every leg), or joint names,
e.g. t11,t22,t13; several choices separated by ';'.

working point: --work LAM (default: --lam0); stroke: --stroke LO:HI (default: the
usable stroke between the singularities around the working point).

ranking (--criterion): amplification (largest |dlam/dtheta| of the most-moving
actuator at the working point, among the choices with no parallel singularity or
bifurcation point inside the stroke) or 'actuator range' (smallest).

examples:
  flexkin metrics                                   # 3-US screw motion, all 8 choices
  flexkin metrics three-us --actuation first --work 5 --stroke 2:8 --out out/m
  flexkin metrics --path circle --rho 10 --z 10     # self-motion: removable joints

exit codes: 0 success, 1 the computation failed, 2 bad input.
"""


def add_metrics_parser(sub) -> argparse.ArgumentParser:
    """Register ``metrics`` on the subparsers ``sub`` of :func:`studies.cli.build_parser`."""
    from .registry import MODELS

    models_help = "; ".join(f"{k}: {v.summary}" for k, v in MODELS.items())
    d = sub.add_parser(
        "metrics", help="design metrics per actuation choice from the bifurcation diagram",
        description="Explore the bifurcation diagram of MODEL along a path (as 'flexkin\n"
                    "diagram'), classify its singularities per actuation choice and write\n"
                    "DIR/points, DIR/slopes, DIR/actuation, DIR/ranges (.csv and .md),\n"
                    "DIR/metrics.json "
                    "and DIR/metrics.png.",
        epilog=METRICS_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    d.add_argument("model", metavar="MODEL", nargs="?", default="three-us",
                   help=f"model name, or a user model FILE.py:ClassName (a flexkin.models."
                        f"Mechanism subclass declaring its paths) (default: %(default)s; "
                        f"{models_help})")
    _dcli.add_path_options(d, branch_word="branches stop",
                           lam_defaults="per path, see 'paths' in flexkin diagram --help)")
    _dcli.add_engine_options(d, max_steps_help="maximum number of steps per branch "
                                               "(default: %(default)s)")
    d.add_argument("--max-branches", type=int, default=200,
                   help="budget of traced branches (default: %(default)s)")
    d.add_argument("--actuation", default="all",
                   help="actuation choices: all, first, second or joint names (default: all)")
    d.add_argument("--work", metavar="LAM", help="working value of the path parameter "
                                                 "(default: --lam0)")
    d.add_argument("--stroke", metavar="LO:HI", help="required stroke of the path parameter")
    d.add_argument("--criterion", choices=("amplification", "actuator range"),
                   default="amplification", help="ranking criterion (default: %(default)s)")
    d.add_argument("--samples", type=int, default=200, help=argparse.SUPPRESS)
    d.add_argument("--out", metavar="DIR", default="out",
                   help="output directory (default: %(default)s)")
    d.add_argument("--png", action=argparse.BooleanOptionalAction, default=True,
                   help="write DIR/metrics.png (default: on)")
    d.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    d.set_defaults(func=cmd_metrics)
    return d


def _figure(dg, metrics, act, file):
    """The actuated joints of ``act`` against lam, parallel singularities of ``act`` marked."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, 5.0))
    ax = fig.add_subplot(1, 1, 1)
    names = dg.names
    cols = [names.index(j) for j in act.joints]
    colors = ("tab:blue", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive")
    others = [k for k in range(len(names) - 1) if k not in cols]
    for b in dg.branches:
        if not b.branch.segments:
            continue
        _, U = b.sample(300)
        for k in others:
            ax.plot(U[:, -1], U[:, k], color="0.85", lw=0.8, zorder=1)
        for c, k in zip(colors, cols):
            ax.plot(U[:, -1], U[:, k], color=c, lw=1.5, zorder=2)
    for c, k in zip(colors, cols):
        ax.plot([], [], color=c, lw=1.5, label=f"{names[k]} (actuated)")
    pts = metrics.points
    sel = pts[(pts["kind"] == "parallel singularity") & (pts["actuation"] == act.label)]
    if len(sel):
        for k in cols:
            ax.scatter(sel["lam"], sel[names[k]], marker="x", color="red", s=50, zorder=5)
        ax.scatter([], [], marker="x", color="red", label="parallel singularity")
    folds = pts[pts["kind"] == "fold"]
    if len(folds):
        for k in cols:
            ax.scatter(folds["lam"], folds[names[k]], marker="o", color="black", s=14, zorder=4)
        ax.scatter([], [], marker="o", color="black", s=14, label="fold")
    ax.set_xlabel(names[-1])
    ax.set_ylabel("joint angle")
    ax.set_title(f"{metrics.meta['mechanism']} — {metrics.meta['path']}\n"
                 f"actuated: {act.label}")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(file, dpi=110)


def cmd_metrics(args, argv) -> int:
    from ..continuation.exploration import explore
    from ..design.actuation import actuation_choices
    from ..design.metrics import evaluate
    from ..errors import InputError, NumericalError

    cli = _dcli._cli
    spec, mechanism, path, lam0, options = _dcli._diagram_setup(args)
    problem = mechanism.problem(path)
    lam_name = problem.lam_name
    lam_angle = bool(getattr(args, "lam_angle", lam_name in cli.ANGLE_COORDS))
    work = lam0 if args.work is None else cli.parse_number(args.work, "--work", angle=lam_angle)
    stroke = None if args.stroke is None else cli.parse_range(args.stroke, "--stroke",
                                                              angle=lam_angle)
    if stroke is not None and not stroke[0] < work < stroke[1]:
        raise cli.UsageError(f"--stroke {args.stroke} must contain the working point "
                             f"{lam_name} = {work:g}")
    text = args.actuation.strip()
    choice = [c.strip() for c in text.split(";") if c.strip()] if ";" in text else text
    try:
        acts = actuation_choices(mechanism, choice)
    except (InputError, TypeError) as e:
        raise cli.UsageError(f"--actuation: {e}") from None
    cli.prepare_run(args, f"{cli.PROG} metrics", args.timings)  # --out checked, kernels loaded
    out = args.out_dir
    u0, start = _dcli._diagram_start(args, spec, mechanism, path, lam0)

    t0 = time.perf_counter()
    bar, callback = _dcli._progress(args)
    try:
        dg = explore(problem, u0, lam0, lam_range=options.lam_range,
                     max_branches=args.max_branches, callback=callback, order=options.order,
                     eps=options.eps, tol=options.tol, max_steps=options.max_steps)
    except NumericalError as e:
        raise cli.ComputationError(f"exploration from {lam_name} = {lam0:g} ({start}) failed: "
                                   f"{e}") from None
    finally:
        bar.close()
    if not dg.branches:
        raise cli.ComputationError(f"no branch could be traced from {lam_name} = {lam0:g} "
                                   f"({start}); nothing written")
    t_explore = time.perf_counter() - t0
    try:
        metrics = evaluate(dg, mechanism, path, actuation=acts, work=work, stroke=stroke,
                           criterion=args.criterion)
    except InputError as e:
        raise cli.UsageError(str(e)) from None
    except NumericalError as e:
        raise cli.ComputationError(f"the evaluation failed: {e}") from None
    t_eval = time.perf_counter() - t0 - t_explore
    metrics.meta.update(cli._json_ready({
        "flexkin_version": cli.version(), "command": [cli.PROG, *argv],
        "command_line": shlex.join([cli.PROG, *argv]), "model": args.model,
        "start": {"lam0": lam0, "guess": np.asarray(u0, float).tolist(), "source": start},
        "time_explore_s": t_explore, "time_evaluate_s": t_eval}))
    files = metrics.save(out)
    if args.png:
        png = out / "metrics.png"
        _figure(dg, metrics, acts[0], png)
        files.append(png)

    pts = metrics.points
    kinds = pts["kind"].value_counts().to_dict()
    print(f"{cli.PROG} {cli.version()}: {problem.name}")
    print(f"diagram   {len(dg.branches)} branches, {len(dg.points)} points "
          f"(exploration {t_explore:.2f} s, evaluation {t_eval:.2f} s)")
    print("points    " + ", ".join(f"{k} {v}" for k, v in sorted(kinds.items())))
    sm = pts[pts["kind"] == "self-motion"]
    for joints, grp in sm.groupby("joints", sort=False):
        what = grp["detected_by"].iloc[0].split(" (")[0] if "joints removable" in \
            grp["detected_by"].iloc[0] else f"{joints} removable on this path"
        print(f"self-motion {what}: {joints} constant on branches "
              f"{', '.join(grp['branch'])}")
    if metrics.gyrations is not None:
        print(f"gyrations {len(metrics.gyrations)} (one turn of the path each; "
              f"DIR/gyrations.csv)")
        if metrics.range_factor is not None:
            print(f"ranges    {metrics.range_factor.summary()}")
    best = metrics.actuation[metrics.actuation["rank"] == 1]
    for _, r in best.iterrows():
        print(f"best      branch {r['branch']} at {lam_name} = {r['working_lam']:.6g}: "
              f"{r['actuation']} (amplification {r['amplification']:.6g}, stroke "
              f"[{r['stroke_lo']:.6g}, {r['stroke_hi']:.6g}])")
    for f in files:
        print(f"wrote     {f}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    from .cli import main
    sys.exit(main(["metrics", *sys.argv[1:]]))
