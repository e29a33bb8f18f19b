// The page's state and its conversation with the server: edits go out as POST /api/select
// with increasing sequence numbers, selections and meshes come back and are drawn unless a
// newer one has been drawn already.
(() => {
  const $ = (id) => document.getElementById(id);
  const token = new URLSearchParams(location.search).get('token') || '';

  // The edit's parameters, as history and the dirty check see them.
  const KEYS = ['target', 'alpha', 'method', 'align', 'slices', 'fixed_slice', 'section'];
  const HISTORY_LIMIT = 500;
  const MESH_ENTRIES = 2000;
  const MESH_BYTES = 300e6;
  const PREFETCH = 3;

  const test = {
    ready: false,
    handles: () => (editor ? editor.clientHandles() : []),
    drawn: {
      selectionSeq: null,
      selectionDigest: null,
      members: [],
      meshDigest: null,
      meshFrame: null,
      meshDraws: 0,
    },
    latencies: [],
    frameSwitches: [],
    errors: [],
  };
  window.wavedbTest = test;

  let editor = null;
  let view = null;
  let state = null;
  let params = null;
  let meshAvailable = false;

  // The newest selection drawn.
  let selection = null;
  let digest = null;
  let drawnSeq = -Infinity;
  let band = { low: 0, high: 1 };

  let nextSeq = 1;
  const inflight = new Set();
  // Per key, the newest seq of a request that carried it: decides whether a refused request
  // was the last word on that key.
  const lastSentSeq = new Map();
  // What the server holds per key, from the newest successful request that carried it.
  const server = { values: {}, seq: {} };

  const history = { entries: [], index: -1 };
  let savedSnapshot = null;

  // Meshes by `${digest}:${frame}`, least recently used first.
  const meshes = new Map();
  let meshBytes = 0;
  const meshRequests = new Map();
  const meshFailed = new Set();
  let frameIndex = 0;
  let playing = false;
  let lastAdvance = 0;

  // Drags waiting for their final selection and its mesh to be drawn, by seq.
  const pendingLatency = new Map();

  // ---- helpers ----
  const clone = (v) => JSON.parse(JSON.stringify(v));

  // JSON with sorted keys, so equal edits compare equal whatever order their keys came in.
  function canonical(v) {
    if (Array.isArray(v)) return `[${v.map(canonical).join(',')}]`;
    if (v && typeof v === 'object') {
      return `{${Object.keys(v).sort().map((k) => `${JSON.stringify(k)}:${canonical(v[k])}`).join(',')}}`;
    }
    return JSON.stringify(v);
  }
  const snapshot = (p) => canonical(Object.fromEntries(KEYS.map((k) => [k, p[k]])));
  const pick = (p, keys) => Object.fromEntries(keys.map((k) => [k, clone(p[k])]));

  function api(path, { method = 'GET', body } = {}) {
    const headers = { Authorization: `Bearer ${token}` };
    const init = { method, headers, cache: 'no-store' };
    if (body !== undefined) {
      headers['Content-Type'] = 'application/json';
      init.body = JSON.stringify(body);
    }
    return fetch(path, init);
  }

  async function errorMessage(res) {
    try {
      const body = await res.json();
      if (body && typeof body.error === 'string') return body.error;
    } catch (_) {
      // Not JSON: fall back on the status line.
    }
    return `${res.status} ${res.statusText}`.trim();
  }

  function showError(message) {
    $('error').textContent = message;
    $('error').title = message;
    test.errors.push(message);
  }
  const clearError = () => {
    $('error').textContent = '';
    $('error').title = '';
  };
  const setStatus = (text) => {
    $('status').textContent = text;
  };

  // ---- selections ----
  // Sends an edit: `seq` is its sequence number, `done` settles once its answer is handled.
  function postSelect(values) {
    const seq = nextSeq++;
    const keys = Object.keys(values);
    for (const k of keys) lastSentSeq.set(k, seq);
    const done = (async () => {
      let res;
      try {
        res = await api('/api/select', { method: 'POST', body: { ...values, seq } });
      } catch (e) {
        showError(`cannot reach the server: ${e.message}`);
        return;
      }
      if (res.status === 409) {
        resendLost(keys, seq);
        return;
      }
      if (!res.ok) {
        showError(await errorMessage(res));
        revert(keys, seq);
        return;
      }
      let sel;
      try {
        sel = await res.json();
      } catch (e) {
        showError(`the selection answer is not JSON: ${e.message}`);
        return;
      }
      const answered = Number(res.headers.get('X-Wavedb-Seq') || seq);
      for (const k of keys) {
        if ((server.seq[k] ?? -Infinity) < seq) {
          server.values[k] = clone(values[k]);
          server.seq[k] = seq;
        }
      }
      clearError();
      describeAnswer(res, answered);
      drawSelection(sel, res.headers.get('X-Wavedb-Digest'), answered);
    })();
    inflight.add(done);
    done.finally(() => inflight.delete(done));
    return { seq, done };
  }

  // A 409 means a newer edit reached the server first; whatever only this request carried
  // is sent again, so no key's change is lost.
  function resendLost(keys, seq) {
    const lost = keys.filter((k) => lastSentSeq.get(k) === seq);
    if (lost.length) postSelect(pick(params, lost));
  }

  // A refused value: the page goes back to what the server holds for that key.
  function revert(keys, seq) {
    const refused = keys.filter((k) => lastSentSeq.get(k) === seq && k in server.values);
    if (!refused.length) return;
    for (const k of refused) params[k] = clone(server.values[k]);
    const snap = snapshot(params);
    if (history.index > 0 && history.entries[history.index - 1] === snap) {
      history.entries.length = history.index;
      history.index -= 1;
    } else {
      history.entries[history.index] = snap;
    }
    syncControls();
    updateHistoryButtons();
    updateDirty();
  }

  function describeAnswer(res, seq) {
    const cache = res.headers.get('X-Wavedb-Cache');
    const timing = /dur=([\d.]+)/.exec(res.headers.get('Server-Timing') || '');
    const parts = [`selection ${seq}`];
    if (cache) parts.push(cache === 'hit' ? 'from the cache' : 'computed');
    if (timing) parts.push(`${Math.round(Number(timing[1]))} ms on the server`);
    $('answer-info').textContent = parts.join(' · ');
  }

  function drawSelection(sel, dig, seq) {
    if (seq < drawnSeq) return;
    const now = performance.now();
    drawnSeq = seq;
    selection = sel;
    digest = dig;
    // A failed mesh is not asked for again within one selection (playback would retry it
    // every frame), but a new selection gives it another chance.
    meshFailed.clear();
    const heights = sel.section_heights || [];
    if (heights.length) band = { low: Math.min(...heights), high: Math.max(...heights) };
    editor.set({ selection: sel, band });
    const ids = sel.member_ids || [];
    Object.assign(test.drawn, {
      selectionSeq: seq,
      selectionDigest: dig,
      members: sel.slices.map((s) => (ids[s.member] !== undefined ? ids[s.member] : '')),
    });
    if (view) view.setSlices(sel.slices.map((s) => s.z));

    for (const [k, entry] of pendingLatency) {
      if (entry.seq < seq) pendingLatency.delete(k);
      else if (entry.seq === seq) {
        entry.selectionDrawn = now;
        entry.digest = dig;
      }
    }
    if (meshAvailable) {
      showMesh();
    } else {
      for (const entry of pendingLatency.values()) {
        if (entry.selectionDrawn !== null) finishLatency(entry);
      }
      test.ready = true;
    }
    scheduleTables();
  }

  // The metrics and the slice table follow the plot at the next animation frame, once for
  // all the selections drawn meanwhile: the mesh request goes out first, and a drag's many
  // selections rebuild the tables once a frame at most.
  let tablesPending = false;
  function scheduleTables() {
    if (tablesPending) return;
    tablesPending = true;
    requestAnimationFrame(() => {
      tablesPending = false;
      renderMetrics();
      renderTable();
    });
  }

  function finishLatency(entry) {
    pendingLatency.delete(entry.seq);
    test.latencies.push({
      seq: entry.seq,
      dragEnd: entry.dragEnd,
      selectionDrawn: entry.selectionDrawn,
      meshDrawn: entry.meshDrawn,
    });
  }

  // Continuous edits (a drag, a slider) keep at most one request in flight: values arriving
  // meanwhile are held and only the latest is sent when the answer comes.
  function liveChannel(key) {
    let busy = false;
    let held;
    let last = null;
    // Whether `value` is what this channel sent last and no other request (an undo, say)
    // has carried the key since.
    const alreadySent = (value) =>
      last !== null && last.value === canonical(value) && lastSentSeq.get(key) === last.seq;
    function post(value) {
      const sent = postSelect({ [key]: value });
      last = { value: canonical(value), seq: sent.seq };
      return sent;
    }
    function send(value) {
      busy = true;
      post(value).done.finally(() => {
        busy = false;
        const next = held;
        held = undefined;
        if (next !== undefined && !alreadySent(next)) send(next);
      });
    }
    return {
      input(value) {
        if (busy) held = value;
        else send(value);
      },
      // The gesture's end, sent at once whatever is in flight; `always` sends even a value
      // already sent. Returns the seq, or null when nothing was sent.
      final(value, always) {
        held = undefined;
        if (!always && alreadySent(value)) return null;
        return post(value).seq;
      },
    };
  }
  const channels = {
    target: liveChannel('target'),
    alpha: liveChannel('alpha'),
    section: liveChannel('section'),
  };

  // ---- history and the dirty mark ----
  function pushHistory() {
    const snap = snapshot(params);
    if (history.entries[history.index] !== snap) {
      history.entries.length = history.index + 1;
      history.entries.push(snap);
      if (history.entries.length > HISTORY_LIMIT) history.entries.shift();
      history.index = history.entries.length - 1;
    }
    updateHistoryButtons();
    updateDirty();
  }

  function travel(step) {
    const to = history.index + step;
    if (to < 0 || to >= history.entries.length || editor.dragging()) return;
    history.index = to;
    params = { ...params, ...JSON.parse(history.entries[to]) };
    syncControls();
    postSelect(pick(params, KEYS));
    updateHistoryButtons();
    updateDirty();
  }
  const undo = () => travel(-1);
  const redo = () => travel(1);

  function updateHistoryButtons() {
    $('undo').disabled = history.index <= 0;
    $('redo').disabled = history.index >= history.entries.length - 1;
  }

  const isDirty = () => savedSnapshot === null || snapshot(params) !== savedSnapshot;
  function updateDirty() {
    const dirty = isDirty();
    $('dirty').hidden = !dirty;
    document.title = dirty ? '• wavedb edit' : 'wavedb edit';
  }

  // ---- controls ----
  function syncControls() {
    $('alpha').value = params.alpha;
    $('alpha-value').textContent = Number(params.alpha).toFixed(2);
    $('method').value = params.method;
    $('align').value = params.align;
    $('slices').value = params.slices;
    $('fixed-slice').value = params.fixed_slice;
    $('fixed-slice').max = Math.max(0, params.slices - 1);
    $('section').value = params.section;
    updateSectionLabels();
    editor.set({ target: params.target, slices: params.slices });
    updateSectionLine();
  }

  function updateSectionLabels() {
    const x = Number(params.section);
    $('section-value').textContent = `${x.toFixed(3)} m`;
    $('section-caption').textContent = `at x = ${x.toFixed(3)} m`;
  }

  function updateSectionLine() {
    if (view) view.setSection(Number(params.section), Targets.curve(params.target, params.width, 200));
  }

  // A discrete change: one key, one request, one history entry.
  function change(key, value) {
    params[key] = value;
    postSelect({ [key]: value });
    pushHistory();
  }

  // The slider's value on its step grid, without the binary noise of min + n·step.
  const sliderValue = (input) => Number(Number(input.value).toPrecision(12));

  function wireControls() {
    $('alpha').addEventListener('input', () => {
      params.alpha = sliderValue($('alpha'));
      $('alpha-value').textContent = params.alpha.toFixed(2);
      channels.alpha.input(params.alpha);
      updateDirty();
    });
    $('alpha').addEventListener('change', () => {
      params.alpha = sliderValue($('alpha'));
      channels.alpha.final(params.alpha, false);
      pushHistory();
    });
    $('section').addEventListener('input', () => {
      params.section = sliderValue($('section'));
      updateSectionLabels();
      updateSectionLine();
      channels.section.input(params.section);
      updateDirty();
    });
    $('section').addEventListener('change', () => {
      params.section = sliderValue($('section'));
      channels.section.final(params.section, false);
      pushHistory();
    });
    $('method').addEventListener('change', () => change('method', $('method').value));
    $('align').addEventListener('change', () => change('align', $('align').value));
    $('slices').addEventListener('change', () => {
      const n = $('slices').valueAsNumber;
      if (!Number.isFinite(n)) {
        syncControls();
        return;
      }
      change('slices', n);
      $('fixed-slice').max = Math.max(0, n - 1);
      editor.set({ slices: n });
    });
    $('fixed-slice').addEventListener('change', () => {
      const k = $('fixed-slice').valueAsNumber;
      if (!Number.isFinite(k)) {
        syncControls();
        return;
      }
      change('fixed_slice', k);
    });

    const range = () => band.high - band.low;
    const presets = {
      'preset-flat': () => ({ preset: 'flat', height: (band.low + band.high) / 2 }),
      'preset-ramp': () => ({ preset: 'ramp', from: band.low + 0.2 * range(), to: band.low + 0.8 * range() }),
      'preset-bump': () => ({
        preset: 'bump',
        base: band.low + 0.2 * range(),
        peak: band.low + 0.9 * range(),
        center: params.width / 2,
        width: params.width,
      }),
    };
    for (const [id, make] of Object.entries(presets)) {
      $(id).addEventListener('click', () => {
        if (editor.dragging()) return;
        const target = make();
        for (const k of Object.keys(target)) {
          if (typeof target[k] === 'number') target[k] = Number(target[k].toPrecision(6));
        }
        change('target', target);
        editor.set({ target });
        updateSectionLine();
      });
    }

    $('undo').addEventListener('click', undo);
    $('redo').addEventListener('click', redo);
    $('save').addEventListener('click', save);

    document.addEventListener('keydown', (ev) => {
      const el = ev.target;
      const typing = el instanceof HTMLInputElement && (el.type === 'number' || el.type === 'text');
      const mod = ev.ctrlKey || ev.metaKey;
      const key = (ev.key || '').toLowerCase();
      if (mod && !ev.altKey && key === 'z') {
        if (typing) return;
        ev.preventDefault();
        if (ev.shiftKey) redo();
        else undo();
      } else if (mod && !ev.altKey && key === 'y') {
        if (typing) return;
        ev.preventDefault();
        redo();
      } else if ((ev.key === 'Delete' || ev.key === 'Backspace') && !mod && !typing) {
        if (editor.deleteSelected()) ev.preventDefault();
      }
    });

    window.addEventListener('beforeunload', (ev) => {
      if (!params || !isDirty()) return;
      ev.preventDefault();
      ev.returnValue = '';
    });
  }

  // ---- the target editor's gestures ----
  const editorCallbacks = {
    onInput(target) {
      params.target = target;
      updateSectionLine();
      channels.target.input(target);
      updateDirty();
    },
    onCommit(target, { dragged, at }) {
      params.target = target;
      updateSectionLine();
      const seq = channels.target.final(target, true);
      if (dragged) {
        pendingLatency.set(seq, { seq, dragEnd: at, selectionDrawn: null, meshDrawn: null, digest: null });
      }
      pushHistory();
    },
    onNotice: setStatus,
  };

  // ---- save ----
  async function save() {
    if (editor.dragging()) return;
    $('save').disabled = true;
    setStatus('saving…');
    // An answer may send a held value on, so wait until nothing is in flight at all.
    while (inflight.size) await Promise.allSettled([...inflight]);
    const snap = snapshot(params);
    try {
      const res = await api('/api/save', { method: 'POST' });
      if (!res.ok) {
        showError(await errorMessage(res));
        setStatus('not saved');
        return;
      }
      const answer = await res.json();
      savedSnapshot = snap;
      if (answer.node) state.node = answer.node;
      renderEditing();
      clearError();
      setStatus(`saved to ${answer.path}`);
      updateDirty();
    } catch (e) {
      showError(`cannot reach the server: ${e.message}`);
      setStatus('not saved');
    } finally {
      $('save').disabled = false;
    }
  }

  // ---- panels ----
  function renderEditing() {
    const box = $('editing');
    box.textContent = '';
    const code = (text) => {
      const c = document.createElement('code');
      c.textContent = text;
      return c;
    };
    box.append('editing ', code(state.node), ' of ', code(state.pipeline));
    if (state.save_to && state.save_to !== state.pipeline) box.append(' · saves to ', code(state.save_to));
    box.title = box.textContent;
  }

  function renderMetrics() {
    const m = selection.metrics || {};
    const box = $('metrics');
    box.textContent = '';
    const cell = (name, value, unit, sub) => {
      const div = document.createElement('div');
      div.className = 'metric';
      const n = document.createElement('span');
      n.className = 'name';
      n.textContent = name;
      const v = document.createElement('span');
      v.className = 'value';
      v.textContent = unit && Number.isFinite(value) ? `${Fmt.sig(value)} ${unit}` : Fmt.sig(value);
      div.append(n, v);
      if (sub) {
        const s = document.createElement('span');
        s.className = 'sub';
        s.textContent = sub;
        div.append(s);
      }
      box.append(div);
    };
    cell('peak error', m.peak_error, 'm');
    cell('simultaneous error', m.simultaneous_error, 'm',
      Number.isFinite(m.simultaneous_time) ? `at ${Fmt.sig(m.simultaneous_time)} s` : '');
    cell('seam', m.seam, 'm');
    cell('seam over the tank', m.seam_field, 'm');
    cell('objective S', selection.objective, '', `α = ${Fmt.sig(selection.alpha)}`);
  }

  function renderTable() {
    const body = $('slices-table').tBodies[0];
    body.textContent = '';
    const ids = selection.member_ids || [];
    selection.slices.forEach((s, i) => {
      const tr = document.createElement('tr');
      const out = Targets.outsideBand(s.target, band);
      if (out) tr.classList.add('outside');
      if (i === selection.fixed_slice) {
        tr.classList.add('fixed');
        tr.title = 'the fixed slice';
      }
      const cells = [
        String(i),
        Fmt.sig(s.z),
        Fmt.sig(s.target),
        ids[s.member] !== undefined ? ids[s.member] : `#${s.member}`,
        Fmt.sig(s.height),
        out ? 'outside the reachable band' : '',
      ];
      cells.forEach((text, c) => {
        const td = document.createElement('td');
        td.textContent = text;
        if (c === 3) td.className = 'member';
        if (c === 5) td.className = 'note';
        tr.append(td);
      });
      body.append(tr);
    });
  }

  // ---- meshes and time ----
  const meshKey = (d, f) => `${d}:${f}`;
  const currentFrame = () => state.frames[frameIndex];

  function cacheGet(key) {
    const mesh = meshes.get(key);
    if (mesh) {
      meshes.delete(key);
      meshes.set(key, mesh);
    }
    return mesh;
  }

  function cachePut(key, mesh) {
    meshes.set(key, mesh);
    meshBytes += mesh.bytes;
    while (meshes.size > MESH_ENTRIES || meshBytes > MESH_BYTES) {
      const [oldKey, old] = meshes.entries().next().value;
      meshes.delete(oldKey);
      meshBytes -= old.bytes;
    }
  }

  // The mesh, from the cache or the server; null when superseded (409) or failed. `seq` is
  // the edit the mesh is asked for: the server refuses the request once a newer one applies.
  function fetchMesh(dig, frame, seq) {
    const key = meshKey(dig, frame);
    if (meshes.has(key)) return Promise.resolve(cacheGet(key));
    if (meshFailed.has(key)) return Promise.resolve(null);
    const pending = meshRequests.get(key);
    if (pending && pending.seq >= seq) return pending.promise;
    // A request for the same mesh made for an older edit may come back refused because of
    // this very edit (a drag's last moves often repeat its last target): ask again then.
    const promise = (pending ? pending.promise : Promise.resolve(null))
      .then((mesh) => (mesh || meshFailed.has(key) ? mesh : requestMesh(key, dig, frame, seq)));
    meshRequests.set(key, { seq, promise });
    promise.finally(() => {
      const current = meshRequests.get(key);
      if (current && current.promise === promise) meshRequests.delete(key);
    });
    return promise;
  }

  async function requestMesh(key, dig, frame, seq) {
    try {
      const q = `frame=${encodeURIComponent(frame)}&digest=${encodeURIComponent(dig)}&seq=${seq}`;
      const res = await api(`/api/mesh?${q}`);
      if (res.status === 409) return null;
      if (!res.ok) {
        meshFailed.add(key);
        showError(await errorMessage(res));
        return null;
      }
      const mesh = View3D.decode(await res.arrayBuffer());
      cachePut(key, mesh);
      return mesh;
    } catch (e) {
      meshFailed.add(key);
      showError(`mesh of frame ${frame}: ${e.message}`);
      return null;
    }
  }

  // Shows the current selection's mesh at the current frame: now when cached (returns
  // true), else when it arrives, if it is still the one wanted then.
  function showMesh() {
    if (!meshAvailable || digest === null) return false;
    const frame = currentFrame();
    const key = meshKey(digest, frame);
    const cached = cacheGet(key);
    if (cached) {
      drawMesh(key, cached, digest, frame);
      return true;
    }
    const dig = digest;
    fetchMesh(dig, frame, drawnSeq).then((mesh) => {
      if (mesh && dig === digest && frame === currentFrame()) drawMesh(key, mesh, dig, frame);
    });
    return false;
  }

  function drawMesh(key, mesh, dig, frame) {
    view.drawMesh(key, mesh);
    view.finish();
    const now = performance.now();
    test.drawn.meshDigest = dig;
    test.drawn.meshFrame = frame;
    test.drawn.meshDraws += 1;
    for (const entry of [...pendingLatency.values()]) {
      if (entry.selectionDrawn !== null && entry.digest === dig) {
        entry.meshDrawn = now;
        finishLatency(entry);
      }
    }
    test.ready = true;
  }

  function updateTimeLabel() {
    const t = state.times[frameIndex];
    $('time-label').textContent = `frame ${currentFrame()} · t = ${Number.isFinite(t) ? t.toFixed(3) : '–'} s`;
  }

  function setFrameIndex(i) {
    frameIndex = i;
    $('time').value = i;
    updateTimeLabel();
  }

  function prefetchAhead() {
    if (!meshAvailable || digest === null) return;
    const n = state.frames.length;
    for (let k = 1; k <= PREFETCH; k++) fetchMesh(digest, state.frames[(frameIndex + k) % n], drawnSeq);
  }

  // Seconds from frame i to the next one; the wrap back to the start takes a mean step.
  function spacing(i) {
    const t = state.times;
    if (i + 1 < t.length) return t[i + 1] - t[i];
    return t.length > 1 ? (t[t.length - 1] - t[0]) / (t.length - 1) : 0.04;
  }

  // Advances when the frame's time has come and the next mesh is here, so a slow answer
  // slows the playback instead of skipping frames.
  function tick(now) {
    if (!playing) return;
    const n = state.frames.length;
    const next = (frameIndex + 1) % n;
    const due = lastAdvance + spacing(frameIndex) * 1000;
    const ready = !meshAvailable || digest === null || meshes.has(meshKey(digest, state.frames[next]));
    if (now >= due && ready) {
      // Keep the real rhythm unless far behind (a stall), then restart it from now.
      lastAdvance = now - due < 250 ? due : now;
      setFrameIndex(next);
      showMesh();
    }
    prefetchAhead();
    requestAnimationFrame(tick);
  }

  function setPlaying(on) {
    playing = on && state.frames.length > 1;
    $('play').textContent = playing ? 'Pause' : 'Play';
    if (playing) {
      lastAdvance = performance.now();
      prefetchAhead();
      requestAnimationFrame(tick);
    }
  }

  function wireTime() {
    const slider = $('time');
    slider.max = Math.max(0, state.frames.length - 1);
    slider.addEventListener('input', () => {
      const t0 = performance.now();
      setFrameIndex(Number(slider.value));
      if (showMesh()) test.frameSwitches.push(performance.now() - t0);
    });
    $('play').addEventListener('click', () => setPlaying(!playing));
    $('toggle-planes').addEventListener('change', (ev) => view && view.setVisible('planes', ev.target.checked));
    $('toggle-section').addEventListener('change', (ev) => view && view.setVisible('section', ev.target.checked));
    $('reset-view').addEventListener('click', () => view && view.resetView());
    setFrameIndex(0);
  }

  function showViewMessage(text) {
    const box = $('view-message');
    box.textContent = text;
    box.hidden = false;
  }

  // ---- start ----
  async function start() {
    editor = Editor.create($('section-canvas'), editorCallbacks);
    try {
      view = View3D.create($('view3d'));
    } catch (e) {
      showError(`3D view: ${e.message}`);
    }
    setStatus('loading…');
    let res;
    try {
      res = await api('/api/state');
    } catch (e) {
      showError(`cannot reach the server: ${e.message}`);
      return;
    }
    if (!res.ok) {
      showError(await errorMessage(res));
      setStatus('');
      return;
    }
    state = await res.json();
    params = clone(state.params);
    for (const k of KEYS) {
      server.values[k] = clone(params[k]);
      server.seq[k] = state.seq;
    }
    nextSeq = state.seq + 1;
    history.entries = [snapshot(params)];
    history.index = 0;
    savedSnapshot = state.dirty ? null : snapshot(params);
    band = state.band;

    const section = $('section');
    section.min = state.section_range[0];
    section.max = state.section_range[1];
    section.step = state.section_step;
    $('slices').max = Math.min(state.max_slices, 200);
    editor.set({ width: params.width, band, maxPoints: state.max_points });
    if (view) view.setScene(state.tank.length, state.tank.height, params.width);
    syncControls();
    renderEditing();
    wireControls();
    wireTime();
    updateHistoryButtons();
    updateDirty();

    if (!state.mesh || !state.mesh.available) {
      showViewMessage(`No 3D view: ${state.mesh ? state.mesh.reason : 'the server gave no mesh information'}`);
    } else if (!view) {
      showViewMessage('No 3D view: this browser offers no WebGL2.');
    } else {
      meshAvailable = true;
    }
    setStatus(`loaded ${state.pipeline}`);
    if (state.selection) {
      $('answer-info').textContent = `selection ${state.seq}`;
      drawSelection(state.selection, state.digest, state.seq);
    } else {
      postSelect({});
    }
  }

  start();
})();
