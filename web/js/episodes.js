// Episodes of a results cell (outcome, the failure reason with its collision diagnostics, turn
// deviations, thumbnail) and one episode in the Rerun web viewer
// that our backend serves from the rerun wheel (same origin: /api/viewer/?url=/api/artifacts/...).
import { api } from "./api.js";
import { getMeta } from "./app.js";
import { h, clear, store, badge, pct, fmtBudget, fmtBeta, emptyState, errorBox } from "./util.js";

const OUTCOMES = ["success", "collision", "timeout"];

function runTitle(r, meta) {
  const parts = [meta.variant_names[r.variant] || r.variant || "?"];
  if (r.budget !== null && r.budget !== undefined) parts.push(fmtBudget(r.budget));
  if (r.seed !== null && r.seed !== undefined) parts.push(`seed ${r.seed}`);
  parts.push(`${meta.suite_names[r.suite] ? `${meta.suite_names[r.suite]} ` : ""}(${r.suite})`);
  if (r.refurbish !== null && r.refurbish !== undefined) parts.push(`β ${fmtBeta(r.refurbish)}`);
  if (r.wp_noise) parts.push(`noise ${r.wp_noise} m`);
  return parts.join(" · ");
}

function copyButton(text) {
  return h("button", { class: "ghost small", type: "button", "aria-label": "Copy the command", onclick: async (e) => {
    const btn = e.currentTarget;
    try {
      await navigator.clipboard.writeText(text);
      btn.textContent = "Copied";
    } catch {
      const code = btn.previousElementSibling;
      const range = document.createRange();
      range.selectNodeContents(code);
      getSelection().removeAllRanges();
      getSelection().addRange(range);
      btn.textContent = "Selected";
    }
    setTimeout(() => { btn.textContent = "Copy"; }, 1500);
  } }, "Copy");
}

export function viewCommand(ep) {
  return ep.recording ? `lbw view ${ep.recording}` : null;
}

export async function renderEpisodes(root, { query }) {
  const ids = (query.get("results") || "").split(",").map(Number).filter((n) => Number.isInteger(n) && n > 0);
  root.append(h("p", {}, h("a", { href: "#/results" }, "← Results")), h("h1", { text: "Episodes" }));
  if (!ids.length) {
    root.append(emptyState("No results cell chosen", h("p", {}, "Open a cell on the Results page and pick “Episodes”.")));
    return null;
  }
  const body = h("div", {}, h("p", { class: "muted", text: "Loading episodes…" }));
  root.append(body);
  let meta, runs;
  try {
    meta = await getMeta();
    runs = await Promise.all(ids.map(async (id) => ({
      result: await api.get(`/results/${id}`), episodes: (await api.get("/episodes", { result: id })).data,
    })));
  } catch (err) {
    clear(body).append(errorBox(err));
    return null;
  }
  clear(body);
  const hidden = new Set(store.get("episodes.hidden", []));
  const filter = h("fieldset", { class: "chips", id: "outcome-filter" }, h("legend", {}, "Outcome"),
    OUTCOMES.map((o) => h("label", {}, h("input", { type: "checkbox", value: o, checked: !hidden.has(o), onchange: (e) => {
      if (e.target.checked) hidden.delete(o); else hidden.add(o);
      store.set("episodes.hidden", [...hidden]);
      draw();
    } }), o)));
  const all = runs.flatMap((r) => r.episodes);
  const counts = Object.fromEntries(OUTCOMES.map((o) => [o, all.filter((e) => e.outcome === o).length]));
  body.append(h("div", { class: "row panel", style: "align-items:center" }, filter,
    h("span", { class: "muted small" }, `${all.length} episodes: `
      + OUTCOMES.map((o) => `${counts[o]} ${o}`).join(", "))));
  const lists = h("div", {});
  body.append(lists);
  const draw = () => {
    clear(lists);
    for (const { result, episodes } of runs) {
      const shown = episodes.filter((e) => !hidden.has(e.outcome));
      lists.append(h("section", { "aria-label": runTitle(result, meta) },
        h("h2", {}, runTitle(result, meta)),
        h("p", { class: "muted small" }, `success ${pct(result.success_rate)} % · collision ${pct(result.collision_rate)} % · `
          + `timeout ${pct(result.timeout_rate)} % · ${result.episodes} episodes`),
        episodes.length ? null : h("p", { class: "muted" }, "This run recorded no episodes."),
        h("div", { class: "episodes" }, shown.map((ep) => episodeCard(ep, result)))));
    }
  };
  draw();
  return null;
}

/** One collision record in words: what was hit, where relative to the ego, and how it drove. */
export function describeCollision(c) {
  const what = c.other_kind === "static" ? "a static object" : c.other_kind;
  const parts = [`t ${Number(c.t).toFixed(1)} s: ${what} #${c.counterpart}`];
  if (c.other_pose) {
    const [x, y, yaw] = c.other_pose;
    parts.push(`${Math.abs(x).toFixed(1)} m ${x >= 0 ? "ahead" : "behind"}, ${Math.abs(y).toFixed(1)} m `
      + `${y >= 0 ? "left" : "right"}, heading ${Math.round((yaw * 180) / Math.PI)}° to the ego's`);
  }
  if (c.other_speed !== null && c.other_speed !== undefined) parts.push(`moving ${Number(c.other_speed).toFixed(1)} m/s`);
  const dev = Number(c.ego_lateral_deviation);
  parts.push(`ego ${Number(c.ego_speed).toFixed(1)} m/s, ${Math.abs(dev).toFixed(2)} m ${dev >= 0 ? "left" : "right"} `
    + "of the route");
  return parts.join(" · ");
}

/** "turns: left max 0.52 m over 2, right 0.31 m over 1" from {left: [m], right: [m]}. */
export function describeTurns(turns) {
  const sides = ["left", "right"].filter((k) => turns && turns[k] && turns[k].length)
    .map((k) => `${k} max ${Math.max(...turns[k]).toFixed(2)} m over ${turns[k].length}`);
  return sides.length ? `turns: ${sides.join(", ")} (largest lateral deviation from the route)` : "";
}

function diagnostics(ep) {
  const events = ep.collision_events || [];
  const turns = describeTurns(ep.turn_deviation);
  if (!events.length && !turns) return null;
  return h("div", { class: "diagnostics small" },
    events.length ? h("ul", { class: "collisions", "aria-label": "collisions" },
      events.map((c) => h("li", { "data-kind": c.other_kind, "data-type": c.type }, describeCollision(c)))) : null,
    turns ? h("div", { class: "muted turns" }, turns) : null);
}

function episodeCard(ep, result) {
  const viewer = `#/episode/${ep.id}?result=${result.id}`;
  const collisions = Object.entries(ep.collisions || {}).map(([k, n]) => `${k.replace("collision_", "")} ${n}`).join(", ");
  return h("article", { class: "episode", "data-episode": ep.id, "data-outcome": ep.outcome },
    ep.recording_url
      ? h("a", { href: viewer, "aria-label": `Open ${ep.episode} in the viewer` },
        h("img", { src: `/api/episodes/${ep.id}/thumbnail`, alt: `map around the path driven in ${ep.episode}`,
          loading: "lazy", width: 240, height: 160 }))
      : h("div", { class: "noimg" }, "not recorded"),
    h("div", { class: "body" },
      h("div", { class: "title" }, ep.episode),
      h("div", {}, badge(ep.outcome), " ", h("span", { class: "reason", title: "why the episode ended" }, ep.reason || "")),
      h("div", { class: "small muted" }, `route ${pct(ep.route_completion)} % · ${ep.km_driven == null ? "–" : Number(ep.km_driven).toFixed(2)} km`
        + `${collisions ? ` · collisions: ${collisions}` : ""}${ep.red_lights ? ` · red lights ${ep.red_lights}` : ""}`),
      diagnostics(ep),
      ep.recording_url ? h("div", { class: "actions" },
        h("a", { class: "btn", href: viewer }, "Open in viewer"),
        h("a", { class: "btn ghost", href: ep.recording_url, download: `${ep.episode}.rrd` }, "Download .rrd")) : null,
      viewCommand(ep) ? h("div", { class: "cmd" }, h("code", { class: "small" }, viewCommand(ep)), copyButton(viewCommand(ep))) : null));
}

export async function renderEpisode(root, { args, query }) {
  const id = Number(args[0]);
  const resultId = Number(query.get("result"));
  root.append(h("p", {}, h("a", { href: resultId ? `#/episodes?results=${resultId}` : "#/results" }, "← Episodes")));
  let ep, result, meta;
  try {
    meta = await getMeta();
    if (!resultId) throw new Error("This link names no result (…?result=<id>).");
    result = await api.get(`/results/${resultId}`);
    ep = (await api.get("/episodes", { result: resultId })).data.find((e) => e.id === id);
    if (!ep) throw new Error(`Episode ${id} is not one of result ${resultId}'s episodes.`);
  } catch (err) {
    root.append(errorBox(err));
    return null;
  }
  root.append(h("h1", {}, ep.episode),
    h("p", { class: "sub" }, runTitle(result, meta), " · ", badge(ep.outcome), " ", ep.reason || ""),
    h("div", { id: "episode-diagnostics" }, diagnostics(ep)));
  if (!ep.recording_url) {
    root.append(emptyState("This episode was not recorded",
      h("p", {}, "Bench with recording on (lbw bench --record) to watch it here.")));
    return null;
  }
  const renderer = query.get("renderer") ?? store.get("viewer.renderer", "");
  const rrd = new URL(ep.recording_url, location.origin).href;
  const src = `/api/viewer/?url=${encodeURIComponent(rrd)}${renderer ? `&renderer=${encodeURIComponent(renderer)}` : ""}`;
  const select = h("select", { id: "viewer-renderer", onchange: (e) => {
    store.set("viewer.renderer", e.target.value);
    const q = new URLSearchParams({ result: resultId });
    if (e.target.value) q.set("renderer", e.target.value);
    location.hash = `#/episode/${id}?${q}`;
  } }, [["", "auto"], ["webgl", "WebGL"], ["webgpu", "WebGPU"]].map(([v, label]) =>
    h("option", { value: v, selected: v === renderer ? "" : null }, label)));
  // The viewer posts "READY" to its parent once it has started (its index.html); the recording
  // then streams in. data-viewer on the frame says which: "loading", then "ready".
  const frame = h("iframe", { class: "viewer-frame", id: "viewer", src, title: `Rerun viewer: ${ep.episode}`,
    allow: "fullscreen; clipboard-write", "data-viewer": "loading", "aria-busy": "true" });
  const status = h("span", { class: "muted small", id: "viewer-status", role: "status" },
    "Starting the viewer (about 40 MB of WebAssembly to compile first)…");
  const onMessage = (e) => {
    if (e.source !== frame.contentWindow || e.origin !== location.origin || e.data !== "READY") return;
    frame.dataset.viewer = "ready";
    frame.removeAttribute("aria-busy");
    status.textContent = "";
  };
  window.addEventListener("message", onMessage);
  root.append(h("div", { class: "row panel", style: "align-items:center" },
    h("a", { class: "btn ghost", href: ep.recording_url, download: `${ep.episode}.rrd`, id: "download-rrd" }, "Download .rrd"),
    h("a", { class: "btn ghost", href: src, target: "_blank", rel: "noopener" }, "Open the viewer in its own tab"),
    h("div", { class: "cmd" }, h("code", { id: "view-command" }, viewCommand(ep)), copyButton(viewCommand(ep))),
    status, h("label", { class: "switch", style: "margin-left:auto" }, "Renderer", select)),
  frame);
  return { dispose: () => window.removeEventListener("message", onMessage) };
}
