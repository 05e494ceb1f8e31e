// kitti-prep serve: the table, frame and summary views of one page. The
// view lives in the URL (path and query string), so a link restores it.
'use strict';

const $ = (sel, root = document) => root.querySelector(sel);
function el(tag, attrs = {}, ...kids) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === 'on') for (const [ev, f] of Object.entries(v)) e.addEventListener(ev, f);
    else if (v !== null && v !== undefined && v !== false) e.setAttribute(k, v === true ? '' : v);
  }
  for (const k of kids.flat()) if (k !== null && k !== undefined) e.append(k instanceof Node ? k : String(k));
  return e;
}
async function getJSON(url) {
  const r = await fetch(url);
  const j = await r.json();
  if (!r.ok) throw new Error(j.error || String(r.status));
  return j;
}
const fmt = (v) => (v === null || v === undefined) ? '' :
  (typeof v === 'number' ? (Number.isInteger(v) ? String(v) : v.toFixed(Math.abs(v) < 10 ? 3 : 2)) : String(v));

let META = null;
// The query parameters that are not filters.
const VIEW_KEYS = ['sort', 'page', 'size', 'metric', 'vs'];
const FRAME_KEYS = ['at', 'obj', 'pred', 'bev', 'augment', 'boxes'];

function go(url) {
  history.pushState(null, '', url);
  route();
}
document.addEventListener('click', (ev) => {
  const a = ev.target.closest('a[data-link]');
  if (a && !ev.ctrlKey && !ev.metaKey && ev.button === 0) {
    ev.preventDefault();
    go(a.getAttribute('href'));
  }
});
window.addEventListener('popstate', () => route());

async function main() {
  try {
    META = await getJSON('/api/meta');
  } catch (e) {
    $('#app').replaceChildren(el('p', { class: 'error' }, 'cannot read /api/meta: ' + e.message));
    return;
  }
  $('#problem-count').textContent = META.problems ? `(${META.errors} errors, ${META.problems - META.errors} warnings)` : '';
  $('#where').textContent = `${META.root} · split ${META.split} · ${META.frames} frames · ${META.rows} rows`;
  route();
}

function route() {
  const p = location.pathname;
  for (const id of ['nav-table', 'nav-summary', 'nav-problems']) $('#' + id).classList.remove('active');
  document.onkeydown = null;
  if (p.startsWith('/frame/')) { $('#nav-table').classList.add('active'); return frameView(decodeURIComponent(p.slice(7))); }
  if (p === '/summary') { $('#nav-summary').classList.add('active'); return summaryView(); }
  if (p === '/problems') { $('#nav-problems').classList.add('active'); return problemsView(); }
  $('#nav-table').classList.add('active');
  return tableView();
}

// The table's query string without the frame view's parameters.
function tableQuery(params) {
  const q = new URLSearchParams(params);
  for (const k of FRAME_KEYS) q.delete(k);
  return q;
}

// ---- the object table ----
let tableTimer = null;
function tableView() {
  const params = new URLSearchParams(location.search);
  const app = $('#app');
  const filters = el('form', { class: 'filters', id: 'filters', on: { submit: (e) => e.preventDefault() } });
  for (const c of META.columns) {
    filters.append(el('label', { title: c.doc }, c.name,
      el('input', { name: c.name, id: 'f-' + c.name, value: params.get(c.name) || '',
        placeholder: c.kind === 'num' ? 'lo-hi' : 'a,b', on: { input: changed } })));
  }
  const select = (name, options, value) => el('label', {}, name, el('select', { name, id: 'f-' + name, on: { change: changed } },
    options.map(([v, t]) => el('option', { value: v, selected: v === value }, t))));
  filters.append(select('metric', META.metrics.map((m) => [m, m]), params.get('metric') || '2d'));
  if (META.sources.length > 1) filters.append(select('vs', META.sources.slice(1).map((s) => [s, s]), params.get('vs') || META.sources[1]));
  filters.append(select('size', [['50', '50'], ['100', '100'], ['500', '500'], ['1000', '1000']], params.get('size') || '100'));
  filters.append(el('label', {}, 'sort', el('input', { name: 'sort', id: 'f-sort', value: params.get('sort') || '', placeholder: '-score', on: { input: changed } })));
  app.replaceChildren(filters, el('div', { class: 'counts', id: 'counts' }), el('div', { class: 'pager', id: 'pager' }),
    el('div', { id: 'table-wrap' }), el('p', { class: 'error', id: 'table-error' }));
  loadTable(Number(params.get('page') || 0));

  function changed() {
    clearTimeout(tableTimer);
    tableTimer = setTimeout(() => { writeQuery(0); loadTable(0); }, 200);
  }
}

// The form's state as a query string (empty fields left out).
function formQuery(page) {
  const q = new URLSearchParams();
  for (const e of $('#filters').elements) {
    if (!e.name || !e.value) continue;
    if (e.name === 'metric' && e.value === '2d') continue;
    if (e.name === 'size' && e.value === '100') continue;
    if (e.name === 'vs' && e.value === META.sources[1]) continue;
    q.set(e.name, e.value);
  }
  if (page) q.set('page', String(page));
  return q;
}
function writeQuery(page) {
  const q = formQuery(page).toString();
  history.replaceState(null, '', '/' + (q ? '?' + q : ''));
}

async function loadTable(page) {
  const t0 = performance.now();
  const q = formQuery(page);
  let data;
  try {
    data = await getJSON('/api/objects?' + q);
  } catch (e) {
    $('#table-error').textContent = e.message;
    $('#counts').textContent = '';
    $('#table-wrap').replaceChildren();
    document.body.dataset.state = 'error';
    return;
  }
  $('#table-error').textContent = '';
  const counts = $('#counts');
  const chips = (what) => Object.entries(data.counts[what]).map(([k, n]) =>
    el('span', { class: 'chip', title: `filter ${what}=${k}`, on: { click: () => { $('#f-' + what).value = k; writeQuery(0); loadTable(0); } } }, `${k} ${n}`));
  counts.replaceChildren(el('span', { class: 'total' }, el('span', { id: 'count' }, String(data.counts.total)), ' rows'),
    ...chips('source'), ' · ', ...chips('class'), ' · ', ...chips('status'));
  const sort = $('#f-sort').value;
  const head = el('tr', {}, META.columns.map((c) => {
    const mark = sort === c.name ? ' ▲' : sort === '-' + c.name ? ' ▼' : '';
    return el('th', { class: c.kind === 'set' ? 'text' : null, title: c.doc, on: { click: () => {
      $('#f-sort').value = sort === c.name ? '-' + c.name : c.name; writeQuery(0); loadTable(0);
    } } }, c.name + mark);
  }));
  const body = el('tbody', {}, data.rows.map((r, i) => el('tr', { 'data-id': r.id, on: { click: () => {
    const fq = formQuery(0); fq.delete('page'); fq.set('at', String(data.offset + i));
    go(`/frame/${encodeURIComponent(r.frame)}?${fq}`);
  } } }, META.columns.map((c) => el('td', { class: (c.kind === 'set' ? 'text ' : '') + (c.name === 'status' ? 'st-' + r.status : '') }, fmt(r[c.name]))))));
  $('#table-wrap').replaceChildren(el('table', { id: 'objects' }, el('thead', {}, head), body));
  const pager = $('#pager');
  const btn = (text, p, on) => el('button', { disabled: !on, on: { click: () => { writeQuery(p); loadTable(p); } } }, text);
  pager.replaceChildren(btn('◀ prev', data.page - 1, data.page > 0), `page ${data.page + 1} of ${Math.max(data.pages, 1)}`,
    btn('next ▶', data.page + 1, data.page + 1 < data.pages));
  document.body.dataset.state = 'table';
  document.body.dataset.painted = String(performance.now() - t0);
  // Since the navigation started: the first paint of the table.
  if (!document.body.dataset.paintedAt) document.body.dataset.paintedAt = String(performance.now());
}

// ---- the frame view ----
async function frameView(id) {
  const params = new URLSearchParams(location.search);
  const app = $('#app');
  const tq = tableQuery(params);
  tq.delete('page');
  let frame, nav = null;
  try {
    // Both at once: neither needs the other.
    [frame, nav] = await Promise.all([
      getJSON(`/api/frame/${encodeURIComponent(id)}?${tq}`),
      params.has('at') ? getJSON(`/api/nav?${tq}&at=${params.get('at')}`) : null,
    ]);
  } catch (e) {
    app.replaceChildren(el('p', { class: 'error' }, e.message));
    return;
  }
  let selected = params.get('obj');
  if (selected === null && nav && nav.row && nav.row.frame === id) selected = String(nav.row.id);
  const rowOf = (rid) => frame.rows.find((r) => String(r.id) === String(rid));
  const sel = selected !== null ? rowOf(selected) : null;

  const back = el('a', { href: '/' + (tq.toString() ? '?' + tq : ''), 'data-link': true, id: 'back' }, '← table');
  const moveTo = (n) => {
    if (!n) return;
    const q = new URLSearchParams(params); q.set('at', String(n.at)); q.delete('obj');
    go(`/frame/${encodeURIComponent(n.frame)}?${q}`);
  };
  const setParam = (k, v) => {
    const q = new URLSearchParams(location.search);
    if (v) q.set(k, v); else q.delete(k);
    history.replaceState(null, '', `/frame/${encodeURIComponent(id)}?${q}`);
    route();
  };
  const bar = el('div', { class: 'frame-bar' }, back,
    el('strong', {}, `frame ${id}`),
    nav ? el('span', { id: 'nav-pos' }, `${nav.at + 1} of ${nav.total} in the filter`) : null,
    el('button', { id: 'prev', disabled: !(nav && nav.prev), on: { click: () => moveTo(nav.prev) } }, '◀ prev (←)'),
    el('button', { id: 'next', disabled: !(nav && nav.next), on: { click: () => moveTo(nav.next) } }, 'next (→) ▶'),
    el('label', {}, el('input', { type: 'checkbox', id: 'bev', checked: params.get('bev') === '1', on: { change: (e) => setParam('bev', e.target.checked ? '1' : '') } }), ' bird\'s-eye view (b)'),
    el('label', {}, 'augment ', el('input', { id: 'augment', value: params.get('augment') || '', placeholder: 'flip,scale=0.8,shift=40,0',
      on: { change: (e) => setParam('augment', e.target.value) } })),
    el('span', { class: 'muted' }, frame.image ? '' : 'no image: blank canvas of the frame\'s size'));

  const imgQuery = (pred) => {
    const q = new URLSearchParams();
    if (pred) q.set('pred', pred);
    for (const k of ['bev', 'augment', 'boxes']) if (params.get(k)) q.set(k, params.get(k));
    return q.toString();
  };
  const panels = el('div', { class: 'panels' });
  const sources = [null, ...frame.sources.slice(1)];
  for (const s of sources) {
    const img = el('img', { id: 'img-' + (s || 'gt'), alt: `frame ${id} ${s || 'ground truth'}`, src: `/img/frame/${encodeURIComponent(id)}.png?${imgQuery(s)}` });
    const panel = el('div', { class: 'panel' }, el('h3', {}, s ? `${s} (true positives green, false positives red, missed orange)` : 'ground truth'), img);
    img.addEventListener('error', async () => {
      const r = await fetch(img.src);
      let msg = String(r.status);
      try { msg = (await r.json()).error; } catch (_) { /* not JSON */ }
      panel.append(el('p', { class: 'error problem' }, msg));
    });
    img.addEventListener('load', () => highlight(panel, img, s));
    panels.append(panel);
  }
  function highlight(panel, img, source) {
    panel.querySelectorAll('svg').forEach((x) => x.remove());
    if (!sel || params.get('augment')) return;
    const show = sel.source === 'gt' || sel.source === source;
    if (!show || !frame.size) return;
    const k = img.clientWidth / img.naturalWidth;
    const [x1, y1, x2, y2] = sel.bbox;
    const svgNS = 'http://www.w3.org/2000/svg';
    const svg = document.createElementNS(svgNS, 'svg');
    svg.setAttribute('width', img.clientWidth); svg.setAttribute('height', img.clientHeight);
    svg.style.top = img.offsetTop + 'px';
    const r = document.createElementNS(svgNS, 'rect');
    r.setAttribute('x', (x1 - 6) * k); r.setAttribute('y', (y1 - 6) * k);
    r.setAttribute('width', (x2 - x1 + 12) * k); r.setAttribute('height', (y2 - y1 + 12) * k);
    r.setAttribute('fill', 'none'); r.setAttribute('stroke', '#00ffff'); r.setAttribute('stroke-width', 3);
    r.setAttribute('stroke-dasharray', '6 4'); r.setAttribute('id', 'highlight');
    svg.append(r);
    panel.append(svg);
  }

  const details = el('div', { id: 'details' });
  if (sel) {
    details.append(el('h3', {}, `selected: ${sel.source} line ${sel.line} ${sel.class}`),
      el('table', { id: 'selected' }, META.columns.map((c) => el('tr', {}, el('th', { class: 'text' }, c.name), el('td', { class: 'text' }, fmt(sel[c.name]))))));
  }
  const list = el('table', { id: 'frame-objects' }, el('thead', {}, el('tr', {}, META.columns.filter((c) => c.name !== 'frame').map((c) => el('th', { class: c.kind === 'set' ? 'text' : null }, c.name)))),
    el('tbody', {}, frame.rows.map((r) => el('tr', { class: sel && r.id === sel.id ? 'selected' : null, on: { click: () => setParam('obj', String(r.id)) } },
      META.columns.filter((c) => c.name !== 'frame').map((c) => el('td', { class: (c.kind === 'set' ? 'text ' : '') + (c.name === 'status' ? 'st-' + r.status : '') }, fmt(r[c.name])))))));
  const problems = frame.problems.length ? el('div', { class: 'error problem' }, frame.problems.map((p) => el('div', {}, p.text))) : null;
  app.replaceChildren(...[bar, problems, panels, details, el('h3', {}, 'objects and detections of the frame'), list].filter((x) => x));
  document.onkeydown = (ev) => {
    if (ev.target.tagName === 'INPUT') return;
    if (ev.key === 'ArrowRight' || ev.key === 'j') moveTo(nav && nav.next);
    else if (ev.key === 'ArrowLeft' || ev.key === 'k') moveTo(nav && nav.prev);
    else if (ev.key === 'b') setParam('bev', params.get('bev') === '1' ? '' : '1');
    else if (ev.key === 'Escape' || ev.key === 'u') go(back.getAttribute('href'));
  };
  document.body.dataset.state = 'frame';
}

// ---- summaries ----
function link(query, text) {
  return el('a', { href: '/?' + query, 'data-link': true }, String(text));
}
function statsTable(t) {
  const rows = t.rows;
  if (!rows.length) return el('p', { class: 'muted' }, 'no rows');
  const cols = Object.keys(rows[0]);
  const cellLink = (r, c, v) => {
    const cls = r.class && r.class !== 'all' ? `&class=${encodeURIComponent(r.class)}` : '';
    if (t.name === 'class_difficulty' && ['easy', 'moderate', 'hard', 'unknown', 'objects'].includes(c)) {
      return link(`source=gt${cls}` + (c === 'objects' ? '' : `&difficulty=${c}`), v);
    }
    if (t.name === 'depth_bins' && c === 'count') return link(`source=gt${cls}&depth=${r.depth_from}-${r.depth_to}`, v);
    if (t.name === 'misalignment' && c === 'count' && r.by === 'depth') {
      const range = String(r.level).replace(/^>\s*(\d+)/, '$1-inf');
      return link(`source=gt${cls}&depth=${range}&repair_iou=0-inf`, v);
    }
    return fmt(v);
  };
  return el('table', { class: 'stats', id: 'stats-' + t.name }, el('thead', {}, el('tr', {}, cols.map((c) => el('th', {}, c)))),
    el('tbody', {}, rows.map((r) => el('tr', {}, cols.map((c) => el('td', { class: typeof r[c] === 'string' ? 'text' : null }, cellLink(r, c, r[c])))))));
}
async function summaryView() {
  const app = $('#app');
  let s;
  try { s = await getJSON('/api/summary'); } catch (e) { app.replaceChildren(el('p', { class: 'error' }, e.message)); return; }
  const out = [el('h2', {}, `Summary of split ${s.split} (${s.frames} frames)`)];
  if (Array.isArray(s.stats)) {
    for (const t of s.stats) out.push(el('section', {}, el('h3', {}, `stats: ${t.title}`), statsTable(t)));
  } else {
    out.push(el('p', { class: 'error' }, s.stats.error));
  }
  for (const e of s.eval) {
    const sec = el('section', { id: 'eval-' + e.source }, el('h3', {}, `eval: ${e.source}`), el('p', { class: 'muted' }, e.dir));
    const head = el('tr', {}, el('th', { class: 'text' }, 'class'), el('th', {}, 'metric'), el('th', {}, 'AP|R40 moderate'), el('th', {}, 'tp'), el('th', {}, 'fp'), el('th', {}, 'fn'));
    const rows = [];
    for (const c of e.classes) {
      for (const m of c.metrics) {
        rows.push(el('tr', {}, el('td', { class: 'text' }, c.class), el('td', {}, m.metric), el('td', {}, fmt(m.ap40_moderate)),
          el('td', {}, link(m.tp.query, m.tp.count)), el('td', {}, link(m.fp.query, m.fp.count)), el('td', {}, link(m.fn.query, m.fn.count))));
      }
    }
    sec.append(el('table', { class: 'eval' }, el('thead', {}, head), el('tbody', {}, rows)));
    const curves = el('div', { class: 'curves' });
    for (const c of e.classes) for (const m of ['2d', 'bev', '3d']) {
      curves.append(el('a', { href: `/?source=${encodeURIComponent(e.source)}&class=${c.class}&metric=${m}&sort=-score`, 'data-link': true },
        el('img', { alt: `${c.class} ${m}`, src: `/img/pr/${e.index}/${c.class}/${m}.png` })));
    }
    sec.append(curves, el('pre', {}, e.text));
    out.push(sec);
  }
  app.replaceChildren(...out);
  document.body.dataset.state = 'summary';
}

async function problemsView() {
  const app = $('#app');
  let list;
  try { list = await getJSON('/api/problems'); } catch (e) { app.replaceChildren(el('p', { class: 'error' }, e.message)); return; }
  app.replaceChildren(el('h2', {}, `${list.length} problems reading the inputs`),
    list.length ? el('ul', { id: 'problems' }, list.map((p) => el('li', { class: p.severity === 'error' ? 'error problem' : 'problem' },
      p.frame ? el('a', { href: `/frame/${p.frame}`, 'data-link': true }, p.frame) : null, ' ', p.text))) : el('p', {}, 'none: every file was read'));
  document.body.dataset.state = 'problems';
}

main();
