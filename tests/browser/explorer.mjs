// The explorer in a real browser (scripts/test-browser): starts
// `massmuscle serve` on a free 127.0.0.1 port, drives Debian's chromium
// headless through playwright-core, and checks what a user sees: the
// plotted peak equals `massmuscle simulate --json` for the same keys, the
// animation advances, an out-of-range value is shown beside its field.
// Measures the time from a slider change to the updated plot at N = 16
// and N = 256 and saves screenshots in target/browser-screenshots/.
import { chromium } from "playwright-core";
import { spawn, execFileSync } from "node:child_process";
import { mkdtempSync, mkdirSync, rmSync, readFileSync, writeFileSync } from "node:fs";
import { tmpdir } from "node:os";
import { join, resolve, dirname } from "node:path";
import { fileURLToPath } from "node:url";

const root = resolve(dirname(fileURLToPath(import.meta.url)), "../..");
const bin = process.env.MASSMUSCLE_BIN || join(root, "target/release/massmuscle");
const shots = join(root, "target/browser-screenshots");
mkdirSync(shots, { recursive: true });
let passed = 0, failed = 0;
function check(what, ok, detail = "") {
  if (ok) { passed++; console.log(`ok   ${what}`); }
  else { failed++; console.log(`FAIL ${what} ${detail}`); }
}

// The server, on a port the system picks; its first line names the address.
const server = spawn(bin, ["serve", "--port", "0", "--max-runs", "2"], { stdio: ["ignore", "pipe", "inherit"] });
const url = await new Promise((ok, fail) => {
  let out = "";
  const timer = setTimeout(() => fail(new Error("the server printed no address within 20 s")), 20000);
  server.stdout.on("data", (d) => {
    out += d;
    const m = out.match(/http:\/\/127\.0\.0\.1:\d+\//);
    if (m) { clearTimeout(timer); ok(m[0]); }
  });
  server.on("exit", (c) => fail(new Error(`the server exited (${c})`)));
});
console.log(`server at ${url}`);

const profile = mkdtempSync(join(tmpdir(), "massmuscle-chromium-"));
const context = await chromium.launchPersistentContext(profile, {
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
  headless: true,
  args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync"],
  viewport: { width: 1200, height: 900 },
});
const page = context.pages()[0] || (await context.newPage());
page.on("pageerror", (e) => check("no script error on the page", false, e.message));
// Everything the page loads comes from the server: nothing from outside.
page.on("request", (r) => { if (!r.url().startsWith(url) && !r.url().startsWith("data:") && !r.url().startsWith("blob:")) check(`request only to the server (${r.url()})`, false); });

const runs = () => page.evaluate(() => Number(document.body.dataset.runs || 0));
async function waitRuns(n, ms = 60000) {
  await page.waitForFunction((n) => Number(document.body.dataset.runs || 0) >= n, n, { timeout: ms });
}
// Waits until the plotted run is the one whose command is `cmd` (a run
// started by an earlier change may finish first).
async function waitCommand(cmd, ms = 60000) {
  await page.waitForFunction((c) => document.getElementById("command").textContent === c, cmd, { timeout: ms });
}
async function setText(key, value) {
  await page.fill(`#key-${key}`, String(value));
}
async function slide(name, value) {
  await page.$eval(`#${name}-slider`, (el, v) => { el.value = v; el.dispatchEvent(new Event("input", { bubbles: true })); }, String(value));
}
function cli(args) {
  return JSON.parse(execFileSync(bin, ["simulate", "--json", ...args], { encoding: "utf8" }));
}

try {
  await page.goto(url);
  await waitRuns(1);
  check("the first run is plotted", (await runs()) >= 1);
  const fields = await page.$$eval("#form [data-key]", (els) => els.map((e) => e.dataset.key));
  const keys = execFileSync(bin, ["keys", "--format", "json"], { encoding: "utf8" });
  // (The form lists a group's keys together, so compare as sets.)
  check("the form has one field per key of `massmuscle keys`", JSON.stringify([...fields].sort()) === JSON.stringify(JSON.parse(keys).map((k) => k.name).sort()));

  // Activation and scale changed with the sliders, masses typed.
  let n = await runs();
  await setText("masses", 16);
  await slide("activation", 0.2);
  await slide("scale", 25);
  await waitCommand("massmuscle simulate --json --activation 0.2 --scale 25 --masses 16");
  const shown = await page.$eval("#peak-value", (e) => e.dataset.value);
  const ref = cli(["--masses", "16", "--activation", "0.2", "--scale", "25"]);
  check(`plotted peak ${shown} equals the CLI's max_strain_rate ${ref.max_strain_rate}`, Number(shown) === ref.max_strain_rate);
  const command = await page.$eval("#command", (e) => e.textContent);
  check("the reproduce command names the keys", command === "massmuscle simulate --json --activation 0.2 --scale 25 --masses 16", command);
  await page.screenshot({ path: join(shots, "explorer-elephant-q0.2.png"), fullPage: true });
  await page.screenshot({ path: join(shots, "explorer-view.png") });

  // Reproduce: the downloads.
  async function download(button) {
    const [d] = await Promise.all([page.waitForEvent("download", { timeout: 30000 }), page.click(button)]);
    const path = join(profile, d.suggestedFilename());
    await d.saveAs(path);
    return { name: d.suggestedFilename(), path, bytes: readFileSync(path) };
  }
  const cfg = await download("#dl-config");
  const fromFile = cli(["--config", cfg.path]);
  check(`the downloaded ${cfg.name} reruns to the plotted peak`, cfg.name === "config.toml" && fromFile.max_strain_rate === Number(shown));
  const csv = await download("#dl-csv");
  check("timeseries.csv downloads with its header", csv.name === "timeseries.csv" && csv.bytes.length > 1000, csv.bytes.subarray(0, 80).toString());
  const svgFile = await download("#dl-svg");
  check("the figure downloads as SVG", svgFile.bytes.toString("utf8").startsWith("<svg") && svgFile.bytes.toString("utf8").includes("muscle strain rate (1/s)"));
  const png = await download("#dl-png");
  writeFileSync(join(shots, "figure-download.png"), png.bytes);
  check("the figure downloads as PNG", png.bytes.subarray(1, 4).toString() === "PNG" && png.bytes.length > 5000, `${png.bytes.length} bytes`);

  // The animation advances while playing, holds when paused, scrubs.
  const f0 = await page.$eval("#anim-frame", (e) => Number(e.dataset.frame));
  await page.waitForTimeout(700);
  const f1 = await page.$eval("#anim-frame", (e) => Number(e.dataset.frame));
  check(`the animation advances frames (${f0} -> ${f1})`, f1 !== f0);
  await page.click("#play");
  const p0 = await page.$eval("#anim-frame", (e) => Number(e.dataset.frame));
  await page.waitForTimeout(400);
  const p1 = await page.$eval("#anim-frame", (e) => Number(e.dataset.frame));
  check("a paused animation holds its frame", p0 === p1, `${p0} ${p1}`);
  await page.$eval("#scrub", (el) => { el.value = "3"; el.dispatchEvent(new Event("input")); });
  check("the scrubber sets the frame", (await page.$eval("#anim-frame", (e) => Number(e.dataset.frame))) === 3);
  await page.click("#play");
  await page.locator("#panel-anim").screenshot({ path: join(shots, "animation.png") });
  await page.locator("#panel-heat").screenshot({ path: join(shots, "heatmap.png") });

  // An out-of-range value: the error beside its field, naming the range.
  n = await runs();
  await setText("activation", 2);
  const err = page.locator('.field[data-field="activation"] .err');
  await err.waitFor({ state: "visible", timeout: 20000 });
  const text = await err.textContent();
  check(`an out-of-range activation is shown beside its field ("${text}")`, text.includes("0 < activation <= 1") && text.startsWith("activation = 2 "));
  check("the field is marked invalid", await page.$eval("#key-activation", (e) => e.classList.contains("invalid")));
  await page.locator("#side").screenshot({ path: join(shots, "field-error.png") });
  await setText("activation", 0.2);
  await page.waitForFunction(() => document.querySelector('.field[data-field="activation"] .err').textContent === "");

  // Slider change to updated plot, N = 16 and N = 256 (median of 5).
  for (const N of [16, 256]) {
    await setText("masses", N);
    await page.waitForFunction((N) => document.getElementById("command").textContent.endsWith(`--masses ${N}`), N, { timeout: 60000 });
    const times = [], server_ms = [], draw_ms = [];
    for (let i = 0; i < 5; i++) {
      n = await runs();
      const t0 = Date.now();
      await slide("activation", [0.3, 0.5, 0.7, 0.9, 0.4][i]);
      await waitRuns(n + 1);
      times.push(Date.now() - t0);
      const last = await page.evaluate(() => window.massmuscleExplorer.timings.at(-1));
      server_ms.push(last.server_wall_s * 1000);
      draw_ms.push(last.draw_ms);
    }
    const med = (a) => [...a].sort((x, y) => x - y)[(a.length / 2) | 0];
    console.log(`timing: N = ${N}: slider change to updated plot ${med(times)} ms median of ${times.join(", ")} ms (debounce 120 ms included; simulation on the server ${med(server_ms).toFixed(1)} ms, drawing ${med(draw_ms).toFixed(1)} ms)`);
    check(`N = ${N}: the plot updated after each slider change`, times.length === 5);
  }
  await page.screenshot({ path: join(shots, "explorer-N256.png"), fullPage: true });

  // Compare: keep the run, change the scale, two curves overlaid.
  await page.click("#keep");
  n = await runs();
  await setText("masses", 16);
  await slide("scale", 1);
  await waitCommand("massmuscle simulate --json --activation 0.4 --scale 1 --masses 16");
  const curves = await page.$$eval("#plot-rate path", (p) => p.length);
  check(`a kept run is overlaid (${curves} curves)`, curves >= 2);

  // The work-loop preset: loops drawn, one per cycle.
  n = await runs();
  const wl = await page.$$eval("#preset option", (o) => o.find((x) => x.textContent.startsWith("work loop")).value);
  await page.selectOption("#preset", wl);
  await page.waitForFunction(() => document.getElementById("command").textContent.includes("--protocol sinusoid"), null, { timeout: 60000 });
  const loops = await page.$$eval("#plot-loop path", (p) => p.length);
  // (The kept run is a free contraction: not overlaid on work loops.)
  check(`the work loop preset draws its 3 cycles (${loops} curves)`, loops === 3);
  await page.locator("#panel-loop").screenshot({ path: join(shots, "work-loop.png") });

  // The force-velocity preset: a sweep of the load.
  const fv = await page.$$eval("#preset option", (o) => o.find((x) => x.textContent.startsWith("force-velocity")).value);
  await page.selectOption("#preset", fv);
  await page.waitForFunction(() => /of 12 points/.test(document.getElementById("sweep-note").textContent), null, { timeout: 60000 });
  check("the force-velocity sweep ran its 12 loads", true);
  await page.locator("#panel-sweep").screenshot({ path: join(shots, "sweep-force-velocity.png") });
  await page.screenshot({ path: join(shots, "explorer-full.png"), fullPage: true });
} catch (e) {
  check("the browser test ran to its end", false, e.stack);
  try { await page.screenshot({ path: join(shots, "failure.png"), fullPage: true }); } catch (_) { /* no page */ }
} finally {
  await context.close();
  server.kill();
  rmSync(profile, { recursive: true, force: true });
}
console.log(`screenshots in ${shots}`);
console.log(`${passed} passed, ${failed} failed`);
process.exit(failed === 0 ? 0 : 1);
