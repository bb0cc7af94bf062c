"""models — mechanisms and end-effector paths.

A :class:`Mechanism` (geometric parameters, named joints, the closed-loop
``constraints(u, X)``) and a :class:`Path` (``lam -> X(lam)``) make a
continuation problem, ``mechanism.problem(path)``.
"""

from .base import Mechanism, check_real, format_params
from .four_bar import CrankPath, FourBar, OutputPath, crank_path
from .paths import Path, circle, radial, vertical
from .three_us import Pose, ThreeUS, screw_motion_branches, screw_motion_state

__all__ = [
    "CrankPath", "FourBar", "Mechanism", "OutputPath", "Path", "Pose", "ThreeUS", "check_real", "circle",
    "crank_path", "format_params", "radial",
    "screw_motion_branches", "screw_motion_state", "vertical",
]

from .beam import Beam, beam_problem  # noqa: E402  (the compliant beam model)

__all__ += ["Beam", "beam_problem"]

from .bratu import Bratu1D, Bratu2D  # noqa: E402  (the Bratu problems, issue 10)

__all__ += ["Bratu1D", "Bratu2D"]
