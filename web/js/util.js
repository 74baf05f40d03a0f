// Small helpers shared by the pages: element building, formatting, persistent settings.

/** h("div", {class: "x", onclick: f}, child, "text", [more]) -> HTMLElement */
export function h(tag, attrs = {}, ...children) {
  const ns = tag.startsWith("svg:") ? "http://www.w3.org/2000/svg" : null;
  const el = ns ? document.createElementNS(ns, tag.slice(4)) : document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === undefined || v === null || v === false) continue;
    if (k.startsWith("on") && typeof v === "function") el.addEventListener(k.slice(2), v);
    else if (k === "text") el.textContent = v;
    else if (k === "dataset") Object.assign(el.dataset, v);
    else if (k === "value" && !ns) el.value = v;
    else if (k === "checked" && !ns) el.checked = !!v;
    else el.setAttribute(k, v === true ? "" : String(v));
  }
  append(el, children);
  return el;
}

function append(el, children) {
  for (const c of children) {
    if (c === null || c === undefined || c === false) continue;
    if (Array.isArray(c)) append(el, c);
    else el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
}

export function clear(el) {
  while (el.firstChild) el.firstChild.remove();
  return el;
}

/** Settings that survive a reload, under "lbw.<key>". */
export const store = {
  get(key, fallback) {
    try {
      const raw = localStorage.getItem(`lbw.${key}`);
      return raw === null ? fallback : JSON.parse(raw);
    } catch {
      return fallback;
    }
  },
  set(key, value) {
    try {
      localStorage.setItem(`lbw.${key}`, JSON.stringify(value));
    } catch {
      /* private mode or full storage: settings just do not persist */
    }
  },
};

/** "[38, 58]": a 95 % CI in whole percent (its exact bounds go in titles and data attributes). */
export function fmtCI(ci) {
  return ci ? `[${Math.round(ci[0])}, ${Math.round(ci[1])}]` : "";
}

/** "+12.0 [+2.0, +22.0]": a paired difference and its CI in percentage points. */
export function fmtDiff(d, ci) {
  const s = (x) => `${x > 0 ? "+" : x < 0 ? "−" : ""}${Math.abs(x).toFixed(1)}`;
  return `${s(d)}${ci ? ` [${s(ci[0])}, ${s(ci[1])}]` : ""}`;
}

/** Whether a difference's CI lies wholly above or below 0 (as lbw.stats.excludes_zero). */
export const excludesZero = (ci) => !!ci && (ci[0] > 0 || ci[1] < 0);

export const fmt1 = (x) => (x === null || x === undefined ? "–" : (Math.round(x * 10) / 10).toFixed(1));
export const pct = (x) => (x === null || x === undefined ? "–" : `${(100 * x).toFixed(1)}`);
export const fmtBudget = (b) => (b === null || b === undefined ? "–" : `${+b} min`);
export const fmtBeta = (b) => (b === null || b === undefined ? "none" : String(+b));

export function fmtTime(iso) {
  if (!iso) return "–";
  const d = new Date(iso.endsWith("Z") || iso.includes("+") ? iso : `${iso}Z`);
  return d.toLocaleString(undefined, { hour12: false });
}

export function fmtDuration(startIso, endIso) {
  if (!startIso) return "–";
  const parse = (s) => new Date(s.endsWith("Z") || s.includes("+") ? s : `${s}Z`).getTime();
  const s = Math.max(0, ((endIso ? parse(endIso) : Date.now()) - parse(startIso)) / 1000);
  if (s < 60) return `${s.toFixed(0)} s`;
  if (s < 3600) return `${Math.floor(s / 60)} min ${Math.round(s % 60)} s`;
  return `${Math.floor(s / 3600)} h ${Math.round((s % 3600) / 60)} min`;
}

/** Distinct values of a key, sorted (numbers numerically, null last). */
export function distinct(rows, key) {
  const vals = [...new Set(rows.map((r) => r[key]))];
  return vals.sort((a, b) => {
    if (a === null || a === undefined) return 1;
    if (b === null || b === undefined) return -1;
    return typeof a === "number" && typeof b === "number" ? a - b : String(a).localeCompare(String(b));
  });
}

export function badge(status) {
  return h("span", { class: `badge ${status}`, text: status });
}

export function progressBar(value, status, label) {
  const v = Math.max(0, Math.min(1, value || 0));
  return h("div", {
    class: `progress ${status || ""}`, role: "progressbar", "aria-valuemin": 0, "aria-valuemax": 100,
    "aria-valuenow": Math.round(100 * v), "aria-label": label || "progress",
  }, h("span", { style: `width:${(100 * v).toFixed(1)}%` }));
}

export function emptyState(title, ...body) {
  return h("div", { class: "empty" }, h("strong", { text: title }), ...body);
}

export function errorBox(err) {
  return h("div", { class: "alert error", role: "alert" }, err && err.message ? err.message : String(err));
}

/** {a: {b: 1, c: [2]}} -> {"a.b": 1, "a.c": [2]}: nested objects as dotted keys (arrays stay values). */
export function flatten(obj, prefix = "", out = {}) {
  for (const [k, v] of Object.entries(obj || {})) {
    const name = prefix ? `${prefix}.${k}` : k;
    if (v && typeof v === "object" && !Array.isArray(v) && Object.keys(v).length) flatten(v, name, out);
    else out[name] = v;
  }
  return out;
}

/** A number with ``digits`` decimals ("–" for none); ``unit`` after it. */
export function fmtNum(x, digits = 2, unit = "") {
  if (x === null || x === undefined || Number.isNaN(Number(x))) return "–";
  return `${Number(x).toFixed(digits)}${unit}`;
}

/** A config value in words: null as "none", objects and lists as JSON. */
export function fmtValue(v) {
  if (v === null || v === undefined) return "none";
  if (typeof v === "object") return JSON.stringify(v);
  return String(v);
}

/** Rows sorted by ``key`` (a field name or a function of the row), nulls last whatever the
 * direction, ties by id. */
export function sortBy(rows, key, dir = "asc") {
  const get = typeof key === "function" ? key : (r) => r[key];
  const sign = dir === "desc" ? -1 : 1;
  return [...rows].sort((a, b) => {
    const va = get(a), vb = get(b);
    const na = va === null || va === undefined, nb = vb === null || vb === undefined;
    if (na || nb) return na && nb ? a.id - b.id : na ? 1 : -1;
    if (va === vb) return a.id - b.id;
    return sign * (typeof va === "number" && typeof vb === "number" ? va - vb : String(va).localeCompare(String(vb)));
  });
}

/** el.append(...) without the nulls, falses and nested lists that h() skips or flattens too
 * (the DOM's own append writes null as the text "null"). */
export function appendAll(el, ...children) {
  append(el, children);
  return el;
}

/** ``load()`` with ``body`` marked busy; on failure its error fills ``body`` and the answer is
 * null, on success ``body`` is emptied for the page to fill. */
export async function loadInto(body, load) {
  body.setAttribute("aria-busy", "true");
  try {
    const out = await load();
    clear(body);
    return out;
  } catch (err) {
    clear(body).append(errorBox(err));
    return null;
  } finally {
    body.removeAttribute("aria-busy");
  }
}

/** ``refetch()`` for a filtered view: each call runs ``load()`` with ``view`` marked busy and
 * hands its answer to ``draw``, but only the latest call's: an older answer that arrives late is
 * dropped, and so is its error (a failure of the latest call fills ``view``). */
export function latestFetcher(view, load, draw) {
  let asked = 0;
  return async function refetch() {
    const mine = ++asked;
    view.setAttribute("aria-busy", "true");
    try {
      const answer = await load();
      if (mine === asked) draw(answer);
    } catch (err) {
      if (mine === asked) clear(view).append(errorBox(err));
    } finally {
      if (mine === asked) view.removeAttribute("aria-busy");
    }
  };
}
