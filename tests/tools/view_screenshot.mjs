// A screenshot of `rig view DIR --web` in headless Chromium, for a machine without a display
// (not part of CI). Drives Chromium over its DevTools protocol: the viewer needs real wall
// time to load and software GL to render (see /work/shared/notes/headless-viewer.md).
//
//   node --experimental-websocket tests/tools/view_screenshot.mjs RUN_DIR OUT.png [--wait 40] [--click X,Y ...]
//
// The viewer opens the file live, following its end. --click X,Y clicks there (CSS pixels of
// the 1600x1000 window) after the wait, waiting 5 s after each: 328,50 is the "targets" tab.
// Needs /usr/bin/chromium (Debian package `chromium`).

import { spawn } from "node:child_process";
import { writeFileSync } from "node:fs";
import { createServer } from "node:net";
import path from "node:path";

const args = process.argv.slice(2);
const [runDir, outPng] = args;
if (!runDir || !outPng) {
  console.error("usage: view_screenshot.mjs RUN_DIR OUT.png [--wait S] [--click X,Y ...]");
  process.exit(2);
}
const waitS = Number(args[args.indexOf("--wait") + 1]) || 40;
const clicks = args.flatMap((a, i) => (a === "--click" ? [args[i + 1].split(",").map(Number)] : []));
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
const freePort = () =>
  new Promise((resolve) => {
    const s = createServer().listen(0, "127.0.0.1", () => {
      const { port } = s.address();
      s.close(() => resolve(port));
    });
  });

const root = path.resolve(path.dirname(new URL(import.meta.url).pathname), "../..");
const [webPort, grpcPort, devtoolsPort] = [await freePort(), await freePort(), await freePort()];
const rig = spawn(path.join(root, ".venv/bin/rig"), ["view", runDir, "--web", "--port", webPort, "--grpc-port", grpcPort],
  { stdio: ["ignore", "ignore", "pipe"] });
const url = await new Promise((resolve, reject) => {
  let text = "";
  rig.stderr.on("data", (chunk) => {
    text += chunk;
    const found = text.match(/http:\/\/127\.0\.0\.1:\d+\/\?url=\S+/);
    if (found) resolve(found[0]);
  });
  rig.on("exit", (code) => reject(new Error(`rig view exited ${code}: ${text}`)));
});
console.log(`rig view printed ${url}`);

const chromium = spawn("/usr/bin/chromium", [
  "--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist",
  "--window-size=1600,1000", `--remote-debugging-port=${devtoolsPort}`, "--user-data-dir=/tmp/view-screenshot-profile",
  "about:blank",
], { stdio: "ignore" });

const cleanUp = () => {
  chromium.kill();
  rig.kill("SIGINT"); // rig ends the viewer's process group
};
for (const name of ["SIGINT", "SIGTERM"]) {
  process.on(name, () => {
    cleanUp();
    process.exit(130);
  });
}
try {
  let pages;
  for (let i = 0; i < 100; i++) {
    try {
      pages = await (await fetch(`http://127.0.0.1:${devtoolsPort}/json/list`)).json();
      if (pages.some((p) => p.type === "page")) break;
    } catch {}
    await sleep(200);
  }
  const page = pages.find((p) => p.type === "page");
  const ws = new WebSocket(page.webSocketDebuggerUrl);
  await new Promise((r) => ws.addEventListener("open", r));
  let nextId = 0;
  const waiting = new Map();
  ws.addEventListener("message", (event) => {
    const message = JSON.parse(event.data);
    if (message.id && waiting.has(message.id)) {
      waiting.get(message.id)(message);
      waiting.delete(message.id);
    }
  });
  const send = (method, params = {}, timeoutS = 120) =>
    new Promise((resolve, reject) => {
      const id = ++nextId;
      const timer = setTimeout(() => reject(new Error(`${method}: no answer within ${timeoutS} s`)), timeoutS * 1000);
      waiting.set(id, (message) => {
        clearTimeout(timer);
        resolve(message);
      });
      ws.send(JSON.stringify({ id, method, params }));
    });
  await send("Page.enable");
  await send("Emulation.setDeviceMetricsOverride", { width: 1600, height: 1000, deviceScaleFactor: 1, mobile: false });
  await send("Page.navigate", { url: `${url}&renderer=webgl` });
  console.log(`waiting ${waitS} s for the viewer to load`);
  await sleep(waitS * 1000);
  const click = async ([x, y]) => {
    for (const type of ["mouseMoved", "mousePressed", "mouseReleased"]) {
      await send("Input.dispatchMouseEvent", { type, x, y, button: "left", clickCount: 1 });
    }
  };
  for (const xy of clicks) {
    await click(xy);
    console.log(`clicked ${xy}`);
    await sleep(5000);
  }
  const shot = await send("Page.captureScreenshot", { format: "png" });
  writeFileSync(outPng, Buffer.from(shot.result.data, "base64"));
  console.log(`wrote ${outPng}`);
  ws.close();
} finally {
  cleanUp();
}
