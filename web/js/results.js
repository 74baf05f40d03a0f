// Results: the paper's Table 1 (variants x data budgets x NC-R / NC-D / OB), Table 2 (Town03),
// Table 3 (waypoint noise, refurbishment), the paired comparisons and every run, filtered and
// sorted, settings kept. The cells (mean, std, n seeds, 95 % CI) and the comparisons come from
// GET /api/results, computed by lbw.tables as the CLI's tables are; the seed filter asks the API
// again (exclude_seed), the other filters only hide cells.
import { api } from "./api.js";
import { getMeta } from "./app.js";
import { downloadCsv, downloadJson, exportName } from "./export.js";
import {
  h, clear, store, distinct, fmt1, fmtCI, fmtDiff, excludesZero, pct, fmtBudget, fmtBeta, fmtTime, emptyState,
  errorBox, latestFetcher,
} from "./util.js";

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
/** The reference rows: benched without a model, no budget, seed or beta. */
export const REFERENCES = ["expert", "oracle"];
const REFERENCE_NAMES = { expert: "Expert (reference)", oracle: "Oracle (reference)" };
const CELL_DIMENSIONS = ["variant", "budget", "suite", "refurbish", "wp_noise"];

export function loadSettings() {
  return { ...DEFAULTS, ...store.get("results", {}) };
}

/** Suites in the order the server gives (meta.suite_order: lbw.tables.SUITE_ORDER), others after. */
export function suiteOrder(suites, order) {
  return [...suites].sort((a, b) => {
    const ia = order.indexOf(a), ib = order.indexOf(b);
    return (ia < 0 ? 99 : ia) - (ib < 0 ? 99 : ib) || a.localeCompare(b);
  });
}

export function variantOrder(variants, known) {
  return [...variants].sort((a, b) => {
    const ia = known.indexOf(a), ib = known.indexOf(b);
    return (ia < 0 ? 99 : ia) - (ib < 0 ? 99 : ib) || String(a).localeCompare(String(b));
  });
}

/** Runs that pass the filters; the reference rows (no budget, seed, beta) by variant and suite only. */
export function filterRuns(runs, exclude) {
  return runs.filter((r) => DIMENSIONS.every(([dim]) => {
    const ex = exclude[dim];
    if (!ex || !ex.length) return true;
    if (REFERENCES.includes(r.variant) && !["variant", "suite"].includes(dim)) return true;
    return !ex.includes(key(r[dim]));
  }));
}

/** Cells (or a comparison's two cells) that pass the filters other than the seed (the API's part). */
export function cellShown(cell, exclude) {
  return CELL_DIMENSIONS.every((dim) => {
    const ex = exclude[dim];
    if (!ex || !ex.length) return true;
    if (REFERENCES.includes(cell.table) && !["variant", "suite"].includes(dim)) return true;
    return !ex.includes(key(cell[dim]));
  });
}

/** GET /api/results without the excluded training seeds: {cells, comparisons, runs}. */
export async function fetchResults(exclude = {}) {
  const seeds = (exclude.seed || []).map((k) => JSON.parse(k)).filter((s) => s !== null);
  const data = await api.get("/results", seeds.length ? { exclude_seed: seeds } : {});
  return { cells: data.cells, comparisons: data.comparisons || [], runs: data.cells.flatMap((c) => c.runs) };
}

export async function renderResults(root, { query }) {
  const settings = loadSettings();
  if (query.get("tab")) settings.tab = query.get("tab");
  const save = () => store.set("results", settings);
  root.append(h("h1", { text: "Results" }),
    h("p", { class: "sub" }, "Success % over training seeds: mean with its 95 % bootstrap CI over episodes and "
      + "seeds [lo, hi], ± the population std over seeds, n seeds. The runs of one seed count each episode once. "
      + "Below each table, the paper's comparisons as paired differences. Click a cell for its runs and episodes."));
  const body = h("div", { "aria-busy": "true" }, h("p", { class: "muted", text: "Loading results…" }));
  root.append(body);
  let meta, all, data;
  try {
    [meta, all] = await Promise.all([getMeta(), fetchResults()]);
    data = (settings.exclude.seed || []).length ? await fetchResults(settings.exclude) : all;
  } catch (err) {
    clear(body).append(errorBox(err), h("button", { class: "ghost", onclick: () => renderAgain(root, query) },
      "Retry"));
    body.removeAttribute("aria-busy");
    return null;
  }
  body.removeAttribute("aria-busy");
  clear(body);
  if (!all.runs.length) {
    body.append(emptyState("No results yet",
      h("p", {}, "Results appear here as benchmark jobs finish. "),
      h("a", { class: "btn", href: "#/launch" }, "Launch an ablation")));
    return null;
  }
  // runs: every run (the filter chips and the runs tab); data: the cells for the seeds kept
  const ctx = { meta, runs: all.runs, data, settings, save, selected: null };
  const controls = h("div", { class: "panel" });
  const view = h("div", { id: "results-view" });
  const detail = h("div", { id: "cell-detail", "aria-live": "polite" });
  body.append(controls, view, detail);
  const redraw = () => {
    save();
    drawControls(controls, ctx, redraw, refetch);
    drawView(view, detail, ctx, redraw);
  };
  const refetch = latestFetcher(view, async () => ((ctx.settings.exclude.seed || []).length
    ? fetchResults(ctx.settings.exclude) : all), (fresh) => {
    ctx.data = fresh;
    ctx.selected = null;
    redraw();
  });
  redraw();
  return null;
}

function renderAgain(root, query) {
  clear(root);
  renderResults(root, { query });
}

function drawControls(el, ctx, redraw, refetch) {
  const { runs, settings, meta } = ctx;
  clear(el);
  const tabs = h("div", { class: "tabs", role: "tablist", "aria-label": "Tables" },
    TABS.map(([id, label]) => h("button", {
      role: "tab", "aria-selected": String(settings.tab === id), "data-tab": id,
      onclick: () => { settings.tab = id; ctx.selected = null; redraw(); },
    }, label)));
  const filters = h("div", { class: "row", id: "filters" });
  for (const [dim, label] of DIMENSIONS) {
    const pool = ["variant", "suite"].includes(dim) ? runs : runs.filter((r) => !REFERENCES.includes(r.variant));
    let values = distinct(pool, dim);
    if (dim === "variant") values = variantOrder(values, [...meta.variants, ...REFERENCES]);
    if (dim === "suite") values = suiteOrder(values, meta.suite_order);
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
          if (dim === "seed") {
            ctx.save();
            refetch(); // the cells and comparisons of the seeds kept come from the API
          } else redraw();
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
    h("button", { class: "ghost", onclick: () => {
      const seeds = (settings.exclude.seed || []).length;
      settings.exclude = {};
      if (seeds) { ctx.save(); refetch(); } else redraw();
    } }, "Reset filters"),
    h("span", { class: "muted small" }, `${filterRuns(runs, settings.exclude).length} of ${runs.length} runs shown`),
    h("button", { class: "ghost", id: "results-csv", title: "What this tab shows, filters applied, as CSV",
      onclick: () => exportResults(ctx, "csv") }, "CSV"),
    h("button", { class: "ghost", id: "results-json", title: "What this tab shows, filters applied, as JSON",
      onclick: () => exportResults(ctx, "json") }, "JSON"));
  el.append(tabs, filters, toggles);
}

const CELL_COLUMNS = ["table", "variant", "budget", "suite", "refurbish", "wp_noise", "mean", "std", "n",
  ["ci95_lo", "ci95 low", (c) => c.ci95?.[0]], ["ci95_hi", "ci95 high", (c) => c.ci95?.[1]], "episodes"];

/** Download what the tab shows with the filters applied: the runs (raw values), or the cells of
 * a table (mean, std, n, CI over seeds; the JSON adds the table's paired comparisons). */
function exportResults(ctx, format) {
  const { settings } = ctx;
  const name = exportName(`results-${settings.tab}`);
  if (settings.tab === "runs") {
    const rows = filterRuns(ctx.runs, settings.exclude);
    const columns = RUN_COLUMNS.map(([k, label]) => [k, label, (r) => r[k]]);
    if (format === "csv") downloadCsv(rows, columns, `${name}.csv`);
    else downloadJson(rows, `${name}.json`);
    return;
  }
  const cells = ctx.data.cells.filter((c) => c.table === settings.tab && cellShown(c, settings.exclude));
  if (format === "csv") downloadCsv(cells, CELL_COLUMNS, `${name}.csv`);
  else {
    const strip = ({ runs, ...cell }) => ({ ...cell, runs: runs.map((r) => r.id) });
    downloadJson({ cells: cells.map(strip), comparisons: comparisonsOf(ctx.data, settings.exclude, settings.tab) },
      `${name}.json`);
  }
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
  const cells = ctx.data.cells.filter((c) => cellShown(c, ctx.settings.exclude));
  const table = tab === "table1" ? table1(cells, ctx, redraw, detail)
    : tab === "table2" ? table2(cells, ctx, redraw, detail) : table3(cells, ctx, redraw, detail);
  view.append(table, comparisonsTable(ctx, tab));
  if (ctx.selected) showCell(detail, ctx, ctx.selected);
}

// --- grouped tables ------------------------------------------------------------------------------

function byKey(cells, keyOf) {
  return new Map(cells.map((c) => [keyOf(c), c]));
}

function cellButton(cell, ctx, title, paper, detail, redraw) {
  const td = h("td", { class: "cell" });
  if (!cell || !cell.runs.length) {
    td.append(h("span", { class: "muted", title: "no runs", style: "display:block;padding:.45em" }, "–"),
      paper || "");
    return td;
  }
  const id = cell.runs.map((r) => r.id).join(",");
  const ci = cell.ci95;
  const spread = `${cell.n > 1 ? `± ${fmt1(cell.std)} · ` : ""}n=${cell.n}`;
  const content = ctx.settings.grouped
    ? [h("span", { class: "val" }, fmt1(cell.mean)),
      ci ? h("span", { class: "ci", title: `95 % CI ${fmt1(ci[0])} to ${fmt1(ci[1])}` }, ` ${fmtCI(ci)}`) : null,
      h("span", { class: "n" }, spread)]
    : [...cell.runs].sort((a, b) => (a.seed ?? -1) - (b.seed ?? -1)).map((r) => h("span", { class: "n run" },
      `${r.seed === null || r.seed === undefined ? "" : `s${r.seed}: `}${pct(r.success_rate)}`));
  td.append(h("button", {
    "aria-expanded": String(ctx.selected && ctx.selected.id === id),
    "aria-controls": "cell-detail",
    "aria-label": `${title}: ${fmt1(cell.mean)} percent${ci ? `, 95 % CI ${fmt1(ci[0])} to ${fmt1(ci[1])}` : ""}, `
      + `plus or minus ${fmt1(cell.std)} over ${cell.n} seed${cell.n === 1 ? "" : "s"}`,
    "data-mean": cell.mean, "data-std": cell.std, "data-n": cell.n, "data-runs": id,
    "data-ci-lo": ci ? ci[0] : null, "data-ci-hi": ci ? ci[1] : null,
    onclick: () => {
      ctx.selected = ctx.selected && ctx.selected.id === id ? null : { id, title, cell };
      redraw();
      if (ctx.selected) detail.scrollIntoView({ block: "nearest" });
    },
  }, content), paper || "");
  return td;
}

/** The paper's number under a cell, or a muted "paper —" whose title says why it has none. */
function paperNote(p, withStd = true, missing = "The paper reports no number for this cell.") {
  if (!p) return h("span", { class: "paper none", title: missing }, "paper —");
  return h("span", { class: "paper", title: "the paper's published number" },
    `paper ${p.mean}${withStd && p.std !== undefined ? ` ± ${p.std}` : ""}`);
}

/** What the paper's Table 1 covers, in words: "NC-R, NC-D and OB at 10, 30 and 60 min". */
function paperTable1Scope(meta) {
  const byBudget = Object.values(meta.paper.table1);
  const budgets = [...new Set(byBudget.flatMap((b) => Object.keys(b)))].map(Number).sort((a, b) => a - b);
  const suites = suiteOrder([...new Set(byBudget.flatMap((b) => Object.values(b).flatMap((c) => Object.keys(c))))],
    meta.suite_order).map((s) => meta.suite_names[s] || s);
  const and = (xs) => (xs.length > 1 ? `${xs.slice(0, -1).join(", ")} and ${xs.at(-1)}` : xs.join(""));
  return `${and(suites)} at ${and(budgets.map(String))} min`;
}

function sortRows(rows, sort, valueOf) {
  const dir = sort.dir === "desc" ? -1 : 1;
  return [...rows].sort((a, b) => {
    if (sort.key === "variant") return dir * (a.order - b.order);
    const va = valueOf(a, sort.key), vb = valueOf(b, sort.key);
    if (va === null || va === undefined) return 1;
    if (vb === null || vb === undefined) return -1;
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

/** The expert and oracle rows of a table: one cell per column (``columns`` repeats the suites). */
function referenceRows(cells, columns, ctx, detail, redraw, name) {
  return REFERENCES.map((ref) => {
    const mine = byKey(cells.filter((c) => c.table === ref), (c) => c.suite);
    if (!columns.some((s) => mine.has(s))) return null;
    return h("tr", { class: `reference ${ref}`, "data-variant": ref },
      h("th", { scope: "row", class: "rowhead", title: ref === "oracle"
        ? "true-route waypoints at the expert's speeds through the learned agent's controller"
        : "the privileged autopilot" }, REFERENCE_NAMES[ref]),
      columns.map((s) => cellButton(mine.get(s), ctx, `${REFERENCE_NAMES[ref]}, ${name(s)}`,
        ctx.settings.paper ? paperNote(null, true, `The paper has no ${REFERENCE_NAMES[ref]} row.`) : null,
        detail, redraw)));
  });
}

function table1(cells, ctx, redraw, detail) {
  const { meta, settings } = ctx;
  const t1 = cells.filter((c) => c.table === "table1");
  const refs = cells.filter((c) => REFERENCES.includes(c.table) && !meta.table2_suites.includes(c.suite));
  if (!t1.length) return emptyState("No Table 1 runs match", h("p", {}, "Change the filters or launch an ablation."));
  const budgets = distinct(t1, "budget").filter((b) => b !== null).sort((a, b) => b - a);
  const suites = suiteOrder([...new Set([...distinct(t1, "suite"), ...distinct(refs, "suite")])], meta.suite_order);
  const groups = byKey(t1, (c) => `${c.variant}|${c.budget}|${c.suite}`);
  const variants = variantOrder(distinct(t1, "variant"), meta.variants);
  const rows = variants.map((v, order) => ({ variant: v, order }));
  const valueOf = (row, k) => {
    const [b, s] = k.split("|");
    return groups.get(`${row.variant}|${b}|${s}`)?.mean ?? null;
  };
  const name = (s) => meta.suite_names[s] || s;
  const missing = `The paper has no number for this cell: its Table 1 has ${paperTable1Scope(meta)}.`;
  const table = h("table", { id: "table1", "aria-label": "Table 1: success % on Town02 by variant and data budget" },
    h("caption", { class: "sr-only", text: "Table 1, success percent, mean with 95 % CI over episodes and seeds" }),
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
          const p = (meta.paper.table1[variant] || {})[String(b)]?.[s];
          return cellButton(groups.get(`${variant}|${b}|${s}`), ctx,
            `${meta.variant_names[variant] || variant}, ${fmtBudget(b)}, ${name(s)}`,
            settings.paper ? paperNote(p, true, missing) : null, detail, redraw);
        })))),
      referenceRows(refs, budgets.flatMap(() => suites), ctx, detail, redraw, name)));
  return h("div", { class: "table-wrap" }, table);
}

function table2(cells, ctx, redraw, detail) {
  const { meta, settings } = ctx;
  const t2 = cells.filter((c) => c.table === "table2");
  const refs = cells.filter((c) => REFERENCES.includes(c.table) && meta.table2_suites.includes(c.suite));
  if (!t2.length) {
    return emptyState("No Table 2 runs match",
      h("p", {}, "Table 2 needs the Town03 suites (t3-nc-regular, t3-nc-dense, t3-ob), e.g. the paper preset."));
  }
  const suites = suiteOrder(distinct(t2, "suite"), meta.suite_order);
  const groups = byKey(t2, (c) => `${c.variant}|${c.suite}`);
  const rows = variantOrder(distinct(t2, "variant"), meta.variants).map((variant, order) => ({ variant, order }));
  const valueOf = (row, k) => groups.get(`${row.variant}|${k.split("|")[1]}`)?.mean ?? null;
  const name = (s) => meta.suite_names[s] || s;
  const table = h("table", { id: "table2", "aria-label": "Table 2: success % on Town03 after adaptation" },
    h("thead", {}, h("tr", {}, h("th", { scope: "col", class: "rowhead" }, sortButton("Variant", "variant", ctx, redraw)),
      suites.map((s) => h("th", { scope: "col", title: s }, sortButton(`${name(s)} (Town03)`, `t3|${s}`, ctx, redraw))))),
    h("tbody", {},
      sortRows(rows, settings.sort, valueOf).map(({ variant }) => h("tr", { "data-variant": variant },
        h("th", { scope: "row", class: "rowhead" }, meta.variant_names[variant] || variant),
        suites.map((s) => cellButton(groups.get(`${variant}|${s}`), ctx, `${variant}, ${name(s)} Town03`,
          settings.paper ? paperNote((meta.paper.table2[variant] || {})[s], false,
            "The paper's Table 2 has no number for this cell.") : null, detail, redraw)))),
      referenceRows(refs, suites, ctx, detail, redraw, name)));
  return h("div", { class: "table-wrap" }, table);
}

const rowKey = (c) => `${c.variant}|${c.budget}|${c.wp_noise}|${c.refurbish}`;

/** A Table 3 row (or a comparison's cell) in words. */
function rowLabel(c, meta) {
  return `${meta.variant_names[c.variant] || c.variant}, ${fmtBudget(c.budget)}, noise ${c.wp_noise} m, `
    + `${c.refurbish === null ? "no refurbishment" : `refurbish β = ${c.refurbish}`}`;
}

function table3(cells, ctx, redraw, detail) {
  const { meta, settings } = ctx;
  const t3 = cells.filter((c) => c.table === "table3");
  if (!t3.length) {
    return emptyState("No Table 3 runs match",
      h("p", {}, "Table 3 compares waypoint noise with and without refurbishment (the paper preset's noise study)."));
  }
  const suites = suiteOrder(distinct(t3, "suite"), meta.suite_order);
  const groups = byKey(t3, (c) => `${rowKey(c)}|${c.suite}`);
  const rows = [...byKey(t3, rowKey).values()]
    .sort((a, b) => a.variant.localeCompare(b.variant) || a.budget - b.budget || a.wp_noise - b.wp_noise
      || (a.refurbish ?? -1) - (b.refurbish ?? -1));
  const name = (s) => meta.suite_names[s] || s;
  const table = h("table", { id: "table3", "aria-label": "Table 3: waypoint noise and refurbishment" },
    h("thead", {}, h("tr", {}, h("th", { scope: "col", class: "rowhead" }, "Row"),
      suites.map((s) => h("th", { scope: "col", title: s }, name(s))))),
    h("tbody", {}, rows.map((r) => h("tr", {}, h("th", { scope: "row", class: "rowhead" }, rowLabel(r, meta)),
      suites.map((s) => cellButton(groups.get(`${rowKey(r)}|${s}`), ctx, `${rowLabel(r, meta)}, ${name(s)}`,
        settings.paper ? paperNote(paperTable3(meta, r, s), true, paperTable3Missing(meta)) : null, detail, redraw))))));
  return h("div", { class: "table-wrap" }, table);
}

/** The paper's Table 3 number of a row's suite: its study is one variant at one budget, a row
 * with noise and one refurbished. */
function paperTable3(meta, row, suite) {
  const study = meta.paper.table3;
  if (row.variant !== study.variant || row.budget !== study.budget || !row.wp_noise) return null;
  return (study.rows[row.refurbish === null ? "noisy" : "refurbished"] || {})[suite] || null;
}

function paperTable3Missing(meta) {
  const study = meta.paper.table3;
  const variant = meta.variant_names[study.variant] || study.variant;
  return `The paper's Table 3 has ${variant} at ${study.budget} min with waypoint noise, with and without `
    + "refurbishment, on NC-R, NC-D, OB and the Town03 suites only.";
}

// --- paired comparisons --------------------------------------------------------------------------

/** The comparisons of a tab's table whose two cells pass the filters. */
export function comparisonsOf(data, exclude, table) {
  return data.comparisons.filter((c) => c.a_cell.table === table && cellShown(c.a_cell, exclude)
    && cellShown(c.b_cell, exclude));
}

/** A comparison's budget: one, or A's vs B's in a data-efficiency pair (LbW on less data vs Ego on the most). */
const budgetOf = (c) => (c.budget_b === c.budget ? fmtBudget(c.budget)
  : `${fmtBudget(c.budget)} vs ${fmtBudget(c.budget_b)}`);

function comparisonsTable(ctx, tab) {
  const { meta } = ctx;
  const rows = comparisonsOf(ctx.data, ctx.settings.exclude, tab);
  // a refurbished row vs the same row without: both named in full; otherwise by their variants
  const detailed = (c) => c.a_cell.refurbish !== null || c.a_cell.table === "table3";
  const side = (c, cell) => (detailed(c) ? rowLabel(cell, meta) : meta.variant_names[cell.variant] || cell.variant);
  const section = h("section", { class: "comparisons", "aria-labelledby": "comparisons-title" },
    h("h2", { id: "comparisons-title" }, "Paired comparisons"),
    h("p", { class: "muted small" }, "A − B in percentage points over the episodes both cells ran (the same routes "
      + "and traffic seeds), with the 95 % bootstrap CI: each draw resamples the episodes once for both and each "
      + "side's seeds on their own. ", h("strong", {}, "Bold"), " rows: the CI excludes 0."));
  if (!rows.length) {
    section.append(h("p", { class: "muted" }, "No comparison here: it needs an LbW variant and Ego (or late and early "
      + "fusion, or a row with and without refurbishment) with per-episode outcomes on shared episodes."));
    return section;
  }
  section.append(h("div", { class: "table-wrap" }, h("table", { class: "list", id: "comparisons" },
    h("thead", {}, h("tr", {}, ["A", "B", "Budget", "Suite", "A − B [95 % CI]", "Episodes", "CI excludes 0"]
      .map((c, i) => h("th", { scope: "col", class: i >= 4 ? "num" : "" }, c)))),
    h("tbody", {}, rows.map((c) => {
      const sure = excludesZero(c.ci95);
      return h("tr", { class: sure ? "excludes-zero" : "", "data-a": c.a, "data-b": c.b, "data-suite": c.suite,
        "data-diff": c.diff, "data-excludes-zero": String(sure) },
      h("td", {}, side(c, c.a_cell)), h("td", {}, side(c, c.b_cell)), h("td", {}, budgetOf(c)),
      h("td", { title: c.suite }, meta.suite_names[c.suite] || c.suite),
      h("td", { class: "num" }, fmtDiff(c.diff, c.ci95)), h("td", { class: "num" }, c.episodes),
      h("td", { class: "num" }, sure ? (c.ci95[0] > 0 ? "yes, A better" : "yes, B better") : "no"));
    })))));
  return section;
}

// --- the runs behind one cell ------------------------------------------------------------------

function showCell(detail, ctx, sel) {
  const { cell } = sel;
  const runs = [...cell.runs].sort((a, b) => (a.seed ?? -1) - (b.seed ?? -1));
  const ids = runs.map((r) => r.id).join(",");
  const ci = cell.ci95 ? `, 95 % CI [${fmt1(cell.ci95[0])}, ${fmt1(cell.ci95[1])}]` : " (no CI: no per-episode outcomes)";
  detail.append(h("section", { class: "panel", "aria-label": "Runs of the selected cell" },
    h("div", { class: "row", style: "justify-content:space-between;align-items:baseline" },
      h("h2", { style: "margin:0" }, sel.title),
      h("a", { class: "btn", href: `#/episodes?results=${ids}`, id: "cell-episodes" }, "Episodes of this cell")),
    h("p", { class: "muted" }, `${fmt1(cell.mean)} success %${ci} · ± ${fmt1(cell.std)} over n = ${cell.n} `
      + `seed${cell.n === 1 ? "" : "s"} · ${cell.episodes} distinct episodes`
      + `${runs.length > cell.n ? ` · ${runs.length} runs: the runs of one seed count each episode once` : ""}`),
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

