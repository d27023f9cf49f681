// The artprt sample page: a skinned glTF character played by three.js (GLTFLoader,
// AnimationMixer, three.js's own skinning) and shaded by artprt-three, as any three.js
// app uses the package: registerPRT on the loader, attachPRT on the scene, and per frame
// shading.update(light). `artprt web` serves it with config.json naming the files and the
// light; window.artprt is what tests and benchmarks drive (crowds included).

import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import * as SkeletonUtils from 'three/addons/utils/SkeletonUtils.js';
import { registerPRT, attachPRT, PRTCrowd, MODES } from 'artprt-three';

const BACKGROUND = [0.08, 0.08, 0.1];  // as the moderngl renderer clears
const FOV_Y = 35;

// the light turned by `radians` about +y into `out`: L′(ω) = L(Rᵀω), as Lighting.rotated_about_y
function turnLight(turner, light, radians, out) {
  const c = Math.cos(radians), s = Math.sin(radians);
  return turner.turn(light, [c, 0, -s, 0, 1, 0, s, 0, c], out);  // Rᵀ row by row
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

// A crowd of `count` clones of the character in a grid, member i playing clip i mod the
// clips at its own phase under the light turned by its own angle: what benchmarks and
// tests drive. Returns {crowd, members, group}.
function makeCrowd(gltf, asset, light, count, spacing) {
  const crowd = new PRTCrowd(asset, { capacity: count });
  const group = new THREE.Group();
  const columns = Math.ceil(Math.sqrt(count));
  const members = [];
  for (let i = 0; i < count; i++) {
    const object = SkeletonUtils.clone(gltf.scene);
    object.visible = true;  // the character may be hidden while its crowd shows
    object.position.set((i % columns - (columns - 1) / 2) * spacing, 0, -Math.floor(i / columns) * spacing);
    group.add(object);
    const clip = gltf.animations[i % Math.max(gltf.animations.length, 1)];
    const mixer = new THREE.AnimationMixer(object);
    const phase = clip ? (0.37 * i) % Math.max(clip.duration, 1e-6) : 0;
    if (clip) mixer.clipAction(clip).play();
    mixer.setTime(phase);
    const instance = crowd.attach(object);
    const angle = (2 * Math.PI * i) / count;
    turnLight(crowd.turner, light, angle, instance.light);
    members.push({ object, mixer, instance, clip: clip?.name ?? null, phase, angle });
  }
  return { crowd, members, group };
}

async function main() {
  const config = await (await fetch('config.json', { cache: 'no-store' })).json();
  document.getElementById('title').textContent = `artprt: ${config.title}`;
  const loader = registerPRT(new GLTFLoader(), { locate: () => config.prt });
  const gltf = await loader.loadAsync(config.glb);
  const asset = gltf.userData.prt;
  const shading = attachPRT(gltf.scene, asset);
  const light = Float64Array.from(config.light.flat());
  const clips = new Map(gltf.animations.map((clip) => [clip.name, clip]));
  const mixer = new THREE.AnimationMixer(gltf.scene);

  const view = document.getElementById('view');
  const renderer = new THREE.WebGLRenderer({ antialias: true });
  renderer.setPixelRatio(window.devicePixelRatio);
  renderer.setSize(view.clientWidth, view.clientHeight);
  view.prepend(renderer.domElement);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color().setRGB(...BACKGROUND, THREE.SRGBColorSpace);
  scene.add(gltf.scene);
  const camera = new THREE.PerspectiveCamera(FOV_Y, view.clientWidth / view.clientHeight, 0.01, 100);
  const controls = new OrbitControls(camera, renderer.domElement);

  const state = { mode: 'artprt', paused: false, last: performance.now(), frames: [], cpu: [], angle: 0, clip: null };
  const play = (name) => {
    const clip = clips.get(name);
    if (!clip) throw new Error(`no clip ${JSON.stringify(name)} (clips: ${[...clips.keys()].join(', ') || 'none'})`);
    mixer.stopAllAction();
    mixer.clipAction(clip).play();
    state.clip = name;
  };
  const clipSelect = document.getElementById('clip');
  for (const name of clips.keys()) clipSelect.add(new Option(name, name));
  const start = config.clip ?? gltf.animations[0]?.name;
  if (start !== undefined) { play(start); clipSelect.value = start; }
  mixer.setTime(0);
  frameCamera(camera, controls, gltf.scene, view.clientWidth / view.clientHeight);
  const turned = new Float64Array(shading.light.length);
  const setLightAngle = (radians) => { state.angle = radians; turnLight(shading.crowd.turner, light, radians, turned); };
  setLightAngle(0);
  shading.update(turned);
  shading.exposure = shading.suggestedExposure();

  clipSelect.onchange = () => play(clipSelect.value);
  const slider = document.getElementById('light');
  const setAngle = (degrees) => {
    slider.value = degrees;
    document.getElementById('light-angle').textContent = `${degrees}°`;
    setLightAngle(THREE.MathUtils.degToRad(degrees));
  };
  slider.oninput = () => setAngle(Number(slider.value));
  const setMode = (mode) => {
    state.mode = mode;
    shading.mode = mode;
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
    camera.aspect = view.clientWidth / view.clientHeight;
    camera.updateProjectionMatrix();
    renderer.setSize(view.clientWidth, view.clientHeight);
  });

  // one frame: animation, the CPU's artprt work (timed), the draw
  const step = (seconds) => {
    if (!state.paused) mixer.update(seconds);
    const before = performance.now();
    shading.update(turned);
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

  const size = new THREE.Box3().setFromObject(gltf.scene, true).getSize(new THREE.Vector3());
  const crowds = new Map();  // count → a crowd, made once

  // what tests and benchmarks drive: a fixed pose, light, view and exposure, and reads back
  window.artprt = {
    THREE, SkeletonUtils, asset, gltf, shading, renderer, scene, camera, light,
    clips: () => [...clips.keys()],
    // stop the animation loop and show clip `clip` at `time` seconds under the light turned by `angle`
    pose(clip, time, angle = 0, mode = 'artprt') {
      state.manual = true;
      play(clip);
      mixer.setTime(time);
      setLightAngle(angle);
      setMode(mode);
      shading.update(turned);
      return shading.rotations.length / 4;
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
    setExposure(value) { shading.exposure = value; },
    exposure: () => shading.exposure,
    // what the frame computed: local TRS of every node (asset order), features, lights, weights, radiance
    state: () => ({ ...shading.snapshot(), occlusion: Array.from(shading.crowd.occlusion) }),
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
    // show a crowd of `count` in place of the character (made on first use; 0: the
    // character again), its update done: each member's clip, phase and light angle
    showCrowd(count) {
      state.manual = true;
      for (const { group } of crowds.values()) scene.remove(group);
      gltf.scene.visible = count === 0;
      if (count === 0) return [];
      if (!crowds.has(count)) crowds.set(count, makeCrowd(gltf, asset, light, count, 1.5 * Math.max(size.x, size.z)));
      const made = crowds.get(count);
      made.crowd.exposure = shading.exposure;
      scene.add(made.group);
      made.crowd.update();
      return made.members.map(({ clip, phase, angle }) => ({ clip, phase, angle }));
    },
    crowd: (count) => crowds.get(count),
    // `frames` frames of a crowd of `count`, back to back as benchmark(): milliseconds per
    // frame of the mixers, of the artprt CPU work (crowd.update(), member by member, each
    // member's time kept too) and of the whole frame
    crowdBenchmark(count, frames = 100) {
      window.artprt.showCrowd(count);
      const { members } = crowds.get(count);
      const gl = renderer.getContext(), total = [], cpu = [], each = [], animation = [], pixel = new Uint8Array(4);
      for (let i = 0; i < frames; i++) {
        const before = performance.now();
        for (const member of members) member.mixer.update(1 / 60);
        const posed = performance.now();
        let work = 0;
        for (const { instance } of members) {  // what crowd.update() does
          const start = performance.now();
          instance.update();
          const time = performance.now() - start;
          each.push(time);
          work += time;
        }
        renderer.render(scene, camera);
        gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, pixel);
        animation.push(posed - before);
        cpu.push(work);
        total.push(performance.now() - before);
      }
      return { total, cpu, each, animation };
    },
  };
  document.body.dataset.ready = 'true';
}

main().catch((error) => {
  window.artprtError = showError(error);
  document.body.dataset.ready = 'error';
});
