"""flexkin — higher-order continuation for the kinematic design of compliant mechanisms.

One distribution, one import namespace:

* :mod:`flexkin.continuation` — the ANM engine (``Problem``, ``continue_branch``,
  ``explore``, ``Branch``, ``Diagram``), independent of mechanisms;
* :mod:`flexkin.models` — mechanisms (``ThreeUS``) and end-effector paths
  (``vertical``, ``circle``, ``radial``);
* :mod:`flexkin.design` — design evaluation from diagrams;
* :mod:`flexkin.studies` — the ``flexkin`` command line, figures and studies.

The main entry points are re-exported here and imported on first use, so that
``import flexkin`` (and the command line) stays fast::

    >>> import flexkin
    >>> mech = flexkin.ThreeUS(R=10.0, alpha=1.5707963267948966)
    >>> problem = mech.problem(flexkin.vertical(rho=0.0, phi=0.0))

Every exception that flexkin raises for a numerical failure derives from
:class:`flexkin.FlexkinError`; bad input raises :class:`ValueError` or
:class:`TypeError` subclasses naming the parameter and the value.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

# name -> submodule that defines it (imported lazily, PEP 562)
_EXPORTS = {
    # the engine
    "Problem": "continuation", "solve": "continuation", "continue_branch": "continuation",
    "ANMOptions": "continuation", "ANMContinuer": "continuation", "Branch": "continuation",
    "SpecialPoint": "continuation", "Termination": "continuation", "explore": "continuation",
    "Diagram": "continuation", "analyze_point": "continuation",
    # errors
    "FlexkinError": "continuation.errors", "ConvergenceError": "continuation.errors",
    "SingularJacobianError": "continuation.errors", "TaylorDomainError": "continuation.errors",
    # models and paths
    "Mechanism": "models", "ThreeUS": "models", "Path": "models", "vertical": "models",
    "circle": "models", "radial": "models", "screw_motion_branches": "models",
    "screw_motion_state": "models",
}

__all__ = sorted(_EXPORTS) + ["__version__"]


def __getattr__(name: str):
    try:
        module = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'flexkin' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
