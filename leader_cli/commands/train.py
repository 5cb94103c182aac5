"""``leader train``: LEADER's minimax training of the attention generator and the critic.

The options are the fields of :class:`leader.learning.train.TrainConfig`; the
logic lives in :mod:`leader.learning.train`. Also runnable as
``python -m leader_cli.commands.train``.
"""

from __future__ import annotations

import sys


def register(subparsers) -> None:
    from leader.learning.train import __doc__ as doc
    from leader.learning.train import TrainConfig
    from leader_cli import flags

    p = subparsers.add_parser("train", help="train the attention generator and critic (paper section 5)",
                              description=doc.splitlines()[0])
    # Defaults suppressed: only what was typed overrides a resumed run's settings.
    flags.add_fields(p, TrainConfig, suppress=True)
    p.set_defaults(func=run)


def run(args) -> int:
    from dataclasses import fields

    from leader.learning.checkpoint import CheckpointError
    from leader.learning.train import TrainConfig, resolve_config, train
    from leader.driving.planner import first_run_note
    from sim2d.scene import resolve_scene

    names = {f.name for f in fields(TrainConfig)}
    given = {k: v for k, v in vars(args).items() if k in names}
    try:
        if "maps" in given:
            given["maps"] = _absolute_scene_paths(given["maps"])
        config = resolve_config(given)
        for name in config.map_names:
            resolve_scene(name)  # a bad map fails here, not in an actor process
        note = None if config.export else first_run_note()
        if note:
            print(f"leader train: {note}, before the first progress line ...", file=sys.stderr, flush=True)
        with _terminate_as_interrupt() as terminated:
            result = train(config, print_fn=lambda s: print(s, file=sys.stderr, flush=True))
    except (CheckpointError, ValueError) as exc:
        print(f"leader train: {exc}", file=sys.stderr)
        return 2
    if isinstance(result, dict) and result.get("interrupted"):
        return 143 if terminated else 130
    return 0


class _terminate_as_interrupt:
    """SIGTERM (a cluster's scheduler, ``kill``) stops the run as Ctrl-C does: a last checkpoint, then
    exit status 143 instead of 130. Truthy once the signal came."""

    def __enter__(self):
        import signal

        self.came = False
        self._previous = signal.getsignal(signal.SIGTERM)

        def handler(signum, frame):
            self.came = True
            raise KeyboardInterrupt

        signal.signal(signal.SIGTERM, handler)
        return self

    def __exit__(self, *exc):
        import signal

        signal.signal(signal.SIGTERM, self._previous)
        return False

    def __bool__(self):
        return self.came


def _absolute_scene_paths(maps: str) -> str:
    """``--maps`` with every scene file made absolute, so that actors and a resumed run find it from any folder."""
    from pathlib import Path

    from sim2d.scene import is_scene_path

    names = [m.strip() for m in maps.split(",") if m.strip()]
    if not any(is_scene_path(m) for m in names):
        return maps
    return ",".join(str(Path(m).resolve()) if is_scene_path(m) else m for m in names)


def main(argv: list[str] | None = None) -> int:
    import argparse

    parser = argparse.ArgumentParser(prog="leader")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["train", *(sys.argv[1:] if argv is None else argv)])
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
