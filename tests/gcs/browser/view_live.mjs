// Drives the gcs-ground operator view in Debian chromium (playwright-core) for a vehicle fed
// by a real `payload run`: the track ids are not known beforehand, so it waits for any track
// box, the event frame, any plan-view dot and an alert whose text contains <alert text>;
// saves screenshots, acknowledges that alert with its button and waits until the page shows
// it acknowledged. Prints one JSON line with what it saw; exit code 1 on failure.
// usage: node view_live.mjs <url> <artifact dir> <vehicle> <alert text> [chromium path]
import { chromium } from 'playwright-core';
import { mkdtempSync, mkdirSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';

const [url, outDir, vehicle, alertText, exe = '/usr/bin/chromium'] = process.argv.slice(2);
mkdirSync(outDir, { recursive: true });
const profile = mkdtempSync(join(tmpdir(), 'gcs-chromium-'));
const ctx = await chromium.launchPersistentContext(profile, {
  executablePath: exe, headless: true, timeout: 30000, viewport: { width: 1280, height: 900 },
  args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
         '--disable-background-networking', '--disable-component-update', '--disable-sync'],
});
const result = { ok: false };
try {
  const page = ctx.pages()[0] ?? await ctx.newPage();
  page.setDefaultTimeout(30000);
  await page.goto(url);
  const card = page.locator(`.vehicle[data-vehicle="${vehicle}"]`);
  await card.locator('rect.track').first().waitFor();
  await page.waitForFunction((v) => {
    const img = document.querySelector(`.vehicle[data-vehicle="${v}"] img.frame`);
    return img && img.complete && img.naturalWidth > 0;
  }, vehicle);
  await page.locator(`#plan circle.geo-track[data-vehicle="${vehicle}"]`).first().waitFor();
  const alert = page.locator('li.alert:not(.acked)', { hasText: alertText }).first();
  await alert.waitFor();
  result.presence = await card.locator('.presence').textContent();
  result.track_ids = await card.locator('rect.track').evaluateAll(
    els => els.map(e => Number(e.dataset.track)));
  result.plan_ids = await page.locator(`#plan circle.geo-track[data-vehicle="${vehicle}"]`)
    .evaluateAll(els => els.map(e => Number(e.dataset.track)));
  result.frame_width = await card.locator('img.frame').evaluate(e => e.naturalWidth);
  result.alert_texts = await page.locator('li.alert').allTextContents();
  // health comes once per stats period (1 s): the first alert can come before it
  await page.waitForFunction((v) => {
    const h = document.querySelector(`.vehicle[data-vehicle="${v}"] .health`);
    return h && h.textContent.includes('Mev/s');
  }, vehicle).catch(() => {});
  result.health = await card.locator('.health').textContent();
  // the drone on the plan, from the vehicle_position of its health reports
  await page.locator(`#plan rect.uav[data-vehicle="${vehicle}"]`).first().waitFor({ timeout: 5000 })
    .catch(() => {});
  result.uav_markers = await page.locator(`#plan rect.uav[data-vehicle="${vehicle}"]`).count();
  await page.screenshot({ path: join(outDir, 'live_view.png'), fullPage: true });
  const id = Number(await alert.getAttribute('data-alert'));
  await alert.locator('button.ack').click();
  await page.locator(`li.alert.acked[data-alert="${id}"]`).waitFor();
  result.acked_id = id;
  result.summary = await page.locator('#summary').textContent();
  await page.screenshot({ path: join(outDir, 'live_after_ack.png'), fullPage: true });
  result.ok = true;
} catch (e) {
  result.error = String(e);
  try { await ctx.pages()[0].screenshot({ path: join(outDir, 'live_failure.png'), fullPage: true }); } catch {}
} finally {
  await ctx.close();
  rmSync(profile, { recursive: true, force: true });
}
console.log(JSON.stringify(result));
process.exit(result.ok ? 0 : 1);
