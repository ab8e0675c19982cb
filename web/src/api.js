// The viewer's only door to the server: the HTTP API under /api/v1 (see /api/v1/openapi.json).
//
// Every request carries the session's read-only token as `Authorization: Bearer <token>`,
// the event streams (changes, poses) too: they are read with fetch, not EventSource (which
// cannot set headers and would need the token in the URL as ?access_token=).
// Failures come back as ApiError with a `kind` the UI turns into a message:
//   'unreachable'  fetch itself failed (server down, network, CORS)
//   'auth'         401 (missing or bad token) or 403 (the token's role may not do this)
//   'missing'      404 or 501 for an endpoint this server does not have (yet)
//   'http'         any other non-2xx answer (message from the server's error body)

const kTokenKey = 'mapserver.viewer.token';

export class ApiError extends Error {
  constructor(kind, message, { status = 0, field = '', url = '' } = {}) {
    super(message);
    this.kind = kind;
    this.status = status;
    this.field = field;
    this.url = url;
  }
}

// The token is kept in sessionStorage: entered once, gone when the tab closes.
export function getToken() {
  try {
    return sessionStorage.getItem(kTokenKey) || '';
  } catch {
    return '';
  }
}

export function setToken(token) {
  try {
    if (token) sessionStorage.setItem(kTokenKey, token);
    else sessionStorage.removeItem(kTokenKey);
  } catch {
    // Storage disabled (private mode): the token then lives only as long as the page.
  }
  memoryToken = token;
}

let memoryToken = '';
function currentToken() {
  return getToken() || memoryToken;
}

// The server's error body is {"error": {"code", "message"}} (and may name a "field").
async function errorMessageOf(response) {
  let text = '';
  try {
    text = await response.text();
    const body = JSON.parse(text);
    const error = body.error;
    if (typeof error === 'string') return { message: error, field: body.field || '' };
    if (error && typeof error === 'object') {
      return { message: error.message || error.code || text, field: body.field || error.field || '' };
    }
    return { message: body.message || text, field: body.field || '' };
  } catch {
    return { message: text || response.statusText, field: '' };
  }
}

export class Api {
  // `base`: origin (and path prefix) of the server; '' = the page's own origin.
  constructor(base = '') {
    this.base = base.replace(/\/$/, '');
    this.listeners = new Set();  // called with every ApiError (and null on success)
    this.requests = 0;
  }

  onStatus(listener) {
    this.listeners.add(listener);
  }

  report(error) {
    for (const listener of this.listeners) listener(error);
  }

  url(path, params) {
    const query = new URLSearchParams();
    for (const [key, value] of Object.entries(params || {})) {
      if (value !== undefined && value !== null && value !== '') query.set(key, String(value));
    }
    const q = query.toString();
    return `${this.base}/api/v1${path}${q ? `?${q}` : ''}`;
  }

  async request(path, params, { accept = 'application/json', signal, quietKinds = [] } = {}) {
    const url = this.url(path, params);
    const headers = { Accept: accept };
    const token = currentToken();
    if (token) headers.Authorization = `Bearer ${token}`;
    let response;
    this.requests += 1;
    try {
      response = await fetch(url, { headers, signal });
    } catch (cause) {
      if (cause && cause.name === 'AbortError') throw cause;
      const error = new ApiError('unreachable',
        `The map server at ${this.base || window.location.origin} cannot be reached (${cause && cause.message ? cause.message : cause}).`,
        { url });
      this.report(error);
      throw error;
    }
    if (response.ok) {
      this.report(null);
      return response;
    }
    const { message, field } = await errorMessageOf(response);
    let error;
    if (response.status === 401) {
      error = new ApiError('auth', `The server refused the token (401${field ? `, ${field}` : ''}): ${message}`,
        { status: 401, field, url });
    } else if (response.status === 403) {
      error = new ApiError('auth', `This token may not do that (403${field ? `, ${field}` : ''}): ${message}`,
        { status: 403, field, url });
    } else if (response.status === 404 || response.status === 501) {
      error = new ApiError('missing', `${path}: ${message}`, { status: response.status, field, url });
    } else {
      error = new ApiError('http', `${path}: HTTP ${response.status}: ${message}`,
        { status: response.status, field, url });
    }
    if (error.kind === 'auth' || error.kind === 'unreachable' || !quietKinds.includes(error.kind)) {
      this.report(error);
    }
    throw error;
  }

  async json(path, params, options) {
    const response = await this.request(path, params, options);
    return response.json();
  }

  maps() {
    return this.json('/maps');
  }

  map(mapId) {
    return this.json(`/maps/${encodeURIComponent(mapId)}`);
  }

  // The packed 32-byte cells of a box (common/packed_cells.h), with the answer's headers.
  async region(mapId, box, { lod = 0, minReflectance = 0, types = null, signal } = {}) {
    const params = {
      box: box.map((v) => +v.toFixed(4)).join(','),
      lod,
      min_reflectance: minReflectance,
      format: 'binary',
    };
    if (types && types.length > 0 && types.length < 3) params.types = types.join(',');
    const response = await this.request(`/maps/${encodeURIComponent(mapId)}/region`, params,
      { accept: 'application/octet-stream', signal });
    const buffer = await response.arrayBuffer();
    return {
      buffer,
      mapVersion: Number(response.headers.get('X-Map-Version') || 0),
      cellSizeM: Number(response.headers.get('X-Cell-Size-M') || 0),
      count: Number(response.headers.get('X-Cell-Count') || buffer.byteLength / 32),
      truncated: response.headers.get('X-Truncated') === 'true',
    };
  }

  costmap(mapId, rect, zBand, resolutionM, signal) {
    return this.json(`/maps/${encodeURIComponent(mapId)}/costmap`, {
      box: rect.map((v) => +v.toFixed(3)).join(','),
      z: zBand.map((v) => +v.toFixed(3)).join(','),
      resolution: +resolutionM.toFixed(4),
    }, { signal });
  }

  roads(mapId) {
    return this.json(`/maps/${encodeURIComponent(mapId)}/roads.geojson`, { frame: 'map' },
      { accept: 'application/geo+json, application/json', quietKinds: ['missing'] });
  }

  route(mapId, start, goal, mode) {
    return this.json(`/maps/${encodeURIComponent(mapId)}/route`, {
      start: `${start[0].toFixed(3)},${start[1].toFixed(3)}`,
      goal: `${goal[0].toFixed(3)},${goal[1].toFixed(3)}`,
      mode,
    }, { quietKinds: ['missing', 'http'] });
  }

  robots(mapId) {
    return this.json(`/maps/${encodeURIComponent(mapId)}/robots`, null, { quietKinds: ['missing'] });
  }

  trajectory(robotId) {
    return this.json(`/robots/${encodeURIComponent(robotId)}/trajectory`, null, { quietKinds: ['missing'] });
  }

  // A server-sent event stream read with fetch, so that the token goes in the Authorization
  // header and a refused token or a missing endpoint comes back as its HTTP status (an
  // EventSource only says "error"). Handlers: onOpen(), onEvent(type, data, id), onClose(error)
  // (error null when the server ended the stream). `tailOnly`: event types whose data only
  // matters by its last bytes (the change stream's block events carry every cell of the block,
  // tens of kB, of which the viewer needs the key and version at the end): their data is not
  // decoded, only its last kTailBytes. Returns {close()}.
  stream(path, params, { onOpen = () => {}, onEvent = () => {}, onClose = () => {}, tailOnly = [] } = {}) {
    const controller = new AbortController();
    let closed = false;
    const run = async () => {
      const response = await this.request(path, params, { accept: 'text/event-stream', signal: controller.signal });
      if (!response.body || !response.body.getReader) throw new ApiError('http', `${path}: no readable body`);
      onOpen();
      const reader = response.body.getReader();
      const parser = new SseParser(onEvent, new Set(tailOnly));
      for (;;) {
        const { value, done } = await reader.read();
        if (done) break;
        parser.feed(value);
      }
    };
    run().then(() => {
      if (!closed) onClose(null);
    }, (error) => {
      if (!closed) onClose(error);
    });
    return {
      close() {
        closed = true;
        controller.abort();
      },
    };
  }
}

const kTailBytes = 256;
const kNewline = 10;
const utf8 = new TextDecoder();

// The text/event-stream format (HTML, server-sent events) over byte chunks. Lines are found with
// Uint8Array.indexOf, so long data lines are skipped over natively, not walked in JavaScript.
class SseParser {
  constructor(onEvent, tailOnly) {
    this.onEvent = onEvent;
    this.tailOnly = tailOnly;
    this.rest = new Uint8Array(0);
    this.reset();
  }

  reset() {
    this.type = '';
    this.id = null;
    this.data = [];
  }

  feed(chunk) {
    let bytes = chunk;
    if (this.rest.length > 0) {
      bytes = new Uint8Array(this.rest.length + chunk.length);
      bytes.set(this.rest, 0);
      bytes.set(chunk, this.rest.length);
    }
    let pos = 0;
    for (;;) {
      const newline = bytes.indexOf(kNewline, pos);
      if (newline < 0) break;
      let end = newline;
      if (end > pos && bytes[end - 1] === 13) end -= 1;
      if (end === pos) this.dispatch();
      else this.line(bytes, pos, end);
      pos = newline + 1;
    }
    this.rest = bytes.slice(pos);
  }

  line(bytes, start, end) {
    if (bytes[start] === 58) return;  // ':' comment (keep-alive)
    // The field name ends at the first ':' (event, id, data, retry are short).
    let colon = -1;
    for (let i = start; i < Math.min(end, start + 8); ++i) {
      if (bytes[i] === 58) {
        colon = i;
        break;
      }
    }
    const field = utf8.decode(bytes.subarray(start, colon < 0 ? end : colon));
    let valueStart = colon < 0 ? end : colon + 1;
    if (valueStart < end && bytes[valueStart] === 32) valueStart += 1;
    if (field === 'data') {
      const from = this.tailOnly.has(this.type) ? Math.max(valueStart, end - kTailBytes) : valueStart;
      this.data.push(utf8.decode(bytes.subarray(from, end)));
    } else if (field === 'event') {
      this.type = utf8.decode(bytes.subarray(valueStart, end));
    } else if (field === 'id') {
      this.id = utf8.decode(bytes.subarray(valueStart, end));
    }
  }

  dispatch() {
    if (this.data.length > 0) this.onEvent(this.type || 'message', this.data.join('\n'), this.id);
    this.reset();
  }
}

// Whether an endpoint answered 404/501: the server does not have it yet.
export function isMissing(error) {
  return error instanceof ApiError && error.kind === 'missing';
}
