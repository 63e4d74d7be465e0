"""The intermediate representation that both front ends produce.

Everything downstream (grounding, the graph, the MICP, the validator) reads
only these records, never DSL objects or HPD text.  They are lifted: action
schemas refer to their object parameters through :class:`~gtpmip.dsl.expr.Param`
leaves, and grounding (``gtpmip.hfg.ground``) substitutes objects into them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import Location
from .expr import Arg, Constraint, Expr, Param, Sym


@dataclass(frozen=True)
class Atom:
    """A predicate applied to arguments: lifted (``Param`` args) in schemas, ground in problems."""

    predicate: str
    args: tuple[Arg, ...] = ()

    def __str__(self) -> str:
        return f"({' '.join([self.predicate, *map(str, self.args)])})"

    def ground(self, binding: dict[Param, str]) -> "Atom":
        return Atom(self.predicate, tuple(binding[a] if isinstance(a, Param) else a for a in self.args))


EQUALITY = "="  # the built-in static predicate of PDDL's :equality


@dataclass
class PredicateDef:
    name: str
    param_types: tuple[str, ...]


@dataclass
class VariableDef:
    """A lifted continuous variable, ``pose(?b)`` of shape 2 or the HPD scalar ``x(?obj)``.

    ``style`` decides the names in plans: ``"lifted"`` gives ``pose(b3)``
    (a list value for shape > 1), ``"hpd"`` concatenates, giving ``xb3``.
    """

    name: str
    param_types: tuple[str, ...] = ()
    shape: int = 1
    lower: float = -np.inf
    upper: float = np.inf
    style: str = "lifted"

    def base_name(self, args: tuple[str, ...]) -> str:
        if self.style == "hpd":
            return self.name + "".join(args)
        return self.name + (f"({','.join(args)})" if args else "")

    def entry_name(self, args: tuple[str, ...], index: int) -> str:
        base = self.base_name(args)
        return f"{base}[{index}]" if self.shape > 1 else base

    def sym(self, args: tuple[Arg, ...], index: int = 0) -> Sym:
        return Sym("state", self.name, tuple(args), index, size=self.shape)


@dataclass
class ControlDef:
    """A decision variable of an action (a velocity, a placement point) with a box bound."""

    name: str
    shape: int
    lower: np.ndarray
    upper: np.ndarray


@dataclass
class ActionSchema:
    """A lifted action: symbolic pre/effects, guards on the state before, controls, continuous effects.

    ``effects`` maps a lifted state leaf to its next value, an affine
    expression over the state before the step and the action's controls;
    every entry not listed keeps its value (the frame).
    """

    name: str
    params: tuple[Param, ...] = ()
    pre_pos: list[Atom] = field(default_factory=list)
    pre_neg: list[Atom] = field(default_factory=list)
    add: list[Atom] = field(default_factory=list)
    delete: list[Atom] = field(default_factory=list)
    guards: list[Constraint] = field(default_factory=list)
    controls: list[ControlDef] = field(default_factory=list)
    effects: list[tuple[Sym, Expr]] = field(default_factory=list)
    cost: Expr | None = None
    location: Location | None = None

    def control_sym(self, control: str, index: int = 0) -> Sym:
        shape = next(c.shape for c in self.controls if c.name == control)
        return Sym("control", control, (self.name,), index, size=shape)


@dataclass
class DomainIR:
    name: str
    types: dict[str, str | None] = field(default_factory=lambda: {"object": None})
    constants: dict[str, str] = field(default_factory=dict)
    predicates: dict[str, PredicateDef] = field(default_factory=dict)
    variables: dict[str, VariableDef] = field(default_factory=dict)
    actions: list[ActionSchema] = field(default_factory=list)
    location: Location | None = None

    def is_subtype(self, t: str, of: str) -> bool:
        while t is not None:
            if t == of:
                return True
            t = self.types.get(t)
        return False

    def action(self, name: str) -> ActionSchema:
        return next(a for a in self.actions if a.name == name)


@dataclass
class TaskConstraint:
    """The paper's H: a union of regions (each a conjunction) that must hold.

    ``when`` is ``"always"`` (every level), ``"final"`` (the last level) or
    ``"action"`` (whenever ``action`` is taken, over the state before it and
    its controls).  A single region is a union of one.
    """

    when: str
    regions: list[list[Constraint]]
    action: str | None = None
    location: Location | None = None


@dataclass
class Separation:
    """At the final state, the points of any two of ``objects`` are at least ``min_distance`` apart.

    An object's point stacks the entries of ``variables`` for it (``pose`` of
    shape 2, or HPD's ``x`` and ``y``).  Distances are in the infinity norm:
    ``|dx| >= d or |dy| >= d``, which implies the Euclidean one, so a plan
    that meets it meets the Euclidean separation too.
    """

    variables: tuple[str, ...]
    objects: tuple[str, ...]
    min_distance: float
    location: Location | None = None


@dataclass
class Objective:
    """Minimise the sum over steps of ``stage`` (convex in ``delta`` and state leaves)
    plus each taken action's cost; ``count_actions`` adds 1 per real action."""

    stage: Expr | None = None
    count_actions: bool = False


@dataclass
class ProblemIR:
    name: str
    domain: DomainIR
    objects: dict[str, str] = field(default_factory=dict)
    init_atoms: set[Atom] = field(default_factory=set)
    init_values: dict[Sym, float] = field(default_factory=dict)
    goal_pos: list[Atom] = field(default_factory=list)
    goal_neg: list[Atom] = field(default_factory=list)
    goal_constraints: list[Constraint] = field(default_factory=list)
    task_constraints: list[TaskConstraint] = field(default_factory=list)
    separations: list[Separation] = field(default_factory=list)
    objective: Objective = field(default_factory=lambda: Objective(count_actions=True))
    source: str = "dsl"
    location: Location | None = None
    notes: list[str] = field(default_factory=list)

    def all_objects(self) -> dict[str, str]:
        """Problem objects and domain constants together."""
        return {**self.domain.constants, **self.objects}
