// Models: every trained model (GET /api/models), filtered (variant, budget, seed, data, ablation
// by the API; beta and noise here), sorted, paged, exported as CSV or JSON; a checkbox per row
// picks models to compare. The filters, sort, page and picks are in the hash query, so a link
// shows the same table. One model's page (GET /api/models/{id}): its training curves, config and
// network, validation per command, its data and the bench results that drove it.
import { api } from "./api.js";
import { getMeta, setQuery } from "./app.js";
import { trainingFigures } from "./curves.js";
import { downloadCsv, downloadJson, exportName } from "./export.js";
import {
  h, clear, appendAll, distinct, pct, fmtBudget, fmtBeta, fmtNum, fmtTime, fmtValue, flatten, sortBy, emptyState, errorBox,
  latestFetcher, loadInto,
} from "./util.js";

export const PAGE = 50;
const API_FILTERS = [["variant", "Variant"], ["budget", "Budget"], ["seed", "Seed"], ["dataset", "Data"],
  ["ablation", "Ablation"]];
const LOCAL_FILTERS = [["refurbish", "Beta (refurbish)"], ["wp_noise", "Noise [m]"]];
const none = (v) => v === null || v === undefined;
const fmtSeconds = (s) => (none(s) ? "–" : s < 100 ? `${Number(s).toFixed(1)} s` : `${(s / 60).toFixed(1)} min`);

/** [key, label, shown(row), sort value(row), numeric] of the table; the CSV has the raw values. */
const COLUMNS = [
  ["id", "ID", (m) => h("a", { href: `#/model/${m.id}` }, `#${m.id}`), (m) => m.id, true],
  ["variant", "Variant", (m, meta) => meta.variant_names[m.variant] || m.variant || "–", (m) => m.variant],
  ["budget", "Budget", (m) => fmtBudget(m.budget), (m) => m.budget, true],
  ["seed", "Seed", (m) => m.seed ?? "–", (m) => m.seed, true],
  ["refurbish", "Beta", (m) => fmtBeta(m.refurbish), (m) => m.refurbish, true],
  ["wp_noise", "Noise [m]", (m) => m.wp_noise ?? "–", (m) => m.wp_noise, true],
  ["train_samples", "Samples", (m) => m.train_samples ?? "–", (m) => m.train_samples, true],
  ["epochs", "Epochs", (m) => m.epochs ?? "–", (m) => m.epochs, true],
  ["wall_s", "Wall", (m) => fmtSeconds(m.wall_s), (m) => m.wall_s, true],
  ["val_l1", "Val L1 [m]", (m) => fmtNum(m.val_l1, 3), (m) => m.val_l1, true],
  ["val_ade", "ADE [m]", (m) => fmtNum(m.val_ade, 2), (m) => m.val_ade, true],
  ["val_fde", "FDE [m]", (m) => fmtNum(m.val_fde, 2), (m) => m.val_fde, true],
  ["dataset", "Data", (m) => dataLink(m.dataset), (m) => m.dataset?.id ?? null],
];

/** What a CSV of the models holds: the table's columns and the keys that name things. */
export const MODEL_CSV = [
  "id", "key", "variant", "budget", "seed", "town", "refurbish", "wp_noise", "fine_tuned", "init_key",
  ["dataset_id", "Data id", (m) => m.dataset?.id], ["dataset_key", "Data key", (m) => m.dataset?.key],
  ["val_dataset_key", "Validation data key", (m) => m.val_dataset?.key],
  "train_samples", "samples_requested", "samples_trained", "epochs", "samples_per_s", "wall_s", "parameters",
  "val_l1", "val_ade", "val_fde", ["ablations", "Ablations", (m) => (m.ablations || []).join(" ")], "created_at",
];

export function dataLink(ref) {
  if (!ref) return "–";
  const what = [ref.town, ref.minutes === null || ref.minutes === undefined ? null : fmtBudget(ref.minutes)]
    .filter(Boolean).join(" · ") || ref.key;
  return ref.id === null || ref.id === undefined
    ? h("span", { class: "mono small", title: `no dataset row has the key ${ref.key}` }, what)
    : h("a", { href: `#/dataset/${ref.id}`, title: ref.key }, `#${ref.id} ${what}`);
}

/** Every row of a list route ({data, count}), a thousand per request. */
export async function fetchAll(path, params = {}) {
  const first = await api.get(path, { ...params, limit: 1000, offset: 0 });
  const data = [...first.data];
  while (data.length < first.count) {
    const next = await api.get(path, { ...params, limit: 1000, offset: data.length });
    if (!next.data.length) break;
    data.push(...next.data);
  }
  return { data, count: first.count };
}

export function modelTitle(m, meta) {
  const parts = [meta.variant_names[m.variant] || m.variant || "model"];
  if (!none(m.budget)) parts.push(fmtBudget(m.budget));
  if (!none(m.seed)) parts.push(`seed ${m.seed}`);
  if (!none(m.refurbish)) parts.push(`β ${fmtBeta(m.refurbish)}`);
  if (m.wp_noise) parts.push(`noise ${m.wp_noise} m`);
  if (m.fine_tuned) parts.push("fine-tuned");
  return parts.join(" · ");
}

/** The value of a local filter in the hash ("none" for null) matches the row's. */
const matches = (v, want) => want === "" || (want === "none" ? none(v) : !none(v) && String(+v) === String(+want));

export async function renderModels(root, { query }) {
  const state = {
    ...Object.fromEntries([...API_FILTERS, ...LOCAL_FILTERS].map(([k]) => [k, query.get(k) || ""])),
    sort: query.get("sort") || "id", dir: query.get("dir") || "asc", page: Number(query.get("page") || 0),
    pick: new Set((query.get("pick") || "").split(",").map(Number).filter((n) => Number.isInteger(n) && n > 0)),
  };
  const filters = () => Object.fromEntries([...API_FILTERS, ...LOCAL_FILTERS].map(([k]) => [k, state[k]]));
  const sync = () => setQuery({ ...filters(), sort: state.sort === "id" ? "" : state.sort,
    dir: state.dir === "asc" ? "" : state.dir, page: state.page || "", pick: [...state.pick].join(",") });
  root.append(h("h1", { text: "Models" }),
    h("p", { class: "sub" }, "Every trained model: its data budget, seed, refurbishment and noise, size, training time "
      + "and validation error (L1, ADE, FDE on the held-out Town01 drive). Tick two or more to compare them."));
  const body = h("div", { "aria-busy": "true" }, h("p", { class: "muted", text: "Loading models…" }));
  root.append(body);
  const loaded = await loadInto(body, () => Promise.all([getMeta(), fetchAll("/models")]));
  if (!loaded) return null;
  const [meta, all] = loaded;
  if (!all.count) {
    body.append(emptyState("No models yet", h("p", {}, "Models appear here as training steps finish. "),
      h("a", { class: "btn", href: "#/launch" }, "Launch an ablation")));
    return null;
  }
  const controls = h("div", { class: "panel", role: "search", "aria-label": "Model filters" });
  const view = h("div", { id: "models-view", "aria-live": "polite" });
  body.append(controls, view);
  let shown = all.data;
  const refetch = latestFetcher(view, async () => {
    const params = Object.fromEntries(API_FILTERS.map(([k]) => [k, state[k]]).filter(([, v]) => v !== ""));
    return Object.keys(params).length ? (await fetchAll("/models", params)).data : all.data;
  }, (rows) => {
    shown = rows.filter((m) => LOCAL_FILTERS.every(([k]) => matches(m[k], state[k])));
    drawTable();
  });

  function drawControls() {
    clear(controls);
    const values = {
      variant: distinct(all.data, "variant").filter((v) => !none(v)), budget: distinct(all.data, "budget").filter((v) => !none(v)),
      seed: distinct(all.data, "seed").filter((v) => !none(v)),
      dataset: [...new Map(all.data.filter((m) => m.dataset?.key).map((m) => [m.dataset.key, m.dataset])).values()],
      ablation: [...new Set(all.data.flatMap((m) => m.ablations || []))].sort((a, b) => a - b),
      refurbish: distinct(all.data, "refurbish"), wp_noise: distinct(all.data, "wp_noise").filter((v) => !none(v)),
    };
    const label = {
      variant: (v) => meta.variant_names[v] || v, budget: fmtBudget, seed: String, ablation: (a) => `#${a}`,
      dataset: (d) => `${d.id ? `#${d.id} ` : ""}${[d.town, none(d.minutes) ? null : fmtBudget(d.minutes)].filter(Boolean).join(" ")}`,
      refurbish: fmtBeta, wp_noise: (v) => `${v} m`,
    };
    const select = ([k, text]) => {
      const opts = values[k].map((v) => {
        const value = k === "dataset" ? v.key : v === null ? "none" : String(v);
        return h("option", { value, selected: value === state[k] ? "" : null }, label[k](v));
      });
      if (state[k] && !opts.some((o) => o.value === state[k])) opts.push(h("option", { value: state[k], selected: "" }, state[k]));
      return h("label", { class: "field" }, h("span", { text }),
        h("select", { id: `models-${k}`, "data-filter": k, onchange: (e) => {
          state[k] = e.target.value;
          state.page = 0;
          sync();
          refetch();
        } }, h("option", { value: "" }, "any"), opts));
    };
    controls.append(
      h("div", { class: "row filters", id: "models-filters" }, [...API_FILTERS, ...LOCAL_FILTERS].map(select),
        h("div", { class: "field" }, h("span", { "aria-hidden": "true" }, "\u00a0"),
          h("button", { class: "ghost", id: "models-clear", onclick: () => {
            for (const [k] of [...API_FILTERS, ...LOCAL_FILTERS]) state[k] = "";
            state.page = 0;
            sync();
            drawControls();
            refetch();
          } }, "Clear filters"))));
  }

  function drawTable() {
    clear(view);
    const col = COLUMNS.find(([k]) => k === state.sort) || COLUMNS[0];
    const sorted = sortBy(shown, col[3], state.dir);
    const pages = Math.max(1, Math.ceil(sorted.length / PAGE));
    state.page = Math.min(state.page, pages - 1);
    const rows = sorted.slice(state.page * PAGE, (state.page + 1) * PAGE);
    const picked = [...state.pick];
    const name = exportName("models", filters());
    const toolbar = h("div", { class: "toolbar" },
      h("strong", { id: "models-count" }, `${shown.length} of ${all.count} model${all.count === 1 ? "" : "s"}`),
      pages > 1 ? h("span", { class: "pager", "aria-label": "Pages" },
        h("button", { class: "ghost", disabled: state.page === 0 ? "" : null, onclick: () => { state.page -= 1; sync(); drawTable(); } },
          "Previous"),
        h("span", { id: "models-page" }, `page ${state.page + 1} of ${pages}`),
        h("button", { class: "ghost", disabled: state.page >= pages - 1 ? "" : null,
          onclick: () => { state.page += 1; sync(); drawTable(); } }, "Next")) : null,
      h("span", { class: "spacer" }),
      h("span", { class: "muted small", id: "models-picked" }, picked.length ? `${picked.length} picked` : "none picked"),
      picked.length ? h("button", { class: "ghost", onclick: () => { state.pick.clear(); sync(); drawTable(); } }, "Unpick") : null,
      h("a", { class: `btn${picked.length >= 2 ? "" : " disabled"}`, id: "models-compare",
        href: picked.length >= 2 ? `#/compare?models=${picked.join(",")}` : null,
        "aria-disabled": picked.length >= 2 ? null : "true",
        title: picked.length >= 2 ? null : "tick two or more models" }, "Compare"),
      h("button", { class: "ghost", id: "models-csv", title: "the filtered rows, every page",
        onclick: () => downloadCsv(sorted, MODEL_CSV, `${name}.csv`) }, "CSV"),
      h("button", { class: "ghost", id: "models-json", title: "the filtered rows as the API gives them",
        onclick: () => downloadJson(sorted, `${name}.json`) }, "JSON"));
    view.append(toolbar);
    if (!shown.length) {
      view.append(emptyState("No models match", h("p", {}, "Change or clear the filters.")));
      return;
    }
    view.append(h("div", { class: "table-wrap" }, h("table", { class: "list", id: "models-table", "aria-label": "Models" },
      h("thead", {}, h("tr", {}, h("th", { scope: "col", class: "pick" }, h("span", { class: "sr-only" }, "Compare")),
        COLUMNS.map(([k, label, , , num]) => h("th", { scope: "col", class: num ? "num" : "" }, h("button", {
          class: "sort", "data-sort": k, "data-dir": state.sort === k ? state.dir : "",
          onclick: () => {
            state.dir = state.sort === k && state.dir === "asc" ? "desc" : "asc";
            state.sort = k;
            state.page = 0;
            sync();
            drawTable();
          },
        }, label))))),
      h("tbody", {}, rows.map((m) => h("tr", { "data-model": m.id, class: state.pick.has(m.id) ? "selected" : "" },
        h("td", { class: "pick" }, h("input", { type: "checkbox", checked: state.pick.has(m.id), "data-pick": m.id,
          "aria-label": `Compare model ${m.id}: ${modelTitle(m, meta)}`, onchange: (e) => {
            if (e.target.checked) state.pick.add(m.id); else state.pick.delete(m.id);
            sync();
            drawTable();
          } })),
        COLUMNS.map(([k, , show, , num]) => h("td", { class: num ? "num" : "", "data-col": k }, show(m, meta)))))))));
  }

  drawControls();
  await refetch();
  return null;
}

// --- one model ---------------------------------------------------------------------------------

/** A definition list of an object's fields, nested ones as dotted keys. */
export function kvList(obj, id) {
  const flat = flatten(obj || {});
  const keys = Object.keys(flat);
  if (!keys.length) return h("p", { class: "muted" }, "–");
  return h("dl", { class: "kv", id }, keys.map((k) => [h("dt", { class: "mono" }, k),
    h("dd", { class: "mono", "data-key": k }, fmtValue(flat[k]))]));
}

export function metaWarning(error, what) {
  return error ? h("div", { class: "alert warn", role: "alert", id: "meta-error" },
    h("strong", {}, `${what}: `), error, ". The page shows what the database has.") : null;
}

/** The results table a bench row is in, and its episodes. */
export function benchLinks(b) {
  const tab = ["table1", "table2", "table3"].includes(b.table) ? b.table : "table1";
  return [h("a", { href: `#/episodes?results=${b.id}`, "data-bench": b.id }, "episodes"), " · ",
    h("a", { href: `#/results?tab=${tab}`, title: "the results table with this run's cell" }, b.table || "results")];
}

export async function renderModel(root, { args }) {
  const id = Number(args[0]);
  root.append(h("p", {}, h("a", { href: "#/models" }, "← Models")));
  let meta, m;
  try {
    if (!Number.isInteger(id) || id < 0) throw new Error("This link names no model (#/model/<id>).");
    [meta, m] = await Promise.all([getMeta(), api.get(`/models/${id}`)]);
  } catch (err) {
    root.append(errorBox(err));
    return null;
  }
  const v = m.validation || {};
  const src = m.train_samples_by_source || {};
  appendAll(root,
    h("div", { class: "row", style: "justify-content:space-between;align-items:baseline" },
      h("h1", { id: "model-title" }, `Model #${m.id}: ${modelTitle(m, meta)}`),
      h("a", { class: "btn ghost", href: `#/models?pick=${m.id}`, title: "pick another model to compare with" },
        "Compare with…")),
    metaWarning(m.meta_error, "meta.json"),
    h("div", { class: "split" },
      h("section", { class: "panel", "aria-label": "Summary" },
        h("dl", { class: "kv", id: "model-summary" },
          h("dt", {}, "key"), h("dd", { class: "mono" }, m.key),
          h("dt", {}, "variant"), h("dd", {}, meta.variant_names[m.variant] || m.variant || "–"),
          h("dt", {}, "budget"), h("dd", {}, fmtBudget(m.budget)),
          h("dt", {}, "seed"), h("dd", {}, m.seed ?? "–"),
          h("dt", {}, "town"), h("dd", {}, m.town || "–"),
          h("dt", {}, "refurbish β"), h("dd", {}, fmtBeta(m.refurbish)),
          h("dt", {}, "waypoint noise"), h("dd", {}, none(m.wp_noise) ? "–" : `${m.wp_noise} m`),
          h("dt", {}, "fine-tuned"), h("dd", { class: m.init_key ? "mono" : "" }, m.fine_tuned ? `from ${m.init_key || "?"}` : "no"),
          h("dt", {}, "data"), h("dd", { id: "model-dataset" }, dataLink(m.dataset)),
          h("dt", {}, "validation data"), h("dd", {}, dataLink(m.val_dataset)),
          h("dt", {}, "samples"), h("dd", {}, `${m.train_samples ?? "–"}${src.ego !== undefined ? ` (ego ${src.ego}, LbW ${src.lbw ?? 0})` : ""}`),
          h("dt", {}, "drawn"), h("dd", {}, `${m.samples_trained ?? "–"}${m.samples_requested ? ` of ${m.samples_requested} asked` : ""}`),
          h("dt", {}, "epochs · steps"), h("dd", {}, `${m.epochs ?? "–"} · ${m.steps ?? "–"}`),
          h("dt", {}, "speed"), h("dd", {}, none(m.samples_per_s) ? "–" : `${fmtNum(m.samples_per_s, 1)} samples/s on ${m.device || "?"}`),
          h("dt", {}, "wall"), h("dd", {}, fmtSeconds(m.wall_s)),
          h("dt", {}, "parameters"), h("dd", {}, m.parameters?.toLocaleString() ?? "–"),
          h("dt", {}, "ablations"), h("dd", {}, m.ablations.length
            ? m.ablations.map((a) => [h("a", { href: `#/jobs?ablation=${a}` }, `#${a}`), " "]) : "–"),
          h("dt", {}, "made"), h("dd", {}, fmtTime(m.created_at)),
          h("dt", {}, "code"), h("dd", { class: "mono small" }, m.code ? `${m.code.package || "?"} ${String(m.code.commit || "").slice(0, 10)}${m.code.dirty ? " (dirty)" : ""}` : "–"),
          h("dt", {}, "files"), h("dd", {}, m.meta_url ? h("a", { href: m.meta_url, download: "meta.json" }, "meta.json") : "–",
            m.checkpoint_url ? [" · ", h("a", { href: m.checkpoint_url, download: "model.pt" }, "model.pt")] : null))),
      h("section", { class: "panel", "aria-label": "Validation" },
        h("h2", { style: "margin-top:0" }, "Validation"),
        m.validation ? [
          h("p", { class: "small muted" }, `On ${v.samples ?? "?"} ego samples of the validation drive.`),
          h("table", { class: "list", id: "model-validation" },
            h("thead", {}, h("tr", {}, ["", "L1 [m]", "ADE [m]", "FDE [m]"].map((c, i) => h("th", { scope: "col", class: i ? "num" : "" }, c)))),
            h("tbody", {}, h("tr", {}, h("th", { scope: "row", class: "rowhead" }, "all"),
              h("td", { class: "num" }, fmtNum(v.l1, 3)), h("td", { class: "num" }, fmtNum(v.ade, 3)),
              h("td", { class: "num" }, fmtNum(v.fde, 3))))),
          h("h3", {}, "L1 per command"),
          h("table", { class: "list", id: "model-per-command" },
            h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "Command"), h("th", { scope: "col", class: "num" }, "L1 [m]"))),
            h("tbody", {}, Object.entries(v.l1_per_command || {}).map(([c, l1]) => h("tr", { "data-command": c },
              h("td", {}, c), h("td", { class: "num" }, fmtNum(l1, 3)))))),
        ] : h("p", { class: "muted" }, "Trained without validation data (validate_models off)."))),
    h("h2", {}, "Training curves"),
    m.loss_curve.length || m.history.length ? trainingFigures(m, "model")
      : h("p", { class: "muted" }, "No curve: its meta.json has no loss_curve or history."),
    h("h2", {}, "Bench results"),
    m.benches.length ? h("div", { class: "table-wrap" }, h("table", { class: "list", id: "model-benches" },
      h("thead", {}, h("tr", {}, ["Suite", "Town", "Table", "Seed", "Episodes", "Success %", "Finished", ""]
        .map((c, i) => h("th", { scope: "col", class: i === 4 || i === 5 ? "num" : "" }, c)))),
      h("tbody", {}, m.benches.map((b) => h("tr", { "data-bench": b.id, "data-suite": b.suite },
        h("td", { title: b.suite }, `${meta.suite_names[b.suite] ? `${meta.suite_names[b.suite]} ` : ""}(${b.suite})`),
        h("td", {}, b.town || "–"), h("td", {}, b.table || "–"), h("td", {}, b.seed ?? "–"),
        h("td", { class: "num" }, b.episodes), h("td", { class: "num" }, pct(b.success_rate)),
        h("td", {}, fmtTime(b.created_at)), h("td", {}, benchLinks(b)))))))
      : h("p", { class: "muted" }, "No bench result drove this model yet."),
    h("div", { class: "split" },
      h("section", {}, h("h2", {}, "Training config"), kvList(m.config, "model-config")),
      h("section", {}, h("h2", {}, "Network"), kvList(m.network, "model-network"))));
  return null;
}
