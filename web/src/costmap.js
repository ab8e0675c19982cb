// The planners' 2D costmap (GET /maps/{id}/costmap) as a texture on the ground, for the
// top-down mode. Occupancy is in percent (255: unknown); dominant_type 0 none, 1 static,
// 2 movable, 3 moving.

import * as THREE from 'three';
import { TypeColors } from './cells.js';

const kMaxGridCells = 1024;  // per axis: the resolution follows the view's size

const typeRgb = [null, TypeColors.static, TypeColors.movable, TypeColors.moving].map((c) => (c ? new THREE.Color(c) : null));

export class CostmapLayer {
  constructor(scene, api) {
    this.api = api;
    this.mesh = new THREE.Mesh(new THREE.PlaneGeometry(1, 1),
      new THREE.MeshBasicMaterial({ transparent: true, depthWrite: false, side: THREE.DoubleSide }));
    this.mesh.name = 'costmap';
    this.mesh.visible = false;
    this.mesh.renderOrder = -2;
    scene.add(this.mesh);
    this.texture = null;
    this.controller = null;
    this.last = null;  // {width, height, resolution_m, occupied, unknown, mapVersion}
  }

  setVisible(visible) {
    this.mesh.visible = visible && this.texture !== null;
    this.wanted = visible;
  }

  // Fetches the costmap of `rect` [minx, miny, maxx, maxy] for the height band `zBand`.
  async load(mapId, rect, zBand, voxelM, groundZ) {
    if (this.controller) this.controller.abort();
    const controller = new AbortController();
    this.controller = controller;
    const span = Math.max(rect[2] - rect[0], rect[3] - rect[1]);
    const resolution = Math.max(voxelM, Math.ceil(span / kMaxGridCells / voxelM) * voxelM);
    // Snap the rectangle to the resolution so that repeated loads line up.
    const r = [
      Math.floor(rect[0] / resolution) * resolution, Math.floor(rect[1] / resolution) * resolution,
      Math.ceil(rect[2] / resolution) * resolution, Math.ceil(rect[3] / resolution) * resolution,
    ];
    const answer = await this.api.costmap(mapId, r, zBand, resolution, controller.signal);
    if (controller !== this.controller) return null;
    this.controller = null;
    const { width, height } = answer;
    const pixels = new Uint8Array(width * height * 4);
    let occupied = 0, unknown = 0;
    for (let i = 0; i < width * height; ++i) {
      const occupancy = answer.occupancy[i];
      const type = answer.dominant_type[i];
      const k = i * 4;
      if (occupancy === 255) {
        unknown += 1;
        pixels[k + 3] = 0;
        continue;
      }
      const p = Math.min(100, occupancy) / 100;
      if (p >= 0.5) occupied += 1;
      const tint = typeRgb[type] || new THREE.Color(0x303840);
      // Free space light, occupied space dark in its dominant type's colour.
      pixels[k] = Math.round(255 * (0.965 * (1 - p) + tint.r * 0.85 * p));
      pixels[k + 1] = Math.round(255 * (0.973 * (1 - p) + tint.g * 0.85 * p));
      pixels[k + 2] = Math.round(255 * (0.98 * (1 - p) + tint.b * 0.85 * p));
      pixels[k + 3] = 255;
    }
    if (this.texture) this.texture.dispose();
    this.texture = new THREE.DataTexture(pixels, width, height, THREE.RGBAFormat);
    this.texture.magFilter = THREE.NearestFilter;
    this.texture.minFilter = THREE.LinearFilter;
    this.texture.needsUpdate = true;
    this.mesh.material.map = this.texture;
    this.mesh.material.needsUpdate = true;
    const res = answer.resolution_m;
    const [ox, oy] = answer.origin_m;
    this.mesh.scale.set(width * res, height * res, 1);
    this.mesh.position.set(ox + (width * res) / 2, oy + (height * res) / 2, groundZ - 0.05);
    this.mesh.visible = this.wanted !== false;
    this.last = { width, height, resolution_m: res, occupied, unknown, mapVersion: answer.map_version };
    return this.last;
  }
}
