// Training curves as SVG, drawn here in plot.js's style (no plotting library): the training loss
// per optimizer step (a model's loss_curve, one point per loss_curve_every steps) and the train /
// validation L1 per epoch (its history). One model's page, a running train job (its curve grows:
// the x axis spans the planned steps) and the comparison of models (one colour per model) share it.
import { h, fmtNum } from "./util.js";

/** One colour per model in a comparison (plot.js's variant colours first, then more). */
export const PALETTE = ["#1f77b4", "#e8710a", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#17becf",
  "#6b7280", "#bcbd22"];
const W = 520, H = 300, M = { left: 56, right: 16, top: 30, bottom: 46 };
const MAX_DOTS = 80; // a series with more points is drawn as a line only

/** [[step, loss]]: point k is the mean loss of steps (k-1)·every+1 .. k·every, drawn at k·every. */
export function lossPoints(curve, every = 10) {
  return (curve || []).map((v, k) => [(k + 1) * (every || 10), v]).filter(([, v]) => Number.isFinite(v));
}

/** [[epoch, value]] of one history field (epochs without it left out). */
export function epochPoints(history, key) {
  return (history || []).filter((r) => Number.isFinite(r[key])).map((r) => [r.epoch, r[key]]);
}

/** A step of 1, 2 or 5 x 10^k giving about ``n`` ticks over ``span``. */
function niceStep(span, n = 5) {
  if (!(span > 0)) return 1;
  const raw = span / n, mag = 10 ** Math.floor(Math.log10(raw));
  const f = raw / mag;
  return (f < 1.5 ? 1 : f < 3.5 ? 2 : f < 7.5 ? 5 : 10) * mag;
}

function ticks(lo, hi, n = 5) {
  const step = niceStep(hi - lo, n);
  const out = [];
  for (let t = Math.ceil(lo / step - 1e-9) * step; t <= hi + step * 1e-9; t += step) out.push(+t.toPrecision(12));
  return { step, values: out };
}

const tickText = (v, step) => (step >= 1 ? String(Math.round(v)) : v.toFixed(Math.min(4, Math.ceil(-Math.log10(step)))));

/**
 * An SVG line plot.
 *   series: [{name, color, points: [[x, y]], dash?, key?}] (key: data-series, e.g. a model id)
 *   xMax / xMin: the x axis' extent (default: the points'); yMin 0 unless the data go below.
 * Each series is a <g class="series"> with a <path class="line" data-points=n> and, up to
 * MAX_DOTS points, a <circle class="point"> per point with its value as a title.
 */
export function curvePlot({ id, title, subtitle = "", xLabel, yLabel, series, xMin, xMax, empty = "no points yet" }) {
  const all = series.flatMap((s) => s.points);
  const svg = h("svg:svg", { viewBox: `0 0 ${W} ${H}`, role: "img", class: "curve-plot", id,
    "aria-labelledby": `${id}-title ${id}-desc`, "data-series": series.length });
  svg.append(h("svg:title", { id: `${id}-title` }, `${title}${subtitle ? ` (${subtitle})` : ""}`));
  const descEl = h("svg:desc", { id: `${id}-desc` });
  svg.append(descEl);
  const x0 = xMin ?? Math.min(0, ...all.map((p) => p[0]));
  let x1 = Math.max(xMax ?? -Infinity, ...all.map((p) => p[0]));
  if (!Number.isFinite(x1) || x1 <= x0) x1 = x0 + 1;
  const ys = all.map((p) => p[1]);
  const y0 = Math.min(0, ...ys);
  let y1 = ys.length ? Math.max(...ys) * 1.08 : 1;
  if (!(y1 > y0)) y1 = y0 + 1;
  const yt = ticks(y0, y1), xt = ticks(x0, x1, 6);
  y1 = Math.max(y1, yt.values.at(-1) ?? y1);
  const px = (v) => M.left + ((v - x0) / (x1 - x0)) * (W - M.left - M.right);
  const py = (v) => M.top + (1 - (v - y0) / (y1 - y0)) * (H - M.top - M.bottom);
  for (const t of yt.values) {
    svg.append(h("svg:line", { x1: M.left, x2: W - M.right, y1: py(t), y2: py(t), stroke: "#e5e7eb" }),
      h("svg:text", { x: M.left - 8, y: py(t) + 4, "text-anchor": "end", "font-size": 11, fill: "#4b5563" },
        tickText(t, yt.step)));
  }
  for (const t of xt.values) {
    svg.append(h("svg:line", { x1: px(t), x2: px(t), y1: H - M.bottom, y2: H - M.bottom + 5, stroke: "#6b7280" }),
      h("svg:text", { x: px(t), y: H - M.bottom + 18, "text-anchor": "middle", "font-size": 11, fill: "#4b5563" },
        tickText(t, xt.step)));
  }
  svg.append(
    h("svg:line", { x1: M.left, x2: W - M.right, y1: H - M.bottom, y2: H - M.bottom, stroke: "#6b7280" }),
    h("svg:line", { x1: M.left, x2: M.left, y1: M.top, y2: H - M.bottom, stroke: "#6b7280" }),
    h("svg:text", { x: (M.left + W - M.right) / 2, y: H - 8, "text-anchor": "middle", "font-size": 12, fill: "#111827" },
      xLabel),
    h("svg:text", { x: 14, y: (M.top + H - M.bottom) / 2, "text-anchor": "middle", "font-size": 12, fill: "#111827",
      transform: `rotate(-90 14 ${(M.top + H - M.bottom) / 2})` }, yLabel),
    h("svg:text", { x: M.left, y: 18, "font-size": 14, "font-weight": 600, fill: "#111827" }, title,
      subtitle ? h("svg:tspan", { "font-weight": 400, fill: "#6b7280", "font-size": 12 }, `  ${subtitle}`) : null));
  const desc = [];
  for (const s of series) {
    if (!s.points.length) continue;
    const g = h("svg:g", { class: "series", "data-series": s.key ?? s.name, "data-name": s.name });
    const d = s.points.map(([x, y], i) => `${i ? "L" : "M"}${px(x).toFixed(1)},${py(y).toFixed(1)}`).join(" ");
    g.append(h("svg:path", { d, fill: "none", stroke: s.color, "stroke-width": 2, "stroke-dasharray": s.dash,
      "stroke-linejoin": "round", class: "line", "data-points": s.points.length }));
    if (s.points.length <= MAX_DOTS) {
      for (const [x, y] of s.points) {
        g.append(h("svg:circle", { cx: px(x), cy: py(y), r: 3, fill: s.dash ? "#fff" : s.color, stroke: s.color,
          "stroke-width": 1.5, class: "point", "data-x": x, "data-y": y },
        h("svg:title", {}, `${s.name}: ${fmtNum(y, 4)} at ${x}`)));
      }
    }
    const last = s.points.at(-1);
    desc.push(`${s.name}: ${s.points.length} points, last ${fmtNum(last[1], 4)} at ${last[0]}`);
    svg.append(g);
  }
  if (!desc.length) {
    svg.append(h("svg:text", { x: (M.left + W - M.right) / 2, y: (M.top + H - M.bottom) / 2, "text-anchor": "middle",
      "font-size": 13, fill: "#6b7280", class: "no-points" }, empty));
  }
  descEl.textContent = desc.join("; ") || empty;
  return svg;
}

/** The legend of a plot's series (a dashed swatch for a dashed series). */
export function curveLegend(series, label = "Legend") {
  return h("div", { class: "legend", "aria-label": label },
    series.map((s) => h("span", { "data-series": s.key ?? s.name }, h("i", {
      style: s.dash ? `background:repeating-linear-gradient(90deg,${s.color} 0 4px,transparent 4px 7px)`
        : `background:${s.color}`,
    }), s.name)));
}

/** A plot with its legend in a figure (the .plot frame of plot.js's pages). */
export function curveFigure(opts, caption) {
  return h("figure", { class: "plot", style: "margin:0", "data-plot": opts.id },
    curveLegend(opts.series, `Legend of ${opts.title}`), curvePlot(opts),
    h("figcaption", { class: "sr-only" }, caption || opts.title));
}

/** The two plots of one training run: the loss per step, the train and val L1 per epoch.
 * ``run``: {loss_curve, loss_curve_every, history, epochs?, steps_total?}; with epochs and
 * steps_total (a live job) the x axes span the planned run. */
export function trainingFigures(run, idPrefix, { color = PALETTE[0], valColor = PALETTE[1] } = {}) {
  const loss = lossPoints(run.loss_curve, run.loss_curve_every);
  const train = epochPoints(run.history, "train_l1"), val = epochPoints(run.history, "val_l1");
  const epochSeries = [{ name: "train L1", color, points: train, key: "train_l1" }];
  if (val.length) {
    epochSeries.push({ name: "validation L1", color: valColor, points: val, key: "val_l1" });
  }
  return h("div", { class: "plots curves" },
    curveFigure({ id: `${idPrefix}-loss`, title: "Training loss", subtitle: `mean of every ${run.loss_curve_every || 10} steps`,
      xLabel: "optimizer step", yLabel: "L1 loss [m]", xMax: run.steps_total || undefined,
      series: [{ name: "training loss", color, points: loss, key: "loss" }] }),
    curveFigure({ id: `${idPrefix}-epochs`, title: "L1 per epoch", subtitle: "waypoint L1",
      xLabel: "epoch", yLabel: "L1 [m]", xMin: 0, xMax: run.epochs || undefined, series: epochSeries }));
}
