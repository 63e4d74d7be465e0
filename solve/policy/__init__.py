"""The solve's policy: which models are built, in which order, with which share of the time.

:mod:`.horizon` is the entry (the horizon policy, from ``solve()`` to the returned plan); first
plans come from :mod:`.starts`, :mod:`.greedy`, :mod:`.rounding` and :mod:`.order_search`, a free
order's portfolio of models from :mod:`.free_order`, and the returned plan (validation, repair,
cvxpy cross-check) from :mod:`.answer`.  The top stage of ``gtpmip.solve``: it may import every
other stage, and none imports it.
"""
