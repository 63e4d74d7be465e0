"""The SCIP backend: the only stage that imports pyscipopt.

One model in, one result out (:mod:`.scip_run`), the Ctrl-C and time-limit interrupts of a running
SCIP (:mod:`.interrupt`) and the filter for SoPlex's lines on file descriptor 2
(:mod:`.stderr_filter`).  It may import ``gtpmip.dsl``, ``gtpmip.hfg``, ``gtpmip.solve.plan`` and
``gtpmip.solve.model``; nothing here decides a horizon or a time share.
"""
