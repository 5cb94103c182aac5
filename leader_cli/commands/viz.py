"""``leader viz``: watch the planner and its attention live in the browser (viser), or replay a recording."""

from __future__ import annotations

import argparse
import os
import sys


class _MapsAction(argparse.Action):
    """``--map`` given again and again: the first is the episode's map, every one is listed in the page's map
    control (in ``more_maps``, beside the project's own scenes)."""

    def __call__(self, parser, namespace, values, option_string=None):
        more = list(getattr(namespace, "more_maps", None) or [])
        if not more:
            setattr(namespace, self.dest, values)
        setattr(namespace, "more_maps", more + [values])


def register(subparsers) -> None:
    from leader import attention
    from leader_cli import flags
    from viz import session

    config = session.SessionConfig
    p = subparsers.add_parser(
        "viz", help="live browser view of the planner and its attention (viser)",
        description="Serve a viser page that drives one episode live (or replays a recording) and shows the "
                    "lanes, the agents, their intentions coloured by attention rank, and the belief beside "
                    "the attention.")
    flags.add_field(p, config, "map", "project scene name (maps/NAME.toml) or a scene file path (default "
                                      "{default}); given more than once, the first is driven and all are listed in "
                                      "the page's map control", action=_MapsAction)
    flags.add_field(p, config, "route", "route name in the scene (default {default})")
    fallback = attention.planner(session.FALLBACK_PLANNER).label
    # Its default, the best planner measured so far, is SessionConfig's (leader.attention.DEFAULT_PLANNER says why).
    flags.add_field(p, config, "planner", f"the attention over intentions: {attention.attention_help(view=True)} "
                                          f"(default {{default}}); a learned planner falls back to {fallback} "
                                          "while its checkpoint does not load", choices=attention.attention_names())
    elsewhere = [b for b in attention.behaviour_names() if b not in attention.behaviour_names(view=True)]
    flags.add_field(p, config, "behaviours", "the proposal over each agent's behaviour towards the ego: "
                                             f"{attention.behaviours_help(view=True)}; {', '.join(elsewhere)}: "
                                             "not in the view (leader drive and leader eval run them)",
                    choices=attention.behaviour_names())
    flags.add_field(p, config, "seed", "episode seed (default {default})")
    budget = p.add_mutually_exclusive_group()
    # No default: a budget given neither way is the session's default time.
    flags.add_field(budget, config, "time_per_move", "planning time per decision [s] (default {default})",
                    flag="--time", default=None)
    flags.add_field(budget, config, "trials", "fixed trial budget per decision instead")
    flags.add_field(p, config, "max_steps", "episode length cap in decisions (default {default})", flag="--steps")
    flags.add_field(p, config, "checkpoint", "LEADER checkpoint (default: the shipped one)")
    flags.add_field(p, config, "searches", "independent searches per decision, side by side in threads, their root "
                                           "bounds averaged (worth it with a free core for each; default {default})")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1, this machine only; any other address warns: "
                        "the page has no login)")
    p.add_argument("--port", type=int, default=8080, help="port (default 8080)")
    p.add_argument("--record", default=None, metavar="FILE",
                   help="save each episode to this replay file (.npz) when it ends or is reset")
    p.add_argument("--replay", default=None, metavar="FILE", help="play back a recorded episode instead")
    p.add_argument("--paused", action="store_true", help="start paused (press Play in the page)")
    p.add_argument("--view-only", action="store_true",
                   help="show the scene and the figures without the controls (no map, route or planner choice, "
                        "no play/pause/step, no recording from the page), e.g. for a demo on a shared network")
    p.set_defaults(func=run)


def run(args) -> int:
    from viz.app import interrupts, network_warning

    if args.paused and args.view_only:
        print("leader viz: --paused and --view-only do not go together (nobody could press Play)", file=sys.stderr)
        return 2
    warning = network_warning(args.host, args.port, view_only=args.view_only)
    if warning:
        print(f"leader viz: {warning}", file=sys.stderr, flush=True)
    # From here a signal stops the view cleanly, also while it still loads the scene and the planner.
    with interrupts():
        try:
            status = _serve(args)
        except KeyboardInterrupt:
            status = 0
    if status == 0:
        # Everything is closed and saved; the interpreter's own teardown of the compiled planner and
        # simulator would add a second or two to the stop.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
    return status


def _serve(args) -> int:
    """Build the view from the options and serve it until a signal; 2 for bad options."""
    from sim2d.errors import MapError
    from sim2d.scene import resolve_scene
    from viz.app import VizApp, serve_forever
    from viz.session import SessionConfig

    try:
        if args.replay:
            app = VizApp.replay(args.replay, host=args.host, port=args.port, view_only=args.view_only)
        else:
            maps = getattr(args, "more_maps", None) or [args.map]
            for extra in maps[1:]:
                resolve_scene(extra)  # a bad one fails here, not in the page
            scene = resolve_scene(args.map)
            route = scene.route(int(args.route) if args.route.isdigit() else args.route)
            time_per_move = args.time if args.time is not None else (
                None if args.trials else SessionConfig.time_per_move)
            config = SessionConfig(map=args.map, route=route.name, planner=args.planner, behaviours=args.behaviours,
                                   seed=args.seed, time_per_move=time_per_move, trials=args.trials,
                                   max_steps=args.steps, checkpoint=args.checkpoint, searches=args.searches)
            app = VizApp.live(config, host=args.host, port=args.port, record_path=args.record,
                              autoplay=not args.paused, view_only=args.view_only, maps=maps)
    except (MapError, OSError, ValueError, KeyError) as exc:
        print(f"leader viz: {exc}", file=sys.stderr)
        return 2
    serve_forever(app, ready=f"leader viz: open {app.url} in a browser (Ctrl-C stops)")
    return 0
