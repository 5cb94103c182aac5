"""``leader bench despot``: the IS-DESPOT planner on Tag, RockSample or Tiger.

Plays episodes with a progress bar on stderr and ends with one JSON line on
stdout (see :func:`leader.despot.benchmark.run`).
"""

from __future__ import annotations

import dataclasses
import json


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "despot",
        help="episodes of the IS-DESPOT planner on a classic POMDP",
        description="Episodes of the IS-DESPOT planner; prints one JSON line.",
    )
    parser.add_argument("--problem", default="tag",
                        help="tiger, tag or rocksample-N-K (e.g. rocksample-7-8); default tag")
    parser.add_argument("--time", type=float, default=None,
                        help="seconds per move (default 1, or none when --trials is given)")
    parser.add_argument("--trials", type=int, default=None, help="trials per move")
    parser.add_argument("--episodes", type=int, default=100, help="episodes (default 100)")
    parser.add_argument("--seed", type=int, default=0, help="root seed (default 0)")
    parser.add_argument("--scenarios", type=int, default=None, help="K (default 500)")
    parser.add_argument("--depth", type=int, default=None, help="search depth (default 90)")
    parser.add_argument("--rollout-depth", type=int, default=None,
                        help="default-policy steps from a new node (default 90)")
    parser.add_argument("--max-steps", type=int, default=None, help="steps per episode")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(func=main)


def main(args) -> int:
    from leader.despot import benchmark
    from leader.despot.config import DESPOT_BENCHMARK

    if args.episodes < 1:
        raise SystemExit("leader bench despot: --episodes must be at least 1")
    time_per_move = args.time
    if time_per_move is None and args.trials is None:
        time_per_move = 1.0
    overrides = {
        "num_scenarios": args.scenarios,
        "depth": args.depth,
        "rollout_depth": args.rollout_depth,
    }
    try:
        config = dataclasses.replace(
            DESPOT_BENCHMARK,
            time_per_move=time_per_move,
            max_trials=args.trials,
            **{k: v for k, v in overrides.items() if v is not None},
        )
        result = benchmark.run(
            args.problem,
            episodes=args.episodes,
            time_per_move=time_per_move,
            max_trials=args.trials,
            seed=args.seed,
            config=config,
            max_steps=args.max_steps,
            progress=not args.no_progress,
        )
    except ValueError as err:
        raise SystemExit(f"leader bench despot: {err}") from None
    print(json.dumps(result), flush=True)
    return 0
