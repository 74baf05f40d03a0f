// The dashboard's shell: a hash router over the pages, the API health in the header, the banner.
import { api, onReachability } from "./api.js";
import { h, clear } from "./util.js";
import { renderResults } from "./results.js";
import { renderPlot } from "./plot.js";
import { renderJobs } from "./jobs.js";
import { renderLaunch } from "./launch.js";
import { renderEpisodes, renderEpisode } from "./episodes.js";

const PAGES = {
  results: { nav: "results", title: "Results", render: renderResults },
  plot: { nav: "plot", title: "Success vs data budget", render: renderPlot },
  jobs: { nav: "jobs", title: "Jobs", render: renderJobs },
  launch: { nav: "launch", title: "Launch", render: renderLaunch },
  episodes: { nav: "results", title: "Episodes", render: renderEpisodes },
  episode: { nav: "results", title: "Episode", render: renderEpisode },
};

let current = null; // {dispose} of the page on screen
let meta = null;

/** The shared reference data (choices, presets, the paper's numbers), fetched once. */
export async function getMeta() {
  if (!meta) meta = await api.get("/meta");
  return meta;
}

/** "#/jobs?ablation=3" -> {page: "jobs", args: [], query: URLSearchParams} */
export function parseHash(hash = location.hash) {
  const [path, q = ""] = hash.replace(/^#\/?/, "").split("?");
  const [page, ...args] = path.split("/").filter(Boolean);
  return { page: page || "results", args, query: new URLSearchParams(q) };
}

export function go(page, query = {}, ...args) {
  const q = new URLSearchParams(Object.entries(query).filter(([, v]) => v !== undefined && v !== null && v !== ""));
  const path = [page, ...args].join("/");
  location.hash = `#/${path}${q.toString() ? `?${q}` : ""}`;
}

/** Replace the query of the current hash without re-rendering (filters, selection). */
export function setQuery(query) {
  const { page, args } = parseHash();
  const q = new URLSearchParams(Object.entries(query).filter(([, v]) => v !== undefined && v !== null && v !== ""));
  const url = `#/${[page, ...args].join("/")}${q.toString() ? `?${q}` : ""}`;
  history.replaceState(null, "", url);
}

async function route() {
  const { page, args, query } = parseHash();
  const spec = PAGES[page] || PAGES.results;
  if (current && current.dispose) current.dispose();
  current = null;
  for (const a of document.querySelectorAll(".top nav a")) {
    if (a.dataset.page === spec.nav) a.setAttribute("aria-current", "page");
    else a.removeAttribute("aria-current");
  }
  document.title = `${spec.title} · LbW Lab`;
  const main = clear(document.getElementById("main"));
  const root = h("div", { class: "page", "data-page": page });
  main.append(root);
  try {
    current = (await spec.render(root, { args, query })) || null;
  } catch (err) {
    root.append(h("div", { class: "alert error", role: "alert" }, `This page could not load: ${err.message}`));
  }
}

function banner(text) {
  const el = document.getElementById("banner");
  el.hidden = !text;
  el.textContent = text || "";
}

let down = false;
onReachability((ok, err) => {
  if (ok === !down) return;
  down = !ok;
  banner(ok ? "" : `${err.message} Retrying every 5 s…`);
  health();
});

async function health() {
  const el = document.getElementById("health");
  try {
    const s = await api.get("/health");
    const q = s.queue || {};
    el.className = "health";
    clear(el).append(h("span", { class: "dot", "aria-hidden": "true" }),
      `API ${s.version} · ${s.executor} · ${s.workers} worker${s.workers === 1 ? "" : "s"} · `
      + `${q.running || 0} running, ${q.queued || 0} queued`);
  } catch {
    el.className = "health down";
    clear(el).append(h("span", { class: "dot", "aria-hidden": "true" }), "API unreachable");
  }
}

window.addEventListener("hashchange", route);
window.addEventListener("DOMContentLoaded", () => {
  route();
  health();
  setInterval(health, 5000);
});
