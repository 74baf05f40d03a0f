// Datasets: every collected dataset (GET /api/datasets) with its counts (ego, LbW, LbW per ego,
// watched tracks), dropped samples and the LbW estimates' quality against the simulator's truth,
// filtered by the API (town, minutes, seed, ablation; in the hash query), sorted, paged,
// exported. One dataset's page (GET /api/datasets/{id}): those figures, the drop reasons, the
// braking causes, its config, the models trained on it and the drive's recording in the viewer.
import { api } from "./api.js";
import { getMeta, setQuery } from "./app.js";
import { downloadCsv, downloadJson, exportName } from "./export.js";
import { PAGE, fetchAll, kvList, metaWarning } from "./models.js";
import { h, clear, appendAll, distinct, fmtBudget, fmtNum, fmtTime, sortBy, emptyState, errorBox, latestFetcher, loadInto } from "./util.js";

const FILTERS = [["town", "Town"], ["minutes", "Minutes"], ["seed", "Data seed"], ["ablation", "Ablation"]];
const none = (v) => v === null || v === undefined;
const pct1 = (x) => (none(x) ? "–" : `${(100 * x).toFixed(1)} %`);

/** The estimation quality against truth: [key, label, format, unit, what, better]. */
export const ESTIMATION = [
  ["command_accuracy", "Command accuracy", pct1, "", "the inferred high-level command is the true one", "higher"],
  ["speed_mae", "Speed MAE", (x) => fmtNum(x, 2), "m/s", "error of the watched car's estimated speed", "lower"],
  ["waypoint_ade", "Waypoint ADE", (x) => fmtNum(x, 2), "m", "mean displacement of the estimated waypoints", "lower"],
  ["waypoint_fde", "Waypoint FDE", (x) => fmtNum(x, 2), "m", "displacement of the last waypoint", "lower"],
  ["pose_error", "Pose error", (x) => fmtNum(x, 2), "m", "position error of the watched car's estimated pose", "lower"],
  ["heading_error_deg", "Heading error", (x) => fmtNum(x, 2), "°", "heading error of the estimated pose", "lower"],
  ["bev_iou_visible", "BEV IoU, visible", (x) => fmtNum(x, 2), "", "vehicle-channel IoU where the ego perceived", "higher"],
  ["bev_iou_occluded", "BEV IoU, occluded", (x) => fmtNum(x, 2), "", "the same outside what the ego perceived", "higher"],
];
const COUNTS = [
  ["ego_samples", "Ego samples", (x) => x ?? "–"], ["lbw_samples", "LbW samples", (x) => x ?? "–"],
  ["lbw_per_ego", "LbW per ego", (x) => fmtNum(x, 2)], ["tracks_watched", "Watched tracks", (x) => x ?? "–"],
];

/** [key, label, shown(row), sort value(row), numeric, group] of the table. */
const COLUMNS = [
  ["id", "ID", (d) => h("a", { href: `#/dataset/${d.id}` }, `#${d.id}`), (d) => d.id, true, ""],
  ["town", "Town", (d) => d.town || "–", (d) => d.town, false, ""],
  ["minutes", "Minutes", (d) => (none(d.minutes) ? "–" : +d.minutes), (d) => d.minutes, true, ""],
  ["seed", "Seed", (d) => d.seed ?? "–", (d) => d.seed, true, ""],
  ["traffic", "Traffic", (d) => `${d.traffic || "–"}${d.held_out ? " · held-out" : ""}`, (d) => d.traffic, false, ""],
  ...COUNTS.map(([k, label, f]) => [k, label, (d) => f(d.counts[k]), (d) => d.counts[k], true, "Counts"]),
  ["dropped_total", "Dropped", (d) => d.dropped_total ?? "–", (d) => d.dropped_total, true, "Counts"],
  ...ESTIMATION.map(([k, label, f, unit]) => [k, `${label.replace("Waypoint ", "").replace("BEV IoU, ", "IoU ")}${unit ? ` [${unit}]` : ""}`,
    (d) => f(d.estimation[k]), (d) => d.estimation[k], true, "Estimation against truth"]),
  ["model_count", "Models", (d) => d.model_count, (d) => d.model_count, true, ""],
];

export const DATASET_CSV = [
  "id", "key", "town", "minutes", "seed", "traffic", "held_out",
  ...["frames", "segments", "detections", ...COUNTS.map(([k]) => k)].map((k) => [k, k, (d) => d.counts?.[k]]),
  "dropped_total", ...[...ESTIMATION.map(([k]) => k), "bev_iou_samples"].map((k) => [k, k, (d) => d.estimation?.[k]]),
  "wall_s", "bytes", "model_count", ["ablations", "ablations", (d) => (d.ablations || []).join(" ")], "created_at",
];

export function datasetTitle(d) {
  const parts = [d.town || "dataset"];
  if (!none(d.minutes)) parts.push(fmtBudget(d.minutes));
  if (!none(d.seed)) parts.push(`data seed ${d.seed}`);
  if (d.traffic) parts.push(`${d.traffic} traffic`);
  if (d.held_out) parts.push("held-out routes");
  return parts.join(" · ");
}

export async function renderDatasets(root, { query }) {
  const state = {
    ...Object.fromEntries(FILTERS.map(([k]) => [k, query.get(k) || ""])),
    sort: query.get("sort") || "id", dir: query.get("dir") || "asc", page: Number(query.get("page") || 0),
  };
  const filters = () => Object.fromEntries(FILTERS.map(([k]) => [k, state[k]]));
  const sync = () => setQuery({ ...filters(), sort: state.sort === "id" ? "" : state.sort,
    dir: state.dir === "asc" ? "" : state.dir, page: state.page || "" });
  root.append(h("h1", { text: "Datasets" }),
    h("p", { class: "sub" }, "Every collected drive: its ego and LbW samples, the candidate LbW samples dropped, and how "
      + "good the watched cars' estimates are against the simulator's truth (valid watched samples only)."));
  const body = h("div", { "aria-busy": "true" }, h("p", { class: "muted", text: "Loading datasets…" }));
  root.append(body);
  const all = await loadInto(body, () => fetchAll("/datasets"));
  if (!all) return null;
  if (!all.count) {
    body.append(emptyState("No datasets yet", h("p", {}, "Datasets appear here as collect steps finish. "),
      h("a", { class: "btn", href: "#/launch" }, "Launch an ablation")));
    return null;
  }
  const controls = h("div", { class: "panel", role: "search", "aria-label": "Dataset filters" });
  const view = h("div", { id: "datasets-view", "aria-live": "polite" });
  body.append(controls, view);
  let shown = all.data;
  const refetch = latestFetcher(view, async () => {
    const params = Object.fromEntries(FILTERS.map(([k]) => [k, state[k]]).filter(([, v]) => v !== ""));
    return Object.keys(params).length ? (await fetchAll("/datasets", params)).data : all.data;
  }, (rows) => {
    shown = rows;
    drawTable();
  });

  function drawControls() {
    clear(controls);
    const values = {
      town: distinct(all.data, "town").filter((v) => !none(v)), minutes: distinct(all.data, "minutes").filter((v) => !none(v)),
      seed: distinct(all.data, "seed").filter((v) => !none(v)),
      ablation: [...new Set(all.data.flatMap((d) => d.ablations || []))].sort((a, b) => a - b),
    };
    const label = { town: String, minutes: fmtBudget, seed: String, ablation: (a) => `#${a}` };
    controls.append(h("div", { class: "row filters", id: "datasets-filters" }, FILTERS.map(([k, text]) => {
      const opts = values[k].map((v) => h("option", { value: String(v), selected: String(v) === state[k] ? "" : null }, label[k](v)));
      if (state[k] && !values[k].some((v) => String(v) === state[k])) opts.push(h("option", { value: state[k], selected: "" }, state[k]));
      return h("label", { class: "field" }, h("span", { text }), h("select", { id: `datasets-${k}`, "data-filter": k,
        onchange: (e) => { state[k] = e.target.value; state.page = 0; sync(); refetch(); } }, h("option", { value: "" }, "any"), opts));
    }), h("div", { class: "field" }, h("span", { "aria-hidden": "true" }, "\u00a0"),
      h("button", { class: "ghost", id: "datasets-clear", onclick: () => {
        for (const [k] of FILTERS) state[k] = "";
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
    const name = exportName("datasets", filters());
    view.append(h("div", { class: "toolbar" },
      h("strong", { id: "datasets-count" }, `${shown.length} of ${all.count} dataset${all.count === 1 ? "" : "s"}`),
      pages > 1 ? h("span", { class: "pager", "aria-label": "Pages" },
        h("button", { class: "ghost", disabled: state.page === 0 ? "" : null, onclick: () => { state.page -= 1; sync(); drawTable(); } },
          "Previous"),
        h("span", { id: "datasets-page" }, `page ${state.page + 1} of ${pages}`),
        h("button", { class: "ghost", disabled: state.page >= pages - 1 ? "" : null,
          onclick: () => { state.page += 1; sync(); drawTable(); } }, "Next")) : null,
      h("span", { class: "spacer" }),
      h("button", { class: "ghost", id: "datasets-csv", title: "the filtered rows, every page",
        onclick: () => downloadCsv(sorted, DATASET_CSV, `${name}.csv`) }, "CSV"),
      h("button", { class: "ghost", id: "datasets-json", title: "the filtered rows as the API gives them",
        onclick: () => downloadJson(sorted, `${name}.json`) }, "JSON")));
    if (!shown.length) {
      view.append(emptyState("No datasets match", h("p", {}, "Change or clear the filters.")));
      return;
    }
    const groups = [];
    for (const c of COLUMNS) {
      if (groups.length && groups.at(-1).name === c[5]) groups.at(-1).n += 1;
      else groups.push({ name: c[5], n: 1 });
    }
    view.append(h("div", { class: "table-wrap" }, h("table", { class: "list", id: "datasets-table", "aria-label": "Datasets" },
      h("thead", {},
        h("tr", {}, groups.map((g) => h("th", { colspan: g.n, scope: "colgroup", class: g.name ? "group" : "" }, g.name))),
        h("tr", {}, COLUMNS.map(([k, label, , , num]) => {
          const what = ESTIMATION.find(([e]) => e === k);
          return h("th", { scope: "col", class: num ? "num" : "", title: what ? `${what[4]} (${what[5]} is better)` : null },
            h("button", { class: "sort", "data-sort": k, "data-dir": state.sort === k ? state.dir : "", onclick: () => {
              state.dir = state.sort === k && state.dir === "asc" ? "desc" : "asc";
              state.sort = k;
              state.page = 0;
              sync();
              drawTable();
            } }, label));
        }))),
      h("tbody", {}, rows.map((d) => h("tr", { "data-dataset": d.id },
        COLUMNS.map(([k, , show, , num]) => h("td", { class: num ? "num" : "", "data-col": k }, show(d)))))))));
  }

  drawControls();
  await refetch();
  return null;
}

// --- one dataset -------------------------------------------------------------------------------

/** A figure tile: the value large, its name and what it means under it; a bar for a 0..1 value. */
function tile(key, label, value, what, fraction) {
  return h("div", { class: "tile", "data-metric": key, title: what || null },
    h("span", { class: "v" }, value), h("span", { class: "k" }, label),
    fraction === null || fraction === undefined ? null
      : h("span", { class: "bar", "aria-hidden": "true" }, h("span", { style: `width:${Math.max(0, Math.min(100, 100 * fraction)).toFixed(1)}%` })),
    what ? h("span", { class: "what" }, what) : null);
}

/** Counts by name as a table with a bar each (share of ``total``). */
function shareTable(id, rows, total, head, fmt = (v) => v) {
  return h("table", { class: "list", id },
    h("thead", {}, h("tr", {}, head.map((c, i) => h("th", { scope: "col", class: i ? "num" : "" }, c)))),
    h("tbody", {}, rows.map(([k, v]) => h("tr", { "data-key": k }, h("td", { class: "mono" }, k),
      h("td", { class: "num" }, fmt(v)),
      h("td", { class: "share" }, h("span", { class: "bar" }, h("span", { style: `width:${total ? ((100 * v) / total).toFixed(1) : 0}%` })))))));
}

/** The viewer's URL for a recording under /api/artifacts (as episodes.js opens an episode's). */
export function viewerUrl(recordingUrl) {
  return `/api/viewer/?url=${encodeURIComponent(new URL(recordingUrl, location.origin).href)}`;
}

export async function renderDataset(root, { args }) {
  const id = Number(args[0]);
  root.append(h("p", {}, h("a", { href: "#/datasets" }, "← Datasets")));
  let meta, d;
  try {
    if (!Number.isInteger(id) || id < 0) throw new Error("This link names no dataset (#/dataset/<id>).");
    [meta, d] = await Promise.all([getMeta(), api.get(`/datasets/${id}`)]);
  } catch (err) {
    root.append(errorBox(err));
    return null;
  }
  const c = d.counts || {}, e = d.estimation || {};
  const dropped = Object.entries(d.dropped || {}).sort((a, b) => b[1] - a[1]);
  const causes = Object.entries(d.causes || {});
  const stages = Object.entries(d.wall_s_by_stage || {});
  const kept = (c.lbw_samples || 0) + (d.dropped_total || 0);
  appendAll(root,
    h("h1", { id: "dataset-title" }, `Dataset #${d.id}: ${datasetTitle(d)}`),
    h("p", { class: "sub mono small" }, d.key),
    metaWarning(d.meta_error, "meta.json"),
    h("h2", {}, "Counts"),
    h("div", { class: "tiles", id: "dataset-counts" },
      COUNTS.map(([k, label, f]) => tile(k, label, f(c[k]))),
      tile("frames", "Frames", c.frames ?? "–"), tile("segments", "Segments", c.segments ?? "–",
        "drive segments: the ego is relocated between them"),
      tile("detections", "Detections", c.detections ?? "–"),
      tile("dropped_total", "Dropped", d.dropped_total ?? "–", "candidate LbW samples dropped",
        kept ? (d.dropped_total || 0) / kept : null)),
    h("h2", {}, "Estimation quality against truth"),
    h("p", { class: "muted small" }, `How good the watched cars' estimates are against the simulator's truth, over the `
      + `valid watched samples${none(e.bev_iou_samples) ? "" : ` (BEV IoU over ${e.bev_iou_samples} samples)`}.`),
    ESTIMATION.some(([k]) => !none(e[k])) ? h("div", { class: "tiles", id: "dataset-estimation" },
      ESTIMATION.map(([k, label, f, unit, what, better]) => tile(k, label, none(e[k]) ? "–" : `${f(e[k])}${unit ? ` ${unit}` : ""}`,
        `${what}; ${better} is better`, ["command_accuracy", "bev_iou_visible", "bev_iou_occluded"].includes(k) ? e[k] : null)))
      : h("p", { class: "muted", id: "dataset-estimation" }, "No estimation figures (a collection without watched samples, or an older record)."),
    d.figure_url ? h("section", { id: "dataset-figure" },
      h("h2", {}, "One frame, as the paper's Fig. 2"),
      h("p", { class: "muted small" }, "From the stored drive alone: (b) the ego's LiDAR rays, hits and detections "
        + "(the watched car outlined), (c) the ego's BEV with its visibility and waypoints, (d) the watched car's "
        + "estimated BEV with its own (magenta) and the ego's (red) futures. Drawn on first view, then cached."),
      h("img", { src: d.figure_url, alt: "Fig. 2 for a frame of this dataset", class: "figure", loading: "lazy",
        onerror: (ev) => ev.target.replaceWith(h("p", { class: "muted" }, "No figure for this dataset (its drive "
          + "watched no car near the ego, or its data could not be read).")) })) : null,
    h("div", { class: "split" },
      h("section", {}, h("h2", {}, "Dropped LbW samples"), dropped.length
        ? shareTable("dataset-dropped", dropped, d.dropped_total, ["Reason", "Samples", "Share"])
        : h("p", { class: "muted" }, "None recorded.")),
      h("section", {}, h("h2", {}, "Braking causes"), causes.length
        ? shareTable("dataset-causes", causes, 1, ["Cause", "Fraction", ""], (v) => fmtNum(v, 3))
        : h("p", { class: "muted" }, "None recorded."))),
    h("h2", {}, "Models trained on it"),
    d.models.length ? h("table", { class: "list", id: "dataset-models" },
      h("thead", {}, h("tr", {}, ["Model", "Variant", "Budget", "Seed"].map((t) => h("th", { scope: "col" }, t)))),
      h("tbody", {}, d.models.map((m) => h("tr", { "data-model": m.id },
        h("td", {}, h("a", { href: `#/model/${m.id}` }, `#${m.id}`)), h("td", {}, meta.variant_names[m.variant] || m.variant || "–"),
        h("td", {}, fmtBudget(m.budget)), h("td", {}, m.seed ?? "–")))))
      : h("p", { class: "muted" }, "None yet."),
    d.models.length > 1 ? h("p", {}, h("a", { class: "btn ghost", href: `#/compare?models=${d.models.map((m) => m.id).join(",")}` },
      "Compare these models")) : null,
    h("h2", {}, "Drive recording"),
    d.recording_url ? h("div", { class: "row panel", id: "dataset-recording", style: "align-items:center" },
      h("a", { class: "btn", href: viewerUrl(d.recording_url), target: "_blank", rel: "noopener", id: "dataset-viewer" },
        "Open the drive in the viewer"),
      h("a", { class: "btn ghost", href: d.recording_url, download: `drive-${d.key}.rrd` }, "Download .rrd"),
      h("span", { class: "muted small" }, "The Rerun web viewer, served by this service (the drive's first minute, "
        + "recorded by lbw collect --record)."))
      : h("p", { class: "muted", id: "dataset-recording" }, "Not recorded: lbw collect --record writes the drive's first "
        + "minute (drive.rrd) into the dataset's folder."),
    h("div", { class: "split" },
      h("section", {}, h("h2", {}, "Collection config"), kvList(d.config, "dataset-config")),
      h("section", {}, h("h2", {}, "Made"), h("dl", { class: "kv" },
        h("dt", {}, "made"), h("dd", {}, fmtTime(d.created_at)),
        h("dt", {}, "job"), h("dd", {}, d.job_id ? h("a", { href: `#/jobs?job=${d.job_id}` }, `#${d.job_id}`) : "–"),
        h("dt", {}, "ablations"), h("dd", {}, d.ablations.length
          ? d.ablations.map((a) => [h("a", { href: `#/jobs?ablation=${a}` }, `#${a}`), " "]) : "–"),
        h("dt", {}, "size"), h("dd", {}, none(d.bytes) ? "–" : `${(d.bytes / 1e6).toFixed(1)} MB`),
        ...stages.flatMap(([k, s]) => [h("dt", {}, `wall, ${k}`), h("dd", {}, `${fmtNum(s, 2)} s`)]),
        h("dt", {}, "code"), h("dd", { class: "mono small" }, d.code ? `${d.code.package || "?"} ${String(d.code.commit || "").slice(0, 10)}${d.code.dirty ? " (dirty)" : ""}` : "–"),
        h("dt", {}, "files"), h("dd", {}, d.meta_url ? h("a", { href: d.meta_url, download: "meta.json" }, "meta.json") : "–")))));
  return null;
}

