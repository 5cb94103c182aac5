"""``leader maps``: import OpenStreetMap extracts and inspect lane graphs."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from sim2d.errors import MapError


def register(subparsers) -> None:
    parser = subparsers.add_parser("maps", help="import OSM extracts, inspect lane graphs")
    sub = parser.add_subparsers(dest="maps_command", metavar="ACTION", required=True)

    imp = sub.add_parser("import", help="convert an OSM file into a SUMO network with netconvert")
    imp.add_argument("osm", type=Path, help="OpenStreetMap XML file")
    side = imp.add_mutually_exclusive_group(required=True)
    side.add_argument("--lefthand", dest="lefthand", action="store_true", help="left-hand traffic (UK, Singapore)")
    side.add_argument("--righthand", dest="lefthand", action="store_false", help="right-hand traffic")
    imp.add_argument("-o", "--output", type=Path, required=True, help="the .net.xml to write")
    imp.set_defaults(func=_import)

    info = sub.add_parser("info", help="load a network or scene and print a summary")
    info.add_argument("path", type=Path, help="a .net.xml file, a scene .toml, or a project scene's name (magic)")
    info.add_argument("--json", action="store_true", help="print one JSON object only")
    info.set_defaults(func=_info)


def _import(args) -> int:
    from sim2d.lane_graph import load_lane_graph
    from sim2d.osm_import import import_osm

    try:
        out = import_osm(args.osm, args.output, lefthand=args.lefthand)
        graph = load_lane_graph(out)
    except MapError as exc:
        print(f"leader maps import: {exc}", file=sys.stderr)
        return 2
    s = graph.summary()
    print(f"wrote {out}: {s['lanes']} lanes ({s['junction_lanes']} junction lanes), "
          f"{s['connections']} connections, {'left' if s['lefthand'] else 'right'}-hand traffic")
    return 0


def _info(args) -> int:
    from sim2d.lane_graph import load_lane_graph

    try:
        if args.path.suffix == ".toml" or not args.path.is_file():
            from sim2d.scene import resolve_scene

            scene = resolve_scene(args.path)
            graph = scene.lane_graph()
            summary = dict(scene=scene.name, **graph.summary(),
                           routes=len(scene.routes),
                           train_routes=len(scene.routes_for("train")),
                           test_routes=len(scene.routes_for("test")))
        else:
            graph = load_lane_graph(args.path)
            summary = graph.summary()
    except MapError as exc:
        print(f"leader maps info: {exc}", file=sys.stderr)
        return 2
    if not args.json:
        for k, v in summary.items():
            print(f"{k:>16}: {v}")
    print(json.dumps(summary))
    return 0
