// Load the classroom web view in Debian's headless Chromium and take two screenshots.
//
// Usage (tests/test_web_view.py runs it):
//
//   node tests/web/classroom_view.mjs URL OUT_DIR [FIRST_S] [GAP_S]
//
// Waits FIRST_S seconds of real time after the page loads (the WASM client fetches its assets
// and the model, and SwiftShader compiles the shaders: a one-shot `--screenshot` with a virtual
// time budget is unreliable), saves OUT_DIR/first.png, waits GAP_S more, saves OUT_DIR/second.png
// (and more with SHOTS=N), and prints one JSON line: the screenshots, every WebSocket the page opened (URL, frames
// received, frames received during the gap, open at the end?) and the page's console lines.
//
// The browser is the machine's own (`command -v chromium`, or $CHROMIUM): playwright-core is
// only the driver and never downloads a browser.

import { execFileSync } from "node:child_process";
import { mkdtempSync, rmSync } from "node:fs";
import { tmpdir } from "node:os";
import { join } from "node:path";

import { chromium } from "playwright-core";

const [url, outDir, firstArg = "8", gapArg = "3"] = process.argv.slice(2);
if (!url || !outDir) {
  console.error("usage: node classroom_view.mjs URL OUT_DIR [FIRST_S] [GAP_S]");
  process.exit(2);
}
const firstMs = Number(firstArg) * 1000;
// SHOTS=N takes N screenshots GAP_S apart (default 2: first.png, second.png, then shotK.png).
const count = Number(process.env.SHOTS ?? "2");
// The page's size: a small window by default, a projector's with VIEWPORT=1280x720.
const [width, height] = (process.env.VIEWPORT ?? "480x360").split("x").map(Number);
const gapMs = Number(gapArg) * 1000;

function chromiumPath() {
  if (process.env.CHROMIUM) return process.env.CHROMIUM;
  return execFileSync("sh", ["-c", "command -v chromium"], { encoding: "utf8" }).trim();
}

// The flags these machines need: no sandbox as root, software WebGL2 (SwiftShader), and no
// background traffic to Google's hosts (the network is closed; every attempt is refused); a fresh
// profile directory each run (Playwright passes it as --user-data-dir).
const profile = mkdtempSync(join(tmpdir(), "gimbal-chromium-"));
const args = [
  "--headless",
  "--no-sandbox",
  "--disable-gpu",
  "--disable-quic",
  "--no-first-run",
  "--disable-background-networking",
  "--disable-component-update",
  "--disable-sync",
  "--enable-unsafe-swiftshader",
];

const t0 = Date.now();
const timings = {}; // milliseconds since the script started, per step
const sockets = [];
const consoleLines = [];
let gapStarted = false;
const context = await chromium.launchPersistentContext(profile, {
  executablePath: chromiumPath(),
  args,
  headless: true,
  viewport: { width, height },
});
try {
  timings.launched = Date.now() - t0;
  const page = context.pages()[0] ?? (await context.newPage());
  page.on("console", (msg) => consoleLines.push(`${msg.type()}: ${msg.text()}`));
  page.on("pageerror", (err) => consoleLines.push(`pageerror: ${err.message}`));
  page.on("websocket", (ws) => {
    const entry = { url: ws.url(), received: 0, receivedInGap: 0, open: true };
    sockets.push(entry);
    ws.on("framereceived", () => {
      entry.received += 1;
      if (gapStarted) entry.receivedInGap += 1;
    });
    ws.on("close", () => {
      entry.open = false;
    });
  });
  await page.goto(url, { waitUntil: "load", timeout: 15000 });
  timings.loaded = Date.now() - t0;
  await page.waitForTimeout(firstMs);
  const shots = [];
  for (let k = 0; k < count; k += 1) {
    if (k > 0) {
      gapStarted = true;
      await page.waitForTimeout(gapMs);
    }
    const shot = join(outDir, k === 0 ? "first.png" : k === 1 ? "second.png" : `shot${k}.png`);
    timings[`shot${k}Start`] = Date.now() - t0;
    await page.screenshot({ path: shot });
    timings[`shot${k}`] = Date.now() - t0;
    shots.push(shot);
  }
  const title = await page.title();
  console.log(JSON.stringify({ title, timings, shots, sockets, console: consoleLines }));
} finally {
  await context.close();
  rmSync(profile, { recursive: true, force: true });
}
