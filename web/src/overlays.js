// What is drawn over and under the cells: the OSM road network, robots with their
// trajectories, and a planned route. All in the map frame (x east, y north, z up) [m].

import * as THREE from 'three';

// A flat ribbon of `widthM` along a polyline at height z: visible at any zoom, unlike GL lines
// (whose width browsers fix at one pixel).
export function ribbonGeometry(points, widthM, z) {
  const positions = [];
  const indices = [];
  for (let i = 0; i < points.length; ++i) {
    const prev = points[Math.max(0, i - 1)], next = points[Math.min(points.length - 1, i + 1)];
    let dx = next[0] - prev[0], dy = next[1] - prev[1];
    const length = Math.hypot(dx, dy) || 1;
    dx /= length;
    dy /= length;
    const nx = -dy * widthM / 2, ny = dx * widthM / 2;
    positions.push(points[i][0] + nx, points[i][1] + ny, z, points[i][0] - nx, points[i][1] - ny, z);
    if (i > 0) {
      const a = 2 * (i - 1);
      indices.push(a, a + 1, a + 2, a + 1, a + 3, a + 2);
    }
  }
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute('position', new THREE.Float32BufferAttribute(positions, 3));
  geometry.setIndex(indices);
  return geometry;
}

// --- OSM roads (GeoJSON LineStrings in the map frame) ---

export class RoadLayer {
  constructor(scene) {
    this.group = new THREE.Group();
    this.group.name = 'roads';
    this.group.renderOrder = -1;
    scene.add(this.group);
    this.featureCount = 0;
    this.materials = {
      vehicle: new THREE.MeshBasicMaterial({ color: 0x5a6472, side: THREE.DoubleSide, transparent: true, opacity: 0.85, depthWrite: false }),
      foot: new THREE.MeshBasicMaterial({ color: 0x7c8a5a, side: THREE.DoubleSide, transparent: true, opacity: 0.85, depthWrite: false }),
    };
  }

  clear() {
    for (const child of [...this.group.children]) {
      this.group.remove(child);
      child.geometry.dispose();
    }
    this.featureCount = 0;
  }

  // `geojson`: a FeatureCollection; only LineString and MultiLineString features are drawn.
  set(geojson, z) {
    this.clear();
    for (const feature of (geojson && geojson.features) || []) {
      const geometry = feature.geometry || {};
      const lines = geometry.type === 'LineString' ? [geometry.coordinates]
        : geometry.type === 'MultiLineString' ? geometry.coordinates : [];
      const props = feature.properties || {};
      const foot = props.layer === 'foot';
      const width = foot ? 1.5 : widthOfHighway(props.highway);
      for (const line of lines) {
        if (!line || line.length < 2) continue;
        const mesh = new THREE.Mesh(ribbonGeometry(line, width, 0), foot ? this.materials.foot : this.materials.vehicle);
        mesh.userData = { highway: props.highway, name: props.name };
        this.group.add(mesh);
      }
      this.featureCount += 1;
    }
    this.setZ(z);
  }

  setZ(z) {
    this.group.position.z = z;
  }
}

function widthOfHighway(highway) {
  switch (highway) {
    case 'motorway': case 'trunk': case 'primary': return 9;
    case 'secondary': case 'tertiary': return 7;
    case 'service': case 'track': return 3.5;
    default: return 5;
  }
}

// --- Robots ---

// A pose of the robots/poses/trajectory endpoints as {t_s, x, y, z, yaw_rad, source, lat, lon}.
// Accepts that flat form and the PoseEstimate form of /robots/{id}/pose (t_map_base with
// translation_m and rotation_wxyz, timestamp_s, base_geodetic); null when neither.
export function normalizePose(p) {
  if (!p || typeof p !== 'object') return null;
  if (Number.isFinite(p.x) && Number.isFinite(p.y)) {
    return { ...p, z: Number.isFinite(p.z) ? p.z : 0, yaw_rad: Number.isFinite(p.yaw_rad) ? p.yaw_rad : 0 };
  }
  const T = p.t_map_base || p.t_map_sensor;
  if (!T || !Array.isArray(T.translation_m)) return null;
  const [x, y, z] = T.translation_m;
  const [w, qx, qy, qz] = Array.isArray(T.rotation_wxyz) ? T.rotation_wxyz : [1, 0, 0, 0];
  const yaw = Math.atan2(2 * (w * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz));
  const geo = p.base_geodetic || {};
  return {
    robot_id: p.robot_id, t_s: p.t_s ?? p.timestamp_s, x, y, z, yaw_rad: yaw, source: p.source,
    lat: p.lat ?? geo.lat_deg, lon: p.lon ?? geo.lon_deg,
  };
}

const kTrajectoryMaxPoints = 4000;

export class RobotLayer {
  constructor(scene) {
    this.group = new THREE.Group();
    this.group.name = 'robots';
    scene.add(this.group);
    this.robots = new Map();  // id -> {marker, trail, positions, n, pose}
    const shape = new THREE.Shape();
    shape.moveTo(2.2, 0);
    shape.lineTo(-1.4, 1.3);
    shape.lineTo(-0.7, 0);
    shape.lineTo(-1.4, -1.3);
    shape.closePath();
    this.markerGeometry = new THREE.ExtrudeGeometry(shape, { depth: 0.6, bevelEnabled: false });
    this.markerMaterial = new THREE.MeshLambertMaterial({ color: 0x1f7aff, emissive: 0x0a2a66 });
    this.trailMaterial = new THREE.LineBasicMaterial({ color: 0x1f7aff });
  }

  clear() {
    for (const robot of this.robots.values()) {
      this.group.remove(robot.marker, robot.trail);
      robot.trail.geometry.dispose();
    }
    this.robots.clear();
  }

  robot(id) {
    let robot = this.robots.get(id);
    if (robot) return robot;
    const marker = new THREE.Mesh(this.markerGeometry, this.markerMaterial);
    marker.name = `robot ${id}`;
    const positions = new Float32Array(kTrajectoryMaxPoints * 3);
    const geometry = new THREE.BufferGeometry();
    geometry.setAttribute('position', new THREE.BufferAttribute(positions, 3));
    geometry.setDrawRange(0, 0);
    const trail = new THREE.Line(geometry, this.trailMaterial);
    trail.frustumCulled = false;
    this.group.add(marker, trail);
    robot = { id, marker, trail, positions, n: 0, pose: null, lastT: -Infinity };
    this.robots.set(id, robot);
    return robot;
  }

  // `pose`: {t_s, x, y, z, yaw_rad, source, lat, lon} (the server's robots/poses contract).
  setPose(id, raw) {
    const pose = normalizePose(raw);
    if (!pose) return;
    const robot = this.robot(id);
    robot.pose = pose;
    const z = Number.isFinite(pose.z) ? pose.z : 0;
    robot.marker.position.set(pose.x, pose.y, z);
    robot.marker.rotation.set(0, 0, Number.isFinite(pose.yaw_rad) ? pose.yaw_rad : 0);
    this.appendTrail(robot, pose.x, pose.y, z, pose.t_s);
  }

  setTrajectory(id, poses) {
    const robot = this.robot(id);
    robot.n = 0;
    robot.lastT = -Infinity;
    for (const raw of poses) {
      const pose = normalizePose(raw);
      if (pose) this.appendTrail(robot, pose.x, pose.y, pose.z, pose.t_s);
    }
    if (poses.length > 0 && !robot.pose) this.setPose(id, poses[poses.length - 1]);
  }

  appendTrail(robot, x, y, z, t) {
    if (Number.isFinite(t) && t <= robot.lastT) return;  // already in the trail
    if (Number.isFinite(t)) robot.lastT = t;
    if (robot.n === kTrajectoryMaxPoints) {
      // Keep the newest half.
      robot.positions.copyWithin(0, (kTrajectoryMaxPoints / 2) * 3);
      robot.n = kTrajectoryMaxPoints / 2;
    }
    robot.positions.set([x, y, z + 0.2], robot.n * 3);
    robot.n += 1;
    const attribute = robot.trail.geometry.getAttribute('position');
    attribute.needsUpdate = true;
    robot.trail.geometry.setDrawRange(0, robot.n);
  }

  summary() {
    return [...this.robots.values()].map((r) => ({ id: r.id, pose: r.pose, trajectoryPoints: r.n }));
  }
}

// --- A planned route with its start and goal ---

export class RouteLayer {
  constructor(scene) {
    this.group = new THREE.Group();
    this.group.name = 'route';
    scene.add(this.group);
    this.material = new THREE.MeshBasicMaterial({ color: 0x00c2a8, side: THREE.DoubleSide, depthTest: false, transparent: true, opacity: 0.95 });
    this.startMaterial = new THREE.MeshBasicMaterial({ color: 0x22bb33, depthTest: false });
    this.goalMaterial = new THREE.MeshBasicMaterial({ color: 0xdd2255, depthTest: false });
    this.pin = new THREE.CylinderGeometry(0.8, 0.8, 0.3, 20).rotateX(Math.PI / 2);
    this.path = null;
    this.points = [];
    this.start = null;
    this.goal = null;
  }

  clear() {
    for (const child of [...this.group.children]) {
      this.group.remove(child);
      if (child.geometry !== this.pin) child.geometry.dispose();
    }
    this.path = null;
    this.points = [];
    this.start = null;
    this.goal = null;
  }

  marker(point, z, material) {
    const mesh = new THREE.Mesh(this.pin, material);
    mesh.position.set(point[0], point[1], z + 0.2);
    mesh.renderOrder = 10;
    this.group.add(mesh);
    return mesh;
  }

  setStart(point, z) {
    this.clear();
    this.start = point;
    this.marker(point, z, this.startMaterial);
  }

  setGoal(point, z) {
    this.goal = point;
    this.marker(point, z, this.goalMaterial);
  }

  setPath(points, z) {
    if (this.path) {
      this.group.remove(this.path);
      this.path.geometry.dispose();
    }
    this.points = points;
    this.path = new THREE.Mesh(ribbonGeometry(points, 1.2, z + 0.15), this.material);
    this.path.renderOrder = 9;
    this.path.name = 'route path';
    this.group.add(this.path);
  }
}
