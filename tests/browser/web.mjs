// End-to-end check of the web front end in a real Chromium (playwright-core, no mocks).
//
//   node web.mjs --base-url URL --stl FILE --bad FILE --out DIR [--chromium PATH]
//   node web.mjs --phase variants --job ID --base-url URL --out DIR
//
// Phase "main", against a running `to2cad serve`: a bad upload shows the server's
// error; a corpus upload reaches done with live progress; the WebGL canvas renders
// non-blank; layer toggles work from the keyboard; the STEP download starts with
// ISO-10303-21; a second job is cancelled and deleted; 1280x800 and 390x844 layouts
// have no horizontal overflow; no console errors. Phase "variants", on a succeeded
// job: the thickness slider makes a variant job that is shown next to the original.
// Prints one JSON line with the results; exit 0 = passed.

import { readFile, mkdir } from "node:fs/promises";
import path from "node:path";
import { parseArgs } from "node:util";
import { chromium } from "playwright-core";

const { values: opt } = parseArgs({
  options: {
    "base-url": { type: "string" }, stl: { type: "string" }, bad: { type: "string" },
    out: { type: "string" }, chromium: { type: "string", default: "/usr/bin/chromium" },
    phase: { type: "string", default: "main" }, job: { type: "string" },
    "job-timeout": { type: "string", default: "240" },
  },
});
const BASE = opt["base-url"].replace(/\/$/, "");
const OUT = opt.out;
const JOB_TIMEOUT_MS = 1000 * Number(opt["job-timeout"]);
const BACKGROUND = [0x15, 0x19, 0x1e];
const result = { checks: [], screenshots: [], consoleErrors: [], timings: {} };
const t00 = Date.now();

function check(name, ok, detail = "") {
  result.checks.push({ name, ok: !!ok, detail: String(detail).slice(0, 500) });
  if (!ok) throw new Error(`check failed: ${name}${detail ? ` (${detail})` : ""}`);
}

function log(...args) { process.stderr.write(`[web.mjs +${((Date.now() - t00) / 1000).toFixed(1)}s] ${args.join(" ")}\n`); }

async function shot(page, name, locator = null) {
  const file = path.join(OUT, `${name}.png`);
  await (locator || page).screenshot({ path: file, ...(locator ? {} : { fullPage: false }) });
  result.screenshots.push(file);
  return file;
}

/** Pixels of the WebGL canvas (preserveDrawingBuffer) that differ from the viewer background. */
async function canvasStats(page, role) {
  return page.evaluate(({ role, bg }) => {
    const canvas = document.querySelector(`.viewer-host[data-role=${role}] canvas`);
    if (!canvas) return null;
    const c2 = document.createElement("canvas");
    c2.width = canvas.width; c2.height = canvas.height;
    const ctx = c2.getContext("2d");
    ctx.drawImage(canvas, 0, 0);
    const { data } = ctx.getImageData(0, 0, c2.width, c2.height);
    let drawn = 0, warm = 0;
    for (let i = 0; i < data.length; i += 4) {
      const d = Math.abs(data[i] - bg[0]) + Math.abs(data[i + 1] - bg[1]) + Math.abs(data[i + 2] - bg[2]);
      if (d > 30) drawn++;
      if (data[i] > data[i + 2] + 60) warm++; // red/orange: thick skeleton, never the blue solid
    }
    return { width: c2.width, height: c2.height, total: data.length / 4, drawn, warm, fraction: drawn / (data.length / 4) };
  }, { role, bg: BACKGROUND });
}

async function noHorizontalOverflow(page) {
  return page.evaluate(() => {
    const doc = document.documentElement;
    const wide = [...document.querySelectorAll("body *")].filter((el) => {
      const r = el.getBoundingClientRect();
      return r.width > 0 && r.right > doc.clientWidth + 1 && getComputedStyle(el).position !== "fixed";
    }).slice(0, 5).map((el) => `${el.tagName.toLowerCase()}.${[...el.classList].join(".")} right=${Math.round(el.getBoundingClientRect().right)}`);
    return { scrollWidth: doc.scrollWidth, clientWidth: doc.clientWidth, wide };
  });
}

async function serverError(file, name) {
  const form = new FormData();
  form.append("file", new Blob([await readFile(file)]), name);
  const r = await fetch(`${BASE}/v1/jobs`, { method: "POST", body: form });
  return { status: r.status, ...(await r.json()).error };
}

async function main() {
  await mkdir(OUT, { recursive: true });
  const { browser, page, allow } = await openBrowser();
  try {
    if (opt.phase === "variants") await variants(page, opt.job);
    else await mainPhase(page, allow);
    check("no console errors", result.consoleErrors.length === 0, result.consoleErrors.join(" | "));
    result.ok = true;
  } catch (exc) {
    result.ok = false;
    result.error = exc.message;
    try { await shot(page, `failure-${opt.phase}`); } catch { /* the page may be gone */ }
  } finally {
    result.wallS = Number(((Date.now() - t00) / 1000).toFixed(1));
    await browser.close();
  }
  process.stdout.write(JSON.stringify(result) + "\n");
  process.exit(result.ok ? 0 : 1);
}

async function openBrowser() {
  const browser = await chromium.launch({
    executablePath: opt.chromium, headless: true,
    args: ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-quic",
      "--no-first-run", "--disable-component-update", "--disable-sync",
      // WebGL on the CPU (SwiftShader): headless Chromium 156 here has it anyway; newer
      // builds stop falling back to it silently, so ask for it.
      "--use-angle=swiftshader", "--enable-unsafe-swiftshader"],
  });
  const context = await browser.newContext({ viewport: { width: 1280, height: 800 }, acceptDownloads: true });
  const page = await context.newPage();
  // Chromium logs every non-2xx fetch as a console error: only the one refusal the
  // test provokes on purpose is allowed, once.
  const allowance = { status: null };
  page.on("console", (msg) => {
    if (msg.type() !== "error") return;
    const text = msg.text();
    if (allowance.status && text.includes(`status of ${allowance.status}`)) { allowance.status = null; return; }
    result.consoleErrors.push(text);
  });
  page.on("pageerror", (err) => result.consoleErrors.push(`pageerror: ${err.message}`));
  const offline = [];
  page.on("request", (req) => { if (!req.url().startsWith(BASE) && !req.url().startsWith("blob:") && !req.url().startsWith("data:")) offline.push(req.url()); });
  result.offlineViolations = offline;
  return { browser, page, allow: (status) => { allowance.status = status; } };
}

async function mainPhase(page, allow) {
  await page.goto(`${BASE}/`, { waitUntil: "networkidle" });
  check("page title", (await page.title()) === "to2cad");
  const webgl = await page.evaluate(() => !!document.createElement("canvas").getContext("webgl2"));
  check("WebGL2 available in headless Chromium", webgl);

  // 1. A text file renamed .stl: the server's error (code + message) appears as sent.
  const expected = await serverError(opt.bad, path.basename(opt.bad));
  allow(expected.status);
  await page.setInputFiles("#file", opt.bad);
  await page.click("#upload-form button[type=submit]");
  const msg = page.locator("#upload-message");
  await msg.waitFor({ state: "visible", timeout: 10_000 });
  await page.waitForFunction(() => document.querySelector("#upload-message")?.dataset.code, null, { timeout: 10_000 });
  const shown = await msg.innerText();
  check("bad file: server message shown", shown.includes(expected.message) && shown.includes(expected.code),
    `expected ${expected.code}: ${expected.message}; shown: ${shown}`);
  result.badFile = { status: expected.status, code: expected.code, message: expected.message };
  await shot(page, "desktop-bad-upload");

  // Client-side check: no file chosen.
  await page.evaluate(() => { const f = document.querySelector("#upload-form"); f.reset(); f.file.dispatchEvent(new Event("change")); });
  await page.click("#upload-form button[type=submit]");
  check("client check: no file", (await msg.innerText()).includes("Choose an STL file"));

  // 2. The corpus case: progress to done, then the first 3D view.
  // Drag and drop, as a user would: a DataTransfer holding the STL dropped on the zone.
  const stlBytes = (await readFile(opt.stl)).toString("base64");
  await page.evaluate(({ b64, name }) => {
    const bin = Uint8Array.from(atob(b64), (c) => c.charCodeAt(0));
    const dt = new DataTransfer();
    dt.items.add(new File([bin], name, { type: "model/stl" }));
    const zone = document.querySelector("#dropzone");
    zone.dispatchEvent(new DragEvent("dragenter", { dataTransfer: dt, bubbles: true, cancelable: true }));
    zone.dispatchEvent(new DragEvent("drop", { dataTransfer: dt, bubbles: true, cancelable: true }));
  }, { b64: stlBytes, name: path.basename(opt.stl) });
  check("drop: file shown in the zone", (await page.locator(".dz-file").innerText()).includes(path.basename(opt.stl)));
  // faceted: the fast, always-valid strategy ("auto" grows slower as strategies land).
  await page.selectOption("select[name=strategy]", "faceted");
  const tUpload = Date.now();
  await page.click("#upload-form button[type=submit]");
  await page.waitForURL(/#\/jobs\/[^/]+$/, { timeout: 30_000 });
  const jobId = decodeURIComponent(page.url().split("#/jobs/")[1]);
  result.jobId = jobId;
  log("job", jobId);
  const seen = { fractions: [], stages: new Set() };
  const deadline = Date.now() + JOB_TIMEOUT_MS;
  let rendered = false, sawRunning = false;
  while (Date.now() < deadline) {
    const state = await page.evaluate((id) => {
      const bar = document.querySelector(".job-progress [role=progressbar]");
      const row = document.querySelector(`.job-row[data-job-id="${id}"]`);
      return {
        value: bar && !bar.closest("[hidden]") ? Number(bar.getAttribute("aria-valuenow")) : null,
        stage: document.querySelector(".job-progress .job-stage")?.textContent || null,
        rowStatus: row?.dataset.status || null,
        rowValue: Number(row?.querySelector("[role=progressbar]")?.getAttribute("aria-valuenow")),
        rendered: document.querySelector(".viewer-host[data-role=original]")?.dataset.rendered === "true",
        failed: document.querySelector(".job-page > .notice.error:not([hidden])")?.innerText || null,
      };
    }, jobId);
    if (state.value != null) seen.fractions.push(state.value);
    if (state.stage) seen.stages.add(state.stage);
    if (state.rowStatus === "running") sawRunning = true;
    if (state.failed) check("job succeeded", false, state.failed);
    if (!seen.midShot && state.value != null && state.value >= 20) {
      seen.midShot = true;
      await shot(page, "desktop-running");
    }
    if (state.rendered) { rendered = true; seen.final = state; break; }
    await page.waitForTimeout(200);
  }
  const firstViewS = (Date.now() - tUpload) / 1000;
  check("viewer rendered before the timeout", rendered, `${JOB_TIMEOUT_MS / 1000} s`);
  result.timings.uploadToFirstViewS = Number(firstViewS.toFixed(2));
  // The page's own share: from the job's success (as the list showed it) to the first frame.
  result.timings.succeededToFirstViewS = await page.evaluate((id) => {
    const m = window.__to2cad || {};
    const s = m.succeeded?.[id], f = m.firstView?.[id];
    return s != null && f != null ? Number(((f - (s - m.uploads[id])) / 1000).toFixed(2)) : null;
  }, jobId);
  result.timings.pageFirstViewS = await page.evaluate((id) => (window.__to2cad?.firstView?.[id] ?? NaN) / 1000, jobId);
  log("first view after", firstViewS.toFixed(1), "s");
  const increasing = seen.fractions.every((v, i) => i === 0 || v >= seen.fractions[i - 1]);
  check("live progress seen and monotonic", seen.fractions.length >= 2 && increasing,
    `samples ${seen.fractions.length}, first ${seen.fractions[0]}, last ${seen.fractions.at(-1)}`);
  check("stage names shown", seen.stages.size >= 2, [...seen.stages].join(" | "));
  result.stagesSeen = [...seen.stages];
  check("job row went through running", sawRunning);
  await page.waitForFunction((id) => {
    const row = document.querySelector(`.job-row[data-job-id="${id}"]`);
    return row?.dataset.status === "succeeded" && row.querySelector("[role=progressbar]").getAttribute("aria-valuenow") === "100";
  }, jobId, { timeout: 10_000 });
  check("job row: succeeded at 100 %", true);

  // 3. The canvas is not blank; layers toggle (keyboard S and R) and change the picture.
  await page.waitForTimeout(300);
  const full = await canvasStats(page, "original");
  check("canvas renders non-blank", full && full.fraction > 0.03, JSON.stringify(full));
  result.canvas = full;
  await shot(page, "viewer-canvas", page.locator(".viewer-host[data-role=original] canvas"));
  await page.locator(".viewer-host[data-role=original] canvas").focus();
  await page.keyboard.press("s");
  await page.waitForTimeout(400);
  const both = await canvasStats(page, "original");
  const seeThrough = await page.locator(".viewer-host[data-role=original]").getAttribute("data-see-through");
  check("skeleton shows through the translucent solid (S with R on)",
    seeThrough === "true" && both.warm > 20, JSON.stringify({ seeThrough, ...both }));
  await page.keyboard.press("r");
  await page.waitForTimeout(400);
  const skeletonOnly = await canvasStats(page, "original");
  const boxes = await page.evaluate(() => Object.fromEntries([...document.querySelectorAll("[data-layer]")].map((b) => [b.dataset.layer, b.checked])));
  check("keyboard toggles layers", boxes.skeleton === true && boxes.reconstruction === false, JSON.stringify(boxes));
  check("skeleton node drawn in thickness colours", skeletonOnly.drawn > 500 && skeletonOnly.warm > 20, JSON.stringify(skeletonOnly));
  await page.keyboard.press("g");
  await page.waitForTimeout(300);
  await shot(page, "viewer-skeleton-ghost", page.locator(".viewer-block"));
  await page.keyboard.press("g");
  await page.keyboard.press("s");
  await page.keyboard.press("r");
  await page.waitForTimeout(300);
  check("legend shows the 2r range", /mm/.test(await page.locator(".legend").innerText()));

  // 4. Key figures of the report.
  const figures = await page.locator("table.figures").innerText();
  for (const label of ["Strategy", "Faces", "Edit check", "Islands dropped", "Volume", "Volume deviation", "Stiffness ratio"]) {
    check(`figure: ${label}`, figures.includes(label), figures);
  }
  check("figure values filled", /faceted/.test(figures) && /mm³/.test(figures), figures);
  const filesLine = await page.locator(".job-meta [data-meta=files]").innerText();
  check("params line names the uploaded file", filesLine.includes(path.basename(opt.stl)), filesLine);
  const sicn = await page.locator("table.figures abbr.sicn").getAttribute("title");
  check("min SICN explained in a tooltip", /condition number/.test(sicn || ""), sicn);
  const elapsedTexts = await page.evaluate(() => [...document.querySelectorAll(".job-meta dd, .t-total")]
    .map((el) => el.textContent).filter((t) => /\d/.test(t) && !/[0-9a-f]{32}/.test(t)));
  check("one elapsed time on the page", !/Pipeline time/.test(figures)
    && (await page.locator(".t-total").innerText()).replace("Elapsed ", "")
       === (await page.locator(".job-meta [data-meta=elapsed]").innerText()), JSON.stringify(elapsedTexts));
  const stagesText = await page.locator(".timings").innerText();
  check("stage timings listed", ["ingest", "medial", "export"].every((s) => stagesText.includes(s)), stagesText);

  // 5. Download the STEP.
  const [download] = await Promise.all([
    page.waitForEvent("download", { timeout: 30_000 }),
    page.click('[data-artifact="model.step"]'),
  ]);
  const stepFile = path.join(OUT, "download-model.step");
  await download.saveAs(stepFile);
  const head = (await readFile(stepFile)).subarray(0, 12).toString("latin1");
  check("STEP download starts with ISO-10303-21", head === "ISO-10303-21", head);
  check("download named model.step", download.suggestedFilename() === "model.step", download.suggestedFilename());
  const nArtifacts = await page.locator("[data-artifact]").count();
  check("a download button per artifact", nArtifacts >= 8, nArtifacts);

  // 6. Layouts: 1280x800 job page and home, then phone width.
  await page.evaluate(() => { window.scrollTo(0, 0); document.getElementById("main").scrollTo(0, 0); });
  await page.waitForTimeout(200);
  await shot(page, "desktop-1280x800-job");
  let of = await noHorizontalOverflow(page);
  check("1280x800 job page: no horizontal overflow", of.scrollWidth <= of.clientWidth, JSON.stringify(of));

  // 8. Cancel and delete a second job from the list (keyboard: Enter on the buttons).
  await page.goto(`${BASE}/#/`);
  await page.setInputFiles("#file", opt.stl);
  await page.click("#upload-form button[type=submit]");
  await page.waitForURL(/#\/jobs\/[^/]+$/);
  const second = decodeURIComponent(page.url().split("#/jobs/")[1]);
  const row = page.locator(`.job-row[data-job-id="${second}"]`);
  await row.locator("[data-action=cancel]").focus();
  await page.keyboard.press("Enter");
  await page.waitForFunction((id) => document.querySelector(`.job-row[data-job-id="${id}"]`)?.dataset.status === "cancelled", second, { timeout: 30_000 });
  check("cancel: job shows cancelled", true);
  await row.locator("[data-action=delete]").click();
  check("delete asks for confirmation", (await row.locator("[data-action=delete]").innerText()).includes("Confirm"));
  await row.locator("[data-action=delete]").click();
  await page.waitForFunction((id) => !document.querySelector(`.job-row[data-job-id="${id}"]`), second, { timeout: 10_000 });
  const gone = await fetch(`${BASE}/v1/jobs/${second}`);
  check("delete: job gone from the list and the API", gone.status === 404, gone.status);

  await page.goto(`${BASE}/#/jobs/${jobId}`);
  await page.waitForFunction(() => document.querySelector(".viewer-host[data-role=original]")?.dataset.rendered === "true", null, { timeout: 30_000 });
  await page.goto(`${BASE}/#/`);
  await page.waitForSelector(".job-row");
  await shot(page, "desktop-1280x800-home");
  of = await noHorizontalOverflow(page);
  check("1280x800 home: no horizontal overflow", of.scrollWidth <= of.clientWidth, JSON.stringify(of));

  await page.setViewportSize({ width: 390, height: 844 });
  await page.waitForTimeout(300);
  await shot(page, "phone-390x844-home");
  of = await noHorizontalOverflow(page);
  check("390x844 home: no horizontal overflow", of.scrollWidth <= of.clientWidth, JSON.stringify(of));
  await page.click(`.job-row[data-job-id="${jobId}"] a.job-name`);
  await page.waitForFunction(() => document.querySelector(".viewer-host[data-role=original]")?.dataset.rendered === "true", null, { timeout: 30_000 });
  await page.waitForTimeout(300);
  await shot(page, "phone-390x844-job");
  const phoneCanvas = await canvasStats(page, "original");
  check("390x844: canvas renders non-blank", phoneCanvas && phoneCanvas.fraction > 0.03, JSON.stringify(phoneCanvas));
  of = await noHorizontalOverflow(page);
  check("390x844 job page: no horizontal overflow", of.scrollWidth <= of.clientWidth, JSON.stringify(of));
  await page.screenshot({ path: path.join(OUT, "phone-390x844-job-full.png"), fullPage: true });
  result.screenshots.push(path.join(OUT, "phone-390x844-job-full.png"));

  check("only same-origin requests (works offline)", result.offlineViolations.length === 0, result.offlineViolations.join(", "));
}

async function variants(page, jobId) {
  await page.goto(`${BASE}/#/jobs/${jobId}`, { waitUntil: "networkidle" });
  await page.waitForFunction(() => document.querySelector(".viewer-host[data-role=original]")?.dataset.rendered === "true", null, { timeout: 30_000 });
  const slider = page.locator("#ts-slider");
  await slider.focus();
  // From 1.25: one step up with the keyboard, to x1.30 (the slider is keyboard-usable).
  await slider.fill("1.25");
  await page.keyboard.press("ArrowRight");
  const value = await slider.inputValue();
  check("slider moves with the keyboard", Math.abs(Number(value) - 1.3) < 1e-6, value);
  check("slider label follows", (await page.locator("#create-variant").innerText()).includes("1.30"));
  const tVariant = Date.now();
  const [response] = await Promise.all([
    page.waitForResponse((r) => r.url().endsWith(`/v1/jobs/${jobId}/variants`) && r.request().method() === "POST"),
    page.click("#create-variant"),
  ]);
  const body = await response.json();
  check("variant created: 202 with parent_id", response.status() === 202 && body.parent_id === jobId,
    `${response.status()} ${JSON.stringify(body).slice(0, 300)}`);
  check("variant inherits the params, thickness x1.3", body.params?.thickness_scale === 1.3 && body.params?.strategy === "faceted",
    JSON.stringify(body.params));
  await page.waitForSelector(".pane[data-role=variant]", { timeout: 10_000 });
  check("variant pane next to the original", (await page.locator(".compare").getAttribute("data-panes")) === "2");
  const done = await page.waitForFunction((id) => {
    const host = document.querySelector(".viewer-host[data-role=variant]");
    if (host?.dataset.rendered === "true") return "rendered";
    const row = document.querySelector(`.job-row[data-job-id="${id}"]`);
    return row && ["failed", "cancelled"].includes(row.dataset.status) ? row.dataset.status : false;
  }, body.id, { timeout: JOB_TIMEOUT_MS, polling: 250 }).then((h) => h.jsonValue());
  const overlay = await page.locator(".pane[data-role=variant] .viewer-overlay").innerText().catch(() => "");
  check("variant job succeeded and is shown", done === "rendered", `${done}: ${overlay}`);
  result.timings.variantToViewS = Number(((Date.now() - tVariant) / 1000).toFixed(2));
  await page.waitForTimeout(300);
  const stats = await canvasStats(page, "variant");
  check("variant canvas non-blank", stats && stats.fraction > 0.02, JSON.stringify(stats));
  const table = await page.locator("table.figures").innerText();
  check("figures compare original and variant", /Original/i.test(table) && /Variant ×1\.3/i.test(table) && /Change/i.test(table), table);
  await page.evaluate(() => { window.scrollTo(0, 0); document.getElementById("main").scrollTo(0, 0); });
  await page.waitForTimeout(200);
  await shot(page, "desktop-1280x800-variant");
  const of = await noHorizontalOverflow(page);
  check("1280x800 with variant: no horizontal overflow", of.scrollWidth <= of.clientWidth, JSON.stringify(of));
  result.variant = { id: body.id, parent_id: body.parent_id, thickness_scale: body.params?.thickness_scale };
}

main().catch((exc) => {
  process.stdout.write(JSON.stringify({ ok: false, error: String(exc?.stack || exc) }) + "\n");
  process.exit(1);
});
