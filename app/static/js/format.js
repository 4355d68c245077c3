// Small formatting and DOM helpers shared by the views.

/** h("div.card#id", {attrs}, ...children): a tiny element builder (text children are escaped). */
export function h(tag, attrs = {}, ...children) {
  const [, name, rest = ""] = tag.match(/^([a-z0-9-]+)(.*)$/i);
  const el = document.createElement(name);
  if (attrs instanceof Node || typeof attrs !== "object" || Array.isArray(attrs)) {
    children.unshift(attrs); // h("div", child, ...): no attributes
    attrs = {};
  }
  for (const part of rest.match(/[.#][^.#]+/g) || []) {
    if (part[0] === ".") el.classList.add(part.slice(1)); else el.id = part.slice(1);
  }
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === undefined || v === null || v === false) continue;
    if (k.startsWith("on") && typeof v === "function") el.addEventListener(k.slice(2), v);
    else if (k === "dataset") Object.assign(el.dataset, v);
    else if (k === "text") el.textContent = v;
    else el.setAttribute(k, v === true ? "" : String(v));
  }
  for (const child of children.flat()) {
    if (child === null || child === undefined || child === false) continue;
    el.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return el;
}

export function bytes(n) {
  if (n == null) return "—";
  if (n < 1024) return `${n} B`;
  if (n < 1024 ** 2) return `${(n / 1024).toFixed(1)} KB`;
  if (n < 1024 ** 3) return `${(n / 1024 ** 2).toFixed(1)} MB`;
  return `${(n / 1024 ** 3).toFixed(2)} GB`;
}

export function seconds(s) {
  if (s == null || !isFinite(s)) return "—";
  if (s < 10) return `${s.toFixed(1)} s`;
  if (s < 60) return `${Math.round(s)} s`;
  const m = Math.floor(s / 60), r = Math.round(s % 60);
  if (m < 60) return `${m} min ${String(r).padStart(2, "0")} s`;
  return `${Math.floor(m / 60)} h ${String(m % 60).padStart(2, "0")} min`;
}

export function num(x, digits = 2) {
  if (x == null || !isFinite(x)) return "—";
  return Number(x).toLocaleString("en-US", { maximumFractionDigits: digits, minimumFractionDigits: 0 });
}

export function pct(x, digits = 2) {
  if (x == null || !isFinite(x)) return "—";
  return `${x > 0 ? "+" : ""}${Number(x).toFixed(digits)} %`;
}

/** Elapsed seconds of a job: running from started_at, queued from created_at, ended at finished_at. */
export function elapsed(job, now = Date.now()) {
  const t0 = Date.parse(job.started_at || job.created_at);
  const t1 = job.finished_at ? Date.parse(job.finished_at) : now;
  return isFinite(t0) ? Math.max(0, (t1 - t0) / 1000) : null;
}

export function when(iso) {
  if (!iso) return "—";
  const d = new Date(iso);
  return d.toLocaleString("en-GB", { day: "2-digit", month: "short", hour: "2-digit", minute: "2-digit",
    second: "2-digit" });
}

export const TERMINAL = new Set(["succeeded", "failed", "cancelled"]);

export function stageLabel(job) {
  const p = job.progress || {};
  if (job.status === "queued") return "waiting for a worker";
  if (job.status === "succeeded") return "done";
  if (job.status === "failed") return job.error ? job.error.code : "failed";
  if (job.status === "cancelled") return "cancelled";
  return [p.stage, p.step].filter(Boolean).join(" · ") || "starting";
}

export function shortId(id) {
  return id.length > 10 ? id.slice(0, 8) : id;
}
