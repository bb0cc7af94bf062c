"""Typed exceptions of the continuation engine (defined once in :mod:`flexkin.errors`)."""

from __future__ import annotations

from ..errors import (ConvergenceError, CorankError, FlexkinError, InputError, InputTypeError,
                      NumericalError, SingularJacobianError, TaylorDomainError)

__all__ = ["ConvergenceError", "CorankError", "FlexkinError", "InputError", "InputTypeError",
           "NumericalError", "SingularJacobianError", "TaylorDomainError"]
