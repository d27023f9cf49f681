// GLTFLoader and artprt: registerPRT(loader) makes every load also fetch the character's
// .prt beside its glTF (the same name, .prt for .glb or .gltf) and mark the scene's
// objects with their glTF nodes, so that the scene and any clone of it can be attached.
//
//   registerPRT(loader);
//   const gltf = await loader.loadAsync('robot.glb');   // fetches robot.prt too
//   const shading = attachPRT(gltf.scene, gltf.userData.prt);

import { loadPRT } from './prt.js';
import { tagGLTFNodes } from './shading.js';

// the asset's URL beside a glTF's: the same path, its extension .prt
export function besideGLTF(url) {
  const text = String(url);
  const cut = text.search(/[?#]/);
  const path = cut < 0 ? text : text.slice(0, cut);
  return path.replace(/\.(glb|gltf)$/i, '') + '.prt' + (cut < 0 ? '' : text.slice(cut));
}

// The GLTFLoader plugin: after the scene is built, marks its objects with their glTF
// nodes (userData.artprtNode, userData.artprtPrimitive).
export class PRTLoaderPlugin {
  constructor(parser) {
    this.parser = parser;
    this.name = 'artprt';
  }

  afterRoot(gltf) {
    tagGLTFNodes(gltf);
    return null;
  }
}

// Register the plugin on a GLTFLoader and fetch each glTF's asset as it loads, into
// gltf.userData.prt (a PRTAsset). Options: locate(url) → the asset's URL (default:
// besideGLTF), verify (default true: the checksum and value scans, as the Python runtime
// loads). A bad or missing asset fails the load with its PRTError.
export function registerPRT(loader, { locate = besideGLTF, verify = true } = {}) {
  loader.register((parser) => new PRTLoaderPlugin(parser));
  const load = loader.load.bind(loader);
  loader.load = (url, onLoad, onProgress, onError) => {
    const asset = loadPRT(loader.manager.resolveURL((loader.path || '') + locate(url)), { verify });
    asset.catch(() => {});  // reported through onError below, once the glTF is in
    load(url, (gltf) => {
      asset.then((prt) => {
        gltf.userData.prt = prt;
        onLoad(gltf);
      }, (error) => (onError ? onError(error) : console.error(error)));
    }, onProgress, onError);
  };
  return loader;
}
