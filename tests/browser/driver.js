// A headless Chromium page driven over stdin/stdout for tests/clients/test_viewer.py: one JSON command per input
// line, one JSON reply per output line ({"ok": true, "value": ...} or {"ok": false, "error": "..."}).
// Uses the system's Chromium through playwright-core (no browser download).
//
// Commands: open {url, width, height, executable} (starts Chromium once, then navigates) · eval {expression}
// · wait_for {expression, timeout_ms} · screenshot {path} · select {selector, value} · click {selector}
// · set_files {selector, path} · pixel_diff {a, b, clip: {x, y, width, height}, threshold} · page_errors · close

"use strict";

const fs = require("fs");
const os = require("os");
const path = require("path");
const readline = require("readline");
const { chromium } = require("playwright-core");

const CHROMIUM_FLAGS = [
  "--headless",
  "--no-sandbox",
  "--disable-gpu",
  "--disable-background-networking",
  "--disable-component-update",
  "--disable-sync",
  "--no-first-run",
];

let context = null;
let page = null;
let profile = null;
const pageErrors = [];

/** Open `url`, first starting Chromium (fresh profile, page of the given size) unless it already runs. */
async function open({ url, width = 1280, height = 720, executable = "/usr/bin/chromium" }) {
  if (!context) {
    profile = fs.mkdtempSync(path.join(os.tmpdir(), "gesturecast-chromium-"));
    context = await chromium.launchPersistentContext(profile, {
      executablePath: executable,
      headless: true,
      args: CHROMIUM_FLAGS,
      viewport: { width, height },
    });
    page = context.pages()[0] || (await context.newPage());
    page.on("pageerror", (error) => pageErrors.push(error.message));
  }
  await page.goto(url);
  return page.url();
}

/** Count pixels that differ (any channel by more than `threshold`) between two PNG files inside `clip`. */
async function pixelDiff({ a, b, clip, threshold = 8 }) {
  const encode = (file) => `data:image/png;base64,${fs.readFileSync(file).toString("base64")}`;
  return page.evaluate(
    async ([first, second, box, limit]) => {
      const pixels = async (url) => {
        const bitmap = await createImageBitmap(await (await fetch(url)).blob());
        const canvas = new OffscreenCanvas(box.width, box.height);
        const ctx = canvas.getContext("2d");
        ctx.drawImage(bitmap, box.x, box.y, box.width, box.height, 0, 0, box.width, box.height);
        return ctx.getImageData(0, 0, box.width, box.height).data;
      };
      const [p, q] = [await pixels(first), await pixels(second)];
      let changed = 0;
      for (let i = 0; i < p.length; i += 4) {
        if (Math.abs(p[i] - q[i]) > limit || Math.abs(p[i + 1] - q[i + 1]) > limit || Math.abs(p[i + 2] - q[i + 2]) > limit) {
          changed += 1;
        }
      }
      return { changed, total: p.length / 4 };
    },
    [encode(a), encode(b), clip, threshold],
  );
}

const commands = {
  open,
  eval: ({ expression }) => page.evaluate(expression),
  wait_for: async ({ expression, timeout_ms = 10000 }) =>
    (await page.waitForFunction(expression, null, { timeout: timeout_ms, polling: 50 })).jsonValue(),
  screenshot: async ({ path: file }) => {
    await page.screenshot({ path: file });
    return file;
  },
  select: ({ selector, value }) => page.selectOption(selector, value),
  click: ({ selector }) => page.click(selector),
  set_files: ({ selector, path: file }) => page.setInputFiles(selector, file).then(() => file),
  pixel_diff: pixelDiff,
  page_errors: () => pageErrors.slice(),
  close: async () => {
    if (context) await context.close();
    if (profile) fs.rmSync(profile, { recursive: true, force: true });
    context = page = null;
    return true;
  },
};

async function main() {
  const lines = readline.createInterface({ input: process.stdin });
  for await (const line of lines) {
    if (!line.trim()) continue;
    let reply;
    try {
      const { command, ...args } = JSON.parse(line);
      if (!(command in commands)) throw new Error(`unknown command ${command}`);
      reply = { ok: true, value: (await commands[command](args)) ?? null };
    } catch (error) {
      reply = { ok: false, error: String(error && error.message ? error.message : error) };
    }
    process.stdout.write(`${JSON.stringify(reply)}\n`);
  }
  await commands.close();
}

main();
