// Real spherical harmonics in artprt's convention (ARCHITECTURE.md): orthonormal, no
// Condon–Shortley phase, k = l² + l + m, Y₁,₋₁ ∝ y, Y₁,₀ ∝ z, Y₁,₁ ∝ x; and the turn of
// an SH light by a rotation, which every joint frame needs once per frame.

function factorial(n) { let f = 1; for (let i = 2; i <= n; i++) f *= i; return f; }

// K_l^m (·√2 for m ≠ 0), indexed [l * order + m]: the factors of the basis polynomials
export function shNormalization(order) {
  const k = new Float64Array(order * order);
  for (let l = 0; l < order; l++) {
    for (let m = 0; m <= l; m++) {
      k[l * order + m] = Math.sqrt((2 * l + 1) / (4 * Math.PI) * factorial(l - m) / factorial(l + m)) * (m ? Math.SQRT2 : 1);
    }
  }
  return k;
}

// Y_k of the unit direction (x, y, z) into out[at … at + order²): the associated-Legendre
// recurrence in z with sinᵐθ folded into Re/Im (x + iy)ᵐ, as runtime/sh.py does
export function shBasis(x, y, z, order, out, at = 0, norm = shNormalization(order)) {
  let cosM = 1, sinM = 0, diagonal = 1;
  for (let m = 0; m < order; m++) {
    if (m) {
      const c = x * cosM - y * sinM;
      sinM = x * sinM + y * cosM;
      cosM = c;
      diagonal *= 2 * m - 1;
    }
    let previous = 0, q = diagonal;
    for (let l = m; l < order; l++) {
      if (l === m + 1) { previous = q; q = (2 * m + 1) * z * q; }
      else if (l > m + 1) { const next = ((2 * l - 1) * z * q - (l + m - 1) * previous) / (l - m); previous = q; q = next; }
      const value = norm[l * order + m] * q;
      if (m === 0) out[at + l * l + l] = value;
      else { out[at + l * l + l + m] = value * cosM; out[at + l * l + l - m] = value * sinM; }
    }
  }
  return out;
}

// A_l: ∫ max(0, n·ω) Y_lm(ω) dω = A_l Y_lm(n): π, 2π/3, π/4, 0, −π/24, …
export function clampedCosineBands(order) {
  const bands = new Float64Array(order);
  bands[0] = Math.PI;
  if (order > 1) bands[1] = 2 * Math.PI / 3;
  for (let l = 2; l < order; l += 2) {
    bands[l] = 2 * Math.PI * (-1) ** (l / 2 - 1) / ((l + 2) * (l - 1)) * factorial(l) / (2 ** l * factorial(l / 2) ** 2);
  }
  return bands;
}

// [l * order + m] = A_l K_l^m (√2 for m > 0): what the unshadowed shader sums
export function clampedCosineFactors(order) {
  const norm = shNormalization(order);
  const bands = clampedCosineBands(order);
  return Array.from(norm, (k, i) => k * bands[Math.floor(i / order)]);
}

// Solve the (n × n) system a · x = b (row-major, b with `columns` columns) in place by
// Gaussian elimination with partial pivoting; returns x in b.
function solve(a, b, n, columns) {
  for (let i = 0; i < n; i++) {
    let pivot = i;
    for (let r = i + 1; r < n; r++) if (Math.abs(a[r * n + i]) > Math.abs(a[pivot * n + i])) pivot = r;
    for (let c = 0; c < n; c++) [a[i * n + c], a[pivot * n + c]] = [a[pivot * n + c], a[i * n + c]];
    for (let c = 0; c < columns; c++) [b[i * columns + c], b[pivot * columns + c]] = [b[pivot * columns + c], b[i * columns + c]];
    for (let r = 0; r < n; r++) {
      if (r === i) continue;
      const f = a[r * n + i] / a[i * n + i];
      if (f === 0) continue;
      for (let c = i; c < n; c++) a[r * n + c] -= f * a[i * n + c];
      for (let c = 0; c < columns; c++) b[r * columns + c] -= f * b[i * columns + c];
    }
  }
  for (let i = 0; i < n; i++) for (let c = 0; c < columns; c++) b[i * columns + c] /= a[i * n + i];
  return b;
}

// Turns SH lights by rotations. A rotated band-l function is again a band-l function,
// so it is fixed exactly by its values at 2l + 1 or more generic directions: the light
// L(M ω) is sampled at order² Fibonacci-sphere probes (the directions runtime/sh.py
// fits its quarter turn on) and projected back band by band with each band's
// least-squares inverse, computed once. Exact to rounding, at any order, and with no
// convention of its own: it uses only shBasis.
export class LightTurner {
  constructor(order) {
    this.order = order;
    const size = order * order;
    this.norm = shNormalization(order);
    this.count = size;
    this.probes = new Float64Array(3 * size);
    for (let p = 0; p < size; p++) {
      const k = p + 0.5;
      const z = 1 - 2 * k / size;
      const phi = k * Math.PI * (3 - Math.sqrt(5));
      const r = Math.sqrt(1 - z * z);
      this.probes.set([r * Math.cos(phi), r * Math.sin(phi), z], 3 * p);
    }
    const basis = new Float64Array(size * size);  // [p, k]
    for (let p = 0; p < size; p++) shBasis(this.probes[3 * p], this.probes[3 * p + 1], this.probes[3 * p + 2], order, basis, p * size, this.norm);
    // per band: the (2l+1, P) matrix (YᵀY)⁻¹Yᵀ of its columns
    this.inverses = [];
    for (let l = 0; l < order; l++) {
      const w = 2 * l + 1, first = l * l;
      const normal = new Float64Array(w * w), right = new Float64Array(w * size);
      for (let i = 0; i < w; i++) {
        for (let j = 0; j < w; j++) {
          let s = 0;
          for (let p = 0; p < size; p++) s += basis[p * size + first + i] * basis[p * size + first + j];
          normal[i * w + j] = s;
        }
        for (let p = 0; p < size; p++) right[i * size + p] = basis[p * size + first + i];
      }
      this.inverses.push(solve(normal, right, w, size));
    }
    this._turned = new Float64Array(size * size);
    this._values = new Float64Array(size * 3);
  }

  // out (order² × 3, RGB columns) = the SH of ω ↦ light(M ω), for the 3×3 matrix M given
  // row by row in m (nine numbers); light is order² × 3 too
  turn(light, m, out) {
    const size = this.count, order = this.order, probes = this.probes, turned = this._turned, values = this._values;
    for (let p = 0; p < size; p++) {
      const x = probes[3 * p], y = probes[3 * p + 1], z = probes[3 * p + 2];
      shBasis(m[0] * x + m[1] * y + m[2] * z, m[3] * x + m[4] * y + m[5] * z, m[6] * x + m[7] * y + m[8] * z,
        order, turned, p * size, this.norm);
    }
    for (let l = 0; l < order; l++) {
      const w = 2 * l + 1, first = l * l, inverse = this.inverses[l];
      for (let p = 0; p < size; p++) {  // the band's part of the turned light at each probe
        let r = 0, g = 0, b = 0;
        for (let k = first; k < first + w; k++) {
          const y = turned[p * size + k];
          r += y * light[3 * k]; g += y * light[3 * k + 1]; b += y * light[3 * k + 2];
        }
        values[3 * p] = r; values[3 * p + 1] = g; values[3 * p + 2] = b;
      }
      for (let i = 0; i < w; i++) {
        let r = 0, g = 0, b = 0;
        for (let p = 0; p < size; p++) {
          const f = inverse[i * size + p];
          r += f * values[3 * p]; g += f * values[3 * p + 1]; b += f * values[3 * p + 2];
        }
        const k = first + i;
        out[3 * k] = r; out[3 * k + 1] = g; out[3 * k + 2] = b;
      }
    }
    return out;
  }
}
