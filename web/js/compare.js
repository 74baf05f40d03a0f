// Compare models (#/compare?models=1,2,3, picked with the Models page's checkboxes): their training
// loss and per-epoch validation L1 overlaid (one colour per model), their configs as a diff (only
// the fields that differ; nested config as dotted keys) and their success per suite from their
// bench results, with the plain difference where they share a suite. The paired difference with
// its CI is computed by the API for results cells (variant against variant over seeds), not for
// two single models: the note under the table points there.
import { api } from "./api.js";
import { getMeta } from "./app.js";
import { PALETTE, curveFigure, epochPoints, lossPoints } from "./curves.js";
import { benchLinks, dataLink, modelTitle } from "./models.js";
import { h, clear, appendAll, flatten, fmtDiff, fmtValue, pct, emptyState, errorBox, loadInto } from "./util.js";

const ABSENT = Symbol("absent");

/** The fields two or more configs disagree on: [{key, values: [per model]}], nested as dotted keys. */
export function configDiff(models) {
  const flat = models.map((m) => ({
    ...flatten({ data: m.dataset?.key ?? null }),
    ...flatten(m.config || {}, "config"),
    ...flatten(m.network || {}, "network"),
  }));
  const keys = [...new Set(flat.flatMap((f) => Object.keys(f)))];
  const same = (a, b) => (a === ABSENT || b === ABSENT ? a === b : JSON.stringify(a) === JSON.stringify(b));
  const rows = keys.map((key) => ({ key, values: flat.map((f) => (key in f ? f[key] : ABSENT)) }));
  return { fields: keys.length, differ: rows.filter((r) => r.values.some((v) => !same(v, r.values[0]))) };
}

/** Each model's bench per suite and town: the one with the most episodes (the latest of equals). */
export function successBySuite(models) {
  const keys = new Map();
  const per = models.map((m) => {
    const best = new Map();
    for (const b of m.benches || []) {
      const k = `${b.suite}|${b.town ?? ""}`;
      keys.set(k, { suite: b.suite, town: b.town });
      const had = best.get(k);
      if (!had || b.episodes > had.episodes || (b.episodes === had.episodes && b.id > had.id)) best.set(k, b);
    }
    return best;
  });
  return { keys: [...keys.entries()], per };
}

export async function renderCompare(root, { query }) {
  const ids = [...new Set((query.get("models") || "").split(",").map(Number).filter((n) => Number.isInteger(n) && n > 0))];
  root.append(h("p", {}, h("a", { href: `#/models?pick=${ids.join(",")}` }, "← Models")), h("h1", { text: "Compare models" }));
  if (ids.length < 2) {
    root.append(emptyState("Pick two or more models", h("p", {}, "Tick them in the Models table, then “Compare”."),
      h("a", { class: "btn", href: "#/models" }, "Models")));
    return null;
  }
  const body = h("div", { "aria-busy": "true" }, h("p", { class: "muted", text: "Loading models…" }));
  root.append(body);
  const loaded = await loadInto(body, () => Promise.all([getMeta(), Promise.all(ids.map((id) => api.get(`/models/${id}`)))]));
  if (!loaded) return null;
  const [meta, models] = loaded;
  const color = (i) => PALETTE[i % PALETTE.length];
  const name = (m) => `#${m.id} ${modelTitle(m, meta)}`;
  body.append(h("section", { class: "panel", "aria-label": "The models compared" },
    h("ul", { class: "compared", id: "compare-models" }, models.map((m, i) => h("li", { "data-model": m.id },
      h("i", { class: "swatch", style: `background:${color(i)}` }), h("a", { href: `#/model/${m.id}` }, name(m)),
      h("span", { class: "muted small" }, " · data ", dataLink(m.dataset)),
      m.meta_error ? h("span", { class: "warn-text small" }, ` · meta.json: ${m.meta_error}`) : null)))));

  // --- curves, overlaid
  const loss = models.map((m, i) => ({ name: name(m), key: m.id, color: color(i),
    points: lossPoints(m.loss_curve, m.loss_curve_every) }));
  const val = models.map((m, i) => {
    const points = epochPoints(m.history, "val_l1");
    return { name: `${name(m)}${points.length ? "" : " (no validation)"}`, key: m.id, color: color(i), points };
  });
  const every = [...new Set(models.map((m) => m.loss_curve_every || 10))];
  body.append(h("h2", {}, "Training curves"), h("div", { class: "plots curves" },
    curveFigure({ id: "compare-loss", title: "Training loss",
      subtitle: every.length === 1 ? `mean of every ${every[0]} steps` : "mean per curve point", xLabel: "optimizer step",
      yLabel: "L1 loss [m]", series: loss }),
    curveFigure({ id: "compare-val", title: "Validation L1 per epoch", subtitle: "held-out Town01 drive", xLabel: "epoch",
      yLabel: "L1 [m]", xMin: 0, series: val })));

  // --- the config fields that differ
  const diff = configDiff(models);
  appendAll(body, h("h2", {}, "Config differences"),
    h("p", { class: "muted small", id: "compare-diff-note" }, diff.differ.length
      ? `${diff.differ.length} of ${diff.fields} fields differ (training config, network and data; nested fields as dotted keys).`
      : `All ${diff.fields} fields are the same.`),
    diff.differ.length ? h("div", { class: "table-wrap" }, h("table", { class: "list diff", id: "compare-diff" },
      h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "Field"),
        models.map((m, i) => h("th", { scope: "col" }, h("i", { class: "swatch", style: `background:${color(i)}` }), `#${m.id}`)))),
      h("tbody", {}, diff.differ.map((r) => h("tr", { "data-key": r.key }, h("th", { scope: "row", class: "rowhead mono" }, r.key),
        r.values.map((v) => h("td", { class: v === ABSENT ? "mono muted" : "mono" }, v === ABSENT ? "–" : fmtValue(v)))))))) : null);

  // --- success per suite from the benches
  const { keys, per } = successBySuite(models);
  const first = models[0];
  body.append(h("h2", {}, "Success per suite"));
  if (!keys.length) {
    body.append(h("p", { class: "muted" }, "None of these models has a bench result yet."));
  } else {
    body.append(h("div", { class: "table-wrap" }, h("table", { class: "list", id: "compare-success" },
      h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "Suite"), h("th", { scope: "col" }, "Town"),
        models.map((m, i) => h("th", { scope: "col", class: "num" }, h("i", { class: "swatch", style: `background:${color(i)}` }),
          `#${m.id} success %`)),
        models.slice(1).map((m) => h("th", { scope: "col", class: "num" }, `#${m.id} − #${first.id} [pp]`)))),
      h("tbody", {}, keys.map(([k, { suite, town }]) => {
        const runs = per.map((p) => p.get(k));
        return h("tr", { "data-suite": suite },
          h("td", { title: suite }, `${meta.suite_names[suite] ? `${meta.suite_names[suite]} ` : ""}(${suite})`),
          h("td", {}, town || "–"),
          runs.map((b) => h("td", { class: "num", "data-success": b ? b.success_rate : null }, b
            ? [pct(b.success_rate), h("span", { class: "n" }, `${b.episodes} episodes · `, benchLinks(b))] : "–")),
          runs.slice(1).map((b) => {
            const a = runs[0];
            const both = a && b && a.success_rate !== null && b.success_rate !== null;
            const d = both ? 100 * (b.success_rate - a.success_rate) : null;
            const td = h("td", { class: "num diffcell", "data-diff": d }, both ? fmtDiff(d) : "–");
            if (both) pairedInto(td, b, a);
            return td;
          }));
      })))),
    h("p", { class: "muted small", id: "compare-paired-note" }, "Differences in percentage points of each model's own "
      + "bench (its largest run per suite), then [the 95 % CI] of the paired difference over the episodes both ran "
      + "(GET /api/results/{a}/paired/{b}; one training seed each, so the CI covers the episodes, not the seeds: for "
      + "a variant against another over their seeds see the ",
    h("a", { href: "#/results?tab=table1" }, "Results table's paired comparisons"), ")."));
  }
  return null;
}

/** Fill ``td`` with run ``b`` minus run ``a`` paired over their shared episodes, with its CI. */
async function pairedInto(td, b, a) {
  try {
    const p = await api.get(`/results/${b.id}/paired/${a.id}`);
    if (p.diff === null) return;
    td.dataset.diff = p.diff;
    td.dataset.ci = p.ci95 ? p.ci95.join(",") : "";
    td.title = `paired over the ${p.episodes} episodes both ran`;
    clear(td).append(h(p.excludes_zero ? "strong" : "span", {}, fmtDiff(p.diff)),
      p.ci95 ? h("span", { class: "n" }, `[${fmtDiff(p.ci95[0])}, ${fmtDiff(p.ci95[1])}]`) : "");
  } catch {
    // the plain difference stays
  }
}
