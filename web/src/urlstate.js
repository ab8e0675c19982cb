// The viewer's shareable state in the URL hash:
//   #map=ID&mode=3d|2d&cam=px,py,pz,tx,ty,tz&color=type|reflectance|break
//    &types=static,movable,moving&minr=0.5[&lod=N][&cz=zmin,zmax]
// `cam` is the 3D camera's position and target in the map frame [m]; `lod` fixes the level of
// detail of every tile (default: by distance); `cz` is the costmap's height band [m].

const kTypes = ['static', 'movable', 'moving'];
const kColors = ['type', 'reflectance', 'break'];

function numbers(text, count) {
  if (!text) return null;
  const values = text.split(',').map(Number);
  return values.length === count && values.every(Number.isFinite) ? values : null;
}

export function readHash(hash) {
  const params = new URLSearchParams((hash || '').replace(/^#/, ''));
  const types = params.has('types')
    ? params.get('types').split(',').filter((t) => kTypes.includes(t))
    : [...kTypes];
  const minr = Number(params.get('minr'));
  const lod = params.has('lod') ? Number(params.get('lod')) : NaN;
  return {
    map: params.get('map') || '',
    mode: params.get('mode') === '2d' ? '2d' : '3d',
    cam: numbers(params.get('cam'), 6),
    color: kColors.includes(params.get('color')) ? params.get('color') : 'type',
    types,
    minReflectance: params.has('minr') && Number.isFinite(minr) && minr >= 0 && minr <= 1 ? minr : 0.5,
    lod: Number.isInteger(lod) && lod >= 0 && lod <= 8 ? lod : null,
    costmapZ: numbers(params.get('cz'), 2),
  };
}

export function writeHash(state) {
  const params = new URLSearchParams();
  if (state.map) params.set('map', state.map);
  params.set('mode', state.mode);
  if (state.cam) params.set('cam', state.cam.map((v) => v.toFixed(2)).join(','));
  params.set('color', state.color);
  params.set('types', state.types.join(','));
  params.set('minr', String(state.minReflectance));
  if (state.lod !== null && state.lod !== undefined) params.set('lod', String(state.lod));
  if (state.costmapZ) params.set('cz', state.costmapZ.join(','));
  // URLSearchParams escapes commas; they are kept readable (they are safe in a fragment).
  return `#${params.toString().replace(/%2C/g, ',')}`;
}
