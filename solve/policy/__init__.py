"""The solve's policy: which models are built, in which order, with which share of the time.

:mod:`.horizon` is the entry (from ``solve()`` to the returned plan): it grounds the task, builds the
graph and hands the task to one policy, :mod:`.unit` (unit steps: the fewest actions, then the
objective), :mod:`.runs` (compressed motion: runs of a repeated action) or the STRIPS search.  Every
stage reads one :class:`.context.SolveContext` (the task, the options, the :class:`.context.Budget`
of time shares, the ledger of runs) and builds its models through :func:`.models.run`.  First plans
come from :mod:`.starts`, :mod:`.greedy`, :mod:`.rounding` and :mod:`.order_search`, a free order's
portfolio of models from :mod:`.free_order`, and the returned plan (validation, repair, cvxpy
cross-check) from :mod:`.answer`.  The top stage of ``gtpmip.solve``: it may import every other
stage, and none imports it.
"""
