// Downloads of what a table shows: CSV (RFC 4180: comma-separated, CRLF line ends, a field with a
// comma, quote or line break quoted, quotes doubled) and JSON, made in the browser as Blob URLs.
//
// columns: [key, label?, get?] arrays (as results.js's RUN_COLUMNS), {key, label, value} objects or
// field names; get / value (row) -> the cell's value, else row[key]. The header row holds the keys
// (the API's field names), so a file reads back into the same names whatever the page calls them.

/** Columns in one shape: {key, label, value(row)}. */
export function normalizeColumns(columns) {
  return columns.map((c) => {
    if (typeof c === "string") return { key: c, label: c, value: (r) => r[c] };
    if (Array.isArray(c)) {
      const [key, label, get] = c;
      return { key, label: label ?? key, value: typeof get === "function" ? get : (r) => r[key] };
    }
    return { key: c.key, label: c.label ?? c.key, value: typeof c.value === "function" ? c.value : (r) => r[c.key] };
  });
}

/** One CSV field: numbers as they are, null and undefined empty, objects as JSON; a text that a
 * spreadsheet would run as a formula (=, +, -, @ first, and not a number) gets a leading ' . */
export function csvField(v) {
  if (v === null || v === undefined) return "";
  let s;
  if (typeof v === "number") s = Number.isFinite(v) ? String(v) : "";
  else if (typeof v === "boolean") s = v ? "true" : "false";
  else if (typeof v === "object") s = JSON.stringify(v);
  else {
    s = String(v);
    if (/^[=+\-@\t\r]/.test(s) && Number.isNaN(Number(s))) s = `'${s}`;
  }
  return /[",\r\n]/.test(s) || /^\s|\s$/.test(s) ? `"${s.replace(/"/g, '""')}"` : s;
}

/** The rows as CSV text: a header of the column keys, one line per row, CRLF line ends. */
export function toCsv(rows, columns) {
  const cols = normalizeColumns(columns);
  const lines = [cols.map((c) => csvField(c.key)).join(",")];
  for (const r of rows) lines.push(cols.map((c) => csvField(c.value(r))).join(","));
  return `${lines.join("\r\n")}\r\n`;
}

/** Save ``text`` as ``filename`` through a Blob URL (revoked once the download has started). */
export function downloadText(text, filename, type) {
  const url = URL.createObjectURL(new Blob([text], { type }));
  const a = document.createElement("a");
  a.href = url;
  a.download = filename;
  a.rel = "noopener";
  a.style.display = "none";
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10_000);
  return url;
}

export function downloadCsv(rows, columns, filename = "export.csv") {
  return downloadText(toCsv(rows, columns), filename, "text/csv;charset=utf-8");
}

/** ``data`` (the rows as the API gave them, or any JSON value) as pretty JSON. */
export function downloadJson(data, filename = "export.json") {
  return downloadText(`${JSON.stringify(data, null, 2)}\n`, filename, "application/json");
}

/** "lbw-models-variant=lbw-seed=0": a file name that says which filters were applied. */
export function exportName(base, filters = {}) {
  const parts = Object.entries(filters).filter(([, v]) => v !== "" && v !== null && v !== undefined)
    .map(([k, v]) => `${k}=${v}`.replace(/[^\w.=-]+/g, "_"));
  return [`lbw-${base}`, ...parts].join("-");
}
