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

from pneumarm.adapters.viewer import LiveViewer, animation_frame_indices, export_html, load_run, pressure_color, replay
from pneumarm.adapters.viewer._models import model_files

pytestmark = pytest.mark.browser

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
# The flags that work on a closed-network, root, GPU-less machine (see the project's CI notes).
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]
VIEWPORT = {"width": 800, "height": 600}
ARM_PIXEL_SHARE = 0.01  # the arm covers several % of the default view; hiding it must change >= 1 %
POSITION_TOLERANCE = 1e-5  # three.js keeps poses in float32
LOAD_TIMEOUT_MS = 30_000
READOUT_KPA = 0.5  # the readout shows whole kPa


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


# --- overlays: title, colour bar, readout, time, controls -------------------------------------------
def overlay(page) -> dict:
    return page.evaluate("""() => ({
        title: document.title,
        heading: document.querySelector('#pneumarm-title').innerText,
        colorbar: document.querySelector('#pneumarm-colorbar').innerText,
        bars: document.querySelectorAll('#pneumarm-colorbar .bar').length,
        time: document.querySelector('#pneumarm-time').innerText,
        rows: Object.fromEntries([...document.querySelectorAll('#pneumarm-readout tbody tr')].map(
            tr => [tr.dataset.joint, [...tr.querySelectorAll('td')].map(td => td.innerText.trim())])),
        controls_open: viewer.gui.closed === false,
    })""")


def assert_not_blank(page, path: Path) -> None:
    image = screenshot(page)
    import imageio.v3 as iio

    iio.imwrite(path, image.astype(np.uint8))
    assert image.std() > 20  # a drawn scene, not a uniform page
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 500


def test_live_page_shows_title_colour_bar_readout_and_time(page, tmp_path):
    with LiveViewer(MODEL, speed=float("inf"), motion="pick_and_place") as viewer:
        ranges = viewer.scene.pressure_ranges
        pressures = {j: ranges[j][0] + 0.5 * (ranges[j][1] - ranges[j][0]) for j in ranges}
        qpos = viewer.scene.model.qpos0.copy()
        qpos[viewer.scene.model.joint("extend").qposadr[0]] = 0.1
        viewer.update(1.25, qpos, pressures, {j: j == "extend" for j in ranges}, {"extend": 0.15})
        open_viewer(page, viewer.web_url)
        shown = overlay(page)
        assert shown["title"] == "pneumarm · mm2_arm: pick_and_place"
        assert shown["heading"].startswith("pneumarm · mm2_arm: pick_and_place")
        assert shown["time"] == "t = 1.250 s"
        assert shown["controls_open"]
        assert set(shown["rows"]) == set(ranges)
        joint, position, error, pressure, valve = shown["rows"]["extend"]
        assert (position, error, valve) == ("100.00 mm", "50.00 mm", "supply")
        assert float(pressure) == pytest.approx(pressures["extend"] / 1e3, abs=READOUT_KPA)
        assert shown["rows"]["lift"][4] == "exhaust"
        # One bar per distinct pressure range, with kPa tick values.
        assert shown["bars"] == len({ranges[j] for j in ranges})
        assert "kPa" in shown["colorbar"] and "500" in shown["colorbar"] and "101" in shown["colorbar"]
        assert_not_blank(page, tmp_path / "live.png")
        # A later frame updates the readout in place.
        viewer.update(2.5, qpos, pressures, dict.fromkeys(ranges, False), {"extend": 0.1})
        page.wait_for_function("() => document.querySelector('#pneumarm-time').innerText === 't = 2.500 s'",
                               timeout=LOAD_TIMEOUT_MS)
        assert overlay(page)["rows"]["extend"][2] == "0.00 mm"


def check_replay_overlay(page, run, fps: float, model) -> None:
    shown = overlay(page)
    assert shown["title"] == "pneumarm · mm2_arm: synthetic (replay)"
    assert shown["controls_open"]
    indices = animation_frame_indices(run.time, fps)
    frame = len(indices) // 2
    page.evaluate(f"() => {{ viewer.animator.pause(); viewer.animator.seek({frame / fps}); }}")
    page.wait_for_function(f"() => document.querySelector('#pneumarm-time').innerText === "
                           f"'t = {run.time[indices[frame]]:.3f} s'", timeout=LOAD_TIMEOUT_MS)
    rows = overlay(page)["rows"]
    i = indices[frame]
    position = run.qpos[i, model.joint("extend").qposadr[0]]
    assert rows["extend"][1] == f"{position * 1e3:.2f} mm"
    assert float(rows["extend"][3]) == pytest.approx(run.pressure["extend"][i] / 1e3, abs=READOUT_KPA)
    assert rows["extend"][4] == ("supply" if run.valve["extend"][i] > 0.5 else "exhaust")


def test_replay_page_overlay_follows_the_animation(page, tmp_path, scene_model):
    run = load_run(write_synthetic_run(tmp_path / "run", duration=2.0))
    with replay(run.folder, fps=30) as loaded:
        open_viewer(page, loaded.web_url)
        check_replay_overlay(page, run, 30, scene_model)
        assert_not_blank(page, tmp_path / "replay.png")


def test_exported_html_shows_the_overlay_offline(page, tmp_path, scene_model):
    run = load_run(write_synthetic_run(tmp_path / "run", duration=1.5))
    html_path = tmp_path / "export" / "replay.html"
    export_html(run, html_path, fps=30)
    open_viewer(page, html_path.as_uri())
    assert [url for url in page.requests if not url.startswith(("file:", "data:", "blob:"))] == []
    check_replay_overlay(page, run, 30, scene_model)
    assert_not_blank(page, tmp_path / "export.png")


def test_notebook_iframe_shows_the_replay(page, tmp_path):
    run = load_run(write_synthetic_run(tmp_path / "run", duration=0.5))
    page.set_content(f"<html><body style='margin:0'>{run._repr_html_()}</body></html>")
    frame = page.frame_locator("iframe")
    frame.locator("#pneumarm-readout tbody tr").first.wait_for(timeout=LOAD_TIMEOUT_MS)
    assert frame.locator("#pneumarm-title").inner_text().startswith("pneumarm · mm2_arm: synthetic (replay)")
    assert frame.locator("#pneumarm-readout tbody tr").count() == len(run.joints)
    assert [url for url in page.requests if not url.startswith(("file:", "data:", "blob:", "about:"))] == []


def test_exported_html_shows_each_valve_and_chamber_2_of_a_circuit(page, tmp_path, scene_model):
    """A replay with a closed-centre spool on extend: the readout shows p2 and where each chamber is connected."""
    import dataclasses

    from pneumarm.adapters.viewer.hud import valve_text

    run = load_run(write_synthetic_run(tmp_path / "run", duration=1.5))
    spool = np.round(np.sin(2 * np.pi * 3.0 * run.time))  # -1, 0 or +1
    circuit = dataclasses.replace(run, valves={"extend": {"spool": spool}},
                                  pressure2={"extend": 3e5 + 5e4 * np.cos(run.time)})
    html_path = tmp_path / "export" / "replay.html"
    export_html(circuit, html_path, fps=30)
    open_viewer(page, html_path.as_uri())
    indices = animation_frame_indices(run.time, 30)
    texts = set()
    for frame in (5, 12, 20, 31):
        page.evaluate(f"() => {{ viewer.animator.pause(); viewer.animator.seek({frame / 30}); }}")
        page.wait_for_function(f"() => document.querySelector('#pneumarm-time').innerText === "
                               f"'t = {run.time[indices[frame]]:.3f} s'", timeout=LOAD_TIMEOUT_MS)
        rows = overlay(page)["rows"]
        i = indices[frame]
        p1, p2 = rows["extend"][3].split(" / p2 ")
        # The timeline carries 0.01 kPa and the page shows that to whole kPa: at most 0.505 kPa off.
        assert float(p1) == pytest.approx(run.pressure["extend"][i] / 1e3, abs=READOUT_KPA + 0.005)
        assert float(p2) == pytest.approx(circuit.pressure2["extend"][i] / 1e3, abs=READOUT_KPA + 0.005)
        assert rows["extend"][4] == valve_text({"spool": float(spool[i])})
        texts.add(rows["extend"][4])
        assert "/" not in rows["lift"][3]  # a paper joint shows chamber 1 only
    assert len(texts) >= 2
