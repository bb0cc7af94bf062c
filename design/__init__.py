"""design — design evaluation of mechanisms from their bifurcation diagrams.

Metrics per actuation choice (joint slopes, amplification ratios, turning
points, parallel singularities, bifurcations on the working path), workspace
maps, flexure sizing and the optimisation objective. Built on :mod:`models` and
:mod:`continuation`; used by :mod:`studies`.
"""

from .actuation import Actuation, actuation_choices, actuation_groups, make_actuation

__all__ = ["Actuation", "actuation_choices", "actuation_groups", "make_actuation"]
