// The REST API under /api: one fetch wrapper whose errors carry the API's message.

export class ApiError extends Error {
  constructor(status, message, body) {
    super(message);
    this.status = status;
    this.body = body;
  }
}

const listeners = new Set();
/** Called with (ok: boolean, error) after every request: the header shows whether the API is up. */
export function onReachability(fn) {
  listeners.add(fn);
}

function notify(ok, err) {
  for (const fn of listeners) fn(ok, err);
}

export function token() {
  try {
    return localStorage.getItem("lbw.token") || "";
  } catch {
    return "";
  }
}

export function setToken(value) {
  try {
    if (value) localStorage.setItem("lbw.token", value);
    else localStorage.removeItem("lbw.token");
  } catch {
    /* private mode: the token lives as long as the cookie */
  }
}

/** Sign in with the API token: the service sets the read cookie that images, links and the
 * viewer carry; the token is kept for the requests that change something. */
export async function signIn(value) {
  const state = await request("POST", "/session", { body: { token: value } });
  setToken(value);
  return state;
}

/** The message of an error response: FastAPI's 422 list, our {"message"}, or {"detail": "..."} */
export function messageOf(status, body, text) {
  if (body && typeof body.message === "string") return body.message;
  if (body && typeof body.detail === "string") return body.detail;
  if (body && Array.isArray(body.detail)) {
    return body.detail.map((d) => `${(d.loc || []).filter((p) => p !== "body").join(".")}: ${d.msg}`).join("; ");
  }
  return text || `HTTP ${status}`;
}

export async function request(method, path, { body, params, raw } = {}) {
  const url = new URL(`/api${path}`, location.origin);
  for (const [k, v] of Object.entries(params || {})) {
    if (Array.isArray(v)) for (const item of v) url.searchParams.append(k, item); // ?k=1&k=2
    else if (v !== undefined && v !== null && v !== "") url.searchParams.set(k, v);
  }
  const headers = { Accept: "application/json" };
  if (body !== undefined) headers["Content-Type"] = "application/json";
  if (token()) headers.Authorization = `Bearer ${token()}`; // reads too, when the service has a token
  let res;
  try {
    res = await fetch(url, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
  } catch (e) {
    const err = new ApiError(0, `Cannot reach the API at ${location.origin}/api (${e.message}). Is "make serve" running?`);
    notify(false, err);
    throw err;
  }
  notify(true);
  if (raw) return res;
  const text = await res.text();
  let data = null;
  try {
    data = text ? JSON.parse(text) : null;
  } catch {
    data = null;
  }
  if (res.status === 401 && path !== "/session") window.dispatchEvent(new CustomEvent("lbw:sign-in"));
  if (!res.ok) throw new ApiError(res.status, messageOf(res.status, data, text), data);
  return data;
}

export const api = {
  get: (path, params) => request("GET", path, { params }),
  post: (path, body) => request("POST", path, { body }),
  raw: (path, params) => request("GET", path, { params, raw: true }),
};
