// The map viewer: wires the API, the layers, the controls and the page's UI together.
// State that a link should carry (map, camera, mode, colours, filters) lives in the URL hash.

import * as THREE from 'three';
import { OrbitControls } from 'three/examples/jsm/controls/OrbitControls.js';
import { Api, ApiError, getToken, setToken, isMissing } from './api.js';
import { CellLayer, Types, TypeColors, ramp, kBreakAgeMaxScans } from './cells.js';
import { CostmapLayer } from './costmap.js';
import { RoadLayer, RobotLayer, RouteLayer } from './overlays.js';
import { readHash, writeHash } from './urlstate.js';
import './style.css';

const $ = (id) => document.getElementById(id);

const api = new Api(window.MAPSERVER_API_BASE || '');
const state = readHash(window.location.hash);

// --- Scene ---

const canvas = $('view');
// Software WebGL (SwiftShader, llvmpipe: headless browsers, machines without a GPU) renders
// without multisampling at one pixel per CSS pixel; it is slow enough for that to matter.
const softwareGl = (() => {
  try {
    const gl = document.createElement('canvas').getContext('webgl2');
    const info = gl && gl.getExtension('WEBGL_debug_renderer_info');
    const name = info ? gl.getParameter(info.UNMASKED_RENDERER_WEBGL) : '';
    gl?.getExtension('WEBGL_lose_context')?.loseContext();
    return /swiftshader|llvmpipe|software/i.test(String(name));
  } catch {
    return false;
  }
})();
const renderer = new THREE.WebGLRenderer({ canvas, antialias: !softwareGl });
renderer.setPixelRatio(softwareGl ? 1 : Math.min(window.devicePixelRatio || 1, 2));
const scene = new THREE.Scene();
scene.background = new THREE.Color(0xeef1f4);
scene.add(new THREE.HemisphereLight(0xffffff, 0x556070, 1.6));
const sun = new THREE.DirectionalLight(0xffffff, 1.4);
sun.position.set(0.4, -0.6, 1);
scene.add(sun);

THREE.Object3D.DEFAULT_UP.set(0, 0, 1);
const perspective = new THREE.PerspectiveCamera(55, 1, 0.1, 8000);
perspective.up.set(0, 0, 1);
const ortho = new THREE.OrthographicCamera(-100, 100, 100, -100, -5000, 5000);
ortho.up.set(0, 1, 0);
let camera = perspective;

const controls = new OrbitControls(perspective, canvas);
controls.enableDamping = false;
controls.screenSpacePanning = false;
controls.maxPolarAngle = Math.PI * 0.495;
const controls2d = new OrbitControls(ortho, canvas);
controls2d.enableRotate = false;
controls2d.screenSpacePanning = true;
controls2d.mouseButtons = { LEFT: THREE.MOUSE.PAN, MIDDLE: THREE.MOUSE.DOLLY, RIGHT: THREE.MOUSE.PAN };
controls2d.enabled = false;

const cells = new CellLayer(scene, api);
const costmap = new CostmapLayer(scene, api);
const roads = new RoadLayer(scene);
const robots = new RobotLayer(scene);
const route = new RouteLayer(scene);

cells.filter = { types: state.types, minReflectance: state.minReflectance };
cells.colorMode = state.color;
cells.forcedLod = state.lod;

let mapInfo = null;
let needsRender = true;
const notes = new Map();  // key -> text of a visible note (missing endpoints and the like)

// --- Messages ---

let currentProblem = null;
function showProblem(error) {
  const box = $('message');
  if (!error) {
    if (currentProblem && currentProblem.kind !== 'auth') {
      currentProblem = null;
      box.hidden = true;
    }
    return;
  }
  if (error.kind !== 'unreachable' && error.kind !== 'auth') return;
  currentProblem = error;
  box.hidden = false;
  box.dataset.kind = error.kind;
  if (error.kind === 'unreachable') {
    box.textContent = `Server unreachable: ${error.message} Retrying…`;
  } else {
    box.textContent = `${error.message} Enter a read-only (viewer) token.`;
    openTokenDialog(error.status === 403
      ? 'The token was refused for this request (403). Enter a viewer token:'
      : 'The server needs a token (401). Enter a read-only viewer token:');
  }
}
api.onStatus(showProblem);

function setNote(key, text) {
  if (text) notes.set(key, text);
  else notes.delete(key);
  const list = $('notes');
  list.replaceChildren(...[...notes.values()].map((t) => {
    const li = document.createElement('li');
    li.textContent = t;
    return li;
  }));
  list.hidden = notes.size === 0;
}

// --- Token ---

function openTokenDialog(prompt) {
  const dialog = $('token-dialog');
  $('token-prompt').textContent = prompt || 'Read-only token for this session:';
  $('token-input').value = getToken();
  dialog.hidden = false;
  $('token-input').focus();
}

$('token-button').addEventListener('click', () => openTokenDialog());
$('token-form').addEventListener('submit', (event) => {
  event.preventDefault();
  setToken($('token-input').value.trim());
  $('token-dialog').hidden = true;
  currentProblem = null;
  $('message').hidden = true;
  start();
});
$('token-cancel').addEventListener('click', () => {
  $('token-dialog').hidden = true;
});

// --- Camera and URL ---

function applyCamera(cam) {
  if (!cam) return;
  perspective.position.set(cam[0], cam[1], cam[2]);
  controls.target.set(cam[3], cam[4], cam[5]);
  controls.update();
  if (camera === ortho) syncOrthoFromPerspective();
}

function syncOrthoFromPerspective() {
  const t = controls.target;
  const distance = perspective.position.distanceTo(t);
  ortho.position.set(t.x, t.y, t.z + 1000);
  controls2d.target.set(t.x, t.y, t.z);
  const halfHeight = Math.tan(THREE.MathUtils.degToRad(perspective.fov / 2)) * distance;
  ortho.zoom = 100 / Math.max(1, halfHeight);
  ortho.updateProjectionMatrix();
  controls2d.update();
}

function syncPerspectiveFromOrtho() {
  const t = controls2d.target;
  const halfHeight = 100 / ortho.zoom;
  const distance = halfHeight / Math.tan(THREE.MathUtils.degToRad(perspective.fov / 2));
  controls.target.set(t.x, t.y, t.z);
  perspective.position.set(t.x, t.y - distance * 0.5, t.z + distance * 0.85);
  controls.update();
}

let hashTimer = 0;
let cameraPlaced = false;  // the camera shows the map (from the URL or fitted): worth saving
function saveUrl() {
  if (!cameraPlaced) return;
  clearTimeout(hashTimer);
  hashTimer = setTimeout(() => {
    const t = controls.target, p = perspective.position;
    state.cam = [p.x, p.y, p.z, t.x, t.y, t.z];
    const hash = writeHash(state);
    if (hash !== window.location.hash) window.history.replaceState(null, '', hash);
  }, 250);
}

function activeTarget() {
  return camera === ortho ? controls2d.target : controls.target;
}

function onCameraChange() {
  camera.userData.target = activeTarget();
  cells.update(camera);
  if (camera === ortho) scheduleCostmap();
  saveUrl();
  requestRender();
}
controls.addEventListener('change', () => {
  if (camera === perspective) onCameraChange();
});
controls2d.addEventListener('change', () => {
  if (camera === ortho) {
    syncPerspectiveFromOrtho();
    onCameraChange();
  }
});

function resize() {
  const w = canvas.clientWidth, h = canvas.clientHeight;
  renderer.setSize(w, h, false);
  perspective.aspect = w / Math.max(1, h);
  perspective.updateProjectionMatrix();
  const aspect = w / Math.max(1, h);
  ortho.left = -100 * aspect;
  ortho.right = 100 * aspect;
  ortho.top = 100;
  ortho.bottom = -100;
  ortho.updateProjectionMatrix();
  onCameraChange();
}
window.addEventListener('resize', resize);

// --- Mode (3D cells / 2D costmap) ---

function setMode(mode) {
  state.mode = mode;
  $('mode').value = mode;
  // Top-down, what was never observed shows as the grey background, free space as white.
  scene.background.set(mode === '2d' ? 0xc3c9d0 : 0xeef1f4);
  if (mode === '2d') {
    syncOrthoFromPerspective();
    camera = ortho;
    controls.enabled = false;
    controls2d.enabled = true;
    cells.group.visible = $('cells-in-2d').checked;
    costmap.setVisible(true);
    scheduleCostmap(0);
  } else {
    camera = perspective;
    controls2d.enabled = false;
    controls.enabled = true;
    cells.group.visible = true;
    costmap.setVisible(false);
  }
  $('costmap-controls').hidden = mode !== '2d';
  updateLegend();
  onCameraChange();
}
$('mode').addEventListener('change', (e) => setMode(e.target.value));
$('cells-in-2d').addEventListener('change', (e) => {
  if (camera === ortho) cells.group.visible = e.target.checked;
  requestRender();
});

let costmapTimer = 0;
let costmapInfo = null;
function scheduleCostmap(delayMs = 250) {
  clearTimeout(costmapTimer);
  costmapTimer = setTimeout(loadCostmap, delayMs);
}

async function loadCostmap() {
  if (!mapInfo || camera !== ortho) return;
  const t = controls2d.target;
  const halfW = (ortho.right - ortho.left) / 2 / ortho.zoom, halfH = (ortho.top - ortho.bottom) / 2 / ortho.zoom;
  const zBand = [Number($('costmap-zmin').value), Number($('costmap-zmax').value)];
  state.costmapZ = zBand;
  try {
    costmapInfo = await costmap.load(mapInfo.map_id, [t.x - halfW, t.y - halfH, t.x + halfW, t.y + halfH], zBand,
      mapInfo.voxel_size_m, cells.groundZ());
    setNote('costmap', null);
  } catch (error) {
    if (error.name === 'AbortError') return;
    setNote('costmap', `Costmap: ${error.message}`);
  }
  requestRender();
}
for (const id of ['costmap-zmin', 'costmap-zmax']) $(id).addEventListener('change', () => {
  saveUrl();
  scheduleCostmap(0);
});

// --- Colours, filters, legend ---

function updateLegend() {
  const legend = $('legend');
  const rows = [];
  const swatch = (color, label) => `<div class="row"><span class="swatch" style="background:${color}"></span>${label}</div>`;
  const rampCss = (stops) => `linear-gradient(to right, ${stops.map((t) => {
    const c = ramp(t, [0, 0, 0]);
    return `rgb(${Math.round(c[0] * 255)},${Math.round(c[1] * 255)},${Math.round(c[2] * 255)})`;
  }).join(',')})`;
  if (state.mode === '2d') {
    rows.push('<div class="title">Costmap</div>');
    rows.push(swatch('#f6f8fa', 'free'));
    for (const t of Types) rows.push(swatch(TypeColors[t], `occupied, mostly ${t}`));
    rows.push(swatch('#c3c9d0', 'unknown (not observed)'));
  }
  if (state.mode !== '2d' || $('cells-in-2d').checked) {
    if (cells.colorMode === 'type') {
      rows.push('<div class="title">Most likely type</div>');
      for (const t of Types) rows.push(swatch(TypeColors[t], t));
    } else if (cells.colorMode === 'reflectance') {
      rows.push('<div class="title">Reflectance</div>');
      rows.push(`<div class="ramp" style="background:${rampCss([0, 0.33, 0.66, 1])}"></div><div class="ramp-labels"><span>0</span><span>0.5</span><span>1</span></div>`);
    } else {
      rows.push('<div class="title">Scans since last break point</div>');
      rows.push(`<div class="ramp" style="background:${rampCss([1, 0.66, 0.33, 0])}"></div><div class="ramp-labels"><span>0</span><span>~30</span><span>≥${kBreakAgeMaxScans}</span></div>`);
      rows.push(swatch('rgb(115,115,128)', 'never reset'));
    }
  }
  if (roads.featureCount > 0) {
    rows.push('<div class="title">OSM roads</div>');
    rows.push(swatch('#5a6472', 'vehicle'), swatch('#7c8a5a', 'foot'));
  }
  if (robots.robots.size > 0) rows.push(swatch('#1f7aff', 'robot, trajectory'));
  if (route.path) rows.push(swatch('#00c2a8', 'planned route'));
  legend.innerHTML = rows.join('');
}

$('color-mode').addEventListener('change', (e) => {
  state.color = e.target.value;
  cells.setColorMode(state.color);
  updateLegend();
  saveUrl();
  requestRender();
});

function readFilter() {
  const types = Types.filter((t) => $(`type-${t}`).checked);
  const minReflectance = Number($('min-reflectance').value);
  $('min-reflectance-value').textContent = minReflectance.toFixed(2);
  return { types, minReflectance };
}

let filterTimer = 0;
function onFilterChange() {
  const filter = readFilter();
  state.types = filter.types;
  state.minReflectance = filter.minReflectance;
  clearTimeout(filterTimer);
  filterTimer = setTimeout(() => {
    cells.setFilter(filter);
    saveUrl();
    requestRender();
  }, 150);
}
for (const t of Types) $(`type-${t}`).addEventListener('change', onFilterChange);
$('min-reflectance').addEventListener('input', onFilterChange);

// --- Map picker ---

async function loadMaps() {
  const answer = await api.maps();
  const select = $('map-picker');
  const maps = answer.maps || [];
  select.replaceChildren(...maps.map((m) => {
    const option = document.createElement('option');
    option.value = m.map_id;
    option.textContent = m.map_id;
    return option;
  }));
  if (maps.length === 0) {
    setNote('maps', 'The server has no maps yet (create one with `mapctl maps create`).');
    return null;
  }
  setNote('maps', null);
  const chosen = maps.find((m) => m.map_id === state.map) || maps[0];
  select.value = chosen.map_id;
  return chosen.map_id;
}

$('map-picker').addEventListener('change', (e) => {
  state.map = e.target.value;
  state.cam = null;
  openMap(state.map);
});

// --- Live: changes and poses ---

let changeSource = null;
let poseSource = null;
let liveRetry = 0;
let changeEvents = 0;
let lastChangeAt = 0;  // epoch ms of the latest change event
const kBlockKey = /"key":\{"bx":(-?\d+),"by":(-?\d+),"bz":(-?\d+)\},"version":(\d+)\}\s*$/;

function blockOf(data) {
  // Only the key and version are needed here (the tiles are fetched again in the packed
  // format); they end the event's data, with or without the cells, so the stream hands over
  // only the end of the data.
  const m = kBlockKey.exec(data);
  if (!m) throw new Error(`no block key in "…${data.slice(-80)}"`);
  return [Number(m[1]), Number(m[2]), Number(m[3]), Number(m[4])];
}

function closeLive() {
  if (changeSource) changeSource.close();
  if (poseSource) poseSource.close();
  changeSource = null;
  poseSource = null;
  clearTimeout(liveRetry);
}

function setLive(state, text) {
  $('live').dataset.state = state;
  $('live').textContent = text;
}

// The change stream says where the map changed. The tiles are fetched again in the packed
// format, so the stream is asked for block keys only (cells=false: ~60 bytes per block instead of
// every cell, ~250 MB of JSON per KITTI scan). The first block of a new version is enough: it
// locates the scan (CellLayer.scanChanged), and the stream is reopened from that version, which
// skips the rest of the scan's blocks and waits for the next scan.
function openChanges(mapId, sinceVersion) {
  if (changeSource) changeSource.close();
  const source = api.stream(`/maps/${encodeURIComponent(mapId)}/changes`, { since_version: sinceVersion, cells: false }, {
    tailOnly: ['block'],
    onOpen: () => setLive('live', 'live'),
    onEvent: (type, data) => {
      if (source !== changeSource) return;
      if (type === 'error') {
        setNote('changes', `Change stream: ${data}`);
        return;
      }
      if (type !== 'block') return;
      let block;
      try {
        block = blockOf(data);
      } catch (error) {
        setNote('changes', `Change stream: unreadable event (${error.message})`);
        return;
      }
      const [bx, by, , version] = block;
      if (version <= sinceVersion) return;
      changeEvents += 1;
      lastChangeAt = Date.now();
      // Versions between sinceVersion and this one (several scans committed before the server
      // read its blocks) happened at places this event does not tell.
      cells.scanChanged(bx, by, version, version > sinceVersion + 1);
      if (camera === ortho) scheduleCostmap(400);
      openChanges(mapId, version);
    },
    onClose: (error) => {
      if (source !== changeSource) return;
      changeSource = null;
      setLive('down', error && error.kind === 'auth' ? 'token refused' : 'reconnecting');
      if (error && error.kind === 'missing') {
        setNote('changes', `Change stream: ${error.message}`);
        return;
      }
      // Reopened from the newest version seen, after a pause.
      liveRetry = setTimeout(() => {
        if (mapInfo && mapInfo.map_id === mapId) openChanges(mapId, Math.max(sinceVersion, cells.latestVersion));
      }, 2000);
    },
  });
  changeSource = source;
}

async function openRobots(mapId) {
  robots.clear();
  let list;
  try {
    list = await api.robots(mapId);
  } catch (error) {
    if (isMissing(error)) {
      setNote('robots', 'Robot poses: this server has no /api/v1/maps/{map}/robots endpoint yet, robots are not shown.');
      return;
    }
    setNote('robots', `Robot poses: ${error.message}`);
    return;
  }
  setNote('robots', null);
  for (const entry of list.robots || []) {
    if (entry.pose) robots.setPose(entry.robot_id, entry.pose);
    api.trajectory(entry.robot_id).then((t) => {
      robots.setTrajectory(entry.robot_id, t.poses || []);
      requestRender();
    }).catch((error) => {
      if (isMissing(error)) setNote('trajectory', 'Trajectories: this server has no /api/v1/robots/{id}/trajectory endpoint yet.');
    });
  }
  updateLegend();
  requestRender();
  openPoses(mapId);
}

function openPoses(mapId) {
  const source = api.stream(`/maps/${encodeURIComponent(mapId)}/poses`, null, {
    onEvent: (type, data) => {
      if (type !== 'pose') return;
      try {
        const pose = JSON.parse(data);
        if (!pose.robot_id) return;
        const known = robots.robots.has(pose.robot_id);
        robots.setPose(pose.robot_id, pose);
        if (!known) updateLegend();
        requestRender();
      } catch (error) {
        setNote('poses', `Pose stream: unreadable event (${error.message})`);
      }
    },
    onClose: (error) => {
      if (source !== poseSource) return;
      poseSource = null;
      if (error && error.kind === 'missing') {
        setNote('poses', 'Live poses: this server has no /api/v1/maps/{map}/poses stream yet.');
        return;
      }
      setTimeout(() => {
        if (mapInfo && mapInfo.map_id === mapId && !poseSource) openPoses(mapId);
      }, 2000);
    },
  });
  poseSource = source;
}

// --- Roads ---

async function loadRoads(mapId) {
  roads.clear();
  $('attribution').hidden = true;
  try {
    const geojson = await api.roads(mapId);
    roads.set(geojson, cells.groundZ() - 0.1);
    $('attribution').hidden = roads.featureCount === 0;
    setNote('roads', null);
  } catch (error) {
    setNote('roads', isMissing(error)
      ? 'OSM roads: none for this map (or the server has no roads.geojson endpoint yet).'
      : `OSM roads: ${error.message}`);
  }
  updateLegend();
  requestRender();
}

// --- Route by clicking start and goal ---

const raycaster = new THREE.Raycaster();
const routeState = { state: 'idle', points: 0, lengthM: null, error: '', start: null, goal: null };

function groundPointAt(clientX, clientY) {
  const rect = canvas.getBoundingClientRect();
  const ndc = new THREE.Vector2(((clientX - rect.left) / rect.width) * 2 - 1, -((clientY - rect.top) / rect.height) * 2 + 1);
  raycaster.setFromCamera(ndc, camera);
  const plane = new THREE.Plane(new THREE.Vector3(0, 0, 1), -cells.groundZ());
  const hit = new THREE.Vector3();
  return raycaster.ray.intersectPlane(plane, hit) ? [hit.x, hit.y] : null;
}

function setRouteStatus(text) {
  $('route-status').textContent = text;
}

$('route-button').addEventListener('click', () => {
  route.clear();
  routeState.state = 'start';
  routeState.error = '';
  routeState.points = 0;
  routeState.lengthM = null;
  setRouteStatus('Click the start…');
  $('route-button').classList.add('active');
  updateLegend();
  requestRender();
});

async function requestRoute(start, goal) {
  const mode = $('route-mode').value;
  routeState.state = 'requesting';
  routeState.start = start;
  routeState.goal = goal;
  setRouteStatus('Planning…');
  try {
    const answer = await api.route(mapInfo.map_id, start, goal, mode);
    const points = answer.polyline_map || [];
    if (points.length < 2) throw new ApiError('http', 'the route has fewer than 2 points');
    route.setPath(points, cells.groundZ());
    routeState.state = 'drawn';
    routeState.points = points.length;
    routeState.lengthM = answer.length_m;
    setRouteStatus(`Route (${mode}): ${Number(answer.length_m).toFixed(1)} m`);
  } catch (error) {
    routeState.state = 'error';
    routeState.error = error.message;
    setRouteStatus(isMissing(error) && /no such endpoint/.test(error.message)
      ? 'Routing: this server has no route endpoint yet.'
      : `No route: ${error.message}`);
  }
  $('route-button').classList.remove('active');
  updateLegend();
  requestRender();
}

let downAt = null;
canvas.addEventListener('pointerdown', (e) => {
  downAt = [e.clientX, e.clientY];
});
canvas.addEventListener('pointerup', (e) => {
  if (!downAt || Math.hypot(e.clientX - downAt[0], e.clientY - downAt[1]) > 5) return;
  if (routeState.state !== 'start' && routeState.state !== 'goal') return;
  const point = groundPointAt(e.clientX, e.clientY);
  if (!point) return;
  const z = cells.groundZ();
  if (routeState.state === 'start') {
    route.setStart(point, z);
    routeState.state = 'goal';
    setRouteStatus('Click the goal…');
  } else {
    route.setGoal(point, z);
    requestRoute(route.start, point);
  }
  requestRender();
});

// --- Opening a map ---

let openGeneration = 0;
async function openMap(mapId) {
  const generation = ++openGeneration;
  closeLive();
  route.clear();
  routeState.state = 'idle';
  const info = await api.map(mapId);
  if (generation !== openGeneration) return;
  mapInfo = info;
  state.map = mapId;
  cells.setMap(info);
  $('map-info').textContent = `${info.voxel_size_m} m cells`;
  // Changes after the version the tiles will be fetched at (or later) arrive live.
  openChanges(mapId, info.map_version);
  cameraPlaced = false;
  if (state.cam) applyCamera(state.cam);
  else await fitCamera(mapId);
  if (generation !== openGeneration) return;
  cameraPlaced = true;
  setMode(state.mode);
  loadRoads(mapId);
  openRobots(mapId);
  saveUrl();
}

// Puts the whole map in view, from a coarse region answer.
async function fitCamera(mapId) {
  let min = [-40, -40, -3], max = [40, 40, 3];
  try {
    const answer = await api.region(mapId, [-20000, -20000, -200, 20000, 20000, 200], { lod: 6, minReflectance: 0.5 });
    const f32 = new Float32Array(answer.buffer);
    if (answer.count > 0) {
      min = [Infinity, Infinity, Infinity];
      max = [-Infinity, -Infinity, -Infinity];
      for (let i = 0; i < answer.count; ++i) {
        for (let a = 0; a < 3; ++a) {
          min[a] = Math.min(min[a], f32[i * 8 + a]);
          max[a] = Math.max(max[a], f32[i * 8 + a]);
        }
      }
    }
  } catch {
    // Keep the default view: the problem is shown by the API status.
  }
  const c = [(min[0] + max[0]) / 2, (min[1] + max[1]) / 2, min[2]];
  const size = Math.max(max[0] - min[0], max[1] - min[1], 20);
  applyCamera([c[0], c[1] - size * 0.55, c[2] + size * 0.6, c[0], c[1], c[2]]);
}

// A hash edited by hand or by a link: follow its map and camera.
window.addEventListener('hashchange', () => {
  const next = readHash(window.location.hash);
  if (next.map && next.map !== state.map) {
    Object.assign(state, next);
    $('map-picker').value = next.map;
    openMap(next.map);
    return;
  }
  if (next.cam) {
    state.cam = next.cam;
    applyCamera(next.cam);
  }
  if (next.mode !== state.mode) setMode(next.mode);
  if (next.lod !== state.lod) {
    state.lod = next.lod;
    cells.forcedLod = next.lod;
  }
  onCameraChange();
});

// --- Start ---

let started = false;
async function start() {
  try {
    const mapId = await loadMaps();
    if (!mapId) return;
    await openMap(mapId);
    started = true;
  } catch (error) {
    if (!(error instanceof ApiError)) {
      setNote('start', `Viewer failed to start: ${error.message}`);
      throw error;
    }
    // Unreachable: try again. Token refused: the dialog is open and submit calls start().
    if (error.kind === 'unreachable' || error.kind === 'http') setTimeout(start, 3000);
  }
}

// Controls reflect the URL's state.
$('color-mode').value = state.color;
for (const t of Types) $(`type-${t}`).checked = state.types.includes(t);
$('min-reflectance').value = String(state.minReflectance);
$('min-reflectance-value').textContent = state.minReflectance.toFixed(2);
if (state.costmapZ) {
  $('costmap-zmin').value = String(state.costmapZ[0]);
  $('costmap-zmax').value = String(state.costmapZ[1]);
}
$('mode').value = state.mode;

// --- Render loop: draws only when something changed (an idle viewer costs no CPU) ---

let frames = 0;
const frameTimes = [];  // epoch ms of the latest frames (for the browser test's latencies)
cells.onChange = () => requestRender();
cells.onError = (error) => {
  if (error.kind === 'http' || error.kind === 'missing') setNote('cells', `Cells: ${error.message}`);
};

function statusLine() {
  const s = cells.stats();
  const grid = state.mode === '2d' && costmapInfo ? `costmap ${costmapInfo.width}×${costmapInfo.height} at ${costmapInfo.resolution_m} m · ` : '';
  const hidden = state.mode === '2d' && !$('cells-in-2d').checked;
  $('status').textContent = `${grid}${s.total.toLocaleString()} cells ${hidden ? 'loaded (hidden)' : 'drawn'} (static ${s.drawn.static.toLocaleString()}, movable ${s.drawn.movable.toLocaleString()}, moving ${s.drawn.moving.toLocaleString()}) · ${s.tiles.length} tiles · map version ${s.latestVersion}${s.pending ? ` · loading ${s.pending}` : ''}`;
}

let nextRenderAt = 0;
const kSoftwareFrameMs = 400;
const kSoftwareLoadingFrameMs = 3000;
const kSoftwareBatchMs = 250;
let frameRequested = false;

// Draws one frame when something changed; an idle viewer asks for no frames at all.
function requestRender() {
  needsRender = true;
  if (frameRequested) return;
  frameRequested = true;
  // Software GL: changes that come together (a pose, then the tiles it moved) share a frame.
  const wait = Math.max(softwareGl ? kSoftwareBatchMs : 0, nextRenderAt - performance.now());
  setTimeout(() => requestAnimationFrame(drawFrame), wait);
}

let lastFrameAt = 0;
let loadingSince = 0;  // start of the current burst of tile fetches (software GL pacing)
function drawFrame() {
  frameRequested = false;
  if (!needsRender) return;
  // Software GL blocks the page while it draws: no frames while tiles are arriving (at most
  // one every kSoftwareLoadingFrameMs), so that they arrive quickly, then one with all of them.
  if (softwareGl && cells.fetchesInFlight > 0) {
    if (!loadingSince) loadingSince = performance.now();
    if (performance.now() - Math.max(loadingSince, lastFrameAt) < kSoftwareLoadingFrameMs) {
      needsRender = false;
      setTimeout(requestRender, 100);
      return;
    }
  } else {
    loadingSince = 0;
  }
  needsRender = false;
  roads.setZ(cells.groundZ() - 0.1);
  const begin = performance.now();
  renderer.render(scene, camera);
  const took = performance.now() - begin;
  // A frame that took T ms is followed by at least T ms without one; software GL draws on the
  // CPU the page also needs, so it gets at most a few frames a second.
  nextRenderAt = performance.now() + Math.max(took > 8 ? took : 0, softwareGl ? kSoftwareFrameMs : 0);
  frames += 1;
  lastFrameAt = performance.now();
  frameTimes.push(Date.now());
  if (frameTimes.length > 64) frameTimes.shift();
}
setInterval(statusLine, 500);

// Periodic re-evaluation: retries after errors and lod changes that need no camera move.
setInterval(() => {
  if (mapInfo) cells.update(camera);
}, 1000);

resize();
start();

// --- Hooks for the browser test and for scripting (read-only views of the state) ---

window.__viewer = {
  stats: () => ({
    ...cells.stats(),
    mode: state.mode,
    colorMode: cells.colorMode,
    changeEvents,
    lastChangeAt,
    started,
    frames,
    frameTimes: [...frameTimes],
    robots: robots.summary(),
    route: { ...routeState },
    roads: roads.featureCount,
    costmap: costmapInfo,
    notes: [...notes.values()],
    message: $('message').hidden ? '' : $('message').textContent,
    requests: api.requests,
  }),
  // Page (CSS pixel) coordinates of a map-frame point, for clicks.
  project: (x, y, z) => {
    const v = new THREE.Vector3(x, y, z ?? cells.groundZ()).project(camera);
    const rect = canvas.getBoundingClientRect();
    return { x: rect.left + ((v.x + 1) / 2) * rect.width, y: rect.top + ((1 - v.y) / 2) * rect.height };
  },
  groundZ: () => cells.groundZ(),
  // The 3D camera's position and target [m], as in the URL's `cam`.
  camera: () => [perspective.position.x, perspective.position.y, perspective.position.z,
    controls.target.x, controls.target.y, controls.target.z],
  render: () => {
    renderer.render(scene, camera);
  },
};
