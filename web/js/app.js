// The dashboard's shell: a hash router over the pages, the API health in the header, the banner.
import { api, onReachability, signIn, setToken, token } from "./api.js";
import { h, clear } from "./util.js";
import { renderResults } from "./results.js";
import { renderPlot } from "./plot.js";
import { renderJobs } from "./jobs.js";
import { renderLaunch } from "./launch.js";
import { renderEpisodes, renderEpisode } from "./episodes.js";
import { renderModels, renderModel } from "./models.js";
import { renderCompare } from "./compare.js";
import { renderDatasets, renderDataset } from "./datasets.js";

const PAGES = {
  results: { nav: "results", title: "Results", render: renderResults },
  plot: { nav: "plot", title: "Success vs data budget", render: renderPlot },
  jobs: { nav: "jobs", title: "Jobs", render: renderJobs },
  launch: { nav: "launch", title: "Launch", render: renderLaunch },
  episodes: { nav: "results", title: "Episodes", render: renderEpisodes },
  episode: { nav: "results", title: "Episode", render: renderEpisode },
  models: { nav: "models", title: "Models", render: renderModels },
  model: { nav: "models", title: "Model", render: renderModel },
  compare: { nav: "models", title: "Compare models", render: renderCompare },
  datasets: { nav: "datasets", title: "Datasets", render: renderDatasets },
  dataset: { nav: "datasets", title: "Dataset", render: renderDataset },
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
    if (err.status === 401) return; // the sign-in form took the page ("lbw:sign-in")
    root.append(h("div", { class: "alert error", role: "alert" }, `This page could not load: ${err.message}`));
  }
}

/** The form a service with LBW_API_TOKEN shows until the browser signs in (once: the token
 * stays in this browser, the read cookie for 30 days). */
function signInForm(problem) {
  const input = h("input", { type: "password", id: "sign-in-token", autocomplete: "current-password",
    required: true, "aria-describedby": "sign-in-why" });
  const status = h("p", { class: "small", role: "status" }, problem || "");
  const form = h("form", { class: "panel sign-in", id: "sign-in" },
    h("h2", {}, "Sign in"),
    h("p", { id: "sign-in-why" }, "This service runs with an API token (LBW_API_TOKEN): enter it once to see its results, jobs and episodes."),
    h("label", { class: "field" }, h("span", { text: "API token" }), input),
    h("p", {}, h("button", { type: "submit" }, "Sign in")), status);
  form.addEventListener("submit", async (e) => {
    e.preventDefault();
    try {
      await signIn(input.value.trim());
      meta = null;
      route();
    } catch (err) {
      status.textContent = err.status === 401 ? "That is not this service's token." : err.message;
    }
  });
  return form;
}

// any refused read (the service has a token this browser lacks) replaces the page by the form
window.addEventListener("lbw:sign-in", () => {
  if (document.getElementById("sign-in")) return;
  if (current && current.dispose) current.dispose();
  current = null;
  clear(document.getElementById("main")).append(h("div", { class: "page", "data-page": "sign-in" }, signInForm()));
});

/** With a token required, refresh the read cookie from the kept token (or ask for one). */
async function ensureSession() {
  try {
    const s = await api.get("/health");
    if (!s.token_required || !token()) return;
    await signIn(token());
  } catch (err) {
    if (err.status === 401) setToken(""); // a kept token that is no longer the service's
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
window.addEventListener("DOMContentLoaded", async () => {
  await ensureSession();
  route();
  health();
  setInterval(health, 5000);
});
