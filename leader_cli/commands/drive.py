"""``leader drive``: one closed-loop episode, headless, with a progress bar and its metrics (the collisions
counted twice: all of them, and those at the ego's fault, :func:`leader.metrics.at_fault`)."""

from __future__ import annotations

import dataclasses
import json
import sys

from sim2d.errors import MapError


def register(subparsers) -> None:
    from leader import attention
    from leader.driving.loop import DriveConfig
    from leader_cli import flags

    drive = DriveConfig()
    p = subparsers.add_parser("drive", help="drive one episode headless and print its metrics")
    p.add_argument("--map", default="magic", help="project scene name (maps/NAME.toml) or a scene file path")
    p.add_argument("--route", default="0", help="route index or name (index counts within --split)")
    p.add_argument("--split", choices=("train", "test"), default="train", help="which routes --route counts in")
    # The default is the best planner measured so far (attention.DEFAULT_PLANNER says why).
    p.add_argument("--planner", default=attention.DEFAULT_PLANNER, choices=attention.attention_names(),
                   help=f"the attention over intentions: {attention.attention_help()} (default "
                        f"{attention.DEFAULT_PLANNER})")
    p.add_argument("--behaviours", default=None, choices=attention.behaviour_names(),
                   help=f"the proposal over each agent's behaviour towards the ego: {attention.behaviours_help()}")
    p.add_argument("--seed", type=int, default=1, help="episode seed")
    budget = p.add_mutually_exclusive_group()
    # No defaults: what is not given stays as DriveConfig has it.
    flags.add_field(budget, drive.planner, "time_per_move", "planning time per decision [s] (default {default})",
                    flag="--time", default=None)
    budget.add_argument("--trials", type=int, default=None, help="fixed trial budget per decision instead")
    flags.add_field(p, drive, "max_steps", "episode length cap in decisions (default {default})", flag="--steps",
                    default=None)
    flags.add_field(p, drive, "light_rollouts", "the planner's rollouts step a crowd whose agents avoid the ego "
                    "but not each other (faster rollouts; the search tree keeps the full model)")
    flags.add_field(p, drive.planner, "searches", "independent searches per decision, side by side in threads, "
                    "their root bounds averaged (worth it with a free core for each; default {default})",
                    default=None)
    p.add_argument("--checkpoint", default=None, help="LEADER checkpoint (default: the shipped one)")
    p.add_argument("--mix", type=float, default=None,
                   help="with --planner leader: the belief's share in q, q = (1 - MIX) q_G + MIX b, instead of "
                        "the checkpoint's own (0 for checkpoints without one)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    from tqdm import tqdm

    from leader import api
    from leader import attention as attention_mod
    from leader.driving.loop import Episode
    from leader.driving.planner import first_run_note
    from sim2d.scene import resolve_scene

    try:
        scene = resolve_scene(args.map)
        route = api.route_of(scene, args.route, args.split)
    except MapError as exc:
        print(f"leader drive: {exc}", file=sys.stderr)
        return 2
    try:
        name = attention_mod.resolve(args.planner, args.behaviours)
        base = api.drive_config(args.steps, args.trials, args.time, args.searches)
    except ValueError as exc:
        print(f"leader drive: {exc}", file=sys.stderr)
        return 2
    config = dataclasses.replace(base,
                                 light_rollouts=args.light_rollouts)
    spec = attention_mod.planner(name)
    if args.mix is None:
        attention = attention_mod.make_attention(name, seed=args.seed, checkpoint=args.checkpoint)
    elif not spec.learned:
        print("leader drive: --mix applies to --planner leader only", file=sys.stderr)
        return 2
    else:
        try:
            learned = attention_mod.planner(spec.attention).constructor()(seed=args.seed, checkpoint=args.checkpoint,
                                                                          mix=args.mix)
        except ValueError as exc:
            print(f"leader drive: {exc}", file=sys.stderr)
            return 2
        attention = (learned if spec.behaviours == attention_mod.NO_BEHAVIOURS
                     else attention_mod.BehaviourAttention(learned, spec.behaviours, name))
    note = first_run_note()
    if note:
        print(f"leader drive: {note} ...", file=sys.stderr, flush=True)
    episode = Episode(scene, route, attention, config, seed=args.seed)
    bar = tqdm(total=config.max_steps, disable=args.no_progress, desc=f"{scene.name}/{route.name} {spec.label}",
               file=sys.stderr)

    def tick(rec):
        bar.update(1)
        bar.set_postfix(v=f"{rec.speed:.1f}", col=sum(r.collisions for r in episode.records),
                        at_fault=sum(r.at_fault_collisions for r in episode.records))

    metrics = episode.run(tick)
    bar.close()
    # planner: the registry's name, the key that leader eval's run logs use (belief_beh for belief + belief).
    out = dict(map=scene.name, route=route.name, planner=name, seed=args.seed, **metrics.to_dict())
    for k, v in metrics.to_dict().items():
        print(f"{k:>26}: {v:.4g}" if isinstance(v, float) else f"{k:>26}: {v}")
    print(json.dumps(out))
    return 0
