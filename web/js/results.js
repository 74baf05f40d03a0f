// Results: the paper's Table 1 (variants x data budgets x NC-R / NC-D / OB), Table 2 (Town03),
// Table 3 (waypoint noise, refurbishment) and every run, filtered and sorted, settings kept.
import { api } from "./api.js";
import { getMeta } from "./app.js";
import {
  h, clear, store, stats, distinct, fmt1, pct, fmtBudget, fmtBeta, fmtTime, emptyState, errorBox,
} from "./util.js";

export const SUITE_ORDER = ["nc-regular", "nc-dense", "ob", "nc-empty", "t3-nc-regular", "t3-nc-dense", "t3-ob"];
const DIMENSIONS = [
  ["variant", "Variant"], ["budget", "Budget"], ["suite", "Suite"], ["seed", "Seed"],
  ["refurbish", "Beta (refurbish)"], ["wp_noise", "Noise [m]"],
];
const TABS = [["table1", "Table 1 · Town02"], ["table2", "Table 2 · Town03"], ["table3", "Table 3 · noise"],
  ["runs", "All runs"]];
const RUN_COLUMNS = [
  ["table", "Table", (r) => r.table ?? "–"],
  ["variant", "Variant", (r) => r.variant ?? "–"],
  ["budget", "Budget", (r) => fmtBudget(r.budget)],
  ["seed", "Seed", (r) => r.seed ?? "–"],
  ["suite", "Suite", (r) => r.suite],
  ["refurbish", "Beta", (r) => fmtBeta(r.refurbish)],
  ["wp_noise", "Noise [m]", (r) => r.wp_noise ?? "–"],
  ["success_rate", "Success %", (r) => pct(r.success_rate), true],
  ["collision_rate", "Collision %", (r) => pct(r.collision_rate), true],
  ["timeout_rate", "Timeout %", (r) => pct(r.timeout_rate), true],
  ["route_completion", "Route %", (r) => pct(r.route_completion), true],
  ["km_driven", "km", (r) => (r.km_driven == null ? "–" : Number(r.km_driven).toFixed(2)), true],
  ["episodes", "Episodes", (r) => r.episodes, true],
  ["wall_s", "Wall [s]", (r) => r.wall_s ?? "–", true],
  ["created_at", "Finished", (r) => fmtTime(r.created_at)],
];
const DEFAULT_HIDDEN = ["km_driven", "wall_s", "created_at", "table"];
const DEFAULTS = {
  tab: "table1", paper: false, grouped: true, exclude: {}, sort: { key: "variant", dir: "asc" },
  runSort: { key: "success_rate", dir: "desc" }, hidden: DEFAULT_HIDDEN,
};

const key = (v) => JSON.stringify(v ?? null);

export function loadSettings() {
  return { ...DEFAULTS, ...store.get("results", {}) };
}

/** Which table a run belongs to (rows recorded outside an ablation have no table tag). */
export function tableOf(run) {
  if (run.table) return run.table;
  if (run.variant === "expert") return "expert";
  return run.suite.startsWith("t3-") ? "table2" : "table1";
}

export function suiteOrder(suites) {
  return [...suites].sort((a, b) => {
    const ia = SUITE_ORDER.indexOf(a), ib = SUITE_ORDER.indexOf(b);
    return (ia < 0 ? 99 : ia) - (ib < 0 ? 99 : ib) || a.localeCompare(b);
  });
}

export function variantOrder(variants, known) {
  return [...variants].sort((a, b) => {
    const ia = known.indexOf(a), ib = known.indexOf(b);
    return (ia < 0 ? 99 : ia) - (ib < 0 ? 99 : ib) || String(a).localeCompare(String(b));
  });
}

/** Runs that pass the filters; the expert (no budget, seed, beta) is filtered by variant and suite. */
export function filterRuns(runs, exclude) {
  return runs.filter((r) => DIMENSIONS.every(([dim]) => {
    const ex = exclude[dim];
    if (!ex || !ex.length) return true;
    if (r.variant === "expert" && !["variant", "suite"].includes(dim)) return true;
    return !ex.includes(key(r[dim]));
  }));
}

export async function fetchRuns() {
  const data = await api.get("/results");
  return data.cells.flatMap((c) => c.runs);
}

export async function renderResults(root, { query }) {
  const settings = loadSettings();
  if (query.get("tab")) settings.tab = query.get("tab");
  const save = () => store.set("results", settings);
  root.append(h("h1", { text: "Results" }),
    h("p", { class: "sub" }, "Success % over training seeds (mean ± population std, n runs), "
      + "as the paper reports them. Click a cell for its runs and episodes."));
  const body = h("div", { "aria-busy": "true" }, h("p", { class: "muted", text: "Loading results…" }));
  root.append(body);
  let meta, runs;
  try {
    [meta, runs] = await Promise.all([getMeta(), fetchRuns()]);
  } catch (err) {
    clear(body).append(errorBox(err), h("button", { class: "ghost", onclick: () => renderAgain(root, query) },
      "Retry"));
    body.removeAttribute("aria-busy");
    return null;
  }
  body.removeAttribute("aria-busy");
  clear(body);
  if (!runs.length) {
    body.append(emptyState("No results yet",
      h("p", {}, "Results appear here as benchmark jobs finish. "),
      h("a", { class: "btn", href: "#/launch" }, "Launch an ablation")));
    return null;
  }
  const ctx = { meta, runs, settings, save, selected: null };
  const controls = h("div", { class: "panel" });
  const view = h("div", { id: "results-view" });
  const detail = h("div", { id: "cell-detail", "aria-live": "polite" });
  body.append(controls, view, detail);
  const redraw = () => {
    save();
    drawControls(controls, ctx, redraw);
    drawView(view, detail, ctx, redraw);
  };
  redraw();
  return null;
}

function renderAgain(root, query) {
  clear(root);
  renderResults(root, { query });
}

function drawControls(el, ctx, redraw) {
  const { runs, settings, meta } = ctx;
  clear(el);
  const tabs = h("div", { class: "tabs", role: "tablist", "aria-label": "Tables" },
    TABS.map(([id, label]) => h("button", {
      role: "tab", "aria-selected": String(settings.tab === id), "data-tab": id,
      onclick: () => { settings.tab = id; ctx.selected = null; redraw(); },
    }, label)));
  const filters = h("div", { class: "row", id: "filters" });
  for (const [dim, label] of DIMENSIONS) {
    const pool = ["variant", "suite"].includes(dim) ? runs : runs.filter((r) => r.variant !== "expert");
    let values = distinct(pool, dim);
    if (dim === "variant") values = variantOrder(values, [...meta.variants, "expert"]);
    if (dim === "suite") values = suiteOrder(values);
    if (values.length === 0) continue;
    const ex = new Set(settings.exclude[dim] || []);
    const show = (v) => (dim === "budget" ? fmtBudget(v) : dim === "refurbish" ? fmtBeta(v)
      : dim === "suite" ? `${meta.suite_names[v] ? `${meta.suite_names[v]} ` : ""}(${v})` : v ?? "none");
    filters.append(h("fieldset", { class: "chips", "data-filter": dim }, h("legend", { text: label }),
      values.map((v) => h("label", {}, h("input", {
        type: "checkbox", checked: !ex.has(key(v)), value: key(v),
        onchange: (e) => {
          const s = new Set(settings.exclude[dim] || []);
          if (e.target.checked) s.delete(key(v)); else s.add(key(v));
          settings.exclude[dim] = [...s];
          redraw();
        },
      }), String(show(v))))));
  }
  const toggles = h("div", { class: "row", style: "margin-top:.6em;align-items:center" },
    h("label", { class: "switch" }, h("input", {
      type: "checkbox", id: "toggle-paper", checked: settings.paper,
      onchange: (e) => { settings.paper = e.target.checked; redraw(); },
    }), "Show the paper's numbers"),
    h("label", { class: "switch" }, h("input", {
      type: "checkbox", id: "toggle-grouped", checked: settings.grouped,
      onchange: (e) => { settings.grouped = e.target.checked; redraw(); },
    }), "Group over seeds"),
    h("button", { class: "ghost", onclick: () => { settings.exclude = {}; redraw(); } }, "Reset filters"),
    h("span", { class: "muted small" }, `${filterRuns(runs, settings.exclude).length} of ${runs.length} runs shown`));
  el.append(tabs, filters, toggles);
}

function drawView(view, detail, ctx, redraw) {
  clear(view);
  clear(detail);
  const shown = filterRuns(ctx.runs, ctx.settings.exclude);
  const tab = ctx.settings.tab;
  if (tab === "runs") {
    view.append(runsTable(shown, ctx, redraw));
    return;
  }
  const table = tab === "table1" ? table1(shown, ctx, redraw, detail)
    : tab === "table2" ? table2(shown, ctx, redraw, detail) : table3(shown, ctx, redraw, detail);
  view.append(table);
  if (ctx.selected) showCell(detail, ctx, ctx.selected);
}

// --- grouped tables ------------------------------------------------------------------------------

function groupBy(runs, keyOf) {
  const m = new Map();
  for (const r of runs) {
    const k = keyOf(r);
    if (!m.has(k)) m.set(k, []);
    m.get(k).push(r);
  }
  return m;
}

function cellButton(runs, ctx, title, paper, detail, redraw) {
  const td = h("td", { class: "cell" });
  if (!runs || !runs.length) {
    td.append(h("span", { class: "muted", title: "no runs", style: "display:block;padding:.45em" }, "–"),
      paper || "");
    return td;
  }
  const s = stats(runs);
  const id = runs.map((r) => r.id).join(",");
  const content = ctx.settings.grouped
    ? [h("span", { class: "val" }, fmt1(s.mean)), s.n > 1 ? h("span", { class: "pm" }, ` ± ${fmt1(s.std)}`) : null,
      h("span", { class: "n" }, `n=${s.n}`)]
    : [...runs].sort((a, b) => (a.seed ?? -1) - (b.seed ?? -1)).map((r) => h("span", { class: "n run" },
      `${r.seed === null || r.seed === undefined ? "" : `s${r.seed}: `}${pct(r.success_rate)}`));
  td.append(h("button", {
    "aria-expanded": String(ctx.selected && ctx.selected.id === id),
    "aria-controls": "cell-detail",
    "aria-label": `${title}: ${fmt1(s.mean)} plus or minus ${fmt1(s.std)} percent over ${s.n} runs`,
    "data-mean": s.mean, "data-std": s.std, "data-n": s.n, "data-runs": id,
    onclick: () => {
      ctx.selected = ctx.selected && ctx.selected.id === id ? null : { id, title, runs };
      redraw();
      if (ctx.selected) detail.scrollIntoView({ block: "nearest" });
    },
  }, content), paper || "");
  return td;
}

function paperNote(p, withStd = true) {
  if (!p) return null;
  return h("span", { class: "paper", title: "the paper's published number" },
    `paper ${p.mean}${withStd && p.std !== undefined ? ` ± ${p.std}` : ""}`);
}

function sortRows(rows, sort, valueOf) {
  const dir = sort.dir === "desc" ? -1 : 1;
  return [...rows].sort((a, b) => {
    if (sort.key === "variant") return dir * (a.order - b.order);
    const va = valueOf(a, sort.key), vb = valueOf(b, sort.key);
    if (va === null) return 1;
    if (vb === null) return -1;
    return dir * (va - vb);
  });
}

function sortButton(label, k, ctx, redraw, title) {
  const sort = ctx.settings.sort;
  return h("button", {
    class: "sort", "data-dir": sort.key === k ? sort.dir : "", title: `Sort by ${title || label}`,
    onclick: () => {
      ctx.settings.sort = { key: k, dir: sort.key === k && sort.dir === "desc" ? "asc" : "desc" };
      if (k === "variant" && sort.key !== k) ctx.settings.sort.dir = "asc";
      redraw();
    },
  }, label);
}

function table1(runs, ctx, redraw, detail) {
  const { meta, settings } = ctx;
  const t1 = runs.filter((r) => tableOf(r) === "table1");
  const expert = runs.filter((r) => tableOf(r) === "expert" && !r.suite.startsWith("t3-"));
  if (!t1.length) return emptyState("No Table 1 runs match", h("p", {}, "Change the filters or launch an ablation."));
  const budgets = distinct(t1, "budget").filter((b) => b !== null).sort((a, b) => b - a);
  const suites = suiteOrder([...new Set([...distinct(t1, "suite"), ...distinct(expert, "suite")])]);
  const groups = groupBy(t1, (r) => `${r.variant}|${r.budget}|${r.suite}`);
  const experts = groupBy(expert, (r) => r.suite);
  const variants = variantOrder(distinct(t1, "variant"), meta.variants);
  const rows = variants.map((v, order) => ({ variant: v, order }));
  const valueOf = (row, k) => {
    const [b, s] = k.split("|");
    const g = groups.get(`${row.variant}|${b}|${s}`);
    return g ? stats(g).mean : null;
  };
  const name = (s) => meta.suite_names[s] || s;
  const table = h("table", { id: "table1", "aria-label": "Table 1: success % on Town02 by variant and data budget" },
    h("caption", { class: "sr-only", text: "Table 1, success percent, mean plus or minus std over seeds" }),
    h("thead", {},
      h("tr", {}, h("th", { rowspan: 2, scope: "col", class: "rowhead" },
        sortButton("Variant", "variant", ctx, redraw)),
      budgets.map((b) => h("th", { colspan: suites.length, scope: "colgroup", class: "group" }, fmtBudget(b)))),
      h("tr", {}, budgets.map((b) => suites.map((s) => h("th", { scope: "col", title: s },
        sortButton(name(s), `${b}|${s}`, ctx, redraw, `${name(s)} at ${fmtBudget(b)}`)))))),
    h("tbody", {},
      sortRows(rows, settings.sort, valueOf).map(({ variant }) => h("tr", { "data-variant": variant },
        h("th", { scope: "row", class: "rowhead" }, meta.variant_names[variant] || variant),
        budgets.map((b) => suites.map((s) => {
          const p = settings.paper ? (meta.paper.table1[variant] || {})[String(b)]?.[s] : null;
          return cellButton(groups.get(`${variant}|${b}|${s}`), ctx,
            `${meta.variant_names[variant] || variant}, ${fmtBudget(b)}, ${name(s)}`, paperNote(p), detail, redraw);
        })))),
      expert.length ? h("tr", { class: "expert", "data-variant": "expert" },
        h("th", { scope: "row", class: "rowhead" }, "Expert (reference)"),
        budgets.map(() => suites.map((s) => cellButton(experts.get(s), ctx, `Expert, ${name(s)}`, null, detail,
          redraw)))) : null));
  return h("div", { class: "table-wrap" }, table);
}

function table2(runs, ctx, redraw, detail) {
  const { meta, settings } = ctx;
  const t2 = runs.filter((r) => tableOf(r) === "table2");
  const expert = runs.filter((r) => tableOf(r) === "expert" && r.suite.startsWith("t3-"));
  if (!t2.length) {
    return emptyState("No Table 2 runs match",
      h("p", {}, "Table 2 needs the Town03 suites (t3-nc-regular, t3-nc-dense, t3-ob), e.g. the paper preset."));
  }
  const suites = suiteOrder(distinct(t2, "suite"));
  const groups = groupBy(t2, (r) => `${r.variant}|${r.suite}`);
  const experts = groupBy(expert, (r) => r.suite);
  const rows = variantOrder(distinct(t2, "variant"), meta.variants).map((variant, order) => ({ variant, order }));
  const valueOf = (row, k) => {
    const g = groups.get(`${row.variant}|${k.split("|")[1]}`);
    return g ? stats(g).mean : null;
  };
  const name = (s) => meta.suite_names[s] || s;
  const table = h("table", { id: "table2", "aria-label": "Table 2: success % on Town03 after adaptation" },
    h("thead", {}, h("tr", {}, h("th", { scope: "col", class: "rowhead" }, sortButton("Variant", "variant", ctx, redraw)),
      suites.map((s) => h("th", { scope: "col", title: s }, sortButton(`${name(s)} (Town03)`, `t3|${s}`, ctx, redraw))))),
    h("tbody", {},
      sortRows(rows, settings.sort, valueOf).map(({ variant }) => h("tr", { "data-variant": variant },
        h("th", { scope: "row", class: "rowhead" }, meta.variant_names[variant] || variant),
        suites.map((s) => cellButton(groups.get(`${variant}|${s}`), ctx, `${variant}, ${name(s)} Town03`,
          settings.paper ? paperNote((meta.paper.table2[variant] || {})[s], false) : null, detail, redraw)))),
      expert.length ? h("tr", { class: "expert" }, h("th", { scope: "row", class: "rowhead" }, "Expert (reference)"),
        suites.map((s) => cellButton(experts.get(s), ctx, `Expert, ${name(s)}`, null, detail, redraw))) : null));
  return h("div", { class: "table-wrap" }, table);
}

function table3(runs, ctx, redraw, detail) {
  const { meta } = ctx;
  const t3 = runs.filter((r) => tableOf(r) === "table3");
  if (!t3.length) {
    return emptyState("No Table 3 runs match",
      h("p", {}, "Table 3 compares waypoint noise with and without refurbishment (the paper preset's noise study)."));
  }
  const suites = suiteOrder(distinct(t3, "suite"));
  const rowKey = (r) => `${r.variant}|${r.budget}|${r.wp_noise}|${r.refurbish}`;
  const groups = groupBy(t3, (r) => `${rowKey(r)}|${r.suite}`);
  const rowRuns = groupBy(t3, rowKey);
  const rows = [...rowRuns.values()].map((rs) => rs[0])
    .sort((a, b) => a.variant.localeCompare(b.variant) || a.budget - b.budget || a.wp_noise - b.wp_noise
      || (a.refurbish ?? -1) - (b.refurbish ?? -1));
  const label = (r) => `${meta.variant_names[r.variant] || r.variant}, ${fmtBudget(r.budget)}, noise ${r.wp_noise} m, `
    + `${r.refurbish === null ? "no refurbishment" : `refurbish β = ${r.refurbish}`}`;
  const name = (s) => meta.suite_names[s] || s;
  const table = h("table", { id: "table3", "aria-label": "Table 3: waypoint noise and refurbishment" },
    h("thead", {}, h("tr", {}, h("th", { scope: "col", class: "rowhead" }, "Row"),
      suites.map((s) => h("th", { scope: "col", title: s }, name(s))))),
    h("tbody", {}, rows.map((r) => h("tr", {}, h("th", { scope: "row", class: "rowhead" }, label(r)),
      suites.map((s) => cellButton(groups.get(`${rowKey(r)}|${s}`), ctx, `${label(r)}, ${name(s)}`, null, detail,
        redraw))))));
  return h("div", { class: "table-wrap" }, table);
}

// --- the runs behind one cell ------------------------------------------------------------------

function showCell(detail, ctx, sel) {
  const runs = [...sel.runs].sort((a, b) => (a.seed ?? -1) - (b.seed ?? -1));
  const s = stats(runs);
  const ids = runs.map((r) => r.id).join(",");
  detail.append(h("section", { class: "panel", "aria-label": "Runs of the selected cell" },
    h("div", { class: "row", style: "justify-content:space-between;align-items:baseline" },
      h("h2", { style: "margin:0" }, sel.title),
      h("a", { class: "btn", href: `#/episodes?results=${ids}`, id: "cell-episodes" }, "Episodes of this cell")),
    h("p", { class: "muted" }, `${fmt1(s.mean)} ± ${fmt1(s.std)} success % over n = ${s.n} run${s.n === 1 ? "" : "s"}`),
    h("table", { class: "list" },
      h("thead", {}, h("tr", {}, ["Seed", "Success %", "Collision %", "Timeout %", "Route %", "Episodes", "Model", ""]
        .map((c, i) => h("th", { scope: "col", class: i && i < 6 ? "num" : "" }, c)))),
      h("tbody", {}, runs.map((r) => h("tr", {},
        h("td", {}, r.seed ?? "–"), h("td", { class: "num" }, pct(r.success_rate)),
        h("td", { class: "num" }, pct(r.collision_rate)), h("td", { class: "num" }, pct(r.timeout_rate)),
        h("td", { class: "num" }, pct(r.route_completion)), h("td", { class: "num" }, r.episodes),
        h("td", { class: "mono small", title: r.model || "" }, shortModel(r.model)),
        h("td", {}, h("a", { href: `#/episodes?results=${r.id}` }, "episodes"))))))));
}

function shortModel(m) {
  if (!m) return "–";
  const parts = String(m).split("/");
  return parts.length > 2 ? `…/${parts.slice(-2).join("/")}` : m;
}

// --- every run, one row each -------------------------------------------------------------------

function runsTable(runs, ctx, redraw) {
  const { settings } = ctx;
  const hidden = new Set(settings.hidden);
  const cols = RUN_COLUMNS.filter(([k]) => !hidden.has(k));
  const { key: sk, dir } = settings.runSort;
  const sign = dir === "desc" ? -1 : 1;
  const sorted = [...runs].sort((a, b) => {
    const va = a[sk], vb = b[sk];
    if (va === vb) return a.id - b.id;
    if (va === null || va === undefined) return 1;
    if (vb === null || vb === undefined) return -1;
    return sign * (typeof va === "number" ? va - vb : String(va).localeCompare(String(vb)));
  });
  const picker = h("details", { class: "panel" }, h("summary", {}, "Columns"),
    h("div", { class: "chips" }, RUN_COLUMNS.map(([k, label]) => h("label", {}, h("input", {
      type: "checkbox", checked: !hidden.has(k), "data-column": k,
      onchange: (e) => {
        const s = new Set(settings.hidden);
        if (e.target.checked) s.delete(k); else s.add(k);
        settings.hidden = [...s];
        redraw();
      },
    }), label))));
  const table = h("table", { class: "list", id: "runs-table", "aria-label": "Every run" },
    h("thead", {}, h("tr", {}, cols.map(([k, label, , num]) => h("th", { scope: "col", class: num ? "num" : "" },
      h("button", {
        class: "sort", "data-dir": sk === k ? dir : "",
        onclick: () => {
          settings.runSort = { key: k, dir: sk === k && dir === "desc" ? "asc" : "desc" };
          redraw();
        },
      }, label))), h("th", { scope: "col" }, ""))),
    h("tbody", {}, sorted.map((r) => h("tr", {}, cols.map(([, , get, num]) => h("td", { class: num ? "num" : "" }, get(r))),
      h("td", {}, h("a", { href: `#/episodes?results=${r.id}` }, "episodes"))))));
  return h("div", {}, picker, h("div", { class: "table-wrap" }, table));
}

