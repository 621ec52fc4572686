"""Subcommands of the ``grefit`` CLI, one module each."""
