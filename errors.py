"""The exceptions of flexkin: one hierarchy under :class:`FlexkinError`.

::

    FlexkinError
    ├── InputError (ValueError)          bad value of a parameter: names it, the value, what is allowed
    ├── InputTypeError (TypeError)       wrong type of a parameter
    └── NumericalError                   a computation failed on valid input
        ├── ConvergenceError (RuntimeError)   Newton did not converge (where, why, residual)
        │   └── SingularJacobianError         the (bordered) Jacobian is numerically singular
        ├── TaylorDomainError (ArithmeticError)  a Taylor expansion where a function is not analytic
        └── CorankError                       a singular point whose kernel cannot be resolved

Callers that want "the computation failed" catch :class:`NumericalError`; bad input is caught
as :class:`InputError` / :class:`InputTypeError` (or the builtins they subclass). A plain
``ValueError`` or ``TypeError`` that is not a flexkin error is a programming error and is
never turned into "the computation failed". Every class pickles (errors cross process
boundaries in studies).
"""

from __future__ import annotations

__all__ = ["FlexkinError", "InputError", "InputTypeError", "NumericalError", "ConvergenceError",
           "SingularJacobianError", "TaylorDomainError", "CorankError"]


class FlexkinError(Exception):
    """Base class of every exception raised by flexkin on purpose."""


class InputError(FlexkinError, ValueError):
    """A parameter has a value outside what is allowed; the message names both."""


class InputTypeError(FlexkinError, TypeError):
    """A parameter has the wrong type; the message names it and what is accepted."""


class NumericalError(FlexkinError):
    """A computation on valid input failed (no convergence, singular matrix, domain, ...)."""


class TaylorDomainError(NumericalError, ArithmeticError):
    """A Taylor expansion was asked at a point where the function is not analytic.

    Attributes
    ----------
    operation : str
        The elementary operation that failed (``"sqrt"``, ``"log"``, ...).
    detail : str
        The message without the operation prefix.
    """

    def __init__(self, operation: str, message: str):
        self.operation = operation
        self.detail = message
        super().__init__(f"{operation}: {message}")

    def __reduce__(self):
        return (type(self), (self.operation, self.detail), self.__dict__)


class ConvergenceError(NumericalError, RuntimeError):
    """Newton's method did not converge.

    Attributes
    ----------
    residual_norm : float
        Max-norm of the residual at the last iterate.
    iterations : int
        Iterations performed.
    last_step : float
        Max-norm of the last Newton update.
    where : str
        What was being solved.
    """

    def __init__(self, where: str, residual_norm: float, iterations: int, last_step: float,
                 reason: str = "did not converge"):
        self.where = where
        self.residual_norm = float(residual_norm)
        self.iterations = int(iterations)
        self.last_step = float(last_step)
        self.reason = reason
        super().__init__(
            f"{where}: Newton {reason} after {iterations} iterations "
            f"(residual max-norm {residual_norm:.3e}, last step {last_step:.3e})")

    def __reduce__(self):
        return (type(self), (self.where, self.residual_norm, self.iterations, self.last_step,
                             self.reason), self.__dict__)


class SingularJacobianError(ConvergenceError):
    """The (bordered) Jacobian is numerically singular at the point."""


class CorankError(NumericalError):
    """A singular point whose kernel or bifurcation equations could not be resolved."""
