// The per-frame work of artprt's GPU path in JavaScript, on a PRTAsset (prt.js): pose
// features from the joints' local rotations, the light turned into each block's frame,
// and the block weights W_b = L_bᵀ · Z_b (pose and light folded), the same arithmetic as
// runtime/features.py, runtime/joint_frames.py and runtime/transfer_model.py. The vertex
// shader then sums each vertex's row of the vertex basis against its block's weights;
// radiance() does that sum on the CPU, for the exposure and for tests. With a capsule prior
// (prior.js) the frame also poses the capsules the shader adds the prior with.

import { PRTPrior } from './prior.js';
import { LightTurner } from './sh.js';

const DEGENERATE = 1e-12;  // a joint column shorter than this has no direction (a joint scaled to nothing)

export class PRTFrame {
  constructor(asset, turner = null) {
    const model = asset.model;
    if (!model) throw new Error(`${asset.file}: has no transfer model (export it with artprt export)`);
    this.asset = asset;
    this.model = model;
    this.rig = asset.rig;
    this.order = model.order;
    this.size = this.order * this.order;
    this.turner = turner ?? new LightTurner(this.order);  // one can serve many frames
    const joints = this.rig.featureJoints.length;
    this.features = new Float64Array(model.F);
    if (this.features.length !== { matrix: 9, quaternion: 3, euler: 3 }[model.kind] * joints) {
      throw new Error(`${asset.file}: ${model.F} pose features for ${joints} joints of kind ${model.kind}`);
    }
    this.coordinates = new Float64Array(model.A);
    // one light per block frame: the palette entries the blocks use, or the character frame
    this.entries = model.frames ? [...new Set(model.frames)].sort((a, b) => a - b) : [];
    this.entryLights = new Map(this.entries.map((e) => [e, new Float64Array(this.size * 3)]));
    this.characterLight = new Float64Array(this.size * 3);
    this.worldLight = new Float64Array(this.size * 3);
    this.weights = new Float32Array(model.B * 3 * model.K);  // (B, 3, K), as Instances.weights[:, i]
    this._reduced = new Float64Array(model.K * model.C);
    this._x = new Float64Array((model.R ?? model.A) + 1);
    this.albedoOverPi = vertexAlbedo(asset).map((a) => a / Math.PI);
    this.prior = asset.prior ? new PRTPrior(asset) : null;
    this.capsules = this.prior ? new Float32Array(8 * this.prior.count) : null;  // posed: (Q, 8), as the shader reads them
    this.world = null;  // the last update's world matrices
  }

  // The block weights of a pose under a world light. rotations: every skeleton node's
  // local rotation (x, y, z, w), asset order (N × 4); world: every node's world matrix,
  // column-major (N × 16, three.js's Matrix4.elements); light: world RGB SH (order² × 3,
  // coefficient-major, truncated or zero-padded).
  update(rotations, world, light) {
    this.worldLight.fill(0);
    this.worldLight.set(light.subarray ? light.subarray(0, Math.min(light.length, this.size * 3)) : light.slice(0, this.size * 3));
    this.poseFeatures(rotations);
    this.lights(world);
    this.fold();
    this.world = world;
    if (this.prior) this.prior.pose(world, this.capsules);
    return this.weights;
  }

  // features of the skin joints but the root: q = q_rest⁻¹ · q_local, as R(q) − I row by
  // row, (x, y, z) of q with w ≥ 0, or intrinsic X-Y-Z Euler angles (FORMAT.md §3.4)
  poseFeatures(rotations) {
    const rest = this.rig.restRotation, f = this.features, kind = this.model.kind;
    this.rig.featureJoints.forEach((node, i) => {
      const [x, y, z, w] = quatMultiply(-rest[4 * node], -rest[4 * node + 1], -rest[4 * node + 2], rest[4 * node + 3],
        rotations[4 * node], rotations[4 * node + 1], rotations[4 * node + 2], rotations[4 * node + 3]);
      if (kind === 'quaternion') {
        const s = w < 0 ? -1 : 1;
        f[3 * i] = s * x; f[3 * i + 1] = s * y; f[3 * i + 2] = s * z;
        return;
      }
      const r = quatToMatrix(x, y, z, w);
      if (kind === 'matrix') {
        for (let k = 0; k < 9; k++) f[9 * i + k] = r[k] - (k % 4 === 0 ? 1 : 0);
      } else {
        f[3 * i] = Math.atan2(-r[5], r[8]);
        f[3 * i + 1] = Math.asin(Math.min(1, Math.max(-1, r[2])));
        f[3 * i + 2] = Math.atan2(-r[1], r[0]);
      }
    });
    return f;
  }

  // the world light in each block frame's directions: L_j(ω) = L(R_j ω), with R_j the
  // Gram–Schmidt frame of joint matrix G · inverse bind (FORMAT.md §3.6); the character
  // frame's (the root joint's polar rotation) for a model without joint frames
  lights(world) {
    const binds = this.rig.inverseBinds, nodes = this.rig.paletteNodes;
    const joint = new Float64Array(9);
    for (const entry of this.entries) {
      const g = world.subarray(16 * nodes[entry], 16 * nodes[entry] + 16);
      const b = binds.subarray(16 * entry, 16 * entry + 16);
      for (let r = 0; r < 3; r++) {  // the 3×3 block of G · B (G column-major, B row-major)
        for (let c = 0; c < 3; c++) joint[3 * r + c] = g[r] * b[c] + g[4 + r] * b[4 + c] + g[8 + r] * b[8 + c] + g[12 + r] * b[12 + c];
      }
      this.turner.turn(this.worldLight, gramSchmidt(joint), this.entryLights.get(entry));
    }
    const root = world.subarray(16 * this.rig.rootJoint, 16 * this.rig.rootJoint + 16);
    const block = [root[0], root[4], root[8], root[1], root[5], root[9], root[2], root[6], root[10]];
    this.turner.turn(this.worldLight, polarRotation(block), this.characterLight);
  }

  // W_b[c, k] = Σ_s L_b[s, c] Z_b[k, s] with Z_b = coefficients[b] · [1, projection[b]ᵀ a],
  // a = pose_basisᵀ (f − feature_mean); the global model is one block (FORMAT.md §3.4–3.6)
  fold() {
    const m = this.model, f = this.features, a = this.coordinates, C = m.C, K = m.K;
    for (let j = 0; j < m.A; j++) {
      let s = 0;
      for (let i = 0; i < m.F; i++) {
        const centred = clampTo(m.featureRange, i, m.F, f[i]) - (m.featureMean ? m.featureMean[i] : 0);
        s += m.poseBasis ? m.poseBasis[i * m.A + j] * centred : (i === j ? centred : 0);
      }
      a[j] = clampTo(m.coordinateRange, j, m.A, s);  // a pose beyond the training poses: clamped to their boxes (§3.4)
    }
    const x = this._x, z = this._reduced;
    x[0] = 1;
    const blocks = m.layout === 'model' ? 1 : m.B;
    const terms = m.layout === 'model' ? m.A + 1 : m.R + 1;
    for (let b = 0; b < blocks; b++) {
      if (m.layout === 'model') x.set(a, 1);
      else {
        for (let r = 0; r < m.R; r++) {
          let s = 0;
          for (let j = 0; j < m.A; j++) s += m.projection[(b * m.A + j) * m.R + r] * a[j];
          x[1 + r] = s;
        }
      }
      const coefficients = m.coefficients, base = b * K * C * terms;
      for (let kc = 0; kc < K * C; kc++) {
        let s = 0;
        const at = base + kc * terms;
        for (let j = 0; j < terms; j++) s += coefficients[at + j] * x[j];
        z[kc] = s;
      }
      const light = m.frames ? this.entryLights.get(m.frames[b]) : this.characterLight;
      for (let c = 0; c < 3; c++) {
        for (let k = 0; k < K; k++) {
          let s = 0;
          for (let i = 0; i < C; i++) s += light[3 * i + c] * z[k * C + i];
          this.weights[(b * 3 + c) * K + k] = s;
        }
      }
    }
    return this.weights;
  }

  // each vertex's block and row of its block's basis, in asset vertex order: the shader's
  // inputs ({block: Uint32Array(V), basis: Float32Array(V × K)}); null for the full model,
  // whose weights are per vertex already
  vertexRows() {
    const m = this.model, V = this.rig.vertexCount;
    if (m.layout === 'model') {
      return m.vertexBasis ? { block: new Uint32Array(V), basis: m.vertexBasis } : null;
    }
    const block = new Uint32Array(V), basis = new Float32Array(V * m.K);
    for (let v = 0; v < V; v++) {
      const slot = m.rows[v], b = Math.floor(slot / m.W);
      block[v] = b;
      basis.set(m.basis.subarray(slot * m.K, slot * m.K + m.K), v * m.K);
    }
    return { block, basis };
  }

  // albedo/π · (Σ_k B[v, k] W[b_v, k] + the prior's T·L) of every vertex (V × 3), as Character.shade
  radiance(out = new Float32Array(this.rig.vertexCount * 3)) {
    const rows = this._rows ??= this.vertexRows();
    const K = this.model.K, w = this.weights, albedo = this.albedoOverPi;
    const prior = this.prior ? this.prior.addIrradiance(this.world, this.worldLight, new Float64Array(out.length)) : null;
    for (let v = 0; v < this.rig.vertexCount; v++) {
      for (let c = 0; c < 3; c++) {
        let s = prior ? prior[3 * v + c] : 0;
        if (rows === null) s += w[c * K + v];
        else {
          const at = (rows.block[v] * 3 + c) * K;
          for (let k = 0; k < K; k++) s += rows.basis[v * K + k] * w[at + k];
        }
        out[3 * v + c] = albedo[3 * v + c] * s;
      }
    }
    return out;
  }

  // cosine-weighted ambient occlusion of the rest pose (V), 1 = open: the transfer's l = 0
  // coefficient (the prior's included) over the unshadowed lobe's, √π / 2 (rotations leave
  // band 0 alone, so any frame gives it); what static AO, the baseline games ship, multiplies
  // unshadowed light by
  restOcclusion() {
    const saved = new Float64Array(this.worldLight);
    this.features.fill(0);  // the rest pose: every joint at its rest rotation
    this.worldLight.fill(0);
    this.worldLight[0] = this.worldLight[1] = this.worldLight[2] = 1;  // picks each vertex's l = 0 coefficient
    this.entryLights.forEach((light) => light.set(this.worldLight));
    this.characterLight.set(this.worldLight);
    this.fold();
    const rows = this.vertexRows(), K = this.model.K, V = this.rig.vertexCount;
    const occlusion = new Float32Array(V);
    const prior = this.prior ? this.prior.addIrradiance(this.prior.restWorld(), this.worldLight, new Float64Array(3 * V)) : null;
    for (let v = 0; v < V; v++) {
      let s = prior ? prior[3 * v] : 0;
      if (rows === null) s += this.weights[v];
      else for (let k = 0; k < K; k++) s += rows.basis[v * K + k] * this.weights[rows.block[v] * 3 * K + k];
      occlusion[v] = Math.min(1, Math.max(0, s / (Math.sqrt(Math.PI) / 2)));
    }
    this.worldLight.set(saved);
    return occlusion;
  }
}

// linear RGB base colour factor of each vertex's material, 1 where none (V × 3)
export function vertexAlbedo(asset) {
  const V = asset.rig.vertexCount, out = new Float64Array(3 * V).fill(1);
  if (!asset.has('mesh/base_color_factor') || !asset.has('mesh/material_index')) return out;
  const factors = asset.tensor('mesh/base_color_factor').data, material = asset.tensor('mesh/material_index').data;
  for (let v = 0; v < V; v++) if (material[v] >= 0) for (let c = 0; c < 3; c++) out[3 * v + c] = factors[4 * material[v] + c];
  return out;
}

// x clamped to [lows[at], highs[at]] of a (2, count) box (lows, then highs); x itself without one
function clampTo(box, at, count, x) {
  return box ? Math.min(Math.max(x, box[at]), box[count + at]) : x;
}

function quatMultiply(ax, ay, az, aw, bx, by, bz, bw) {
  return [aw * bx + bw * ax + ay * bz - az * by, aw * by + bw * ay + az * bx - ax * bz,
    aw * bz + bw * az + ax * by - ay * bx, aw * bw - ax * bx - ay * by - az * bz];
}

// row by row, as runtime/transforms.py's quat_to_matrix
function quatToMatrix(x, y, z, w) {
  return [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
    2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
    2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)];
}

// the rotation [x y z] (row by row) of a 3×3 block's first two columns (nine numbers,
// row by row): x = c₀/|c₀|, y = c₁ − (x·c₁) x normalized, z = x × y; the identity where
// either is shorter than DEGENERATE
function gramSchmidt(a) {
  let x = [a[0], a[3], a[6]];
  const c1 = [a[1], a[4], a[7]];
  const xl = Math.hypot(...x);
  x = x.map((v) => v / Math.max(xl, DEGENERATE));
  const d = x[0] * c1[0] + x[1] * c1[1] + x[2] * c1[2];
  let y = c1.map((v, i) => v - d * x[i]);
  const yl = Math.hypot(...y);
  if (xl < DEGENERATE || yl < DEGENERATE) return [1, 0, 0, 0, 1, 0, 0, 0, 1];
  y = y.map((v) => v / yl);
  const z = [x[1] * y[2] - x[2] * y[1], x[2] * y[0] - x[0] * y[2], x[0] * y[1] - x[1] * y[0]];
  return [x[0], y[0], z[0], x[1], y[1], z[1], x[2], y[2], z[2]];
}

// the polar factor (closest rotation) of a 3×3 block, nine numbers row by row, by Newton's
// iteration X ← (γX + (γX)⁻ᵀ)/2 with γ = |det X|^(−1/3), as runtime/transforms.py. A
// mirrored root (det < 0), which the Python runtime turns into a rotation by the SVD,
// gets a reflection here (not handled)
function polarRotation(block) {
  let x = block.slice();
  for (let step = 0; step < 20; step++) {
    const det = x[0] * (x[4] * x[8] - x[5] * x[7]) - x[1] * (x[3] * x[8] - x[5] * x[6]) + x[2] * (x[3] * x[7] - x[4] * x[6]);
    if (Math.abs(det) < 1e-300) return [1, 0, 0, 0, 1, 0, 0, 0, 1];
    const g = Math.cbrt(1 / Math.abs(det));
    // (γX)⁻ᵀ = cofactor(X) / (γ det X)
    const cof = [x[4] * x[8] - x[5] * x[7], x[5] * x[6] - x[3] * x[8], x[3] * x[7] - x[4] * x[6],
      x[2] * x[7] - x[1] * x[8], x[0] * x[8] - x[2] * x[6], x[1] * x[6] - x[0] * x[7],
      x[1] * x[5] - x[2] * x[4], x[2] * x[3] - x[0] * x[5], x[0] * x[4] - x[1] * x[3]];
    x = x.map((v, i) => (g * v + cof[i] / (g * det)) / 2);
  }
  return x;
}
