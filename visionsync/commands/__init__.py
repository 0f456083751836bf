"""Subcommands of the ``visionsync`` command line (one module each, see visionsync.cli)."""
