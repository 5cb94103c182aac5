"""IS-DESPOT on Tag and RockSample: discounted reward and search throughput.

One JSON line per (problem, time per move), from the same code as
``leader bench despot`` (:func:`leader.despot.benchmark.run`). The C++ DESPOT
cannot run here; its published figures (about 1 s per move) ride along in the
lines for Tag and RockSample(15, 15).

    python bench/despot.py                                  # everything, 100 episodes
    python bench/despot.py --problems tag --times 0.1 --episodes 20
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys

from leader.despot import benchmark
from leader.despot.config import DESPOT_BENCHMARK

PROBLEMS = ("tag", "rocksample-7-8", "rocksample-11-11", "rocksample-15-15")
TIMES = (1.0, 0.1)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", default=",".join(PROBLEMS),
                        help=f"comma-separated (default {','.join(PROBLEMS)})")
    parser.add_argument("--times", default=",".join(map(str, TIMES)),
                        help="comma-separated seconds per move (default 1,0.1)")
    parser.add_argument("--episodes", type=int, default=100, help="episodes per line")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scenarios", type=int, default=DESPOT_BENCHMARK.num_scenarios)
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    config = dataclasses.replace(DESPOT_BENCHMARK, num_scenarios=args.scenarios)
    for problem in args.problems.split(","):
        for seconds in (float(t) for t in args.times.split(",")):
            line = benchmark.run(problem, episodes=args.episodes, time_per_move=seconds,
                                 seed=args.seed, config=config,
                                 progress=not args.no_progress)
            print(json.dumps(line), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
