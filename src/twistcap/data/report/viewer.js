// twistcap run report: the tracked body in 3-D (motion.glb, inlined), the skeleton from
// poses.npz, the cameras' frusta, the overlay stills and the per-frame plots, all on one
// frame slider. Data comes from the JSON block #twistcap-data (glTF axes: y up, metres).
"use strict";

(function () {
  const data = JSON.parse(document.getElementById("twistcap-data").textContent);
  const N = data.frames.length;
  const J = data.joint_names.length;
  const state = { frame: 0, playing: false, ready: false, error: null, mixer: null, bones: {} };
  window.twistcap = state;
  window.addEventListener("error", (e) => { state.error = String(e.message); });

  // --- scene ------------------------------------------------------------------------------
  const view = document.getElementById("view");
  const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  renderer.setPixelRatio(1);
  view.appendChild(renderer.domElement);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(data.background);
  scene.add(new THREE.HemisphereLight(0xffffff, 0x666666, 2.0));
  const sun = new THREE.DirectionalLight(0xffffff, 1.5);
  sun.position.set(2, 5, 3);
  scene.add(sun);
  scene.add(new THREE.GridHelper(8, 16, 0x999999, 0xcccccc));
  const camera = new THREE.PerspectiveCamera(40, 1, 0.05, 200);
  const controls = new THREE.OrbitControls(camera, renderer.domElement);
  const centre = new THREE.Vector3(...data.look_at);
  // start beside the first calibrated camera, turned 30 degrees about the vertical (its side
  // of the person, with its own frustum out of the way); without cameras, from the front
  const eye = data.cameras.length ? new THREE.Vector3(...data.cameras[0].points[0])
    : centre.clone().add(new THREE.Vector3(0, 0, 4));
  eye.sub(centre).applyAxisAngle(new THREE.Vector3(0, 1, 0), Math.PI / 6);
  eye.multiplyScalar(1.5).add(centre);
  eye.y = Math.max(eye.y, centre.y + 0.8);
  camera.position.copy(eye);
  controls.target.copy(centre);
  controls.update();

  function lines(points, colour) {
    const g = new THREE.BufferGeometry();
    g.setAttribute("position", new THREE.Float32BufferAttribute(points, 3));
    return new THREE.LineSegments(g, new THREE.LineBasicMaterial({ color: colour }));
  }
  // frusta: apex and four far corners per camera
  const frusta = [];
  for (const cam of data.cameras) {
    const [a, ...c] = cam.points;
    for (let i = 0; i < 4; i++) frusta.push(...a, ...c[i], ...c[i], ...c[(i + 1) % 4]);
  }
  scene.add(lines(frusta, 0x3355aa));
  // skeleton: one segment per joint with a parent, moved every frame
  const bonePairs = [];
  for (let j = 0; j < J; j++) if (data.parents[j] >= 0) bonePairs.push([data.parents[j], j]);
  const skeleton = lines(new Array(bonePairs.length * 6).fill(0), 0xffffff);
  skeleton.material.depthTest = false;
  skeleton.renderOrder = 2;
  scene.add(skeleton);

  function resize() {
    const w = view.clientWidth, h = view.clientHeight;
    renderer.setSize(w, h);
    camera.aspect = w / h;
    camera.updateProjectionMatrix();
  }
  window.addEventListener("resize", resize);
  resize();

  // --- the frame on show --------------------------------------------------------------------
  const slider = document.getElementById("slider");
  const label = document.getElementById("frame-label");
  const still = document.getElementById("still");
  const stillLabel = document.getElementById("still-label");
  slider.max = String(N - 1);

  function setFrame(k) {
    k = Math.max(0, Math.min(N - 1, Math.round(k)));
    state.frame = k;
    slider.value = String(k);
    label.textContent = `frame ${data.frames[k]} (${k + 1} of ${N}), ${data.times[k].toFixed(3)} s`;
    const p = skeleton.geometry.attributes.position;
    bonePairs.forEach(([a, b], i) => {
      for (let d = 0; d < 3; d++) {
        p.array[6 * i + d] = data.joints[(k * J + a) * 3 + d];
        p.array[6 * i + 3 + d] = data.joints[(k * J + b) * 3 + d];
      }
    });
    p.needsUpdate = true;
    if (state.mixer) state.mixer.setTime(data.times[k]);
    showStill(k);
    plots.forEach((plot) => plot.draw(k));
    render();
  }
  state.setFrame = setFrame;

  function showStill(k) {
    let best = null; // the latest still at or before frame k, else the first
    for (const s of data.stills) if (s.index <= k && (!best || s.index > best.index)) best = s;
    best = best || data.stills[0];
    if (!best) return;
    if (still.getAttribute("src") !== best.src) still.setAttribute("src", best.src);
    stillLabel.textContent = best.index === k ? `overlay of frame ${best.frame}`
      : `overlay of frame ${best.frame} (the nearest still before this frame)`;
  }

  function render() {
    scene.updateMatrixWorld(true);
    renderer.render(scene, camera);
  }
  controls.addEventListener("change", render);

  // --- plots ----------------------------------------------------------------------------
  const colours = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b",
    "#e377c2", "#17becf"];
  function Plot(spec) {
    const box = document.createElement("div");
    box.className = "plot";
    box.innerHTML = `<div class="plot-title">${spec.title}</div>`;
    const canvas = document.createElement("canvas");
    canvas.width = 460; canvas.height = 120;
    box.appendChild(canvas);
    const legend = document.createElement("div");
    legend.className = "legend";
    legend.innerHTML = spec.lines.map((l, i) =>
      `<span style="color:${colours[i % colours.length]}">&#9644; ${l.name}</span>`).join(" ");
    box.appendChild(legend);
    document.getElementById("plots").appendChild(box);
    let lo = 0, hi = -Infinity; // a loop, not Math.max(...values): long runs have many
    for (const l of spec.lines) for (const v of l.values) if (v !== null) {
      lo = Math.min(lo, v); hi = Math.max(hi, v);
    }
    hi = Math.max(hi, lo + 1e-9);
    const ctx = canvas.getContext("2d");
    const L = 44, R = 6, T = 6, B = 16, w = canvas.width - L - R, h = canvas.height - T - B;
    const x = (k) => L + (N > 1 ? (k / (N - 1)) * w : 0);
    const y = (v) => T + h - ((v - lo) / (hi - lo)) * h;
    this.draw = function (k) {
      ctx.clearRect(0, 0, canvas.width, canvas.height);
      ctx.fillStyle = "#555"; ctx.font = "10px sans-serif";
      ctx.fillText(hi.toPrecision(3), 2, T + 8);
      ctx.fillText(lo.toPrecision(3), 2, T + h);
      ctx.fillText(spec.unit, 2, T + h / 2 + 4);
      ctx.strokeStyle = "#ccc"; ctx.strokeRect(L, T, w, h);
      spec.lines.forEach((l, i) => {
        ctx.strokeStyle = colours[i % colours.length];
        ctx.beginPath();
        let pen = false;
        l.values.forEach((v, n) => {
          if (v === null) { pen = false; return; }
          if (pen) ctx.lineTo(x(n), y(v)); else ctx.moveTo(x(n), y(v));
          pen = true;
        });
        ctx.stroke();
      });
      ctx.strokeStyle = "#000"; ctx.beginPath();
      ctx.moveTo(x(k), T); ctx.lineTo(x(k), T + h); ctx.stroke();
    };
    canvas.addEventListener("click", (e) => {
      const r = canvas.getBoundingClientRect();
      setFrame(((e.clientX - r.left) * (canvas.width / r.width) - L) / w * (N - 1));
    });
  }
  const plots = data.series.map((s) => new Plot(s));

  // --- controls -------------------------------------------------------------------------
  slider.addEventListener("input", () => setFrame(Number(slider.value)));
  const play = document.getElementById("play");
  let last = null;
  function tick(now) {
    if (!state.playing) return;
    if (last !== null && now - last >= 1000 / data.fps) {
      setFrame(state.frame + 1 < N ? state.frame + 1 : 0);
      last = now;
    } else if (last === null) last = now;
    requestAnimationFrame(tick);
  }
  play.addEventListener("click", () => {
    state.playing = !state.playing;
    play.textContent = state.playing ? "pause" : "play";
    last = null;
    if (state.playing) requestAnimationFrame(tick);
  });

  // for tests and scripts: the glTF bones' world positions and the view's camera
  state.boneWorld = function () {
    const out = {};
    for (const [name, bone] of Object.entries(state.bones)) {
      const v = new THREE.Vector3();
      bone.getWorldPosition(v);
      out[name] = [v.x, v.y, v.z];
    }
    return out;
  };
  state.viewCamera = function () {
    return { projection: camera.projectionMatrix.elements.slice(),
      world_inverse: camera.matrixWorldInverse.elements.slice(),
      width: renderer.domElement.width, height: renderer.domElement.height };
  };

  // --- the body ---------------------------------------------------------------------------
  function done() { setFrame(0); state.ready = true; }
  if (!data.glb) { done(); return; }
  const bytes = Uint8Array.from(atob(data.glb), (c) => c.charCodeAt(0));
  new THREE.GLTFLoader().parse(bytes.buffer, "", (gltf) => {
    const body = gltf.scene;
    body.traverse((o) => {
      if (o.isBone) state.bones[o.name] = o;
      if (o.isMesh) o.frustumCulled = false; // a skinned mesh's bounds are its rest pose's
    });
    scene.add(body);
    state.mixer = new THREE.AnimationMixer(body);
    const action = state.mixer.clipAction(gltf.animations[0]);
    action.setLoop(THREE.LoopOnce); // the last frame is at the clip's end: hold it, not wrap
    action.clampWhenFinished = true;
    action.play();
    done();
  }, (err) => { state.error = String(err); done(); });
})();
