// prt.js: a reader of artprt's .prt asset (format/FORMAT.md, schema 1.x), written from
// FORMAT.md alone. It checks the container (§1.2), the schema's dtypes and shapes (§3),
// the indices a runtime reads memory with (§6), the metadata document (§4) and the
// checksum (§5) before it hands out a single number; then it decodes the transfer model
// (F16 and I8 quantization, §3.4) to Float32Arrays.
//
//   const asset = await loadPRT(url);          // or readPRT(arrayBuffer, name)
//   asset.metadata, asset.tensor(name), asset.float32(name)
//   asset.rig     // skeleton order, parents, rest rotations, joints, palette, root joint
//   asset.model   // the transfer model, decoded: {layout, ...}
//   asset.prior   // the capsule prior under it, or null: {joints, ends, radii, occlusion}
//   asset.clips   // [{name, duration, channels: [{node, path, interpolation, times, values, ...}]}]
//
// A bad file raises PRTError, whose message is one line "FILE: FIELD: problem".

export const SCHEMA_MAJOR = 1;
export const SCHEMA_VERSION = '1.5';
export const SH_CONVENTION = 'real orthonormal, no Condon-Shortley phase, k = l*l + l + m';
const HEADER_LIMIT = 100 * 2 ** 20;
const MAX_DIMS = 8;
const MAX_DIM = 2 ** 53;
const MAX_JSON_DEPTH = 64;
const UNIT_QUATERNION = 1e-3;

const DTYPES = {
  BOOL: [1, Uint8Array], U8: [1, Uint8Array], I8: [1, Int8Array],
  U16: [2, Uint16Array], I16: [2, Int16Array], F16: [2, Uint16Array],
  U32: [4, Uint32Array], I32: [4, Int32Array], F32: [4, Float32Array],
  U64: [8, BigUint64Array], I64: [8, BigInt64Array], F64: [8, Float64Array],
};
const MODEL = ['F32', 'F16', 'I8'];
const INDEX = ['U16', 'U32'];
const GROUPS = ['mesh', 'skin', 'skeleton', 'model', 'blocks', 'joint_blocks', 'prior', 'clips'];
const REQUIRED_GROUPS = ['mesh', 'skin', 'skeleton'];
const MODEL_GROUPS = ['model', 'blocks', 'joint_blocks'];
const BLOCK_GROUPS = ['blocks', 'joint_blocks'];
const PATH_WIDTH = { translation: 3, rotation: 4, scale: 3 };
const CLIP_NAME = /^clips\/(0|[1-9][0-9]{0,8})\/(translation|rotation|scale)\/([a-z_]+)$/;

export class PRTError extends Error {
  constructor(file, field, problem) {
    super(printable(field ? `${file}: ${field}: ${problem}` : `${file}: ${problem}`));
    this.name = 'PRTError';
    this.file = file;
    this.field = field;
    this.problem = problem;
  }
}

// names from a file are escaped so that they cannot forge a second line
function printable(text) {
  return String(text).replace(/[\u0000-\u001f\u007f-\u009f\u2028\u2029]/g,
    (c) => '\\x' + c.charCodeAt(0).toString(16).padStart(2, '0'));
}

// -- the schema (FORMAT.md §3; format/schema.py is the same table) ----------------------

function field(name, dtypes, shape, required, blockScales = false) {
  return { name, dtypes, shape, required, blockScales };
}

function blockFields(group) {
  return [
    field(`${group}/feature_mean`, MODEL, ['F'], true),
    field(`${group}/pose_basis`, MODEL, ['F', 'A'], true),
    field(`${group}/projection`, MODEL, ['B', 'A', 'R'], true, true),
    field(`${group}/coefficients`, MODEL, ['B', 'K', 'C', 'R+1'], true, true),
    field(`${group}/basis`, MODEL, ['B', 'W', 'K'], true, true),
    field(`${group}/rows`, INDEX, ['V'], true),
    field(`${group}/feature_range`, ['F32'], [2, 'F'], false),
    field(`${group}/coordinate_range`, ['F32'], [2, 'A'], false),
  ];
}

const FIELDS = [
  field('mesh/positions', ['F32'], ['V', 3], true),
  field('mesh/normals', ['F32'], ['V', 3], true),
  field('mesh/triangles', INDEX, ['T', 3], true),
  field('mesh/texcoords', ['F32'], ['V', 2], false),
  field('mesh/material_index', ['I16'], ['V'], false),
  field('mesh/base_color_factor', ['F32'], ['M', 4], false),
  field('mesh/flat_triangles', INDEX, ['L'], false),
  field('skin/joints', ['U8', 'U16'], ['V', 'I'], true),
  field('skin/weights', ['F32', 'U16'], ['V', 'I'], true),
  field('skin/palette_nodes', INDEX, ['P'], true),
  field('skin/inverse_binds', ['F32'], ['P', 4, 4], true),
  field('skeleton/parents', ['I32'], ['N'], true),
  field('skeleton/rest_translation', ['F32'], ['N', 3], true),
  field('skeleton/rest_rotation', ['F32'], ['N', 4], true),
  field('skeleton/rest_scale', ['F32'], ['N', 3], true),
  field('skeleton/joints', INDEX, ['J'], true),
  field('skeleton/node_ids', ['U32'], ['N'], false),
  field('model/feature_mean', MODEL, ['F'], false),
  field('model/pose_basis', MODEL, ['F', 'A'], false),
  field('model/coefficients', MODEL, ['K', 'C', 'A+1'], true),
  field('model/vertex_basis', MODEL, ['V', 'K'], false),
  field('model/feature_range', ['F32'], [2, 'F'], false),
  field('model/coordinate_range', ['F32'], [2, 'A'], false),
  ...blockFields('blocks'),
  ...blockFields('joint_blocks'),
  field('joint_blocks/frames', INDEX, ['B'], true),
  field('prior/capsule_joints', INDEX, ['Q'], true),
  field('prior/capsule_ends', ['F32'], ['Q', 2, 3], true),
  field('prior/capsule_radii', ['F32'], ['Q'], true),
  field('prior/occlusion', ['F32', 'F16'], ['V'], true),
  field('clips/{clip}/{path}/nodes', INDEX, ['G'], true),
  field('clips/{clip}/{path}/interpolation', ['U8'], ['G'], true),
  field('clips/{clip}/{path}/key_offsets', ['U32'], ['G+1'], true),
  field('clips/{clip}/{path}/times', ['F32'], ['S'], true),
  field('clips/{clip}/{path}/values', ['F32'], ['S', 'D'], true),
  field('clips/{clip}/{path}/in_tangents', ['F32'], ['S', 'D'], false),
  field('clips/{clip}/{path}/out_tangents', ['F32'], ['S', 'D'], false),
];
const BY_NAME = new Map(FIELDS.map((f) => [f.name, f]));
const RANK = new Map(FIELDS.map((f, i) => [f.name, i]));
// a model without a basis: its symbol is the identity's other side (A = F, K = V)
const IDENTITY = { 'model/pose_basis': ['A', 'F'], 'model/vertex_basis': ['K', 'V'] };

// [field, scope] of a known tensor name, or null; a clip tensor's scope is clips/<i>/<path>
function match(name) {
  if (BY_NAME.has(name)) return [BY_NAME.get(name), ''];
  const found = CLIP_NAME.exec(name);
  if (found) {
    const f = BY_NAME.get(`clips/{clip}/{path}/${found[3]}`);
    if (f) return [f, name.slice(0, name.lastIndexOf('/'))];
  }
  return null;
}

function groupOf(name) {
  const slash = name.indexOf('/');
  const head = slash < 0 ? name : name.slice(0, slash);
  return slash >= 0 && GROUPS.includes(head) ? head : 'other';
}

function clipScopes(names) {
  const scopes = new Set();
  for (const name of names) {
    const found = match(name);
    if (found && found[1]) scopes.add(found[1]);
  }
  return [...scopes].sort((a, b) => (Number(a.split('/')[1]) - Number(b.split('/')[1])) || (a < b ? -1 : a > b ? 1 : 0));
}

// -- the container (§1) --------------------------------------------------------------------

// A strict JSON parser: what JSON.parse accepts, minus duplicate keys and nesting deeper
// than MAX_JSON_DEPTH; integers beyond 2^53 are kept as BigInt so no size is silently rounded.
function strictJson(text) {
  let at = 0;
  const fail = (what) => { throw new SyntaxError(`${what} at character ${at}`); };
  const space = () => { while (at < text.length && ' \t\n\r'.includes(text[at])) at++; };
  const value = (depth) => {
    if (depth > MAX_JSON_DEPTH) fail('nesting too deep');
    space();
    const c = text[at];
    if (c === '{') {
      at++;
      const object = {};
      const keys = new Set();
      space();
      if (text[at] === '}') { at++; return object; }
      for (;;) {
        space();
        if (text[at] !== '"') fail('expected a key');
        const key = string();
        if (keys.has(key)) fail(`duplicate key ${JSON.stringify(key).slice(0, 60)}`);
        keys.add(key);
        space();
        if (text[at++] !== ':') fail('expected ":"');
        Object.defineProperty(object, key, { value: value(depth + 1), enumerable: true, writable: true, configurable: true });
        space();
        if (text[at] === ',') { at++; continue; }
        if (text[at] === '}') { at++; return object; }
        fail('expected "," or "}"');
      }
    }
    if (c === '[') {
      at++;
      const array = [];
      space();
      if (text[at] === ']') { at++; return array; }
      for (;;) {
        array.push(value(depth + 1));
        space();
        if (text[at] === ',') { at++; continue; }
        if (text[at] === ']') { at++; return array; }
        fail('expected "," or "]"');
      }
    }
    if (c === '"') return string();
    const literal = /^(?:true|false|null|-?(?:0|[1-9][0-9]*)(?:\.[0-9]+)?(?:[eE][+-]?[0-9]+)?)/.exec(text.slice(at, at + 400));
    if (!literal) fail('unexpected token');
    at += literal[0].length;
    const word = literal[0];
    if (word === 'true') return true;
    if (word === 'false') return false;
    if (word === 'null') return null;
    if (/^-?[0-9]+$/.test(word)) {
      const big = BigInt(word);
      return (big <= BigInt(Number.MAX_SAFE_INTEGER) && big >= -BigInt(Number.MAX_SAFE_INTEGER)) ? Number(big) : big;
    }
    return { real: Number(word) };  // a non-integer: never a size, so kept apart
  };
  const string = () => {
    const end = /^"(?:[^"\\\u0000-\u001f]|\\(?:["\\/bfnrt]|u[0-9a-fA-F]{4}))*"/.exec(text.slice(at));
    if (!end) fail('bad string');
    at += end[0].length;
    return JSON.parse(end[0]);
  };
  const result = value(0);
  space();
  if (at !== text.length) fail('trailing characters');
  return result;
}

// a short text of any parsed header value (BigInt included) for an error message
const describe = (v) => (typeof v === 'string' ? JSON.stringify(v.slice(0, 40)) : String(v?.real ?? v).slice(0, 40));

const isNatural = (v, limit) => typeof v === 'number' && Number.isInteger(v) && v >= 0 && v <= limit;

function parseContainer(buffer, file) {
  const size = buffer.byteLength;
  if (size < 8) throw new PRTError(file, 'header', `file is ${size} bytes, shorter than the 8-byte header length: truncated`);
  const length = new DataView(buffer).getBigUint64(0, true);
  if (length > BigInt(HEADER_LIMIT)) throw new PRTError(file, 'header', `header length ${length} exceeds the ${HEADER_LIMIT}-byte limit`);
  if (8n + length > BigInt(size)) throw new PRTError(file, 'header', `header length ${length} runs past the end of the ${size}-byte file: truncated`);
  const headerBytes = new Uint8Array(buffer, 8, Number(length));
  let entries;
  try {
    entries = strictJson(new TextDecoder('utf-8', { fatal: true }).decode(headerBytes));
  } catch (error) {
    throw new PRTError(file, 'header', `is not valid JSON (${String(error.message).slice(0, 120)})`);
  }
  if (entries === null || typeof entries !== 'object' || Array.isArray(entries)) {
    throw new PRTError(file, 'header', 'must be a JSON object');
  }
  const metadata = entries.__metadata__ ?? {};
  delete entries.__metadata__;
  if (typeof metadata !== 'object' || Array.isArray(metadata) || metadata === null
      || !Object.values(metadata).every((v) => typeof v === 'string')) {
    throw new PRTError(file, '__metadata__', 'must map strings to strings');
  }
  const dataStart = 8 + Number(length);
  const dataLength = size - dataStart;
  const specs = [];
  for (const [name, entry] of Object.entries(entries)) specs.push(tensorSpec(name, entry, dataLength, file));
  let position = 0;  // the tensors tile the data section: no gaps, overlaps or trailing bytes
  for (const spec of [...specs].sort((a, b) => (a.begin - b.begin) || (a.end - b.end))) {
    if (spec.begin !== position) {
      const problem = spec.begin < position ? 'overlaps the tensor before it' : `leaves a gap at byte ${position}`;
      throw new PRTError(file, spec.name, `data_offsets [${spec.begin}, ${spec.end}] ${problem}`);
    }
    position = spec.end;
  }
  if (position !== dataLength) throw new PRTError(file, 'data', `tensors end at byte ${position} of a ${dataLength}-byte data section`);
  const tensors = new Map();
  for (const spec of specs) tensors.set(spec.name, view(buffer, dataStart, spec));
  return { tensors, metadata, headerBytes, dataStart };
}

function tensorSpec(name, entry, dataLength, file) {
  if (entry === null || typeof entry !== 'object' || Array.isArray(entry)
      || Object.keys(entry).sort().join() !== 'data_offsets,dtype,shape') {
    throw new PRTError(file, name, 'must be an object with exactly dtype, shape and data_offsets');
  }
  const dtype = typeof entry.dtype === 'string' && Object.hasOwn(DTYPES, entry.dtype) ? entry.dtype : null;
  if (dtype === null) throw new PRTError(file, name, `unknown dtype ${describe(entry.dtype)}`);
  const shape = entry.shape;
  if (!(Array.isArray(shape) && shape.length <= MAX_DIMS && shape.every((d) => isNatural(d, MAX_DIM)))) {
    throw new PRTError(file, name, `shape must be a list of at most ${MAX_DIMS} non-negative integers below 2**53`);
  }
  const offsets = entry.data_offsets;
  if (!(Array.isArray(offsets) && offsets.length === 2 && offsets.every((o) => isNatural(o, MAX_DIM)))) {
    throw new PRTError(file, name, 'data_offsets must be two non-negative integers');
  }
  const [begin, end] = offsets;
  if (begin > end) throw new PRTError(file, name, `data_offsets [${begin}, ${end}] end before they begin`);
  if (end > dataLength) throw new PRTError(file, name, `data_offsets [${begin}, ${end}] run past the end of the ${dataLength}-byte data section: truncated`);
  const expected = shape.reduce((p, d) => p * BigInt(d), 1n) * BigInt(DTYPES[dtype][0]);  // exact, however large
  if (BigInt(end - begin) !== expected) {
    throw new PRTError(file, name, `data_offsets [${begin}, ${end}] hold ${end - begin} bytes, but ${dtype} [${shape.join(', ')}] needs ${expected}`);
  }
  return { name, dtype, shape, begin, end };
}

// a typed array over the tensor's bytes (copied when they are not aligned for it)
function view(buffer, dataStart, spec) {
  const [bytes, Type] = DTYPES[spec.dtype];
  const start = dataStart + spec.begin;
  const count = (spec.end - spec.begin) / bytes;
  const data = start % bytes === 0 ? new Type(buffer, start, count) : new Type(buffer.slice(start, spec.end + dataStart));
  return { dtype: spec.dtype, shape: spec.shape, data };
}

// -- the schema's checks (§3, §6) ------------------------------------------------------------

class Dims {
  constructor() { this.values = new Map(); this.source = new Map(); }
  key(symbol, scope) { return ('GSD'.includes(symbol) ? scope : '') + '|' + symbol; }
  get(symbol, scope = '') { return this.values.get(this.key(symbol, scope)); }
  set(symbol, scope, value, source) {
    this.values.set(this.key(symbol, scope), value);
    this.source.set(this.key(symbol, scope), source);
  }
  // bind or compare each dimension; a problem string or null
  check(name, f, scope, shape, rename) {
    if (shape.length !== f.shape.length) return `has ${shape.length} dimensions, expected ${f.shape.length} (${f.shape.join(', ')})`;
    for (let i = 0; i < shape.length; i++) {
      const symbol = f.shape[i];
      const size = shape[i];
      if (typeof symbol === 'number') {
        if (size !== symbol) return `shape [${shape.join(', ')}] does not match (${f.shape.join(', ')})`;
        continue;
      }
      const extra = symbol.endsWith('+1') ? 1 : 0;
      let base = extra ? symbol.slice(0, -2) : symbol;
      base = rename[base] ?? base;
      const bound = this.get(base, scope);
      if (bound === undefined) {
        if (size - extra < 0) return `shape [${shape.join(', ')}]: ${symbol} must be at least ${extra}`;
        this.set(base, scope, size - extra, name);
      } else if (bound + extra !== size) {
        return `shape [${shape.join(', ')}] does not match (${f.shape.join(', ')}): ${base} = ${bound} from ${this.source.get(this.key(base, scope))}`;
      }
    }
    return null;
  }
}

function* schemaProblems(tensors, order, dims) {
  const names = [...tensors.keys()];
  const present = new Set(names.map(groupOf));
  for (const group of GROUPS) {  // required tensors of every group that is there
    if (!REQUIRED_GROUPS.includes(group) && !present.has(group)) continue;
    const scopes = group === 'clips' ? clipScopes(names) : [''];
    for (const f of FIELDS) {
      if (!f.required || !f.name.startsWith(group + '/')) continue;
      for (const scope of scopes) {
        const name = scope ? `${scope}/${f.name.slice(f.name.lastIndexOf('/') + 1)}` : f.name;
        if (!tensors.has(name)) yield [name, 'is required but missing'];
      }
    }
  }
  for (const name of [...names].sort()) {  // a companion without its tensor
    const dot = name.lastIndexOf('.');
    if (dot > 0 && ['.scale', '.offset'].includes(name.slice(dot)) && !tensors.has(name.slice(0, dot)) && match(name.slice(0, dot))) {
      yield [name, `is a quantization companion of ${name.slice(0, dot)}, which is missing`];
    }
  }
  const rename = {};
  for (const [name, [symbol, alias]] of Object.entries(IDENTITY)) if (!tensors.has(name)) rename[symbol] = alias;
  if (order) dims.set('C', '', order * order, 'metadata sh.order');
  const known = names.filter((n) => match(n)).sort((a, b) => {
    const [fa, sa] = match(a); const [fb, sb] = match(b);
    return (RANK.get(fa.name) - RANK.get(fb.name)) || (sa < sb ? -1 : sa > sb ? 1 : 0);
  });
  for (const name of known) {
    const [f, scope] = match(name);
    const t = tensors.get(name);
    if (!f.dtypes.includes(t.dtype)) { yield [name, `dtype ${t.dtype} is not allowed (use ${f.dtypes.join(' or ')})`]; continue; }
    if (scope && dims.get('D', scope) === undefined) dims.set('D', scope, PATH_WIDTH[scope.split('/')[2]], 'the path');
    const problem = dims.check(name, f, scope, t.shape, groupOf(name) === 'model' ? rename : {});
    if (problem) yield [name, problem];
    if (f.dtypes === MODEL) yield* companionProblems(name, f, t, tensors);
  }
}

// an int8 model tensor needs F32 .scale and .offset of its last dimension (of its first
// and last for per-block scales); F32 and F16 tensors have neither
function* companionProblems(name, f, t, tensors) {
  const shape = f.blockScales && t.shape.length ? [t.shape[0], t.shape[t.shape.length - 1]] : t.shape.slice(-1);
  for (const suffix of ['.scale', '.offset']) {
    const companion = tensors.get(name + suffix);
    if (t.dtype !== 'I8') {
      if (companion) yield [name + suffix, `present but ${name} is not int8`];
    } else if (!companion) {
      yield [name + suffix, `is required because ${name} is int8`];
    } else if (companion.dtype !== 'F32' || companion.shape.join() !== shape.join()) {
      yield [name + suffix, `must be F32 of shape [${shape.join(', ')}], got ${companion.dtype} [${companion.shape.join(', ')}]`];
    }
  }
}

function* indexProblems(tensors, dims) {
  const below = function* (name, low, high, what) {
    const t = tensors.get(name);
    if (!t || t.data.length === 0 || high === undefined) return;
    let lo = Infinity, hi = -Infinity;
    for (const v of t.data) { if (v < lo) lo = v; if (v > hi) hi = v; }
    if (lo < low || hi >= high) yield [name, `index ${lo < low ? lo : hi} is out of range for ${high} ${what}`];
  };
  yield* below('mesh/triangles', 0, dims.get('V'), 'vertices');
  yield* below('mesh/flat_triangles', 0, dims.get('T'), 'triangles');
  yield* below('skin/joints', 0, dims.get('P'), 'palette entries');
  yield* below('skin/palette_nodes', 0, dims.get('N'), 'skeleton nodes');
  yield* below('skeleton/joints', 0, dims.get('N'), 'skeleton nodes');
  yield* below('mesh/material_index', -1, dims.get('M') ?? 0, 'materials');
  const b = dims.get('B'), w = dims.get('W');
  for (const group of BLOCK_GROUPS) {
    if (tensors.has(`${group}/coefficients`)) {
      for (const [symbol, name, what] of [['B', 'basis', 'blocks'], ['W', 'basis', 'slots per block'], ['K', 'basis', 'vertex components'],
        ['A', 'projection', 'pose components'], ['R', 'projection', 'block pose directions'], ['F', 'feature_mean', 'pose features']]) {
        if (dims.get(symbol) === 0) yield [`${group}/${name}`, `a block model needs at least one of its ${what} (${symbol} = 0)`];
      }
    }
    yield* below(`${group}/rows`, 0, b === undefined || w === undefined ? undefined : b * w, 'block slots');
  }
  yield* below('joint_blocks/frames', 0, dims.get('P'), 'palette entries');
  yield* below('prior/capsule_joints', 0, dims.get('P'), 'palette entries');
  if (tensors.has('prior/occlusion') && !MODEL_GROUPS.some((g) => tensors.has(`${g}/coefficients`))) {
    yield ['prior/occlusion', 'a capsule prior is the part of a transfer model, and there is none'];
  }
  const parents = tensors.get('skeleton/parents');
  if (parents) {
    for (let i = 0; i < parents.data.length; i++) {
      if (parents.data[i] < -1 || parents.data[i] >= i) {
        yield ['skeleton/parents', `node ${i} has parent ${parents.data[i]}; parents must be -1 or below the node`];
        break;
      }
    }
  }
  for (const scope of clipScopes(tensors.keys())) {
    yield* below(`${scope}/nodes`, 0, dims.get('N'), 'skeleton nodes');
    yield* below(`${scope}/interpolation`, 0, 3, 'interpolation codes');
    const offsets = tensors.get(`${scope}/key_offsets`);
    const keys = dims.get('S', scope);
    if (offsets && keys !== undefined && offsets.data.length) {
      const o = offsets.data;
      if (o[0] !== 0 || o[o.length - 1] !== keys) {
        yield [`${scope}/key_offsets`, `must run from 0 to ${keys} keys, got ${o[0]} .. ${o[o.length - 1]}`];
      } else if (o.some((v, i) => i > 0 && v <= o[i - 1])) {
        yield [`${scope}/key_offsets`, 'must increase strictly (every channel has a key)'];
      }
    }
  }
}

// a known tensor, or a quantization companion (.scale, .offset) of one
function knownOrCompanion(name) {
  const dot = name.lastIndexOf('.');
  const base = dot > 0 && ['.scale', '.offset'].includes(name.slice(dot)) ? name.slice(0, dot) : name;
  return match(base) !== null;
}

// the verified read's scans: finite floats (companions' too), unit rotations, skin weights, unique block slots
function* valueProblems(tensors) {
  for (const [name, t] of [...tensors].sort(([a], [b]) => (a < b ? -1 : 1))) {
    if (!knownOrCompanion(name) || !['F16', 'F32', 'F64'].includes(t.dtype)) continue;
    const finite = t.dtype === 'F16' ? t.data.every((h) => (h & 0x7c00) !== 0x7c00) : t.data.every(Number.isFinite);
    if (!finite) yield [name, 'holds NaN or infinite values'];
  }
  const unit = function* (name) {
    const t = tensors.get(name);
    if (!t || t.shape.length !== 2) return;
    for (let row = 0; row < t.shape[0]; row++) {
      let length = 0;
      for (let i = 0; i < 4; i++) length += t.data[row * 4 + i] ** 2;
      if (Math.abs(length - 1) > UNIT_QUATERNION) { yield [name, `row ${row} is not a unit quaternion (squared length ${length.toPrecision(6)})`]; return; }
    }
  };
  yield* unit('skeleton/rest_rotation');
  for (const scope of clipScopes(tensors.keys())) if (scope.endsWith('/rotation')) yield* unit(`${scope}/values`);
  const weights = tensors.get('skin/weights');
  if (weights && weights.data.length) {
    const [v, influences] = weights.shape;
    const unorm = weights.dtype === 'U16' ? 65535 : 1;
    for (let row = 0; row < v; row++) {
      let total = 0, negative = false;
      for (let i = 0; i < influences; i++) { const x = weights.data[row * influences + i]; total += x; negative ||= x < 0; }
      if (Math.abs(total / unorm - 1) > 1e-3 || negative) { yield ['skin/weights', `vertex ${row}'s weights sum to ${(total / unorm).toPrecision(6)}, not 1 (or are negative)`]; break; }
    }
  }
  const flat = tensors.get('mesh/flat_triangles'), triangles = tensors.get('mesh/triangles');
  const largest = (a) => a.reduce((m, x) => (x > m ? x : m), 0);
  if (flat && triangles && flat.data.length && largest(flat.data) < triangles.shape[0]) {
    const uses = new Uint32Array(largest(triangles.data) + 1);
    for (const v of triangles.data) uses[v]++;
    const shared = Array.from(flat.data).find((t) => [0, 1, 2].some((i) => uses[triangles.data[3 * t + i]] > 1));
    if (shared !== undefined) yield ['mesh/flat_triangles', `triangle ${shared} shares a corner with another triangle, or repeats one`];
  }
  for (const group of BLOCK_GROUPS) {
    const rows = tensors.get(`${group}/rows`);
    if (rows && new Set(rows.data).size !== rows.data.length) yield [`${group}/rows`, 'two vertices share a block slot'];
  }
  for (const group of ['model', ...BLOCK_GROUPS]) {  // a clamping box's lows not above its highs
    for (const what of ['feature', 'coordinate']) {
      const box = tensors.get(`${group}/${what}_range`);
      if (!box || box.shape.length !== 2 || box.shape[0] !== 2) continue;
      const n = box.shape[1], j = Array.from(box.data.subarray(0, n)).findIndex((low, i) => low > box.data[n + i]);
      if (j >= 0) yield [`${group}/${what}_range`, `${what} ${j}'s low ${box.data[j].toPrecision(6)} is above its high ${box.data[n + j].toPrecision(6)}`];
    }
  }
  const breaking = function* (name, broken, rule) {  // the first value against the rule
    const t = tensors.get(name);
    if (!t) return;
    const values = t.dtype === 'F16' ? Float32Array.from(t.data, halfToFloat) : t.data;
    if (!values.every(Number.isFinite)) return;
    const at = values.findIndex(broken);
    if (at >= 0) yield [name, `${rule}: entry ${at} is ${values[at].toPrecision(6)}`];
  };
  yield* breaking('prior/capsule_radii', (r) => r <= 0, 'radii must be above 0');
  yield* breaking('prior/occlusion', (o) => o < 0 || o > 1, 'occlusion must be within [0, 1]');
  for (const scope of clipScopes(tensors.keys())) {
    const interpolation = tensors.get(`${scope}/interpolation`), offsets = tensors.get(`${scope}/key_offsets`);
    const times = tensors.get(`${scope}/times`);
    if (!interpolation || !offsets || !times) continue;
    if (interpolation.data.includes(2)) {
      for (const side of ['in_tangents', 'out_tangents']) {
        if (!tensors.has(`${scope}/${side}`)) yield [`${scope}/${side}`, 'is required: a channel is CUBICSPLINE'];
      }
    }
    const starts = new Set(offsets.data);
    const t = times.data;
    if (t.some((x, i) => x < 0 || (i > 0 && !starts.has(i) && x < t[i - 1]))) {
      yield [`${scope}/times`, 'key times must be non-negative and increase within each channel'];
    }
  }
}

// -- the metadata document (§4) ----------------------------------------------------------------

const isObject = (v) => v !== null && typeof v === 'object' && !Array.isArray(v);
const isCount = (v) => Number.isInteger(v) && v >= 0;
const isStrings = (v) => Array.isArray(v) && v.every((s) => typeof s === 'string');
const isNumber = (v) => typeof v === 'number' && Number.isFinite(v);
const DOCUMENT_KEYS = [  // key, required (when its parent is there), test, what it must be
  ['generator', true, (v) => typeof v === 'string', 'a string'],
  ['source', false, isObject, 'an object'],
  ['source.file', false, (v) => typeof v === 'string', 'a string'],
  ['source.sha256', false, (v) => typeof v === 'string' && /^[0-9a-f]{64}$/.test(v), '64 lowercase hex digits'],
  ['sh', false, isObject, 'an object'],
  ['sh.order', true, (v) => Number.isInteger(v) && v >= 1 && v <= 16, 'an integer 1 .. 16'],
  ['sh.convention', true, (v) => v === SH_CONVENTION, `'${SH_CONVENTION}'`],
  ['character_frame', false, isObject, 'an object'],
  ['character_frame.definition', false, (v) => typeof v === 'string', 'a string'],
  ['character_frame.root_node', false, isCount, 'a node index'],
  ['pose_features', false, isObject, 'an object'],
  ['pose_features.kind', true, (v) => ['matrix', 'quaternion', 'euler'].includes(v), 'one of matrix, quaternion, euler'],
  ['pose_features.count', false, isCount, 'a non-negative integer'],
  ['fit', false, isObject, 'an object'],
  ['bake', false, isObject, 'an object'],
  ['bake.order', false, (v) => Number.isInteger(v) && v >= 1 && v <= 16, 'an integer 1 .. 16'],
  ['bake.rays', false, (v) => Number.isInteger(v) && v >= 1 && v <= 2 ** 16, 'an integer 1 .. 65536'],
  ['bake.seed', false, isCount, 'a non-negative integer'],
  ['bake.directions', false, (v) => v === 'rotated' || v === 'shared', 'rotated or shared'],
  ['bake.offset', false, (v) => isNumber(v) && v >= 0 && v < 0.01, 'a number in [0, 0.01)'],
  ['bake.fps', false, (v) => isNumber(v) && v > 0 && v <= 1000, 'a number above 0 and at most 1000'],
  ['bake.augment', false, isCount, 'a non-negative integer'],
  ['bake.augment_seed', false, isCount, 'a non-negative integer'],
  ['errors', false, isObject, 'an object'],
  ['training_clips', false, isStrings, 'a list of strings'],
  ['validation_clips', false, isStrings, 'a list of strings'],
  ['skeleton', true, isObject, 'an object'],
  ['skeleton.names', true, isStrings, 'a list of strings'],
  ['animation', false, (v) => Array.isArray(v) && v.every((c) => isObject(c) && typeof c.name === 'string'
    && isNumber(c.duration)), 'a list of {name, duration}'],
  ['materials', false, (v) => Array.isArray(v) && v.every((m) => isObject(m) && typeof m.name === 'string'), 'a list of {name, ...}'],
];

// whether every number in a parsed JSON value is finite, under any key, known or not
function allFinite(value) {
  const stack = [value];  // a stack, not recursion: the document's nesting is not bounded
  while (stack.length) {
    const v = stack.pop();
    if (typeof v === 'number' && !Number.isFinite(v)) return false;
    if (v !== null && typeof v === 'object') for (const x of Object.values(v)) stack.push(x);
  }
  return true;
}

function documentOf(container, file) {
  const text = container.metadata.artprt;
  if (text === undefined) throw new PRTError(file, '__metadata__.artprt', 'is missing: not an artprt asset');
  let doc;
  try { doc = JSON.parse(text); } catch (error) { throw new PRTError(file, '__metadata__.artprt', `is not valid JSON (${String(error.message).slice(0, 80)})`); }
  if (!isObject(doc)) throw new PRTError(file, '__metadata__.artprt', 'must be a JSON object');
  // NaN and Infinity are not JSON (JSON.parse refuses them above); a number past float64's range is read as one
  if (!allFinite(doc)) throw new PRTError(file, '__metadata__.artprt', 'holds a number that is not finite');
  const version = doc.schema_version;
  if (typeof version !== 'string' || !/^(0|[1-9][0-9]{0,5})\.(0|[1-9][0-9]{0,5})$/.test(version)) {
    throw new PRTError(file, 'metadata.schema_version', `schema_version must be a string MAJOR.MINOR, got ${JSON.stringify(version)?.slice(0, 40)}`);
  }
  if (Number(version.split('.')[0]) !== SCHEMA_MAJOR) {
    throw new PRTError(file, 'metadata.schema_version', `file has schema version ${version}; this reader reads version ${SCHEMA_VERSION} (major ${SCHEMA_MAJOR}.x) only`);
  }
  return doc;
}

function* documentProblems(doc) {
  for (const [key, required, test, what] of DOCUMENT_KEYS) {
    const dot = key.lastIndexOf('.');
    const holder = dot < 0 ? doc : doc[key.slice(0, dot)];
    const leaf = key.slice(dot + 1);
    if (!isObject(holder)) continue;
    if (!Object.hasOwn(holder, leaf)) { if (required) yield [`metadata.${key}`, 'is required but missing']; }
    else if (!test(holder[leaf])) yield [`metadata.${key}`, `must be ${what}`];
  }
}

function modelGroups(tensors) {
  return MODEL_GROUPS.filter((g) => [...tensors.keys()].some((n) => groupOf(n) === g));
}

// metadata lists that must agree with the tensors' shapes
function* countProblems(doc, dims, tensors) {
  const names = doc.skeleton?.names;
  if (Array.isArray(names) && dims.get('N') !== undefined && names.length !== dims.get('N')) {
    yield ['metadata.skeleton.names', `has ${names.length} names for ${dims.get('N')} skeleton nodes`];
  }
  const clips = Array.isArray(doc.animation) ? doc.animation.length : 0;
  const beyond = clipScopes(tensors.keys()).map((s) => Number(s.split('/')[1])).filter((i) => i >= clips);
  if (beyond.length) yield ['metadata.animation', `names ${clips} clips, but there are tensors of clip ${beyond[0]}`];
  if (Array.isArray(doc.materials) && dims.get('M') !== undefined && doc.materials.length !== dims.get('M')) {
    yield ['metadata.materials', `has ${doc.materials.length} materials, mesh/base_color_factor has ${dims.get('M')}`];
  }
  const models = modelGroups(tensors);
  if (models.length && !isObject(doc.sh)) yield ['metadata.sh', 'is required with a model'];
  if (models.length && !isObject(doc.pose_features)) yield ['metadata.pose_features', 'is required with a model'];
  const count = doc.pose_features?.count;
  if (isCount(count) && dims.get('F') !== undefined && count !== dims.get('F')) {
    yield ['metadata.pose_features.count', `is ${count}, the model has F = ${dims.get('F')}`];
  }
}

// -- the checksum (§5) ---------------------------------------------------------------------------

async function checksumProblem(buffer, container) {
  const digest = container.metadata.artprt_sha256;
  if (typeof digest !== 'string' || !/^[0-9a-f]{64}$/.test(digest)) {
    return ['__metadata__.artprt_sha256', 'is missing or not 64 lowercase hex digits'];
  }
  const header = container.headerBytes;
  const needle = new TextEncoder().encode(digest);
  let at = -1;
  search: for (let i = 0; i + 64 <= header.length; i++) {
    for (let j = 0; j < 64; j++) if (header[i + j] !== needle[j]) continue search;
    at = i;
    break;
  }
  if (at < 0) return ['__metadata__.artprt_sha256', 'is not stored literally in the header'];
  const copy = new Uint8Array(buffer.slice(0));
  copy.fill(0x30, 8 + at, 8 + at + 64);  // the 64 digits read as ASCII '0' while hashing
  const actual = [...new Uint8Array(await crypto.subtle.digest('SHA-256', copy))]
    .map((b) => b.toString(16).padStart(2, '0')).join('');
  if (actual !== digest) return ['checksum', `mismatch: the file hashes to ${actual.slice(0, 16)}..., the header says ${digest.slice(0, 16)}...`];
  return null;
}

// -- decoding -----------------------------------------------------------------------------------

function halfToFloat(h) {
  const sign = h & 0x8000 ? -1 : 1;
  const exponent = (h >> 10) & 0x1f;
  const fraction = h & 0x3ff;
  if (exponent === 0) return sign * fraction * 2 ** -24;
  if (exponent === 31) return fraction ? NaN : sign * Infinity;
  return sign * (1 + fraction / 1024) * 2 ** (exponent - 15);
}

// float32 values of a model tensor: F32 as stored, F16 widened, I8 as offset + scale · q
// per column (the last axis), or per block and column for the block groups' tensors
function decode(tensors, name) {
  const t = tensors.get(name);
  if (t.dtype === 'F32') return t.data;
  if (t.dtype === 'F16') return Float32Array.from(t.data, halfToFloat);
  const scale = tensors.get(name + '.scale').data;
  const offset = tensors.get(name + '.offset').data;
  const columns = t.shape[t.shape.length - 1];
  const perBlock = match(name)[0].blockScales;
  const blockSize = perBlock ? t.data.length / Math.max(t.shape[0], 1) : Infinity;
  const out = new Float32Array(t.data.length);
  for (let i = 0; i < out.length; i++) {
    const column = i % columns;
    const at = perBlock ? Math.floor(i / blockSize) * columns + column : column;
    out[i] = offset[at] + scale[at] * t.data[i];
  }
  return out;
}

// -- the asset --------------------------------------------------------------------------------

export class PRTAsset {
  constructor(file, metadata, tensors, dims, size) {
    this.file = file;
    this.metadata = metadata;
    this.tensors = tensors;
    this.dims = dims;
    this.size = size;
    this.rig = this._rig();
    this.model = this._model();
    this.prior = this._prior();
    this.clips = this._clips();
  }

  has(name) { return this.tensors.has(name); }

  // {dtype, shape, data} of a stored tensor
  tensor(name) {
    if (!this.tensors.has(name)) throw new PRTError(this.file, name, 'is not in this asset');
    return this.tensors.get(name);
  }

  // a model tensor decoded to float32, whatever its encoding
  float32(name) { this.tensor(name); return decode(this.tensors, name); }

  get shOrder() { return this.metadata.sh?.order ?? 4; }

  // the skeleton order (asset node i is glTF node nodeIds[i]), the pose features' joints
  // (skin joints but the root, in asset order) and the palette (node and inverse bind)
  _rig() {
    const parents = this.tensor('skeleton/parents').data;
    const nodeIds = this.has('skeleton/node_ids') ? this.tensor('skeleton/node_ids').data : Uint32Array.from(parents, (_, i) => i);
    const joints = this.tensor('skeleton/joints').data;
    const depth = new Int32Array(parents.length);
    parents.forEach((p, i) => { depth[i] = p < 0 ? 0 : depth[p] + 1; });
    // the character frame's root: the skin joint nearest the scene root, ties to the lowest source index
    let root = joints.length ? joints[0] : 0;
    for (const j of joints) if (depth[j] < depth[root] || (depth[j] === depth[root] && nodeIds[j] < nodeIds[root])) root = j;
    return {
      names: this.metadata.skeleton.names,
      parents, nodeIds, joints, rootJoint: root,
      featureJoints: Array.from(joints).filter((j) => j !== root),
      restRotation: this.tensor('skeleton/rest_rotation').data,
      paletteNodes: this.tensor('skin/palette_nodes').data,
      inverseBinds: this.tensor('skin/inverse_binds').data,  // (P, 4, 4) row-major
      vertexCount: this.dims.get('V'),
    };
  }

  // the transfer model decoded (FORMAT.md §3.4–3.6), or null
  _model() {
    const order = this.shOrder;
    const features = this.metadata.pose_features;
    for (const group of BLOCK_GROUPS) {
      if (!this.has(`${group}/coefficients`)) continue;
      const d = (s) => this.dims.get(s);
      return {
        layout: group, order, kind: features.kind,
        F: d('F'), A: d('A'), B: d('B'), W: d('W'), R: d('R'), K: d('K'), C: d('C') ?? order * order,
        featureMean: this.float32(`${group}/feature_mean`),
        poseBasis: this.float32(`${group}/pose_basis`),  // (F, A)
        projection: this.float32(`${group}/projection`),  // (B, A, R)
        coefficients: this.float32(`${group}/coefficients`),  // (B, K, C, R+1)
        basis: this.float32(`${group}/basis`),  // (B, W, K)
        rows: this.tensor(`${group}/rows`).data,  // (V,)
        frames: group === 'joint_blocks' ? this.tensor('joint_blocks/frames').data : null,  // (B,)
        ...this._ranges(group),
      };
    }
    if (!this.has('model/coefficients')) return null;
    const [K, C, A1] = this.tensor('model/coefficients').shape;
    const optional = (name) => (this.has(name) ? this.float32(name) : null);
    return {
      layout: 'model', order, kind: features.kind, F: this.dims.get('F') ?? A1 - 1, A: A1 - 1, K, C, B: 1,
      featureMean: optional('model/feature_mean'),  // null: zeros
      poseBasis: optional('model/pose_basis'),  // (F, A); null: identity
      coefficients: this.float32('model/coefficients'),  // (K, C, A+1)
      vertexBasis: optional('model/vertex_basis'),  // (V, K); null: identity, K = V
      ...this._ranges('model'),
    };
  }

  // the capsule prior under the model (§3.8), or null: each capsule's palette entry, bind-space
  // ends (Q × 2 × 3) and radius, each vertex's static occlusion
  _prior() {
    if (!this.has('prior/occlusion')) return null;
    return {
      joints: this.tensor('prior/capsule_joints').data, ends: this.tensor('prior/capsule_ends').data,
      radii: this.tensor('prior/capsule_radii').data, occlusion: this.float32('prior/occlusion'),
    };
  }

  // the boxes a pose's features (2, F) and coordinates (2, A) are clamped to (§3.4); null: none
  _ranges(group) {
    const box = (name) => (this.has(`${group}/${name}`) ? this.tensor(`${group}/${name}`).data : null);
    return { featureRange: box('feature_range'), coordinateRange: box('coordinate_range') };
  }

  // the asset's clips (§3.7), channel by channel, as stored
  _clips() {
    const list = Array.isArray(this.metadata.animation) ? this.metadata.animation : [];
    return list.map((entry, i) => {
      const channels = [];
      for (const path of ['translation', 'rotation', 'scale']) {
        const prefix = `clips/${i}/${path}`;
        if (!this.has(`${prefix}/nodes`)) continue;
        const offsets = this.tensor(`${prefix}/key_offsets`).data;
        const width = PATH_WIDTH[path];
        const slice = (name, c) => (this.has(`${prefix}/${name}`)
          ? this.tensor(`${prefix}/${name}`).data.subarray(offsets[c] * width, offsets[c + 1] * width) : null);
        this.tensor(`${prefix}/nodes`).data.forEach((node, c) => {
          channels.push({
            node, path, interpolation: ['STEP', 'LINEAR', 'CUBICSPLINE'][this.tensor(`${prefix}/interpolation`).data[c]],
            times: this.tensor(`${prefix}/times`).data.subarray(offsets[c], offsets[c + 1]),
            values: slice('values', c), inTangents: slice('in_tangents', c), outTangents: slice('out_tangents', c),
          });
        });
      }
      return { name: entry.name, duration: entry.duration, channels };
    });
  }
}

// Read a .prt from its bytes. Every check of FORMAT.md §1.2, §3 and §6 runs first, and with
// verify (the default, as the Python runtime loads) the value scans and the checksum too.
export async function readPRT(buffer, file = 'asset.prt', { verify = true } = {}) {
  if (buffer instanceof Uint8Array) buffer = buffer.buffer.slice(buffer.byteOffset, buffer.byteOffset + buffer.byteLength);
  const container = parseContainer(buffer, file);
  const doc = documentOf(container, file);
  const order = Number.isInteger(doc.sh?.order) && doc.sh.order > 0 && doc.sh.order <= 16 ? doc.sh.order : null;
  const dims = new Dims();
  const first = (problems) => { const next = problems.next(); if (!next.done) throw new PRTError(file, ...next.value); };
  first(documentProblems(doc));  // in format/asset.py's order, so both readers name the same field first
  const models = modelGroups(container.tensors);
  if (models.length > 1) throw new PRTError(file, models[0], `an asset holds one transfer model, got ${models.map((g) => g + '/').join(', ')}`);
  first(schemaProblems(container.tensors, order, dims));
  first(indexProblems(container.tensors, dims));
  first(countProblems(doc, dims, container.tensors));
  if (verify) {
    first(valueProblems(container.tensors));
    const problem = await checksumProblem(buffer, container);
    if (problem) throw new PRTError(file, ...problem);
  }
  return new PRTAsset(file, doc, container.tensors, dims, buffer.byteLength);
}

export async function loadPRT(url, options) {
  const response = await fetch(url);
  const file = decodeURIComponent(String(url).split('/').pop() || String(url));
  if (!response.ok) throw new PRTError(file, '', `cannot fetch (HTTP ${response.status})`);
  return readPRT(await response.arrayBuffer(), file, options);
}
