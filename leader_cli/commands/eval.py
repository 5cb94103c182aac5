"""``leader eval``: the paper's evaluation on held-out routes, its tables, and the learning curves.

    leader eval --planners uniform,ttc,leader --runs 400 --out results/NAME            # main table
    leader eval --planners uniform,ttc,leader --runs 150 --out results/NAME --stress   # OUT/stress/
    leader eval --planners uniform,ttc,leader --runs 150 --out results/NAME --summit   # OUT/summit/
    leader eval --planners uniform,oracle_yield --runs 400 --out results/NAME --contested  # OUT/contested/
    leader eval --plot-curves runs/RUN --out results/NAME                              # OUT/curves.png
    leader eval --table-only --out results/NAME [--stress | --summit]                  # tables from the log
    leader eval --results-page [--results-dir results] [--page docs/results.md]        # the page from results/<set>/
    leader eval --diagnose attention --runs 30 --steps 80 --out results/NAME           # OUT/diagnostics.json
    leader eval --diagnose critic --runs 15 --every 6 --steps 80 --out results/NAME    # OUT/critic_check.json
    leader eval --diagnose replay --run-dir runs/RUN --out results/NAME                # OUT/replay_fit.json
    leader eval --diagnose belief --split train --runs 15 --steps 80 --out results/NAME  # OUT/belief_check.json
    leader eval --diagnose belief-fit --split train --runs 24 --steps 80 --out results/NAME  # OUT/belief_fit.json
    leader eval --diagnose collisions --planners oracle,uniform --runs 60 --out results/NAME  # OUT/collisions.json
    leader eval --diagnose alignment --contested --split train --runs 20 --every 4 \
        --loop results/NAME/contested/runs.jsonl --out results/NAME                    # OUT/alignment.json
    leader eval --diagnose rollouts --contested --split train --runs 20 --every 8 --horizon 12 \
        --loop results/NAME/contested/runs.jsonl --out results/NAME                    # OUT/rollouts.json
    leader eval --planners leader --mix 0.3 --runs 60 --out results/NAME              # LEADER with q = 0.7 q_G + 0.3 b
    leader eval --planners uniform,ttc,leader,esac,smbpo --rl-checkpoint esac=runs/esac,smbpo=runs/smbpo \
        --runs 400 --out results/NAME                                                 # with the RL baselines

Running the same command again resumes: finished runs are skipped.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser("eval", help="held-out evaluation: runs, the results table, learning curves",
                              description=__doc__.split("\n\n")[0])
    add_arguments(p)
    p.set_defaults(func=run)


def add_arguments(p) -> None:
    from leader import attention
    from leader.evaluation import diagnosis, protocol
    from leader_cli import flags

    config = protocol.ProtocolConfig
    p.add_argument("--out", default=None, help="output folder (runs.jsonl, config.json, table.md, table.csv); "
                   "required except with --results-page")
    flags.add_field(p, config, "planners", f"comma-separated: {attention.planner_help(evaluation=True)} "
                    "(default {default}; --diagnose belief: uniform)", default=None)
    p.add_argument("--behaviours", default=None, choices=attention.behaviour_names(evaluation=True),
                   help="the proposal over behaviours for each short planner name of --planners ("
                        f"{', '.join(attention.attention_names(evaluation=True))}), which then names that pair: "
                        "--planners belief --behaviours belief runs belief_beh. Names that carry their behaviours "
                        "(belief_beh, oracle_yield) and the RL policies stay as given; without --behaviours every "
                        "name is the run log's own (belief is q = b without behaviours). "
                        f"{attention.behaviours_help(evaluation=True, defaults=False)}")
    flags.add_field(p, config, "runs", "episodes per planner, spread evenly over the routes")
    flags.add_field(p, config, "steps", "decisions per episode at most (3 per second)")
    flags.add_field(p, config, "trials", "IS-DESPOT trials per decision, the same for every planner")
    flags.add_field(p, config, "light_rollouts", "the planners' rollouts step a crowd whose agents avoid the ego "
                    "but not each other (faster rollouts; the search tree keeps the full model)")
    flags.add_field(p, config, "searches", "independent searches per decision, each with the trial budget, side by "
                    "side in threads, their root bounds averaged (default {default})")
    p.add_argument("--workers", type=int, default=2, help="worker processes (spawn); 0 runs in this process")
    p.add_argument("--ray-address", default=None,
                   help="run on Ray: 'local' starts a local Ray with --workers CPUs, else a cluster address")
    p.add_argument("--maps", default=",".join(protocol.PROJECT_MAPS), help="comma-separated project scene names or scene files (.toml) of the main set")
    p.add_argument("--split", choices=("test", "train"), default="test",
                   help="which routes of each scene: test (held out, the default) or train (where "
                        "settings are chosen)")
    sets = p.add_mutually_exclusive_group()
    sets.add_argument("--stress", action="store_true",
                      help="the rare-event set: same routes, more inattentive / cutting-in / non-yielding / "
                           "crossing agents (see --stress-crowd); results in OUT/stress/")
    sets.add_argument("--contested", action="store_true",
                      help="the contested set: same routes, a crowd chosen on the training routes so that knowing "
                           "the hidden intentions and behaviours is worth something (default "
                           + ",".join(f"{k}={v}" for k, v in protocol.CONTESTED_CROWD.items())
                           + "; see --stress-crowd); results in OUT/contested/")
    sets.add_argument("--summit", action="store_true",
                      help="the generalisation set on the real OSM extracts (LEADER_SUMMIT_DIR or "
                           "../shared/maps/summit); results in OUT/summit/")
    p.add_argument("--stress-crowd", default=None,
                   help="crowd settings of --stress or --contested as NAME=VALUE,... (stress default: "
                        + ",".join(f"{k}={v}" for k, v in protocol.STRESS_CROWD.items()) + ")")
    p.add_argument("--summit-cache", default=None, help="where the imported real maps go "
                                                         "(default ~/.cache/leader-py/summit)")
    flags.add_field(p, config, "seed_base", "run k has seed SEED_BASE + k")
    p.add_argument("--scenarios", type=int, default=None,
                   help="scenarios per search, K, for every planner (default: the planner's own, 5)")
    flags.add_field(p, config, "checkpoint", "LEADER checkpoint (default: the shipped one)")
    p.add_argument("--rl-checkpoint", default=None, metavar="NAME=PATH,...",
                   help="the trained policy of each RL planner listed (esac, smbpo, sac): a leader train-rl checkpoint, "
                        "run folder or exported policy (train-rl --export), e.g. esac=runs/esac/last.pt,"
                        "smbpo=runs/smbpo")
    p.add_argument("--mix", type=float, default=None,
                   help="LEADER's belief share in q, q = (1 - MIX) q_G + MIX b, instead of its checkpoint's own "
                        "(0 for checkpoints without one): evaluates OUT/leader-mix-MIX.pt, a copy of the "
                        "checkpoint with that mixture (the tables name it by its digest)")
    p.add_argument("--table-only", action="store_true", help="only rewrite the tables from OUT's runs.jsonl")
    p.add_argument("--results-page", action="store_true",
                   help="only write the results page (--page) from the kept logs, RESULTS_DIR/<set>/ "
                        "(leader/evaluation/results_page.py)")
    p.add_argument("--results-dir", default="results", help="with --results-page: the kept logs (default results)")
    p.add_argument("--page", default="docs/results.md",
                   help="with --results-page: the page it writes (default docs/results.md)")
    p.add_argument("--plot-curves", metavar="RUN_DIR", default=None,
                   help="plot the learning curves of a training run folder into OUT/curves.png instead; "
                        "several as NAME=RUN_DIR,NAME=RUN_DIR (e.g. leader=runs/leader,esac=runs/esac: "
                        "against environment steps, each under its name)")
    p.add_argument("--baselines", default=None,
                   help="with --plot-curves: an eval folder whose planners are drawn as levels "
                        "(default: OUT if it holds runs)")
    p.add_argument("--diagnose", choices=diagnosis.DIAGNOSES, default=None,
                   help="instead of the protocol: 'attention' replays the main set's first --runs runs per planner "
                        "and measures their attention and collisions; 'critic' re-plans LEADER's decisions with "
                        "three attentions and compares the critic's values; 'replay' fits the critic to the "
                        "replay buffer of --run-dir (leader/evaluation/diagnostics.py); 'belief' scores the "
                        "intention belief against the true intentions (leader/evaluation/belief_check.py); "
                        "'belief-fit' records what the belief sees along the runs and picks the likelihood "
                        "settings with the lowest log-loss (leader/evaluation/belief_fit.py); "
                        "'collisions' records and classifies every collision (leader/evaluation/collisions.py); "
                        "'alignment' re-plans q = b with behaviours' decisions under each hand-made attention and "
                        "sets their V-hat against their closed-loop collisions (leader/evaluation/alignment.py); "
                        "'rollouts' forks q = b with behaviours' episodes at its decisions, drives each fork "
                        "--horizon decisions with each hand-made attention and sets the forks' returns against "
                        "the closed-loop collisions (leader/learning/closed_loop_signal.py)")
    p.add_argument("--every", type=int, default=6,
                   help="with --diagnose critic, alignment or rollouts: every EVERY-th decision")
    p.add_argument("--replans", type=int, default=3,
                   help="with --diagnose alignment: searches per attention and decision, each with its own stream")
    p.add_argument("--horizon", type=int, default=12,
                   help="with --diagnose rollouts: decisions each fork drives (3 per second)")
    p.add_argument("--loop", default=None, metavar="RUNS_JSONL",
                   help="with --diagnose alignment or rollouts: the compared attentions' closed-loop runs (a runs.jsonl of "
                        "leader eval on the same set and split), to set V-hat against at-fault collisions")
    p.add_argument("--run-dir", default=None, help="with --diagnose replay: a training run folder (its last.pt)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def planners_of(args) -> tuple[str, ...]:
    """The planners ``--planners`` names; not given: ``ProtocolConfig``'s, or DESPOT-Uniform alone for
    ``--diagnose belief`` (the belief is the same under every attention) and LEADER for ``--diagnose critic``.

    With ``--behaviours``, each short planner name (``belief``) becomes the registry's name of that planner
    with those behaviours (``belief_beh``); the other names stay as given.

    Raises:
        ValueError: a short name has no such behaviours (:func:`leader.attention.resolve`).
    """
    from leader import attention
    from leader.evaluation import protocol

    if args.diagnose == "critic":
        return ("leader",)
    if args.planners is None and args.diagnose in ("alignment", "rollouts"):
        from leader.evaluation.alignment import ALIGNMENT_ATTENTIONS

        return ALIGNMENT_ATTENTIONS
    if args.planners is None:
        names = ("uniform",) if args.diagnose in ("belief", "belief-fit") else protocol.ProtocolConfig.planners
    else:
        names = tuple(p.strip() for p in args.planners.split(",") if p.strip())
    behaviours = getattr(args, "behaviours", None)
    if behaviours is None:
        return names
    short = attention.attention_names(evaluation=True)
    return tuple(attention.resolve(n, behaviours, evaluation=True) if n in short else n for n in names)


def _diagnose(args) -> int:
    from leader.evaluation import diagnosis, protocol
    from leader.learning.checkpoint import CheckpointError

    try:
        if args.diagnose == "replay":
            if not args.run_dir:
                raise ValueError("--diagnose replay needs --run-dir (a training run folder)")
            found = diagnosis.replay(args.run_dir, args.out)
        else:
            if args.every < 1 or args.replans < 1 or args.horizon < 1:
                raise ValueError("--every, --replans and --horizon must be at least 1")
            if args.loop and not Path(args.loop).is_file():
                raise ValueError(f"--loop {args.loop}: no such run log (a runs.jsonl of leader eval)")
            if args.summit:
                raise ValueError("--diagnose reads the project maps' routes: the main set or, with --stress, the "
                                 "stress set (not --summit)")
            planners = planners_of(args)
            diagnosis.check_planners(planners)
            set_name = "stress" if args.stress else "contested" if args.contested else "main"
            crowd = protocol.crowd_pairs(_parse_crowd(args.stress_crowd, set_name)) if set_name != "main" else ()
            config = protocol.ProtocolConfig(planners=planners, runs=args.runs, steps=args.steps,
                                             trials=args.trials, seed_base=args.seed_base,
                                             checkpoint=args.checkpoint, split=args.split, crowd=crowd,
                                             name=set_name, light_rollouts=args.light_rollouts,
                                             searches=args.searches, scenarios=args.scenarios)
            found = diagnosis.diagnose(args.diagnose, config, [m.strip() for m in args.maps.split(",")], args.out,
                                       every=args.every, progress=not args.no_progress, replans=args.replans,
                                       loop=args.loop, horizon=args.horizon)
    except (ValueError, CheckpointError) as exc:
        print(f"leader eval: {exc}", file=sys.stderr)
        return 2
    for row in found.rows:
        print(json.dumps(row))
    for path in found.files:
        print(path)
    return 0


def rl_checkpoints_of(args) -> tuple[tuple[str, str], ...]:
    """``--rl-checkpoint NAME=PATH,...`` as sorted (name, path) pairs, with the shipped policy
    (``leader/rl/data/ALGO.pt``, recorded as ``shipped``) of every RL planner listed without one,
    where one ships."""
    pairs = {}
    for item in filter(None, (s.strip() for s in (args.rl_checkpoint or "").split(","))):
        name, sep, path = item.partition("=")
        if not (sep and name.strip() and path.strip()):
            raise ValueError(f"--rl-checkpoint wants NAME=PATH, not {item!r}")
        if name.strip() in pairs:
            raise ValueError(f"--rl-checkpoint names {name.strip()} twice")
        pairs[name.strip()] = path.strip()
    from leader import attention

    policies = {p.name for p in attention.PLANNERS if p.policy}
    listed = [p for p in planners_of(args) if p not in pairs and p in policies]
    if listed:
        from leader.rl.policy import SHIPPED, shipped_policy

        for name in listed:
            if shipped_policy(name) is not None:
                pairs[name] = SHIPPED
    return tuple(sorted(pairs.items()))


def _parse_crowd(text: str | None, set_name: str = "stress") -> dict:
    from leader.evaluation import protocol
    from sim2d.crowd import parse_overrides

    if text is None:
        return dict(protocol.CONTESTED_CROWD if set_name == "contested" else protocol.STRESS_CROWD)
    return parse_overrides(text, "--stress-crowd")


def _plot(args) -> int:
    from leader.evaluation import curves, protocol, tables
    from leader.metrics import summarise

    out = Path(args.out)
    items = [s.strip() for s in args.plot_curves.split(",") if s.strip()]
    try:
        if len(items) == 1 and "=" not in items[0]:
            c = curves.load_curves(items[0])
            title = f"LEADER learning curves ({Path(items[0]).name})"
        else:
            runs = {}
            for item in items:
                name, sep, folder = item.partition("=")
                if not sep or not name.strip() or not folder.strip():
                    raise curves.CurvesError(f"--plot-curves wants NAME=RUN_DIR for each of several runs, "
                                             f"not {item!r}")
                runs[name.strip()] = curves.load_curves(folder.strip(), x="env_steps")
            c = runs
            title = "learning curves (" + ", ".join(runs) + ")"
    except curves.CurvesError as exc:
        print(f"leader eval: {exc}", file=sys.stderr)
        return 2
    base_dir = Path(args.baselines) if args.baselines else out
    rows = protocol.RunLog(base_dir / protocol.RUNS_FILE).read()
    baselines = {}
    for p in tables.planners_in(rows):
        mine = [r for r in rows if r["planner"] == p]
        if p != "leader" and len(mine) > 1:
            caps = {r.get("max_steps") for r in mine}
            baselines[p] = dict(summarise(mine), max_steps=caps.pop() if len(caps) == 1 else None)
    png = curves.plot_curves(c, out / "curves.png", baselines=baselines, title=title)
    for name, run in (c.items() if isinstance(c, dict) else [("LEADER", c)]):
        print(f"{png}: {name} from {run.source}, x = {run.x_name}, "
              f"{max(len(x) for x, _ in run.series.values())} points")
    return 0


def _with_mix(args) -> None:
    """With ``--mix``: LEADER plans with a copy of its checkpoint that has that mixture, in OUT."""
    from leader.learning.shipped import save_with_mix

    if args.mix is not None and not args.table_only:
        path = save_with_mix(Path(args.out) / f"leader-mix-{args.mix:g}.pt", args.mix, args.checkpoint)
        args.checkpoint = str(path)


def missing_checkpoint(args) -> str | None:
    """One line naming the first checkpoint file the planners need that does not exist, and how to make it;
    None where all exist. LEADER's ``--checkpoint`` counts where a learned planner is listed or ``--mix`` is
    given, each ``--rl-checkpoint`` path where its planner is listed (a run folder stands for its ``last.pt``).

    Raises:
        ValueError: ``--planners`` or ``--rl-checkpoint`` does not parse.
    """
    from leader import attention

    def file_of(path: str) -> Path:
        p = Path(path).expanduser()
        return p / "last.pt" if p.is_dir() else p

    specs = []
    for name in planners_of(args):
        try:
            specs.append(attention.planner(name))
        except ValueError:
            pass  # an unknown name gets its own error where the jobs are made
    learned = [p.name for p in specs if p.learned]
    if args.checkpoint is not None and (learned or args.mix is not None) and not file_of(args.checkpoint).is_file():
        return (f"leader eval: --checkpoint {args.checkpoint}: no such file ({file_of(args.checkpoint)}), needed by "
                f"{', '.join(learned) or '--mix'}; train one with `leader train --maps ... --out runs/NAME` and "
                "pass --checkpoint runs/NAME/last.pt, or leave --checkpoint out for the shipped one")
    policies = {p.name for p in specs if p.policy}
    if not policies:
        return None
    from leader.rl.policy import SHIPPED

    for name, path in rl_checkpoints_of(args):
        if name in policies and path != SHIPPED and not file_of(path).is_file():
            return (f"leader eval: --rl-checkpoint {name}={path}: no such file ({file_of(path)}); train one with "
                    f"`leader train-rl --algo {name} --maps ... --out runs/NAME` and pass "
                    f"--rl-checkpoint {name}=runs/NAME")
    return None


def main_set_title(routes: str, scenes: list[tuple[str, str]]) -> str:
    """The main set's table title: ``routes`` of the project maps where every scene is one of the project's
    (given by name), else ``routes`` of the scenes by name. ``scenes`` holds (key, source) pairs."""
    from sim2d.scene import project_scene_names

    project = set(project_scene_names())
    if all(key == source and key in project for key, source in scenes):
        return f"{routes} of the project maps"
    return f"{routes} of {', '.join(dict.fromkeys(key for key, _ in scenes))}"


def run(args) -> int:
    from leader.evaluation import protocol, tables
    from leader.learning.checkpoint import CheckpointError

    if args.results_page:
        from leader.evaluation import results_page

        try:
            page = results_page.write_page(args.results_dir, args.page)
        except results_page.ResultsPageError as exc:
            print(f"leader eval: {exc}", file=sys.stderr)
            return 2
        print(page)
        return 0
    if args.out is None:
        print("leader eval: --out is required (the output folder), except with --results-page", file=sys.stderr)
        return 2
    if args.plot_curves:
        return _plot(args)
    if not args.table_only:
        try:
            missing = missing_checkpoint(args)
        except ValueError as exc:
            missing = f"leader eval: {exc}"
        if missing:
            print(missing, file=sys.stderr)
            return 2
    try:
        _with_mix(args)
    except (ValueError, CheckpointError) as exc:
        print(f"leader eval: {exc}", file=sys.stderr)
        return 2
    if args.diagnose:
        return _diagnose(args)
    out = Path(args.out)
    try:
        if args.stress:
            name, folder, title = "stress", out / "stress", "Rare-event stress set (held-out routes)"
            crowd = _parse_crowd(args.stress_crowd)
        elif args.contested:
            routes = "held-out routes" if args.split == "test" else "training routes"
            name, folder, title = "contested", out / "contested", f"Contested set ({routes})"
            crowd = _parse_crowd(args.stress_crowd, "contested")
        elif args.summit:
            name, folder, title = "summit", out / "summit", "Generalisation: the real OpenStreetMap maps"
            crowd = {}
        else:
            routes = "Held-out routes" if args.split == "test" else "Training routes"
            name, folder, title = "main", out, f"{routes} of the project maps"
            crowd = {}
        if args.table_only:
            rows = protocol.RunLog(folder / protocol.RUNS_FILE).read()
            if name == "main":
                maps = [str(r["map"]) for r in rows if "map" in r]
                title = main_set_title(routes, [(m, m) for m in maps]) if maps else title
            print(tables.write_tables(rows, folder, title))
            return 0
        config = protocol.ProtocolConfig(
            planners=planners_of(args),
            runs=args.runs, steps=args.steps, trials=args.trials, crowd=protocol.crowd_pairs(crowd),
            seed_base=args.seed_base, checkpoint=args.checkpoint, rl_checkpoints=rl_checkpoints_of(args),
            split=args.split, name=name, light_rollouts=args.light_rollouts, searches=args.searches,
            scenarios=args.scenarios)
        if args.summit:
            from leader.evaluation import summit

            try:
                scenes = summit.summit_scenes(cache=Path(args.summit_cache) if args.summit_cache else None)
            except summit.SummitMissing as exc:
                print(f"leader eval: {exc}", file=sys.stderr)
                return 0
        else:
            scenes = protocol.project_scenes([m.strip() for m in args.maps.split(",") if m.strip()])
            if name == "main":
                title = main_set_title(routes, [(s.key, s.source) for s in scenes])
        jobs = protocol.make_jobs(config, scenes)
    except ValueError as exc:
        print(f"leader eval: {exc}", file=sys.stderr)
        return 2
    try:
        outcome = protocol.run_protocol(jobs, config, folder, workers=args.workers, ray_address=args.ray_address,
                                        progress=not args.no_progress)
    except ValueError as exc:
        print(f"leader eval: {exc}", file=sys.stderr)
        return 2
    rows = protocol.RunLog(folder / protocol.RUNS_FILE).read()
    print(tables.write_tables(rows, folder, title))
    print(json.dumps(dict(set=name, out=str(folder), jobs=len(jobs), done_before=outcome.done_before,
                          ran=outcome.ran, failed=len(outcome.failed), wall_s=round(outcome.wall_s, 1))))
    return 1 if outcome.failed else 0


def main(argv: list[str] | None = None) -> int:
    """``python -m leader_cli.commands.eval ...``: the same command without the ``leader`` front end."""
    import argparse

    p = argparse.ArgumentParser(prog="leader eval", description=__doc__.split("\n\n")[0])
    add_arguments(p)
    return run(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
