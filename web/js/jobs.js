// Jobs: the queue, live (polled every 2 s): ablations with their overall progress, every job with
// its status and progress, one job's details and log (fetched incrementally), a train job's
// training curve (growing while it runs: GET /api/jobs/{id}/curve), cancelling.
import { api } from "./api.js";
import { setQuery } from "./app.js";
import { trainingFigures } from "./curves.js";
import { h, clear, badge, progressBar, fmtTime, fmtDuration, emptyState, errorBox } from "./util.js";

const POLL_MS = 2000;
const PAGE = 100;
const STATUSES = ["queued", "running", "succeeded", "failed", "cancelled"];
const KINDS = ["ablation", "collect", "train", "bench"];
const TERMINAL = new Set(["succeeded", "failed", "cancelled"]);

export async function renderJobs(root, { query }) {
  const state = {
    ablation: query.get("ablation") || "", status: query.get("status") || "", kind: query.get("kind") || "",
    job: query.get("job") ? Number(query.get("job")) : null, page: Number(query.get("page") || 0),
    count: null, logOffset: 0, logJob: null, timer: null, busy: false, disposed: false,
    curve: null, // {job, data, missing, model} of the train job shown
  };
  const sync = () => setQuery({ ablation: state.ablation, status: state.status, kind: state.kind,
    job: state.job, page: state.page || "" });
  root.append(h("h1", { text: "Jobs" }),
    h("p", { class: "sub" }, "Collect, train and bench steps of every ablation, live. Select a job for its log."));
  const error = h("div", { "aria-live": "assertive" });
  const ablations = h("section", { "aria-label": "Ablations" });
  const select = (label, id, values, current) => h("label", { class: "field", style: "min-width:9em" },
    h("span", { text: label }),
    h("select", { id, onchange: (e) => { state[id.replace("filter-", "")] = e.target.value; state.page = 0; sync(); tick(true); } },
      h("option", { value: "" }, "any"), values.map((v) => h("option", { value: v, selected: v === current ? "" : null }, v))));
  const ablationSelect = h("input", {
    type: "number", id: "filter-ablation", min: 1, value: state.ablation, placeholder: "any", style: "width:7em",
    onchange: (e) => { state.ablation = e.target.value; state.page = 0; sync(); tick(true); },
  });
  const filters = h("div", { class: "row panel", role: "search", "aria-label": "Job filters" },
    select("Status", "filter-status", STATUSES, state.status), select("Kind", "filter-kind", KINDS, state.kind),
    h("label", { class: "field", style: "min-width:9em" }, h("span", { text: "Ablation" }), ablationSelect),
    h("div", { class: "field" }, h("span", { "aria-hidden": "true" }, "\u00a0"),
      h("button", { class: "ghost", onclick: () => { Object.assign(state, { ablation: "", status: "", kind: "", page: 0 });
        ablationSelect.value = ""; for (const s of filters.querySelectorAll("select")) s.value = ""; sync(); tick(true); } },
      "Clear filters")),
    h("p", { class: "muted small", id: "live", style: "margin-left:auto;align-self:center" }, "live · every 2 s"));
  const list = h("section", { "aria-label": "Job list" });
  const detail = h("section", { "aria-label": "Job details", id: "job-detail" });
  root.append(error, ablations, filters, h("div", { class: "split" }, list, detail));

  async function tick(force = false) {
    if (state.disposed || (state.busy && !force)) return;
    state.busy = true;
    try {
      await Promise.all([drawAblations(), drawList(), drawDetail()]);
      clear(error);
    } catch (err) {
      clear(error).append(errorBox(err));
    } finally {
      state.busy = false;
    }
  }

  async function drawAblations() {
    const rows = await api.get("/ablations", { limit: 6 });
    const shown = state.ablation ? rows.filter((a) => String(a.id) === state.ablation) : rows;
    if (state.ablation && !shown.length) {
      try {
        shown.push(await api.get(`/ablations/${state.ablation}`));
      } catch (err) {
        if (err.status !== 404) throw err;
      }
    }
    clear(ablations);
    if (!shown.length) return;
    ablations.append(h("h2", {}, state.ablation ? `Ablation ${state.ablation}` : "Recent ablations"),
      h("div", { class: "ablations" }, shown.map(ablationCard)));
  }

  function ablationCard(a) {
    const counts = {};
    for (const j of a.jobs) counts[j.status] = (counts[j.status] || 0) + 1;
    const job = a.job;
    return h("article", { class: "ablation", "data-ablation": a.id, "aria-current": String(state.ablation === String(a.id)) },
      h("header", {}, h("strong", {}, `#${a.id} ${a.name || (a.preset ? `preset ${a.preset}` : "ablation")}`), badge(job.status)),
      h("div", { class: "counts" }, `${a.jobs.length} steps: `
        + STATUSES.filter((s) => counts[s]).map((s) => `${counts[s]} ${s}`).join(", ")),
      progressBar(job.progress, job.status, `ablation ${a.id} progress`),
      h("div", { class: "counts", "data-role": "message" }, `${Math.round(100 * job.progress)} % · ${job.message || ""}`),
      h("div", { class: "row", style: "gap:.5em" },
        h("button", { class: "ghost", onclick: () => { state.ablation = String(a.id); ablationSelect.value = a.id; state.page = 0;
          sync(); tick(true); } }, "Its jobs"),
        h("a", { class: "btn ghost", href: `#/results?tab=table1` }, "Results"),
        TERMINAL.has(job.status) ? null : cancelButton(job.id, `Cancel ablation ${a.id}`)));
  }

  function cancelButton(id, label) {
    const btn = h("button", { class: "danger", "aria-label": label, "data-cancel": id }, "Cancel");
    let armed = null;
    btn.addEventListener("click", async () => {
      if (!armed) {
        btn.textContent = "Confirm cancel";
        armed = setTimeout(() => { armed = null; btn.textContent = "Cancel"; }, 4000);
        return;
      }
      clearTimeout(armed);
      btn.disabled = true;
      try {
        await api.post(`/jobs/${id}/cancel`);
        tick(true);
      } catch (err) {
        clear(error).append(errorBox(err.status === 401 ? new Error(`${err.message} — set the token on the Launch page.`) : err));
        btn.disabled = false;
      }
    });
    return btn;
  }

  async function drawList() {
    const params = { status: state.status, kind: state.kind, ablation: state.ablation };
    // newest first: the API lists by id, so page p is the p-th block of PAGE from the end
    const window = (count) => {
      const end = Math.max(0, count - state.page * PAGE);
      return { offset: Math.max(0, end - PAGE), limit: Math.max(1, Math.min(PAGE, end)) };
    };
    let data = await api.get("/jobs", { ...params, ...window(state.count ?? PAGE) });
    if (state.count !== data.count) {
      state.count = data.count;
      data = await api.get("/jobs", { ...params, ...window(data.count) });
    }
    const jobs = [...data.data].reverse();
    clear(list);
    const pages = Math.max(1, Math.ceil(data.count / PAGE));
    list.append(h("div", { class: "pager" },
      h("strong", {}, `${data.count} job${data.count === 1 ? "" : "s"}`),
      pages > 1 ? [
        h("button", { class: "ghost", disabled: state.page === 0 ? "" : null, onclick: () => { state.page -= 1; sync(); tick(true); } }, "Newer"),
        h("span", {}, `page ${state.page + 1} of ${pages}`),
        h("button", { class: "ghost", disabled: state.page >= pages - 1 ? "" : null, onclick: () => { state.page += 1; sync(); tick(true); } }, "Older"),
      ] : null));
    if (!jobs.length) {
      list.append(emptyState(data.count === 0 && !params.status && !params.kind && !params.ablation ? "No jobs yet" : "No jobs match",
        h("a", { class: "btn", href: "#/launch" }, "Launch an ablation")));
      return;
    }
    list.append(h("div", { class: "table-wrap" }, h("table", { class: "list", id: "jobs-table" },
      h("thead", {}, h("tr", {}, ["ID", "Kind", "Job", "Status", "Progress", "Tries", "Duration"]
        .map((c) => h("th", { scope: "col" }, c)))),
      h("tbody", {}, jobs.map((j) => h("tr", { "data-job": j.id, "data-status": j.status, class: j.id === state.job ? "selected" : "" },
        h("td", { class: "num" }, j.id),
        h("td", {}, j.kind),
        h("td", {}, h("button", { class: "link", onclick: () => { state.job = j.id; sync(); tick(true); },
          "aria-label": `Show job ${j.id}: ${j.label}` }, j.label || `${j.kind} ${j.id}`)),
        h("td", {}, badge(j.status)),
        h("td", {}, h("div", { class: "pcell" }, progressBar(j.progress, j.status, `job ${j.id} progress`),
          h("span", { class: "msg", title: j.message }, `${Math.round(100 * j.progress)} % ${j.message || ""}`))),
        h("td", { class: "num" }, `${j.attempts}/${j.max_attempts}`),
        h("td", {}, fmtDuration(j.started_at, j.finished_at))))))));
  }

  async function drawDetail() {
    if (!state.job) {
      clear(detail).append(h("div", { class: "panel muted" }, "Select a job to see its parameters, result and log."));
      return;
    }
    let job;
    try {
      job = await api.get(`/jobs/${state.job}`);
    } catch (err) {
      clear(detail).append(errorBox(err));
      return;
    }
    if (state.logJob !== job.id) {
      state.logJob = job.id;
      state.logOffset = 0;
      state.logText = "";
    }
    const [res, curve] = await Promise.all([api.raw(`/jobs/${job.id}/log`, { offset: state.logOffset }),
      job.kind === "train" ? fetchCurve(job) : null]);
    if (res.ok) {
      state.logText += await res.text();
      state.logOffset = Number(res.headers.get("X-Log-Size") || state.logOffset);
    }
    const oldPre = detail.querySelector("pre.log");
    const atBottom = !oldPre || oldPre.scrollTop + oldPre.clientHeight >= oldPre.scrollHeight - 4;
    const pre = h("pre", { class: "log", id: "job-log", tabindex: 0, "aria-label": `log of job ${job.id}` },
      state.logText || "(no log yet)");
    const open = new Set([...detail.querySelectorAll("details[open] > summary")].map((e) => e.textContent));
    clear(detail).append(h("div", { class: "panel" },
      h("div", { class: "row", style: "justify-content:space-between;align-items:baseline" },
        h("h2", { style: "margin:0" }, `Job ${job.id}: ${job.label || job.kind}`), badge(job.status)),
      progressBar(job.progress, job.status, `job ${job.id} progress`),
      h("p", { class: "small" }, `${Math.round(100 * job.progress)} % · ${job.message || "—"}`),
      h("dl", { class: "kv" },
        h("dt", {}, "kind"), h("dd", {}, job.kind),
        h("dt", {}, "key"), h("dd", { class: "mono" }, job.key || "–"),
        h("dt", {}, "ablation"), h("dd", {}, job.ablation_id ?? "–"),
        h("dt", {}, "depends on"), h("dd", {}, job.deps.length ? job.deps.map((d) => h("button", { class: "link",
          onclick: () => { state.job = d; sync(); tick(true); } }, `#${d} `)) : "–"),
        h("dt", {}, "attempts"), h("dd", {}, `${job.attempts} of ${job.max_attempts}`),
        h("dt", {}, "worker"), h("dd", {}, job.worker ? `${job.worker}${job.pid ? ` (pid ${job.pid})` : ""}` : "–"),
        h("dt", {}, "node"), h("dd", {}, job.node || "–"),
        h("dt", {}, "created"), h("dd", {}, fmtTime(job.created_at)),
        h("dt", {}, "started"), h("dd", {}, fmtTime(job.started_at)),
        h("dt", {}, "finished"), h("dd", {}, fmtTime(job.finished_at)),
        h("dt", {}, "heartbeat"), h("dd", {}, fmtTime(job.heartbeat))),
      TERMINAL.has(job.status) ? null : h("p", {}, cancelButton(job.id, `Cancel job ${job.id}`)),
      job.error ? h("div", { class: "alert error" }, h("strong", {}, "Error: "), job.error) : null,
      job.traceback ? h("details", {}, h("summary", {}, "Traceback"), h("pre", {}, job.traceback)) : null,
      h("details", {}, h("summary", {}, "Parameters"), h("pre", {}, JSON.stringify(job.params, null, 1))),
      job.result ? h("details", {}, h("summary", {}, "Result"), h("pre", {}, JSON.stringify(job.result, null, 1))) : null,
      curve ? curvePanel(job, curve) : null,
      h("h3", {}, "Log"), pre));
    for (const d of detail.querySelectorAll("details")) if (open.has(d.firstChild.textContent)) d.open = true;
    if (atBottom) pre.scrollTop = pre.scrollHeight;
  }

  /** The job's curve: asked again on every tick while it is live (or not started yet), then
   * kept; a service without the route (404) is asked once. A finished job's model, once. */
  async function fetchCurve(job) {
    if (!state.curve || state.curve.job !== job.id) state.curve = { job: job.id, data: null, missing: false, model: undefined };
    const c = state.curve;
    const settled = c.missing || (c.data && !c.data.live && TERMINAL.has(c.data.status));
    if (!settled) {
      try {
        c.data = await api.get(`/jobs/${job.id}/curve`);
      } catch (err) {
        if (err.status !== 404) throw err;
        c.missing = true;
      }
    }
    if (job.status === "succeeded" && c.model === undefined && job.ablation_id) {
      const models = await api.get("/models", { ablation: job.ablation_id, limit: 1000 });
      c.model = models.data.find((m) => m.key === job.key) || null;
    }
    return c;
  }

  function curvePanel(job, c) {
    const stages = c.data ? c.data.stages : [];
    const model = c.model ? h("a", { class: "btn ghost", href: `#/model/${c.model.id}`, id: "job-model" },
      `Model #${c.model.id}`) : null;
    const section = h("section", { id: "job-curve", "aria-label": `training curve of job ${job.id}`,
      "data-live": String(!!(c.data && c.data.live)) },
    h("div", { class: "row", style: "justify-content:space-between;align-items:baseline" },
      h("h3", {}, "Training curve"), h("span", { class: "muted small" },
        c.data && c.data.live ? "live · every 2 s" : c.missing ? "" : "final"), model));
    if (c.missing || !stages.length) {
      section.append(h("p", { class: "muted small" }, c.missing ? "This service has no curve route (GET /api/jobs/{id}/curve)."
        : TERMINAL.has(job.status) ? "No curve was reported for this job (a reused model, or one that never trained)."
          : "The curve appears once training has made its first steps."));
      return section;
    }
    for (const st of stages) {
      const done = (st.loss_curve || []).length * (st.loss_curve_every || 10);
      section.append(h("div", { class: "stage", "data-stage": st.stage },
        h("p", { class: "small" }, h("strong", {}, st.stage), ` · ${Math.min(done, st.steps_total || done)} of `
          + `${st.steps_total ?? "?"} steps · epoch ${(st.history || []).length} of ${st.epochs ?? "?"}`),
        trainingFigures(st, `job-${job.id}-${st.stage.replace(/\W+/g, "-")}`)));
    }
    return section;
  }

  await tick(true);
  state.timer = setInterval(() => { if (!document.hidden) tick(); }, POLL_MS);
  return { dispose: () => { state.disposed = true; clearInterval(state.timer); } };
}
