// Launch: an ablation spec as a form (or as JSON, or a preset), checked here and again by the API
// (whose 422 message, naming the field, is shown), POSTed to /api/ablations; then its jobs.
import { api } from "./api.js";
import { getMeta, go } from "./app.js";
import { h, clear, errorBox } from "./util.js";

const LIST_FIELDS = ["budgets", "seeds", "refurbish", "wp_noise"];

/** "60, 30 10" -> ["60", "30", "10"] */
const items = (text) => text.split(/[\s,;]+/).filter(Boolean);

/** Parse and check the form's values; returns {spec, errors: {field: message}}. */
export function readForm(form, meta) {
  const errors = {};
  const spec = {};
  const checked = (name) => [...form.querySelectorAll(`input[name="${name}"]:checked`)].map((e) => e.value);
  spec.variants = checked("variants");
  if (!spec.variants.length) errors.variants = "pick at least one variant";
  spec.suites = checked("suites");
  if (!spec.suites.length) errors.suites = "pick at least one suite";
  const num = (name, test, message, { int = false, none = false } = {}) => {
    const raw = items(form.elements[name].value);
    if (!raw.length) {
      errors[name] = "give at least one value";
      return [];
    }
    const out = [];
    for (const r of raw) {
      if (none && /^(none|null|off)$/i.test(r)) {
        out.push(null);
        continue;
      }
      const v = Number(r);
      if (!Number.isFinite(v) || (int && !Number.isInteger(v)) || !test(v)) {
        errors[name] = `${JSON.stringify(r)}: ${message}`;
        return [];
      }
      out.push(v);
    }
    if (new Set(out.map(String)).size !== out.length) errors[name] = "values repeat";
    return out;
  };
  spec.budgets = num("budgets", (v) => v > 0, "every budget must be a positive number of minutes");
  spec.seeds = num("seeds", (v) => v >= 0, "seeds are whole numbers >= 0", { int: true });
  spec.refurbish = num("refurbish", (v) => v >= 0 && v <= 1, "every beta must be in [0, 1] (or none)", { none: true });
  spec.wp_noise = num("wp_noise", (v) => v >= 0, "every noise must be >= 0 m");
  for (const [name, label] of [["episodes", "episodes"], ["sample_budget", "samples"]]) {
    const raw = form.elements[name].value.trim();
    if (raw === "") spec[name] = null;
    else if (!/^\d+$/.test(raw) || Number(raw) < 1) errors[name] = `${label} must be a whole number >= 1 (or empty)`;
    else spec[name] = Number(raw);
  }
  spec.town = form.elements.town.value.trim();
  if (!spec.town) errors.town = "give the training town";
  spec.traffic = form.elements.traffic.value;
  spec.validate_models = form.elements.validate_models.checked;
  spec.expert = form.elements.expert.checked;
  spec.oracle = form.elements.oracle.checked;
  const name = form.elements.name.value.trim();
  if (name.length > 200) errors.name = "at most 200 characters";
  for (const v of spec.variants) if (!meta.variants.includes(v)) errors.variants = `unknown variant ${v}`;
  return { spec, name, errors };
}

export async function renderLaunch(root, { query }) {
  root.append(h("h1", { text: "Launch an ablation" }),
    h("p", { class: "sub" }, "Variants × budgets × seeds × (β × noise) × suites become collect → train → bench jobs; "
      + "steps that already ran are reused."));
  let meta;
  try {
    meta = await getMeta();
  } catch (err) {
    root.append(errorBox(err));
    return null;
  }
  const d = meta.spec_defaults;
  const status = h("div", { id: "launch-status", "aria-live": "assertive" });
  const field = (name, label, input, hint) => h("label", { class: "field", "data-field": name },
    h("span", { text: label }), input, hint ? h("span", { class: "hint", id: `${name}-hint` }, hint) : null,
    h("span", { class: "err", id: `${name}-err` }));
  const group = (name, label, values, chosen, names = {}) => h("fieldset", { class: "chips field", "data-field": name,
    "aria-describedby": `${name}-err` }, h("legend", { text: label }),
  values.map((v) => h("label", {}, h("input", { type: "checkbox", name, value: v, checked: chosen.includes(v) }),
    names[v] ? `${names[v]} (${v})` : v)), h("span", { class: "err", id: `${name}-err` }));
  const text = (name, value, attrs = {}) => h("input", { type: "text", name, id: `f-${name}`, value,
    "aria-describedby": `${name}-hint ${name}-err`, autocomplete: "off", ...attrs });
  const presetSelect = h("select", { id: "f-preset", name: "preset" }, h("option", { value: "" }, "custom spec"),
    Object.keys(meta.presets).map((p) => h("option", { value: p }, `preset: ${p}`)));
  const form = h("form", { id: "launch-form", novalidate: "", class: "panel" },
    h("div", { class: "row", style: "margin-bottom:1em" },
      field("preset", "Start from", presetSelect, "a preset submits as is unless you edit the form"),
      field("name", "Name", text("name", "", { placeholder: "e.g. lbw vs ego at 10 min" }))),
    h("div", { class: "grid-form" },
      group("variants", "Variants", meta.variants, ["ego"], meta.variant_names),
      group("suites", "Suites", meta.suites, ["nc-regular"], meta.suite_names),
      field("budgets", "Data budgets [min]", text("budgets", "10"), "minutes of ego driving, e.g. 60, 30, 10"),
      field("seeds", "Training seeds", text("seeds", "0"), "whole numbers, e.g. 0, 1, 2"),
      field("refurbish", "Refurbish β", text("refurbish", "none"), "none (off), or values in [0, 1]"),
      field("wp_noise", "Waypoint noise [m]", text("wp_noise", "0"), "noise on LbW labels, >= 0"),
      field("episodes", "Episodes per suite", h("input", { type: "number", name: "episodes", id: "f-episodes", min: 1,
        step: 1, placeholder: "all (50)", "aria-describedby": "episodes-hint episodes-err" }), "first N episodes; empty: the whole suite"),
      field("sample_budget", "Training samples", h("input", { type: "number", name: "sample_budget", id: "f-sample_budget",
        min: 1, step: 1, placeholder: "default", "aria-describedby": "sample_budget-hint sample_budget-err" }), "per model; empty: the default"),
      field("town", "Training town", text("town", d.town)),
      field("traffic", "Training traffic", h("select", { name: "traffic", id: "f-traffic" },
        meta.traffic.map((t) => h("option", { value: t, selected: t === d.traffic ? "" : null }, t)))),
      h("div", { class: "field" }, h("span", { text: "Options" }),
        h("label", { class: "switch" }, h("input", { type: "checkbox", name: "validate_models", id: "f-validate_models",
          checked: d.validate_models }), "measure val L1 on the held-out validation collection"),
        h("label", { class: "switch" }, h("input", { type: "checkbox", name: "expert", id: "f-expert", checked: d.expert }),
          "bench the expert (reference row)"),
        h("label", { class: "switch", title: "true-route waypoints at the expert's speeds through the learned agent's "
          + "controller: what the controller alone costs" }, h("input", { type: "checkbox", name: "oracle", id: "f-oracle",
          checked: d.oracle !== false }), "bench the oracle (reference row)"))),
    h("p", { class: "muted small", id: "launch-size" }),
    h("div", { class: "row", style: "align-items:center" },
      h("button", { type: "submit", id: "launch-submit" }, "Launch"),
      h("button", { type: "button", class: "ghost", id: "launch-tiny", onclick: () => fill(form, tinySpec()) },
        "Fill a tiny spec"),
      h("span", { class: "muted small" }, "The API checks the spec again and names any field it refuses.")));
  // the JSON editor: every AblationSpec field, including those the form leaves out (noise_study, ...)
  const json = h("textarea", { id: "launch-json", rows: 14, class: "mono", spellcheck: "false",
    "aria-describedby": "json-err" });
  const jsonForm = h("form", { id: "launch-json-form", class: "panel", novalidate: "" },
    h("label", { class: "field" }, h("span", { text: "AblationSpec as JSON" }), json,
      h("span", { class: "hint" }, "Sent as {\"spec\": …}; see /docs for the schema."), h("span", { class: "err", id: "json-err" })),
    h("div", { class: "row" }, h("button", { type: "submit", id: "launch-json-submit" }, "Launch JSON spec"),
      h("button", { type: "button", class: "ghost", onclick: () => { json.value = JSON.stringify(readForm(form, meta).spec, null, 1); } },
        "Copy from the form")));
  const tokenInput = h("input", { type: "password", id: "api-token", autocomplete: "off",
    value: localStorage.getItem("lbw.token") || "", placeholder: "only when LBW_API_TOKEN is set",
    onchange: (e) => localStorage.setItem("lbw.token", e.target.value.trim()) });
  root.append(status, form,
    h("details", {}, h("summary", {}, "Edit the spec as JSON"), jsonForm),
    h("details", {}, h("summary", {}, "API token"), h("div", { class: "panel" },
      h("label", { class: "field" }, h("span", { text: "The service's API token (LBW_API_TOKEN), kept in this browser" }), tokenInput))));

  let preset = "";
  const size = () => {
    const { spec } = readForm(form, meta);
    const runs = spec.variants.length * spec.budgets.length * spec.seeds.length * spec.suites.length
      * spec.refurbish.length * spec.wp_noise.length;
    form.querySelector("#launch-size").textContent = preset
      ? `Preset ${preset} (${describe(meta.presets[preset])}).`
      : `${runs} bench run${runs === 1 ? "" : "s"} of learned agents${spec.expert ? ` + ${spec.suites.length} expert` : ""}`
        + `${spec.oracle ? ` + ${spec.suites.length} oracle` : ""}.`;
  };
  presetSelect.addEventListener("change", () => {
    preset = presetSelect.value;
    if (preset) fill(form, meta.presets[preset]);
    presetSelect.value = preset;
    size();
  });
  form.addEventListener("input", (e) => {
    if (e.target !== form && e.target !== presetSelect && e.target.name !== "name" && preset) {
      preset = "";
      presetSelect.value = "";
    }
    size();
  });
  if (query.get("tiny")) fill(form, tinySpec());
  size();

  const showErrors = (errors) => {
    for (const el of form.querySelectorAll("[aria-invalid]")) el.removeAttribute("aria-invalid");
    for (const el of form.querySelectorAll(".err")) el.textContent = "";
    for (const [name, message] of Object.entries(errors)) {
      const err = form.querySelector(`#${name}-err`);
      if (err) err.textContent = message;
      const input = form.querySelector(`[name="${name}"]`);
      if (input) input.setAttribute("aria-invalid", "true");
      const fs = form.querySelector(`fieldset[data-field="${name}"]`);
      if (fs) fs.setAttribute("aria-invalid", "true");
    }
  };

  async function submit(body) {
    clear(status);
    const button = form.querySelector("#launch-submit");
    button.disabled = true;
    try {
      const ablation = await api.post("/ablations", body);
      status.append(h("div", { class: "alert ok" }, `Ablation ${ablation.id} queued with ${ablation.jobs.length} steps.`));
      go("jobs", { ablation: ablation.id });
    } catch (err) {
      const fields = apiFields(err);
      showErrors(fields);
      status.append(h("div", { class: "alert error", role: "alert", id: "launch-error" },
        h("strong", {}, err.status === 422 ? "The API refused the spec: " : err.status === 401 ? "Not allowed: " : ""),
        err.message, err.status === 401 ? " Set the token under “API token” below." : ""));
      status.scrollIntoView({ block: "nearest" });
    } finally {
      button.disabled = false;
    }
  }

  form.addEventListener("submit", (e) => {
    e.preventDefault();
    const name = form.elements.name.value.trim();
    if (preset) {
      submit({ preset, name });
      return;
    }
    const { spec, errors } = readForm(form, meta);
    showErrors(errors);
    clear(status);
    const bad = Object.keys(errors);
    if (bad.length) {
      status.append(h("div", { class: "alert error", role: "alert", id: "launch-error" },
        `Fix ${bad.length} field${bad.length === 1 ? "" : "s"}: ${bad.join(", ")}.`));
      const first = form.querySelector(`[name="${bad[0]}"]`);
      if (first) first.focus();
      return;
    }
    submit({ spec, name });
  });
  jsonForm.addEventListener("submit", (e) => {
    e.preventDefault();
    const err = jsonForm.querySelector("#json-err");
    let spec;
    try {
      spec = JSON.parse(json.value);
    } catch (ex) {
      err.textContent = `not valid JSON: ${ex.message}`;
      json.setAttribute("aria-invalid", "true");
      return;
    }
    err.textContent = "";
    json.removeAttribute("aria-invalid");
    submit({ spec, name: form.elements.name.value.trim() });
  });
  return null;
}

/** {"budgets": message} from a 422 whose detail locates fields as ["body", "spec", "budgets", 0]. */
function apiFields(err) {
  const out = {};
  const detail = err.body && Array.isArray(err.body.detail) ? err.body.detail : [];
  for (const d of detail) {
    const loc = (d.loc || []).filter((p) => p !== "body" && p !== "spec");
    if (loc.length && typeof loc[0] === "string") out[loc[0]] = `${d.msg} (API)`;
  }
  return out;
}

function describe(spec) {
  return `${spec.variants.join(", ")} · budgets ${spec.budgets.join(", ")} · seeds ${spec.seeds.join(", ")} · `
    + `${spec.suites.length} suites · ${spec.episodes ?? "all"} episodes`;
}

export function tinySpec() {
  return { variants: ["ego"], budgets: [0.1], seeds: [0], suites: ["nc-empty"], episodes: 1, sample_budget: 64,
    validate_models: false, expert: true, oracle: true, refurbish: [null], wp_noise: [0] };
}

/** Put a spec's values into the form. */
export function fill(form, spec) {
  for (const name of ["variants", "suites"]) {
    for (const el of form.querySelectorAll(`input[name="${name}"]`)) el.checked = (spec[name] || []).includes(el.value);
  }
  for (const name of LIST_FIELDS) {
    if (spec[name]) form.elements[name].value = spec[name].map((v) => (v === null ? "none" : v)).join(", ");
  }
  for (const name of ["episodes", "sample_budget"]) form.elements[name].value = spec[name] ?? "";
  if (spec.town) form.elements.town.value = spec.town;
  if (spec.traffic) form.elements.traffic.value = spec.traffic;
  for (const name of ["validate_models", "expert", "oracle"]) if (name in spec) form.elements[name].checked = !!spec[name];
  form.dispatchEvent(new Event("input"));
}
