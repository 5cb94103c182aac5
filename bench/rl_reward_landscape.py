"""The return an RL learner can hope for on ``leader train-rl``'s environment: blind fixed-speed policies.

    python bench/rl_reward_landscape.py                     # 10 episodes per map and speed
    python bench/rl_reward_landscape.py --episodes 3 --speeds 0,1.5,3

Each policy accelerates to its target speed and holds it, looking at no one,
on the training routes of the train-rl maps (the default crowd, episodes of
240 decisions). Per target speed, one JSON line: the mean return per
episode, split into its collision part (the penalty -20 (v^2 + 0.5) per
collision) and the rest, collisions per 1000 steps, distance and speed.

It says what the paper's reward pays for driving at all: a learner that
cannot yet avoid anyone does best near the speed of the best line here, and
standing still (speed 0) is close to it. This measures the task, not speed.
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def hold_speed_returns(target: float, maps, episodes: int, seed: int) -> dict:
    """Mean figures of ``episodes`` episodes per map of the policy that holds ``target`` [m/s]."""
    from leader.driving import reward as reward_mod
    from leader.driving.loop import DriveConfig
    from leader.rl.env import DriveEnv

    streams = np.random.SeedSequence(seed).generate_state(episodes * len(maps))
    ret, penalty, rate, dist, speed = [], [], [], [], []
    for i, name in enumerate(maps):
        env = DriveEnv(map=name, split="train", drive=DriveConfig(max_steps=240))
        for e in range(episodes):
            env.reset(seed=int(streams[i * episodes + e]))
            v, done, total, hits_cost, steps, hits, metres, speeds = 0.0, False, 0.0, 0.0, 0, 0, 0.0, 0.0
            while not done:
                accel = float(np.clip((target - v) * 3.0, -3.0, 3.0))  # reach the target within one step
                _, r, terminated, truncated, info = env.step(np.array([accel], dtype=np.float32))
                done = terminated or truncated
                v = info["speed"]
                total, steps, metres, speeds = total + r, steps + 1, metres + info["distance"], speeds + v
                if info["collisions"]:
                    hits += info["collisions"]
                    hits_cost -= reward_mod.collision_penalty(v)
            ret.append(total)
            penalty.append(hits_cost)
            rate.append(1000.0 * hits / steps)
            dist.append(metres)
            speed.append(speeds / steps)
    ret, penalty = np.asarray(ret), np.asarray(penalty)
    return dict(target_speed=target, episodes=len(ret), mean_return=float(ret.mean()),
                return_2sem=float(2 * ret.std(ddof=1) / np.sqrt(len(ret))) if len(ret) > 1 else None,
                collision_part=float(penalty.mean()), driving_part=float((ret - penalty).mean()),
                collisions_per_1000_steps=float(np.mean(rate)), distance_m=float(np.mean(dist)),
                mean_speed=float(np.mean(speed)))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--maps", default="magic,meskel,highway")
    p.add_argument("--speeds", default="0,0.5,1,1.5,2,2.5,3,4,6", help="target speeds [m/s], comma-separated")
    p.add_argument("--episodes", type=int, default=10, help="episodes per map and speed")
    p.add_argument("--seed", type=int, default=2026)
    args = p.parse_args(argv)
    maps = [m.strip() for m in args.maps.split(",") if m.strip()]
    for target in (float(s) for s in args.speeds.split(",")):
        print(json.dumps(hold_speed_returns(target, maps, args.episodes, args.seed)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
