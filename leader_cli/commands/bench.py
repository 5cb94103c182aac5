"""``leader bench TARGET``: benchmarks run from the installed package.

Each target is a module ``leader_cli.commands.bench_<target>`` with ``register(subparsers)``.
"""

from __future__ import annotations

import importlib

# Benchmark targets, each a module leader_cli/commands/bench_<name>.py.
TARGETS: tuple[str, ...] = ("despot",)


def register(subparsers) -> None:
    parser = subparsers.add_parser("bench", help="run a benchmark and print JSON lines")
    sub = parser.add_subparsers(dest="target", metavar="TARGET", required=True)
    for name in TARGETS:
        importlib.import_module(f"leader_cli.commands.bench_{name}").register(sub)
