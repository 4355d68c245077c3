// The API docs pages offline, in a real Chromium (playwright-core): every request that
// does not go to the server under test is aborted and counted, and both pages must
// still render every operation of /openapi.json.
//
//   node docs.mjs --base-url URL [--chromium PATH]
//
// Prints one JSON line: {ok, operations, swaggerOperations, redocOperations, blocked,
// pageErrors}; exit 0 = passed.

import { parseArgs } from "node:util";
import { chromium } from "playwright-core";

const { values: opt } = parseArgs({
  options: {
    "base-url": { type: "string" },
    chromium: { type: "string", default: "/usr/bin/chromium" },
  },
});
const BASE = opt["base-url"].replace(/\/$/, "");
const result = { ok: false, blocked: [], pageErrors: [] };

const browser = await chromium.launch({ executablePath: opt.chromium, args: ["--no-sandbox"] });
try {
  const context = await browser.newContext();
  await context.route("**/*", (route) => {
    const url = route.request().url();
    if (url.startsWith(BASE) || url.startsWith("data:") || url.startsWith("blob:")) {
      return route.continue();
    }
    result.blocked.push(url);
    return route.abort("internetdisconnected");
  });
  const page = await context.newPage();
  page.on("pageerror", (err) => result.pageErrors.push(String(err).slice(0, 300)));

  const spec = await (await context.request.get(`${BASE}/openapi.json`)).json();
  const methods = ["get", "put", "post", "delete", "patch", "head", "options"];
  result.operations = Object.values(spec.paths)
    .reduce((n, item) => n + Object.keys(item).filter((m) => methods.includes(m)).length, 0);

  await page.goto(`${BASE}/docs`);
  await page.waitForSelector(".opblock", { timeout: 90_000 });
  result.swaggerOperations = await page.locator(".opblock").count();
  result.swaggerTitle = (await page.locator(".info .title").first().innerText()).trim();

  await page.goto(`${BASE}/redoc`);
  await page.waitForSelector('[data-section-id^="operation/"]', { timeout: 90_000 });
  result.redocOperations = await page.locator('[data-section-id^="operation/"]').count();

  result.ok = result.blocked.length === 0 && result.pageErrors.length === 0
    && result.swaggerOperations === result.operations
    && result.redocOperations === result.operations;
} catch (err) {
  result.error = String(err).slice(0, 1000);
} finally {
  await browser.close();
}
process.stdout.write(JSON.stringify(result) + "\n");
process.exit(result.ok ? 0 : 1);
