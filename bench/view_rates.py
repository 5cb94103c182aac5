"""Live view rates: decisions per second at the control rate, server-side drawing time, browser frame rate.

Runs ``leader viz``'s live app (default map, route and planner budget) for a
number of decisions and prints one JSON line: decisions per second (3.0 is
real time), mean planner decision time, mean time to build and send one
frame's scene and GUI updates, and, with ``--browser``, the page's animation
frame rate in headless Chromium (software WebGL: a floor, not what a GPU gives).

    .venv/bin/python bench/view_rates.py --decisions 30 --browser
"""

from __future__ import annotations

import argparse
import json
import shutil
import socket
import time
from pathlib import Path

from viz.app import VizApp
from viz.session import SessionConfig

ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--no-first-run", "--disable-sync", "--enable-unsafe-swiftshader"]

_FPS_JS = """() => new Promise(done => {
  let n = 0; const t0 = performance.now();
  function tick() { n += 1; if (performance.now() - t0 < 3000) requestAnimationFrame(tick);
                    else done(1000 * n / (performance.now() - t0)); }
  requestAnimationFrame(tick);
})"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--map", default="magic")
    p.add_argument("--route", default="train-0")
    p.add_argument("--planner", default="ttc", help="a short planner name, as leader viz takes (default %(default)s)")
    p.add_argument("--time", type=float, default=0.3, help="planning time per decision [s]")
    p.add_argument("--decisions", type=int, default=30)
    p.add_argument("--browser", action="store_true", help="attach headless Chromium and measure its frame rate")
    args = p.parse_args()

    config = SessionConfig(map=args.map, route=args.route, planner=args.planner, time_per_move=args.time)
    app = VizApp.live(config, port=free_port(), autoplay=False)
    result = dict(bench="viz", map=args.map, planner=args.planner, time_per_move=args.time)
    pw = browser = None
    try:
        app.start()
        assert app.session.wait_for(0, 60)
        chromium = "/usr/bin/chromium" if Path("/usr/bin/chromium").is_file() else shutil.which("chromium")
        if args.browser and chromium:
            from playwright.sync_api import sync_playwright

            pw = sync_playwright().start()
            browser = pw.chromium.launch(executable_path=chromium, args=ARGS)
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(app.url)
            page.wait_for_timeout(5000)
        s = app.session
        d0, t0, draws0, draw_s0 = s.decisions, time.monotonic(), app.frames_drawn, app.draw_seconds
        s.play()
        if browser is not None:
            result["browser_fps"] = round(page.evaluate(_FPS_JS), 1)
        s.wait_for(args.decisions, timeout=10 * args.decisions)
        wall = time.monotonic() - t0
        n = s.decisions - d0
        frames = [f for f in s.frames if f.is_decision]
        result.update(
            decisions=n, decisions_per_s=round(n / wall, 3), realtime_decisions_per_s=3.0,
            decision_s_mean=round(sum(f.latency_s for f in frames) / max(len(frames), 1), 4),
            step_s_mean=round(s.decision_seconds / max(s.decisions, 1), 4),
            draw_ms_mean=round(1000 * (app.draw_seconds - draw_s0) / max(app.frames_drawn - draws0, 1), 2),
            agents_mean=round(sum(len(f.exo_id) for f in frames) / max(len(frames), 1), 1),
            clients=len(app.server.get_clients()))
    finally:
        if browser is not None:
            browser.close()
        if pw is not None:
            pw.stop()
        app.close()
    print(json.dumps(result), flush=True)


if __name__ == "__main__":
    main()
