"""SCIP's vocabulary, the one place pyscipopt is imported.

The encoder writes its constraints in these names (``Model``, ``quicksum``); the runs, interrupts and
event handlers of the backend use the rest.  Another MIP solver would be one more module beside this
one, and every other stage would find SCIP's names here only.
"""

from pyscipopt import SCIP_EVENTTYPE, SCIP_PARAMSETTING, SCIP_STAGE, Eventhdlr, Expr, Model, quicksum
from pyscipopt.scip import CONST

__all__ = ["CONST", "SCIP_EVENTTYPE", "SCIP_PARAMSETTING", "SCIP_STAGE", "Eventhdlr", "Expr", "Model", "quicksum"]
