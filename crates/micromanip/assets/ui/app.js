// The page: live view with overlays, steering, stop. Frames come against a credit (net.js);
// overlays come as events tagged with frame ids and are drawn with the frame they belong to.
import { Connection, tokenQuery } from './net.js';
import { Viewport, robotFromImage } from './view.js';
import { PATH_COLOURS, TIP_COLOURS, outlineImage, polyline, label, marker, centre, pt } from './overlay.js';
import { bindingFor, helpRows } from './keys.js';

const $ = (id) => document.getElementById(id);
const HISTORY = 300; // overlay entries and frame ages kept
const CLICK_SLOP_PX = 4; // a press that moves less than this is a click
const FREEHAND_SPACING_PX = 6; // image px between freehand points
const GROOVES_EVERY_MS = 2000;

// What tests and people can read from the console.
const ui = (window.__ui = {
  frames: 0,
  // Frames decoded but replaced by a newer one before they were drawn.
  skipped: 0,
  pendingFrame: false,
  readyOwed: false,
  lastFrameId: null,
  lastFrameAgeMs: null,
  frameAges: [],
  drawTimes: [],
  overlayMatches: 0,
  client: null,
  role: null,
  state: null,
  errors: [],
  confirm: null,
  labelsReady: false,
  log: [],
});

const canvas = $('view');
const ctx = canvas.getContext('2d');
let viewport = null;
let bitmap = null;
let header = null;
let drawQueued = false;
let fitted = false;
let labels = null;
let outline = null;
let grooves = null;
let groovesFetched = 0;
let draft = []; // path points being drawn, image px
let press = null;
let logPaused = false;
const tips = new Map(); // frame id -> tip estimate
const truths = new Map(); // frame id -> ground-truth tip
let status = null;
const layers = { tip: true, cells: true, paths: true, truth: true };

const conn = new Connection({
  onOpen: () => setBadge($('connection'), 'connected', 'ok'),
  onClose: () => {
    setBadge($('connection'), 'disconnected: reconnecting', 'latched');
    ui.role = null;
  },
  onFrame: (h, b) => {
    // The credit for the next frame goes out when this one is decoded, so its transfer and
    // decode overlap this one's wait for the display and its draw. A frame decoded while
    // another still waits replaces it, and then the credit waits for a draw: at most one frame
    // decoded and one in flight, and a hidden page (no draws) stops asking.
    const undrawn = ui.pendingFrame;
    if (bitmap) bitmap.close();
    bitmap = b;
    header = h;
    if (!viewport || viewport.imageWidth !== h.width || viewport.imageHeight !== h.height) {
      viewport = new Viewport(h.width, h.height);
      fitted = false;
    }
    requestDraw(true);
    if (undrawn) {
      ui.skipped += 1;
      ui.readyOwed = true;
    } else {
      conn.ready();
    }
  },
  onLabels: (l) => {
    labels = l;
    ui.labelsReady = true;
    rebuildOutline();
    requestDraw();
  },
  onMessage: handleMessage,
});

function setBadge(el, text, cls) {
  el.textContent = text;
  el.className = `badge ${cls || ''}`;
}

function announce(text) {
  $('announce').textContent = text;
}

function remember(map, key, value) {
  map.set(key, value);
  if (map.size > HISTORY) map.delete(map.keys().next().value);
}

// An overlay older than this many frames is not drawn (a finished run's last tip).
const STALE_FRAMES = 30;

// The overlay entry for a frame: the frame's own, else the newest earlier one that is recent.
function entryFor(map, frameId) {
  if (map.has(frameId)) return { entry: map.get(frameId), exact: true };
  let best = null;
  for (const [id, v] of map) if (id <= frameId && (best === null || id > best[0])) best = [id, v];
  const recent = best && frameId - best[0] <= STALE_FRAMES;
  return { entry: recent ? best[1] : null, exact: false };
}

function handleMessage(m) {
  switch (m.type) {
    case 'hello':
      ui.client = m.client;
      break;
    case 'state':
      ui.state = m.state;
      applyState();
      break;
    case 'status':
      status = m;
      showTool();
      break;
    case 'truth':
      remember(truths, m.frame, m);
      break;
    case 'run':
      runEvent(m.event);
      break;
    case 'log':
      addLog(m.level, m.message);
      break;
    case 'error':
      ui.errors.push(m.message);
      addLog('error', m.message);
      announce(m.message);
      break;
    case 'confirm':
      askConfirm(m);
      break;
    case 'lagged':
      addLog('warning', `the page missed ${m.missed} events (it fell behind)`);
      break;
    default:
      break;
  }
}

function runEvent(e) {
  switch (e.event) {
    case 'tip':
      remember(tips, e.frame, e);
      break;
    case 'status':
      status = { position_um: e.position_um, moving: e.moving, frame: e.after_frame };
      showTool();
      break;
    case 'info':
      addLog('info', e.message);
      break;
    case 'warning':
      addLog('warning', e.message);
      break;
    case 'cell_finished':
      addLog('info', `cell ${e.cell}: ${e.completed ? 'cut' : 'not completed'}${e.outcome ? `, ${e.outcome}` : ''}`);
      fetchGrooves(true);
      break;
    case 'aborted':
      addLog('warning', `stopping during ${e.phase}: ${e.reason}`);
      announce(`run stopping: ${e.reason}`);
      break;
    case 'safe_exit':
      addLog('warning', `safe exit: ${e.stopped ? 'motion stopped' : 'the Stop did not reach the manipulator'}${e.lifted ? ', tool lifted' : ''}`);
      break;
    case 'finished':
      addLog('info', `run finished: ${e.ending.status}`);
      fetchGrooves(true);
      break;
    default:
      break;
  }
}

function addLog(level, message) {
  const line = `${new Date().toLocaleTimeString()} ${message}`;
  ui.log.push({ level, message });
  if (ui.log.length > 500) ui.log.shift();
  if (logPaused) return;
  const li = document.createElement('li');
  li.className = level;
  li.textContent = line;
  const log = $('log');
  log.appendChild(li);
  while (log.children.length > 200) log.removeChild(log.firstChild);
  log.scrollTop = log.scrollHeight;
}

function controls() {
  return ui.state && ui.client !== null && ui.state.controller === ui.client;
}

function applyState() {
  const s = ui.state;
  $('source').textContent = `${s.source} · ${s.width}x${s.height} px${s.um_per_px ? ` · ${s.um_per_px.toFixed(3)} µm/px` : ''}`;
  ui.role = controls() ? 'controller' : 'viewer';
  setBadge($('role'), controls() ? 'CONTROLLING' : 'WATCHING (read-only)', controls() ? 'ok' : 'viewer');
  $('take-control').hidden = controls();
  const latched = s.stop.state === 'latched';
  setBadge($('stop-state'), latched ? `STOPPED (latched: ${s.stop.reason})` : 'ARMED: motion allowed', latched ? 'latched' : 'ok');
  $('reset-stop').hidden = !latched;
  const running = s.mode.mode !== 'idle';
  const what = s.mode.mode === 'running' ? `RUNNING ${s.mode.workflow}` : s.mode.mode === 'busy' ? `BUSY: ${s.mode.task}` : 'IDLE';
  $('run-state').textContent = `${what}${s.phase ? ` · phase ${s.phase}` : ''}`;
  const p = s.progress;
  $('progress').value = p ? p.fraction : 0;
  $('progress-text').textContent = p ? `${p.done} of ${p.total} ${p.unit}${p.eta_s != null ? ` · ETA ${Math.round(p.eta_s)} s` : ''}` : '';
  $('last-ending').textContent = s.last_ending ? `last run: ${s.last_ending}` : '';
  for (const el of document.querySelectorAll('aside button, aside input, aside select')) {
    if (['pause-log', 'help-open'].includes(el.id) || el.closest('#overlays')) continue;
    if (el.dataset.layer) continue;
    el.disabled = !controls() || (running && el.id !== 'cancel') || (!running && el.id === 'cancel');
  }
  for (const f of document.querySelectorAll('form.wf')) f.hidden = !s.workflows.includes(f.dataset.workflow);
  $('cells-panel').hidden = !s.workflows.includes('dissect');
  $('path-panel').hidden = !s.workflows.includes('dfts');
  const refused = new Map(s.preview_refused);
  $('cells-state').textContent = s.cells.length
    ? `${s.cells.length} cells; selected: ${s.selected.length ? s.selected.join(', ') : 'none'} (click a cell to select or deselect it)`
    : 'not segmented';
  const list = $('refused');
  list.replaceChildren(...[...refused].map(([cell, reason]) => {
    const li = document.createElement('li');
    li.textContent = `cell ${cell} refused: ${reason}`;
    return li;
  }));
  $('path-state').textContent = s.drawn_path
    ? `path of ${s.drawn_path.length} points, checked: ready for dfts`
    : s.drawn_path_error ? `refused: ${s.drawn_path_error}` : draft.length ? `${draft.length} points drawn (not yet planned)` : 'no path';
  $('runs').replaceChildren(...s.runs.slice(0, 20).map((r) => {
    const li = document.createElement('li');
    const a = document.createElement('a');
    a.href = `/runs/${encodeURIComponent(r.name)}/${r.has_html ? 'report.html' : 'report.json'}${tokenQuery()}`;
    a.target = '_blank';
    a.textContent = r.name;
    li.appendChild(a);
    if (r.failed) li.append(` — ended early: ${r.failed}`);
    return li;
  }));
  rebuildOutline();
  updateLegend();
  requestDraw();
}

function showTool() {
  if (!status || !status.position_um) return;
  const [x, y, z] = status.position_um;
  const focus = status.focus_z_um != null ? ` · focus ${status.focus_z_um.toFixed(1)} µm` : '';
  const floor = (ui.state && ui.state.floor_z_um != null ? ` · floor ${ui.state.floor_z_um.toFixed(1)}` : '')
    + (ui.state && ui.state.focus_floor_z_um != null ? ` · focus floor ${ui.state.focus_floor_z_um.toFixed(1)}` : '');
  $('tool-state').textContent = `tool ${x.toFixed(1)}, ${y.toFixed(1)}, ${z.toFixed(1)} µm ${status.moving ? 'MOVING' : 'at rest'}${focus}${floor}`;
}

function rebuildOutline() {
  if (!labels || !ui.state) {
    outline = null;
    return;
  }
  const refused = new Set(ui.state.preview_refused.map(([c]) => c));
  outline = outlineImage(labels, new Set(ui.state.selected), refused);
}

function updateLegend() {
  const s = ui.state;
  const rows = [];
  const sw = (c) => `<span class="swatch" style="background:${c}"></span>`;
  rows.push(`tip: ${sw(TIP_COLOURS.tracking)}tracking ${sw(TIP_COLOURS.lost)}lost ${sw(TIP_COLOURS.seeking)}seeking`);
  rows.push(`paths: ${sw(PATH_COLOURS.planned)}planned ${sw(PATH_COLOURS.cutting)}cutting ${sw(PATH_COLOURS.intact)}intact ${sw(PATH_COLOURS.damaged)}damaged ${sw(PATH_COLOURS.not_freed)}not freed`);
  if (s && s.calibration) {
    const c = s.calibration;
    rows.push(`calibrated (${c.method}): residual ${c.residual_mean_um.toFixed(3)} µm on ${c.points} points`);
  } else rows.push('not calibrated: µm read-out after calibrate');
  if (s && s.has_truth) rows.push(`${sw('#ff4081')}true tip, ${sw('#00c8ff')}grooves: simulator ground truth`);
  $('legend').innerHTML = rows.join('<br>');
}

function requestDraw(isFrame) {
  if (isFrame) ui.pendingFrame = true;
  if (drawQueued) return;
  drawQueued = true;
  requestAnimationFrame(draw);
}

function draw() {
  drawQueued = false;
  const dpr = window.devicePixelRatio || 1;
  const w = canvas.clientWidth;
  const h = canvas.clientHeight;
  if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
    canvas.width = Math.round(w * dpr);
    canvas.height = Math.round(h * dpr);
  }
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  ctx.fillStyle = '#000';
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  if (!viewport || !bitmap) return;
  if (!fitted) {
    viewport.fit(w, h);
    fitted = true;
  }
  ctx.setTransform(...viewport.imageTransform(dpr));
  ctx.imageSmoothingEnabled = viewport.zoom < 2;
  ctx.drawImage(bitmap, -0.5, -0.5, viewport.imageWidth, viewport.imageHeight);
  drawOverlays();
  if (ui.pendingFrame) {
    ui.pendingFrame = false;
    frameDrawn();
  }
}

function frameDrawn() {
  const now = Date.now();
  ui.frames += 1;
  ui.lastFrameId = header.frameId;
  ui.lastFrameAgeMs = now - header.wallUs / 1000;
  ui.frameAges.push(ui.lastFrameAgeMs);
  ui.drawTimes.push(now);
  if (ui.frameAges.length > HISTORY) ui.frameAges.shift();
  if (ui.drawTimes.length > HISTORY) ui.drawTimes.shift();
  if (tips.has(header.frameId)) ui.overlayMatches += 1;
  if (ui.readyOwed) {
    ui.readyOwed = false;
    conn.ready();
  }
  if (ui.frames % 15 === 0) {
    const t = ui.drawTimes;
    const span = (t[t.length - 1] - t[0]) / 1000;
    ui.fps = span > 0 ? (t.length - 1) / span : null;
    $('fps').textContent = `${ui.fps ? ui.fps.toFixed(1) : '–'} frames/s · age ${Math.round(ui.lastFrameAgeMs)} ms · frame ${header.frameId}`;
  }
}

function drawOverlays() {
  const s = ui.state;
  const z = viewport.zoom;
  if (!s) return;
  if (layers.truth && grooves) ctx.drawImage(grooves, -0.5, -0.5, viewport.imageWidth, viewport.imageHeight);
  if (layers.cells && outline) {
    ctx.imageSmoothingEnabled = false;
    ctx.drawImage(outline, -0.5, -0.5);
    for (const [cell, reason] of s.preview_refused) {
      const info = s.cells.find((c) => c.label === cell);
      if (info) label(ctx, `refused: ${reason}`.slice(0, 60), info.centroid_px[0], info.centroid_px[1], PATH_COLOURS.refused, z);
    }
  }
  if (layers.paths) {
    for (const p of s.preview_paths) {
      polyline(ctx, p.points_px, true, PATH_COLOURS.preview, 2, true, z);
      const [cx, cy] = centre(p.points_px);
      label(ctx, `cell ${p.cell}: preview`, cx, cy, PATH_COLOURS.preview, z);
    }
    for (const p of s.run_paths) {
      const state = s.cell_states[p.cell] || 'planned';
      polyline(ctx, p.points_px, true, PATH_COLOURS[state] || '#fff', 2.5, state === 'planned', z);
      const [cx, cy] = centre(p.points_px);
      label(ctx, `cell ${p.cell}: ${state.replace('_', ' ')}`, cx, cy + 16 / z, PATH_COLOURS[state] || '#fff', z);
    }
    if (s.drawn_path) {
      polyline(ctx, s.drawn_path, false, '#ffffff', 2.5, false, z);
      s.drawn_path.forEach((p, i) => marker(ctx, p[0], p[1], '#ffffff', 'circle', z * 2));
      const end = s.drawn_path[s.drawn_path.length - 1];
      label(ctx, 'target (path end)', end[0] + 8 / z, end[1], '#ffffff', z);
    }
    if (draft.length) {
      polyline(ctx, draft, false, '#ffea00', 2, true, z);
      for (const p of draft) marker(ctx, p[0], p[1], '#ffea00', 'circle', z * 2);
    }
    if (ui.confirm && ui.confirm.to_px) {
      const [tx, ty] = ui.confirm.to_px;
      if (ui.confirm.from_px) polyline(ctx, [ui.confirm.from_px, [tx, ty]], false, '#ff9100', 2, true, z);
      marker(ctx, tx, ty, '#ff9100', 'cross', z / 2);
      label(ctx, 'move preview', tx + 10 / z, ty - 10 / z, '#ff9100', z);
    }
  }
  const frameId = header.frameId;
  if (layers.tip) {
    const { entry: tip } = entryFor(tips, frameId);
    if (tip && tip.filtered_px) {
      const [x, y] = pt(tip.filtered_px);
      marker(ctx, x, y, TIP_COLOURS[tip.state], 'circle', z);
      if (tip.measured_px) marker(ctx, ...pt(tip.measured_px), TIP_COLOURS[tip.state], 'cross', z);
      label(ctx, `tip: ${tip.state}${tip.score != null ? ` (NCC ${tip.score.toFixed(2)})` : ''}`, x + 12 / z, y - 12 / z, TIP_COLOURS[tip.state], z);
    } else if (tip && tip.state === 'seeking') {
      label(ctx, 'tip: seeking', 10 / z, 20 / z, TIP_COLOURS.seeking, z);
    }
  }
  if (layers.truth && s.has_truth) {
    const { entry: truth } = entryFor(truths, frameId);
    if (truth && truth.in_view) {
      marker(ctx, truth.tip_px[0], truth.tip_px[1], '#ff4081', 'diamond', z);
      label(ctx, 'true tip (ground truth)', truth.tip_px[0] + 12 / z, truth.tip_px[1] + 18 / z, '#ff4081', z);
    }
  }
}

async function fetchGrooves(force) {
  const s = ui.state;
  if (!s || !s.has_truth || !s.workflows.includes('dissect')) return;
  const now = Date.now();
  if (!force && now - groovesFetched < GROOVES_EVERY_MS) return;
  groovesFetched = now;
  try {
    const r = await fetch(`/api/truth/grooves.png${tokenQuery()}`);
    if (r.ok) grooves = await createImageBitmap(await r.blob());
  } catch (err) {
    console.warn('grooves', err);
  }
}
setInterval(() => {
  if (ui.state && ui.state.phase === 'cutting') fetchGrooves(false);
}, GROOVES_EVERY_MS);

// --- pointer --------------------------------------------------------------------------
function mode() {
  return document.querySelector('input[name=mode]:checked').value;
}

function eventPoint(e) {
  const r = canvas.getBoundingClientRect();
  return [e.clientX - r.left, e.clientY - r.top];
}

canvas.addEventListener('pointerdown', (e) => {
  if (!viewport) return;
  canvas.setPointerCapture(e.pointerId);
  const [sx, sy] = eventPoint(e);
  press = { sx, sy, lastX: sx, lastY: sy, moved: false, button: e.button };
  if (mode() === 'freehand' && e.button === 0) draft = [viewport.imageFromScreen(sx, sy)];
});

canvas.addEventListener('pointermove', (e) => {
  if (!viewport) return;
  const [sx, sy] = eventPoint(e);
  readout(sx, sy);
  if (!press) return;
  if (Math.hypot(sx - press.sx, sy - press.sy) > CLICK_SLOP_PX) press.moved = true;
  if (mode() === 'freehand' && press.button === 0) {
    const p = viewport.imageFromScreen(sx, sy);
    const last = draft[draft.length - 1];
    if (!last || Math.hypot(p[0] - last[0], p[1] - last[1]) >= FREEHAND_SPACING_PX) draft.push(p);
  } else if (press.moved) {
    viewport.panBy(sx - press.lastX, sy - press.lastY);
  }
  press.lastX = sx;
  press.lastY = sy;
  requestDraw();
});

canvas.addEventListener('pointerup', (e) => {
  if (!press || !viewport) return;
  const [sx, sy] = eventPoint(e);
  const [x, y] = viewport.imageFromScreen(sx, sy);
  const clicked = !press.moved && press.button === 0;
  const m = mode();
  if (m === 'freehand' && press.button === 0 && draft.length >= 2) sendPath();
  else if (clicked && viewport.contains(x, y)) {
    if (m === 'cells') conn.send({ cmd: 'toggle_cell', x_px: x, y_px: y });
    else if (m === 'points') {
      draft.push([x, y]);
      if (draft.length >= 2) sendPath();
    } else if (m === 'move') conn.send({ cmd: 'move_tip_to', x_px: x, y_px: y });
  }
  press = null;
  requestDraw();
});

canvas.addEventListener('wheel', (e) => {
  if (!viewport) return;
  e.preventDefault();
  const [sx, sy] = eventPoint(e);
  viewport.zoomAt(e.deltaY < 0 ? 1.25 : 0.8, sx, sy);
  requestDraw();
}, { passive: false });

function readout(sx, sy) {
  const [x, y] = viewport.imageFromScreen(sx, sy);
  if (!viewport.contains(x, y)) {
    $('readout').textContent = '–';
    return;
  }
  let text = `x ${x.toFixed(1)} px, y ${y.toFixed(1)} px`;
  const cal = ui.state && ui.state.calibration;
  if (cal) {
    const [u, v] = robotFromImage(cal.robot_from_image, x, y);
    text += ` · robot ${u.toFixed(2)}, ${v.toFixed(2)} µm`;
  } else if (ui.state && ui.state.um_per_px) {
    text += ` · ${(x * ui.state.um_per_px).toFixed(1)}, ${(y * ui.state.um_per_px).toFixed(1)} µm (nominal, not calibrated)`;
  }
  if (labels) {
    const l = labels.labels[Math.round(y) * labels.width + Math.round(x)];
    if (l) text += ` · cell ${l}`;
  }
  $('readout').textContent = text;
}

function sendPath() {
  conn.send({ cmd: 'plan_path', points_px: draft.map(([x, y]) => [x, y]) });
}

// --- controls -------------------------------------------------------------------------
function stepUm() {
  return Number($('step').value);
}

function jog(axis, sign) {
  const d = [0, 0, 0];
  d[axis] = sign * stepUm();
  conn.send({ cmd: 'jog', dx_um: d[0], dy_um: d[1], dz_um: d[2] });
}

function stopAll(source) {
  conn.stop(source);
  announce('STOP ALL MOTION sent');
  addLog('warning', `STOP (${source}) sent`);
}

$('stop').addEventListener('click', () => stopAll('STOP button'));
$('take-control').addEventListener('click', () => conn.send({ cmd: 'take_control' }));
$('reset-stop').addEventListener('click', () => $('reset').showModal());
$('reset-yes').addEventListener('click', () => {
  conn.send({ cmd: 'reset_stop', confirm: true });
  $('reset').close();
});
$('reset-no').addEventListener('click', () => $('reset').close());
$('cancel').addEventListener('click', () => conn.send({ cmd: 'cancel' }));
$('segment').addEventListener('click', () => conn.send({ cmd: 'segment' }));
$('clear-cells').addEventListener('click', () => conn.send({ cmd: 'clear_cells' }));
$('send-path').addEventListener('click', sendPath);
$('clear-path').addEventListener('click', () => {
  draft = [];
  conn.send({ cmd: 'plan_path', points_px: [] });
});
$('set-floor').addEventListener('click', () => conn.send({ cmd: 'set_floor' }));
$('set-focus-floor').addEventListener('click', () => conn.send({ cmd: 'set_focus_floor' }));
$('fit').addEventListener('click', () => { fitted = false; requestDraw(); });
$('zoom-in').addEventListener('click', () => zoomCentre(1.25));
$('zoom-out').addEventListener('click', () => zoomCentre(0.8));
$('pause-log').addEventListener('click', () => {
  logPaused = !logPaused;
  $('pause-log').textContent = logPaused ? 'Resume' : 'Pause';
  $('pause-log').setAttribute('aria-pressed', String(logPaused));
});
$('help-open').addEventListener('click', () => $('help').showModal());
$('help-close').addEventListener('click', () => $('help').close());
$('help-table').replaceChildren(...helpRows().map(([k, h]) => {
  const tr = document.createElement('tr');
  tr.innerHTML = `<th>${k}</th><td></td>`;
  tr.lastChild.textContent = h;
  return tr;
}));
for (const b of document.querySelectorAll('[data-jog]')) {
  const [axis, sign] = b.dataset.jog.split(',').map(Number);
  b.addEventListener('click', () => jog(axis, sign));
}
for (const b of document.querySelectorAll('[data-focus]')) {
  b.addEventListener('click', () => conn.send({ cmd: 'focus', dz_um: Number(b.dataset.focus) * stepUm() }));
}
for (const c of document.querySelectorAll('[data-layer]')) {
  c.addEventListener('change', () => { layers[c.dataset.layer] = c.checked; requestDraw(); });
}
for (const f of document.querySelectorAll('form.wf')) {
  f.addEventListener('submit', (e) => {
    e.preventDefault();
    const config = {};
    for (const el of f.elements) {
      if (!el.name) continue;
      config[el.name] = el.type === 'number' ? Number(el.value) : el.value;
    }
    conn.send({ cmd: 'start', workflow: f.dataset.workflow, config });
  });
}
$('confirm-yes').addEventListener('click', () => {
  if (ui.confirm) conn.send({ cmd: 'confirm', id: ui.confirm.id });
  closeConfirm();
});
$('confirm-no').addEventListener('click', closeConfirm);
$('confirm').addEventListener('close', () => { ui.confirm = null; requestDraw(); });

function askConfirm(m) {
  ui.confirm = m;
  $('confirm-reasons').replaceChildren(...m.reasons.map((r) => {
    const li = document.createElement('li');
    li.textContent = r;
    return li;
  }));
  const f = m.from_um.map((v) => v.toFixed(1)).join(', ');
  const t = m.to_um.map((v) => v.toFixed(1)).join(', ');
  $('confirm-detail').textContent = m.axis === 'focus'
    ? `focus from ${f} µm to ${t} µm`
    : `from ${f} µm to ${t} µm (robot axes)`;
  $('confirm').showModal();
  requestDraw();
}

function closeConfirm() {
  if ($('confirm').open) $('confirm').close();
  ui.confirm = null;
  requestDraw();
}

function zoomCentre(f) {
  if (!viewport) return;
  viewport.zoomAt(f, canvas.clientWidth / 2, canvas.clientHeight / 2);
  requestDraw();
}

// Keys listen on the window in the capture phase: STOP works whatever has focus.
window.addEventListener('keydown', (e) => {
  const b = bindingFor(e.key);
  if (!b) return;
  if (b.action === 'stop') {
    e.preventDefault();
    e.stopPropagation();
    stopAll(e.key === ' ' ? 'Space' : 'Esc');
    return;
  }
  const t = e.target;
  if (t && ['INPUT', 'SELECT', 'TEXTAREA'].includes(t.tagName)) return;
  if (document.querySelector('dialog[open]')) return;
  e.preventDefault();
  if (b.action === 'jog') jog(b.axis, b.sign);
  else if (b.action === 'focus') conn.send({ cmd: 'focus', dz_um: b.sign * stepUm() });
  else if (b.action === 'fit') { fitted = false; requestDraw(); }
  else if (b.action === 'help') $('help').showModal();
}, true);

window.addEventListener('resize', () => requestDraw());

// For tests: where an image point is on the screen (CSS px, page coordinates).
ui.pageFromImage = (x, y) => {
  const r = canvas.getBoundingClientRect();
  const [sx, sy] = viewport.screenFromImage(x, y);
  return [r.left + sx, r.top + sy];
};

conn.connect();
