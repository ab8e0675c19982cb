// Cells of a map as instanced boxes, loaded by tile and level of detail as the camera moves.
//
// The map's XY plane is cut into square tiles of kTileCells x kTileCells cells (25.6 m at
// 0.2 m). Each tile in the view frustum is fetched from the region API in the packed binary
// format (client/packed_cells.h: 32 bytes per cell) at a level of detail chosen by its
// distance from the camera (lod L merges 2^L cells per axis), and drawn as one InstancedMesh:
// no object per cell, instance matrices and colours written straight into typed arrays.
// Tiles outside the view are hidden and kept as a cache up to a cell budget.
//
// Live updates: a block change (from the change stream) marks the tile holding the block dirty,
// and on the first change of a new map version every loaded tile within reach of that scan is
// marked too; dirty tiles are fetched again (visible ones first) and their mesh is replaced
// when the answer arrives, so what is drawn is always one region answer per tile.

import * as THREE from 'three';

export const kTileCells = 128;      // cells per tile edge at lod 0 (a multiple of 2^kMaxLod)
export const kBlockCells = 8;       // cells per block edge (the server's block_size_cells)
export const kMaxLod = 5;
const kFloatsPerCell = 8;           // 32 bytes
const kMaxConcurrentFetches = 4;
const kCellBudget = 4_000_000;      // cells kept in memory over all tiles (visible or cached)
const kMaxTilesConsidered = 900;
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
  constructor(tx, ty) {
    this.tx = tx;
    this.ty = ty;
    this.key = `${tx},${ty}`;
    this.lod = -1;            // lod of what is drawn (-1: nothing yet)
    this.version = -1;        // map version of the region answer drawn
    this.dirtyVersion = -1;   // a change at this version is not drawn yet
    this.cells = null;        // {count, f32, u32}
    this.types = null;        // Uint8Array, most likely type per drawn cell
    this.counts = [0, 0, 0];
    this.mesh = null;
    this.inView = false;
    this.wantLod = 0;
    this.distance = 0;
    this.fetch = null;        // {lod, controller, dirty}
    this.lastSeen = 0;
    this.zMin = -3;
    this.zMax = 6;
    this.truncated = false;
    this.filterKey = '';
  }
}

export class CellLayer {
  constructor(scene, api) {
    this.scene = scene;
    this.api = api;
    this.group = new THREE.Group();
    this.group.name = 'cells';
    scene.add(this.group);
    this.geometry = new THREE.BoxGeometry(1, 1, 1);
    this.material = new THREE.MeshLambertMaterial({ color: 0xffffff });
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
    this.frameCounter = 0;
  }

  get tileEdgeM() {
    return this.voxelM * kTileCells;
  }

  filterKey() {
    return `${this.filter.types.join(',')}|${this.filter.minReflectance}`;
  }

  setMap(info) {
    this.clear();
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
    // Every tile is fetched again with the new filter (the server applies it per cell).
    for (const tile of this.tiles.values()) tile.dirtyVersion = Math.max(tile.dirtyVersion, tile.version + 1);
    if (this.lastCamera) this.update(this.lastCamera);
  }

  setColorMode(mode) {
    this.colorMode = mode;
    for (const tile of this.tiles.values()) if (tile.mesh) this.writeColors(tile);
    this.onChange();
  }

  // --- Live changes ---

  // A block (block coordinates: 8 cells per axis) changed at map version `version`.
  blockChanged(bx, by, bz, version) {
    const blocksPerTile = kTileCells / kBlockCells;
    const tx = Math.floor(bx / blocksPerTile), ty = Math.floor(by / blocksPerTile);
    if (version > this.latestVersion) {
      // A new scan: everything it touched lies within max range of its sensor, which lies
      // within max range of this block.
      this.latestVersion = version;
      const reach = Math.ceil((2 * this.maxRangeM) / this.tileEdgeM) + 1;
      for (const tile of this.tiles.values()) {
        if (Math.abs(tile.tx - tx) <= reach && Math.abs(tile.ty - ty) <= reach && tile.version < version) {
          tile.dirtyVersion = Math.max(tile.dirtyVersion, version);
        }
      }
    }
    const tile = this.tiles.get(`${tx},${ty}`);
    if (tile && tile.version < version) tile.dirtyVersion = Math.max(tile.dirtyVersion, version);
    this.schedule();
  }

  // --- View-driven loading ---

  desiredLod(distance) {
    if (this.forcedLod !== null) return this.forcedLod;
    const lod = Math.floor(Math.log2(Math.max(1, distance / this.lodDistanceM)) + 1e-9);
    return Math.max(0, Math.min(kMaxLod, lod));
  }

  // Decides which tiles are in view and at which lod, and starts the fetches that are needed.
  update(camera) {
    if (!this.mapId) return;
    this.lastCamera = camera;
    this.frameCounter += 1;
    camera.updateMatrixWorld();
    this.projView.multiplyMatrices(camera.projectionMatrix, camera.matrixWorldInverse);
    this.frustum.setFromProjectionMatrix(this.projView);
    const edge = this.tileEdgeM;
    // Tiles around the point under the view's centre, out to a radius that grows with height.
    const position = camera.position;
    const target = camera.userData.target || new THREE.Vector3();
    const spanM = camera.isOrthographicCamera
      ? Math.max(camera.right - camera.left, camera.top - camera.bottom) / camera.zoom
      : Math.max(200, position.distanceTo(target) * 4);
    let radius = Math.ceil(Math.min(spanM, 3000) / edge);
    while ((2 * radius + 1) ** 2 > kMaxTilesConsidered) radius -= 1;
    const cx = Math.floor(target.x / edge), cy = Math.floor(target.y / edge);
    const now = performance.now();
    const seen = new Set();
    for (let ty = cy - radius; ty <= cy + radius; ++ty) {
      for (let tx = cx - radius; tx <= cx + radius; ++tx) {
        const key = `${tx},${ty}`;
        let tile = this.tiles.get(key);
        const zMin = tile ? tile.zMin : -3, zMax = tile ? tile.zMax : 6;
        this.box.min.set(tx * edge, ty * edge, zMin);
        this.box.max.set((tx + 1) * edge, (ty + 1) * edge, zMax);
        if (!this.frustum.intersectsBox(this.box)) continue;
        if (!tile) {
          tile = new Tile(tx, ty);
          this.tiles.set(key, tile);
        }
        seen.add(key);
        // Distance to the nearest point of the tile, so the tile under the camera is lod 0.
        tile.distance = camera.isOrthographicCamera
          ? (edge * (camera.right - camera.left)) / camera.zoom / 600
          : this.box.distanceToPoint(position);
        tile.wantLod = camera.isOrthographicCamera
          ? this.desiredLodOrtho(camera)
          : this.desiredLod(tile.distance);
        tile.inView = true;
        tile.lastSeen = now;
      }
    }
    for (const tile of this.tiles.values()) {
      if (!seen.has(tile.key)) tile.inView = false;
      if (tile.mesh) tile.mesh.visible = tile.inView;
    }
    this.evict();
    this.schedule();
  }

  // In the top-down view the lod follows the size of a screen pixel in metres.
  desiredLodOrtho(camera) {
    if (this.forcedLod !== null) return this.forcedLod;
    const metresPerPixel = (camera.right - camera.left) / camera.zoom / Math.max(1, window.innerWidth);
    const lod = Math.floor(Math.log2(Math.max(1, metresPerPixel / this.voxelM)));
    return Math.max(0, Math.min(kMaxLod, lod));
  }

  needsFetch(tile) {
    if (tile.fetch) return false;
    if (tile.retryAt && performance.now() < tile.retryAt) return false;
    if (tile.lod !== tile.wantLod) return true;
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
      if (!tile.inView) continue;
      if (tile.fetch && (tile.fetch.lod !== tile.wantLod || tile.fetch.filterKey !== this.filterKey())) {
        tile.fetch.controller.abort();
      }
      if (this.needsFetch(tile)) candidates.push(tile);
    }
    // Tiles with nothing drawn yet first, nearest first.
    candidates.sort((a, b) => {
      const ea = a.lod < 0 ? 0 : 1, eb = b.lod < 0 ? 0 : 1;
      return ea - eb || a.distance - b.distance;
    });
    for (const tile of candidates) {
      if (this.fetchesInFlight >= kMaxConcurrentFetches) break;
      this.fetchTile(tile);
    }
  }

  async fetchTile(tile) {
    const edge = this.tileEdgeM;
    const lod = tile.wantLod;
    const filterKey = this.filterKey();
    const controller = new AbortController();
    const mapId = this.mapId;
    tile.fetch = { lod, controller, filterKey };
    this.fetchesInFlight += 1;
    this.fetchCount += 1;
    // Half-open in effect: cell centres never lie on tile edges (they are at odd multiples of
    // half a cell), so neighbouring tiles never share a cell.
    const box = [tile.tx * edge, tile.ty * edge, kZRangeM[0], (tile.tx + 1) * edge, (tile.ty + 1) * edge, kZRangeM[1]];
    try {
      const answer = await this.api.region(mapId, box, {
        lod,
        minReflectance: this.filter.minReflectance,
        types: this.filter.types,
        signal: controller.signal,
      });
      if (mapId !== this.mapId || this.tiles.get(tile.key) !== tile) return;
      tile.cells = decodePackedCells(answer.buffer);
      tile.lod = lod;
      tile.version = answer.mapVersion;
      tile.filterKey = filterKey;
      tile.truncated = answer.truncated;
      tile.cellSizeM = answer.cellSizeM || this.voxelM * 2 ** lod;
      if (answer.mapVersion > this.latestVersion) this.latestVersion = answer.mapVersion;
      this.buildMesh(tile);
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
      tile.zMin = zMin - tile.cellSizeM;
      tile.zMax = zMax + tile.cellSizeM;
    }
    // Bounds from the tile's box: cheaper than three.js walking a million instances.
    const edge = this.tileEdgeM;
    const box = new THREE.Box3(new THREE.Vector3(tile.tx * edge, tile.ty * edge, tile.zMin),
      new THREE.Vector3((tile.tx + 1) * edge, (tile.ty + 1) * edge, tile.zMax));
    mesh.boundingBox = box;
    mesh.boundingSphere = box.getBoundingSphere(new THREE.Sphere());
    mesh.visible = tile.inView;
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
    if (total <= kCellBudget) {
      // Forget never-loaded tiles that left the view.
      for (const [key, tile] of this.tiles) {
        if (!tile.inView && !tile.cells && !tile.fetch) this.tiles.delete(key);
      }
      return;
    }
    const hidden = [...this.tiles.values()].filter((t) => !t.inView).sort((a, b) => a.lastSeen - b.lastSeen);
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
    const edge = this.tileEdgeM;
    for (const tile of this.tiles.values()) {
      if (!tile.inView) continue;
      if (tile.fetch || this.needsFetch(tile)) pending += 1;
      if (!tile.mesh || !tile.cells) continue;
      counts.static += tile.counts[0];
      counts.movable += tile.counts[1];
      counts.moving += tile.counts[2];
      tiles.push({
        key: tile.key,
        lod: tile.lod,
        version: tile.version,
        box: [tile.tx * edge, tile.ty * edge, kZRangeM[0], (tile.tx + 1) * edge, (tile.ty + 1) * edge, kZRangeM[1]],
        counts: { static: tile.counts[0], movable: tile.counts[1], moving: tile.counts[2] },
        truncated: tile.truncated,
      });
    }
    return {
      mapId: this.mapId,
      drawn: counts,
      total: counts.static + counts.movable + counts.moving,
      tiles,
      pending,
      fetches: this.fetchCount,
      latestVersion: this.latestVersion,
      filter: { types: [...this.filter.types], minReflectance: this.filter.minReflectance },
      ready: pending === 0 && this.fetchesInFlight === 0,
    };
  }

  // Lowest z of what is drawn (roads and the route are drawn just under it).
  groundZ() {
    let z = Infinity;
    for (const tile of this.tiles.values()) if (tile.inView && tile.cells && tile.cells.count > 0) z = Math.min(z, tile.zMin);
    return Number.isFinite(z) ? z : 0;
  }
}
