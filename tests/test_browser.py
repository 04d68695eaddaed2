"""The viewer pages in headless Chromium: the arm is drawn, replays hold every recorded frame, offline.

Run with ``pytest -m browser``. Needs Debian's ``chromium`` (``/usr/bin/chromium``); without it these
tests are skipped, unless ``PNEUMARM_REQUIRE_BROWSER=1`` (CI), where a missing browser fails.
"""

from __future__ import annotations

import io
import os
import shutil
from pathlib import Path

import mujoco
import numpy as np
import pytest
from test_viewer import MODEL, write_synthetic_run

from pneumarm.viewer import LiveViewer, animation_frame_indices, export_html, load_run, pressure_color, replay
from pneumarm.viewer._models import model_files

pytestmark = pytest.mark.browser

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
# The flags that work on a closed-network, root, GPU-less machine (see the project's CI notes).
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]
VIEWPORT = {"width": 800, "height": 600}
ARM_PIXEL_SHARE = 0.01  # the arm covers several % of the default view; hiding it must change >= 1 %
POSITION_TOLERANCE = 1e-5  # three.js keeps poses in float32
LOAD_TIMEOUT_MS = 30_000


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    if not Path(CHROMIUM).is_file():
        message = f"chromium not found at {CHROMIUM} (Debian: apt-get install chromium)"
        if os.environ.get("PNEUMARM_REQUIRE_BROWSER") == "1":
            pytest.fail(message)
        pytest.skip(message)
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        context = playwright.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("chromium-profile")), executable_path=CHROMIUM, headless=True,
            args=CHROMIUM_FLAGS, viewport=VIEWPORT)
        try:
            yield context
        finally:
            context.close()


@pytest.fixture
def page(browser):
    page = browser.new_page()
    requests: list[str] = []
    page.on("request", lambda request: requests.append(request.url))
    page.requests = requests
    yield page
    page.close()


def open_viewer(page, url: str, node: str = "pneumarm") -> None:
    page.goto(url)
    page.wait_for_function(
        f"() => window.viewer && viewer.scene_tree.children['meshcat'] "
        f"&& viewer.scene_tree.children['meshcat'].children['{node}'] "
        f"&& viewer.scene_tree.children['meshcat'].children['{node}'].children['base']",
        timeout=LOAD_TIMEOUT_MS)
    page.wait_for_timeout(500)  # a few animation frames: the WebGL canvas is drawn


def screenshot(page) -> np.ndarray:
    import imageio.v3 as iio

    return iio.imread(io.BytesIO(page.screenshot()), extension=".png")[..., :3].astype(np.int32)


def arm_pixel_share(page) -> float:
    """Share of the view that changes when the arm's subtree is hidden."""
    shown = screenshot(page)
    page.evaluate("() => { viewer.scene_tree.find(['meshcat', 'pneumarm']).object.visible = false; "
                  "viewer.set_dirty(); }")
    page.wait_for_timeout(300)
    hidden = screenshot(page)
    page.evaluate("() => { viewer.scene_tree.find(['meshcat', 'pneumarm']).object.visible = true; "
                  "viewer.set_dirty(); }")
    changed = np.abs(shown - hidden).sum(axis=2) > 60
    return float(changed.mean())


def animation_state(page) -> dict:
    return page.evaluate("""() => {
        const a = viewer.animator;
        return {actions: a.actions.length, duration: a.duration,
                lengths: [...new Set(a.actions.flatMap(x => x._clip.tracks.map(t => t.times.length)))]};
    }""")


def node_state(page, link: str, visual: str, time_s: float) -> dict:
    return page.evaluate("""([link, visual, time]) => {
        viewer.animator.seek(time);
        const node = viewer.scene_tree.find(['meshcat', 'pneumarm', link]).object;
        const mesh = viewer.scene_tree.find(['meshcat', 'pneumarm', link, visual, '<object>']).object;
        return {position: node.position.toArray(), color: mesh.material.color.toArray()};
    }""", [link, visual, time_s])


def check_replay_page(page, run, frames: int, fps: float, scene_model, ranges) -> None:
    state = animation_state(page)
    assert state["lengths"] == [frames]
    assert state["duration"] == pytest.approx((frames - 1) / fps)
    indices = animation_frame_indices(run.time, fps)
    data = mujoco.MjData(scene_model)
    for frame in (5, frames // 2, frames - 1):
        shown = node_state(page, "extend_slide", "piston_rod", frame / fps)
        data.qpos[:] = run.qpos[indices[frame]]
        mujoco.mj_kinematics(scene_model, data)
        np.testing.assert_allclose(shown["position"], data.xpos[scene_model.body("extend_slide").id],
                                   atol=POSITION_TOLERANCE)
        barrel = node_state(page, "lift_carriage", "extend_barrel", frame / fps)
        expected = pressure_color(run.pressure["extend"][indices[frame]], *ranges["extend"])
        np.testing.assert_allclose(barrel["color"], expected, atol=POSITION_TOLERANCE)


@pytest.fixture(scope="module")
def scene_model():
    return mujoco.MjModel.from_xml_path(str(model_files(MODEL).mjcf))


def test_live_page_draws_the_arm(page):
    with LiveViewer(MODEL, speed=float("inf")) as viewer:
        ranges = viewer.scene.pressure_ranges
        viewer.update(0.0, viewer.scene.model.qpos0, {j: ranges[j][1] for j in ranges},
                      dict.fromkeys(ranges, True), {"extend": 0.15})
        open_viewer(page, viewer.web_url)
        assert arm_pixel_share(page) > ARM_PIXEL_SHARE
        color = page.evaluate("() => viewer.scene_tree.find(['meshcat', 'pneumarm', 'lift_carriage', "
                              "'extend_barrel', '<object>']).object.material.color.toArray()")
        np.testing.assert_allclose(color, pressure_color(ranges["extend"][1], *ranges["extend"]), atol=1e-6)


def test_replay_page_holds_every_recorded_frame(page, tmp_path, scene_model):
    run = load_run(write_synthetic_run(tmp_path / "run", duration=2.0))
    with replay(run.folder, fps=30) as loaded:
        open_viewer(page, loaded.web_url)  # a browser that connects after the animation was set
        check_replay_page(page, run, loaded.frames, 30, scene_model, loaded.scene.pressure_ranges)
        assert arm_pixel_share(page) > ARM_PIXEL_SHARE


def test_exported_html_opens_offline_and_holds_every_frame(page, tmp_path, scene_model):
    run = load_run(write_synthetic_run(tmp_path / "run", duration=1.5))
    html_path = tmp_path / "export" / "replay.html"
    exported = export_html(run.folder, html_path, fps=30)
    open_viewer(page, html_path.as_uri())
    network = [url for url in page.requests if not url.startswith(("file:", "data:", "blob:"))]
    assert network == []
    check_replay_page(page, run, exported.frames, 30, scene_model, exported.scene.pressure_ranges)
    assert arm_pixel_share(page) > ARM_PIXEL_SHARE
