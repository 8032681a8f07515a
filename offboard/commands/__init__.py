"""Subcommands of ``offboard`` (see :mod:`offboard.cli`)."""
