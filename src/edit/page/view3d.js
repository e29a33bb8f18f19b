// The 3D view: the water mesh of one frame in the tank, with the slices' planes and the
// target drawn on the section, in WebGL2. It draws on demand, not in a loop.
const View3D = (() => {
  // ---- small matrix helpers (column-major, as WebGL wants) ----
  const Mat = {
    perspective(fovy, aspect, near, far) {
      const f = 1 / Math.tan(fovy / 2);
      const nf = 1 / (near - far);
      return new Float32Array([
        f / aspect, 0, 0, 0,
        0, f, 0, 0,
        0, 0, (far + near) * nf, -1,
        0, 0, 2 * far * near * nf, 0,
      ]);
    },
    lookAt(eye, center, up) {
      const f = norm(sub(center, eye));
      const s = norm(cross(f, up));
      const u = cross(s, f);
      return new Float32Array([
        s[0], u[0], -f[0], 0,
        s[1], u[1], -f[1], 0,
        s[2], u[2], -f[2], 0,
        -dot(s, eye), -dot(u, eye), dot(f, eye), 1,
      ]);
    },
    multiply(a, b) {
      const out = new Float32Array(16);
      for (let c = 0; c < 4; c++) {
        for (let r = 0; r < 4; r++) {
          let v = 0;
          for (let k = 0; k < 4; k++) v += a[k * 4 + r] * b[c * 4 + k];
          out[c * 4 + r] = v;
        }
      }
      return out;
    },
  };
  const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
  const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
  const scale = (a, k) => [a[0] * k, a[1] * k, a[2] * k];
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
  const norm = (a) => scale(a, 1 / (Math.hypot(a[0], a[1], a[2]) || 1));

  // ---- shaders ----
  const MESH_VS = `#version 300 es
in vec3 aPos;
in vec3 aNormal;
uniform mat4 uMVP;
out vec3 vPos;
out vec3 vNormal;
void main() {
  vPos = aPos;
  vNormal = aNormal;
  gl_Position = uMVP * vec4(aPos, 1.0);
}`;
  const MESH_FS = `#version 300 es
precision highp float;
in vec3 vPos;
in vec3 vNormal;
uniform vec3 uEye;
out vec4 outColor;
void main() {
  vec3 n = normalize(vNormal);
  if (!gl_FrontFacing) n = -n;
  vec3 v = normalize(uEye - vPos);
  vec3 key = normalize(vec3(0.35, 0.9, 0.45));
  vec3 fill = normalize(vec3(-0.6, 0.35, -0.55));
  float diffuse = 0.75 * max(dot(n, key), 0.0) + 0.25 * max(dot(n, fill), 0.0);
  float spec = 0.4 * pow(max(dot(n, normalize(key + v)), 0.0), 70.0);
  float rim = 0.3 * pow(1.0 - max(dot(n, v), 0.0), 3.0);
  vec3 water = vec3(0.12, 0.42, 0.74);
  vec3 c = water * (0.34 + 0.72 * diffuse) + vec3(spec) + rim * vec3(0.72, 0.86, 1.0);
  outColor = vec4(c, 1.0);
}`;
  // Lines are quads widened in screen space, since WebGL ignores lineWidth.
  const LINE_VS = `#version 300 es
in vec3 aA;
in vec3 aB;
in vec2 aSideEnd;
in vec4 aColor;
uniform mat4 uMVP;
uniform vec2 uViewport;
uniform float uWidth;
out vec4 vColor;
void main() {
  vec4 ca = uMVP * vec4(aA, 1.0);
  vec4 cb = uMVP * vec4(aB, 1.0);
  vec2 sa = ca.xy / ca.w * uViewport;
  vec2 sb = cb.xy / cb.w * uViewport;
  vec2 d = sb - sa;
  vec2 dir = length(d) > 1e-6 ? normalize(d) : vec2(1.0, 0.0);
  vec2 n = vec2(-dir.y, dir.x);
  vec4 c = mix(ca, cb, aSideEnd.y);
  c.xy += n * aSideEnd.x * uWidth / uViewport * c.w;
  gl_Position = c;
  vColor = aColor;
}`;
  const FLAT_VS = `#version 300 es
in vec3 aPos;
in vec4 aColor;
uniform mat4 uMVP;
out vec4 vColor;
void main() {
  gl_Position = uMVP * vec4(aPos, 1.0);
  vColor = aColor;
}`;
  const COLOR_FS = `#version 300 es
precision highp float;
in vec4 vColor;
uniform float uAlpha;
out vec4 outColor;
void main() {
  outColor = vec4(vColor.rgb, vColor.a * uAlpha);
}`;

  const GPU_MESHES = 64;
  const IDENTITY = new Float32Array([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]);
  const FOVY = (36 * Math.PI) / 180;

  function create(canvas) {
    // No multisampling: where the browser renders WebGL in software, the multisample resolve
    // made every frame a long task that held back the page (the end of a drag to its 3D frame
    // took twice as long). Lines are drawn as quads of their own width, so only the mesh's
    // silhouette shows the difference.
    const gl = canvas.getContext('webgl2', { antialias: false, alpha: false });
    if (!gl) return null;

    const meshProg = program(gl, MESH_VS, MESH_FS);
    const lineProg = program(gl, LINE_VS, COLOR_FS);
    const flatProg = program(gl, FLAT_VS, COLOR_FS);

    const scene = { length: 1, height: 1, width: 1, slices: [], section: null, curve: [] };
    const show = { planes: true, section: true };
    const camera = { center: [0.5, 0.5, 0.5], yaw: 0, pitch: 0, distance: 3 };
    // Until the user moves the camera, it keeps fitting the tank as the view resizes.
    let fitted = true;
    // Uploaded meshes by key, oldest first, so re-showing a recent frame skips the upload.
    const gpu = new Map();
    let current = null;
    let lines = null;
    let sectionLines = null;
    let planes = null;
    let planeEdges = null;
    let floor = null;
    let backdrop = null;
    let pending = false;
    let size = [1, 1];

    // A 3/4 view from the front left, at the distance where the tank fills most of the view:
    // the projected extent shrinks about as 1/distance, so a few rescalings converge.
    function fit() {
      const { length: L, height: H, width: W } = scene;
      camera.center = [L / 2, H * 0.35, W / 2];
      camera.yaw = (-35 * Math.PI) / 180;
      camera.pitch = (26 * Math.PI) / 180;
      camera.distance = 2 * Math.hypot(L, H, W);
      const corners = [];
      for (const x of [0, L]) for (const y of [0, H]) for (const z of [0, W]) corners.push([x, y, z]);
      for (let k = 0; k < 4; k++) {
        const { mvp } = matrices();
        let extent = 0;
        for (const [x, y, z] of corners) {
          const w = mvp[3] * x + mvp[7] * y + mvp[11] * z + mvp[15];
          const px = (mvp[0] * x + mvp[4] * y + mvp[8] * z + mvp[12]) / w;
          const py = (mvp[1] * x + mvp[5] * y + mvp[9] * z + mvp[13]) / w;
          extent = Math.max(extent, Math.abs(px), Math.abs(py));
        }
        camera.distance *= extent / 0.82;
      }
    }

    function eye() {
      const c = Math.cos(camera.pitch);
      const dir = [c * Math.sin(camera.yaw), Math.sin(camera.pitch), c * Math.cos(camera.yaw)];
      return add(camera.center, scale(dir, camera.distance));
    }

    function matrices() {
      const e = eye();
      const view = Mat.lookAt(e, camera.center, [0, 1, 0]);
      const proj = Mat.perspective(FOVY, size[0] / size[1], camera.distance * 0.02, camera.distance * 20);
      return { eye: e, mvp: Mat.multiply(proj, view) };
    }

    // ---- geometry of the overlays ----
    function lineBuffer(segments) {
      // segments: [[a, b, rgba], ...] → 6 vertices each of aA, aB, aSideEnd, aColor
      const corners = [[-1, 0], [1, 0], [1, 1], [-1, 0], [1, 1], [-1, 1]];
      const data = new Float32Array(segments.length * 6 * 12);
      let o = 0;
      for (const [a, b, col] of segments) {
        for (const [side, end] of corners) {
          data.set(a, o);
          data.set(b, o + 3);
          data[o + 6] = side;
          data[o + 7] = end;
          data.set(col, o + 8);
          o += 12;
        }
      }
      const vao = gl.createVertexArray();
      gl.bindVertexArray(vao);
      const vbo = gl.createBuffer();
      gl.bindBuffer(gl.ARRAY_BUFFER, vbo);
      gl.bufferData(gl.ARRAY_BUFFER, data, gl.STATIC_DRAW);
      attrib(lineProg, 'aA', 3, 48, 0);
      attrib(lineProg, 'aB', 3, 48, 12);
      attrib(lineProg, 'aSideEnd', 2, 48, 24);
      attrib(lineProg, 'aColor', 4, 48, 32);
      gl.bindVertexArray(null);
      return { vao, vbo, count: segments.length * 6 };
    }

    function triangleBuffer(vertices) {
      // vertices: [[x, y, z, r, g, b, a], ...], three per triangle
      const data = new Float32Array(vertices.flat());
      const vao = gl.createVertexArray();
      gl.bindVertexArray(vao);
      const vbo = gl.createBuffer();
      gl.bindBuffer(gl.ARRAY_BUFFER, vbo);
      gl.bufferData(gl.ARRAY_BUFFER, data, gl.STATIC_DRAW);
      attrib(flatProg, 'aPos', 3, 28, 0);
      attrib(flatProg, 'aColor', 4, 28, 12);
      gl.bindVertexArray(null);
      return { vao, vbo, count: vertices.length };
    }

    function attrib(prog, name, n, stride, offset) {
      const loc = gl.getAttribLocation(prog.program, name);
      gl.enableVertexAttribArray(loc);
      gl.vertexAttribPointer(loc, n, gl.FLOAT, false, stride, offset);
    }

    function release(buf) {
      if (!buf) return;
      gl.deleteVertexArray(buf.vao);
      gl.deleteBuffer(buf.vbo);
      if (buf.ibo) gl.deleteBuffer(buf.ibo);
    }

    function quad(p0, p1, p2, p3, col) {
      return [p0, p1, p2, p0, p2, p3].map((p) => [...p, ...col]);
    }

    // A vertical gradient in clip space behind everything.
    function buildBackdrop() {
      const top = [0.985, 0.99, 1, 1];
      const bottom = [0.87, 0.9, 0.935, 1];
      const v = (x, y, c) => [x, y, 0, ...c];
      backdrop = triangleBuffer([
        v(-1, -1, bottom), v(1, -1, bottom), v(1, 1, top),
        v(-1, -1, bottom), v(1, 1, top), v(-1, 1, top),
      ]);
    }

    function buildTank() {
      const { length: L, height: H, width: W } = scene;
      const col = [0.33, 0.4, 0.48, 1];
      const c = [[0, 0, 0], [L, 0, 0], [L, 0, W], [0, 0, W], [0, H, 0], [L, H, 0], [L, H, W], [0, H, W]];
      const edges = [[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4], [0, 4], [1, 5], [2, 6], [3, 7]];
      release(lines);
      lines = lineBuffer(edges.map(([a, b]) => [c[a], c[b], col]));
      release(floor);
      const y = -0.002 * H;
      floor = triangleBuffer(quad([0, y, 0], [0, y, W], [L, y, W], [L, y, 0], [0.78, 0.82, 0.87, 1]));
    }

    function buildPlanes() {
      const { length: L, height: H } = scene;
      const verts = [];
      const edges = [];
      const col = [0.93, 0.55, 0.2, 1];
      const edge = [0.93, 0.55, 0.2, 0.55];
      for (const z of scene.slices) {
        verts.push(...quad([0, 0, z], [L, 0, z], [L, H, z], [0, H, z], col));
        edges.push([[0, H, z], [L, H, z], edge], [[L, 0, z], [L, H, z], edge], [[0, 0, z], [0, H, z], edge]);
      }
      release(planes);
      release(planeEdges);
      planes = verts.length ? triangleBuffer(verts) : null;
      planeEdges = edges.length ? lineBuffer(edges) : null;
    }

    function buildSection() {
      release(sectionLines);
      sectionLines = null;
      if (scene.section === null) return;
      const x = scene.section;
      const red = [0.83, 0.18, 0.18, 1];
      const dark = [0.2, 0.25, 0.3, 1];
      const segs = [[[x, 0, 0], [x, 0, scene.width], dark]];
      for (let k = 1; k < scene.curve.length; k++) {
        const [z0, h0] = scene.curve[k - 1];
        const [z1, h1] = scene.curve[k];
        segs.push([[x, h0, z0], [x, h1, z1], red]);
      }
      const first = scene.curve[0];
      const last = scene.curve[scene.curve.length - 1];
      if (first) segs.push([[x, 0, first[0]], [x, first[1], first[0]], [0.83, 0.18, 0.18, 0.5]]);
      if (last) segs.push([[x, 0, last[0]], [x, last[1], last[0]], [0.83, 0.18, 0.18, 0.5]]);
      sectionLines = lineBuffer(segs);
    }

    function upload(key, mesh) {
      let entry = gpu.get(key);
      if (entry) {
        gpu.delete(key);
        gpu.set(key, entry);
        return entry;
      }
      const vao = gl.createVertexArray();
      gl.bindVertexArray(vao);
      const vbo = gl.createBuffer();
      gl.bindBuffer(gl.ARRAY_BUFFER, vbo);
      gl.bufferData(gl.ARRAY_BUFFER, mesh.vertices, gl.STATIC_DRAW);
      const posLoc = gl.getAttribLocation(meshProg.program, 'aPos');
      const nLoc = gl.getAttribLocation(meshProg.program, 'aNormal');
      // Positions then normals, as the bin layout stores them.
      gl.enableVertexAttribArray(posLoc);
      gl.vertexAttribPointer(posLoc, 3, gl.FLOAT, false, 0, 0);
      gl.enableVertexAttribArray(nLoc);
      gl.vertexAttribPointer(nLoc, 3, gl.FLOAT, false, 0, mesh.vertexCount * 12);
      const ibo = gl.createBuffer();
      gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, ibo);
      gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, mesh.indices, gl.STATIC_DRAW);
      gl.bindVertexArray(null);
      entry = { vao, vbo, ibo, count: mesh.indices.length };
      gpu.set(key, entry);
      while (gpu.size > GPU_MESHES) {
        const [oldKey, old] = gpu.entries().next().value;
        if (oldKey === current) break;
        release(old);
        gpu.delete(oldKey);
      }
      return entry;
    }

    // ---- drawing ----
    function resize() {
      const r = canvas.getBoundingClientRect();
      const dpr = window.devicePixelRatio || 1;
      size = [Math.max(1, Math.round(r.width * dpr)), Math.max(1, Math.round(r.height * dpr))];
      canvas.width = size[0];
      canvas.height = size[1];
      if (fitted) fit();
      render();
    }

    function render() {
      pending = false;
      gl.viewport(0, 0, size[0], size[1]);
      gl.clearColor(0.94, 0.95, 0.97, 1);
      gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
      const { eye: e, mvp } = matrices();
      gl.disable(gl.BLEND);
      gl.disable(gl.CULL_FACE);
      gl.disable(gl.DEPTH_TEST);
      drawFlat(backdrop, IDENTITY, 1);
      gl.enable(gl.DEPTH_TEST);
      gl.depthMask(true);

      if (floor) drawFlat(floor, mvp, 1);

      const mesh = current !== null ? gpu.get(current) : null;
      if (mesh) {
        gl.useProgram(meshProg.program);
        gl.uniformMatrix4fv(meshProg.u('uMVP'), false, mvp);
        gl.uniform3fv(meshProg.u('uEye'), e);
        gl.bindVertexArray(mesh.vao);
        gl.drawElements(gl.TRIANGLES, mesh.count, gl.UNSIGNED_INT, 0);
      }

      gl.enable(gl.BLEND);
      gl.blendFunc(gl.SRC_ALPHA, gl.ONE_MINUS_SRC_ALPHA);
      if (lines) drawLines(lines, mvp, 1.4, 1);
      if (show.section && sectionLines) {
        drawLines(sectionLines, mvp, 2.6, 1);
        // Again without depth test, faintly: the part of the target under the water shows.
        gl.disable(gl.DEPTH_TEST);
        drawLines(sectionLines, mvp, 2.0, 0.3);
        gl.enable(gl.DEPTH_TEST);
      }
      if (show.planes && planes) {
        gl.depthMask(false);
        drawFlat(planes, mvp, 0.06);
        drawLines(planeEdges, mvp, 1, 1);
        gl.depthMask(true);
      }
      gl.bindVertexArray(null);
    }

    function drawFlat(buf, mvp, alpha) {
      gl.useProgram(flatProg.program);
      gl.uniformMatrix4fv(flatProg.u('uMVP'), false, mvp);
      gl.uniform1f(flatProg.u('uAlpha'), alpha);
      gl.bindVertexArray(buf.vao);
      gl.drawArrays(gl.TRIANGLES, 0, buf.count);
    }

    function drawLines(buf, mvp, widthCss, alpha) {
      const dpr = window.devicePixelRatio || 1;
      gl.useProgram(lineProg.program);
      gl.uniformMatrix4fv(lineProg.u('uMVP'), false, mvp);
      gl.uniform2f(lineProg.u('uViewport'), size[0], size[1]);
      gl.uniform1f(lineProg.u('uWidth'), widthCss * dpr);
      gl.uniform1f(lineProg.u('uAlpha'), alpha);
      gl.bindVertexArray(buf.vao);
      gl.drawArrays(gl.TRIANGLES, 0, buf.count);
    }

    function scheduleRender() {
      if (pending) return;
      pending = true;
      requestAnimationFrame(render);
    }

    // ---- camera interaction ----
    let pointer = null;
    canvas.addEventListener('pointerdown', (ev) => {
      const pan = ev.button === 2 || (ev.button === 0 && ev.shiftKey);
      if (ev.button !== 0 && !pan) return;
      ev.preventDefault();
      pointer = { id: ev.pointerId, x: ev.clientX, y: ev.clientY, pan };
      fitted = false;
      canvas.setPointerCapture(ev.pointerId);
      canvas.classList.add('dragging');
    });
    canvas.addEventListener('pointermove', (ev) => {
      if (!pointer || ev.pointerId !== pointer.id) return;
      const dx = ev.clientX - pointer.x;
      const dy = ev.clientY - pointer.y;
      pointer.x = ev.clientX;
      pointer.y = ev.clientY;
      if (pointer.pan) {
        const e = eye();
        const f = norm(sub(camera.center, e));
        const right = norm(cross(f, [0, 1, 0]));
        const up = cross(right, f);
        const perPixel = (2 * camera.distance * Math.tan(FOVY / 2)) / canvas.getBoundingClientRect().height;
        camera.center = add(camera.center, add(scale(right, -dx * perPixel), scale(up, dy * perPixel)));
      } else {
        camera.yaw -= dx * 0.008;
        camera.pitch = Math.min(1.5, Math.max(-1.5, camera.pitch + dy * 0.008));
      }
      scheduleRender();
    });
    const endPointer = (ev) => {
      if (!pointer || ev.pointerId !== pointer.id) return;
      pointer = null;
      canvas.classList.remove('dragging');
    };
    canvas.addEventListener('pointerup', endPointer);
    canvas.addEventListener('pointercancel', endPointer);
    canvas.addEventListener('contextmenu', (ev) => ev.preventDefault());
    canvas.addEventListener('wheel', (ev) => {
      ev.preventDefault();
      const unit = ev.deltaMode === 1 ? 16 : ev.deltaMode === 2 ? 400 : 1;
      camera.distance *= Math.exp(ev.deltaY * unit * 0.0015);
      fitted = false;
      scheduleRender();
    }, { passive: false });

    buildBackdrop();
    new ResizeObserver(resize).observe(canvas);

    return {
      // The tank and the scene's width; refits the camera when they change.
      setScene(length, height, width) {
        if (scene.length === length && scene.height === height && scene.width === width && lines) return;
        Object.assign(scene, { length, height, width });
        buildTank();
        buildPlanes();
        buildSection();
        fit();
        scheduleRender();
      },
      setSlices(zs) {
        if (zs.length === scene.slices.length && zs.every((z, i) => z === scene.slices[i])) return;
        scene.slices = zs.slice();
        buildPlanes();
        scheduleRender();
      },
      // The section's x and the target curve on it as [z, h] pairs.
      setSection(x, curve) {
        scene.section = x;
        scene.curve = curve;
        buildSection();
        scheduleRender();
      },
      setVisible(which, on) {
        show[which] = on;
        scheduleRender();
      },
      resetView() {
        fitted = true;
        fit();
        scheduleRender();
      },
      // Shows a decoded mesh now (not at the next animation frame), so the caller can time it.
      drawMesh(key, mesh) {
        upload(key, mesh);
        current = key;
        render();
      },
      // Waits for the GPU to finish the commands given so far.
      finish() {
        gl.finish();
      },
    };
  }

  function program(gl, vsText, fsText) {
    const compile = (type, text) => {
      const sh = gl.createShader(type);
      gl.shaderSource(sh, text);
      gl.compileShader(sh);
      if (!gl.getShaderParameter(sh, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(sh));
      return sh;
    };
    const p = gl.createProgram();
    gl.attachShader(p, compile(gl.VERTEX_SHADER, vsText));
    gl.attachShader(p, compile(gl.FRAGMENT_SHADER, fsText));
    gl.linkProgram(p);
    if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(p));
    const uniforms = new Map();
    return {
      program: p,
      u(name) {
        if (!uniforms.has(name)) uniforms.set(name, gl.getUniformLocation(p, name));
        return uniforms.get(name);
      },
    };
  }

  // Decodes the `bin` mesh layout (docs/editor.md): a 24-byte header, then positions and
  // normals as f32 and triangle indices as u32, little-endian.
  function decode(buffer) {
    const view = new DataView(buffer);
    if (buffer.byteLength < 24) throw new Error('mesh answer shorter than its header');
    const magic = String.fromCharCode(view.getUint8(0), view.getUint8(1), view.getUint8(2), view.getUint8(3));
    if (magic !== 'WDBM') throw new Error('mesh answer is not a WDBM mesh');
    const version = view.getUint32(4, true);
    if (version !== 1) throw new Error(`mesh layout version ${version} is not 1`);
    const frame = view.getUint32(8, true);
    const v = view.getUint32(12, true);
    const t = view.getUint32(16, true);
    const expected = 24 + 24 * v + 12 * t;
    if (buffer.byteLength !== expected) {
      throw new Error(`mesh answer has ${buffer.byteLength} bytes, its header says ${expected}`);
    }
    // Typed arrays on the platform's byte order; every platform a browser runs on is
    // little-endian, as the layout is.
    return {
      frame,
      vertexCount: v,
      vertices: new Float32Array(buffer, 24, 6 * v),
      indices: new Uint32Array(buffer, 24 + 24 * v, 3 * t),
      bytes: buffer.byteLength,
    };
  }

  return { create, decode };
})();
