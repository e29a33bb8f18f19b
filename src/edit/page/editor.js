// The page's three scripts run as one, this first: strict mode covers them all.
'use strict';

// Target curves T(z) across the wave, in the forms the `select` stage accepts
// (docs/method.md §4): {points: [[z, h], ...]} or a flat / ramp / bump preset.
const Targets = (() => {
  function isPreset(target) {
    return !!target && typeof target.preset === 'string';
  }

  // Piecewise linear through the points, constant beyond the first and last one.
  function polyline(points, z) {
    if (z <= points[0][0]) return points[0][1];
    const last = points[points.length - 1];
    if (z >= last[0]) return last[1];
    for (let j = 1; j < points.length; j++) {
      const [z1, h1] = points[j];
      if (z <= z1) {
        const [z0, h0] = points[j - 1];
        return h0 + (h1 - h0) * (z - z0) / (z1 - z0);
      }
    }
    return last[1];
  }

  // T(z); `width` is the scene's lateral extent (the ramp spans it).
  function evaluate(target, z, width) {
    if (!target) return NaN;
    if (Array.isArray(target.points)) return polyline(target.points, z);
    switch (target.preset) {
      case 'flat':
        return target.height;
      case 'ramp': {
        const u = width > 0 ? Math.min(1, Math.max(0, z / width)) : 0.5;
        return target.from + (target.to - target.from) * u;
      }
      case 'bump': {
        const r = (z - target.center) / target.width;
        if (Math.abs(r) < 0.5) {
          const c = Math.cos(Math.PI * r);
          return target.base + (target.peak - target.base) * c * c;
        }
        return target.base;
      }
      default:
        return NaN;
    }
  }

  // z_i of the slices, as the `select` stage places them: i·width/(L-1), or width/2 for L = 1.
  function slicePositions(count, width) {
    if (count <= 1) return [width / 2];
    const zs = [];
    for (let i = 0; i < count; i++) zs.push(i * width / (count - 1));
    return zs;
  }

  // The preset as points at the slice positions: the same T(i), so the same selection,
  // but with handles that can move freely.
  function toPoints(target, count, width) {
    if (!isPreset(target)) return { points: target.points.map((p) => [p[0], p[1]]) };
    return { points: slicePositions(count, width).map((z) => [z, evaluate(target, z, width)]) };
  }

  // [z, h] pairs for drawing the whole curve over 0..width.
  function curve(target, width, samples) {
    if (Array.isArray(target.points)) {
      const pts = target.points;
      const out = [];
      if (pts[0][0] > 0) out.push([0, pts[0][1]]);
      for (const p of pts) out.push([p[0], p[1]]);
      const last = pts[pts.length - 1];
      if (last[0] < width) out.push([width, last[1]]);
      return out;
    }
    const out = [];
    for (let k = 0; k <= samples; k++) {
      const z = width * k / samples;
      out.push([z, evaluate(target, z, width)]);
    }
    return out;
  }

  function maxHeight(target, width) {
    return Math.max(...curve(target, width, 200).map((p) => p[1]));
  }

  // Whether no member reaches height h: it lies outside the band [low, high] of the H_n(s),
  // beyond rounding.
  function outsideBand(h, band) {
    const tol = 1e-9 * Math.max(1, Math.abs(h));
    return h < band.low - tol || h > band.high + tol;
  }

  return { isPreset, evaluate, slicePositions, toPoints, curve, maxHeight, outsideBand };
})();

// Number formatting shared by the editor and the panels.
const Fmt = (() => {
  // Four significant digits without exponent notation for ordinary magnitudes.
  function sig(v) {
    if (v === null || v === undefined || !Number.isFinite(v)) return '–';
    if (v === 0) return '0';
    if (Math.abs(v) >= 1e4) return String(Math.round(v));
    return String(Number(v.toPrecision(4)));
  }

  // Tick positions at a 1-2-5 step giving roughly `count` intervals over [lo, hi].
  function ticks(lo, hi, count) {
    const span = hi - lo;
    if (!(span > 0)) return { step: 1, values: [lo] };
    const raw = span / count;
    const mag = Math.pow(10, Math.floor(Math.log10(raw)));
    const norm = raw / mag;
    const step = (norm < 1.5 ? 1 : norm < 3.5 ? 2 : norm < 7.5 ? 5 : 10) * mag;
    const values = [];
    for (let v = Math.ceil(lo / step - 1e-9) * step; v <= hi + step * 1e-9; v += step) {
      values.push(Math.abs(v) < step * 1e-9 ? 0 : v);
    }
    return { step, values };
  }

  function tickLabel(v, step) {
    const decimals = Math.max(0, -Math.floor(Math.log10(step) + 1e-9));
    return v.toFixed(decimals);
  }

  return { sig, ticks, tickLabel };
})();

// The cross-section editor: the paper's Fig. 7 drawing (target red, chosen heights blue)
// with a draggable target.
const Editor = (() => {
  const COLORS = {
    target: '#d32f2f',
    chosen: '#1f6fd1',
    band: 'rgba(31, 111, 209, 0.09)',
    bandEdge: 'rgba(31, 111, 209, 0.35)',
    member: 'rgba(60, 72, 88, 0.28)',
    memberText: '#5b6b7c',
    slice: 'rgba(60, 72, 88, 0.22)',
    grid: '#eef1f5',
    axis: '#5b6b7c',
    text: '#33414f',
    warn: '#e07b00',
  };
  const HANDLE_RADIUS = 6;
  const HIT_RADIUS = 10;
  const DRAG_THRESHOLD = 3;
  const FONT = '11px system-ui, -apple-system, "Segoe UI", Roboto, sans-serif';
  const SMALL_FONT = '10px system-ui, -apple-system, "Segoe UI", Roboto, sans-serif';

  // callbacks: onInput(target) while a handle moves, onCommit(target, {dragged, at}) when a
  // gesture ends with a change (`at`: performance.now() of its end), onNotice(text) for a
  // refused gesture.
  function create(canvas, callbacks) {
    const ctx = canvas.getContext('2d');
    const model = {
      width: 1,
      slices: 1,
      target: { preset: 'flat', height: 0 },
      selection: null,
      band: { low: 0, high: 1 },
      maxPoints: Infinity,
    };
    let yRange = [0, 1];
    let selected = null;
    let drag = null;
    let plot = { left: 0, top: 0, right: 1, bottom: 1 };
    // Boxes of the text drawn before the member chips (the fixed slice's tag, the notes), so
    // the chips keep clear of them.
    let taken = [];
    let cssSize = { w: 1, h: 1 };

    // ---- geometry ----
    const zToX = (z) => plot.left + (z / model.width) * (plot.right - plot.left);
    const hToY = (h) => plot.bottom - ((h - yRange[0]) / (yRange[1] - yRange[0])) * (plot.bottom - plot.top);
    const xToZ = (x) => ((x - plot.left) / (plot.right - plot.left)) * model.width;
    const yToH = (y) => yRange[0] + ((plot.bottom - y) / (plot.bottom - plot.top)) * (yRange[1] - yRange[0]);

    function updateRange() {
      const lo = Math.min(0, model.band.low);
      let top = Math.max(model.band.high, Targets.maxHeight(model.target, model.width));
      if (!Number.isFinite(top)) top = model.band.high;
      let hi = 1.25 * top;
      if (!(hi > lo)) hi = lo + 1;
      yRange = [lo, hi];
    }

    // The right gutter holds the members' ids, so it is as wide as the longest one.
    function layout() {
      ctx.font = SMALL_FONT;
      const ids = model.selection ? model.selection.member_ids || [] : [];
      const idWidth = ids.reduce((w, id) => Math.max(w, ctx.measureText(id).width), 0);
      const gutter = Math.min(Math.max(idWidth + 18, 36), cssSize.w * 0.3);
      plot = { left: 62, top: 14, right: cssSize.w - gutter, bottom: cssSize.h - 44 };
    }

    function handlePoints() {
      if (Targets.isPreset(model.target)) {
        return Targets.slicePositions(model.slices, model.width)
          .map((z) => [z, Targets.evaluate(model.target, z, model.width)]);
      }
      return model.target.points;
    }

    function handles() {
      return handlePoints().map(([z, h]) => ({ x: zToX(z), y: hToY(h) }));
    }

    function hitHandle(x, y) {
      let best = -1;
      let bestD = HIT_RADIUS * HIT_RADIUS;
      handles().forEach((p, i) => {
        const d = (p.x - x) ** 2 + (p.y - y) ** 2;
        if (d <= bestD) {
          best = i;
          bestD = d;
        }
      });
      return best;
    }

    function localPoint(ev) {
      const r = canvas.getBoundingClientRect();
      return { x: ev.clientX - r.left, y: ev.clientY - r.top };
    }

    const round4 = (v) => Math.round(v * 1e4) / 1e4;

    // ---- drawing ----
    function resize() {
      const r = canvas.getBoundingClientRect();
      const dpr = window.devicePixelRatio || 1;
      cssSize = { w: Math.max(1, r.width), h: Math.max(1, r.height) };
      canvas.width = Math.round(cssSize.w * dpr);
      canvas.height = Math.round(cssSize.h * dpr);
      draw();
    }

    function draw() {
      const dpr = canvas.width / cssSize.w;
      ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
      ctx.clearRect(0, 0, cssSize.w, cssSize.h);
      if (!drag) updateRange();
      layout();
      taken = [];
      drawGrid();
      drawBand();
      drawMembers();
      drawSlices();
      drawTarget();
      drawOutside();
      drawChosen();
      drawHandles();
      drawAxes();
    }

    function drawGrid() {
      ctx.fillStyle = '#ffffff';
      ctx.fillRect(plot.left, plot.top, plot.right - plot.left, plot.bottom - plot.top);
      ctx.strokeStyle = COLORS.grid;
      ctx.lineWidth = 1;
      const yt = Fmt.ticks(yRange[0], yRange[1], 6);
      for (const v of yt.values) {
        const y = Math.round(hToY(v)) + 0.5;
        line(plot.left, y, plot.right, y);
      }
    }

    function drawBand() {
      const { low, high } = model.band;
      const y0 = hToY(high);
      const y1 = hToY(low);
      ctx.fillStyle = COLORS.band;
      ctx.fillRect(plot.left, y0, plot.right - plot.left, y1 - y0);
      ctx.strokeStyle = COLORS.bandEdge;
      ctx.setLineDash([5, 4]);
      line(plot.left, y0, plot.right, y0);
      line(plot.left, y1, plot.right, y1);
      ctx.setLineDash([]);
      ctx.fillStyle = COLORS.chosen;
      ctx.font = SMALL_FONT;
      ctx.textAlign = 'left';
      ctx.textBaseline = 'bottom';
      ctx.fillText('reachable band', plot.left + 6, y0 - 2);
    }

    // Each member's H_n(s) as a faint line, its id in the right gutter; labels that would
    // collide are spread apart and tied to their line by a short leader.
    function drawMembers() {
      const sel = model.selection;
      if (!sel) return;
      const heights = sel.section_heights || [];
      const ids = sel.member_ids || [];
      ctx.strokeStyle = COLORS.member;
      ctx.lineWidth = 1;
      const labels = [];
      heights.forEach((h, i) => {
        const y = Math.round(hToY(h)) + 0.5;
        line(plot.left, y, plot.right, y);
        labels.push({ y, text: ids[i] !== undefined ? ids[i] : `member ${i}` });
      });
      labels.sort((a, b) => a.y - b.y);
      const gap = 11;
      // As many labels as fit the plot's height stacked, so that none runs past its top.
      const room = Math.max(1, Math.floor((plot.bottom + 6 - plot.top) / gap));
      const step = Math.max(1, Math.ceil(labels.length / room));
      const shown = labels.filter((_, i) => i % step === 0);
      let prev = -Infinity;
      for (const l of shown) {
        l.ly = Math.max(l.y, prev + gap);
        prev = l.ly;
      }
      const overflow = prev - (plot.bottom + 6);
      if (overflow > 0) shown.forEach((l) => { l.ly -= overflow; });
      ctx.font = SMALL_FONT;
      ctx.textAlign = 'left';
      ctx.textBaseline = 'middle';
      for (const l of shown) {
        ctx.strokeStyle = COLORS.member;
        line(plot.right, l.y, plot.right + 6, l.ly);
        ctx.fillStyle = COLORS.memberText;
        ctx.fillText(l.text, plot.right + 8, l.ly);
      }
    }

    function drawSlices() {
      const sel = model.selection;
      if (!sel) return;
      ctx.lineWidth = 1;
      sel.slices.forEach((s, i) => {
        const x = Math.round(zToX(s.z)) + 0.5;
        const fixed = i === sel.fixed_slice;
        ctx.strokeStyle = fixed ? 'rgba(31, 111, 209, 0.45)' : COLORS.slice;
        ctx.setLineDash(fixed ? [] : [3, 3]);
        line(x, plot.top, x, plot.bottom);
        if (fixed) {
          ctx.setLineDash([]);
          ctx.fillStyle = COLORS.chosen;
          ctx.font = SMALL_FONT;
          const right = x > plot.right - 40;
          const w = ctx.measureText('fixed').width;
          const x0 = right ? x - 3 - w : x + 3;
          ctx.textAlign = 'left';
          ctx.textBaseline = 'bottom';
          ctx.fillText('fixed', x0, plot.bottom - 2);
          taken.push({ x0, x1: x0 + w, y0: plot.bottom - 14, y1: plot.bottom });
        }
      });
      ctx.setLineDash([]);
    }

    function drawTarget() {
      const pts = Targets.curve(model.target, model.width, 200);
      ctx.strokeStyle = COLORS.target;
      ctx.lineWidth = 2.2;
      ctx.lineJoin = 'round';
      ctx.beginPath();
      pts.forEach(([z, h], i) => {
        const x = zToX(z);
        const y = hToY(h);
        if (i === 0) ctx.moveTo(x, y);
        else ctx.lineTo(x, y);
      });
      ctx.stroke();
    }

    // Chosen heights in blue, with the chosen member's id per slice in a chip, alternately
    // above and below its marker and clear of the handles; a chip with no free place is left
    // out (the slice table lists them all).
    function drawChosen() {
      const sel = model.selection;
      if (!sel || !sel.slices.length) return;
      const ids = sel.member_ids || [];
      ctx.strokeStyle = COLORS.chosen;
      ctx.lineWidth = 1.8;
      ctx.beginPath();
      sel.slices.forEach((s, i) => {
        const x = zToX(s.z);
        const y = hToY(s.height);
        if (i === 0) ctx.moveTo(x, y);
        else ctx.lineTo(x, y);
      });
      ctx.stroke();
      ctx.fillStyle = COLORS.chosen;
      for (const s of sel.slices) {
        ctx.beginPath();
        ctx.arc(zToX(s.z), hToY(s.height), 4, 0, 2 * Math.PI);
        ctx.fill();
      }
      ctx.font = SMALL_FONT;
      ctx.textBaseline = 'middle';
      ctx.textAlign = 'center';
      const r = HANDLE_RADIUS + 1;
      const placed = handles().map((p) => ({ x0: p.x - r, x1: p.x + r, y0: p.y - r, y1: p.y + r }));
      placed.push(...taken);
      const overlaps = (b) => placed.some((p) => b.x0 < p.x1 + 3 && p.x0 < b.x1 + 3 && b.y0 < p.y1 && p.y0 < b.y1);
      sel.slices.forEach((s, i) => {
        const text = ids[s.member] !== undefined ? ids[s.member] : `#${s.member}`;
        const w = ctx.measureText(text).width + 8;
        const h = 14;
        const cx = Math.min(Math.max(zToX(s.z), plot.left + w / 2), plot.right - w / 2);
        const my = hToY(s.height);
        const offsets = i % 2 === 0 ? [-16, 16, -31, 31] : [16, -16, 31, -31];
        for (const off of offsets) {
          const cy = Math.min(Math.max(my + off, plot.top + h / 2), plot.bottom - h / 2);
          const box = { x0: cx - w / 2, x1: cx + w / 2, y0: cy - h / 2, y1: cy + h / 2 };
          if (overlaps(box)) continue;
          placed.push(box);
          ctx.fillStyle = 'rgba(255, 255, 255, 0.85)';
          ctx.strokeStyle = 'rgba(31, 111, 209, 0.35)';
          ctx.lineWidth = 1;
          roundRect(box.x0, box.y0, w, h, 3);
          ctx.fill();
          ctx.stroke();
          ctx.fillStyle = COLORS.chosen;
          ctx.fillText(text, cx, cy + 0.5);
          break;
        }
      });
    }

    // Slices whose target the database cannot reach: an orange ring at the target and one
    // note per run of adjacent such slices on the same side of the band.
    function drawOutside() {
      const sel = model.selection;
      if (!sel) return;
      const runs = [];
      sel.slices.forEach((s, i) => {
        if (!Targets.outsideBand(s.target, model.band)) return;
        const x = zToX(s.z);
        const y = Math.min(Math.max(hToY(s.target), plot.top), plot.bottom);
        ctx.strokeStyle = COLORS.warn;
        ctx.lineWidth = 2;
        ctx.beginPath();
        ctx.arc(x, y, 8, 0, 2 * Math.PI);
        ctx.stroke();
        const above = s.target > model.band.high;
        const run = runs[runs.length - 1];
        if (run && run.end === i - 1 && run.above === above) {
          run.end = i;
          run.x1 = x;
          run.y = above ? Math.min(run.y, y) : Math.max(run.y, y);
        } else {
          runs.push({ end: i, x0: x, x1: x, y, above });
        }
      });
      ctx.font = 'bold ' + SMALL_FONT;
      ctx.textBaseline = 'middle';
      for (const run of runs) {
        const text = 'outside the reachable band';
        const w = ctx.measureText(text).width;
        // Centred over the run, beyond its most extreme target.
        const x = Math.min(Math.max((run.x0 + run.x1) / 2, plot.left + w / 2 + 4), plot.right - w / 2 - 4);
        const y = Math.min(Math.max(run.y + (run.above ? -18 : 18), plot.top + 8), plot.bottom - 8);
        ctx.fillStyle = 'rgba(255, 246, 235, 0.92)';
        roundRect(x - w / 2 - 4, y - 8, w + 8, 16, 3);
        taken.push({ x0: x - w / 2 - 4, x1: x + w / 2 + 4, y0: y - 8, y1: y + 8 });
        ctx.fill();
        ctx.fillStyle = COLORS.warn;
        ctx.textAlign = 'center';
        ctx.fillText(text, x, y + 0.5);
      }
    }

    function drawHandles() {
      handles().forEach((p, i) => {
        const isSelected = i === selected;
        if (isSelected) {
          ctx.fillStyle = 'rgba(211, 47, 47, 0.18)';
          ctx.beginPath();
          ctx.arc(p.x, p.y, HANDLE_RADIUS + 5, 0, 2 * Math.PI);
          ctx.fill();
        }
        ctx.fillStyle = isSelected ? COLORS.target : '#ffffff';
        ctx.strokeStyle = COLORS.target;
        ctx.lineWidth = 2;
        ctx.beginPath();
        ctx.arc(p.x, p.y, HANDLE_RADIUS, 0, 2 * Math.PI);
        ctx.fill();
        ctx.stroke();
      });
    }

    function drawAxes() {
      ctx.strokeStyle = COLORS.axis;
      ctx.lineWidth = 1;
      ctx.strokeRect(plot.left + 0.5, plot.top + 0.5, plot.right - plot.left - 1, plot.bottom - plot.top - 1);
      ctx.fillStyle = COLORS.text;
      ctx.font = FONT;
      const xt = Fmt.ticks(0, model.width, Math.max(2, Math.floor((plot.right - plot.left) / 70)));
      ctx.textAlign = 'center';
      ctx.textBaseline = 'top';
      for (const v of xt.values) {
        const x = Math.round(zToX(v)) + 0.5;
        line(x, plot.bottom, x, plot.bottom + 4);
        ctx.fillText(Fmt.tickLabel(v, xt.step), x, plot.bottom + 6);
      }
      const yt = Fmt.ticks(yRange[0], yRange[1], Math.max(2, Math.floor((plot.bottom - plot.top) / 45)));
      ctx.textAlign = 'right';
      ctx.textBaseline = 'middle';
      for (const v of yt.values) {
        const y = Math.round(hToY(v)) + 0.5;
        line(plot.left - 4, y, plot.left, y);
        ctx.fillText(Fmt.tickLabel(v, yt.step), plot.left - 7, y);
      }
      ctx.font = '600 ' + FONT;
      ctx.textAlign = 'center';
      ctx.textBaseline = 'bottom';
      ctx.fillText('z across the wave (m)', (plot.left + plot.right) / 2, cssSize.h - 4);
      ctx.save();
      ctx.translate(14, (plot.top + plot.bottom) / 2);
      ctx.rotate(-Math.PI / 2);
      ctx.textBaseline = 'middle';
      ctx.fillText('height at the section (m)', 0, 0);
      ctx.restore();
    }

    function line(x0, y0, x1, y1) {
      ctx.beginPath();
      ctx.moveTo(x0, y0);
      ctx.lineTo(x1, y1);
      ctx.stroke();
    }

    function roundRect(x, y, w, h, r) {
      ctx.beginPath();
      ctx.moveTo(x + r, y);
      ctx.arcTo(x + w, y, x + w, y + h, r);
      ctx.arcTo(x + w, y + h, x, y + h, r);
      ctx.arcTo(x, y + h, x, y, r);
      ctx.arcTo(x, y, x + w, y, r);
      ctx.closePath();
    }

    // ---- editing ----
    function ensurePoints() {
      if (Targets.isPreset(model.target)) {
        model.target = Targets.toPoints(model.target, model.slices, model.width);
      }
      return model.target.points;
    }

    function clampH(h) {
      return Math.min(Math.max(h, yRange[0]), yRange[1]);
    }

    function moveHandle(index, x, y) {
      const pts = ensurePoints();
      const eps = Math.max(model.width * 1e-3, 2e-4);
      const lo = index > 0 ? pts[index - 1][0] + eps : 0;
      const hi = index < pts.length - 1 ? pts[index + 1][0] - eps : model.width;
      let z = round4(Math.min(Math.max(xToZ(x), 0), model.width));
      if (lo <= hi) z = Math.min(Math.max(z, lo), hi);
      else z = pts[index][0];
      pts[index] = [z, round4(clampH(yToH(y)))];
    }

    // Inserts a point at (x, y) in z order; its index, or -1 when it cannot be added.
    function addPoint(x, y) {
      const z = round4(Math.min(Math.max(xToZ(x), 0), model.width));
      const h = round4(clampH(yToH(y)));
      const current = Targets.isPreset(model.target) ? model.slices : model.target.points.length;
      if (current + 1 > model.maxPoints) {
        callbacks.onNotice(`a target takes at most ${model.maxPoints} points`);
        return -1;
      }
      const candidate = Targets.toPoints(model.target, model.slices, model.width).points;
      if (candidate.some((p) => p[0] === z)) return -1;
      let at = candidate.findIndex((p) => p[0] > z);
      if (at < 0) at = candidate.length;
      candidate.splice(at, 0, [z, h]);
      model.target = { points: candidate };
      return at;
    }

    function removeHandle(index) {
      if (handlePoints().length <= 1) return false;
      const pts = ensurePoints();
      pts.splice(index, 1);
      selected = null;
      return true;
    }

    function copyTarget() {
      return JSON.parse(JSON.stringify(model.target));
    }

    function insidePlot(p) {
      return p.x >= plot.left && p.x <= plot.right && p.y >= plot.top && p.y <= plot.bottom;
    }

    canvas.addEventListener('pointerdown', (ev) => {
      if (ev.button !== 0) return;
      const p = localPoint(ev);
      let index = hitHandle(p.x, p.y);
      let added = false;
      if (index < 0) {
        if (!insidePlot(p)) return;
        index = addPoint(p.x, p.y);
        if (index < 0) return;
        added = true;
      }
      ev.preventDefault();
      canvas.focus();
      selected = index;
      drag = { index, pointerId: ev.pointerId, x0: p.x, y0: p.y, moved: false, added };
      canvas.setPointerCapture(ev.pointerId);
      canvas.classList.add('dragging');
      draw();
      if (added) callbacks.onInput(copyTarget());
    });

    canvas.addEventListener('pointermove', (ev) => {
      const p = localPoint(ev);
      if (!drag) {
        canvas.classList.toggle('on-handle', hitHandle(p.x, p.y) >= 0);
        return;
      }
      if (ev.pointerId !== drag.pointerId) return;
      if (!drag.moved && Math.hypot(p.x - drag.x0, p.y - drag.y0) < DRAG_THRESHOLD) return;
      drag.moved = true;
      moveHandle(drag.index, p.x, p.y);
      draw();
      callbacks.onInput(copyTarget());
    });

    function endDrag(ev) {
      if (!drag || ev.pointerId !== drag.pointerId) return;
      const at = performance.now();
      const { moved, added } = drag;
      drag = null;
      canvas.classList.remove('dragging');
      if (canvas.hasPointerCapture(ev.pointerId)) canvas.releasePointerCapture(ev.pointerId);
      draw();
      if (moved || added) callbacks.onCommit(copyTarget(), { dragged: moved, at });
    }
    canvas.addEventListener('pointerup', endDrag);
    canvas.addEventListener('pointercancel', endDrag);
    canvas.addEventListener('contextmenu', (ev) => ev.preventDefault());

    canvas.addEventListener('dblclick', (ev) => {
      const p = localPoint(ev);
      const index = hitHandle(p.x, p.y);
      if (index < 0 || !removeHandle(index)) return;
      draw();
      callbacks.onCommit(copyTarget(), { dragged: false, at: performance.now() });
    });

    new ResizeObserver(resize).observe(canvas);
    resize();

    return {
      // Model setters redraw; while a handle is dragged the target under the pointer wins
      // over one arriving from outside.
      set(values) {
        const { target, ...rest } = values;
        Object.assign(model, rest);
        if (target && !drag) model.target = JSON.parse(JSON.stringify(target));
        const count = handlePoints().length;
        if (selected !== null && selected >= count) selected = null;
        draw();
      },
      dragging: () => drag !== null,
      target: copyTarget,
      // The selected handle, removed as Delete does; false when none is selected.
      deleteSelected() {
        if (selected === null || drag || !removeHandle(selected)) return false;
        draw();
        callbacks.onCommit(copyTarget(), { dragged: false, at: performance.now() });
        return true;
      },
      // Handle positions in viewport coordinates.
      clientHandles() {
        const r = canvas.getBoundingClientRect();
        return handles().map((p) => ({ x: r.left + p.x, y: r.top + p.y }));
      },
    };
  }

  return { create };
})();
