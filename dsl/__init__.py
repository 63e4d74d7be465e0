"""Front ends: the Python modelling DSL and the HPD/PDDL reader, both producing the IR of :mod:`gtpmip.dsl.ir`."""

from . import errors
from .expr import Constraint, Expr, Vec, between, norm, sum_squares
from .model import Domain, Problem, TypeHandle, any_of, delta

__all__ = ["errors", "Constraint", "Expr", "Vec", "between", "norm", "sum_squares",
           "Domain", "Problem", "TypeHandle", "any_of", "delta", "load"]


def load(domain_path: str, problem_path: str):
    """Read an HPD or STRIPS PDDL domain/problem pair into a :class:`gtpmip.dsl.ir.ProblemIR`."""
    from .hpd import load as _load

    return _load(domain_path, problem_path)
