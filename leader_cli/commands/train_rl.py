"""``leader train-rl``: the RL baselines (ESAC, SMBPO) on the Gymnasium environment over sim2d.

The options are the fields of :class:`leader.rl.train.RLConfig`; the logic
lives in :mod:`leader.rl.train`. Needs the ``rl`` extra.
"""

from __future__ import annotations

import sys


RL_PACKAGES = ("gymnasium", "stable_baselines3")


def register(subparsers) -> None:
    import importlib.util

    from leader_cli import flags

    missing = [name for name in RL_PACKAGES if importlib.util.find_spec(name) is None]
    if missing:
        p = subparsers.add_parser("train-rl", help="train an RL baseline (needs the rl extra)")
        p.set_defaults(func=lambda args: _missing(missing))
        return
    from leader.rl.train import __doc__ as doc
    from leader.rl.train import RLConfig

    p = subparsers.add_parser("train-rl", help="train an RL baseline (ESAC or SMBPO) on the driving environment",
                              description=doc.splitlines()[0])
    # Defaults suppressed: only what was typed overrides a resumed run's settings.
    flags.add_fields(p, RLConfig, suppress=True)
    p.set_defaults(func=run)


def _missing(names) -> int:
    print(f"leader train-rl: needs {', '.join(names)}: install the rl extra (pip install -e '.[rl]')",
          file=sys.stderr)
    return 2


def run(args) -> int:
    from dataclasses import fields

    from leader.learning.checkpoint import CheckpointError
    from leader.rl.train import RLConfig, resolve_config, train

    names = {f.name for f in fields(RLConfig)}
    given = {k: v for k, v in vars(args).items() if k in names}
    try:
        config = resolve_config(given)
        counters = train(config, print_fn=lambda s: print(s, file=sys.stderr, flush=True))
    except (CheckpointError, ValueError) as exc:
        print(f"leader train-rl: {exc}", file=sys.stderr)
        return 2
    if not config.export:  # an export prints its own line
        print(counters)
    return 0
