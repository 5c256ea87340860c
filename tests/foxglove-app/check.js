#!/usr/bin/env node
// Opens a Formation recording (or the live view) with a layout in Foxglove Studio (the
// open-source @foxglove/studio-base 1.48.0 bundle, served by this script) in headless Chromium,
// checks that the app reads every channel and shows what the layout asks for, and can save a
// screenshot.
//
//   node check.js (--mcap run.mcap | --ws ws://127.0.0.1:8765) --layout docs/foxglove-layout.json
//                 [--expect TEXT]... [--seek S] [--log TEXT] [--screenshot PNG] [--timeout S]
//
// Checks, each printing one "ok <step>: ..." line:
//   load     the app opens the file or connects (a duration is shown) with no "Player problem":
//            every channel's JSON schema parsed and every message decoded;
//   topics   the data source lists every --expect text (topic and schema names);
//   panels   the layout's panels are there: a WebGL canvas (3D) and the titles of its plots;
//   log      with --seek S and --log TEXT: played from S s, the Log panel shows TEXT.
// Exit 0 when every check passed, 1 at the first failure (one "error: <step>: ..." line on
// stderr), 2 when --timeout ran out. Chromium: /usr/bin/chromium or $CHROMIUM.

"use strict";
const fs = require("fs");
const http = require("http");
const path = require("path");
const { chromium } = require("playwright-core");

function parseArgs(argv) {
  const args = { expect: [], timeout: 120, width: 1600, height: 900 };
  for (let i = 0; i < argv.length; i++) {
    const [key, value] = [argv[i], argv[i + 1]];
    const take = () => {
      if (value === undefined) usage(`${key} needs a value`);
      i++;
      return value;
    };
    switch (key) {
      case "--mcap": args.mcap = take(); break;
      case "--ws": args.ws = take(); break;
      case "--layout": args.layout = take(); break;
      case "--expect": args.expect.push(take()); break;
      case "--seek": args.seek = Number(take()); break;
      case "--log": args.log = take(); break;
      case "--screenshot": args.screenshot = take(); break;
      case "--timeout": args.timeout = Number(take()); break;
      default: usage(`unknown argument ${key}`);
    }
  }
  if (!args.mcap === !args.ws || !args.layout) usage("--layout and one of --mcap and --ws are required");
  if (args.ws && args.seek !== undefined) usage("--seek needs a recording (--mcap)");
  if ((args.seek === undefined) !== (args.log === undefined)) usage("--seek and --log go together");
  return args;
}

function usage(why) {
  process.stderr.write(`error: usage: ${why}\n`);
  process.exit(1);
}

function ok(step, what) {
  process.stdout.write(`ok ${step}: ${what}\n`);
}

function fail(step, what) {
  process.stderr.write(`error: ${step}: ${what}\n`);
  process.exit(1);
}

const TYPES = { ".html": "text/html", ".js": "application/javascript", ".json": "application/json",
  ".wasm": "application/wasm", ".png": "image/png", ".svg": "image/svg+xml", ".woff2": "font/woff2" };

// Serves the page, the app's bundle, React, the layout and the recording (by byte ranges, as the
// app's remote-file source reads an MCAP file) on a loopback port.
function serve(args) {
  const modules = path.join(__dirname, "node_modules");
  const routes = [
    ["/assets/", path.join(modules, "@foxglove/studio-base/assets")],
    ["/react/", path.join(modules, "react/umd")],
    ["/react-dom/", path.join(modules, "react-dom/umd")],
  ];
  const files = { "/layout.json": args.layout };
  if (args.mcap) files["/run.mcap"] = args.mcap;
  const server = http.createServer((req, res) => {
    const url = decodeURIComponent(new URL(req.url, "http://localhost").pathname);
    let file = files[url];
    for (const [prefix, dir] of routes) {
      if (!file && url.startsWith(prefix)) file = path.join(dir, path.normalize(url.slice(prefix.length)));
    }
    if (!file) file = path.join(__dirname, "www", path.normalize(url === "/" ? "/index.html" : url));
    fs.stat(file, (err, st) => {
      if (err || !st.isFile()) {
        res.writeHead(404);
        res.end();
        return;
      }
      const headers = { "Content-Type": TYPES[path.extname(file)] || "application/octet-stream",
        "Accept-Ranges": "bytes", "Cache-Control": "no-store" };
      const range = /^bytes=(\d*)-(\d*)$/.exec(req.headers.range || "");
      let [start, end, status] = [0, st.size - 1, 200];
      if (range) {
        start = range[1] === "" ? Math.max(0, st.size - Number(range[2])) : Number(range[1]);
        end = range[1] !== "" && range[2] !== "" ? Math.min(Number(range[2]), st.size - 1) : st.size - 1;
        status = 206;
        headers["Content-Range"] = `bytes ${start}-${end}/${st.size}`;
      }
      headers["Content-Length"] = Math.max(0, end - start + 1);
      res.writeHead(status, headers);
      if (req.method === "HEAD" || end < start) {
        res.end();
        return;
      }
      fs.createReadStream(file, { start, end }).pipe(res);
    });
  });
  return new Promise((resolve) => server.listen(0, "127.0.0.1", () => resolve(server)));
}

// The page's visible text (what a user reads), for the checks below.
const pageText = (page) => page.evaluate(() => document.body.innerText);

async function main() {
  const args = parseArgs(process.argv.slice(2));
  const watchdog = setTimeout(() => {
    process.stderr.write(`error: timeout: ${args.timeout} s ran out\n`);
    process.exit(2);
  }, args.timeout * 1000);
  const server = await serve(args);
  const base = `http://127.0.0.1:${server.address().port}`;
  const browser = await chromium.launch({
    executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
    // Software WebGL: the 3D panel draws without a GPU.
    args: ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist"],
  });
  const page = await browser.newPage({ viewport: { width: args.width, height: args.height } });
  // Distinct problems (the app repeats one for every message it cannot decode).
  const problems = new Set();
  page.on("console", (m) => {
    if (m.type() === "error" && m.text().includes("Player problem")) problems.add(m.text().slice(0, 300));
  });
  page.on("pageerror", (e) => problems.add(`page error: ${String(e).slice(0, 300)}`));
  const said = () => {
    const all = [...problems];
    return all.slice(0, 8).join("; ") + (all.length > 8 ? `; and ${all.length - 8} more` : "");
  };
  const time = args.seek === undefined ? "" : `&time=${new Date(args.seek * 1000).toISOString()}`;
  const source = args.ws ? `ds=foxglove-websocket&ds.url=${args.ws}` : `ds=remote-file&ds.url=${base}/run.mcap`;
  await page.goto(`${base}/index.html?${source}&layoutId=formation${time}`);

  // load: the sidebar shows a duration once the app has read the file's summary (or, live,
  // once messages come in: at least 2 s of them).
  const least = args.ws ? 2 : 0;
  await page.waitForFunction((least) => {
    const d = /DURATION\s+(\d+):(\d+):(\d+(?:\.\d+)?)/.exec(document.body.innerText);
    return d && 3600 * Number(d[1]) + 60 * Number(d[2]) + Number(d[3]) >= least;
  }, least, { timeout: 60000 }).catch(() => fail("load", args.ws
    ? `no messages for ${least} s from ${args.ws}` : "the app never showed the recording's duration"));
  // topics: the data source lists them all once the channels are known.
  await page.waitForFunction((want) => want.every((t) => document.body.innerText.includes(t)), args.expect,
    { timeout: 30000 }).catch(async () => {
    const text = await pageText(page);
    fail("topics", `the data source does not list ${JSON.stringify(args.expect.filter((t) => !text.includes(t)))}`);
  });
  // Give the player time to decode the first messages of every channel.
  await page.waitForTimeout(2000);
  if (problems.size > 0) fail("load", said());
  const text = await pageText(page);
  const duration = /DURATION\s+(\S+)/.exec(text);
  const what = args.ws ? `connected to ${args.ws}` : "read the recording";
  ok("load", `the app ${what} (duration ${duration ? duration[1] : "?"}), no player problem`);
  ok("topics", `${args.expect.length} names listed`);

  const layout = JSON.parse(fs.readFileSync(args.layout, "utf8"));
  const titles = Object.values(layout.configById).map((c) => c.title).filter((t) => typeof t === "string");
  const canvases = await page.evaluate(() => document.querySelectorAll("canvas").length);
  const absent = titles.filter((t) => !text.includes(t));
  if (canvases === 0) fail("panels", "no canvas: the 3D panel did not render");
  if (absent.length > 0) fail("panels", `panels missing: ${JSON.stringify(absent)}`);
  ok("panels", `${canvases} canvases, panels ${JSON.stringify(titles)}`);

  // Close the app's first-run hints, so that a screenshot shows the panels.
  const hints = page.locator('[data-testid="CloseIcon"]');
  for (let i = 0; i < (await hints.count()); i++) await hints.nth(i).click({ timeout: 1000 }).catch(() => {});

  if (args.log !== undefined) {
    await page.keyboard.press("Space");
    await page.waitForFunction((t) => document.body.innerText.includes(t), args.log, { timeout: 30000 })
      .catch(() => fail("log", `the Log panel never showed ${JSON.stringify(args.log)}`));
    await page.keyboard.press("Space");
    if (problems.size > 0) fail("log", said());
    ok("log", `played from ${args.seek} s, the Log panel shows ${JSON.stringify(args.log)}`);
  }
  if (args.screenshot) {
    await page.waitForTimeout(1500);
    await page.screenshot({ path: args.screenshot });
    ok("screenshot", args.screenshot);
  }
  await browser.close();
  server.close();
  clearTimeout(watchdog);
}

main().catch((e) => fail("internal", String(e && e.stack ? e.stack : e)));
