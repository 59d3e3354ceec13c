// Drives headless chromium over the DevTools protocol: waits until Studio has read the
// export (its topic list shows `want`) and the Image panel drew a frame, or gives up after
// `limit_s`; then writes the page's text and a screenshot. Usage:
//   node drive.js DEVTOOLS_PORT WANT LIMIT_S OUT_TEXT OUT_PNG
const [port, want, limitS, outText, outPng] = process.argv.slice(2);
const WebSocket = require(process.env.WS_MODULE);
const fs = require("fs");
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
(async () => {
  let page;
  for (let i = 0; i < 50 && !page; i++) {
    try {
      const list = await (await fetch(`http://127.0.0.1:${port}/json`)).json();
      page = list.find((t) => t.type === "page");
    } catch (_) {}
    if (!page) await sleep(200);
  }
  if (!page) throw new Error("no page from chromium's DevTools endpoint");
  const ws = new WebSocket(page.webSocketDebuggerUrl, { perMessageDeflate: false });
  await new Promise((r, j) => { ws.on("open", r); ws.on("error", j); });
  let id = 0; const waiting = new Map();
  ws.on("message", (m) => { const d = JSON.parse(m); if (waiting.has(d.id)) { waiting.get(d.id)(d); waiting.delete(d.id); } });
  const call = (method, params = {}) => new Promise((r) => { const k = ++id; waiting.set(k, r); ws.send(JSON.stringify({ id: k, method, params })); });
  const text = async () => ((await call("Runtime.evaluate", { expression: "document.body.innerText", returnByValue: true })).result.result.value || "");
  const start = Date.now(); let t = "";
  while (Date.now() - start < +limitS * 1000) {
    t = await text();
    // Loaded: the topics are listed and no panel still waits for images.
    if (t.includes(want) && !t.includes("Waiting for images") && !t.includes("Waiting for data")) break;
    await sleep(1000);
  }
  await sleep(2000); // let the panels paint the frame they have
  t = await text();
  fs.writeFileSync(outText, t);
  const shot = await call("Page.captureScreenshot", { format: "png" });
  fs.writeFileSync(outPng, Buffer.from(shot.result.data, "base64"));
  // What Studio lists under Problems (the tab's text after a click).
  await call("Runtime.evaluate", { expression:
    "[...document.querySelectorAll('[role=tab],button')].find((e) => (e.innerText || '').startsWith('Problems'))?.click()" });
  await sleep(1000);
  fs.writeFileSync(outText.replace(/\.txt$/, ".problems.txt"), await text());
  console.log(`waited ${((Date.now() - start) / 1000).toFixed(1)} s`);
  ws.close(); process.exit(0);
})().catch((e) => { console.error(String(e)); process.exit(1); });
