"""Regenerate the figures of the paper's Sections 4.2-4.3 in one command.

::

    python -m flexkin.studies.paper_figures [--out docs/figures]

runs ``flexkin diagram`` for the vertical path (Fig. 3a, poses of Fig. 3c) and
for the circle (rho, z) = (10, 10) (Fig. 4a, poses of Fig. 4b) at the paper's
parameters (R = 10, alpha = 90 deg) and copies the figures to ``OUT`` as
``vertical_diagram.png``, ``vertical_poses.png``, ``circle_diagram.png`` and
``circle_poses.png`` (the diagrams themselves stay in ``OUT/vertical`` and
``OUT/circle``).
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from .cli import main as flexkin

RUNS = {
    "vertical": ["diagram", "three-us", "--param", "alpha=90deg", "--path", "vertical",
                 "--rho", "0", "--phi", "0", "--lam=-20:20"],
    "circle": ["diagram", "three-us", "--param", "alpha=90deg", "--path", "circle",
               "--rho", "10", "--z", "10"],
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m flexkin.studies.paper_figures", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/figures", help="output folder (default: %(default)s)")
    ap.add_argument("-q", "--quiet", action="store_true")
    args = ap.parse_args(argv)
    out = Path(args.out)
    for name, cmd in RUNS.items():
        rc = flexkin(cmd + ["--out", str(out / name)] + (["--quiet"] if args.quiet else []))
        if rc != 0:
            return rc
        for kind in ("diagram", "poses"):
            shutil.copyfile(out / name / f"{kind}.png", out / f"{name}_{kind}.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
