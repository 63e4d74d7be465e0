"""Turning a grounded task and its graph into a mixed-integer model.

The encoder (:mod:`.encode`), compressed motion runs (:mod:`.compress`), the graphs of compressed
runs (:mod:`.graphs`) and action skeletons (:mod:`.skeleton`).  It may import ``gtpmip.dsl``,
``gtpmip.hfg`` and ``gtpmip.solve.plan``; models are handed to :mod:`gtpmip.solve.backend` to run.
"""
