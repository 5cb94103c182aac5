"""``leader maps``: import OpenStreetMap extracts, write scenes on them, and inspect lane graphs."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from sim2d.errors import MapError

MAIN_COMPONENT_NOTE = ("main_component: the lanes in the largest set that all reach each other by driving on; "
                       "the other lanes only lead in from or out to the map's edge, or are cut off.")


def register(subparsers) -> None:
    parser = subparsers.add_parser("maps", help="import OSM extracts, inspect lane graphs")
    sub = parser.add_subparsers(dest="maps_command", metavar="ACTION", required=True)

    imp = sub.add_parser("import", help="convert an OSM file into a SUMO network with netconvert",
                         description="Convert an OpenStreetMap export into a SUMO network with lanes and "
                                     "junction lanes. The traffic side is looked up from where the export "
                                     "lies (its <bounds>, or its nodes), or from a driving_side tag in its "
                                     "data: without --lefthand or --righthand that side is used, and a flag "
                                     "that disagrees gets a warning on stderr (the import goes ahead as "
                                     "asked).")
    imp.add_argument("osm", type=Path, help="OpenStreetMap XML file")
    side = imp.add_mutually_exclusive_group()
    side.add_argument("--lefthand", dest="lefthand", action="store_true",
                      help="left-hand traffic: the UK and Ireland, Malta, Cyprus, India, Pakistan, "
                           "Bangladesh, Sri Lanka, Nepal, Japan, Thailand, Singapore, Malaysia, Indonesia, "
                           "Hong Kong, Macau, Australia, New Zealand, southern and eastern Africa (South "
                           "Africa to Kenya and Uganda), Jamaica, Guyana, Suriname and other islands "
                           "(sim2d/traffic_side.py lists them all)")
    side.add_argument("--righthand", dest="lefthand", action="store_false",
                      help="right-hand traffic: everywhere else (continental Europe, the Americas, mainland "
                           "China, Korea, the Middle East, most of Africa)")
    imp.add_argument("-o", "--output", type=Path, required=True, help="the .net.xml to write")
    imp.set_defaults(func=_import, lefthand=None)

    from sim2d.scene_writer import MAX_TEST_OVERLAP, SceneSpec

    spec = SceneSpec()
    scene = sub.add_parser("scene", help="write a scene (spread routes, train/test split, crowd) on a network",
                           description="Choose spread-out ego routes from entry to exit lanes of a SUMO network, "
                                       "split them into training and held-out routes, and write a scene file "
                                       "with the crowd settings; the traffic side is the network's. The same "
                                       "inputs give the same file. Held-out routes are held out: none starts "
                                       "on a road (a SUMO edge, all its lanes side by side) where a training "
                                       "route starts, none ends on a road where one ends, and none runs more "
                                       f"than {MAX_TEST_OVERLAP:.0%} of its length on the roads of any one "
                                       "training route. Where the map has too few such drives, fewer routes "
                                       "are written and the command says why on stderr.")
    scene.add_argument("network", type=Path, help="a .net.xml (from leader maps import)")
    scene.add_argument("-o", "--output", type=Path, required=True, help="the scene .toml to write")
    scene.add_argument("--routes", type=int, default=spec.num_routes,
                       help="routes to choose, fewer where the map has fewer (default %(default)s)")
    scene.add_argument("--test-share", type=float, default=spec.test_share,
                       help="share of the routes held out for evaluation, fewer where the map has too few "
                            "drives apart from the training routes (default %(default)s)")
    scene.add_argument("--cars", type=int, default=spec.num_cars, help="cars in the crowd (default %(default)s)")
    scene.add_argument("--bikes", type=int, default=spec.num_bikes, help="bikes (default %(default)s)")
    scene.add_argument("--pedestrians", type=int, default=spec.num_pedestrians,
                       help="pedestrians (default %(default)s)")
    scene.add_argument("--seed", type=int, default=spec.seed,
                       help="route k's crowd seed is SEED + k (default %(default)s)")
    scene.add_argument("--min-length", type=float, default=spec.min_length,
                       help="the shortest route [m] (default %(default)s)")
    scene.set_defaults(func=_scene)

    info = sub.add_parser("info", help="load a network or scene and print a summary",
                          description="Print a network's or scene's counts and extent, one per line. "
                                      f"{MAIN_COMPONENT_NOTE}")
    info.add_argument("path", type=Path, help="a .net.xml file, a scene .toml, or a project scene's name (magic)")
    info.add_argument("--json", action="store_true", help="print one JSON object instead of the lines")
    info.set_defaults(func=_info)


def _side_note(osm: Path, lefthand: bool | None) -> tuple[bool | None, str]:
    """The side to import ``osm`` with, and what to say on stderr about it (empty: nothing).

    A flag given is kept, with a warning where the export's place says the other side; without a
    flag, the place's side, or None where it cannot tell.
    """
    import xml.etree.ElementTree as ET

    from sim2d.traffic_side import expected_side

    try:
        expected = expected_side(osm)
    except (OSError, ET.ParseError):
        expected = None  # import_osm says what is wrong with the file
    word = {True: "left", False: "right"}
    if lefthand is None:
        if expected is None:
            return None, (f"{osm}: cannot tell its traffic side from where it lies (its bounds straddle a "
                          "border between left- and right-hand traffic, lie at sea, or lie outside the table "
                          "in sim2d/traffic_side.py): give --lefthand or --righthand")
        return expected.lefthand, (f"{osm}: importing with {word[expected.lefthand]}-hand traffic: "
                                   f"{expected.reason}; give --{word[not expected.lefthand]}hand to override")
    if expected is not None and expected.lefthand != lefthand:
        return lefthand, (f"warning: {osm}: --{word[lefthand]}hand given, but {expected.reason}, so it "
                          f"should be imported with --{word[expected.lefthand]}hand; importing with "
                          f"--{word[lefthand]}hand as asked")
    return lefthand, ""


def _import(args) -> int:
    from sim2d.lane_graph import load_lane_graph
    from sim2d.osm_import import check_osm, import_osm

    try:
        check_osm(args.osm)
        lefthand, note = _side_note(args.osm, args.lefthand)
        if note:
            print(f"leader maps import: {note}", file=sys.stderr)
        if lefthand is None:
            return 2
        out = import_osm(args.osm, args.output, lefthand=lefthand)
        graph = load_lane_graph(out)
    except MapError as exc:
        print(f"leader maps import: {exc}", file=sys.stderr)
        return 2
    s = graph.summary()
    print(f"wrote {out}: {s['lanes']} lanes ({s['junction_lanes']} junction lanes), "
          f"{s['connections']} connections, {'left' if s['lefthand'] else 'right'}-hand traffic")
    return 0


def _is_osm_export(path: Path) -> bool:
    """Whether ``path`` is an OpenStreetMap XML file (by its suffix or its root element) rather than a network."""
    if path.suffix.lower() == ".osm" or path.name.lower().endswith(".osm.xml"):
        return True
    import xml.etree.ElementTree as ET

    try:
        _, root = next(ET.iterparse(path, events=("start",)))
    except (OSError, ET.ParseError, StopIteration):
        return False
    return root.tag == "osm"


def _scene(args) -> int:
    from sim2d.scene import load_scene
    from sim2d.scene_writer import SceneSpec, write_scene

    if args.network.is_file() and _is_osm_export(args.network):
        net = args.network.name.removesuffix(".xml").removesuffix(".osm") + ".net.xml"
        print(f"leader maps scene: {args.network}: this is an OpenStreetMap export, not a SUMO network; "
              f"import it first: leader maps import {args.network} "
              f"-o {args.network.with_name(net)}", file=sys.stderr)
        return 2
    try:
        spec = SceneSpec(num_routes=args.routes, test_share=args.test_share, num_cars=args.cars,
                         num_bikes=args.bikes, num_pedestrians=args.pedestrians, seed=args.seed,
                         min_length=args.min_length)
        scene = load_scene(write_scene(args.network, args.output, spec,
                                       report=lambda note: print(f"leader maps scene: {args.network}: {note}",
                                                                 file=sys.stderr)))
        lengths = [scene.route_path(r).length for r in scene.routes]
    except (MapError, ValueError) as exc:
        print(f"leader maps scene: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.output}: {len(scene.routes_for('train'))} training and {len(scene.routes_for('test'))} "
          f"held-out routes of {min(lengths):.0f} to {max(lengths):.0f} m, "
          f"{'left' if scene.lefthand else 'right'}-hand traffic")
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
    if args.json:
        print(json.dumps(summary))
        return 0
    for k, v in summary.items():
        print(f"{k:>16}: {v}")
    print(MAIN_COMPONENT_NOTE)
    return 0
