// Success vs data budget: one SVG per Table 1 suite, one line per variant with 95 % CI error bars,
// the expert and the oracle as reference lines, drawn here (no plotting library). Follows the
// Results page's filters (the seed filter through the API, as there).
import { getMeta } from "./app.js";
import { REFERENCES, cellShown, fetchResults, loadSettings, suiteOrder, variantOrder } from "./results.js";
import { h, clear, store, distinct, fmt1, fmtCI, emptyState, errorBox } from "./util.js";

export const COLORS = {
  ego: "#6b7280", lbw: "#1f77b4", "lbw-early": "#2ca02c", "lbw-late": "#e8710a", expert: "#111827",
  oracle: "#7c3aed",
};
const DASHES = { expert: "4 3", oracle: "1 3" };
const EXTRA = ["#9467bd", "#8c564b", "#e377c2", "#17becf"];
const W = 520, H = 340, M = { left: 52, right: 16, top: 30, bottom: 46 };

export async function renderPlot(root) {
  root.append(h("h1", { text: "Success vs data budget" }),
    h("p", { class: "sub" }, "Table 1's cells: mean success % over seeds with 95 % bootstrap CI error bars (over "
      + "episodes and seeds), per suite; the expert and the oracle dashed. The plot follows the filters of the "
      + "Results page."));
  const body = h("div", {}, h("p", { class: "muted", text: "Loading…" }));
  root.append(body);
  const settings = loadSettings();
  let meta, data;
  try {
    [meta, data] = await Promise.all([getMeta(), fetchResults(settings.exclude)]);
  } catch (err) {
    clear(body).append(errorBox(err));
    return null;
  }
  const shown = data.cells.filter((c) => cellShown(c, settings.exclude));
  const t1 = shown.filter((c) => c.table === "table1" && c.budget !== null);
  clear(body);
  if (!t1.length) {
    const any = data.runs.length > 0;
    body.append(emptyState("Nothing to plot yet", h("p", {}, any
      ? "No Table 1 runs pass the Results page's filters." : "Launch an ablation; its Table 1 runs are plotted here."),
    h("a", { class: "btn", href: any ? "#/results" : "#/launch" }, any ? "Results" : "Launch")));
    return null;
  }
  const paperOn = store.get("plot.paper", false);
  const variants = variantOrder(distinct(t1, "variant"), meta.variants);
  const color = (v, i) => COLORS[v] || EXTRA[i % EXTRA.length];
  const toggle = h("label", { class: "switch" }, h("input", {
    type: "checkbox", id: "plot-paper", checked: paperOn,
    onchange: (e) => { store.set("plot.paper", e.target.checked); clear(root); renderPlot(root); },
  }), "Overlay the paper's numbers (dashed)");
  const legend = h("div", { class: "legend", "aria-label": "Legend" },
    variants.map((v, i) => h("span", {}, h("i", { style: `background:${color(v, i)}` }), meta.variant_names[v] || v)),
    REFERENCES.map((ref) => h("span", {}, h("i", {
      style: `background:repeating-linear-gradient(90deg,${COLORS[ref]} 0 ${ref === "oracle" ? 2 : 4}px,`
        + `transparent ${ref === "oracle" ? 2 : 4}px 7px)`,
    }), meta.variant_names[ref] || ref)));
  const plots = h("div", { class: "plots" });
  for (const suite of suiteOrder(distinct(t1, "suite"), meta.suite_order)) {
    const refs = shown.filter((c) => REFERENCES.includes(c.table) && c.suite === suite);
    plots.append(h("figure", { class: "plot", style: "margin:0" },
      suitePlot(suite, t1.filter((c) => c.suite === suite), refs, variants, color, meta, paperOn),
      h("figcaption", { class: "sr-only" }, `Success percent against data budget for ${suite}`)));
  }
  body.append(h("div", { class: "row", style: "align-items:center" }, toggle), legend, plots);
  return null;
}

/** The x axis: log when the budgets span a decade or more, else linear from 0. */
function xScale(budgets) {
  const lo = Math.min(...budgets), hi = Math.max(...budgets);
  const x0 = M.left, x1 = W - M.right;
  if (budgets.length > 1 && lo > 0 && hi / lo >= 10) {
    const a = Math.log10(lo) - 0.15, b = Math.log10(hi) + 0.15;
    return { f: (v) => x0 + ((Math.log10(v) - a) / (b - a)) * (x1 - x0), log: true };
  }
  const b = hi * 1.1 || 1;
  return { f: (v) => x0 + (v / b) * (x1 - x0), log: false };
}

function suitePlot(suite, cells, refs, variants, color, meta, paperOn) {
  const budgets = distinct(cells, "budget").filter((b) => b !== null);
  const paperBudgets = paperOn ? Object.keys(meta.paper.table1.ego || {}).map(Number) : [];
  const allBudgets = [...new Set([...budgets, ...(paperOn && meta.paper.table1.ego?.["60"]?.[suite] ? paperBudgets : [])])];
  const x = xScale(allBudgets);
  const y = (v) => M.top + (1 - v / 100) * (H - M.top - M.bottom);
  const name = meta.suite_names[suite] || suite;
  const svg = h("svg:svg", {
    viewBox: `0 0 ${W} ${H}`, role: "img", "aria-labelledby": `plot-${suite}-title plot-${suite}-desc`,
    "data-suite": suite, class: "budget-plot",
  });
  const desc = [];
  svg.append(h("svg:title", { id: `plot-${suite}-title` }, `${name} (${suite}): success % vs data budget`));
  const descEl = h("svg:desc", { id: `plot-${suite}-desc` });
  svg.append(descEl);
  // grid and axes
  for (let t = 0; t <= 100; t += 20) {
    svg.append(h("svg:line", { x1: M.left, x2: W - M.right, y1: y(t), y2: y(t), stroke: "#e5e7eb" }),
      h("svg:text", { x: M.left - 8, y: y(t) + 4, "text-anchor": "end", "font-size": 11, fill: "#4b5563" }, t));
  }
  for (const b of allBudgets.sort((p, q) => p - q)) {
    svg.append(h("svg:line", { x1: x.f(b), x2: x.f(b), y1: H - M.bottom, y2: H - M.bottom + 5, stroke: "#6b7280" }),
      h("svg:text", { x: x.f(b), y: H - M.bottom + 18, "text-anchor": "middle", "font-size": 11, fill: "#4b5563" },
        `${+b}`));
  }
  svg.append(
    h("svg:line", { x1: M.left, x2: W - M.right, y1: H - M.bottom, y2: H - M.bottom, stroke: "#6b7280" }),
    h("svg:line", { x1: M.left, x2: M.left, y1: M.top, y2: H - M.bottom, stroke: "#6b7280" }),
    h("svg:text", { x: (M.left + W - M.right) / 2, y: H - 8, "text-anchor": "middle", "font-size": 12, fill: "#111827" },
      `data budget [min of ego driving]${x.log ? " (log scale)" : ""}`),
    h("svg:text", { x: 14, y: (M.top + H - M.bottom) / 2, "text-anchor": "middle", "font-size": 12, fill: "#111827",
      transform: `rotate(-90 14 ${(M.top + H - M.bottom) / 2})` }, "success %"),
    h("svg:text", { x: M.left, y: 18, "font-size": 14, "font-weight": 600, fill: "#111827" }, `${name}`,
      h("svg:tspan", { "font-weight": 400, fill: "#6b7280", "font-size": 12 }, `  ${suite}`)));
  // the reference rows: the expert (privileged autopilot) and the oracle (the controller alone)
  for (const ref of refs) {
    const name = meta.variant_names[ref.table] || ref.table, c = COLORS[ref.table];
    const label = `${name} ${fmt1(ref.mean)}${ref.ci95 ? ` ${fmtCI(ref.ci95)}` : ""}`;
    const up = ref.table === "oracle" ? 12 : -4; // the oracle's label under its line, the expert's above
    svg.append(h("svg:line", { x1: M.left, x2: W - M.right, y1: y(ref.mean), y2: y(ref.mean), stroke: c,
      "stroke-dasharray": DASHES[ref.table], "stroke-width": 1.2, class: `reference ${ref.table}`,
      "data-mean": ref.mean }, h("svg:title", {}, `${label} %`)),
    h("svg:text", { x: W - M.right - 2, y: y(ref.mean) + up, "text-anchor": "end", "font-size": 10, fill: c },
      label.toLowerCase()));
    desc.push(label);
  }
  variants.forEach((v, i) => {
    const c = color(v, i);
    if (paperOn) {
      const pts = Object.entries(meta.paper.table1[v] || {}).map(([b, cells]) => [Number(b), cells[suite]])
        .filter(([, p]) => p).sort((a, b) => a[0] - b[0]);
      if (pts.length) {
        svg.append(h("svg:polyline", { points: pts.map(([b, p]) => `${x.f(b)},${y(p.mean)}`).join(" "), fill: "none",
          stroke: c, "stroke-width": 1.5, "stroke-dasharray": "6 4", opacity: 0.8, class: "paper-line" }));
        for (const [b, p] of pts) {
          svg.append(h("svg:circle", { cx: x.f(b), cy: y(p.mean), r: 3.5, fill: "#fff", stroke: c, "stroke-width": 1.5 },
            h("svg:title", {}, `paper, ${meta.variant_names[v] || v}, ${b} min: ${p.mean} ± ${p.std} %`)));
        }
      }
    }
    const pts = budgets.map((b) => [b, cells.find((c) => c.variant === v && c.budget === b)])
      .filter(([, cell]) => cell && cell.mean !== null).sort((a, b) => a[0] - b[0]);
    if (!pts.length) return;
    const g = h("svg:g", { class: "series", "data-variant": v });
    const dx = (i - (variants.length - 1) / 2) * 3; // dodge error bars of equal budgets
    g.append(h("svg:polyline", { points: pts.map(([b, cell]) => `${x.f(b) + dx},${y(cell.mean)}`).join(" "), fill: "none",
      stroke: c, "stroke-width": 2.2 }));
    for (const [b, cell] of pts) {
      // the 95 % CI; a cell without per-episode outcomes has none and gets ±1 std instead
      const [lo, hi] = cell.ci95 || [Math.max(0, cell.mean - cell.std), Math.min(100, cell.mean + cell.std)];
      const cx = x.f(b) + dx, y0 = y(lo), y1 = y(hi);
      const what = cell.ci95 ? `95 % CI ${fmtCI(cell.ci95)}` : `± ${fmt1(cell.std)} (no CI)`;
      g.append(h("svg:line", { x1: cx, x2: cx, y1: y0, y2: y1, stroke: c, "stroke-width": 1.4, class: "errorbar",
        "data-lo": lo, "data-hi": hi }),
      h("svg:line", { x1: cx - 4, x2: cx + 4, y1: y0, y2: y0, stroke: c, "stroke-width": 1.4 }),
      h("svg:line", { x1: cx - 4, x2: cx + 4, y1: y1, y2: y1, stroke: c, "stroke-width": 1.4 }),
      h("svg:circle", { cx, cy: y(cell.mean), r: 4, fill: c, class: "point", "data-budget": b, "data-mean": cell.mean,
        "data-std": cell.std, "data-ci-lo": cell.ci95 ? cell.ci95[0] : null, "data-ci-hi": cell.ci95 ? cell.ci95[1] : null },
      h("svg:title", {}, `${meta.variant_names[v] || v}, ${b} min: ${fmt1(cell.mean)} %, ${what} (n=${cell.n})`)));
      desc.push(`${v} at ${b} min ${fmt1(cell.mean)} ${what}`);
    }
    svg.append(g);
  });
  descEl.textContent = desc.join("; ");
  return svg;
}
