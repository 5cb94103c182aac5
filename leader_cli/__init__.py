"""The ``leader`` command line: one entry point (:func:`leader_cli.main.main`), one subcommand per job.

It sits above every other package of the project (it drives :mod:`leader` and
serves :mod:`viz`), so nothing in :mod:`sim2d`, :mod:`leader` or :mod:`viz`
imports it.
"""
