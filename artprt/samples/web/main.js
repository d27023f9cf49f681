// The artprt sample page: a skinned glTF character played by three.js (GLTFLoader,
// AnimationMixer, three.js's own skinning), shaded with the transfer of its .prt asset.
// Per frame the CPU computes what runtime/render.py's GPU path uploads, the block
// weights (frame.js), and the vertex shader, patched through onBeforeCompile, sums each
// vertex's row of the vertex basis against its block's weights. `artprt web` serves it
// with config.json naming the files and the light; window.artprt is what tests drive.

import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { loadPrt } from './prt.js';
import { PrtFrame } from './frame.js';
import { clampedCosineFactors } from './sh.js';

const MODES = ['artprt', 'unshadowed', 'static AO'];
const TEXTURE_WIDTH = 2048;  // rows of data textures: within every WebGL2 limit
const BACKGROUND = [0.08, 0.08, 0.1];  // as the moderngl renderer clears
const FOV_Y = 35;

// A float RGBA data texture of `texels` texels, TEXTURE_WIDTH to a row, read with texelFetch.
function dataTexture(texels) {
  const width = Math.min(TEXTURE_WIDTH, Math.max(texels, 1));
  const height = Math.max(1, Math.ceil(texels / width));
  const texture = new THREE.DataTexture(new Float32Array(width * height * 4), width, height, THREE.RGBAFormat, THREE.FloatType);
  texture.needsUpdate = true;
  return texture;
}

const VERTEX_HEAD = /* glsl */ `
uniform highp sampler2D prtBasis;    // (V, G) texels: each vertex's basis row, K padded to fours
uniform highp sampler2D prtWeights;  // (B, 3, G) texels: each block's weights, channel rows
uniform int prtMode;                 // 0 artprt, 1 unshadowed, 2 static AO
uniform vec3 prtSky[PRT_ORDER * PRT_ORDER];  // the world light, for unshadowed shading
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
  return prtTexel(prtWeights, v).rgb;  // the full linear model: per-vertex irradiance already
#else
  int at = int(prtVertex.y + 0.5) * 3 * PRT_GROUPS;
  vec3 sum = vec3(0.0);
  for (int g = 0; g < PRT_GROUPS; ++g) {
    vec4 b = prtTexel(prtBasis, v * PRT_GROUPS + g);
    sum += vec3(dot(b, prtTexel(prtWeights, at + g)), dot(b, prtTexel(prtWeights, at + PRT_GROUPS + g)),
                dot(b, prtTexel(prtWeights, at + 2 * PRT_GROUPS + g)));
  }
  return sum;
#endif
}

vec3 prtUnshadowed(vec3 n) {  // Σ_k A_l Y_k(n) L_k by sh.js's recurrence, as runtime/render.py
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

const VERTEX_BODY = /* glsl */ `
#include <skinning_vertex>
#ifdef USE_SKINNING
  vec3 prtNormal = objectNormal;  // skinned by three.js
#else
  vec3 prtNormal = normal;
#endif
  prtNormal = normalize(mat3(modelMatrix) * prtNormal);  // scene space, where the light is
  if (prtMode == 0) vPrtIrradiance = prtTransfer() / PI;
  else vPrtIrradiance = prtUnshadowed(prtNormal) / PI * (prtMode == 2 ? prtOcclusion : 1.0);
`;

// Patch a material's shaders: the transfer sum after three.js's skinning, the shading
// times the base colour (factor and texture) and the exposure in the fragment shader.
function patch(material, uniforms, defines) {
  material.onBeforeCompile = (shader) => {
    Object.assign(shader.uniforms, uniforms);
    shader.defines = { ...shader.defines, ...defines };
    shader.vertexShader = VERTEX_HEAD + shader.vertexShader.replace('#include <skinning_vertex>', VERTEX_BODY);
    shader.fragmentShader = 'varying vec3 vPrtIrradiance;\nuniform float prtExposure;\n' + shader.fragmentShader
      .replace('#include <color_fragment>', '#include <color_fragment>\n\tdiffuseColor.rgb *= vPrtIrradiance * prtExposure;');
  };
  material.customProgramCacheKey = () => 'artprt';
}

// glTF node index → the three.js object GLTFLoader made of it
function nodeObjects(gltf) {
  const objects = new Map();
  gltf.scene.traverse((object) => {
    const nodes = gltf.parser.associations.get(object)?.nodes;
    if (nodes !== undefined) objects.set(nodes, object);
  });
  return objects;
}

// The meshes of the default scene in the asset's vertex order (mesh nodes by increasing
// glTF node index, then their primitives: runtime import's order) with each one's first vertex.
function meshesInAssetOrder(gltf, asset) {
  const meshes = [];
  gltf.scene.traverse((object) => {
    if (!object.isMesh) return;
    const own = gltf.parser.associations.get(object) ?? {};
    const node = own.nodes ?? gltf.parser.associations.get(object.parent)?.nodes;
    meshes.push({ object, node, primitive: own.primitives ?? 0 });
  });
  meshes.sort((a, b) => (a.node - b.node) || (a.primitive - b.primitive));
  let first = 0;
  for (const mesh of meshes) {
    // without NORMAL the asset has a vertex per triangle corner, in triangle order (the
    // glTF spec's flat normals): three.js's toNonIndexed gives the same vertices
    const geometry = mesh.object.geometry;
    if (geometry.index !== null && geometry.attributes.normal === undefined) mesh.object.geometry = geometry.toNonIndexed();
    mesh.first = first;
    first += mesh.object.geometry.attributes.position.count;
  }
  if (first !== asset.rig.vertexCount) {
    throw new Error(`${asset.file}: holds ${asset.rig.vertexCount} vertices, the glTF's scene ${first}: not the file it was exported from`);
  }
  const positions = asset.tensor('mesh/positions').data;
  const size = new THREE.Box3().setFromArray(positions).getSize(new THREE.Vector3()).length();
  for (const { object, first: at } of meshes) {  // bind-space positions agree where glTF defines them
    if (!object.isSkinnedMesh) continue;
    const p = object.geometry.attributes.position;
    for (let i = 0; i < p.count; i += Math.max(1, Math.floor(p.count / 16))) {
      const d = Math.hypot(p.getX(i) - positions[3 * (at + i)], p.getY(i) - positions[3 * (at + i) + 1], p.getZ(i) - positions[3 * (at + i) + 2]);
      if (!(d <= 1e-4 * size)) throw new Error(`${asset.file}: vertex ${at + i} is not where the glTF puts it: not the file it was exported from`);
    }
  }
  return meshes;
}

class PrtCharacter {
  constructor(gltf, asset, light) {
    this.gltf = gltf;
    this.asset = asset;
    this.frame = new PrtFrame(asset);
    const model = this.frame.model, rig = asset.rig;
    const objects = nodeObjects(gltf);
    this.nodes = Array.from(rig.nodeIds, (id, i) => {
      const object = objects.get(id);
      if (!object) throw new Error(`${asset.file}: skeleton node ${i} (${rig.names[i]}) is glTF node ${id}, which the glTF's scene does not have`);
      return object;
    });
    this.rotations = new Float64Array(4 * this.nodes.length);
    this.world = new Float64Array(16 * this.nodes.length);
    this.light = Float64Array.from(light.flat());
    this.angle = 0;
    this.turnedLight = new Float64Array(this.frame.size * 3);
    this.turnLight();

    const rows = this.frame.vertexRows();
    const K = model.K, groups = Math.ceil(K / 4);
    this.perVertex = rows === null;
    this.groups = groups;
    const V = rig.vertexCount;
    this.basisTexture = dataTexture(this.perVertex ? 1 : V * groups);
    if (!this.perVertex) {
      const data = this.basisTexture.image.data;
      for (let v = 0; v < V; v++) data.set(rows.basis.subarray(v * K, v * K + K), v * groups * 4);
    }
    this.weightsTexture = dataTexture(this.perVertex ? V : model.B * 3 * groups);
    const occlusion = this.occlusion = this.frame.restOcclusion();
    this.uniforms = {
      prtBasis: { value: this.basisTexture }, prtWeights: { value: this.weightsTexture },
      prtMode: { value: 0 }, prtExposure: { value: 1 },
      prtSky: { value: Array.from({ length: this.frame.size }, () => new THREE.Vector3()) },
    };
    const defines = {
      PRT_ORDER: model.order, PRT_GROUPS: groups, PRT_PER_VERTEX: this.perVertex ? 1 : 0,
      PRT_LOBE_VALUES: clampedCosineFactors(model.order).map((v) => v.toExponential(9)).join(', '),
    };
    this.meshes = meshesInAssetOrder(gltf, asset);
    const geometries = new Set();
    for (const mesh of this.meshes) {
      const object = mesh.object;
      if (geometries.has(object.geometry)) object.geometry = object.geometry.clone();  // a mesh used twice
      geometries.add(object.geometry);
      const count = object.geometry.attributes.position.count;
      const vertex = new Float32Array(2 * count), ao = new Float32Array(count);
      for (let i = 0; i < count; i++) {
        vertex[2 * i] = mesh.first + i;
        vertex[2 * i + 1] = this.perVertex ? 0 : rows.block[mesh.first + i];
        ao[i] = occlusion[mesh.first + i];
      }
      object.geometry.setAttribute('prtVertex', new THREE.BufferAttribute(vertex, 2));
      object.geometry.setAttribute('prtOcclusion', new THREE.BufferAttribute(ao, 1));
      // unlit: the transfer is the lighting. Base colour factor and texture as glTF gives
      // them; both faces drawn, as the moderngl renderer does
      const old = object.material;
      const material = new THREE.MeshBasicMaterial({ color: old.color, map: old.map ?? null, side: THREE.DoubleSide });
      patch(material, this.uniforms, defines);
      object.material = material;
      object.frustumCulled = false;  // a skinned mesh's bounds are its rest pose's
    }
    this.mixer = new THREE.AnimationMixer(gltf.scene);
    this.clips = new Map(gltf.animations.map((clip) => [clip.name, clip]));
    this.action = null;
    this.radiance = new Float32Array(V * 3);
  }

  play(name) {
    const clip = this.clips.get(name);
    if (!clip) throw new Error(`no clip ${JSON.stringify(name)} (clips: ${[...this.clips.keys()].join(', ') || 'none'})`);
    this.mixer.stopAllAction();
    this.action = this.mixer.clipAction(clip);
    this.action.play();
    this.clipName = name;
  }

  setTime(seconds) {
    this.mixer.setTime(seconds);
  }

  setLightAngle(radians) {
    this.angle = radians;
    this.turnLight();
  }

  // the light turned by `angle` about +y: L′(ω) = L(Rᵀω), as Lighting.rotated_about_y
  turnLight() {
    const c = Math.cos(this.angle), s = Math.sin(this.angle);
    this.frame.turner.turn(this.light, [c, 0, -s, 0, 1, 0, s, 0, c], this.turnedLight);  // Rᵀ row by row
  }

  // every skeleton node's local rotation and world matrix, in the asset's order
  readPose() {
    this.gltf.scene.updateMatrixWorld(true);
    this.nodes.forEach((node, i) => {
      const q = node.quaternion;
      this.rotations[4 * i] = q.x; this.rotations[4 * i + 1] = q.y; this.rotations[4 * i + 2] = q.z; this.rotations[4 * i + 3] = q.w;
      this.world.set(node.matrixWorld.elements, 16 * i);
    });
  }

  // the frame's CPU work: pose features, joint lights, block weights, uploaded
  update(mode) {
    this.readPose();
    this.uniforms.prtMode.value = MODES.indexOf(mode);
    if (mode !== 'artprt') {
      this.uniforms.prtSky.value.forEach((v, k) => v.fromArray(this.turnedLight, 3 * k));
      return;
    }
    const weights = this.frame.update(this.rotations, this.world, this.turnedLight);
    const data = this.weightsTexture.image.data, K = this.frame.model.K;
    if (this.perVertex) {  // (1, 3, V) → one texel per vertex
      for (let v = 0; v < K; v++) for (let c = 0; c < 3; c++) data[4 * v + c] = weights[c * K + v];
    } else {
      const g4 = this.groups * 4;
      for (let row = 0; row < this.frame.model.B * 3; row++) data.set(weights.subarray(row * K, row * K + K), row * g4);
    }
    this.weightsTexture.needsUpdate = true;
  }

  // 0.85 over the 99th percentile of the vertices' luminance: as the Python playback
  // exposes its first frame (bright parts just below white)
  exposureFor(radiance) {
    const luminance = Float64Array.from({ length: radiance.length / 3 },
      (_, v) => 0.2126 * radiance[3 * v] + 0.7152 * radiance[3 * v + 1] + 0.0722 * radiance[3 * v + 2]).sort();
    const at = 0.99 * (luminance.length - 1), low = Math.floor(at);
    const p99 = luminance[low] + (luminance[Math.min(low + 1, luminance.length - 1)] - luminance[low]) * (at - low);
    return 0.85 / Math.max(p99, 1e-6);
  }
}

// the camera of the Python playback (Camera.around): in view at any turn about +y
function frameCamera(camera, controls, object, aspect) {
  const box = new THREE.Box3().setFromObject(object, true);
  const low = box.min, high = box.max;
  const target = box.getCenter(new THREE.Vector3());
  const radius = Math.max(low.distanceTo(high) / 2, 1e-6);
  const across = Math.max(Math.hypot(high.x - low.x, high.z - low.z) / 2, 1e-6);
  const up = Math.max((high.y - low.y) / 2, 1e-6);
  const tanY = Math.tan(THREE.MathUtils.degToRad(FOV_Y) / 2);
  const distance = across + 1.1 * Math.max(across / (tanY * aspect), up / tanY);
  camera.near = distance / 100;
  camera.far = distance + 4 * radius;
  camera.position.set(target.x, target.y + 0.15 * radius, target.z + distance);
  controls.target.copy(target);
  camera.updateProjectionMatrix();
  controls.update();
}

function showError(error) {
  const text = String(error?.message ?? error);
  document.getElementById('error').textContent = text;
  console.error(text);
  return text;
}

async function main() {
  const config = await (await fetch('config.json', { cache: 'no-store' })).json();
  document.getElementById('title').textContent = `artprt: ${config.title}`;
  const [asset, gltf] = await Promise.all([loadPrt(config.prt), new GLTFLoader().loadAsync(config.glb)]);
  const character = new PrtCharacter(gltf, asset, config.light);

  const renderer = new THREE.WebGLRenderer({ antialias: true });
  renderer.setPixelRatio(window.devicePixelRatio);
  renderer.setSize(window.innerWidth, window.innerHeight);
  document.body.prepend(renderer.domElement);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color().setRGB(...BACKGROUND, THREE.SRGBColorSpace);
  scene.add(gltf.scene);
  const camera = new THREE.PerspectiveCamera(FOV_Y, window.innerWidth / window.innerHeight, 0.01, 100);
  const controls = new OrbitControls(camera, renderer.domElement);

  const state = { mode: 'artprt', paused: false, last: performance.now(), frames: [], cpu: [] };
  const clipSelect = document.getElementById('clip');
  for (const name of character.clips.keys()) clipSelect.add(new Option(name, name));
  const start = config.clip ?? gltf.animations[0]?.name;
  if (start !== undefined) { character.play(start); clipSelect.value = start; }
  character.setTime(0);
  frameCamera(camera, controls, gltf.scene, window.innerWidth / window.innerHeight);
  character.update('artprt');
  character.uniforms.prtExposure.value = character.exposureFor(character.frame.radiance(character.radiance));

  clipSelect.onchange = () => character.play(clipSelect.value);
  const slider = document.getElementById('light');
  const setAngle = (degrees) => {
    slider.value = degrees;
    document.getElementById('light-angle').textContent = `${degrees}°`;
    character.setLightAngle(THREE.MathUtils.degToRad(degrees));
  };
  slider.oninput = () => setAngle(Number(slider.value));
  const setMode = (mode) => {
    state.mode = mode;
    document.querySelector(`input[name=mode][value="${mode}"]`).checked = true;
  };
  document.querySelectorAll('input[name=mode]').forEach((input) => { input.onchange = () => setMode(input.value); });
  const pause = document.getElementById('pause');
  const togglePause = () => { state.paused = !state.paused; pause.textContent = state.paused ? 'play' : 'pause'; };
  pause.onclick = togglePause;
  window.addEventListener('keydown', (event) => {
    if (event.key >= '1' && event.key <= '3') setMode(MODES[Number(event.key) - 1]);
    else if (event.key === ' ') togglePause();
    else if (event.key === 'ArrowLeft' || event.key === 'ArrowRight') setAngle(Number(slider.value) + (event.key === 'ArrowLeft' ? -15 : 15));
  });
  window.addEventListener('resize', () => {
    if (state.fixedCamera) return;
    camera.aspect = window.innerWidth / window.innerHeight;
    camera.updateProjectionMatrix();
    renderer.setSize(window.innerWidth, window.innerHeight);
  });

  // one frame: animation, the CPU's artprt work (timed), the draw
  const step = (seconds) => {
    if (!state.paused) character.mixer.update(seconds);
    const before = performance.now();
    character.update(state.mode);
    const cpu = performance.now() - before;
    renderer.render(scene, camera);
    return cpu;
  };
  const stats = document.getElementById('stats');
  renderer.setAnimationLoop(() => {
    const now = performance.now(), dt = (now - state.last) / 1000;
    state.last = now;
    if (state.manual) return;
    state.cpu.push(step(dt));
    state.frames.push(dt * 1000);
    if (state.frames.length >= 30) {
      const mean = (a) => a.reduce((s, x) => s + x, 0) / a.length;
      stats.textContent = `frame ${mean(state.frames).toFixed(1)} ms, artprt CPU ${mean(state.cpu).toFixed(2)} ms`;
      state.frames.length = state.cpu.length = 0;
    }
  });

  // what tests and benchmarks drive: a fixed pose, light, view and exposure, and reads back
  window.artprt = {
    asset, character, renderer, scene, camera,
    clips: () => [...character.clips.keys()],
    // stop the animation loop and show clip `clip` at `time` seconds under the light turned by `angle`
    pose(clip, time, angle = 0, mode = 'artprt') {
      state.manual = true;
      character.play(clip);
      character.setTime(time);
      character.setLightAngle(angle);
      setMode(mode);
      character.update(mode);
      return character.rotations.length / 4;
    },
    // the view (world → camera) and projection, 4×4 row-major each, as the Python renderer takes them
    setCamera(view, projection) {
      state.fixedCamera = true;
      controls.enabled = false;
      camera.matrixAutoUpdate = camera.matrixWorldAutoUpdate = false;
      camera.matrixWorldInverse.fromArray(view).transpose();
      camera.matrixWorld.copy(camera.matrixWorldInverse).invert();
      camera.projectionMatrix.fromArray(projection).transpose();
      camera.projectionMatrixInverse.copy(camera.projectionMatrix).invert();
    },
    setSize(width, height) { renderer.setPixelRatio(1); renderer.setSize(width, height); },
    setExposure(value) { character.uniforms.prtExposure.value = value; },
    exposure: () => character.uniforms.prtExposure.value,
    // what the frame computed: local TRS of every node (asset order), features, lights, weights, radiance
    state() {
      const f = character.frame;
      return {
        rotations: Array.from(character.rotations),
        translations: character.nodes.flatMap((n) => n.position.toArray()),
        scales: character.nodes.flatMap((n) => n.scale.toArray()),
        features: Array.from(f.features), worldLight: Array.from(f.worldLight),
        weights: Array.from(f.weights), radiance: Array.from(f.radiance(character.radiance)),
        occlusion: Array.from(character.occlusion),
        shape: [f.model.B, 3, f.model.K],
      };
    },
    // render once and return the canvas as a PNG data URL
    capture() {
      renderer.render(scene, camera);
      return renderer.domElement.toDataURL('image/png');
    },
    // `frames` frames back to back, each drawn and waited for (reading one pixel back waits
    // for the draw, where Chromium's gl.finish does not): milliseconds per frame, the
    // whole frame and the artprt CPU part of it
    benchmark(frames = 300, mode = 'artprt') {
      state.manual = true;
      state.paused = false;
      setMode(mode);
      const gl = renderer.getContext(), total = [], cpu = [], pixel = new Uint8Array(4);
      for (let i = 0; i < frames; i++) {
        const before = performance.now();
        cpu.push(step(1 / 60));
        gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, pixel);
        total.push(performance.now() - before);
      }
      return { total, cpu };
    },
  };
  document.body.dataset.ready = 'true';
}

main().catch((error) => {
  window.artprtError = showError(error);
  document.body.dataset.ready = 'error';
});
