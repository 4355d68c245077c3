// The page's job store: the list from GET /v1/jobs, kept live by one event stream
// per active job (at most MAX_STREAMS at once: a browser allows ~6 connections per
// host over HTTP/1.1) and a slow list refresh for everything else.

import { deleteJob, followJob, getJob, listJobs } from "./api.js";
import { TERMINAL } from "./format.js";

const MAX_STREAMS = 3;
const REFRESH_MS = 8000;
const NAMES_STORAGE = "to2cad.names";

class Store extends EventTarget {
  constructor() {
    super();
    this.jobs = new Map();
    this.streams = new Map();
    this.error = null;
    this.loaded = false;
    this.names = this.loadNames();
  }

  loadNames() {
    try { return JSON.parse(localStorage.getItem(NAMES_STORAGE) || "{}"); } catch { return {}; }
  }

  /** The uploaded file's name: the job JSON's, else what this browser remembered on upload. */
  nameOf(job) {
    return job.input_filename || this.names[job.id] || null;
  }

  remember(id, filename) {
    this.names[id] = filename;
    const ids = Object.keys(this.names);
    if (ids.length > 500) for (const old of ids.slice(0, ids.length - 500)) delete this.names[old];
    try { localStorage.setItem(NAMES_STORAGE, JSON.stringify(this.names)); } catch { /* full */ }
  }

  emit(id = null) {
    this.dispatchEvent(new CustomEvent("change", { detail: { id } }));
  }

  sorted() {
    return [...this.jobs.values()].sort((a, b) => Date.parse(b.created_at) - Date.parse(a.created_at));
  }

  variantsOf(id) {
    return this.sorted().filter((j) => j.parent_id === id).reverse();
  }

  put(job) {
    const old = this.jobs.get(job.id);
    // Events can arrive out of order with a list refresh: never step back from a terminal state.
    if (old && TERMINAL.has(old.status) && !TERMINAL.has(job.status)) return;
    if (!job.parent_id && old?.parent_id) job.parent_id = old.parent_id;
    if (job.parent_id && !this.names[job.id] && this.names[job.parent_id]) {
      this.remember(job.id, this.names[job.parent_id]);
    }
    this.jobs.set(job.id, job);
    if (job.status === "succeeded" && old && old.status !== "succeeded") {
      // When this page learnt of the success (the time to first view is measured from it).
      const marks = (window.__to2cad = window.__to2cad || { uploads: {}, firstView: {} });
      (marks.succeeded = marks.succeeded || {})[job.id] = performance.now();
    }
    this.emit(job.id);
    this.follow();
  }

  async refresh() {
    try {
      const page = await listJobs(100);
      const seen = new Set();
      for (const job of page.items) { seen.add(job.id); this.put(job); }
      // Jobs deleted elsewhere (only among the page we asked for).
      if (page.next_offset == null) {
        for (const id of [...this.jobs.keys()]) {
          if (!seen.has(id)) { this.jobs.delete(id); this.stopStream(id); }
        }
      }
      this.error = null;
      this.total = page.total;
    } catch (exc) {
      this.error = exc;
    }
    this.loaded = true;
    this.emit();
  }

  start() {
    this.refresh();
    this.timer = setInterval(() => { if (!document.hidden) this.refresh(); }, REFRESH_MS);
  }

  /** Open streams for the newest active jobs, up to MAX_STREAMS. */
  follow() {
    const active = this.sorted().filter((j) => !TERMINAL.has(j.status));
    const wanted = new Set(active.slice(0, MAX_STREAMS).map((j) => j.id));
    for (const id of this.streams.keys()) if (!wanted.has(id)) this.stopStream(id);
    for (const id of wanted) {
      if (this.streams.has(id)) continue;
      const stop = followJob(id, {
        onProgress: (job) => this.put(job),
        onEnd: async ({ status }) => {
          this.streams.delete(id);
          if (status === "deleted") { this.jobs.delete(id); this.emit(id); return; }
          try { this.put(await getJob(id)); } catch { /* the next refresh tries again */ }
          this.follow();
        },
        onError: () => { this.streams.delete(id); },
      });
      this.streams.set(id, stop);
    }
  }

  stopStream(id) {
    const stop = this.streams.get(id);
    if (stop) { stop(); this.streams.delete(id); }
  }

  /** DELETE: cancels an active job (answers the cancelled job) or deletes a finished one. */
  async remove(id) {
    const job = await deleteJob(id);
    if (job) { this.put(job); return "cancelled"; }
    this.stopStream(id);
    this.jobs.delete(id);
    this.emit(id);
    return "deleted";
  }
}

export const store = new Store();
