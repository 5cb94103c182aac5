"""Map pipeline benchmark: netconvert import, lane-graph load cold and cached, sizes.

Prints one JSON line per map (the project's own maps in maps/, and the SUMMIT
extracts in ../shared/maps/summit where present):

    python bench/maps.py [--repeat 5]

Keys: map, origin (project | summit-osm | summit-net), import_s (netconvert,
OSM -> .net.xml), load_cold_s (a fresh process: imports, sumolib parse, graph,
flat arrays), load_cached_s (the same load again in a warm process, median),
lanes, junction_lanes, connections.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SUMMIT = ROOT.parent / "shared" / "maps" / "summit"
SUMMIT_MAPS = (("magic", True), ("meskel_square", False), ("highway", True))

_COLD = """
import json, sys, time
t0 = time.perf_counter()
from sim2d.lane_graph import load_lane_graph
g = load_lane_graph(sys.argv[1])
g.arrays
print(json.dumps(time.perf_counter() - t0))
"""


def load_cold(net: Path) -> float:
    out = subprocess.run([sys.executable, "-c", _COLD, str(net)], capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def load_cached(net: Path, repeat: int) -> tuple[float, object]:
    from sim2d.lane_graph import load_lane_graph

    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        g = load_lane_graph(net)
        g.arrays
        times.append(time.perf_counter() - t0)
    return statistics.median(times), g


def measure(name: str, origin: str, net: Path, repeat: int, import_s: float | None) -> dict:
    cold = load_cold(net)
    cached, g = load_cached(net, repeat)
    s = g.summary()
    return dict(bench="maps", map=name, origin=origin, import_s=None if import_s is None else round(import_s, 4),
                load_cold_s=round(cold, 4), load_cached_s=round(cached, 4), lanes=s["lanes"],
                junction_lanes=s["junction_lanes"], connections=s["connections"], lefthand=s["lefthand"])


def timed_import(osm: Path, net: Path, lefthand: bool) -> float:
    from sim2d.osm_import import import_osm

    t0 = time.perf_counter()
    import_osm(osm, net, lefthand=lefthand)
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="loads per map for the cached time (median)")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    from sim2d.scene import load_scene

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for scene_file in sorted((ROOT / "maps").glob("*.toml")):
            scene = load_scene(scene_file)
            osm = scene.network.with_name(scene.network.name.replace(".net.xml", ".osm"))
            imp = timed_import(osm, tmp / f"{scene.name}.net.xml", scene.lefthand) if osm.is_file() else None
            print(json.dumps(measure(scene.name, "project", scene.network, args.repeat, imp)), flush=True)
        if not SUMMIT.is_dir():
            print(json.dumps({"bench": "maps", "skipped": f"no SUMMIT maps at {SUMMIT}"}))
            return 0
        for name, lefthand in SUMMIT_MAPS:
            net = tmp / f"{name}.net.xml"
            imp = timed_import(SUMMIT / f"{name}.osm", net, lefthand)
            print(json.dumps(measure(name, "summit-osm", net, args.repeat, imp)), flush=True)
            print(json.dumps(measure(name, "summit-net", SUMMIT / f"{name}.summit.net.xml", args.repeat, None)),
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
