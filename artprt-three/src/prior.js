// The capsule prior under the transfer model (FORMAT.md §3.8) on the CPU: each frame, an
// instance's capsules posed from its joints' world matrices (what the vertex shader reads,
// shader.js); and, for radiance() and the rest pose's occlusion only, the prior's part of
// every vertex's irradiance, skinned and summed as runtime/prior.py and skinning.py do.

import { clampedCosineBands, shBasis, shNormalization } from './sh.js';

const TINY = 1e-12;
// a capsule's share fades in over this many radii off its surface (FORMAT.md 3.8, runtime/prior.py's FADE)
export const FADE = 0.5;

export class PRTPrior {
  constructor(asset) {
    const prior = asset.prior, rig = asset.rig;
    this.asset = asset;
    this.prior = prior;
    this.count = prior.radii.length;  // Q
    this.order = asset.shOrder;
    this.rig = rig;
    const joints = asset.tensor('skin/joints'), weights = asset.tensor('skin/weights');
    this.influences = joints.shape[1];
    this.joints = joints.data;
    this.weights = weights.dtype === 'U16' ? Float32Array.from(weights.data, (w) => w / 65535) : weights.data;
    this._matrix = new Float64Array(12);
  }

  // the 3×4 joint matrix (row-major) of palette entry `entry`: world (column-major, N × 16)
  // of its node × its inverse bind (row-major)
  jointMatrix(world, entry, out = this._matrix) {
    const g = 16 * this.rig.paletteNodes[entry], b = this.rig.inverseBinds, at = 16 * entry;
    for (let r = 0; r < 3; r++) {
      for (let c = 0; c < 4; c++) {
        out[4 * r + c] = world[g + r] * b[at + c] + world[g + 4 + r] * b[at + 4 + c]
          + world[g + 8 + r] * b[at + 8 + c] + world[g + 12 + r] * b[at + 12 + c];
      }
    }
    return out;
  }

  // every capsule posed under the nodes' world matrices (N × 16, column-major), Q × 8: end
  // a, radius, end b, palette entry; the radius scaled by |det M₃ₓ₃|^(1/3), as Capsules.posed
  pose(world, out = new Float32Array(8 * this.count)) {
    const { joints, ends, radii } = this.prior;
    for (let c = 0; c < this.count; c++) {
      const m = this.jointMatrix(world, joints[c]);
      for (let e = 0; e < 2; e++) {
        const x = ends[6 * c + 3 * e], y = ends[6 * c + 3 * e + 1], z = ends[6 * c + 3 * e + 2];
        for (let r = 0; r < 3; r++) out[8 * c + 4 * e + r] = m[4 * r] * x + m[4 * r + 1] * y + m[4 * r + 2] * z + m[4 * r + 3];
      }
      out[8 * c + 3] = radii[c] * Math.cbrt(Math.abs(det3(m)));
      out[8 * c + 7] = joints[c];
    }
    return out;
  }

  // skinned positions and unit normals (V × 3 each) under the nodes' world matrices, as
  // runtime/skinning.py: the weighted joint matrix, normals by its sign-corrected cofactor,
  // a flat triangle's corners its posed face's normal (turned round under a mirrored joint)
  skin(world) {
    const V = this.rig.vertexCount, I = this.influences, P = this.rig.paletteNodes.length;
    const palette = new Float64Array(12 * P);
    for (let e = 0; e < P; e++) palette.set(this.jointMatrix(world, e), 12 * e);
    const bind = this.asset.tensor('mesh/positions').data, bindNormals = this.asset.tensor('mesh/normals').data;
    const positions = new Float64Array(3 * V), normals = new Float64Array(3 * V), m = new Float64Array(12);
    for (let v = 0; v < V; v++) {
      m.fill(0);
      for (let i = 0; i < I; i++) {
        const w = this.weights[v * I + i];
        if (w === 0) continue;
        const at = 12 * this.joints[v * I + i];
        for (let k = 0; k < 12; k++) m[k] += w * palette[at + k];
      }
      const [x, y, z] = [bind[3 * v], bind[3 * v + 1], bind[3 * v + 2]];
      for (let r = 0; r < 3; r++) positions[3 * v + r] = m[4 * r] * x + m[4 * r + 1] * y + m[4 * r + 2] * z + m[4 * r + 3];
      const n = cofactorTimes(m, bindNormals[3 * v], bindNormals[3 * v + 1], bindNormals[3 * v + 2]);
      const length = Math.hypot(...n) || 1;
      for (let r = 0; r < 3; r++) normals[3 * v + r] = n[r] / length;
    }
    if (this.asset.has('mesh/flat_triangles')) this._flatNormals(palette, positions, normals);
    return { positions, normals };
  }

  _flatNormals(palette, positions, normals) {
    const triangles = this.asset.tensor('mesh/triangles').data, I = this.influences;
    for (const t of this.asset.tensor('mesh/flat_triangles').data) {
      const [a, b, c] = [triangles[3 * t], triangles[3 * t + 1], triangles[3 * t + 2]];
      const e1 = [0, 1, 2].map((r) => positions[3 * b + r] - positions[3 * a + r]);
      const e2 = [0, 1, 2].map((r) => positions[3 * c + r] - positions[3 * a + r]);
      const face = [e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]];
      const length = Math.hypot(...face);
      if (length === 0) continue;  // no area: its corners keep their skinned normals
      let heaviest = 0;  // corner a's heaviest joint, the first of equals
      for (let i = 1; i < I; i++) if (this.weights[a * I + i] > this.weights[a * I + heaviest]) heaviest = i;
      const sign = det3(palette.subarray(12 * this.joints[a * I + heaviest])) < 0 ? -1 : 1;
      for (const v of [a, b, c]) for (let r = 0; r < 3; r++) normals[3 * v + r] = sign * face[r] / length;
    }
  }

  // add occlusion · (A(n) − H(v)) · L to every vertex's irradiance (V × 3) under world RGB
  // SH `light` (order² × 3), the vertices skinned and the capsules posed by `world`
  addIrradiance(world, light, out) {
    const order = this.order, size = order * order, { positions, normals } = this.skin(world);
    const capsules = this.pose(world), norm = shNormalization(order), lobe = clampedCosineBands(order);
    const y = new Float64Array(size), hidden = new Float64Array(size), bands = new Float64Array(order);
    const seen = [];
    for (let v = 0; v < this.rig.vertexCount; v++) {
      const p = [positions[3 * v], positions[3 * v + 1], positions[3 * v + 2]];
      const n = [normals[3 * v], normals[3 * v + 1], normals[3 * v + 2]];
      seen.length = 0;
      let sum = 0, logs = 0;
      for (let c = 0; c < this.count; c++) {
        if (this.skinnedTo(v, capsules[8 * c + 7])) continue;
        const found = nearestSphere(p, capsules, c);
        if (found === null) continue;  // inside it: unseen
        const [u, ratio] = found;
        const f = sphereFormFactor(n[0] * u[0] + n[1] * u[1] + n[2] * u[2], ratio) * Math.min(1, (ratio - 1) / FADE);
        seen.push([f, u, ratio]);
        sum += f;
        logs += Math.log1p(-Math.min(f, 1 - 1e-9));
      }
      hidden.fill(0);
      const share = sum > 0 ? -Math.expm1(logs) / sum : 0;  // s = (1 − Π(1 − F)) / ΣF
      for (const [f, u, ratio] of seen) {
        capBands(Math.sqrt(Math.max(1 - 1 / (ratio * ratio), 0)), order, bands);
        shBasis(u[0], u[1], u[2], order, y, 0, norm);
        for (let l = 0; l < order; l++) for (let k = l * l; k < (l + 1) * (l + 1); k++) hidden[k] += Math.PI * f * share * bands[l] * y[k];
      }
      shBasis(n[0], n[1], n[2], order, y, 0, norm);
      const occlusion = this.prior.occlusion[v];
      for (let l = 0; l < order; l++) {
        for (let k = l * l; k < (l + 1) * (l + 1); k++) {
          const t = occlusion * (lobe[l] * y[k] - hidden[k]);
          for (let ch = 0; ch < 3; ch++) out[3 * v + ch] += t * light[3 * k + ch];
        }
      }
    }
    return out;
  }

  // whether vertex v is skinned (weight > 0) to palette entry `joint`: it does not see that bone's capsule
  skinnedTo(v, joint) {
    const I = this.influences;
    for (let i = 0; i < I; i++) if (this.joints[v * I + i] === joint && this.weights[v * I + i] > 0) return true;
    return false;
  }

  // every node's world matrix (N × 16, column-major) in the rest pose, the scene's roots at the origin
  restWorld() {
    const parents = this.rig.parents, N = parents.length, world = new Float64Array(16 * N);
    const t = this.asset.tensor('skeleton/rest_translation').data, q = this.rig.restRotation;
    const s = this.asset.tensor('skeleton/rest_scale').data;
    for (let i = 0; i < N; i++) {
      const [x, y, z, w] = [q[4 * i], q[4 * i + 1], q[4 * i + 2], q[4 * i + 3]];
      const r = [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)];
      const local = new Float64Array(16);  // column-major T · R · S
      for (let c = 0; c < 3; c++) for (let row = 0; row < 3; row++) local[4 * c + row] = r[3 * row + c] * s[3 * i + c];
      local.set([t[3 * i], t[3 * i + 1], t[3 * i + 2], 1], 12);
      if (parents[i] < 0) world.set(local, 16 * i);
      else {
        const p = 16 * parents[i];
        for (let c = 0; c < 4; c++) {
          for (let row = 0; row < 4; row++) {
            world[16 * i + 4 * c + row] = world[p + row] * local[4 * c] + world[p + 4 + row] * local[4 * c + 1]
              + world[p + 8 + row] * local[4 * c + 2] + world[p + 12 + row] * local[4 * c + 3];
          }
        }
      }
    }
    return world;
  }
}

// det of the 3×3 block of a 3×4 row-major matrix
function det3(m) {
  return m[0] * (m[5] * m[10] - m[6] * m[9]) - m[1] * (m[4] * m[10] - m[6] * m[8]) + m[2] * (m[4] * m[9] - m[5] * m[8]);
}

// the sign-corrected cofactor of a 3×4 row-major matrix's 3×3 block times (x, y, z): columns
// c₁×c₂, c₂×c₀, c₀×c₁, turned round where the determinant is negative
function cofactorTimes(m, x, y, z) {
  const col = (c) => [m[c], m[4 + c], m[8 + c]];
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
  const [c0, c1, c2] = [col(0), col(1), col(2)];
  const a = cross(c1, c2), b = cross(c2, c0), c = cross(c0, c1);
  const sign = c0[0] * a[0] + c0[1] * a[1] + c0[2] * a[2] < 0 ? -1 : 1;
  return [0, 1, 2].map((r) => sign * (a[r] * x + b[r] * y + c[r] * z));
}

// [u, h] for capsule c of posed capsules (Q × 8) seen from p: the unit direction to the
// segment's nearest point and its distance over the radius; null when p is inside
function nearestSphere(p, capsules, c) {
  const at = 8 * c, a = [capsules[at], capsules[at + 1], capsules[at + 2]];
  const axis = [capsules[at + 4] - a[0], capsules[at + 5] - a[1], capsules[at + 6] - a[2]];
  const length2 = Math.max(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2], TINY);
  const along = Math.min(1, Math.max(0, ((p[0] - a[0]) * axis[0] + (p[1] - a[1]) * axis[1] + (p[2] - a[2]) * axis[2]) / length2));
  const to = [0, 1, 2].map((r) => a[r] + along * axis[r] - p[r]);
  const d = Math.hypot(...to), ratio = d / Math.max(capsules[at + 3], TINY);
  return ratio > 1 ? [to.map((x) => x / d), ratio] : null;
}

// the share of a point's cosine-weighted hemisphere a sphere covers (capsules.sphere_form_factor)
function sphereFormFactor(k, ratio) {
  const h2 = ratio * ratio, k2 = 1 - h2 * k * k;
  if (!(k2 > 0)) return Math.max(k, 0) / h2;
  const root = Math.sqrt(Math.max(h2 - 1, TINY));
  const across = k * Math.acos(Math.min(1, Math.max(-1, -k * root / Math.sqrt(Math.max(1 - k * k, TINY)))));
  return ((across - Math.sqrt(k2) * root) / h2 + Math.atan(Math.sqrt(k2) / root)) / Math.PI;
}

// g_l of a cap of half-angle α (FORMAT.md 3.8): (1 + cos α) P′_l(cos α) / (l (l + 1)), g_0 = 1
function capBands(c, order, out) {
  let p0 = 1, p1 = c, slope = 1;  // P_{l−1}, P_l and P′_l from l = 1
  out[0] = 1;
  for (let l = 1; l < order; l++) {
    out[l] = (1 + c) * slope / (l * (l + 1));
    const next = ((2 * l + 1) * c * p1 - l * p0) / (l + 1);
    slope = (l + 1) * p1 + c * slope;
    p0 = p1;
    p1 = next;
  }
  return out;
}
