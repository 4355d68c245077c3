// The /v1 API as the page uses it: JSON errors with a stable code, an optional
// API key (sent as a header, kept in localStorage), and Server-Sent Events read
// through fetch (EventSource cannot send the key header).

const KEY_STORAGE = "to2cad.apiKey";

export class ApiError extends Error {
  /** @param {number} status @param {string} code @param {string} message @param {any[]} details */
  constructor(status, code, message, details = []) {
    super(message);
    this.status = status;
    this.code = code;
    this.details = details || [];
  }
}

export function apiKey() {
  try { return localStorage.getItem(KEY_STORAGE) || ""; } catch { return ""; }
}

export function setApiKey(key) {
  try {
    if (key) localStorage.setItem(KEY_STORAGE, key); else localStorage.removeItem(KEY_STORAGE);
  } catch { /* private mode: the key lives for this page only */ }
}

function headers(extra = {}) {
  const key = apiKey();
  return key ? { ...extra, "X-API-Key": key } : extra;
}

/** The server's error body {"error": {code, message, details}} as an ApiError. */
async function errorFrom(response) {
  let body = null;
  try { body = await response.json(); } catch { /* not JSON: a proxy page */ }
  const err = body && body.error;
  if (err && err.code) return new ApiError(response.status, err.code, err.message || err.code, err.details);
  return new ApiError(response.status, "http_" + response.status,
    `The server answered ${response.status} ${response.statusText || ""}`.trim() + ".");
}

/** fetch + error mapping; network failures become ApiError code "network_error". */
export async function request(method, path, { body, json, signal } = {}) {
  const init = { method, headers: headers(), signal };
  if (json !== undefined) {
    init.headers["Content-Type"] = "application/json";
    init.body = JSON.stringify(json);
  } else if (body !== undefined) {
    init.body = body;
  }
  let response;
  try {
    response = await fetch(path, init);
  } catch (exc) {
    if (exc.name === "AbortError") throw exc;
    throw new ApiError(0, "network_error", "The server cannot be reached (network error).");
  }
  if (!response.ok) throw await errorFrom(response);
  if (response.status === 204) return null;
  const type = response.headers.get("content-type") || "";
  return type.includes("json") ? response.json() : response;
}

export const listJobs = (limit = 50) => request("GET", `/v1/jobs?limit=${limit}`);
export const listVariants = (id) => request("GET", `/v1/jobs?limit=200&parent_id=${encodeURIComponent(id)}`);
export const getJob = (id) => request("GET", `/v1/jobs/${encodeURIComponent(id)}`);
export const deleteJob = (id) => request("DELETE", `/v1/jobs/${encodeURIComponent(id)}`);
export const submitJob = (formData) => request("POST", "/v1/jobs", { body: formData });
export const createVariant = (id, params) =>
  request("POST", `/v1/jobs/${encodeURIComponent(id)}/variants`, { json: { params } });

export function artifactPath(jobId, name) {
  return `/v1/jobs/${encodeURIComponent(jobId)}/artifacts/${encodeURIComponent(name)}`;
}

/** An artifact's bytes (ArrayBuffer) or parsed JSON. */
export async function fetchArtifact(jobId, name, { as = "arrayBuffer", signal } = {}) {
  const response = await request("GET", artifactPath(jobId, name), { signal });
  if (response instanceof Response) return as === "json" ? response.json() : response.arrayBuffer();
  return response; // already parsed JSON
}

/** Download an artifact: a plain link without a key (streamed by the browser), a blob with one. */
export async function downloadArtifact(jobId, name) {
  const a = document.createElement("a");
  a.download = name;
  let objectUrl = null;
  if (apiKey()) {
    const response = await request("GET", artifactPath(jobId, name));
    const blob = response instanceof Response ? await response.blob()
      : new Blob([JSON.stringify(response, null, 2)], { type: "application/json" });
    objectUrl = a.href = URL.createObjectURL(blob);
  } else {
    a.href = artifactPath(jobId, name);
  }
  document.body.append(a);
  a.click();
  a.remove();
  if (objectUrl) setTimeout(() => URL.revokeObjectURL(objectUrl), 60_000);
}

/**
 * Follow /v1/jobs/{id}/events: onProgress(job) on every change, onEnd({id, status}) once.
 * Reconnects with backoff while the job is not over; returns a function that stops it.
 */
export function followJob(id, { onProgress, onEnd, onError }) {
  const controller = new AbortController();
  let stopped = false;
  let retryMs = 1000;

  const dispatch = (event, data) => {
    let payload;
    try { payload = JSON.parse(data); } catch { return; }
    if (event === "progress") onProgress(payload);
    else if (event === "end") { stopped = true; onEnd(payload); }
  };

  const run = async () => {
    while (!stopped) {
      try {
        const response = await fetch(`/v1/jobs/${encodeURIComponent(id)}/events`, {
          headers: headers({ Accept: "text/event-stream" }), signal: controller.signal,
        });
        if (!response.ok) {
          const err = await errorFrom(response);
          stopped = true;
          if (onError) onError(err);
          return;
        }
        retryMs = 1000;
        await readEvents(response.body, dispatch, (ms) => { retryMs = ms; });
      } catch (exc) {
        if (exc.name === "AbortError") return;
      }
      if (!stopped) await new Promise((resolve) => setTimeout(resolve, retryMs));
      retryMs = Math.min(retryMs * 2, 15_000);
    }
  };
  run();
  return () => { stopped = true; controller.abort(); };
}

/** Parse a text/event-stream body (event/data/retry fields, blank line ends an event). */
async function readEvents(stream, dispatch, setRetry) {
  const reader = stream.pipeThrough(new TextDecoderStream()).getReader();
  let buffer = "", event = "message", data = [];
  for (;;) {
    const { value, done } = await reader.read();
    if (done) return;
    buffer += value;
    let nl;
    while ((nl = buffer.indexOf("\n")) >= 0) {
      const line = buffer.slice(0, nl).replace(/\r$/, "");
      buffer = buffer.slice(nl + 1);
      if (line === "") {
        if (data.length) dispatch(event, data.join("\n"));
        event = "message"; data = [];
      } else if (line.startsWith(":")) {
        continue; // keep-alive comment
      } else {
        const colon = line.indexOf(":");
        const field = colon < 0 ? line : line.slice(0, colon);
        const val = colon < 0 ? "" : line.slice(colon + 1).replace(/^ /, "");
        if (field === "event") event = val;
        else if (field === "data") data.push(val);
        else if (field === "retry" && /^\d+$/.test(val)) setRetry(Number(val));
      }
    }
  }
}
