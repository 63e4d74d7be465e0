"""The ``gtpmip`` command line, above every stage: ``check``, ``solve``, ``validate``, ``bench``, and
the subcommands the robots contribute (``view``) through :mod:`.plugins`."""
