"""Pure STRIPS tasks: ascending feasibility MIPs (:mod:`.search`) capped by a greedy best-first plan
(:mod:`.greedy`).  It may import ``gtpmip.dsl``, ``gtpmip.hfg`` and the backend."""
