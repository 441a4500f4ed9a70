"""Subcommands of the ``tauctl`` CLI; one module per command, each with ``add_subparser()``."""
