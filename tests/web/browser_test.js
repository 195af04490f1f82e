#!/usr/bin/env node
// The web view in a real browser (docs/live.md): Debian's headless Chromium,
// driven by playwright-core (tests/web/package-lock.json; executablePath set,
// no browser download), loads the page from a real ccrd on 127.0.0.1 whose DDS
// bridge hears the real ccr-sim-driver and ccr-sim-tracker (Cyclone pinned to lo
// by CYCLONEDDS_URI).
// Checks, reading the page's scene state (window.ccrScene, not pixels):
//  1. the scene's tip follows the published shapes: each drawn shape's tip is
//     the tip of the SolvedShape of that sequence number (as `ccr dds-echo`
//     received it over DDS), and it moves as the driver moves;
//     the tracker's marker and error are the bridge's ModelError (3 mm
//     perturbation), charted;
//  2. a slider move gives the tip `ccr solve` gives for that actuation (1e-6 mm);
//  3. the workspace view loads `ccr workspace` output; its hull has the volume ccr reports;
//  4. the badge says NO_INPUT before the driver starts, STALE when it goes away;
//  5. after a calibration applied live (version 2), the readout gives the
//     median error of each version, the 3 mm before and the fitted one after.
// Screenshots of the live and the workspace view go to --screens.
//
//   node browser_test.js --ccrd BIN --ccr BIN --driver BIN --tracker BIN --source DIR --work DIR --screens DIR --dds-domain N
// Exit 0 pass, 1 fail, 77 skipped (no chromium or npm packages; a failure under CI=true).
'use strict';
const { spawn, spawnSync } = require('child_process');
const fs = require('fs');
const path = require('path');

const args = {};
for (let i = 2; i < process.argv.length; i += 2) args[process.argv[i].replace(/^--/, '')] = process.argv[i + 1];
for (const k of ['ccrd', 'ccr', 'driver', 'tracker', 'source', 'work', 'screens', 'dds-domain'])
  if (!args[k]) { console.error(`browser_test: --${k} is required`); process.exit(1); }

const CHROMIUM = '/usr/bin/chromium';
function skip(why) {
  console.error(`browser_test: ${why}`);
  process.exit(process.env.CI === 'true' ? 1 : 77);
}
if (!fs.existsSync(CHROMIUM)) skip(`${CHROMIUM} is missing (deploy/install-deps.sh installs Debian's chromium)`);
let chromium;
try {
  ({ chromium } = require(path.join(__dirname, 'node_modules', 'playwright-core')));
} catch (e) {
  skip('tests/web/node_modules/playwright-core is missing (deploy/install-deps.sh runs npm ci there)');
}

const started = Date.now();
const children = [];
let failures = 0;
function check(ok, what) {
  console.log(`${ok ? 'ok  ' : 'FAIL'} [${((Date.now() - started) / 1000).toFixed(1)} s] ${what}`);
  if (!ok) failures += 1;
}
const note = (what) => console.log(`     [${((Date.now() - started) / 1000).toFixed(1)} s] ${what}`);
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
async function until(what, pred, timeoutMs) {
  const end = Date.now() + timeoutMs;
  for (;;) {
    const v = await pred();
    if (v) return v;
    if (Date.now() > end) throw new Error(`timed out waiting for ${what}`);
    await sleep(50);
  }
}
function start(name, argv) {
  const out = fs.openSync(path.join(args.work, `${name}.out`), 'w');
  const err = fs.openSync(path.join(args.work, `${name}.err`), 'w');
  const child = spawn(argv[0], argv.slice(1), { stdio: ['ignore', out, err] });
  child.on('error', (e) => check(false, `${name}: cannot start ${argv[0]} (${e.message})`));
  children.push(child);
  return child;
}
const log = (name) => fs.readFileSync(path.join(args.work, `${name}.err`), 'utf8');
const dist = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);

async function main() {
  fs.rmSync(args.work, { recursive: true, force: true });
  fs.mkdirSync(args.work, { recursive: true });
  fs.mkdirSync(args.screens, { recursive: true });
  const domain = args['dds-domain'];
  const ready = path.join(args.work, 'ccrd.ready');

  // One tracker sensor 2 mm beyond the operative tip.
  const config = path.join(args.work, 'ccrd.json');
  fs.writeFileSync(config, JSON.stringify({ dds: { systems: [{ system: 'default',
    sensors: [{ sensor_id: 'aurora-1', robot: 'operative', position_mm: [0, 0, 2] }] }] } }));
  const ccrd = start('ccrd', [args.ccrd, '--listen', '127.0.0.1:0', '--metrics-listen', '', '--ready-file', ready,
                              '--config', config, '--dds', '--dds-domain', domain, '--http', '127.0.0.1:0',
                              '--record-max', '80']);
  const ports = await until('ccrd ready', () => {
    if (ccrd.exitCode !== null) throw new Error(`ccrd exited: ${log('ccrd')}`);
    if (!fs.existsSync(ready)) return null;
    const p = fs.readFileSync(ready, 'utf8').trim().split(/\s+/).map(Number);
    return p.length === 3 && p[2] > 0 ? p : null;
  }, 30000);
  const url = `http://127.0.0.1:${ports[2]}/`;
  note(`ccrd serving, the view at ${url}`);
  // What DDS carries: every SolvedShape as ccr dds-echo prints it (one JSON per line).
  start('echo', [args.ccr, 'dds-echo', '--dds-domain', domain, '--topic', 'shape', '--count', '100000',
                 '--timeout-s', '60']);
  const browser = await chromium.launch({
    executablePath: CHROMIUM,
    args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader'],
  });
  note('chromium started');
  try {
    const page = await browser.newPage({ viewport: { width: 1100, height: 700 } });
    const pageErrors = [];
    page.on('pageerror', (e) => pageErrors.push(String(e)));
    page.on('requestfailed', (r) => pageErrors.push(`request failed: ${r.url()}`));
    page.on('request', (r) => { if (!r.url().startsWith(url) && !r.url().startsWith('ws://127.0.0.1')) pageErrors.push(`off-site request ${r.url()}`); });
    await page.goto(url);
    note('page loaded');
    const scene = () => page.evaluate(() => JSON.parse(JSON.stringify(window.ccrScene)));

    // 0. No driver yet: the bridge says NO_INPUT, and so does the badge.
    const idle = await until('the NO_INPUT state in the page', async () => {
      const s = await scene();
      return s.live.frames > 0 && s.live.state === 'NO_INPUT' ? s : null;
    }, 15000);
    check(idle.live.drawnSequence === 0 && (await page.textContent('#badge')) === 'NO_INPUT',
          'before any driver: badge NO_INPUT, nothing drawn live');
    // The page opens on the system at its case actuation: one solve, asked
    // for by the page itself, before any slider moved.
    const opened = await until('the solve at the case actuation', async () => {
      const s = await scene();
      return s.solution && s.solution.id === 1 ? s : null;
    }, 15000);
    const caseSpec = JSON.parse(fs.readFileSync(path.join(args.source, 'tests/data/paper-supportive.json'), 'utf8'));
    check(opened.solution.converged === true &&
          opened.solution.actuation.every((a, i) => a.insertion_mm === caseSpec.robots[i].actuation.insertion_mm &&
                                                   a.curvature_per_mm === caseSpec.robots[i].actuation.curvature_per_mm),
          `on opening, the page shows the case actuation's answer: ${JSON.stringify(opened.solution.actuation)}`);
    const driver = start('driver', [args.driver, '--dds-domain', domain, '--rate-hz', '100', '--duration-s', '0']);
    // The tracker sees the sensor 3 mm off the model along y (a known error).
    start('tracker', [args.tracker, '--dds-domain', domain, '--sensor-id', 'aurora-1', '--sensor-position-mm', '0,0,2',
                      '--perturb-mm', '0,3,0', '--noise-mm', '0.02', '--rate-hz', '40', '--duration-s', '0']);

    // 1. The live tip follows the published shapes.
    await until('a RUNNING live shape in the page', async () => {
      const s = await scene();
      return s.live.state === 'RUNNING' && s.live.drawnSequence > 0;
    }, 20000);
    const drawn = [];
    for (let k = 0; k < 12; ++k) {
      const s = await scene();
      drawn.push({ sequence: s.live.drawnSequence, tip: s.live.tips[0], rate: s.live.frameRateHz });
      await sleep(120);
    }
    await sleep(300);  // let dds-echo print the last of them
    const published = new Map();
    for (const line of fs.readFileSync(path.join(args.work, 'echo.out'), 'utf8').split('\n')) {
      if (!line.trim()) continue;
      try {
        const shape = JSON.parse(line);
        published.set(shape.sequence, shape.robots[0].tip.position_mm);
      } catch (e) { /* a line cut short at the end */ }
    }
    let matched = 0, worst = 0;
    for (const d of drawn) {
      const p = published.get(d.sequence);
      if (!p) continue;
      matched += 1;
      worst = Math.max(worst, dist(p, d.tip));
    }
    check(matched >= 8, `drawn shapes found among the published ones: ${matched} of ${drawn.length}`);
    check(worst < 1e-9, `drawn tip = published tip of the same sequence (worst ${worst.toExponential(2)} mm)`);
    const busy = (await scene());
    note(`page main thread: ${busy.live.frames} live frames took ${busy.timing.liveMs.toFixed(0)} ms, ` +
         `${busy.renderedFrames} renders ${busy.timing.renderMs.toFixed(0)} ms`);
    const sequences = drawn.map((d) => d.sequence);
    check(sequences.every((s, i) => i === 0 || s >= sequences[i - 1]) && sequences.at(-1) > sequences[0],
          `the drawn sequence advances: ${sequences[0]} .. ${sequences.at(-1)}`);
    const moved = dist(drawn[0].tip, drawn.at(-1).tip);
    check(moved > 0.05, `the drawn tip moves with the driver (${moved.toFixed(3)} mm over ${drawn.length * 0.12} s)`);
    const rate = drawn.at(-1).rate;
    check(rate >= 15 && rate <= 61, `live frames at ${rate.toFixed(1)} Hz (30 Hz view rate)`);
    const withErrors = await until('model errors in the page', async () => {
      const s = await scene();
      return s.chart.samples >= 20 && s.live.trackers.length ? s : null;
    }, 15000);
    check(Math.abs(withErrors.live.errorMm - 3) < 0.3,
          `the charted position error is the tracker's 3 mm offset: ${withErrors.live.errorMm.toFixed(3)} mm`);
    const t = withErrors.live.trackers[0];
    check(t.sensor === 'aurora-1' && Math.abs(dist(t.tracker_mm, t.model_mm) - t.error_mm) < 1e-6,
          `the error vector drawn runs from the model's sensor point to the tracker's (${t.error_mm.toFixed(3)} mm)`);
    await page.screenshot({ path: path.join(args.screens, 'live-view.png') });

    // 1b. A calibration applied live (the sensor's mount fitted, which takes
    // the 3 mm out): the readout gives the median error of version 1, the
    // nominal model, beside version 2, the calibrated one.
    const fit = await new Promise((resolve) => {
      const child = spawn(args.ccr, ['--server', `127.0.0.1:${ports[0]}`, 'calibrate', 'default', '--fit', 'sensor',
                                     '--apply'], { stdio: ['ignore', 'pipe', 'pipe'] });
      let out = '', err = '';
      child.stdout.on('data', (d) => { out += d; });
      child.stderr.on('data', (d) => { err += d; });
      child.on('exit', (code) => resolve({ code, out, err }));
    });
    check(fit.code === 0 && fit.out.includes('"applied": true'), `ccr calibrate --apply ran (exit ${fit.code}) ${fit.err}`);
    const readout = await until('errors of version 2 in the readout', async () => {
      const s = await scene();
      const v2 = s.errorByVersion.find((e) => e.version === 2);
      return v2 && v2.samples >= 10 ? s : null;
    }, 30000);
    const [v1, v2] = [1, 2].map((v) => readout.errorByVersion.find((e) => e.version === v));
    check(v1 && Math.abs(v1.medianMm - 3) < 0.3 && v2.medianMm < 1.0,
          `median error by version: ${JSON.stringify(readout.errorByVersion)}`);
    const text = await page.textContent('#live-err-versions');
    check(text.startsWith(`version 1: ${v1.medianMm.toFixed(2)} mm`) && text.includes(' → version 2 (calibrated): '),
          `the readout shows before and after: "${text}"`);
    await page.screenshot({ path: path.join(args.screens, 'live-view-calibrated.png') });

    // 2. A slider move: ccrd solves it; the tip is `ccr solve`'s.
    const before = (await scene()).requests;
    await page.evaluate(() => {
      const set = (id, v) => {
        const el = document.getElementById(id);
        el.value = String(v);
        el.dispatchEvent(new Event('input', { bubbles: true }));
      };
      set('slider-0-insertion_mm', 123.25);
      set('slider-0-rotation_rad', 0.4);
      set('slider-1-curvature_per_mm', -0.0125);
    });
    const solved = await until('the slider answer', async () => {
      const s = await scene();
      return s.requests === before + 3 && s.solution && s.solution.id === s.requests ? s : null;
    }, 20000);
    const q = solved.solution.actuation;
    check(q[0].insertion_mm === 123.25 && q[0].rotation_rad === 0.4 && q[1].curvature_per_mm === -0.0125,
          `the page asked for the slider values: ${JSON.stringify(q)}`);
    check(solved.solution.converged === true, 'the slider solve converged (shown)');
    const spec = JSON.parse(fs.readFileSync(path.join(args.source, 'tests/data/paper-supportive.json'), 'utf8'));
    spec.robots.forEach((r, i) => { r.actuation = q[i]; });
    fs.writeFileSync(path.join(args.work, 'slider-case.json'), JSON.stringify(spec));
    const cli = spawnSync(args.ccr, ['solve', path.join(args.work, 'slider-case.json')], { encoding: 'utf8' });
    check(cli.status === 0, `ccr solve ran (exit ${cli.status}) ${cli.stderr}`);
    const expected = JSON.parse(cli.stdout).robots.map((r) => r.tip.position_mm);
    const gaps = expected.map((e, i) => dist(e, solved.solution.tips[i]));
    check(gaps.every((g) => g < 1e-6), `slider tips = ccr solve tips (gaps ${gaps.map((g) => g.toExponential(2))} mm)`);
    await page.screenshot({ path: path.join(args.screens, 'live-view-slider.png') });

    // 3. The workspace view.
    const csv = path.join(args.work, 'workspace.csv');
    const ws = spawnSync(args.ccr, ['workspace', path.join(args.source, 'tests/data/paper-supportive.json'),
                                    '--samples', '120', '--csv', csv], { encoding: 'utf8' });
    check(ws.status === 0, `ccr workspace ran (exit ${ws.status})`);
    fs.writeFileSync(path.join(args.work, 'workspace.json'), ws.stdout);
    const report = JSON.parse(ws.stdout);
    await page.check('input[name=mode][value=workspace]');
    await page.setInputFiles('#ws-files', [csv, path.join(args.work, 'workspace.json')]);
    const loaded = await until('the workspace in the page', async () => (await scene()).workspace, 10000);
    const rows = fs.readFileSync(csv, 'utf8').split('\n').filter((l) => l.trim()).length;
    check(loaded.points === rows && rows > 50, `workspace points drawn: ${loaded.points} of ${rows}`);
    const rel = Math.abs(loaded.hullVolumeMm3 - report.volume_mm3) / report.volume_mm3;
    check(rel < 1e-6, `page hull volume ${loaded.hullVolumeMm3.toFixed(1)} mm3 = ccr's ${report.volume_mm3.toFixed(1)} mm3 (rel ${rel.toExponential(2)})`);
    await sleep(300);
    await page.screenshot({ path: path.join(args.screens, 'workspace-view.png') });

    // The driver goes away: the badge says STALE (the bridge's state, within its 500 ms).
    await page.check('input[name=mode][value=live]');
    driver.kill('SIGKILL');
    const stale = await until('STALE in the page', async () => {
      const s = await scene();
      return s.live.state === 'STALE' ? s : null;
    }, 10000);
    const badge = await page.textContent('#badge');
    check(stale.live.state === 'STALE' && badge === 'STALE', `the badge shows ${badge} once the driver is gone`);

    check(pageErrors.length === 0, `no page errors, no off-site requests ${pageErrors.join('; ')}`);
  } finally {
    await browser.close();
  }
  ccrd.kill('SIGTERM');
  const code = await new Promise((r) => (ccrd.exitCode !== null ? r(ccrd.exitCode) : ccrd.on('exit', r)));
  check(code === 0, `ccrd stopped cleanly on SIGTERM (exit ${code})`);
}

main()
  .catch((e) => { console.log(`FAIL ${e.stack || e}`); failures += 1; })
  .finally(() => {
    for (const c of children) if (c.exitCode === null) c.kill('SIGKILL');
    const s = ((Date.now() - started) / 1000).toFixed(1);
    if (failures) console.log(`ccrd log:\n${fs.existsSync(path.join(args.work, 'ccrd.err')) ? log('ccrd') : ''}`);
    console.log(`browser_test: ${failures ? 'FAILED' : 'passed'} in ${s} s; screenshots in ${args.screens}`);
    process.exit(failures ? 1 : 0);
  });
