#!/usr/bin/env node
// Browser test of the web viewer (web/) in real headless Chromium (Debian's /usr/bin/chromium,
// driven by playwright-core) against the real `mapserver`, with the real kitti00-semantic-mini
// scans replayed by `mapctl`:
//   - the page loads and draws cells; per tile and per type, what it draws equals what the
//     region API answers for the same box, level of detail and filter (and, at lod 0, what the
//     server itself classifies per type); the type filter changes both the same way;
//   - frame 5, replayed while the page is open, is drawn within 2 s of the server integrating
//     it, through the change stream;
//   - a route requested by clicking start and goal is drawn (requires the route endpoint);
//   - the 2D costmap mode, the colour modes, the camera and map in the URL, the session
//     token (real auth when the server has it) and the messages for an unreachable server
//     and a refused token.
// Screenshots go to $MAPSERVER_ARTIFACT_DIR (default <bin dir>/../test-artifacts/web).
//
// Environment: MAPSERVER_BIN_DIR (mapserver, mapctl), MAPSERVER_DATA_DIR (the shared data),
// MAPSERVER_WEB_DIST (default web/dist), CHROMIUM (default /usr/bin/chromium).
// Exit code 0 when every check passed, 1 otherwise (each failure printed).

import { spawn, execFile } from 'node:child_process';
import fs from 'node:fs';
import http from 'node:http';
import os from 'node:os';
import path from 'node:path';
import { createRequire } from 'node:module';
import { fileURLToPath } from 'node:url';

const here = path.dirname(fileURLToPath(import.meta.url));
const repo = path.resolve(here, '..', '..');
const binDir = process.env.MAPSERVER_BIN_DIR || path.join(repo, 'build', 'bin');
const dataDir = process.env.MAPSERVER_DATA_DIR || path.resolve(repo, '..', 'shared', 'data');
const distDir = process.env.MAPSERVER_WEB_DIST || path.join(repo, 'web', 'dist');
const artifactDir = process.env.MAPSERVER_ARTIFACT_DIR || path.resolve(binDir, '..', 'test-artifacts', 'web');
const chromiumPath = process.env.CHROMIUM || '/usr/bin/chromium';
const scansDir = path.join(dataDir, 'kitti00-semantic-mini');
const osmFile = path.join(dataDir, 'osm', 'OSM_2011_09_30_drive_0028_small.xml');
// KITTI odometry seq 00 = raw drive 2011_10_03_drive_0027; its first OXTS fix is the origin.
const oxtsFirst = path.join(dataDir, 'gps', 'kitti_raw_oxts', '2011_10_03_drive_0027_oxts', 'data', '0000000000.txt');
const kMap = 'viewer-test';
const kRobot = 'viewer-car';
const kAdminToken = 'admin-token-for-the-viewer-test';
const kViewerToken = 'viewer-token-for-the-viewer-test';
const kLiveDeadlineMs = 2000;
const kOverallTimeoutMs = 420_000;

const require = createRequire(path.join(repo, 'web', 'package.json'));
const { chromium } = require('playwright-core');

const failures = [];
const skipped = [];
const t0 = Date.now();
function log(...args) {
  console.log(`[${((Date.now() - t0) / 1000).toFixed(1)}s]`, ...args);
}
function check(condition, message) {
  if (condition) {
    log(`ok: ${message}`);
  } else {
    log(`FAIL: ${message}`);
    failures.push(message);
  }
  return condition;
}
function sleep(ms) {
  return new Promise((resolve) => setTimeout(resolve, ms));
}
async function waitFor(what, fn, timeoutMs, intervalMs = 50) {
  const deadline = Date.now() + timeoutMs;
  let last;
  while (Date.now() < deadline) {
    last = await fn();
    if (last) return last;
    await sleep(intervalMs);
  }
  throw new Error(`timed out after ${timeoutMs} ms waiting for ${what}`);
}

const cleanups = [];
async function cleanup() {
  while (cleanups.length > 0) {
    try {
      await cleanups.pop()();
    } catch (error) {
      log(`cleanup: ${error.message}`);
    }
  }
}

// --- The server and the client ---

function startServer(workDir, config) {
  const configPath = path.join(workDir, 'mapserver.json');
  fs.writeFileSync(configPath, JSON.stringify(config, null, 2));
  const stderrPath = path.join(workDir, 'mapserver.stderr');
  const stderr = fs.openSync(stderrPath, 'w');
  const child = spawn(path.join(binDir, 'mapserver'), ['--config', configPath], { stdio: ['ignore', 'pipe', stderr] });
  fs.closeSync(stderr);
  return new Promise((resolve, reject) => {
    let out = '';
    const timer = setTimeout(() => {
      child.kill('SIGKILL');
      reject(new Error(`mapserver printed no listening line in 30 s; stderr:\n${fs.readFileSync(stderrPath, 'utf8')}`));
    }, 30_000);
    child.stdout.on('data', (chunk) => {
      out += chunk;
      const m = /mapserver listening grpc=([^:\s]+):(\d+) http=([^:\s]+):(\d+)/.exec(out);
      if (m) {
        clearTimeout(timer);
        child.stdout.removeAllListeners('data');
        child.stdout.resume();
        resolve({ child, grpc: `127.0.0.1:${m[2]}`, httpPort: Number(m[4]), stderrPath });
      }
    });
    child.on('error', (error) => {
      clearTimeout(timer);
      reject(new Error(`mapserver did not start: ${error.message}`));
    });
    child.on('exit', (code, signal) => {
      clearTimeout(timer);
      reject(Object.assign(new Error(`mapserver exited (${code ?? signal}) before listening; stderr:\n${fs.readFileSync(stderrPath, 'utf8')}`), { code }));
    });
  });
}

async function stopServer(server) {
  if (server.child.exitCode !== null) return;
  const exited = new Promise((resolve) => server.child.once('exit', resolve));
  server.child.kill('SIGTERM');
  const timer = setTimeout(() => server.child.kill('SIGKILL'), 15_000);
  await exited;
  clearTimeout(timer);
}

function mapctl(server, args, token = '', timeoutMs = 180_000) {
  const env = { ...process.env };
  if (token) env.MAPSERVER_TOKEN = token;
  else delete env.MAPSERVER_TOKEN;
  return new Promise((resolve, reject) => {
    execFile(path.join(binDir, 'mapctl'), [...args, '--server', server.grpc], { env, timeout: timeoutMs, maxBuffer: 64 << 20 },
      (error, stdout, stderr) => {
        if (error) reject(new Error(`mapctl ${args.join(' ')}: ${error.message}\n${stderr}`));
        else resolve(stdout);
      });
  });
}

// --- Plain HTTP against the server (the test's own view of the API) ---

function httpGet(port, urlPath, headers = {}) {
  return new Promise((resolve, reject) => {
    const request = http.get({ host: '127.0.0.1', port, path: urlPath, headers }, (response) => {
      const chunks = [];
      response.on('data', (c) => chunks.push(c));
      response.on('end', () => resolve({ status: response.statusCode, headers: response.headers, body: Buffer.concat(chunks) }));
    });
    request.on('error', reject);
    request.setTimeout(60_000, () => request.destroy(new Error(`GET ${urlPath}: timed out`)));
  });
}

let apiPort = 0;
let apiToken = '';
async function api(urlPath) {
  const headers = apiToken ? { Authorization: `Bearer ${apiToken}` } : {};
  const r = await httpGet(apiPort, `/api/v1${urlPath}`, headers);
  return r;
}
async function apiJson(urlPath) {
  const r = await api(urlPath);
  if (r.status !== 200) throw new Error(`GET /api/v1${urlPath}: ${r.status} ${r.body.toString().slice(0, 300)}`);
  return JSON.parse(r.body.toString());
}

// Cells per most likely type of a packed region answer (client/packed_cells.h), with the
// server's tie rule (DynamicProbabilities::MostLikely).
function countPacked(buffer) {
  const counts = { static: 0, movable: 0, moving: 0 };
  for (let o = 0; o + 32 <= buffer.length; o += 32) {
    const ps = buffer.readFloatLE(o + 16), pm = buffer.readFloatLE(o + 20), pv = buffer.readFloatLE(o + 24);
    if (pv > ps && pv > pm) counts.moving += 1;
    else if (pm > ps) counts.movable += 1;
    else counts.static += 1;
  }
  return counts;
}

async function regionCounts(box, lod, minReflectance, types) {
  const q = new URLSearchParams({ box: box.join(','), lod: String(lod), min_reflectance: String(minReflectance), format: 'binary' });
  if (types && types.length < 3) q.set('types', types.join(','));
  const r = await api(`/maps/${kMap}/region?${q}`);
  if (r.status !== 200) throw new Error(`region ${q}: ${r.status} ${r.body.toString().slice(0, 200)}`);
  return { counts: countPacked(r.body), version: Number(r.headers['x-map-version']), truncated: r.headers['x-truncated'] === 'true' };
}

// Every tile the page draws against the region API: the same counts per type; at lod 0 also
// the server's own per-type answers (types=static etc.).
async function compareWithApi(stats, label) {
  let mismatches = 0;
  const total = { static: 0, movable: 0, moving: 0 };
  for (const tile of stats.tiles) {
    const answer = await regionCounts(tile.box, tile.lod, stats.filter.minReflectance, stats.filter.types);
    for (const t of ['static', 'movable', 'moving']) total[t] += answer.counts[t];
    const same = ['static', 'movable', 'moving'].every((t) => answer.counts[t] === tile.counts[t]);
    if (!same && mismatches < 5) log(`  tile ${tile.key} lod ${tile.lod} v${tile.version}: page ${JSON.stringify(tile.counts)} api ${JSON.stringify(answer.counts)} (v${answer.version})`);
    if (!same) mismatches += 1;
    if (tile.lod === 0) {
      for (const t of stats.filter.types) {
        const own = await regionCounts(tile.box, 0, stats.filter.minReflectance, [t]);
        const n = own.counts.static + own.counts.movable + own.counts.moving;
        if (n !== tile.counts[t]) {
          if (mismatches < 5) log(`  tile ${tile.key}: page ${tile.counts[t]} ${t}, server types=${t}: ${n}`);
          mismatches += 1;
        }
      }
    }
  }
  const lods = [...new Set(stats.tiles.map((t) => t.lod))].sort();
  check(mismatches === 0, `${label}: cells drawn per type equal the region API's in all ${stats.tiles.length} tiles in view (lods ${lods.join(',')}); page ${JSON.stringify(stats.drawn)}, api ${JSON.stringify(total)}`);
  check(stats.instances === stats.total, `${label}: the instanced meshes hold exactly the counted cells (${stats.instances} instances)`);
  return total;
}

// --- A static + proxy server for web/dist, used while mapserver does not serve it itself ---

const kTypes = { '.html': 'text/html; charset=utf-8', '.js': 'text/javascript', '.css': 'text/css', '.png': 'image/png', '.svg': 'image/svg+xml', '.json': 'application/json' };

function startStaticProxy(upstreamPort) {
  const server = http.createServer((request, response) => {
    const url = new URL(request.url, 'http://x');
    if (url.pathname.startsWith('/api/') || url.pathname === '/metrics') {
      const upstream = http.request({ host: '127.0.0.1', port: upstreamPort, path: request.url, method: request.method, headers: request.headers },
        (answer) => {
          response.writeHead(answer.statusCode, answer.headers);
          answer.pipe(response);
        });
      upstream.on('error', (error) => {
        response.writeHead(502, { 'Content-Type': 'application/json' });
        response.end(JSON.stringify({ error: { code: 'UNAVAILABLE', message: `proxy: ${error.message}` } }));
      });
      request.pipe(upstream);
      response.on('close', () => upstream.destroy());
      return;
    }
    const rel = url.pathname === '/' ? 'index.html' : decodeURIComponent(url.pathname).replace(/^\/+/, '');
    const file = path.resolve(distDir, rel);
    if (!file.startsWith(distDir + path.sep) || !fs.existsSync(file) || !fs.statSync(file).isFile()) {
      response.writeHead(404, { 'Content-Type': 'text/plain' });
      response.end('not found');
      return;
    }
    response.writeHead(200, { 'Content-Type': kTypes[path.extname(file)] || 'application/octet-stream' });
    fs.createReadStream(file).pipe(response);
  });
  return new Promise((resolve) => server.listen(0, '127.0.0.1', () => resolve(server)));
}

// --- The test ---

async function pageStats(page) {
  return page.evaluate(() => window.__viewer && window.__viewer.stats());
}

async function waitReady(page, what, timeoutMs = 60_000, extra = () => true) {
  let last = null;
  try {
    return await waitFor(what, async () => {
      const s = await pageStats(page);
      last = s;
      return s && s.started && s.ready && s.tiles.length > 0 && extra(s) ? s : null;
    }, timeoutMs, 100);
  } catch (error) {
    const brief = last ? { ...last, tiles: `${last.tiles.length} tiles`, robots: last.robots.length } : last;
    // How long the page's requests took (a slow or saturated server shows here).
    const timing = await page.evaluate(() => {
      const r = performance.getEntriesByType('resource').filter((e) => e.name.includes('/region'));
      const d = r.map((e) => e.duration).sort((a, b) => a - b);
      const wait = r.map((e) => e.responseStart - e.requestStart).sort((a, b) => a - b);
      return { regionRequests: r.length, medianMs: d[Math.floor(d.length / 2)], maxMs: d[d.length - 1], medianServerMs: wait[Math.floor(wait.length / 2)] };
    }).catch(() => null);
    throw new Error(`${error.message}; the page's last state: ${JSON.stringify(brief)}; region timing: ${JSON.stringify(timing)}`);
  }
}

async function enterToken(page) {
  await page.fill('#token-input', kViewerToken);
  await page.click('#token-form button[type=submit]');
}

async function screenshot(page, name) {
  const file = path.join(artifactDir, name);
  await page.evaluate(() => window.__viewer.render());
  await page.screenshot({ path: file });
  log(`screenshot ${file}`);
  return fs.readFileSync(file);
}

async function main() {
  for (const [what, p] of [['mapserver', path.join(binDir, 'mapserver')], ['mapctl', path.join(binDir, 'mapctl')],
    ['web/dist/index.html (npm run build)', path.join(distDir, 'index.html')], ['chromium', chromiumPath], ['the scans', scansDir]]) {
    if (!fs.existsSync(p)) throw new Error(`missing ${what}: ${p}`);
  }
  fs.mkdirSync(artifactDir, { recursive: true });
  const work = fs.mkdtempSync(path.join(os.tmpdir(), 'viewer-test-'));
  cleanups.push(() => fs.rmSync(work, { recursive: true, force: true }));

  // The server, with tokens when it knows the "auth" key.
  const base = {
    data_dir: path.join(work, 'var'),
    grpc: { listen_address: '127.0.0.1', port: 0, shutdown_grace_s: 2.0 },
    // Each event stream holds one HTTP worker thread (change and pose streams per open page).
    http: { listen_address: '127.0.0.1', port: 0, threads: 16 },
    storage: { flush_interval_s: 5.0 },
  };
  let server;
  let auth = true;
  try {
    server = await startServer(work, { ...base, auth: { admin_token: kAdminToken, viewer_tokens: [kViewerToken] } });
  } catch (error) {
    if (!/auth/.test(error.message)) throw error;
    auth = false;
    skipped.push('real token checks: this mapserver has no "auth" config key yet (checked against a simulated 401 instead)');
    log('mapserver does not know "auth" yet: running without tokens');
    server = await startServer(work, base);
  }
  cleanups.push(() => stopServer(server));
  apiPort = server.httpPort;
  apiToken = auth ? kViewerToken : '';
  log(`mapserver grpc=${server.grpc} http=${server.httpPort} auth=${auth}`);

  // The map (origin: the drive's first GPS fix; its OSM network when the server imports it), the robot, frames 0-4.
  const [lat, lon, alt] = fs.readFileSync(oxtsFirst, 'utf8').trim().split(/\s+/).map(Number);
  const admin = auth ? kAdminToken : '';
  await mapctl(server, ['maps', 'create', kMap, '--origin', `${lat},${lon},${alt}`, '--osm', osmFile], admin);
  const robotToken = (await mapctl(server, ['robots', 'register', kRobot, '--map', kMap], admin)).trim();
  await mapctl(server, ['replay', scansDir, '--robot', kRobot, '--map', kMap, '--count', '5', '--rate', '0', '--quiet'], auth ? robotToken : '');
  await waitFor('map version 5', async () => (await apiJson(`/maps/${kMap}`)).map_version >= 5, 120_000, 100);
  log('frames 0-4 integrated');

  // Who serves the page: mapserver itself when it serves web/dist, else the test's proxy.
  let pageBase;
  const root = await httpGet(server.httpPort, '/').catch(() => ({ status: 0, body: Buffer.alloc(0) }));
  if (root.status === 200 && root.body.toString().includes('mapserver-viewer')) {
    pageBase = `http://127.0.0.1:${server.httpPort}`;
    log('mapserver serves the viewer at /');
  } else {
    const proxy = await startStaticProxy(server.httpPort);
    cleanups.push(() => new Promise((resolve) => { proxy.closeAllConnections(); proxy.close(resolve); }));
    pageBase = `http://127.0.0.1:${proxy.address().port}`;
    skipped.push(`mapserver does not serve web/dist at / yet (GET / answered ${root.status}): the page came from the test's static+proxy server`);
    log(`mapserver does not serve / (${root.status}): serving web/dist through a proxy at ${pageBase}`);
  }

  const userDataDir = fs.mkdtempSync(path.join(os.tmpdir(), 'viewer-test-chromium-'));
  cleanups.push(() => fs.rmSync(userDataDir, { recursive: true, force: true }));
  const context = await chromium.launchPersistentContext(userDataDir, {
    executablePath: chromiumPath,
    headless: false,  // --headless is among the arguments
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-background-networking', '--disable-component-update',
      '--disable-sync', '--no-first-run'],
    viewport: { width: 1280, height: 800 },
  });
  cleanups.push(() => context.close());
  const page = context.pages()[0] || await context.newPage();
  const consoleErrors = [];
  page.on('pageerror', (error) => consoleErrors.push(String(error)));
  page.on('console', (m) => { if (m.type() === 'error') consoleErrors.push(m.text()); });

  // 1. Load, with the token asked for once when the server wants one.
  const cam = [-8, -70, 45, 8, 0, -1.7];
  await page.goto(`${pageBase}/#map=${kMap}&cam=${cam.join(',')}`);
  if (auth) {
    await page.waitForSelector('#token-dialog:not([hidden])', { timeout: 20_000 });
    const message = await page.textContent('#message');
    check(/401/.test(message) && /token/i.test(message), `without a token the page says the token is refused: "${message}"`);
    await enterToken(page);
  }
  let stats = await waitReady(page, 'the first view', 90_000);
  check(stats.total > 1000, `the page draws cells (${stats.total} in ${stats.tiles.length} tiles, ${JSON.stringify(stats.drawn)})`);
  check(stats.drawn.static > 0 && stats.drawn.movable > 0 && stats.drawn.moving > 0, 'all three types are drawn');
  check(new Set(stats.tiles.map((t) => t.lod)).size >= 2, `tiles far away are coarser (lods ${[...new Set(stats.tiles.map((t) => t.lod))].join(',')})`);
  if (auth) {
    check(await page.evaluate(() => sessionStorage.getItem('mapserver.viewer.token')) === kViewerToken, 'the token is kept in sessionStorage');
  }
  await compareWithApi(stats, 'first view');
  await screenshot(page, 'viewer-3d-type.png');

  // 2. The URL carries map and camera: a new tab with it shows the same view.
  await sleep(400);
  const url = page.url();
  check(/map=viewer-test/.test(url) && /cam=/.test(url), `the URL holds the map and camera (${url.split('#')[1]})`);
  {
    // sessionStorage belongs to one tab: a new tab asks for the token once more.
    const second = await context.newPage();
    await second.goto(url);
    if (auth) {
      await second.waitForSelector('#token-dialog:not([hidden])', { timeout: 20_000 });
      await enterToken(second);
    }
    const s2 = await waitReady(second, 'the view from the URL', 60_000);
    const camA = await page.evaluate(() => window.__viewer.camera());
    const camB = await second.evaluate(() => window.__viewer.camera());
    check(camA.every((v, i) => Math.abs(v - camB[i]) < 0.05), `the camera comes back from the URL (${camB.map((v) => v.toFixed(2)).join(',')})`);
    check(s2.total === stats.total, `the same view draws the same cells (${s2.total})`);
    await second.close();
  }

  // 3. Type filter: moving only, then all again.
  await page.uncheck('#type-static');
  await page.uncheck('#type-movable');
  stats = await waitReady(page, 'moving only', 60_000, (s) => s.filter.types.join() === 'moving');
  check(stats.drawn.static === 0 && stats.drawn.movable === 0 && stats.drawn.moving > 0, `the type filter leaves only moving cells (${JSON.stringify(stats.drawn)})`);
  await compareWithApi(stats, 'moving only');
  await page.check('#type-static');
  await page.check('#type-movable');
  stats = await waitReady(page, 'all types again', 60_000, (s) => s.filter.types.length === 3);

  // 4. Colour modes change the picture; the legend follows.
  const typeShot = await screenshot(page, 'viewer-3d-type.png');
  await page.selectOption('#color-mode', 'reflectance');
  check(/Reflectance/.test(await page.textContent('#legend')), 'the legend shows the reflectance ramp');
  const reflShot = await screenshot(page, 'viewer-3d-reflectance.png');
  await page.selectOption('#color-mode', 'break');
  check(/break point/.test(await page.textContent('#legend')), 'the legend shows the break-point ramp');
  const breakShot = await screenshot(page, 'viewer-3d-break.png');
  check(!typeShot.equals(reflShot) && !reflShot.equals(breakShot), 'the colour modes draw different pictures');
  await page.selectOption('#color-mode', 'type');

  // 5. Robots (when the server lists them).
  const robotsAnswer = await api(`/maps/${kMap}/robots`);
  const robotsEndpoint = robotsAnswer.status === 200;
  if (robotsEndpoint) {
    const s = await waitFor('the robot on the page', async () => {
      const x = await pageStats(page);
      return x.robots.length > 0 && x.robots[0].trajectoryPoints >= 5 ? x : null;
    }, 20_000);
    check(s.robots[0].id === kRobot && Number.isFinite(s.robots[0].pose.x), `the robot is drawn with its trajectory (${s.robots[0].trajectoryPoints} poses)`);
  } else {
    skipped.push(`robots: GET /api/v1/maps/{map}/robots answered ${robotsAnswer.status}`);
    const s = await pageStats(page);
    check(s.notes.some((n) => /robots/.test(n)), 'without the robots endpoint the page says so');
  }

  // 6. Live: frame 5 replayed now shows up through the change stream. "Shows up": every tile
  // the page draws holds what the region API answers after the server integrated frame 5.
  const before = await waitReady(page, 'the view before frame 5', 60_000);
  const tileCounts = async (tiles) => {
    const out = new Map();
    await Promise.all(tiles.map(async (t) => {
      out.set(t.key, (await regionCounts(t.box, t.lod, before.filter.minReflectance, before.filter.types)).counts);
    }));
    return out;
  };
  const same = (a, b) => a.static === b.static && a.movable === b.movable && a.moving === b.moving;
  const atVersion5 = await tileCounts(before.tiles);
  const replay = mapctl(server, ['replay', scansDir, '--robot', kRobot, '--map', kMap, '--first', '5', '--count', '1', '--rate', '0', '--quiet'], auth ? robotToken : '');
  const tIntegrated = await waitFor('map version 6', async () => ((await apiJson(`/maps/${kMap}`)).map_version >= 6 ? Date.now() : 0), 60_000, 10);
  await replay;
  // The page reacts first (the test's own region requests would compete with its fetches).
  await waitFor('the page to take in a change', async () => {
    const st = await pageStats(page);
    return st.changeEvents > before.changeEvents && st.ready;
  }, 30_000, 250).catch(() => null);
  const atVersion6 = await tileCounts(before.tiles);
  const changed = before.tiles.filter((t) => !same(atVersion5.get(t.key), atVersion6.get(t.key))).map((t) => t.key);
  check(changed.length > 0, `frame 5 changed ${changed.length} of the ${before.tiles.length} tiles in view (region API before and after)`);
  const matches = (st) => st && st.ready && st.tiles.length === before.tiles.length &&
    st.tiles.every((t) => atVersion6.has(t.key) && same(t.counts, atVersion6.get(t.key)));
  let last = null;
  const done = await waitFor('frame 5 on the page', async () => {
    last = await pageStats(page);
    return matches(last) && last.frameTimes.length > 0 ? last : null;
  }, 30_000, 250).catch(() => null);
  if (!check(done !== null, `the page shows frame 5 (per-tile counts equal the API's after it); last state: change events ${last.changeEvents}, versions ${[...new Set(last.tiles.map((t) => t.version))].join(',')}`)) {
    throw new Error('frame 5 never showed up on the page');
  }
  // When: the first frame drawn after the last changed tile arrived (the page's own clock,
  // which is this machine's).
  const arrived = Math.max(...done.tiles.filter((t) => changed.includes(t.key)).map((t) => t.updatedAt));
  let frameAt = done.frameTimes.find((t) => t >= arrived);
  if (frameAt === undefined) {
    await sleep(1500);
    frameAt = (await pageStats(page)).frameTimes.find((t) => t >= arrived);
  }
  const latencyMs = (frameAt ?? Infinity) - tIntegrated;
  const requests = await page.evaluate((since) => performance.getEntriesByType('resource')
    .filter((e) => e.name.includes('/region') && performance.timeOrigin + e.startTime >= since)
    .map((e) => [Math.round(performance.timeOrigin + e.startTime - since), Math.round(e.responseStart - e.startTime), Math.round(e.duration)]), done.lastChangeAt);
  if (latencyMs > kLiveDeadlineMs) {
    log(`  change event ${done.lastChangeAt - tIntegrated} ms after integration; region requests after it [start, first byte, total ms]: ${JSON.stringify(requests)}`);
  }
  check(latencyMs <= kLiveDeadlineMs, `frame 5 is drawn ${latencyMs} ms after the server integrated it (changed tiles in ${arrived - tIntegrated} ms; limit ${kLiveDeadlineMs} ms)`);
  const shown = { s: done };
  check(shown.s.changeEvents > before.changeEvents, `it came through the change stream (${shown.s.changeEvents - before.changeEvents} block events by then)`);
  check(shown.s.fetches > before.fetches, `the changed tiles were fetched again (${shown.s.fetches - before.fetches} region requests)`);
  await compareWithApi(shown.s, 'after frame 5');
  await screenshot(page, 'viewer-3d-after-frame5.png');
  if (robotsEndpoint) {
    const s = await waitFor('the robot moved', async () => {
      const x = await pageStats(page);
      return x.robots[0] && x.robots[0].trajectoryPoints > before.robots[0].trajectoryPoints ? x : null;
    }, 5_000).catch(() => null);
    check(s !== null, 'the robot pose of frame 5 arrived live (its trajectory grew)');
  }

  // 7. OSM roads under the map, with the attribution.
  const roadsAnswer = await api(`/maps/${kMap}/roads.geojson?frame=map`);
  let roads = null;
  if (roadsAnswer.status === 200) {
    roads = JSON.parse(roadsAnswer.body.toString());
    await page.reload();
    const s = await waitReady(page, 'roads', 60_000, (x) => x.roads > 0);
    check(s.roads > 0, `OSM roads are drawn (${s.roads} features)`);
    check(await page.isVisible('#attribution') && /© OpenStreetMap contributors/.test(await page.textContent('#attribution')),
      'the attribution "© OpenStreetMap contributors" is shown');
  } else {
    skipped.push(`roads: GET roads.geojson answered ${roadsAnswer.status}`);
    const s = await pageStats(page);
    check(s.notes.some((n) => /roads/i.test(n)), 'without roads the page says so');
    check(!(await page.isVisible('#attribution')), 'no OSM attribution without OSM data');
  }

  // 8. Route: click start and goal on the map.
  {
    let start = [0, 0], goal = [40, 0];
    if (roads) {
      // Two points on a vehicle road near the trajectory, 30-80 m apart.
      const lines = roads.features.filter((f) => f.geometry && f.geometry.type === 'LineString' && (f.properties || {}).layer !== 'foot')
        .map((f) => f.geometry.coordinates);
      let best = null;
      for (const line of lines) for (const p of line) {
        const d = Math.hypot(p[0], p[1]);
        if (!best || d < best.d) best = { d, p, line };
      }
      if (best) {
        start = best.p;
        const far = best.line.map((p) => ({ p, d: Math.hypot(p[0] - start[0], p[1] - start[1]) })).filter((x) => x.d > 30 && x.d < 80);
        if (far.length > 0) goal = far[0].p;
        else goal = [start[0] + 40, start[1]];
      }
    }
    const probe = await api(`/maps/${kMap}/route?start=${start.join(',')}&goal=${goal.join(',')}&mode=vehicle`);
    const missing = probe.status === 404 && /no such endpoint/.test(probe.body.toString());
    const mid = [(start[0] + goal[0]) / 2, (start[1] + goal[1]) / 2];
    const span = Math.max(40, Math.hypot(goal[0] - start[0], goal[1] - start[1]) * 1.6);
    await page.evaluate((h) => { window.location.hash = h; }, `map=${kMap}&mode=3d&cam=${mid[0]},${mid[1] - 0.3 * span},${span},${mid[0]},${mid[1]},-1.7`);
    await waitReady(page, 'the route view', 60_000);
    await page.click('#route-button');
    for (const p of [start, goal]) {
      const xy = await page.evaluate(([x, y]) => window.__viewer.project(x, y), p);
      await page.mouse.click(xy.x, xy.y);
    }
    const s = await waitFor('the route', async () => {
      const x = await pageStats(page);
      return x.route.state === 'drawn' || x.route.state === 'error' ? x : null;
    }, 20_000);
    const clicked = s.route.start && s.route.goal &&
      Math.hypot(s.route.start[0] - start[0], s.route.start[1] - start[1]) < 1.5 &&
      Math.hypot(s.route.goal[0] - goal[0], s.route.goal[1] - goal[1]) < 1.5;
    check(clicked, `the two clicks land on the map where they were aimed (start ${JSON.stringify(s.route.start)}, goal ${JSON.stringify(s.route.goal)})`);
    if (missing) {
      check(/no route endpoint/.test(await page.textContent('#route-status')), 'the page says the server has no route endpoint');
      check(false, 'route: the server has no /api/v1/maps/{map}/route endpoint (404 "no such endpoint"); a route request cannot draw a path');
    } else {
      check(s.route.state === 'drawn' && s.route.points >= 2,
        `a route requested by two clicks is drawn (${s.route.state}: ${s.route.points} points, ${s.route.lengthM} m${s.route.error ? `, ${s.route.error}` : ''}; direct API answer ${probe.status})`);
    }
    await screenshot(page, 'viewer-route.png');
  }

  // 9. 2D costmap mode.
  await page.selectOption('#mode', '2d');
  const s2d = await waitFor('the costmap', async () => {
    const x = await pageStats(page);
    return x.costmap && x.mode === '2d' ? x : null;
  }, 30_000, 100);
  check(s2d.costmap.occupied > 0 && s2d.costmap.width > 0, `the 2D mode shows the costmap (${s2d.costmap.width}x${s2d.costmap.height} at ${s2d.costmap.resolution_m} m, ${s2d.costmap.occupied} occupied)`);
  check(/mode=2d/.test(page.url()), 'the URL holds the 2D mode');
  await screenshot(page, 'viewer-2d-costmap.png');
  await page.selectOption('#mode', '3d');

  // 10. A refused token and an unreachable server, in fresh tabs.
  {
    const tab = await context.newPage();
    if (auth) {
      await tab.goto(`${pageBase}/#map=${kMap}`);
      await tab.evaluate(() => sessionStorage.setItem('mapserver.viewer.token', 'not-a-token'));
      await tab.reload();
    } else {
      // Simulated: this server has no tokens yet.
      await tab.route('**/api/v1/**', (route) => route.fulfill({ status: 401, contentType: 'application/json',
        body: JSON.stringify({ error: 'token not accepted', field: 'authorization' }) }));
      await tab.goto(`${pageBase}/#map=${kMap}`);
    }
    await tab.waitForSelector('#message:not([hidden])', { timeout: 20_000 });
    const text = await tab.textContent('#message');
    check(/refused the token \(401/.test(text) && await tab.isVisible('#token-dialog'), `a refused token gets a clear message and the token prompt: "${text}"`);
    await tab.close();
  }
  {
    const tab = await context.newPage();
    await tab.route('**/api/v1/**', (route) => route.abort('connectionrefused'));
    await tab.goto(`${pageBase}/#map=${kMap}`);
    await tab.waitForSelector('#message:not([hidden])', { timeout: 20_000 });
    const text = await tab.textContent('#message');
    check(/unreachable/i.test(text), `an unreachable server gets a clear message: "${text}"`);
    await screenshot(tab, 'viewer-unreachable.png');
    await tab.close();
  }

  check(consoleErrors.filter((e) => !/Failed to load resource|ERR_CONNECTION_REFUSED|401/.test(e)).length === 0,
    `no script errors on the page${consoleErrors.length ? ` (console: ${consoleErrors.slice(0, 3).join(' | ')})` : ''}`);
}

const overall = setTimeout(async () => {
  log(`FAIL: the test ran longer than ${kOverallTimeoutMs / 1000} s`);
  await cleanup();
  process.exit(1);
}, kOverallTimeoutMs);

try {
  await main();
} catch (error) {
  failures.push(`aborted: ${error.stack || error.message}`);
  log(`FAIL: ${error.stack || error.message}`);
}
await cleanup();
clearTimeout(overall);
for (const s of skipped) log(`note: ${s}`);
log(failures.length === 0 ? 'PASS' : `${failures.length} check(s) failed:\n  - ${failures.join('\n  - ')}`);
process.exit(failures.length === 0 ? 0 : 1);
