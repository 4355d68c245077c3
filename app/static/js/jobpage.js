// The job page: status and progress, the 3D viewer(s) of preview.glb with layer
// toggles and the thickness legend, the report's key figures, stage timings,
// downloads, and design exploration (thickness variants shown next to the original).

import { ApiError, createVariant, fetchArtifact, getJob, listVariants } from "./api.js";
import { elapsed, h, seconds, shortId, stageLabel, TERMINAL, when } from "./format.js";
import { downloads, figuresTable, stageTimings, thicknessLegend, warningsList } from "./figures.js";
import { actionButton, progressBar, statusBadge } from "./joblist.js";
import { store } from "./store.js";
import { toast } from "./toast.js";
import { NODES, Viewer, webglAvailable } from "./viewer.js";

const SLIDER = { min: 0.8, max: 1.5, step: 0.05 };
const layerState = Object.fromEntries(Object.entries(NODES).map(([k, v]) => [k, v.visible]));
export const timings = (window.__to2cad = window.__to2cad || { uploads: {}, firstView: {} });

/** One viewer pane (original or variant): caption, canvas host, status overlay. */
class Pane {
  constructor(role) {
    this.role = role;
    this.jobId = null;
    this.viewer = null;
    this.report = null;
    this.loading = null;
    this.caption = h("span.pane-title");
    this.meta = h("span.pane-meta");
    this.host = h("div.viewer-host", { "data-role": role });
    this.overlay = h("div.viewer-overlay", { role: "status" });
    this.el = h("figure.pane", { "data-role": role },
      h("figcaption", {}, this.caption, this.meta), h("div.viewer-wrap", {}, this.host, this.overlay));
  }

  say(text, kind = "") {
    this.overlay.hidden = !text;
    this.overlay.className = `viewer-overlay ${kind}`;
    this.overlay.replaceChildren(...(Array.isArray(text) ? text : [text || ""]));
  }

  /** Show a job: its progress until it succeeds, then its GLB (once) and its report. */
  async show(job, onReady) {
    if (this.jobId !== job.id) { this.clear(); this.jobId = job.id; }
    if (job.status !== "succeeded") {
      this.say(job.status === "failed" ? (this.role === "original" ? "No preview: the job failed (see above)."
        : [h("strong", {}, `Failed: ${job.error?.code || ""}`), h("div", {}, job.error?.message || "")])
        : job.status === "cancelled" ? "No preview: the job was cancelled." : [h("div", {}, `${stageLabel(job)} · ${Math.round(100 * (job.progress?.fraction || 0))} %`), progressBar(job)],
      job.status === "failed" ? "error" : "");
      return;
    }
    if (this.loading) return;
    this.loading = this.load(job, onReady);
  }

  async load(job, onReady) {
    const names = new Set((job.artifacts || []).map((a) => a.name));
    this.say("Loading preview…");
    try {
      this.report = names.has("report.json") ? await fetchArtifact(job.id, "report.json", { as: "json" }) : null;
    } catch (exc) {
      this.report = null;
      toast(`report.json: ${exc.message}`, "error");
    }
    if (!names.has("preview.glb")) { this.say("This job has no preview.glb."); onReady(this); return; }
    if (!webglAvailable()) {
      this.say("3D preview unavailable: this browser has no WebGL. The downloads below still work.", "error");
      onReady(this);
      return;
    }
    try {
      const glb = await fetchArtifact(job.id, "preview.glb");
      if (this.jobId !== job.id) return;
      this.viewer = new Viewer(this.host);
      this.viewer.onFirstFrame = () => {
        const started = timings.uploads[job.id];
        if (started != null && timings.firstView[job.id] == null) {
          timings.firstView[job.id] = performance.now() - started;
          this.meta.textContent = `first view ${seconds(timings.firstView[job.id] / 1000)} after upload`;
        }
      };
      await this.viewer.load(glb);
      for (const [name, visible] of Object.entries(layerState)) this.viewer.setVisible(name, visible, false);
      this.viewer.render();
      this.say("");
    } catch (exc) {
      this.say(`The preview could not be shown: ${exc.message || exc}`, "error");
    }
    onReady(this);
  }

  clear() {
    this.viewer?.dispose();
    this.viewer = null;
    this.report = null;
    this.loading = null;
    this.jobId = null;
    delete this.host.dataset.rendered;
  }
}

export function renderJobPage(main, jobId) {
  const original = new Pane("original");
  const variant = new Pane("variant");
  let variantId = null;
  let disposed = false;

  const head = h("header.job-head");
  const progress = h("div.job-progress");
  const errorBox = h("div.notice.error", { hidden: true, role: "alert" });
  const compare = h("div.compare", { "data-panes": "1" }, original.el);
  const legendHost = h("div.legend-host");
  const toolbar = layerToolbar(() => [original.viewer, variant.viewer]);
  const figures = h("div.card-body");
  const warnings = h("div");
  const timingsHost = h("div.card-body");
  const downloadsHost = h("div.card-body");
  const explore = exploreCard();
  const page = h("section.job-page", { "aria-labelledby": "job-title", "data-job-id": jobId },
    head, progress, errorBox,
    h("div.viewer-block", {}, toolbar.el, compare, legendHost),
    h("div.cards", {},
      h("section.card.card-figures", { "aria-labelledby": "h-figures" }, h("h3#h-figures", {}, "Key figures"), figures, warnings),
      h("section.card.card-explore", { "aria-labelledby": "h-explore" }, h("h3#h-explore", {}, "Design exploration"), explore.el),
      h("section.card.card-timings", { "aria-labelledby": "h-timings" }, h("h3#h-timings", {}, "Stage timings"), timingsHost),
      h("section.card.card-downloads", { "aria-labelledby": "h-downloads" }, h("h3#h-downloads", {}, "Downloads"), downloadsHost)));
  main.replaceChildren(page);

  const syncCameras = () => {
    const [a, b] = [original.viewer, variant.viewer];
    if (!a || !b || b._linked) return; // b is new each time a variant is shown
    b._linked = true;
    const link = (from, to) => from.controls.addEventListener("change", () => {
      if (to._syncing) return;
      from._syncing = true;
      to.camera.position.copy(from.camera.position);
      to.controls.target.copy(from.controls.target);
      to.controls.update();
      from._syncing = false;
    });
    link(a, b); link(b, a);
    b.camera.position.copy(a.camera.position); b.controls.target.copy(a.controls.target); b.controls.update();
  };

  const onPaneReady = () => {
    if (disposed) return;
    syncCameras();
    toolbar.update([original.viewer, variant.viewer]);
    updateReportViews();
  };

  const updateReportViews = () => {
    const job = store.jobs.get(jobId);
    const vjob = variantId ? store.jobs.get(variantId) : null;
    const vLabel = vjob ? `Variant ×${vjob.params?.thickness_scale}` : "Variant";
    // the job JSON's warnings while it runs (the same sentences), the report's after
    warnings.replaceChildren(...[warningsList(original.report ?? job)].filter(Boolean));
    if (original.report) {
      figures.replaceChildren(figuresTable(original.report, variant.report, vLabel));
      // Each skeleton is coloured over its own 2r range: one legend per shown job.
      const legends = variant.report
        ? [thicknessLegend(original.report, "original"), thicknessLegend(variant.report, vLabel.toLowerCase())]
        : [thicknessLegend(original.report)];
      legendHost.replaceChildren(...legends.filter(Boolean));
    } else if (job && TERMINAL.has(job.status)) {
      figures.replaceChildren(h("p.muted", {}, job.status === "succeeded" ? "No report." : "No report: the job did not succeed."));
    }
  };

  let lastSig = null;
  const signature = (j) => j ? [j.id, j.status, j.progress?.stage, j.progress?.step, j.progress?.fraction,
    j.artifacts?.length, j.stages?.length, j.warnings?.length, j.error?.code].join("|") : "";

  const update = ({ force = false } = {}) => {
    if (disposed) return;
    const job = store.jobs.get(jobId);
    if (!job) return;
    // Re-render only on a change: a rebuilt button would lose the keyboard focus.
    const sig = [signature(job), variantId, signature(store.jobs.get(variantId)),
      ...store.variantsOf(jobId).map(signature), !!original.report, !!variant.report].join("/");
    if (sig === lastSig && !force) return;
    lastSig = sig;
    renderHead(head, job);
    const active = !TERMINAL.has(job.status);
    progress.hidden = !active;
    if (active) {
      progress.replaceChildren(progressBar(job),
        h("div.job-progress-text", {}, h("span.job-stage", {}, stageLabel(job)),
          h("span", {}, `${Math.round(100 * (job.progress?.fraction || 0))} %`),
          h("span", { "data-elapsed": "" }, seconds(elapsed(job)))));
    }
    errorBox.hidden = !job.error;
    if (job.error) errorBox.replaceChildren(h("strong", {}, `${job.status === "failed" ? "Failed" : "Stopped"}: ${job.error.code}`), h("div", {}, job.error.message));
    toolbar.el.hidden = job.status !== "succeeded";
    original.show(job, onPaneReady);
    if (!original.report) figures.replaceChildren(h("p.muted", {}, active ? "Figures appear when the job succeeds." : "—"));
    updateReportViews();
    timingsHost.replaceChildren(stageTimings(job, original.report));
    downloadsHost.replaceChildren(downloads(job));
    explore.update(job);
    if (variantId) {
      const vjob = store.jobs.get(variantId);
      if (vjob) {
        variant.caption.textContent = `Variant ×${vjob.params?.thickness_scale}`;
        variant.meta.replaceChildren(statusBadge(vjob), " ", h("a", { href: `#/jobs/${vjob.id}` }, shortId(vjob.id)));
        variant.show(vjob, onPaneReady);
      }
    }
  };

  const selectVariant = (id) => {
    variantId = id;
    if (!id) {
      variant.clear();
      variant.el.remove();
      compare.dataset.panes = "1";
    } else {
      compare.append(variant.el);
      compare.dataset.panes = "2";
      original.viewer?.resize();
      if (variant.jobId !== id) variant.clear();
    }
    update();
  };
  explore.onSelect = selectVariant;
  explore.onCreate = async (scale) => {
    try {
      const vjob = await createVariant(jobId, { thickness_scale: scale });
      const parentName = store.nameOf({ id: jobId });
      if (parentName) store.remember(vjob.id, parentName);
      store.put(vjob);
      toast(`Variant ×${scale} queued (job ${shortId(vjob.id)}).`);
      explore.selected = vjob.id;
      selectVariant(vjob.id);
      return null;
    } catch (exc) {
      if (exc instanceof ApiError) return exc;
      throw exc;
    }
  };

  original.caption.textContent = "Original";
  const onChange = (e) => {
    const id = e.detail.id;
    if (id === null || id === jobId || id === variantId || store.jobs.get(id)?.parent_id === jobId) update();
    if (id === jobId && !store.jobs.has(jobId)) location.hash = "#/";
  };
  store.addEventListener("change", onChange);
  const tick = setInterval(() => {
    const job = store.jobs.get(jobId);
    const el = progress.querySelector("[data-elapsed]");
    if (job && el) el.textContent = seconds(elapsed(job));
    if (job && !TERMINAL.has(job.status)) timingsHost.replaceChildren(stageTimings(job, original.report));
  }, 1000);

  if (store.jobs.has(jobId)) update();
  else {
    head.replaceChildren(h("h2#job-title", {}, `Job ${shortId(jobId)}`), h("span.muted", {}, "Loading…"));
    getJob(jobId).then((job) => store.put(job)).catch((exc) => {
      head.replaceChildren(h("h2#job-title", {}, `Job ${shortId(jobId)}`));
      errorBox.hidden = false;
      errorBox.replaceChildren(h("strong", {}, exc.code || "error"), h("div", {}, exc.message));
    });
  }

  // Variants older than the list's first page (servers without ?parent_id= ignore it).
  listVariants(jobId).then((page) => {
    for (const v of page.items) if (v.parent_id === jobId) store.put(v);
  }).catch(() => { /* the list refresh still shows the newest ones */ });

  return {
    dispose() {
      disposed = true;
      clearInterval(tick);
      store.removeEventListener("change", onChange);
      original.clear();
      variant.clear();
      toolbar.dispose();
    },
  };
}

function renderHead(head, job) {
  const name = store.nameOf(job) || `Job ${shortId(job.id)}`;
  const parent = job.parent_id
    ? h("span.muted", {}, "variant of ", h("a", { href: `#/jobs/${job.parent_id}` }, shortId(job.parent_id)), ` · ×${job.params?.thickness_scale}`)
    : null;
  const p = job.params || {};
  head.replaceChildren(
    h("a.back", { href: "#/", "aria-label": "Back to the job list" }, "← Jobs"),
    h("div.job-title-row", {},
      h("h2#job-title", {}, name), statusBadge(job), parent,
      h("span.spacer"), actionButton(job, { onDeleted: () => { location.hash = "#/"; } })),
    h("dl.job-meta", {},
      h("div", {}, h("dt", {}, "Job"), h("dd", {}, h("code", { title: job.id }, job.id))),
      h("div", {}, h("dt", {}, "Submitted"), h("dd", {}, when(job.created_at))),
      h("div", {}, h("dt", {}, "Elapsed"), h("dd", { "data-meta": "elapsed" }, seconds(elapsed(job)))),
      h("div", {}, h("dt", {}, "Params"), h("dd", {}, `${p.strategy} · ${p.units} · thickness ×${p.thickness_scale} · FEA order ${p.fea_order}`)),
      h("div", {}, h("dt", {}, "Files"), h("dd", { "data-meta": "files" }, filesText(job)))));
}

const ROLE_LABELS = { model: "model", design_space: "design space", non_design: "non-design", load_case: "load case" };

/** Every uploaded file, by role: "model bracket.stl · design space ds.stl · load case lc.json". */
function filesText(job) {
  const files = Object.entries(job.input_files || {});
  if (!files.length) return job.input_filename || "—";
  return files.map(([role, name]) => `${ROLE_LABELS[role] || role} ${name}`).join(" · ");
}

/** Layer toggles (checkboxes; keys R, S, G) and Fit (F), applied to every viewer on the page. */
function layerToolbar(viewers) {
  const boxes = {};
  const el = h("div.viewer-toolbar", { role: "toolbar", "aria-label": "Viewer layers" },
    Object.entries(NODES).map(([name, spec]) => {
      const box = h("input", { type: "checkbox", id: `layer-${name}`, "data-layer": name, checked: layerState[name], "aria-keyshortcuts": spec.key.toUpperCase() });
      box.addEventListener("change", () => {
        layerState[name] = box.checked;
        for (const v of viewers()) v?.setVisible(name, box.checked);
      });
      boxes[name] = box;
      const swatch = h(`span.swatch.sw-${name}`, { "aria-hidden": "true" });
      return h("label.toggle", { for: `layer-${name}`, title: `Toggle ${spec.label.toLowerCase()} (${spec.key.toUpperCase()})` }, box, swatch, spec.label);
    }),
    h("span.spacer"),
    h("span.hint", {}, "Drag: orbit · right-drag: pan · wheel: zoom"),
    h("button.btn.btn-small", { type: "button", "data-action": "fit", title: "Fit the model in view (F)", "aria-keyshortcuts": "F",
      onclick: () => { for (const v of viewers()) v?.fit(); } }, "Fit"));
  const onKey = (e) => {
    if (e.ctrlKey || e.metaKey || e.altKey || e.target.closest?.("input, textarea, select")) return;
    const key = e.key.toLowerCase();
    const layer = Object.entries(NODES).find(([, spec]) => spec.key === key)?.[0];
    if (layer && !boxes[layer].disabled) { boxes[layer].click(); e.preventDefault(); }
    else if (key === "f") { for (const v of viewers()) v?.fit(); e.preventDefault(); }
  };
  document.addEventListener("keydown", onKey);
  return {
    el,
    update(list) {
      const first = list.find(Boolean);
      if (!first) return;
      for (const [name, box] of Object.entries(boxes)) {
        box.disabled = !first.has(name);
        box.closest("label").classList.toggle("disabled", box.disabled);
      }
    },
    dispose() { document.removeEventListener("keydown", onKey); },
  };
}

/** The thickness slider: creates a variant job (POST /v1/jobs/{id}/variants) and lists them. */
function exploreCard() {
  const slider = h("input#ts-slider", { type: "range", min: SLIDER.min, max: SLIDER.max, step: SLIDER.step, value: "1.25",
    "aria-describedby": "ts-help" });
  const output = h("output#ts-value", { for: "ts-slider" }, "×1.25");
  const button = h("button.btn.btn-primary#create-variant", { type: "button" }, "Create variant ×1.25");
  const message = h("div.explore-msg", { role: "status" });
  const list = h("ul.variant-list", { "aria-label": "Variants of this job" });
  const help = h("p.muted#ts-help", {}, "Scales the wall thickness of the reconstruction; the variant inherits every other parameter and is shown next to the original.");
  const card = {
    onSelect: () => {}, onCreate: async () => null, job: null, selected: null,
    el: h("div.card-body", {},
      h("div.slider-row", {}, h("label", { for: "ts-slider" }, "Thickness scale"), slider, output),
      h("div.slider-scale", { "aria-hidden": "true" }, h("span", {}, `×${SLIDER.min}`), h("span", {}, "×1.0"), h("span", {}, `×${SLIDER.max}`)),
      help, h("div.explore-actions", {}, button), message, list),
  };
  const value = () => Number(Number(slider.value).toFixed(2));
  const syncLabel = () => {
    output.textContent = `×${value().toFixed(2)}`;
    button.textContent = `Create variant ×${value().toFixed(2)}`;
  };
  slider.addEventListener("input", syncLabel);
  const create = async () => {
    if (button.disabled) return;
    button.disabled = true;
    message.className = "explore-msg";
    message.textContent = "Creating the variant…";
    const err = await card.onCreate(value());
    button.disabled = card.job?.status !== "succeeded";
    if (err) {
      message.className = "explore-msg notice error";
      message.replaceChildren(h("strong", {}, `${err.code}`), ` ${err.message}`);
    } else message.textContent = "";
  };
  button.addEventListener("click", create);
  slider.addEventListener("keydown", (e) => { if (e.key === "Enter") create(); });

  card.update = (job) => {
    card.job = job;
    const ok = job.status === "succeeded";
    button.disabled = !ok;
    button.title = ok ? "" : "Variants need a succeeded job";
    if (!ok && !message.textContent) message.textContent = "";
    const variants = store.variantsOf(job.id);
    list.replaceChildren(...variants.map((v) => h("li", {},
      h("button.btn.btn-small.variant", {
        type: "button", "data-variant-id": v.id, "aria-pressed": String(card.selected === v.id),
        onclick: () => { card.selected = card.selected === v.id ? null : v.id; card.onSelect(card.selected); },
      }, `×${v.params?.thickness_scale}`), statusBadge(v),
      h("span.muted", {}, TERMINAL.has(v.status) ? seconds(elapsed(v)) : `${stageLabel(v)} ${Math.round(100 * (v.progress?.fraction || 0))} %`))));
    if (!variants.length) list.replaceChildren(h("li.muted", {}, ok ? "No variants yet." : "Variants can be made once this job has succeeded."));
  };
  return card;
}
