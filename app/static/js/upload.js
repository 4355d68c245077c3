// The "New job" form: a drop zone / file picker for the STL, the parameters, the
// optional design-space / non-design / load-case files, client-side checks, and
// the server's error message (code + message) shown as it comes.

import { ApiError, submitJob } from "./api.js";
import { bytes, h } from "./format.js";

/** Limits the server enforces too (jobs/params.py); checked here for a quicker answer. */
const LIMITS = {
  thickness_scale: [0.1, 10],
  target_faces: [4, 2_000_000],
};

export function checkForm(form, files) {
  const problems = [];
  const model = files.file;
  if (!model) problems.push(["file", "Choose an STL file (drop it on the box or use Browse)."]);
  else {
    if (!/\.stl$/i.test(model.name)) problems.push(["file", `${model.name}: the model must be an .stl file.`]);
    if (model.size === 0) problems.push(["file", `${model.name} is empty (0 bytes).`]);
  }
  for (const part of ["design_space", "non_design"]) {
    const f = files[part];
    if (f && !/\.stl$/i.test(f.name)) problems.push([part, `${f.name}: ${part.replace("_", "-")} must be an .stl file.`]);
    if (f && f.size === 0) problems.push([part, `${f.name} is empty (0 bytes).`]);
  }
  const lc = files.load_case;
  if (lc && !/\.json$/i.test(lc.name)) problems.push(["load_case", `${lc.name}: the load case must be a .json file.`]);
  const ts = Number(form.thickness_scale.value);
  if (!(ts >= LIMITS.thickness_scale[0] && ts <= LIMITS.thickness_scale[1])) {
    problems.push(["thickness_scale", `Thickness scale must be between ${LIMITS.thickness_scale.join(" and ")}.`]);
  }
  const tf = form.target_faces.value.trim();
  if (tf && !(Number.isInteger(Number(tf)) && Number(tf) >= LIMITS.target_faces[0] && Number(tf) <= LIMITS.target_faces[1])) {
    problems.push(["target_faces", `Target faces must be a whole number from ${LIMITS.target_faces[0]} to ${LIMITS.target_faces[1].toLocaleString("en-US")}.`]);
  }
  const es = form.fea_element_size_mm.value.trim();
  if (es && !(Number(es) > 0 && Number(es) <= 10_000)) problems.push(["fea_element_size_mm", "Element size must be a positive length in mm (at most 10 000)."]);
  return problems;
}

export function paramsOf(form) {
  const params = {
    strategy: form.strategy.value,
    units: form.units.value,
    thickness_scale: Number(form.thickness_scale.value),
    fea_order: Number(form.fea_order.value),
    mat_method: form.mat_method.value,
  };
  if (form.target_faces.value.trim()) params.target_faces = Number(form.target_faces.value);
  if (form.fea_element_size_mm.value.trim()) params.fea_element_size_mm = Number(form.fea_element_size_mm.value);
  return params;
}

/** Validate a load case's JSON text in the browser (the server checks its schema). */
async function checkLoadCase(file) {
  try { JSON.parse(await file.text()); return null; } catch (exc) {
    return `${file.name} is not valid JSON (${exc.message}).`;
  }
}

export function mountUpload(root, { onCreated }) {
  const form = root.querySelector("#upload-form");
  const zone = root.querySelector("#dropzone");
  const picker = form.file;
  const message = root.querySelector("#upload-message");
  const submit = form.querySelector("button[type=submit]");
  const files = { file: null, design_space: null, non_design: null, load_case: null };

  const showFile = () => {
    const label = zone.querySelector(".dz-file");
    zone.classList.toggle("has-file", !!files.file);
    label.textContent = files.file ? `${files.file.name} · ${bytes(files.file.size)}` : "";
  };
  const setModel = (file) => { files.file = file || null; clearMessage(); showFile(); };
  const clearMessage = () => { message.hidden = true; message.replaceChildren(); form.querySelectorAll("[aria-invalid]").forEach((el) => el.removeAttribute("aria-invalid")); };
  const showProblems = (title, lines, kind = "error") => {
    message.hidden = false;
    message.className = `notice ${kind}`;
    message.replaceChildren(h("strong", {}, title),
      lines.length > 1 ? h("ul", {}, lines.map((l) => h("li", {}, l))) : h("div", {}, lines[0] || ""));
  };

  picker.addEventListener("change", () => setModel(picker.files[0]));
  for (const part of ["design_space", "non_design", "load_case"]) {
    form[part].addEventListener("change", () => { files[part] = form[part].files[0] || null; clearMessage(); });
  }
  zone.addEventListener("click", (e) => { if (e.target === zone || e.target.closest(".dz-body")) picker.click(); });
  zone.addEventListener("keydown", (e) => {
    if (e.key === "Enter" || e.key === " ") { e.preventDefault(); picker.click(); }
  });
  for (const ev of ["dragenter", "dragover"]) {
    zone.addEventListener(ev, (e) => { e.preventDefault(); zone.classList.add("drag"); });
  }
  for (const ev of ["dragleave", "drop"]) zone.addEventListener(ev, () => zone.classList.remove("drag"));
  zone.addEventListener("drop", (e) => {
    e.preventDefault();
    const dropped = [...(e.dataTransfer?.files || [])];
    if (dropped.length > 1) {
      showProblems("One model at a time", ["Drop a single STL; add design-space, non-design and load-case files below."]);
      return;
    }
    if (dropped[0]) setModel(dropped[0]);
  });
  // A file dropped next to the zone would make the browser navigate away from the page.
  window.addEventListener("dragover", (e) => e.preventDefault());
  window.addEventListener("drop", (e) => e.preventDefault());

  form.addEventListener("submit", async (e) => {
    e.preventDefault();
    clearMessage();
    const problems = checkForm(form, files);
    if (files.load_case && /\.json$/i.test(files.load_case.name)) {
      const lcProblem = await checkLoadCase(files.load_case);
      if (lcProblem) problems.push(["load_case", lcProblem]);
    }
    if (problems.length) {
      for (const [field] of problems) form[field]?.setAttribute("aria-invalid", "true");
      showProblems("Please fix before submitting", problems.map(([, text]) => text));
      return;
    }
    const data = new FormData();
    data.append("file", files.file, files.file.name);
    data.append("params", JSON.stringify(paramsOf(form)));
    for (const part of ["design_space", "non_design", "load_case"]) {
      if (files[part]) data.append(part, files[part], files[part].name);
    }
    submit.disabled = true;
    submit.textContent = "Uploading…";
    const startedAt = performance.now();
    try {
      const job = await submitJob(data);
      onCreated(job, { filename: files.file.name, startedAt });
      // Keep the parameters for the next upload; clear the files.
      for (const k of Object.keys(files)) { files[k] = null; form[k].value = ""; }
      showFile();
    } catch (exc) {
      if (!(exc instanceof ApiError)) throw exc;
      const details = (exc.details || []).map((d) => `${(d.loc || []).join(".") || "params"}: ${d.msg}`);
      showProblems(`The server refused the upload (${exc.status || "no answer"} ${exc.code})`,
        [exc.message, ...details]);
      message.dataset.code = exc.code;
    } finally {
      submit.disabled = false;
      submit.textContent = "Reconstruct";
    }
  });
}
