// twistcap run report: the tracked body in 3-D (motion.glb, inlined), the skeleton from
// poses.npz, the cameras' frusta, the overlay stills and the per-frame plots, all on one
// frame slider. Data comes from the JSON block #twistcap-data (glTF axes: y up, metres).
"use strict";

const VIEW = {
  fovDeg: 40, near: 0.05, far: 200,
  turnRad: Math.PI / 6, // the start view: the first camera's side, turned about the vertical
  pullBack: 1.5, // ... from this many times its distance to the person
  minRiseM: 0.8, // ... at least this far above the person's centre
};
const COLOURS = { frusta: 0x3355aa, skeleton: 0xffffff, grid: [0x999999, 0xcccccc] };
const PLOT = { width: 460, height: 120, left: 44, right: 6, top: 6, bottom: 16 };
const SERIES = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2",
  "#17becf"];

function lines(points, colour) {
  const g = new THREE.BufferGeometry();
  g.setAttribute("position", new THREE.Float32BufferAttribute(points, 3));
  return new THREE.LineSegments(g, new THREE.LineBasicMaterial({ color: colour }));
}

// The scene: lights, floor, frusta, the skeleton's segments, and a view camera with controls.
function makeScene(data, view) {
  const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  renderer.setPixelRatio(1);
  view.appendChild(renderer.domElement);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(data.background);
  scene.add(new THREE.HemisphereLight(0xffffff, 0x666666, 2.0));
  const sun = new THREE.DirectionalLight(0xffffff, 1.5);
  sun.position.set(2, 5, 3);
  scene.add(sun);
  scene.add(new THREE.GridHelper(8, 16, ...COLOURS.grid));
  const frusta = [];
  for (const cam of data.cameras) {
    const [a, ...c] = cam.points; // apex and the four far corners
    for (let i = 0; i < 4; i++) frusta.push(...a, ...c[i], ...c[i], ...c[(i + 1) % 4]);
  }
  scene.add(lines(frusta, COLOURS.frusta));
  const camera = new THREE.PerspectiveCamera(VIEW.fovDeg, 1, VIEW.near, VIEW.far);
  const controls = new THREE.OrbitControls(camera, renderer.domElement);
  const centre = new THREE.Vector3(...data.look_at);
  const eye = data.cameras.length ? new THREE.Vector3(...data.cameras[0].points[0])
    : centre.clone().add(new THREE.Vector3(0, 0, 4));
  eye.sub(centre).applyAxisAngle(new THREE.Vector3(0, 1, 0), VIEW.turnRad);
  eye.multiplyScalar(VIEW.pullBack).add(centre);
  eye.y = Math.max(eye.y, centre.y + VIEW.minRiseM);
  camera.position.copy(eye);
  controls.target.copy(centre);
  controls.update();
  return { renderer, scene, camera, controls };
}

// The skeleton of poses.npz: one segment per joint with a parent, set for each frame.
function makeSkeleton(data) {
  const J = data.joint_names.length;
  const pairs = [];
  for (let j = 0; j < J; j++) if (data.parents[j] >= 0) pairs.push([data.parents[j], j]);
  const object = lines(new Array(pairs.length * 6).fill(0), COLOURS.skeleton);
  object.material.depthTest = false; // drawn over the body
  object.renderOrder = 2;
  object.show = (k) => {
    const p = object.geometry.attributes.position;
    pairs.forEach(([a, b], i) => {
      for (let d = 0; d < 3; d++) {
        p.array[6 * i + d] = data.joints[(k * J + a) * 3 + d];
        p.array[6 * i + 3 + d] = data.joints[(k * J + b) * 3 + d];
      }
    });
    p.needsUpdate = true;
  };
  return object;
}

// One per-frame plot on a 2-D canvas, with a cursor at the frame on show; a click jumps there.
function Plot(spec, n, onPick) {
  const box = document.createElement("div");
  box.className = "plot";
  const title = document.createElement("div");
  title.className = "plot-title";
  title.textContent = spec.title;
  const canvas = document.createElement("canvas");
  canvas.width = PLOT.width;
  canvas.height = PLOT.height;
  const legend = document.createElement("div");
  legend.className = "legend";
  spec.lines.forEach((l, i) => {
    const item = document.createElement("span");
    item.style.color = SERIES[i % SERIES.length];
    item.textContent = `\u25AC ${l.name} `;
    legend.appendChild(item);
  });
  box.append(title, canvas, legend);
  document.getElementById("plots").appendChild(box);
  let lo = 0, hi = -Infinity; // a loop, not Math.max(...values): long runs have many
  for (const l of spec.lines) for (const v of l.values) if (v !== null) {
    lo = Math.min(lo, v); hi = Math.max(hi, v);
  }
  hi = Math.max(hi, lo + 1e-9);
  const ctx = canvas.getContext("2d");
  const w = PLOT.width - PLOT.left - PLOT.right, h = PLOT.height - PLOT.top - PLOT.bottom;
  const x = (k) => PLOT.left + (n > 1 ? (k / (n - 1)) * w : w / 2);
  const y = (v) => PLOT.top + h - ((v - lo) / (hi - lo)) * h;
  this.draw = (k) => {
    ctx.clearRect(0, 0, canvas.width, canvas.height);
    ctx.fillStyle = "#555";
    ctx.font = "10px sans-serif";
    ctx.fillText(hi.toPrecision(3), 2, PLOT.top + 8);
    ctx.fillText(lo.toPrecision(3), 2, PLOT.top + h);
    ctx.fillText(spec.unit, 2, PLOT.top + h / 2 + 4);
    ctx.strokeStyle = "#ccc";
    ctx.strokeRect(PLOT.left, PLOT.top, w, h);
    spec.lines.forEach((l, i) => drawLine(ctx, l.values, x, y, SERIES[i % SERIES.length]));
    ctx.strokeStyle = "#000";
    ctx.beginPath();
    ctx.moveTo(x(k), PLOT.top);
    ctx.lineTo(x(k), PLOT.top + h);
    ctx.stroke();
  };
  canvas.addEventListener("click", (e) => {
    const r = canvas.getBoundingClientRect();
    onPick((((e.clientX - r.left) * (canvas.width / r.width) - PLOT.left) / w) * (n - 1));
  });
}

// A series as a line (gaps where it has no value), a dot where a value stands alone.
function drawLine(ctx, values, x, y, colour) {
  ctx.strokeStyle = ctx.fillStyle = colour;
  ctx.beginPath();
  values.forEach((v, n) => {
    if (v === null) return;
    const joined = n > 0 && values[n - 1] !== null;
    if (joined) ctx.lineTo(x(n), y(v)); else ctx.moveTo(x(n), y(v));
    if (!joined && (n + 1 >= values.length || values[n + 1] === null)) {
      ctx.fillRect(x(n) - 1.5, y(v) - 1.5, 3, 3);
    }
  });
  ctx.stroke();
}

(function () {
  const data = JSON.parse(document.getElementById("twistcap-data").textContent);
  const N = data.frames.length;
  const state = { frame: 0, playing: false, ready: false, error: null, mixer: null,
    action: null, bones: {} };
  window.twistcap = state;
  window.addEventListener("error", (e) => { state.error = String(e.message); });

  const view = document.getElementById("view");
  const { renderer, scene, camera, controls } = makeScene(data, view);
  const skeleton = makeSkeleton(data);
  scene.add(skeleton);
  const render = () => { scene.updateMatrixWorld(true); renderer.render(scene, camera); };
  controls.addEventListener("change", render);
  function resize() {
    renderer.setSize(view.clientWidth, view.clientHeight);
    camera.aspect = view.clientWidth / view.clientHeight;
    camera.updateProjectionMatrix();
  }
  window.addEventListener("resize", () => { resize(); render(); });
  resize();

  const slider = document.getElementById("slider");
  const label = document.getElementById("frame-label");
  const still = document.getElementById("still");
  const stillLabel = document.getElementById("still-label");
  slider.max = String(N - 1);
  const plots = data.series.map((s) => new Plot(s, N, (k) => setFrame(k)));

  function showStill(k) {
    let best = null; // the latest still at or before frame k, else the first
    for (const s of data.stills) if (s.index <= k && (!best || s.index > best.index)) best = s;
    best = best || data.stills[0];
    if (!best) return;
    if (still.getAttribute("src") !== best.src) still.setAttribute("src", best.src);
    stillLabel.textContent = best.index === k ? `overlay of frame ${best.frame}`
      : `overlay of frame ${best.frame} (the nearest still before this frame)`;
  }

  function setFrame(k) {
    k = Math.max(0, Math.min(N - 1, Math.round(k)));
    state.frame = k;
    slider.value = String(k);
    label.textContent = `frame ${data.frames[k]} (${k + 1} of ${N}), ${data.times[k].toFixed(3)} s`;
    skeleton.show(k);
    if (state.mixer) {
      state.action.paused = false; // a clamped clip pauses itself at its end
      state.mixer.setTime(data.times[k]);
    }
    showStill(k);
    plots.forEach((plot) => plot.draw(k));
    render();
  }
  state.setFrame = setFrame;
  slider.addEventListener("input", () => setFrame(Number(slider.value)));

  // play: the frame follows the clock (frames are skipped when drawing is slower than the run)
  const play = document.getElementById("play");
  let startMs = 0, startFrame = 0;
  function tick(now) {
    if (!state.playing) return;
    const k = startFrame + Math.floor(((now - startMs) / 1000) * data.fps);
    if (k !== state.frame) setFrame(k % N);
    requestAnimationFrame(tick);
  }
  play.addEventListener("click", () => {
    state.playing = !state.playing;
    play.textContent = state.playing ? "pause" : "play";
    startMs = performance.now();
    startFrame = state.frame;
    if (state.playing) requestAnimationFrame(tick);
  });

  // for tests and scripts: the glTF bones' world positions and the view's camera
  state.boneWorld = () => {
    const out = {};
    for (const [name, bone] of Object.entries(state.bones)) {
      const v = new THREE.Vector3();
      bone.getWorldPosition(v);
      out[name] = [v.x, v.y, v.z];
    }
    return out;
  };
  state.viewCamera = () => ({ projection: camera.projectionMatrix.elements.slice(),
    world_inverse: camera.matrixWorldInverse.elements.slice(),
    width: renderer.domElement.width, height: renderer.domElement.height });

  function done() { setFrame(0); state.ready = true; }
  if (!data.glb) { done(); return; }
  const bytes = Uint8Array.from(atob(data.glb), (c) => c.charCodeAt(0));
  new THREE.GLTFLoader().parse(bytes.buffer, "", (gltf) => {
    gltf.scene.traverse((o) => {
      if (o.isBone) state.bones[o.name] = o;
      if (o.isMesh) o.frustumCulled = false; // a skinned mesh's bounds are its rest pose's
    });
    scene.add(gltf.scene);
    state.mixer = new THREE.AnimationMixer(gltf.scene);
    state.action = state.mixer.clipAction(gltf.animations[0]);
    state.action.setLoop(THREE.LoopOnce); // the last frame is at the clip's end: hold it
    state.action.clampWhenFinished = true;
    state.action.play();
    done();
  }, (err) => { state.error = String(err); done(); });
})();
