"""Digit: the project's own model (URDF), PlaCo whole-body IK checks, IK-fitted stance regions, meshcat replay.

See robots/digit/README.md.  Nothing heavy is imported here, so ``gtpmip``'s
other subcommands do not pay for PlaCo or meshcat.
"""
