// The GLSL artprt adds to a three.js material through onBeforeCompile: after three.js's
// own skinning, each vertex sums its row of the vertex basis against its block's weights
// (one texture holds every instance's weights), or takes unshadowed light for comparison;
// the fragment shader multiplies the base colour (factor and texture) by it.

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

const VERTEX_HEAD = /* glsl */ `
uniform highp sampler2D prtBasis;    // (V, G) texels: each vertex's basis row, K padded to fours
uniform highp sampler2D prtWeights;  // (I, B, 3, G) texels: every instance's block weights, channel rows
uniform int prtInstance;             // this object's instance in its crowd
uniform int prtMode;                 // 0 artprt, 1 unshadowed, 2 static AO
uniform vec3 prtSky[PRT_ORDER * PRT_ORDER];  // the instance's world light, for unshadowed shading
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
${UNSHADOWED_GLSL}`;

const VERTEX_BODY = /* glsl */ `
#include <skinning_vertex>
#ifdef USE_SKINNING
  vec3 prtNormal = objectNormal;  // skinned by three.js
#else
  vec3 prtNormal = normal;
#endif
  prtNormal = normalize(mat3(modelMatrix) * prtNormal);  // world space, where the light is
  if (prtMode == 0) vPrtIrradiance = prtTransfer() / PI;
  else vPrtIrradiance = prtUnshadowed(prtNormal) / PI * (prtMode == 2 ? prtOcclusion : 1.0);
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
