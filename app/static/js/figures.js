// The report's key figures, stage timings, artifact downloads and the thickness legend.

import { downloadArtifact } from "./api.js";
import { bytes, elapsed, h, num, pct, seconds } from "./format.js";
import { thicknessColour } from "./viewer.js";
import { toast } from "./toast.js";

const ARTIFACT_INFO = {
  "model.step": "STEP AP214 solid (mm)",
  "preview.glb": "glTF preview: reconstruction, skeleton, input ghost",
  "mesh.msh": "gmsh MSH 4.1 tetrahedral mesh",
  "mesh.inp": "Abaqus / CalculiX input",
  "mesh.bdf": "Nastran bulk data",
  "mesh.vtu": "VTK unstructured grid",
  "report.json": "Report, machine-readable",
  "report.html": "Report, self-contained page",
  "skeleton.ply": "Medial skeleton (PLY)",
  "medial.npz": "Medial axis arrays (NumPy)",
};
const ARTIFACT_ORDER = Object.keys(ARTIFACT_INFO);

/** What the FEA mesh's quality figure means (gmsh's signed inverse condition number). */
export const SICN_HELP = "SICN: signed inverse condition number of the worst tetrahedron — 1 for a "
  + "regular tetrahedron, near 0 for a flat one, negative for an inverted one. Below about 0.1 "
  + "the worst elements make FE stresses and stiffness unreliable.";

/** [label, value for one report, numeric value for deltas (or null), unit] rows. */
const FIGURES = [
  ["Strategy", (r) => r.strategy + (r.stage_reports?.reconstruct?.variant ? ` (${r.stage_reports.reconstruct.variant})` : "")],
  ["Valid solid", (r) => r.valid_solid == null ? "—" : (r.valid_solid ? "yes" : "NO") + (r.n_solids != null ? ` · ${r.n_solids} solid${r.n_solids === 1 ? "" : "s"}` : "")],
  ["Faces", (r) => facesText(r), (r) => r.n_faces],
  ["Edit check", (r) => editText(r)],
  ["Islands dropped", (r) => r.islands_dropped?.count ? `${r.islands_dropped.count} (${num(r.islands_dropped.volume_mm3, 2)} mm³, ${num(r.islands_dropped.volume_pct, 2)} % of the volume)` : "0"],
  ["Volume", (r) => `${num(r.volume_mm3, 0)} mm³`, (r) => r.volume_mm3],
  ["Volume deviation", (r) => pct(r.volume_deviation_pct), (r) => r.volume_deviation_pct, "pp"],
  ["Distance p95 / max", (r) => r.distance ? `${num(r.distance.p95_mm, 3)} / ${num(r.distance.max_mm, 3)} mm` : "—"],
  ["Stiffness ratio", (r) => stiffnessText(r), (r) => r.stiffness?.energy_ratio ?? null],
  ["Thickness 2r", (r) => r.thickness ? `${num(r.thickness.min_mm, 2)}–${num(r.thickness.max_mm, 2)} mm (median ${num(r.thickness.median_mm, 2)})` : "—"],
  ["FEA mesh", (r) => r.mesh_quality ? [`${num(r.mesh_quality.n_tets, 0)} tets, order ${r.mesh_quality.order}, min `,
    h("abbr.sicn", { title: SICN_HELP, tabindex: 0 }, "SICN"), ` ${num(r.mesh_quality.min_sicn, 3)}`] : "—"],
];

function facesText(r) {
  if (r.n_faces == null) return "—";
  const types = Object.entries(r.faces_by_type || {}).map(([k, v]) => `${num(v, 0)} ${k}`).join(", ");
  return `${num(r.n_faces, 0)}${types ? ` (${types})` : ""}`;
}

function editText(r) {
  const e = r.edit_check;
  if (!e) return "—";
  if (!e.passed) return `FAILED: ${(e.failures || []).join("; ")}`;
  return `passed (split at the centre: halves within ${num(Math.abs(e.split.sum_error_pct), 4)} %; hole removes ${num(e.drill.removed_mm3, 0)} mm³)`;
}

function stiffnessText(r) {
  const s = r.stiffness;
  if (!s) return "— (no load case)";
  if (s.status !== "ok" && s.energy_ratio == null) return `— (${s.status}${s.reason ? `: ${s.reason}` : ""})`;
  const unc = s.energy_ratio_uncertainty;
  if (unc == null) return `${num(s.energy_ratio, 3)} (energy, recon./proposal; no error estimate)`;
  return `${num(s.energy_ratio, 3)} ± ${num(unc, 3)} (energy, recon./proposal; ${s.differs ? "differs by more than" : "within"} the FE error)`;
}

/** The key-figures table; with a variant report, a second column and the change. */
export function figuresTable(report, variant = null, variantLabel = "Variant") {
  const head = h("tr", {}, h("th", { scope: "col" }, "Figure"), h("th", { scope: "col" }, variant ? "Original" : "Value"),
    variant ? h("th", { scope: "col" }, variantLabel) : null, variant ? h("th", { scope: "col" }, "Change") : null);
  const rows = FIGURES.map(([label, text, value, unit]) => {
    let change = null;
    if (variant && !value) change = "";
    else if (variant) {
      const a = value ? value(report) : null, b = value ? value(variant) : null;
      if (a != null && b != null && isFinite(a) && isFinite(b)) {
        change = unit === "pp" ? `${b - a >= 0 ? "+" : ""}${(b - a).toFixed(2)} pp`
          : unit === "s" ? `${b - a >= 0 ? "+" : "−"}${seconds(Math.abs(b - a))}`
            : a !== 0 ? pct(100 * (b - a) / Math.abs(a), 1) : "—";
      } else change = "—";
    }
    return h("tr", { "data-figure": label },
      h("th", { scope: "row" }, label),
      h("td", {}, report ? text(report) : "—"),
      variant ? h("td", {}, text(variant)) : null,
      variant ? h("td.change", {}, change) : null);
  });
  return h("table.figures", {}, h("thead", {}, head), h("tbody", {}, rows));
}

/** The warnings of a report, or of a job JSON (the same field name and sentences). */
export function warningsList(report) {
  const warnings = report?.warnings || [];
  if (!warnings.length) return null;
  return h("ul.warnings", { "aria-label": "Warnings" }, warnings.map((w) => h("li", {}, w)));
}

/** Stage timings as bars: job.stages while it runs, else the report's. */
export function stageTimings(job, report) {
  let stages = (job.stages || []).filter((s) => s.seconds != null || !s.finished_at)
    .map((s) => ({ name: s.name, seconds: s.seconds ?? (Date.now() - Date.parse(s.started_at)) / 1000, running: s.seconds == null }));
  if (!stages.length && report?.stages) {
    stages = Object.entries(report.stages).map(([name, s]) => ({ name, seconds: s.seconds, running: false }));
  }
  if (!stages.length) return h("p.muted", {}, "No stage has started yet.");
  const max = Math.max(...stages.map((s) => s.seconds || 0), 1e-6);
  // one elapsed time on the page: the job's own (as in the header), not a sum of stages
  return h("div", {},
    h("ol.timings", {}, stages.map((s) => h("li", { "data-stage": s.name },
      h("span.t-name", {}, s.name),
      h("span.t-bar", { "aria-hidden": "true" }, h("span", { class: s.running ? "running" : "", style: `width:${Math.max(1, 100 * s.seconds / max)}%` })),
      h("span.t-sec", {}, seconds(s.seconds) + (s.running ? "…" : ""))))),
    h("p.muted.t-total", {}, `Elapsed ${seconds(elapsed(job))}`));
}

export function downloads(job) {
  const artifacts = [...(job.artifacts || [])].sort((a, b) => {
    const ia = ARTIFACT_ORDER.indexOf(a.name), ib = ARTIFACT_ORDER.indexOf(b.name);
    return (ia < 0 ? 99 : ia) - (ib < 0 ? 99 : ib) || a.name.localeCompare(b.name);
  });
  if (!artifacts.length) {
    return h("p.muted", {}, job.status === "succeeded" ? "This job has no artifacts." : "Artifacts appear here when the job succeeds.");
  }
  return h("ul.downloads", {}, artifacts.map((a) => h("li", {},
    h("button.btn.download", {
      type: "button", "data-artifact": a.name, title: `SHA-256 ${a.sha256}`,
      onclick: async () => {
        try { await downloadArtifact(job.id, a.name); } catch (exc) { toast(`${exc.code || "error"}: ${exc.message}`, "error"); }
      },
    }, h("span.d-name", {}, a.name), h("span.d-size", {}, bytes(a.size))),
    h("span.d-info", {}, ARTIFACT_INFO[a.name] || a.media_type))));
}

/** The thickness colour bar of the skeleton (2r range of the report) with its histogram. */
export function thicknessLegend(report, label = "") {
  const t = report?.thickness;
  const lo = t?.min_mm ?? (report?.medial ? 2 * report.medial.radius_min_mm : null);
  const hi = t?.max_mm ?? (report?.medial ? 2 * report.medial.radius_max_mm : null);
  if (lo == null || hi == null) return null;
  const stops = [0, 0.25, 0.5, 0.75, 1].map((x) => `${thicknessColour(x)} ${100 * x}%`).join(", ");
  const hist = t?.histogram;
  let bars = null;
  if (hist?.counts?.length) {
    const peak = Math.max(...hist.counts, 1);
    bars = h("div.legend-hist", { "aria-hidden": "true" }, hist.counts.map((c, i) => {
      const mid = (hist.edges_mm[i] + hist.edges_mm[i + 1]) / 2;
      const x = Math.min(1, Math.max(0, (mid - lo) / (hi - lo || 1)));
      return h("span", { style: `height:${Math.max(2, 100 * c / peak)}%;background:${thicknessColour(x)}` });
    }));
  }
  return h("div.legend", { role: "img", "aria-label": `Skeleton colour: wall thickness 2r from ${num(lo, 2)} mm (blue) to ${num(hi, 2)} mm (red)` },
    h("div.legend-title", {}, "Wall thickness 2r", label ? h("div.legend-sub", {}, label) : null),
    bars,
    h("div.legend-bar", { style: `background:linear-gradient(to right, ${stops})` }),
    h("div.legend-scale", {}, h("span", {}, `${num(lo, 1)} mm`), h("span", {}, t?.median_mm != null ? `median ${num(t.median_mm, 1)}` : ""), h("span", {}, `${num(hi, 1)} mm`)));
}
