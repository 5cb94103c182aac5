"""The page in a real browser: headless Chromium loads the live view, draws the scene and the attention colours.

Drives Debian's Chromium (``/usr/bin/chromium``, or ``chromium`` on the PATH)
through Playwright's Python API; it never downloads a browser, and skips where
Chromium is absent (the test summary then says so in a banner; with
``LEADER_REQUIRE_BROWSER=1``, as in CI, it fails instead). WebGL runs on
SwiftShader (software), so this is slow.

Set ``LEADER_VIZ_SCREENSHOT=docs/screenshot.png`` to keep the screenshot of the
live scene.
"""

from __future__ import annotations

import dataclasses
import io
import os
import shutil
import socket
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import REQUIRE_BROWSER
from viz import palette
from viz.app import VizApp
from viz.session import SessionConfig

CHROMIUM = "/usr/bin/chromium" if Path("/usr/bin/chromium").is_file() else shutil.which("chromium")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--no-first-run", "--disable-sync", "--enable-unsafe-swiftshader"]
VIEWPORT = {"width": 1280, "height": 800}
# A colour counts when every channel is this close [0-255] ...
TOLERANCE = 28
# ... or a rendered (tone-mapped) colour when its hue is this close [deg].
HUE_WINDOW = 22.0

# One worker runs the module, so the module-scoped browser is launched once.
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("browser")]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def count_near(image: np.ndarray, colour, tol: int = TOLERANCE) -> int:
    """Pixels of an (H, W, 3) image within ``tol`` of ``colour`` in every channel."""
    return int((np.abs(image.astype(np.int16) - np.array(colour, dtype=np.int16)) <= tol).all(axis=-1).sum())


def hue_saturation(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hue [deg] and saturation (0-1) of (..., 3) RGB values."""
    x = np.asarray(rgb, dtype=np.float64) / 255.0
    hi, lo = x.max(axis=-1), x.min(axis=-1)
    chroma = hi - lo
    r, g, b = x[..., 0], x[..., 1], x[..., 2]
    safe = np.where(chroma > 0, chroma, 1.0)
    hue = np.select([hi == r, hi == g], [((g - b) / safe) % 6.0, (b - r) / safe + 2.0], (r - g) / safe + 4.0)
    return np.where(chroma > 0, 60.0 * hue, 0.0), np.where(hi > 0, chroma / np.where(hi > 0, hi, 1.0), 0.0)


def count_hue(image: np.ndarray, colour, window: float = HUE_WINDOW, min_saturation: float = 0.3) -> int:
    """Pixels of an (H, W, 3) image of about the hue of ``colour`` and saturated.

    The renderer's tone mapping lightens colours and shifts hues by some
    degrees, so rendered pixels are matched by hue, not value.
    """
    hue, sat = hue_saturation(image)
    want, _ = hue_saturation(np.array(colour))
    diff = np.abs((hue - float(want) + 180.0) % 360.0 - 180.0)
    return int(((diff <= window) & (sat >= min_saturation)).sum())


# The floating GUI panel (its legend and bars carry the same colours) and toasts are left out of the count.
_OVERLAYS_JS = """() => {
  const boxes = [];
  for (const el of document.querySelectorAll('.mantine-Paper-root, .mantine-Notification-root')) {
    const style = getComputedStyle(el);
    if (style.position === 'absolute' || style.position === 'fixed' || el.matches('.mantine-Notification-root')) {
      const r = el.getBoundingClientRect();
      boxes.push([r.x, r.y, r.width, r.height]);
    }
  }
  return boxes;
}"""


def scene_pixels(page) -> np.ndarray:
    """A screenshot as an (H, W, 3) array, with the GUI overlays blanked out (white)."""
    from PIL import Image

    image = np.array(Image.open(io.BytesIO(page.screenshot())).convert("RGB"))
    for x, y, w, h in page.evaluate(_OVERLAYS_JS):
        x0, y0 = max(int(x) - 2, 0), max(int(y) - 2, 0)
        image[y0:int(y + h) + 3, x0:int(x + w) + 3] = 255
    # The axes gizmo in the bottom-left corner is red, green and blue.
    image[-110:, :110] = 255
    return image


def road_drawn(image: np.ndarray) -> bool:
    """Lane centrelines (unlit lines keep their colour exactly) and a lit road surface (darker than the page)."""
    dark = (image.astype(np.int16).sum(axis=-1) < 3 * 200).sum()
    return count_near(image, palette.CENTRELINE, 12) > 100 and dark > 0.015 * image.shape[0] * image.shape[1]


def wait_for_scene(page, timeout: float = 120.0) -> np.ndarray:
    """Screenshots until the road is drawn; the last one."""
    end = time.monotonic() + timeout
    while True:
        image = scene_pixels(page)
        if road_drawn(image) or time.monotonic() > end:
            return image
        page.wait_for_timeout(500)


@pytest.fixture(scope="module")
def browser():
    if CHROMIUM is None:
        why = "chromium not found (/usr/bin/chromium; Debian package chromium): no browser test"
        if REQUIRE_BROWSER:
            pytest.fail(why)
        pytest.skip(why)
    if REQUIRE_BROWSER:
        import playwright.sync_api as sync_api
    else:
        sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


@pytest.fixture
def live_app():
    config = SessionConfig(map="magic", route="train-0", planner="ttc", seed=1, time_per_move=None,
                           trials=10, max_steps=100)
    app = VizApp.live(config, port=free_port())
    app.session.set_speed(4.0)
    app.start()
    # On a cold cache the first decisions wait for the planner's kernels to compile, which on two busy
    # cores (the other test worker compiling too) took over 180 s once: a deadline, not a timing.
    assert app.session.wait_for(12, timeout=600), "the live session did not reach 12 steps in 600 s"
    app.session.pause()
    time.sleep(0.5)
    yield app
    app.close()


def four_intentions(frame, agent_id: int):
    """The frame with ``agent_id`` given four fanned-out intentions of distinct attention."""
    slot = frame.observed_slot(agent_id)
    paths = frame.paths.copy()
    n = int(frame.path_num_points[slot, 0])
    base = frame.paths[slot, 0, :n].astype(np.float64)
    origin = base[0]
    for m, angle in enumerate(np.radians([-50.0, -18.0, 18.0, 50.0])):
        c, s = np.cos(angle), np.sin(angle)
        rel = base - origin
        paths[slot, m, :n] = (origin + rel @ np.array([[c, s], [-s, c]])).astype(np.float32)
        paths[slot, m, n:] = paths[slot, m, n - 1]
    valid = frame.path_valid.copy()
    valid[slot] = False
    valid[slot, :4] = True
    nums = frame.path_num_points.copy()
    nums[slot, :4] = n
    q = frame.q.copy()
    q[slot] = 0.0
    q[slot, :4] = [0.1, 0.2, 0.3, 0.4]
    return dataclasses.replace(frame, paths=paths, path_valid=valid, path_num_points=nums, q=q)


def test_page_draws_the_scene_and_the_attention_colours(browser, live_app, tmp_path):
    app = live_app
    page = browser.new_page(viewport=VIEWPORT)
    second = browser.new_page(viewport=VIEWPORT)
    try:
        page.goto(app.url)
        second.goto(app.url)
        image = wait_for_scene(page)
        # Dismiss the toast that says WebGL runs in software.
        page.evaluate("() => document.querySelectorAll('.mantine-Notification-closeButton').forEach(b => b.click())")
        page.wait_for_timeout(1500)  # let the last frame's updates land
        image = scene_pixels(page)
        page.screenshot(path=str(tmp_path / "live.png"))
        keep = os.environ.get("LEADER_VIZ_SCREENSHOT")
        if keep:
            Path(keep).parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=keep)

        frame = app.session.current()
        assert road_drawn(image), "no road on the page"
        assert count_hue(image, palette.EGO) > 50, "no ego on the page"
        # The highlighted agent's most-attended path (purple: only the highlighted agent has that colour).
        slot = frame.observed_slot(app.highlight_id)
        assert slot >= 0 and palette.rank_levels(frame.q[slot], frame.path_valid[slot]).max() == 3
        assert count_hue(image, palette.PURPLE) > 20, "the most-attended path is missing from the live scene"

        # An agent with four intentions of distinct attention shows all four colours.
        agent = app.highlight_id
        with app.render_lock:
            app.highlight_choice = agent
            app._draw(four_intentions(frame, agent))
        page.wait_for_timeout(2500)
        image = scene_pixels(page)
        page.screenshot(path=str(tmp_path / "four.png"))
        counts = {name: count_hue(image, colour) for name, colour in zip(palette.RANK_NAMES, palette.RANK_COLOURS)}
        assert all(c > 20 for c in counts.values()), counts

        # Closing one of two tabs does not stop the simulation; the other keeps receiving it.
        assert len(app.server.get_clients()) == 2
        second.close()
        n = app.session.decisions_in_episode()
        app.session.play()
        assert app.session.wait_for(n + 2, timeout=60)
        # the server notices the closed tab when its socket closes, which need not be within two decisions
        deadline = time.monotonic() + 30
        while len(app.server.get_clients()) != 1 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert len(app.server.get_clients()) == 1
    finally:
        if not second.is_closed():
            second.close()
        page.close()


def test_view_only_page_has_no_controls(browser):
    config = SessionConfig(map="straight", route="train-0", planner="ttc", seed=1, time_per_move=None,
                           trials=5, max_steps=100)
    app = VizApp.live(config, port=free_port(), view_only=True)
    page = browser.new_page(viewport=VIEWPORT)
    try:
        app.start()
        page.goto(app.url)
        page.get_by_text("View only: this page has no controls.").wait_for(timeout=120_000)
        page.get_by_text("follow ego").wait_for(timeout=30_000)
        for label in ("Play", "Pause", "Step", "Reset", "Save recording"):
            assert page.get_by_role("button", name=label).count() == 0, label
        assert page.get_by_text("planner", exact=True).count() == 0
        assert app.session.wait_for(2, timeout=60)  # it plays without anyone pressing Play
    finally:
        page.close()
        app.close()


def test_page_shows_the_behaviour_belief_and_proposal(browser):
    """A planner with behaviour hypotheses: the highlighted agent's panel lists its behaviours
    towards the ego, belief beside proposal."""
    config = SessionConfig(map="magic", route="train-0", planner="belief", behaviours="belief", seed=1,
                           time_per_move=None, trials=5, max_steps=100)
    app = VizApp.live(config, port=free_port())
    page = browser.new_page(viewport=VIEWPORT)
    try:
        app.session.set_speed(4.0)
        app.start()
        page.goto(app.url)
        assert app.session.wait_for(4, timeout=180)
        app.session.pause()
        frame = app.session.current()
        assert frame.has_behaviours and app.highlight_id is not None
        page.get_by_text("towards the ego").wait_for(timeout=60_000)
        page.get_by_text("inattentive").first.wait_for(timeout=10_000)
    finally:
        page.close()
        app.close()
