// artprt for three.js: precomputed radiance transfer shading for skinned glTF characters.
//
//   import { registerPRT, attachPRT } from 'artprt-three';
//   registerPRT(loader);                                  // a GLTFLoader
//   const gltf = await loader.loadAsync('robot.glb');     // and robot.prt beside it
//   const shading = attachPRT(gltf.scene, gltf.userData.prt);
//   // per frame: mixer.update(dt); shading.update(lightSH); renderer.render(scene, camera);

export { loadPRT, readPRT, PRTError, PRTAsset, SCHEMA_VERSION } from './prt.js';
export { PRTFrame, vertexAlbedo } from './frame.js';
export { PRTPrior } from './prior.js';
export { LightTurner, shBasis, shNormalization, clampedCosineFactors } from './sh.js';
export { attachPRT, PRTCrowd, PRTInstance, MODES, tagGLTFNodes } from './shading.js';
export { registerPRT, PRTLoaderPlugin, besideGLTF } from './loader.js';
export { UNSHADOWED_GLSL, CAPSULE_GLSL, patchMaterial } from './shader.js';
