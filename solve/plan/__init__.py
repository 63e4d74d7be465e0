"""Plans: the :class:`~.plan.Plan` record and its JSON (:mod:`.plan`), the independent validator
(:mod:`.validate`) and the cvxpy re-solve of a plan's continuous part (:mod:`.polish`).  This stage
imports only ``gtpmip.dsl`` and ``gtpmip.hfg``: every other stage may read plans."""
