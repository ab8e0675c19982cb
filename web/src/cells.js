// Cells of a map as instanced boxes, loaded by tile and level of detail as the camera moves.
//
// Tiles form a quadtree over the map's XY plane: a tile of level L is kTileCells x kTileCells
// cells of lod L (2^L map cells per axis merged by the server), so its edge is
// kTileCells * voxel * 2^L (25.6 m at level 0 with 0.2 m cells, 819 m at level 5). Tiles in the
// view frustum are split while their distance asks for a finer lod; the leaves are fetched from
// the region API in the packed binary format (common/packed_cells.h, 32 bytes per cell) and
// each is drawn as one InstancedMesh: no object per cell, instance matrices and colours
// written straight into typed arrays. A leaf not loaded yet is covered by the loaded tiles it
// overlaps (its old parent or children) until it arrives; tiles out of view are hidden and kept
// as a cache up to a cell budget.
//
// Live updates: the first changed block of a new map version (from the change stream) marks
// every loaded tile within reach of that scan dirty; dirty leaves are fetched again (nearest
// first) and their mesh is replaced when the answer arrives, so what is drawn is always one
// region answer per tile.

import * as THREE from 'three';

export const kTileCells = 128;      // cells per tile edge at lod 0 (a multiple of 2^kMaxLod)
export const kBlockCells = 8;       // cells per block edge (the server's block_size_cells)
export const kMaxLod = 5;
const kFloatsPerCell = 8;           // 32 bytes
const kMaxConcurrentFetches = 4;
const kCellBudget = 4_000_000;      // cells kept in memory over all tiles (visible or cached)
const kMaxTilesConsidered = 600;   // quadtree nodes visited per view update
const kZRangeM = [-60, 80];         // height of every tile's box (the server clamps to the map)

export const Types = ['static', 'movable', 'moving'];
export const TypeColors = { static: '#8fa3b8', movable: '#f29f1b', moving: '#e8333d' };

const kLittleEndianHost = new Uint8Array(new Uint16Array([1]).buffer)[0] === 1;

// Floats and the uint32 last_break_scan of packed cells, in host order.
export function decodePackedCells(buffer) {
  const count = Math.floor(buffer.byteLength / 32);
  if (kLittleEndianHost) {
    return { count, f32: new Float32Array(buffer, 0, count * kFloatsPerCell), u32: new Uint32Array(buffer, 0, count * kFloatsPerCell) };
  }
  const view = new DataView(buffer);
  const f32 = new Float32Array(count * kFloatsPerCell);
  const u32 = new Uint32Array(f32.buffer);
  for (let i = 0; i < count * kFloatsPerCell; ++i) {
    if (i % kFloatsPerCell === 7) u32[i] = view.getUint32(i * 4, true);
    else f32[i] = view.getFloat32(i * 4, true);
  }
  return { count, f32, u32 };
}

// The server's DynamicProbabilities::MostLikely (0 static, 1 movable, 2 moving), same ties.
export function mostLikely(pStatic, pMovable, pMoving) {
  if (pMoving > pStatic && pMoving > pMovable) return 2;
  if (pMovable > pStatic) return 1;
  return 0;
}

const typeRgb = Types.map((t) => new THREE.Color(TypeColors[t]));

// A perceptual-ish ramp (dark blue -> teal -> yellow) for t in [0, 1].
const rampStops = [[0.16, 0.11, 0.42], [0.13, 0.44, 0.56], [0.2, 0.72, 0.47], [0.99, 0.91, 0.15]];
export function ramp(t, out) {
  const x = Math.min(1, Math.max(0, t)) * (rampStops.length - 1);
  const i = Math.min(rampStops.length - 2, Math.floor(x));
  const f = x - i;
  const a = rampStops[i], b = rampStops[i + 1];
  out[0] = a[0] + (b[0] - a[0]) * f;
  out[1] = a[1] + (b[1] - a[1]) * f;
  out[2] = a[2] + (b[2] - a[2]) * f;
  return out;
}
export const kBreakAgeMaxScans = 1000;  // the break-age ramp's far end (log scale)

class Tile {
  constructor(level, tx, ty) {
    this.level = level;       // = the lod it is fetched at
    this.tx = tx;
    this.ty = ty;
    this.key = `${level}/${tx},${ty}`;
    this.version = -1;        // map version of the region answer drawn
    this.dirtyVersion = -1;   // a change at this version is not drawn yet
    this.cells = null;        // {count, f32, u32}
    this.types = null;        // Uint8Array, most likely type per drawn cell
    this.counts = [0, 0, 0];
    this.mesh = null;
    this.leaf = false;        // one of the tiles the current view wants
    this.shown = false;       // drawn now (a loaded leaf, or a stand-in for unloaded ones)
    this.distance = 0;
    this.fetch = null;        // {controller, filterKey}
    this.lastSeen = 0;
    this.zMin = Infinity;
    this.zMax = -Infinity;
    this.truncated = false;
    this.filterKey = '';
    this.retryAt = 0;
  }
}

export class CellLayer {
  constructor(scene, api) {
    this.scene = scene;
    this.api = api;
    this.group = new THREE.Group();
    this.group.name = 'cells';
    scene.add(this.group);
    // Unlit boxes with a fixed shade per face (top light, sides darker), multiplied by the
    // instance colour: reads as 3D without any per-pixel lighting, which keeps a million
    // cells cheap to draw (and software GL usable).
    this.geometry = new THREE.BoxGeometry(1, 1, 1);
    const faceShades = [0.78, 0.78, 0.66, 0.66, 1.0, 0.5];  // +x, -x, +y, -y, +z, -z (4 vertices each)
    const shade = new Float32Array(24 * 3);
    for (let v = 0; v < 24; ++v) shade.fill(faceShades[Math.floor(v / 4)], v * 3, v * 3 + 3);
    this.geometry.setAttribute('color', new THREE.BufferAttribute(shade, 3));
    this.material = new THREE.MeshBasicMaterial({ color: 0xffffff, vertexColors: true });
    this.tiles = new Map();
    this.mapId = '';
    this.voxelM = 0.2;
    this.maxRangeM = 80;
    this.filter = { types: [...Types], minReflectance: 0.5 };
    this.colorMode = 'type';
    this.lodDistanceM = 45;   // lod 0 within this distance, +1 per doubling
    this.forcedLod = null;    // a fixed lod for every tile (URL `lod=`), null = by distance
    this.latestVersion = 0;   // newest map version seen (answers and change events)
    this.fetchesInFlight = 0;
    this.fetchCount = 0;
    this.errors = 0;
    this.onChange = () => {};
    this.onError = () => {};
    this.frustum = new THREE.Frustum();
    this.projView = new THREE.Matrix4();
    this.box = new THREE.Box3();
    this.lastCamera = null;
    this.zMin = Infinity;     // height range of everything loaded (for the frustum tests)
    this.zMax = -Infinity;
  }

  // Edge of a level-0 tile [m].
  get tileEdgeM() {
    return this.voxelM * kTileCells;
  }

  filterKey() {
    return `${this.filter.types.join(',')}|${this.filter.minReflectance}`;
  }

  setMap(info) {
    this.clear();
    this.zMin = Infinity;
    this.zMax = -Infinity;
    this.mapId = info.map_id;
    this.voxelM = info.voxel_size_m || 0.2;
    this.maxRangeM = info.max_range_m || 80;
    this.latestVersion = info.map_version || 0;
  }

  clear() {
    for (const tile of this.tiles.values()) this.dropTile(tile);
    this.tiles.clear();
  }

  dropTile(tile) {
    if (tile.fetch) tile.fetch.controller.abort();
    if (tile.mesh) {
      this.group.remove(tile.mesh);
      tile.mesh.dispose();
      tile.mesh = null;
    }
  }

  setFilter(filter) {
    this.filter = { types: [...filter.types], minReflectance: filter.minReflectance };
    // Every tile is fetched again with the new filter (the server applies it per cell): its
    // filterKey no longer matches.
    if (this.lastCamera) this.update(this.lastCamera);
  }

  setColorMode(mode) {
    this.colorMode = mode;
    for (const tile of this.tiles.values()) if (tile.mesh) this.writeColors(tile);
    this.onChange();
  }

  tileEdge(level) {
    return this.tileEdgeM * 2 ** level;
  }

  tileBox(tile) {
    const edge = this.tileEdge(tile.level);
    return [tile.tx * edge, tile.ty * edge, kZRangeM[0], (tile.tx + 1) * edge, (tile.ty + 1) * edge, kZRangeM[1]];
  }

  // --- Live changes ---

  // A block (block coordinates: 8 cells per axis) changed at map version `version`: the scan
  // of that version touched only cells within max range of its sensor, which lies within max
  // range of this block, so every loaded tile near enough is fetched again. `everywhere`: the
  // change stream skipped versions whose places are unknown; every tile is fetched again.
  scanChanged(bx, by, version, everywhere = false) {
    const blockEdge = this.voxelM * kBlockCells;
    const x = (bx + 0.5) * blockEdge, y = (by + 0.5) * blockEdge;
    if (version > this.latestVersion) this.latestVersion = version;
    const reach = everywhere ? Infinity : 2 * this.maxRangeM;
    for (const tile of this.tiles.values()) {
      if (tile.version >= version) continue;
      const edge = this.tileEdge(tile.level);
      const dx = Math.max(tile.tx * edge - x, 0, x - (tile.tx + 1) * edge);
      const dy = Math.max(tile.ty * edge - y, 0, y - (tile.ty + 1) * edge);
      if (Math.hypot(dx, dy) <= reach) tile.dirtyVersion = Math.max(tile.dirtyVersion, version);
    }
    this.schedule();
  }

  // --- View-driven loading ---

  desiredLod(distance) {
    if (this.forcedLod !== null) return this.forcedLod;
    const lod = Math.floor(Math.log2(Math.max(1, distance / this.lodDistanceM)) + 1e-9);
    return Math.max(0, Math.min(kMaxLod, lod));
  }

  // In the top-down view the lod follows the size of a screen pixel in metres.
  desiredLodOrtho(camera) {
    if (this.forcedLod !== null) return this.forcedLod;
    const metresPerPixel = (camera.right - camera.left) / camera.zoom / Math.max(1, window.innerWidth);
    const lod = Math.floor(Math.log2(Math.max(1, metresPerPixel / this.voxelM)));
    return Math.max(0, Math.min(kMaxLod, lod));
  }

  // Decides which tiles the view wants (the quadtree's leaves in the frustum), and starts the
  // fetches that are needed.
  update(camera) {
    if (!this.mapId) return;
    this.lastCamera = camera;
    camera.updateMatrixWorld();
    this.projView.multiplyMatrices(camera.projectionMatrix, camera.matrixWorldInverse);
    this.frustum.setFromProjectionMatrix(this.projView);
    const position = camera.position;
    const target = camera.userData.target || new THREE.Vector3();
    const ortho = camera.isOrthographicCamera;
    const orthoLod = ortho ? this.desiredLodOrtho(camera) : 0;
    // Nothing beyond a few times the viewing distance (the horizon of a tilted view).
    const maxDistance = ortho ? Infinity : Math.max(150, 3 * position.distanceTo(target));
    const zMin = Number.isFinite(this.zMin) ? this.zMin : -3, zMax = Number.isFinite(this.zMax) ? this.zMax : 6;
    const now = performance.now();
    const leaves = new Set();
    let visited = 0;
    const visit = (level, tx, ty) => {
      visited += 1;
      const edge = this.tileEdge(level);
      this.box.min.set(tx * edge, ty * edge, zMin);
      this.box.max.set((tx + 1) * edge, (ty + 1) * edge, zMax);
      if (!this.frustum.intersectsBox(this.box)) return;
      // Distance to the nearest point of the tile, so the tile under the camera is finest.
      const distance = ortho ? 0 : this.box.distanceToPoint(position);
      if (distance > maxDistance) return;
      const want = ortho ? orthoLod : this.desiredLod(distance);
      if (want < level && visited < kMaxTilesConsidered) {
        for (let j = 0; j < 2; ++j) for (let i = 0; i < 2; ++i) visit(level - 1, 2 * tx + i, 2 * ty + j);
        return;
      }
      const key = `${level}/${tx},${ty}`;
      let tile = this.tiles.get(key);
      if (!tile) {
        tile = new Tile(level, tx, ty);
        this.tiles.set(key, tile);
      }
      tile.distance = distance;
      tile.lastSeen = now;
      leaves.add(tile);
    };
    // Roots: the top level's tiles around the point under the view's centre.
    const rootEdge = this.tileEdge(kMaxLod);
    const spanM = ortho
      ? Math.max(camera.right - camera.left, camera.top - camera.bottom) / camera.zoom
      : Math.min(maxDistance, 6000);
    const r = Math.min(3, Math.ceil(spanM / rootEdge));
    const cx = Math.floor(target.x / rootEdge), cy = Math.floor(target.y / rootEdge);
    for (let ty = cy - r; ty <= cy + r; ++ty) for (let tx = cx - r; tx <= cx + r; ++tx) visit(kMaxLod, tx, ty);
    for (const tile of this.tiles.values()) tile.leaf = leaves.has(tile);
    this.updateShown();
    this.evict();
    this.schedule();
  }

  // Loaded leaves are drawn; a leaf not loaded yet is stood in for by the loaded tiles that
  // overlap it (the parent or children of an earlier view), so that moving never opens holes.
  updateShown() {
    const missing = [...this.tiles.values()].filter((t) => t.leaf && !t.cells);
    for (const tile of this.tiles.values()) {
      let shown = tile.leaf && tile.cells !== null;
      if (!tile.leaf && tile.cells && missing.length > 0) {
        shown = missing.some((m) => this.overlaps(tile, m));
      }
      tile.shown = shown;
      if (tile.mesh) tile.mesh.visible = shown;
    }
  }

  overlaps(a, b) {
    const ea = this.tileEdge(a.level), eb = this.tileEdge(b.level);
    return a.tx * ea < (b.tx + 1) * eb && b.tx * eb < (a.tx + 1) * ea &&
      a.ty * ea < (b.ty + 1) * eb && b.ty * eb < (a.ty + 1) * ea;
  }

  needsFetch(tile) {
    if (!tile.leaf || tile.fetch) return false;
    if (tile.retryAt && performance.now() < tile.retryAt) return false;
    if (!tile.cells) return true;
    if (tile.filterKey !== this.filterKey()) return true;
    return tile.dirtyVersion > tile.version;
  }

  schedule() {
    if (this.scheduled) return;
    this.scheduled = true;
    queueMicrotask(() => {
      this.scheduled = false;
      this.startFetches();
    });
  }

  startFetches() {
    const candidates = [];
    for (const tile of this.tiles.values()) {
      if (tile.fetch && (!tile.leaf || tile.fetch.filterKey !== this.filterKey())) tile.fetch.controller.abort();
      if (this.needsFetch(tile)) candidates.push(tile);
    }
    // Tiles with nothing drawn yet first, nearest first.
    candidates.sort((a, b) => (a.cells ? 1 : 0) - (b.cells ? 1 : 0) || a.distance - b.distance);
    for (const tile of candidates) {
      if (this.fetchesInFlight >= kMaxConcurrentFetches) break;
      this.fetchTile(tile);
    }
  }

  async fetchTile(tile) {
    const filterKey = this.filterKey();
    const controller = new AbortController();
    const mapId = this.mapId;
    tile.fetch = { controller, filterKey };
    this.fetchesInFlight += 1;
    this.fetchCount += 1;
    // Cell centres never lie on tile edges (they are at odd multiples of half a cell), so
    // neighbouring tiles never share a cell although the server's box is closed.
    try {
      const answer = await this.api.region(mapId, this.tileBox(tile), {
        lod: tile.level,
        minReflectance: this.filter.minReflectance,
        types: this.filter.types,
        signal: controller.signal,
      });
      if (mapId !== this.mapId || this.tiles.get(tile.key) !== tile) return;
      tile.cells = decodePackedCells(answer.buffer);
      tile.version = answer.mapVersion;
      tile.filterKey = filterKey;
      tile.truncated = answer.truncated;
      tile.cellSizeM = answer.cellSizeM || this.voxelM * 2 ** tile.level;
      tile.retryAt = 0;
      if (answer.mapVersion > this.latestVersion) this.latestVersion = answer.mapVersion;
      this.buildMesh(tile);
      tile.updatedAt = Date.now();
      this.updateShown();
    } catch (error) {
      if (error && error.name === 'AbortError') return;
      this.errors += 1;
      this.onError(error);
      // Try again on a later update, not in a tight loop.
      tile.retryAt = performance.now() + 2000;
    } finally {
      if (tile.fetch && tile.fetch.controller === controller) tile.fetch = null;
      this.fetchesInFlight -= 1;
      this.onChange();
      this.schedule();
    }
  }

  buildMesh(tile) {
    const { count, f32 } = tile.cells;
    let mesh = tile.mesh;
    if (!mesh || mesh.instanceMatrix.count < count) {
      if (mesh) {
        this.group.remove(mesh);
        mesh.dispose();
      }
      const capacity = Math.max(64, Math.ceil(count * 1.25));
      mesh = new THREE.InstancedMesh(this.geometry, this.material, capacity);
      mesh.instanceMatrix.setUsage(THREE.DynamicDrawUsage);
      mesh.instanceColor = new THREE.InstancedBufferAttribute(new Float32Array(capacity * 3), 3);
      mesh.instanceColor.setUsage(THREE.DynamicDrawUsage);
      mesh.name = `tile ${tile.key}`;
      mesh.matrixAutoUpdate = false;
      this.group.add(mesh);
      tile.mesh = mesh;
    }
    const m = mesh.instanceMatrix.array;
    const size = tile.cellSizeM * 0.94;
    const types = new Uint8Array(count);
    const counts = [0, 0, 0];
    let zMin = Infinity, zMax = -Infinity;
    for (let i = 0; i < count; ++i) {
      const o = i * kFloatsPerCell, k = i * 16;
      const z = f32[o + 2];
      m[k] = size; m[k + 1] = 0; m[k + 2] = 0; m[k + 3] = 0;
      m[k + 4] = 0; m[k + 5] = size; m[k + 6] = 0; m[k + 7] = 0;
      m[k + 8] = 0; m[k + 9] = 0; m[k + 10] = size; m[k + 11] = 0;
      m[k + 12] = f32[o]; m[k + 13] = f32[o + 1]; m[k + 14] = z; m[k + 15] = 1;
      if (z < zMin) zMin = z;
      if (z > zMax) zMax = z;
      const type = mostLikely(f32[o + 4], f32[o + 5], f32[o + 6]);
      types[i] = type;
      counts[type] += 1;
    }
    mesh.count = count;
    mesh.instanceMatrix.needsUpdate = true;
    mesh.instanceMatrix.clearUpdateRanges();
    tile.types = types;
    tile.counts = counts;
    if (count > 0) {
      tile.zMin = zMin - tile.cellSizeM / 2;
      tile.zMax = zMax + tile.cellSizeM / 2;
      this.zMin = Math.min(this.zMin, tile.zMin);
      this.zMax = Math.max(this.zMax, tile.zMax);
    }
    // Bounds from the tile's box: cheaper than three.js walking a million instances.
    const edge = this.tileEdge(tile.level);
    const box = new THREE.Box3(new THREE.Vector3(tile.tx * edge, tile.ty * edge, Math.min(tile.zMin, 0)),
      new THREE.Vector3((tile.tx + 1) * edge, (tile.ty + 1) * edge, Math.max(tile.zMax, 0)));
    mesh.boundingBox = box;
    mesh.boundingSphere = box.getBoundingSphere(new THREE.Sphere());
    this.writeColors(tile);
  }

  writeColors(tile) {
    const { count, f32, u32 } = tile.cells;
    const c = tile.mesh.instanceColor.array;
    const rgb = [0, 0, 0];
    const now = this.latestVersion;
    const logMax = Math.log1p(kBreakAgeMaxScans);
    for (let i = 0; i < count; ++i) {
      const o = i * kFloatsPerCell, k = i * 3;
      if (this.colorMode === 'reflectance') {
        ramp(f32[o + 3], rgb);
      } else if (this.colorMode === 'break') {
        const lastBreak = u32[o + 7];
        if (lastBreak === 0) {
          rgb[0] = 0.45; rgb[1] = 0.45; rgb[2] = 0.5;
        } else {
          const age = Math.max(0, now - lastBreak);
          // Recent breaks bright (yellow), old ones dark blue.
          ramp(1 - Math.log1p(age) / logMax, rgb);
        }
      } else {
        const t = typeRgb[tile.types[i]];
        rgb[0] = t.r; rgb[1] = t.g; rgb[2] = t.b;
      }
      c[k] = rgb[0]; c[k + 1] = rgb[1]; c[k + 2] = rgb[2];
    }
    tile.mesh.instanceColor.needsUpdate = true;
    tile.mesh.instanceColor.clearUpdateRanges();
  }

  evict() {
    let total = 0;
    for (const tile of this.tiles.values()) total += tile.cells ? tile.cells.count : 0;
    // Forget never-loaded tiles the view does not want any more.
    for (const [key, tile] of this.tiles) {
      if (!tile.leaf && !tile.cells && !tile.fetch) this.tiles.delete(key);
    }
    if (total <= kCellBudget) return;
    const hidden = [...this.tiles.values()].filter((t) => !t.leaf && !t.shown).sort((a, b) => a.lastSeen - b.lastSeen);
    for (const tile of hidden) {
      if (total <= kCellBudget) break;
      total -= tile.cells ? tile.cells.count : 0;
      this.dropTile(tile);
      this.tiles.delete(tile.key);
    }
  }

  // --- What is drawn, for the status line and the browser test ---

  stats() {
    const counts = { static: 0, movable: 0, moving: 0 };
    const tiles = [];
    let pending = 0;
    let instances = 0;
    let standIns = 0;
    for (const tile of this.tiles.values()) {
      if (tile.leaf && (tile.fetch || this.needsFetch(tile) || !tile.cells)) pending += 1;
      if (!tile.shown || !tile.mesh || !tile.cells) continue;
      if (!tile.leaf) standIns += 1;
      instances += tile.mesh.visible ? tile.mesh.count : 0;
      counts.static += tile.counts[0];
      counts.movable += tile.counts[1];
      counts.moving += tile.counts[2];
      tiles.push({
        key: tile.key,
        lod: tile.level,
        version: tile.version,
        box: this.tileBox(tile),
        counts: { static: tile.counts[0], movable: tile.counts[1], moving: tile.counts[2] },
        truncated: tile.truncated,
        leaf: tile.leaf,
        updatedAt: tile.updatedAt,  // epoch ms of the answer drawn
      });
    }
    return {
      mapId: this.mapId,
      drawn: counts,
      total: counts.static + counts.movable + counts.moving,
      instances,
      tiles,
      pending,
      standIns,
      fetches: this.fetchCount,
      latestVersion: this.latestVersion,
      filter: { types: [...this.filter.types], minReflectance: this.filter.minReflectance },
      ready: pending === 0 && standIns === 0 && this.fetchesInFlight === 0,
    };
  }

  // The height of the ground under what is drawn: the most crowded 0.25 m layer of the lower
  // half of the cells (roads, the costmap and the route are drawn there).
  groundZ() {
    if (this.groundCache !== undefined && this.groundCacheAt === this.fetchCount) return this.groundCache;
    const bins = new Map();
    let zLow = Infinity, zHigh = -Infinity;
    for (const tile of this.tiles.values()) {
      if (!tile.shown || !tile.cells) continue;
      const { count, f32 } = tile.cells;
      const step = Math.max(1, Math.floor(count / 4000));
      for (let i = 0; i < count; i += step) {
        const z = f32[i * kFloatsPerCell + 2];
        const bin = Math.floor(z / 0.25);
        bins.set(bin, (bins.get(bin) || 0) + 1);
        zLow = Math.min(zLow, z);
        zHigh = Math.max(zHigh, z);
      }
    }
    let best = null, bestCount = 0;
    const middle = (zLow + zHigh) / 2;
    for (const [bin, n] of bins) {
      if (bin * 0.25 <= middle && n > bestCount) {
        best = bin;
        bestCount = n;
      }
    }
    this.groundCache = best === null ? 0 : best * 0.25;
    this.groundCacheAt = this.fetchCount;
    return this.groundCache;
  }
}
