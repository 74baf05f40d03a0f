// Success vs data budget: one SVG per Table 1 suite, one line per variant with ±std error bars,
// drawn here (no plotting library). Follows the Results page's filters.
import { getMeta } from "./app.js";
import { fetchRuns, filterRuns, loadSettings, suiteOrder, tableOf, variantOrder } from "./results.js";
import { h, clear, store, stats, distinct, fmt1, emptyState, errorBox } from "./util.js";

export const COLORS = {
  ego: "#6b7280", lbw: "#1f77b4", "lbw-early": "#2ca02c", "lbw-late": "#e8710a", expert: "#111827",
};
const EXTRA = ["#9467bd", "#8c564b", "#e377c2", "#17becf"];
const W = 520, H = 340, M = { left: 52, right: 16, top: 30, bottom: 46 };

export async function renderPlot(root) {
  root.append(h("h1", { text: "Success vs data budget" }),
    h("p", { class: "sub" }, "Table 1's runs: mean success % over seeds with ±1 std error bars, per suite. "
      + "The plot follows the filters of the Results page."));
  const body = h("div", {}, h("p", { class: "muted", text: "Loading…" }));
  root.append(body);
  let meta, runs;
  try {
    [meta, runs] = await Promise.all([getMeta(), fetchRuns()]);
  } catch (err) {
    clear(body).append(errorBox(err));
    return null;
  }
  const settings = loadSettings();
  const shown = filterRuns(runs, settings.exclude);
  const t1 = shown.filter((r) => tableOf(r) === "table1" && r.budget !== null);
  clear(body);
  if (!t1.length) {
    body.append(emptyState("Nothing to plot yet", h("p", {}, runs.length
      ? "No Table 1 runs pass the Results page's filters." : "Launch an ablation; its Table 1 runs are plotted here."),
    h("a", { class: "btn", href: runs.length ? "#/results" : "#/launch" }, runs.length ? "Results" : "Launch")));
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
    h("span", {}, h("i", { style: "background:repeating-linear-gradient(90deg,#111 0 4px,transparent 4px 7px)" }),
      "Expert"));
  const plots = h("div", { class: "plots" });
  for (const suite of suiteOrder(distinct(t1, "suite"))) {
    const expert = shown.filter((r) => tableOf(r) === "expert" && r.suite === suite);
    plots.append(h("figure", { class: "plot", style: "margin:0" },
      suitePlot(suite, t1.filter((r) => r.suite === suite), expert, variants, color, meta, paperOn),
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

function suitePlot(suite, runs, expert, variants, color, meta, paperOn) {
  const budgets = distinct(runs, "budget").filter((b) => b !== null);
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
  // expert reference
  if (expert.length) {
    const s = stats(expert);
    svg.append(h("svg:line", { x1: M.left, x2: W - M.right, y1: y(s.mean), y2: y(s.mean), stroke: COLORS.expert,
      "stroke-dasharray": "4 3", "stroke-width": 1.2 }, h("svg:title", {}, `Expert: ${fmt1(s.mean)} %`)),
    h("svg:text", { x: W - M.right - 2, y: y(s.mean) - 4, "text-anchor": "end", "font-size": 10, fill: COLORS.expert },
      `expert ${fmt1(s.mean)}`));
    desc.push(`expert ${fmt1(s.mean)}`);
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
    const pts = budgets.map((b) => [b, stats(runs.filter((r) => r.variant === v && r.budget === b))])
      .filter(([, s]) => s.n > 0).sort((a, b) => a[0] - b[0]);
    if (!pts.length) return;
    const g = h("svg:g", { class: "series", "data-variant": v });
    const dx = (i - (variants.length - 1) / 2) * 3; // dodge error bars of equal budgets
    g.append(h("svg:polyline", { points: pts.map(([b, s]) => `${x.f(b) + dx},${y(s.mean)}`).join(" "), fill: "none",
      stroke: c, "stroke-width": 2.2 }));
    for (const [b, s] of pts) {
      const cx = x.f(b) + dx, lo = y(Math.max(0, s.mean - s.std)), hi = y(Math.min(100, s.mean + s.std));
      g.append(h("svg:line", { x1: cx, x2: cx, y1: lo, y2: hi, stroke: c, "stroke-width": 1.4, class: "errorbar" }),
        h("svg:line", { x1: cx - 4, x2: cx + 4, y1: lo, y2: lo, stroke: c, "stroke-width": 1.4 }),
        h("svg:line", { x1: cx - 4, x2: cx + 4, y1: hi, y2: hi, stroke: c, "stroke-width": 1.4 }),
        h("svg:circle", { cx, cy: y(s.mean), r: 4, fill: c, class: "point", "data-budget": b, "data-mean": s.mean,
          "data-std": s.std },
        h("svg:title", {}, `${meta.variant_names[v] || v}, ${b} min: ${fmt1(s.mean)} ± ${fmt1(s.std)} % (n=${s.n})`)));
      desc.push(`${v} at ${b} min ${fmt1(s.mean)} ± ${fmt1(s.std)}`);
    }
    svg.append(g);
  });
  descEl.textContent = desc.join("; ");
  return svg;
}
