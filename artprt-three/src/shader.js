// The GLSL artprt adds to a three.js material through onBeforeCompile: after three.js's
// own skinning, each vertex sums its row of the vertex basis against its block's weights
// (one texture holds every instance's weights) and adds the capsule prior (the posed
// capsules in another), or takes unshadowed light for comparison; the fragment shader
// multiplies the base colour (factor and texture) by it.

// Σ_k A_l Y_k(n) L_k by sh.js's recurrence: the unshadowed draw that artprt replaces.
// runtime/render.py has the same function; tests/test_web.py runs both on the same
// normals and lights and holds them to one output.
export const UNSHADOWED_GLSL = /* glsl */ `
vec3 prtUnshadowed(vec3 n) {
  vec3 sum = vec3(0.0);
  float cosM = 1.0, sinM = 0.0, diagonal = 1.0;
  for (int m = 0; m < PRT_ORDER; ++m) {
    if (m > 0) {
      float c = n.x * cosM - n.y * sinM;
      sinM = n.x * sinM + n.y * cosM;
      cosM = c;
      diagonal *= float(2 * m - 1);
    }
    float previous = 0.0, q = diagonal;
    for (int l = m; l < PRT_ORDER; ++l) {
      if (l == m + 1) {
        previous = q;
        q = float(2 * m + 1) * n.z * q;
      } else if (l > m + 1) {
        float next = (float(2 * l - 1) * n.z * q - float(l + m - 1) * previous) / float(l - m);
        previous = q;
        q = next;
      }
      float w = PRT_LOBE[l * PRT_ORDER + m] * q;
      int k = l * l + l;
      sum += m == 0 ? w * prtSky[k] : w * (cosM * prtSky[k + m] + sinM * prtSky[k - m]);
    }
  }
  return sum;
}
`;

// One capsule's part of H(v), the SH of what the capsules hide of a vertex at p with unit
// normal n (FORMAT.md 3.8), added to hidden: F g_l(alpha) Y_lm(u) for the sphere of radius
// r at q, the point of segment ab nearest p; d = |q - p|, u = (q - p) / d, h = d / r,
// k = n.u. F, the sphere's cosine-weighted share of the hemisphere, is max(k, 0) / h^2
// when h^2 k^2 >= 1, else the horizon case; its cap has cos alpha = sqrt(1 - 1/h^2) and
// g_l = (1 + cos alpha) P'_l(cos alpha) / (l (l + 1)), g_0 = 1. Returns F:
// 0 for a capsule p is inside (unseen); PRT_FADE > 0 fades F in from h = 1 to 1 + PRT_FADE.
// runtime/render.py's capsule_sh() is the same function; tests/test_web.py holds them to one output.
export const CAPSULE_GLSL = /* glsl */ `
float prtCapsuleSH(vec3 p, vec3 n, vec3 a, vec3 b, float r, inout float hidden[PRT_ORDER * PRT_ORDER]) {
  vec3 axis = b - a;
  float along = clamp(dot(p - a, axis) / max(dot(axis, axis), 1e-12), 0.0, 1.0);
  vec3 to = a + along * axis - p;
  float d = length(to), h = d / r;
  if (!(h > 1.0)) return 0.0;
  vec3 u = to / d;
  float k = dot(n, u), h2 = h * h, k2 = 1.0 - h2 * k * k;
  float f = max(k, 0.0) / h2;
  if (k2 > 0.0) {  // the sphere straddles the horizon
    float root = sqrt(max(h2 - 1.0, 1e-12));
    float across = k * acos(clamp(-k * root / sqrt(max(1.0 - k * k, 1e-12)), -1.0, 1.0));
    f = ((across - sqrt(k2) * root) / h2 + atan(sqrt(k2) / root)) / PRT_PI;
  }
  if (PRT_FADE > 0.0) f *= clamp((h - 1.0) / PRT_FADE, 0.0, 1.0);
  if (f == 0.0) return 0.0;  // wholly below the horizon: it hides nothing
  float c = sqrt(max(1.0 - 1.0 / h2, 0.0));
  float bands[PRT_ORDER];  // g_l = (1 + c) P'_l(c) / (l (l + 1)), g_0 = 1: no cancellation for small caps
  float p0 = 1.0, p1 = c, slope = 1.0;  // P_(l-1), P_l and P'_l at cos alpha, from l = 1
  bands[0] = 1.0;
  for (int l = 1; l < PRT_ORDER; ++l) {
      bands[l] = (1.0 + c) * slope / float(l * (l + 1));
      float next = (float(2 * l + 1) * c * p1 - float(l) * p0) / float(l + 1);
      slope = float(l + 1) * p1 + c * slope;
      p0 = p1;
      p1 = next;
  }
  float cosM = 1.0, sinM = 0.0, diagonal = 1.0;  // Y_lm(u) by prtUnshadowed()'s recurrence
  for (int m = 0; m < PRT_ORDER; ++m) {
    if (m > 0) {
      float t = u.x * cosM - u.y * sinM;
      sinM = u.x * sinM + u.y * cosM;
      cosM = t;
      diagonal *= float(2 * m - 1);
    }
    float previous = 0.0, q = diagonal;
    for (int l = m; l < PRT_ORDER; ++l) {
      if (l == m + 1) {
        previous = q;
        q = float(2 * m + 1) * u.z * q;
      } else if (l > m + 1) {
        float next = (float(2 * l - 1) * u.z * q - float(l + m - 1) * previous) / float(l - m);
        previous = q;
        q = next;
      }
      float g = bands[l];
      float w = f * g * PRT_BASIS[l * PRT_ORDER + m] * q;
      int at = l * l + l;
      if (m == 0) hidden[at] += w;
      else {
        hidden[at + m] += w * cosM;
        hidden[at - m] += w * sinM;
      }
    }
  }
  return f;
}
`;

// the prior's inputs and its sum over the capsules: occlusion (A(n) - H(v)) . L, H's
// overlaps scaled by s = (1 - prod(1 - F)) / sum F (FORMAT.md 3.8)
const PRIOR_GLSL = /* glsl */ `
#if PRT_PRIOR
uniform highp sampler2D prtCapsules;  // (I, Q, 2) texels: end a, radius; end b, palette entry
uniform highp sampler2D prtSkin;      // (V, PRT_SKIN_TEXELS) texels: the vertex's joints of weight > 0, -1 past them
attribute float prtPriorOcclusion;    // the vertex's static occlusion
const float PRT_PI = 3.141592653589793;
const float PRT_BASIS[PRT_ORDER * PRT_ORDER] = float[](PRT_BASIS_VALUES);  // [l * ORDER + m]: K_l^m
${CAPSULE_GLSL}
vec3 prtPrior(vec3 p, vec3 n) {
  float hidden[PRT_ORDER * PRT_ORDER];
  for (int k = 0; k < PRT_ORDER * PRT_ORDER; ++k) hidden[k] = 0.0;
  int v = int(prtVertex.x + 0.5);
  vec4 own[PRT_SKIN_TEXELS];  // the joints the vertex is skinned to: their capsules run through its flesh
  for (int t = 0; t < PRT_SKIN_TEXELS; ++t) own[t] = prtTexel(prtSkin, v * PRT_SKIN_TEXELS + t);
  float covered = 0.0, open = 1.0;
  for (int c = 0; c < PRT_CAPSULES; ++c) {
    int at = (prtInstance * PRT_CAPSULES + c) * 2;
    vec4 a = prtTexel(prtCapsules, at), b = prtTexel(prtCapsules, at + 1);
    bool skinned = false;
    for (int t = 0; t < PRT_SKIN_TEXELS; ++t) skinned = skinned || any(equal(own[t], vec4(b.w)));
    if (skinned) continue;
    float f = prtCapsuleSH(p, n, a.xyz, b.xyz, a.w, hidden);
    covered += f;
    open *= 1.0 - f;
  }
  float scale = covered > 0.0 ? PRT_PI * (1.0 - open) / covered : 0.0;
  vec3 light = prtUnshadowed(n);
  for (int k = 0; k < PRT_ORDER * PRT_ORDER; ++k) light -= scale * hidden[k] * prtSky[k];
  return prtPriorOcclusion * light;
}
#endif
`;

const VERTEX_HEAD = /* glsl */ `
uniform highp sampler2D prtBasis;    // (V, G) texels: each vertex's basis row, K padded to fours
uniform highp sampler2D prtWeights;  // (I, B, 3, G) texels: every instance's block weights, channel rows
uniform int prtInstance;             // this object's instance in its crowd
uniform int prtMode;                 // 0 artprt, 1 unshadowed, 2 static AO
uniform vec3 prtSky[PRT_ORDER * PRT_ORDER];  // the instance's world light: unshadowed shading and the prior
attribute vec2 prtVertex;            // the vertex's index in the asset and its block
attribute float prtOcclusion;        // rest-pose ambient occlusion, for static AO
varying vec3 vPrtIrradiance;         // Σ T·L / π: times the base colour in the fragment shader
const float PRT_LOBE[PRT_ORDER * PRT_ORDER] = float[](PRT_LOBE_VALUES);  // [l * ORDER + m]: A_l K_l^m

vec4 prtTexel(highp sampler2D t, int i) {
  int width = textureSize(t, 0).x;
  return texelFetch(t, ivec2(i % width, i / width), 0);
}

vec3 prtTransfer() {
  int v = int(prtVertex.x + 0.5);
#if PRT_PER_VERTEX
  return prtTexel(prtWeights, prtInstance * PRT_VERTICES + v).rgb;  // the full linear model: per-vertex irradiance
#else
  int at = (prtInstance * PRT_BLOCKS + int(prtVertex.y + 0.5)) * 3 * PRT_GROUPS;
  vec3 sum = vec3(0.0);
  for (int g = 0; g < PRT_GROUPS; ++g) {
    vec4 b = prtTexel(prtBasis, v * PRT_GROUPS + g);
    sum += vec3(dot(b, prtTexel(prtWeights, at + g)), dot(b, prtTexel(prtWeights, at + PRT_GROUPS + g)),
                dot(b, prtTexel(prtWeights, at + 2 * PRT_GROUPS + g)));
  }
  return sum;
#endif
}
${UNSHADOWED_GLSL}
${PRIOR_GLSL}`;

const VERTEX_BODY = /* glsl */ `
#include <skinning_vertex>
#ifdef USE_SKINNING
  vec3 prtNormal = objectNormal;  // skinned by three.js
#else
  vec3 prtNormal = normal;
#endif
  prtNormal = normalize(mat3(modelMatrix) * prtNormal);  // world space, where the light is
  if (prtMode == 0) {
    vPrtIrradiance = prtTransfer();
#if PRT_PRIOR
    vPrtIrradiance += prtPrior((modelMatrix * vec4(transformed, 1.0)).xyz, prtNormal);  // world space, as the capsules
#endif
    vPrtIrradiance /= PI;
  } else vPrtIrradiance = prtUnshadowed(prtNormal) / PI * (prtMode == 2 ? prtOcclusion : 1.0);
`;

// Patch a material's shaders with artprt's: `uniforms` are the material's own (its
// instance, mode, light and the crowd's shared textures), `defines` the crowd's sizes.
export function patchMaterial(material, uniforms, defines) {
  material.onBeforeCompile = (shader) => {
    Object.assign(shader.uniforms, uniforms);
    shader.defines = { ...shader.defines, ...defines };
    shader.vertexShader = VERTEX_HEAD + shader.vertexShader.replace('#include <skinning_vertex>', VERTEX_BODY);
    shader.fragmentShader = 'varying vec3 vPrtIrradiance;\nuniform float prtExposure;\n' + shader.fragmentShader
      .replace('#include <color_fragment>', '#include <color_fragment>\n\tdiffuseColor.rgb *= vPrtIrradiance * prtExposure;');
  };
  const key = 'artprt ' + Object.values(defines).join(' ');
  material.customProgramCacheKey = () => key;  // one program for every instance of a crowd
}
