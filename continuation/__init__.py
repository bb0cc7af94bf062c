"""continuation — higher-order (ANM) continuation of ``R(u, lam) = 0``.

Knows nothing of mechanisms: a :class:`Problem` holds a residual written with
numpy functions; :func:`continue_branch` traces one branch as a string of
Taylor series (:class:`Branch`), on which folds, events and bifurcations are
located exactly; :func:`explore` builds the whole :class:`Diagram` reachable
from a start point (branch switching by the algebraic bifurcation equations,
curves of singular points on an extended system).
"""

from .arraytape import ArrayTape, ArrayTracer, trace_array
from .anm import ANMContinuer, ANMOptions, ContState, continue_branch, initial_tangent
from .bifurcation import PointAnalysis, analyze_point, bifurcation_tangents
from .branch import Branch, Counters, Segment, SpecialPoint, Termination
from .diagram import Diagram, DiagramBranch, DiagramPoint
from .dual import Dual
from .errors import ConvergenceError, SingularJacobianError, TaylorDomainError
from .exploration import explore
from .exploration_singular import explore_singular
from .problem import Problem, solve
from .singular import (SingularCurve, SingularCurveProblem, continue_singular, kernel_analysis,
                       solve_singular)
from .tape import Tape, Tracer, trace
from .taylor import Taylor

__all__ = [
    "ANMContinuer", "ANMOptions", "ArrayTape", "ArrayTracer", "Branch", "ContState",
    "ConvergenceError", "Counters", "Diagram", "DiagramBranch", "DiagramPoint", "Dual",
    "PointAnalysis", "Problem", "Segment",
    "SingularCurve", "SingularCurveProblem", "SingularJacobianError", "SpecialPoint", "Tape",
    "Taylor", "TaylorDomainError", "Termination", "Tracer", "analyze_point",
    "bifurcation_tangents", "continue_branch", "continue_singular", "explore",
    "explore_singular", "initial_tangent", "kernel_analysis", "solve", "solve_singular", "trace",
    "trace_array",
]
