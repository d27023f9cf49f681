// artprt shading on three.js objects: a crowd of instances of one character (one .prt),
// each its own three.js object with its own skeleton, animation and light, sharing one
// shader program, one basis texture and one weights texture (and with a capsule prior one
// texture of posed capsules), uploaded once per frame. attachPRT is a crowd of one.

import * as THREE from 'three';
import { PRTFrame } from './frame.js';
import { clampedCosineFactors, shNormalization } from './sh.js';
import { FADE } from './prior.js';
import { patchMaterial } from './shader.js';

export const MODES = ['artprt', 'unshadowed', 'static AO'];
const TEXTURE_WIDTH = 2048;  // texels to a row of a data texture: within every WebGL2 limit

// A float RGBA data texture of `texels` texels, read with texelFetch.
function dataTexture(texels) {
  const width = Math.min(TEXTURE_WIDTH, Math.max(texels, 1));
  const height = Math.max(1, Math.ceil(texels / width));
  const texture = new THREE.DataTexture(new Float32Array(width * height * 4), width, height, THREE.RGBAFormat, THREE.FloatType);
  texture.needsUpdate = true;
  return texture;
}

// Mark every object GLTFLoader made with the glTF node (and mesh primitive) it came from,
// in userData, so that the mark survives clone() and SkeletonUtils.clone.
export function tagGLTFNodes(gltf) {
  gltf.scene.traverse((object) => {
    const own = gltf.parser.associations.get(object);
    if (own?.nodes !== undefined) object.userData.artprtNode = own.nodes;
    if (own?.primitives !== undefined) object.userData.artprtPrimitive = own.primitives;
  });
  return gltf;
}

// the glTF node of an object: its tag, or the parser's associations
function nodeOf(object, gltf) {
  return object.userData.artprtNode ?? gltf?.parser.associations.get(object)?.nodes;
}

// where an object's skeleton nodes are: the object itself, or for a SkinnedMesh the
// nearest ancestor that holds its bones too (glTF puts a skin's joints beside its mesh)
function skeletonRoot(object) {
  if (!object.isSkinnedMesh) return object;
  const holds = (root, bone) => { for (let b = bone; b; b = b.parent) if (b === root) return true; return false; };
  let root = object;
  while (root.parent && !object.skeleton.bones.every((bone) => holds(root, bone))) root = root.parent;
  return root;
}

// glTF node index → the object made of it, within `root`
function nodeObjects(root, gltf) {
  const objects = new Map();
  root.traverse((object) => {
    const node = nodeOf(object, gltf);
    if (node !== undefined && !objects.has(node)) objects.set(node, object);
  });
  return objects;
}

// The meshes under `root` in the asset's vertex order (mesh nodes by increasing glTF node
// index, then their primitives: the exporter's order), each with its first vertex; checked
// against the asset's vertex count and bind positions.
function meshesInAssetOrder(root, asset, gltf) {
  const meshes = [];
  root.traverse((object) => {
    if (!object.isMesh) return;
    const node = nodeOf(object, gltf) ?? nodeOf(object.parent, gltf);
    const primitive = object.userData.artprtPrimitive ?? gltf?.parser.associations.get(object)?.primitives ?? 0;
    meshes.push({ object, node: node ?? -1, primitive });
  });
  if (meshes.length > 1 && meshes.some((m) => m.node < 0)) {
    throw new Error(`${asset.file}: the object's meshes carry no glTF node marks: load it with registerPRT(loader), or pass {gltf}`);
  }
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
    throw new Error(`${asset.file}: holds ${asset.rig.vertexCount} vertices, the object's meshes ${first}: not the file it was exported from`);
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

// One character's instances: attach(object) adds one, update() does every instance's
// per-frame work (pose features, joint lights, block weights) into the shared texture.
export class PRTCrowd {
  // options: capacity, the most instances
  constructor(asset, { capacity = 1 } = {}) {
    this.asset = asset;
    const template = new PRTFrame(asset);
    this.model = template.model;
    this.turner = template.turner;  // stateless between calls: shared by every instance
    this.order = template.order;
    this.size = template.size;
    this.capacity = capacity;
    this.instances = [];
    const model = this.model, V = asset.rig.vertexCount;
    this.rows = template.vertexRows();
    this.perVertex = this.rows === null;
    this.groups = Math.ceil(model.K / 4);
    this.instanceTexels = this.perVertex ? V : model.B * 3 * this.groups;
    this.basisTexture = dataTexture(this.perVertex ? 1 : V * this.groups);
    if (!this.perVertex) {
      const data = this.basisTexture.image.data, K = model.K;
      for (let v = 0; v < V; v++) data.set(this.rows.basis.subarray(v * K, v * K + K), v * this.groups * 4);
    }
    this.weightsTexture = dataTexture(capacity * this.instanceTexels);
    this.occlusion = template.restOcclusion();
    this.shared = {  // uniform objects every instance's materials hold: one setting for all
      prtBasis: { value: this.basisTexture }, prtWeights: { value: this.weightsTexture },
      prtMode: { value: 0 }, prtExposure: { value: 1 },
    };
    const prior = template.prior, exponential = (values) => Array.from(values, (v) => v.toExponential(9)).join(', ');
    this.capsuleCount = prior ? prior.count : 0;
    const skinTexels = prior ? Math.ceil(prior.influences / 4) : 0;
    if (prior) {  // each instance's posed capsules, per frame; each vertex's skin joints, once
      this.capsuleTexture = dataTexture(capacity * this.capsuleCount * 2);
      this.skinTexture = dataTexture(V * skinTexels);
      const data = this.skinTexture.image.data.fill(-1);
      for (let v = 0; v < V; v++) {
        for (let i = 0, n = 0; i < prior.influences; i++) {
          if (prior.weights[v * prior.influences + i] > 0) data[4 * v * skinTexels + n++] = prior.joints[v * prior.influences + i];
        }
      }
      Object.assign(this.shared, { prtCapsules: { value: this.capsuleTexture }, prtSkin: { value: this.skinTexture } });
    }
    this.defines = {
      PRT_ORDER: model.order, PRT_GROUPS: this.groups, PRT_PER_VERTEX: this.perVertex ? 1 : 0,
      PRT_BLOCKS: model.B, PRT_VERTICES: V,
      PRT_LOBE_VALUES: exponential(clampedCosineFactors(model.order)),
      PRT_PRIOR: prior ? 1 : 0, PRT_CAPSULES: this.capsuleCount, PRT_SKIN_TEXELS: skinTexels,
      PRT_BASIS_VALUES: exponential(shNormalization(model.order)), PRT_FADE: FADE.toExponential(9),
    };
    this.prepared = new WeakSet();  // geometries that hold artprt's attributes already
  }

  get mode() { return MODES[this.shared.prtMode.value]; }
  set mode(name) {
    if (!MODES.includes(name)) throw new Error(`unknown artprt mode ${JSON.stringify(name)} (modes: ${MODES.join(', ')})`);
    this.shared.prtMode.value = MODES.indexOf(name);
  }

  get exposure() { return this.shared.prtExposure.value; }
  set exposure(value) { this.shared.prtExposure.value = value; }

  // Shade `object` (a glTF scene, a clone of one, or a SkinnedMesh of a one-mesh
  // character) with the asset; its meshes' materials become artprt's. Options: gltf,
  // GLTFLoader's result, when the object was loaded without registerPRT's marks.
  attach(object, { gltf } = {}) {
    if (this.instances.length >= this.capacity) throw new Error(`${this.asset.file}: the crowd is full (capacity ${this.capacity})`);
    const instance = new PRTInstance(this, object, this.instances.length, gltf);
    this.instances.push(instance);
    return instance;
  }

  // every instance's frame, each under its own light (instance.light), in one upload
  update() {
    for (const instance of this.instances) instance.update();
  }

  // the per-vertex attributes of a geometry, once per geometry (clones share theirs)
  prepare(geometry, first) {
    if (this.prepared.has(geometry)) return;
    this.prepared.add(geometry);
    const count = geometry.attributes.position.count;
    const vertex = new Float32Array(2 * count), ao = new Float32Array(count);
    for (let i = 0; i < count; i++) {
      vertex[2 * i] = first + i;
      vertex[2 * i + 1] = this.perVertex ? 0 : this.rows.block[first + i];
      ao[i] = this.occlusion[first + i];
    }
    geometry.setAttribute('prtVertex', new THREE.BufferAttribute(vertex, 2));
    geometry.setAttribute('prtOcclusion', new THREE.BufferAttribute(ao, 1));
    const prior = this.asset.prior;
    if (prior) geometry.setAttribute('prtPriorOcclusion', new THREE.BufferAttribute(prior.occlusion.slice(first, first + count), 1));
  }
}

// One shaded object of a crowd: its light (world RGB SH, order² × 3, coefficient-major)
// and its per-frame work.
export class PRTInstance {
  constructor(crowd, object, index, gltf) {
    const asset = crowd.asset, rig = asset.rig;
    this.crowd = crowd;
    this.object = object;
    this.index = index;
    this.frame = new PRTFrame(asset, crowd.turner);
    this.root = skeletonRoot(object);
    const objects = nodeObjects(this.root, gltf);
    this.nodes = Array.from(rig.nodeIds, (id, i) => {
      const found = objects.get(id);
      if (!found) throw new Error(`${asset.file}: skeleton node ${i} (${rig.names[i]}) is glTF node ${id}, which the object does not have`);
      return found;
    });
    this.rotations = new Float64Array(4 * this.nodes.length);
    this.world = new Float64Array(16 * this.nodes.length);
    this.light = new Float64Array(crowd.size * 3);
    this.uniforms = {
      ...crowd.shared, prtInstance: { value: index },
      prtSky: { value: Array.from({ length: crowd.size }, () => new THREE.Vector3()) },
    };
    this.meshes = meshesInAssetOrder(object, asset, gltf);
    const geometries = new Set();
    for (const mesh of this.meshes) {
      const target = mesh.object;
      if (geometries.has(target.geometry)) target.geometry = target.geometry.clone();  // a mesh used twice
      geometries.add(target.geometry);
      crowd.prepare(target.geometry, mesh.first);
      // unlit: the transfer is the lighting. Base colour factor and texture as glTF gives
      // them; both faces drawn, as the moderngl renderer does
      const old = target.material;
      const material = new THREE.MeshBasicMaterial({ color: old.color, map: old.map ?? null, side: THREE.DoubleSide });
      patchMaterial(material, this.uniforms, crowd.defines);
      target.material = material;
      target.frustumCulled = false;  // a skinned mesh's bounds are its rest pose's
    }
  }

  get weights() { return this.frame.weights; }

  // every skeleton node's local rotation and world matrix, in the asset's order
  readPose() {
    this.root.updateWorldMatrix(true, true);
    this.nodes.forEach((node, i) => {
      const q = node.quaternion;
      this.rotations[4 * i] = q.x; this.rotations[4 * i + 1] = q.y; this.rotations[4 * i + 2] = q.z; this.rotations[4 * i + 3] = q.w;
      this.world.set(node.matrixWorld.elements, 16 * i);
    });
  }

  // This frame's work for the object's current pose under `light` (world RGB SH; default:
  // this.light): the block weights into the crowd's texture, or for the unshadowed modes
  // the light into the shader.
  update(light = this.light) {
    if (light !== this.light) {  // truncated or zero-padded to the asset's order
      const flat = Array.isArray(light) ? light.flat() : light;
      this.light.fill(0);
      this.light.set(flat.length > this.light.length ? flat.slice(0, this.light.length) : flat);
    }
    const crowd = this.crowd;
    this.uniforms.prtSky.value.forEach((v, k) => v.fromArray(this.light, 3 * k));  // unshadowed modes and the prior
    if (crowd.shared.prtMode.value !== 0) return this.frame.weights;
    this.readPose();
    const weights = this.frame.update(this.rotations, this.world, this.light);
    const data = crowd.weightsTexture.image.data, K = crowd.model.K, at = this.index * crowd.instanceTexels * 4;
    if (crowd.perVertex) {  // (1, 3, V) → one texel per vertex
      for (let v = 0; v < K; v++) for (let c = 0; c < 3; c++) data[at + 4 * v + c] = weights[c * K + v];
    } else {
      const g4 = crowd.groups * 4;
      for (let row = 0; row < crowd.model.B * 3; row++) data.set(weights.subarray(row * K, row * K + K), at + row * g4);
    }
    crowd.weightsTexture.needsUpdate = true;
    if (this.frame.capsules) {  // (Q, 8) floats: two texels a capsule
      crowd.capsuleTexture.image.data.set(this.frame.capsules, this.index * crowd.capsuleCount * 8);
      crowd.capsuleTexture.needsUpdate = true;
    }
    return weights;
  }

  // every vertex's radiance under the last update (V × 3), as the Python runtime's Character.shade
  radiance(out) { return this.frame.radiance(out); }

  // what the last update read and computed, as plain arrays: every skeleton node's local
  // TRS (asset order), the pose features, the world light, the block weights (B, 3, K)
  // and the radiance; what to hold against artprt's Python runtime at the same pose
  snapshot() {
    const f = this.frame;
    return {
      rotations: Array.from(this.rotations),
      translations: this.nodes.flatMap((n) => n.position.toArray()),
      scales: this.nodes.flatMap((n) => n.scale.toArray()),
      features: Array.from(f.features), worldLight: Array.from(f.worldLight),
      weights: Array.from(f.weights), radiance: Array.from(this.radiance()),
      shape: [f.model.B, 3, f.model.K],
    };
  }

  // 0.85 over the 99th percentile of the vertices' luminance: as the Python playback
  // exposes its first frame (bright parts just below white)
  suggestedExposure() {
    const radiance = this.radiance();
    const luminance = Float64Array.from({ length: radiance.length / 3 },
      (_, v) => 0.2126 * radiance[3 * v] + 0.7152 * radiance[3 * v + 1] + 0.0722 * radiance[3 * v + 2]).sort();
    const at = 0.99 * (luminance.length - 1), low = Math.floor(at);
    const p99 = luminance[low] + (luminance[Math.min(low + 1, luminance.length - 1)] - luminance[low]) * (at - low);
    return 0.85 / Math.max(p99, 1e-6);
  }
}

// Shade one object with an asset: a crowd of one. Per frame, after the animation:
// shading.update(lightSH), then render.
export function attachPRT(object, asset, options = {}) {
  const crowd = new PRTCrowd(asset, { capacity: 1 });
  const instance = crowd.attach(object, options);
  for (const key of ['mode', 'exposure']) {
    Object.defineProperty(instance, key, { get: () => crowd[key], set: (value) => { crowd[key] = value; } });
  }
  return instance;
}
