"""Lower bounds over whole classes of plans: the path bound (:mod:`.path_bound`) and the order bound
over cells of a letter (:mod:`.order_bound`).  They may import ``gtpmip.dsl``, ``gtpmip.hfg`` and
``gtpmip.solve.model``, never the backend or the policy."""
