"""Subcommands of the ``leader`` command line.

Every module here named in :data:`leader_cli.main.COMMANDS` defines ``register(subparsers)``,
which adds its parser and sets ``func`` to a callable taking the parsed arguments
and returning an exit status.
"""
