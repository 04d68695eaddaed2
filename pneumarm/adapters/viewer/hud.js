// Overlay of pneumarm's meshcat pages: title, pressure colour bar, per-joint readout, time, controls.
//
// Loaded after `viewer` (a MeshCat.Viewer) exists and before any command reaches it. It takes the
// commands of type "pneumarm_hud" out of the viewer's command stream (meshcat ignores unknown
// types) and draws them as HTML over the 3-D pane:
//   kind "layout":   {title, joints: [{name, unit}], ranges: [{joints, low_kpa, high_kpa}],
//                     stops: [[fraction, r, g, b]], help}
//   kind "state":    {time, rows: {joint: {position, error, pressure_kpa, valve}}}  (live view)
//   kind "timeline": {fps, time: [...], rows: {joint: {position, error, pressure_kpa, valve}}}
//   (rows of a joint whose chamber 2 has its own pressure also carry pressure2_kpa, and valve_text)
//                    (replays: per animation frame; the readout follows the animation's time)
(function () {
  "use strict";
  const css = `
    #pneumarm-hud { position: absolute; inset: 0; pointer-events: none; font: 12px/1.35 system-ui,
      -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; color: #f4f6fa; }
    #pneumarm-hud .panel { position: absolute; background: rgba(16, 22, 36, 0.72); border-radius: 6px;
      padding: 6px 9px; pointer-events: auto; }
    #pneumarm-title { left: 10px; top: 10px; font-size: 15px; font-weight: 600; }
    #pneumarm-title .sub { display: block; font-size: 11px; font-weight: 400; color: #b8c2d6; }
    #pneumarm-time { left: 10px; bottom: 10px; font: 600 16px/1.2 ui-monospace, Menlo, Consolas, monospace; }
    #pneumarm-readout { left: 10px; bottom: 48px; }
    #pneumarm-readout table { border-collapse: collapse; font: 11px/1.35 ui-monospace, Menlo, Consolas,
      monospace; }
    #pneumarm-readout th { font-weight: 600; color: #b8c2d6; text-align: right; padding: 0 6px; }
    #pneumarm-readout th:first-child, #pneumarm-readout td:first-child { text-align: left; }
    #pneumarm-readout td { text-align: right; padding: 0 6px; white-space: nowrap; }
    #pneumarm-readout .swatch { display: inline-block; width: 10px; height: 10px; border-radius: 2px;
      vertical-align: -1px; margin-right: 4px; border: 1px solid rgba(255,255,255,0.5); }
    #pneumarm-readout .lamp { display: inline-block; width: 10px; height: 10px; border-radius: 50%;
      vertical-align: -1px; margin-right: 4px; }
    #pneumarm-colorbar { right: 10px; bottom: 10px; width: 240px; padding-right: 16px; }
    #pneumarm-colorbar .bar { height: 12px; border-radius: 2px; margin: 3px 0 0 0; }
    #pneumarm-colorbar .ticks { position: relative; height: 14px; font-size: 10px; color: #d8deea; }
    #pneumarm-colorbar .ticks span { position: absolute; transform: translateX(-50%); }
    #pneumarm-colorbar .label { font-size: 10px; color: #b8c2d6; margin-top: 2px; }
  `;
  const style = document.createElement("style");
  style.textContent = css;
  document.head.appendChild(style);
  const hud = document.createElement("div");
  hud.id = "pneumarm-hud";
  hud.innerHTML = `
    <div class="panel" id="pneumarm-title">pneumarm<span class="sub"></span></div>
    <div class="panel" id="pneumarm-readout"><table><thead><tr><th>joint</th><th>position</th>
      <th>error</th><th>p<sub>1</sub> [kPa]</th><th>valve</th></tr></thead><tbody></tbody></table></div>
    <div class="panel" id="pneumarm-time">t = &ndash;</div>
    <div class="panel" id="pneumarm-colorbar"></div>`;
  (document.getElementById("meshcat-pane") || document.body).appendChild(hud);

  const state = { layout: null, timeline: null, shownFrame: -1, stops: [] };

  function colorAt(fraction) {
    const stops = state.stops;
    if (!stops.length) return "rgb(128,128,128)";
    const f = Math.min(1, Math.max(0, fraction));
    for (let k = 1; k < stops.length; k++) {
      if (f <= stops[k][0] || k === stops.length - 1) {
        const [f0, r0, g0, b0] = stops[k - 1], [f1, r1, g1, b1] = stops[k];
        const w = f1 > f0 ? (f - f0) / (f1 - f0) : 0;
        const c = [r0 + w * (r1 - r0), g0 + w * (g1 - g0), b0 + w * (b1 - b0)];
        return `rgb(${c.map(x => Math.round(255 * x)).join(",")})`;
      }
    }
    return "rgb(128,128,128)";
  }

  function format(value, digits) {
    return value === null || value === undefined || !isFinite(value) ? "&ndash;" : value.toFixed(digits);
  }

  function applyLayout(layout) {
    state.layout = layout;
    state.stops = layout.stops || [];
    document.title = layout.title;
    const title = document.getElementById("pneumarm-title");
    title.firstChild.textContent = layout.title;
    title.querySelector(".sub").textContent = layout.subtitle || "";
    const body = document.querySelector("#pneumarm-readout tbody");
    body.innerHTML = layout.joints.map(j => `<tr data-joint="${j.name}"><td>${j.name}</td>
      <td class="position">&ndash;</td><td class="error">&ndash;</td>
      <td class="pressure"><span class="swatch"></span><span class="value">&ndash;</span></td>
      <td class="valve"><span class="lamp"></span><span class="value">&ndash;</span></td></tr>`).join("");
    const gradient = state.stops.map(s => `${colorAt(s[0])} ${(100 * s[0]).toFixed(1)}%`).join(", ");
    const bars = layout.ranges.map(range => {
      const ticks = [];
      const step = range.high_kpa - range.low_kpa > 300 ? 100 : 50;
      for (let p = Math.ceil(range.low_kpa / step) * step; p <= range.high_kpa + 1e-9; p += step) {
        ticks.push(`<span style="left:${(100 * (p - range.low_kpa) / (range.high_kpa - range.low_kpa)).toFixed(1)}%">${p}</span>`);
      }
      return `<div class="label">${range.joints.join(", ")}: ${range.low_kpa.toFixed(0)}&ndash;${range.high_kpa.toFixed(0)} kPa</div>
        <div class="bar" style="background: linear-gradient(to right, ${gradient})"></div>
        <div class="ticks">${ticks.join("")}</div>`;
    }).join("");
    document.getElementById("pneumarm-colorbar").innerHTML =
      `<div><b>chamber pressure p<sub>1</sub></b> [kPa abs]</div>${bars}` +
      `<div class="label">exhaust (blue) &rarr; supply (red); lamp: valve to supply (green) / exhaust (dark); lamps of a circuit's valves: exhaust (amber), closed (dark)</div>` +
      (layout.help ? `<div class="label">${layout.help}</div>` : "");
  }

  function showRows(time, rows) {
    document.getElementById("pneumarm-time").innerHTML = `t = ${time.toFixed(3)} s`;
    if (!state.layout) return;
    const ranges = {};
    for (const range of state.layout.ranges) for (const j of range.joints) ranges[j] = range;
    for (const joint of state.layout.joints) {
      const row = rows[joint.name];
      const tr = document.querySelector(`#pneumarm-readout tr[data-joint="${joint.name}"]`);
      if (!row || !tr) continue;
      const digits = joint.unit === "deg" ? 2 : 2;
      tr.querySelector(".position").innerHTML = `${format(row.position, digits)} ${joint.unit}`;
      tr.querySelector(".error").innerHTML = `${format(row.error, digits)} ${joint.unit}`;
      // A joint whose chamber 2 has its own pressure shows it after chamber 1's.
      const p2 = row.pressure2_kpa;
      tr.querySelector(".pressure .value").innerHTML = format(row.pressure_kpa, 0) +
        (p2 === undefined || p2 === null ? "" : ` / p<sub>2</sub> ${format(p2, 0)}`);
      const range = ranges[joint.name];
      if (range && isFinite(row.pressure_kpa)) {
        tr.querySelector(".swatch").style.background =
          colorAt((row.pressure_kpa - range.low_kpa) / (range.high_kpa - range.low_kpa));
      }
      // A joint with several valves: where each chamber is connected (chamber 1 / chamber 2).
      tr.querySelector(".valve .value").textContent = row.valve_text !== undefined ? row.valve_text :
        (row.valve === null ? "–" : (row.valve ? "supply" : "exhaust"));
      tr.querySelector(".lamp").style.background = row.valve ? "rgb(26,255,51)" : "rgb(40,40,40)";
    }
  }

  function frameRows(timeline, frame) {
    const rows = {};
    for (const [joint, series] of Object.entries(timeline.rows)) {
      rows[joint] = { position: series.position[frame], error: series.error[frame],
                      pressure_kpa: series.pressure_kpa[frame], valve: series.valve[frame] };
      if (series.pressure2_kpa) rows[joint].pressure2_kpa = series.pressure2_kpa[frame];
      if (series.valve_text) rows[joint].valve_text = series.valve_text[frame];
    }
    return rows;
  }

  function animationTime() {
    const animator = viewer.animator;
    if (!animator || !animator.actions || !animator.actions.length) return 0;
    return animator.actions[0].time;
  }

  function tick() {
    const timeline = state.timeline;
    if (timeline && timeline.time.length) {
      const frame = Math.min(timeline.time.length - 1, Math.max(0, Math.round(animationTime() * timeline.fps)));
      if (frame !== state.shownFrame) {
        state.shownFrame = frame;
        showRows(timeline.time[frame], frameRows(timeline, frame));
      }
    }
    requestAnimationFrame(tick);
  }

  function handle(command) {
    if (command.kind === "layout") applyLayout(command.data);
    else if (command.kind === "state") showRows(command.data.time, command.data.rows);
    else if (command.kind === "timeline") { state.timeline = command.data; state.shownFrame = -1; }
  }

  const original = viewer.handle_command.bind(viewer);
  viewer.handle_command = function (command) {
    if (command.type === "pneumarm_hud") handle(command);
    else original(command);
  };
  // meshcat starts with its controls closed: show them (animation play, pause, scrub), with the
  // scene tree folded so that it does not cover the view (one click opens it).
  if (viewer.gui) {
    viewer.gui.open();
    const scene = viewer.gui.__folders && viewer.gui.__folders["Scene"];
    if (scene) scene.close();
  }
  window.pneumarm_hud = state;
  requestAnimationFrame(tick);
})();
