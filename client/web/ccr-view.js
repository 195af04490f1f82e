// ccrd's web view (docs/live.md): the live shapes of the DDS bridge, the tracker
// against the model, slider solves and a workspace, drawn with three.js.
// Everything comes from the ccrd that served this page, over its WebSocket
// /ws (server/web/web_protocol.hpp lists the messages). window.ccrScene holds what
// the scene shows, read from the drawn objects themselves (tests read it).
// World frame and units as ccr's: millimetres, radians; z is the insertion
// direction of a robot whose base has identity orientation.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { ConvexGeometry } from 'three/addons/geometries/ConvexGeometry.js';

const COLOURS = { live: 0x2f6fdb, slider: 0x1e9e5a, tracker: 0xd9480f, coupling: 0x9c36b5, model: 0x2f6fdb };
const CHART_SPAN_S = 20;

const $ = (id) => document.getElementById(id);
const fmt = (x, digits = 2) => (Number.isFinite(x) ? x.toFixed(digits) : '–');
const fmtVec = (v, digits = 2) => (v ? `(${v.map((x) => fmt(x, digits)).join(', ')}) mm` : '–');

// ---- the scene state the tests read ----
const state = {
  connected: false,
  hello: null,
  system: null,          // the system the view shows (?system=ID, else the bridge's, else "default")
  live: { frames: 0, frameRateHz: 0, shapeSequence: 0, drawnSequence: 0, state: 'NO_INPUT', tips: [],
          robots: [], trackers: [], errorMm: null, errors: 0 },
  solution: null,        // the last slider answer drawn: {id, converged, flagged, tips, actuation}
  requests: 0,
  errors: [],            // the server's error messages, newest last
  superseded: 0,
  chart: { samples: 0 },
  // Per registered version of the system (an applied calibration is the
  // next one): the median position and orientation error of the model
  // errors this page received since it loaded, shown before -> after.
  errorByVersion: [],    // [{version, samples, medianMm, medianDeg}], oldest version first
  workspace: null,
  radiusMm: 1.5,
  timing: { liveMs: 0, renderMs: 0 },  // main-thread time spent on live frames and on rendering
  softwareRendering: false,
};
window.ccrScene = state;

// ---- three.js ----
const container = $('view');
// A browser without a GPU (a headless one, a lab PC on llvmpipe) renders in
// software, where multisampling costs a factor of several: skip it there.
function softwareRendering() {
  const gl = document.createElement('canvas').getContext('webgl2');
  const info = gl && gl.getExtension('WEBGL_debug_renderer_info');
  const name = info ? String(gl.getParameter(info.UNMASKED_RENDERER_WEBGL)) : '';
  return /swiftshader|llvmpipe|softpipe|software/i.test(name);
}
const software = softwareRendering();
state.softwareRendering = software;
const renderer = new THREE.WebGLRenderer({ antialias: !software, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio || 1);
renderer.setSize(container.clientWidth, container.clientHeight);
container.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0xf4f5f7);
const camera = new THREE.PerspectiveCamera(40, container.clientWidth / container.clientHeight, 1, 20000);
// The left panel covers part of the canvas: centre the picture in the rest.
function offsetView() {
  const w = container.clientWidth, h = container.clientHeight, panel = Math.min(350, w / 3);
  camera.aspect = w / h;
  camera.setViewOffset(w, h, -panel / 2, 0, w, h);
  camera.updateProjectionMatrix();
}
offsetView();
camera.up.set(0, 0, 1);
camera.position.set(260, -320, 220);
const controls = new OrbitControls(camera, renderer.domElement);
controls.target.set(20, 0, 60);
controls.update();
// Rendered on demand (new data, a camera move, a resize), not every animation
// frame: an idle or hidden view costs nothing, and in software rendering
// (a headless browser) it does not eat the cores the solver shares.
let needsRender = true;
controls.addEventListener('change', () => { needsRender = true; });
scene.add(new THREE.AmbientLight(0xffffff, 0.55));
const sun = new THREE.DirectionalLight(0xffffff, 1.4);
sun.position.set(200, -300, 500);
scene.add(sun);

// A millimetre grid in the entry plane z = 0: 10 mm squares over 400 mm, with
// a darker line every 50 mm.
const grid = new THREE.Group();
for (const [size, divisions, colour] of [[400, 40, 0xd5d9e0], [400, 8, 0xa9b0bc]]) {
  const g = new THREE.GridHelper(size, divisions, colour, colour);
  g.rotation.x = Math.PI / 2;
  grid.add(g);
}
grid.add(new THREE.AxesHelper(50));
scene.add(grid);

const liveGroup = new THREE.Group();
const sliderGroup = new THREE.Group();
const workspaceGroup = new THREE.Group();
scene.add(liveGroup, sliderGroup, workspaceGroup);

function disposeGroup(group) {
  for (const child of [...group.children]) {
    child.traverse((o) => {
      if (o.geometry) o.geometry.dispose();
      if (o.material) o.material.dispose();
    });
    group.remove(child);
  }
}

/// A point along a sampled centreline at arc length s (linear between samples).
function pointAt(sMm, points, s) {
  if (!points.length) return null;
  if (s <= sMm[0]) return points[0];
  for (let k = 1; k < points.length; ++k)
    if (s <= sMm[k]) {
      const w = (s - sMm[k - 1]) / Math.max(sMm[k] - sMm[k - 1], 1e-12);
      return points[k - 1].map((x, i) => x + w * (points[k][i] - x));
    }
  return points[points.length - 1];
}

/// Arc length of the distal end of segment `segment` of robot `r` at insertion q_mm.
function segmentEndS(systemInfo, r, segment, insertionMm) {
  let s = insertionMm;
  const segments = systemInfo.robots[r].segments;
  for (let k = 1; k <= segment && k < segments.length; ++k) s += segments[k].length_mm;
  return s;
}

/// A robot's centreline cut at its segment ends: [{segment, radiusMm, points}],
/// each piece from its first sample to its last (the joint's point in both).
function segmentPieces(segments, robot) {
  const radius = (k) => (segments[k] && segments[k].outer_diameter_mm > 0 ? segments[k].outer_diameter_mm / 2
                                                                          : state.radiusMm);
  if (!segments.length || !robot.s_mm || robot.s_mm.length !== robot.points_mm.length)
    return [{ segment: 0, radiusMm: radius(0), points: robot.points_mm }];
  const pieces = [];
  let start = 0;
  for (let k = 0; k < segments.length; ++k) {
    let end = segments[k].length_mm;
    end = k === 0 ? robot.insertion_mm : start + end;
    const points = [];
    for (let i = 0; i < robot.points_mm.length; ++i) {
      const s = robot.s_mm[i];
      if (s >= start - 1e-9 && s <= end + 1e-9) points.push(robot.points_mm[i]);
    }
    // The ends interpolated, unless a sample is there already (a repeated
    // point would give the spline a zero-length span).
    const far = (p, q) => !q || Math.hypot(p[0] - q[0], p[1] - q[1], p[2] - q[2]) > 1e-6;
    const a = pointAt(robot.s_mm, robot.points_mm, start), b = pointAt(robot.s_mm, robot.points_mm, end);
    if (a && far(a, points[0])) points.unshift(a);
    if (b && far(b, points[points.length - 1])) points.push(b);
    pieces.push({ segment: k, radiusMm: radius(k), points });
    start = end;
  }
  return pieces;
}

/// Draws robots (each {points_mm, s_mm, tip, insertion_mm}) into `group`; returns the tip marker positions.
function drawRobots(group, robots, colour, opacity, objects) {
  disposeGroup(group);
  needsRender = true;
  const tips = [];
  const material = new THREE.MeshLambertMaterial({ color: colour, transparent: opacity < 1, opacity });
  const systemInfo = currentSystemInfo();
  robots.forEach((robot, r) => {
    // One tube per segment, of the segment's outer diameter (the case's
    // outer_diameter_mm; the display radius where the case gives none).
    const segments = systemInfo && systemInfo.robots[r] ? systemInfo.robots[r].segments : [];
    const pieces = segmentPieces(segments, robot);
    for (const piece of pieces) {
      const pts = piece.points.map((p) => new THREE.Vector3(p[0], p[1], p[2]));
      if (pts.length < 2) continue;
      const curve = new THREE.CatmullRomCurve3(pts, false, 'centripetal');
      const tube = new THREE.Mesh(new THREE.TubeGeometry(curve, Math.max(8, pts.length * 2), piece.radiusMm, 12,
                                                         false), material.clone());
      tube.name = 'tube';
      tube.userData = { robot: r, segment: piece.segment, radiusMm: piece.radiusMm };
      group.add(tube);
    }
    const tipRadius = pieces.length ? pieces[pieces.length - 1].radiusMm : state.radiusMm;
    const tip = new THREE.Mesh(new THREE.SphereGeometry(tipRadius * 1.6, 20, 14),
                               new THREE.MeshLambertMaterial({ color: colour, transparent: opacity < 1, opacity }));
    tip.position.set(...robot.tip.position_mm);
    tip.name = 'tip';
    group.add(tip);
    tips.push(tip.position.toArray());
  });
  // Couplings: a ring of the coupling colour at each robot point.
  const info = currentSystemInfo();
  if (info && robots.length === info.robots.length) {
    const objectPoints = info.objects.map(() => []);
    info.couplings.forEach((c) => {
      const ends = [];
      for (const end of [c.a, c.b]) {
        if (end.robot === undefined) continue;
        const robot = robots[end.robot];
        const p = pointAt(robot.s_mm, robot.points_mm, segmentEndS(info, end.robot, end.segment, robot.insertion_mm));
        if (!p) continue;
        ends.push(p);
        const m = new THREE.Mesh(new THREE.SphereGeometry(state.radiusMm * 1.25, 14, 10),
                                 new THREE.MeshLambertMaterial({ color: COLOURS.coupling }));
        m.position.set(...p);
        group.add(m);
      }
      for (const end of [c.a, c.b]) if (end.object !== undefined) objectPoints[end.object].push(...ends);
    });
    // Objects at their solved pose (slider answers and live frames both carry
    // it); only an answer without one falls back to the middle of the robot
    // points coupled to the object, unturned.
    info.objects.forEach((name, o) => {
      let p = null;
      let q = null;
      if (objects && objects[o]) {
        p = objects[o].pose.position_mm;
        q = objects[o].pose.orientation_wxyz;
      } else if (objectPoints[o].length) {
        p = [0, 1, 2].map((i) => objectPoints[o].reduce((a, v) => a + v[i], 0) / objectPoints[o].length);
      }
      if (!p) return;
      const box = new THREE.Mesh(new THREE.BoxGeometry(8, 8, 8),
                                 new THREE.MeshLambertMaterial({ color: 0x495057, transparent: true, opacity: 0.7 }));
      box.position.set(...p);
      if (q) box.quaternion.set(q[1], q[2], q[3], q[0]);
      group.add(box);
    });
  }
  return tips;
}

// ---- the tracker overlay ----
const trackerGroup = new THREE.Group();
scene.add(trackerGroup);
function drawTracker(system) {
  disposeGroup(trackerGroup);
  needsRender = true;
  const out = [];
  for (const e of system.errors || []) {
    const t = new THREE.Vector3(...e.tracker_position_mm);
    const m = new THREE.Vector3(...e.model_position_mm);
    const marker = new THREE.Mesh(new THREE.SphereGeometry(state.radiusMm * 1.3, 16, 12),
                                  new THREE.MeshLambertMaterial({ color: COLOURS.tracker }));
    marker.position.copy(t);
    trackerGroup.add(marker);
    // The error vector: from the model's sensor position to the tracker's.
    const d = t.clone().sub(m);
    if (d.length() > 1e-6)
      trackerGroup.add(new THREE.ArrowHelper(d.clone().normalize(), m, d.length(), COLOURS.tracker,
                                             Math.min(3, d.length() * 0.3), Math.min(2, d.length() * 0.2)));
    out.push({ sensor: e.sensor, tracker_mm: t.toArray(), model_mm: m.toArray(), error_mm: e.position_error_mm });
  }
  for (const tr of system.trackers || [])
    if (!(system.errors || []).some((e) => e.sensor === tr.sensor)) {
      const marker = new THREE.Mesh(new THREE.SphereGeometry(state.radiusMm * 1.3, 16, 12),
                                    new THREE.MeshLambertMaterial({ color: COLOURS.tracker }));
      marker.position.set(...tr.position_mm);
      trackerGroup.add(marker);
      out.push({ sensor: tr.sensor, tracker_mm: tr.position_mm });
    }
  return out;
}

// ---- the strip chart of the position error ----
const chartSamples = [];  // [seconds since page load, mm]
const t0 = performance.now();
function drawChart() {
  const canvas = $('chart');
  const g = canvas.getContext('2d');
  const W = canvas.width, H = canvas.height, L = 46, B = 22, T = 6, R = 8;
  g.clearRect(0, 0, W, H);
  const now = (performance.now() - t0) / 1000;
  while (chartSamples.length && chartSamples[0][0] < now - CHART_SPAN_S) chartSamples.shift();
  const top = Math.max(1, ...chartSamples.map((s) => s[1])) * 1.15;
  g.strokeStyle = '#c9ced6'; g.fillStyle = '#4b5563'; g.font = '10px system-ui'; g.lineWidth = 1;
  for (let k = 0; k <= 4; ++k) {
    const y = T + (H - T - B) * (1 - k / 4);
    g.beginPath(); g.moveTo(L, y); g.lineTo(W - R, y); g.stroke();
    g.fillText(`${(top * k / 4).toFixed(2)} mm`, 2, y + 3);
  }
  for (let k = 0; k <= 4; ++k) {
    const x = L + (W - L - R) * k / 4;
    g.fillText(`${(-CHART_SPAN_S + k * CHART_SPAN_S / 4).toFixed(0)} s`, x - 8, H - 6);
  }
  g.strokeStyle = '#d9480f'; g.lineWidth = 1.5; g.beginPath();
  chartSamples.forEach(([t, e], i) => {
    const x = L + (W - L - R) * (1 - (now - t) / CHART_SPAN_S);
    const y = T + (H - T - B) * (1 - e / top);
    if (i === 0) g.moveTo(x, y); else g.lineTo(x, y);
  });
  g.stroke();
}

// ---- the connection ----
let socket = null;
let lastErrorCount = new Map();
const frameTimes = [];

function currentSystemInfo() {
  return state.hello ? state.hello.systems.find((s) => s.id === state.system) : null;
}

function setBadge(text) {
  const b = $('badge');
  b.textContent = text;
  b.className = `badge ${text}`;
}

function connect() {
  socket = new WebSocket(`ws://${location.host}/ws`);
  socket.onopen = () => { state.connected = true; $('connection').textContent = `connected to ccrd at ${location.host}`; };
  socket.onclose = () => {
    state.connected = false;
    setBadge('DISCONNECTED');
    $('connection').textContent = 'connection to ccrd lost; retrying every 2 s';
    setTimeout(connect, 2000);
  };
  socket.onmessage = (event) => {
    const msg = JSON.parse(event.data);
    if (msg.type === 'hello') onHello(msg);
    else if (msg.type === 'live') {
      const t = performance.now();
      onLive(msg);
      state.timing.liveMs += performance.now() - t;
    }
    else if (msg.type === 'solution') onSolution(msg);
    else if (msg.type === 'superseded') state.superseded += 1;
    else if (msg.type === 'error') onError(msg);
  };
}

function onHello(msg) {
  state.hello = msg;
  const wanted = new URLSearchParams(location.search).get('system');
  state.system = wanted || (msg.systems.some((s) => s.id === 'default') ? 'default' : msg.systems[0]?.id);
  if (!msg.live) { setBadge('NO_INPUT'); $('live-problem').textContent = 'ccrd runs without --dds: sliders only'; }
  buildSliders();
  // The system at its case actuation (the sliders' start) from the first
  // moment, rather than an empty grid until a slider moves.
  requestSolve();
}

function onLive(msg) {
  state.live.frames += 1;
  const now = performance.now();
  frameTimes.push(now);
  while (frameTimes.length && frameTimes[0] < now - 2000) frameTimes.shift();
  state.live.frameRateHz = frameTimes.length > 1 ? (frameTimes.length - 1) / ((now - frameTimes[0]) / 1000) : 0;
  $('live-rate').textContent = `${state.live.frames} (${fmt(state.live.frameRateHz, 1)} Hz)`;
  const sys = msg.systems.find((s) => s.system === state.system) || msg.systems[0];
  if (!sys) return;
  $('live-system').textContent = sys.system;
  if (sys.status) {
    state.live.state = sys.status.state;
    setBadge(sys.status.state);
    $('live-problem').textContent = sys.status.last_problem || 'none';
  }
  if (sys.shape && sys.shape.sequence !== state.live.drawnSequence) {
    const shape = sys.shape;
    const robots = shape.robots.map((r) => ({ points_mm: r.points_mm, s_mm: r.s_mm, tip: r.tip,
                                              insertion_mm: r.input.insertion_mm }));
    state.live.tips = drawRobots(liveGroup, robots, COLOURS.live, 1.0, shape.objects || null);
    state.live.objects = (shape.objects || []).map((o) => ({ name: o.name, position_mm: o.pose.position_mm }));
    state.live.robots = shape.robots.map((r) => r.name);
    state.live.drawnSequence = shape.sequence;
    state.live.shapeSequence = shape.sequence;
    state.live.actuation = shape.robots.map((r) => r.input);
    state.live.converged = shape.converged;
    $('live-seq').textContent = `${shape.sequence}`;
    $('live-solve').textContent = `${fmt(shape.solve_time_us, 0)} µs${shape.warm_started ? ' (warm)' : ''}`;
    $('live-conv').innerHTML = shape.converged
      ? `<span class="flag ok">converged</span>${shape.branch_ambiguous ? '<span class="flag warn">flagged</span>' : ''}`
      : '<span class="flag bad">not converged</span>';
    $('live-tip').textContent = fmtVec(state.live.tips[0]);
  }
  state.live.trackers = drawTracker(sys);
  let versionsChanged = false;
  for (const e of sys.errors || []) {
    if (e.count !== lastErrorCount.get(e.sensor)) {
      lastErrorCount.set(e.sensor, e.count);
      chartSamples.push([(performance.now() - t0) / 1000, e.position_error_mm]);
      state.chart.samples += 1;
      state.live.errorMm = e.position_error_mm;
      state.live.errors = e.count;
      $('live-err').textContent = `${fmt(e.position_error_mm, 3)} mm, ${fmt(e.orientation_error_deg, 2)}°`;
      // A ccrd older than the version field: all of it one version.
      addVersionError(e.system_version ?? sys.version ?? 1, e.position_error_mm, e.orientation_error_deg);
      versionsChanged = true;
    }
  }
  if (versionsChanged) showVersionErrors();
}

// ---- the error before and after a calibration ----
// The last ERROR_WINDOW errors per version: a median that follows the
// present, and memory bounded however long the page stays open.
const ERROR_WINDOW = 2000;
const errorSamples = new Map();  // version -> {mm: [], deg: []}
function median(values) {
  if (!values.length) return NaN;
  const v = [...values].sort((a, b) => a - b);
  const m = v.length >> 1;
  return v.length % 2 ? v[m] : (v[m - 1] + v[m]) / 2;
}
function addVersionError(version, mm, deg) {
  if (!errorSamples.has(version)) errorSamples.set(version, { mm: [], deg: [] });
  const s = errorSamples.get(version);
  s.mm.push(mm);
  s.deg.push(deg);
  if (s.mm.length > ERROR_WINDOW) { s.mm.shift(); s.deg.shift(); }
}
function showVersionErrors() {
  const versions = [...errorSamples.keys()].sort((a, b) => a - b);
  state.errorByVersion = versions.map((v) => {
    const s = errorSamples.get(v);
    return { version: v, samples: s.mm.length, medianMm: median(s.mm), medianDeg: median(s.deg) };
  });
  // The first version this page saw (the one before) and the newest (after).
  const shown = versions.length > 2 ? [state.errorByVersion[0], state.errorByVersion.at(-1)] : state.errorByVersion;
  $('live-err-versions').textContent = shown.length
    ? shown.map((e, i) => `version ${e.version}${i && e.version > 1 ? ' (calibrated)' : ''}: ` +
                          `${fmt(e.medianMm, 2)} mm, ${fmt(e.medianDeg, 1)}°`).join(' → ')
    : '–';
}

// ---- sliders ----
const INPUTS = [
  ['insertion_mm', 'insertion', 'mm', 1],
  ['rotation_rad', 'rotation', 'rad', 3],
  ['curvature_per_mm', 'knob curvature', '1/mm', 4],
];
let sliderValues = [];

function buildSliders() {
  const info = currentSystemInfo();
  const box = $('sliders');
  box.innerHTML = '';
  if (!info) { box.textContent = `no system "${state.system}" on this ccrd`; return; }
  // A reconnect keeps what the sliders were set to.
  if (sliderValues.length !== info.robots.length) sliderValues = info.robots.map((r) => ({ ...r.actuation }));
  info.robots.forEach((robot, r) => {
    const div = document.createElement('div');
    div.className = 'robot slider';
    div.innerHTML = `<b>${robot.name}</b>`;
    for (const [key, label, unit, digits] of INPUTS) {
      const [lo, hi] = robot.limits[key];
      const id = `slider-${r}-${key}`;
      const l = document.createElement('label');
      l.innerHTML = `${label} <span id="${id}-value"></span> <span class="muted">[${fmt(lo, digits)}, ${fmt(hi, digits)}] ${unit}</span>`;
      const input = document.createElement('input');
      Object.assign(input, { type: 'range', id, min: lo, max: hi, step: 'any', value: sliderValues[r][key] });
      input.dataset.robot = r;
      input.dataset.input = key;
      const show = () => { $(`${id}-value`).textContent = `${fmt(Number(input.value), digits)} ${unit}`; };
      input.addEventListener('input', () => {
        sliderValues[r][key] = Number(input.value);
        show();
        requestSolve();
      });
      div.append(l, input);
      setTimeout(show, 0);
    }
    box.appendChild(div);
  });
}

function requestSolve() {
  if (!socket || socket.readyState !== WebSocket.OPEN) return;
  state.requests += 1;
  socket.send(JSON.stringify({ type: 'solve', id: state.requests, system: state.system, actuation: sliderValues }));
}

function onSolution(msg) {
  const result = msg.result;
  const robots = result.robots.map((r, i) => ({
    points_mm: (r.shape || []).map((s) => s.position_mm),
    s_mm: (r.shape || []).map((s) => s.s_mm),
    tip: r.tip,
    insertion_mm: msg.actuation[i].insertion_mm,
  }));
  const tips = drawRobots(sliderGroup, robots, COLOURS.slider, 0.75, result.objects);
  const flagged = Boolean(result.branch_ambiguous);
  state.solution = { id: msg.id, converged: result.converged, flagged, tips, actuation: msg.actuation,
                     termination: result.termination, solve_time_us: result.solve_time_us,
                     server_time_us: msg.server_time_us };
  $('solution').innerHTML =
    `answer #${msg.id}: ${result.converged ? '<span class="flag ok">converged</span>' : '<span class="flag bad">not converged</span>'}` +
    `${flagged ? '<span class="flag warn">flagged: branch ambiguous</span>' : ''}<br>` +
    `tip ${fmtVec(tips[0])}, solve ${fmt(result.solve_time_us, 0)} µs, round trip on ccrd ${fmt(msg.server_time_us, 0)} µs`;
}

function onError(msg) {
  state.errors.push(msg);
  $('messages').textContent = `ccrd refused a message: ${msg.message}`;
}

// ---- the workspace view ----
$('ws-files').addEventListener('change', async (event) => {
  let points = null, report = null;
  for (const file of event.target.files) {
    const text = await file.text();
    if (file.name.endsWith('.json')) report = JSON.parse(text);
    else points = text.split(/\r?\n/).filter((l) => l.trim()).map((l) => l.split(',').map(Number))
      .filter((p) => p.length === 3 && p.every(Number.isFinite));
  }
  showWorkspace(points, report);
});

function hullVolume(geometry) {
  // Divergence theorem over the hull's triangles (mm^3).
  const p = geometry.getAttribute('position');
  let v = 0;
  const a = new THREE.Vector3(), b = new THREE.Vector3(), c = new THREE.Vector3();
  for (let i = 0; i < p.count; i += 3) {
    a.fromBufferAttribute(p, i); b.fromBufferAttribute(p, i + 1); c.fromBufferAttribute(p, i + 2);
    v += a.dot(b.clone().cross(c)) / 6;
  }
  return Math.abs(v);
}

function showWorkspace(points, report) {
  disposeGroup(workspaceGroup);
  needsRender = true;
  const ws = { points: points ? points.length : 0, hullFaces: 0, hullVolumeMm3: null,
               reportVolumeMm3: report ? report.volume_mm3 : null };
  if (points && points.length) {
    const vectors = points.map((p) => new THREE.Vector3(...p));
    const cloud = new THREE.BufferGeometry().setFromPoints(vectors);
    workspaceGroup.add(new THREE.Points(cloud, new THREE.PointsMaterial({ color: 0x2f6fdb, size: 3, sizeAttenuation: false })));
    if (points.length >= 4) {
      const hull = new ConvexGeometry(vectors);
      ws.hullFaces = hull.getAttribute('position').count / 3;
      ws.hullVolumeMm3 = hullVolume(hull);
      workspaceGroup.add(new THREE.Mesh(hull, new THREE.MeshLambertMaterial({ color: 0x1e9e5a, transparent: true,
                                                                                opacity: 0.18, depthWrite: false })));
      workspaceGroup.add(new THREE.LineSegments(new THREE.EdgesGeometry(hull),
                                                new THREE.LineBasicMaterial({ color: 0x1e9e5a })));
    }
  }
  if (points && points.length) {
    // Frame the workspace: look at its middle from a distance of its size.
    const box = new THREE.Box3().setFromPoints(points.map((p) => new THREE.Vector3(...p)));
    const centre = box.getCenter(new THREE.Vector3());
    const size = box.getSize(new THREE.Vector3()).length();
    controls.target.copy(centre);
    camera.position.copy(centre).add(new THREE.Vector3(0.9, -1.1, 0.7).multiplyScalar(size * 0.9));
    controls.update();
  }
  state.workspace = ws;
  $('ws-points').textContent = `${ws.points}`;
  $('ws-faces').textContent = `${ws.hullFaces}`;
  $('ws-volume').textContent = ws.hullVolumeMm3 === null ? '–' : `${fmt(ws.hullVolumeMm3, 0)} mm³`;
  $('ws-volume-ccr').textContent = ws.reportVolumeMm3 == null ? '–' : `${fmt(ws.reportVolumeMm3, 0)} mm³`;
  $('ws-bounds').textContent = report && report.bounds_mm && report.bounds_mm.min
    ? `${fmtVec(report.bounds_mm.min, 0)} to ${fmtVec(report.bounds_mm.max, 0)}` : '–';
}

// ---- modes, display, loop ----
function setMode(mode) {
  state.mode = mode;
  const live = mode === 'live';
  $('live-panel').hidden = !live;
  $('workspace-panel').hidden = live;
  liveGroup.visible = sliderGroup.visible = trackerGroup.visible = live;
  workspaceGroup.visible = !live;
  $('chartbox').hidden = !live;
  needsRender = true;
}
for (const radio of document.querySelectorAll('input[name=mode]'))
  radio.addEventListener('change', () => setMode(radio.value));
setMode('live');
$('radius').addEventListener('change', () => {
  const r = Number($('radius').value);
  if (Number.isFinite(r) && r > 0) state.radiusMm = r;
});

window.addEventListener('resize', () => {
  offsetView();
  renderer.setSize(container.clientWidth, container.clientHeight);
  needsRender = true;
});

let chartDrawnAt = 0;
let renderedAt = -1e9, lastRenderMs = 0;
function loop(now) {
  controls.update();
  // Renders at most every 3 render times: a slow (software) renderer keeps
  // two thirds of the main thread for the data and the controls.
  if (needsRender && now - renderedAt >= 3 * lastRenderMs) {
    needsRender = false;
    const t = performance.now();
    renderer.render(scene, camera);
    lastRenderMs = performance.now() - t;
    renderedAt = t;
    state.timing.renderMs += lastRenderMs;
    state.renderedFrames = (state.renderedFrames || 0) + 1;
  }
  if (!(now - chartDrawnAt < 100)) {  // the strip chart at 10 Hz
    chartDrawnAt = now;
    drawChart();
  }
  requestAnimationFrame(loop);
}
requestAnimationFrame(loop);
connect();
