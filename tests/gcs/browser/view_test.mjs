// Drives the gcs-ground operator view in Debian chromium (playwright-core, no bundled
// browser): waits for a track box, the event frame, a plan-view dot and an alert, saves
// screenshots, acknowledges the first alert with its button and waits until the page
// shows it acknowledged. Prints one JSON line with what it saw; exit code 1 on failure.
// usage: node view_test.mjs <url> <artifact dir> [chromium path]
import { chromium } from 'playwright-core';
import { mkdtempSync, mkdirSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';

const [url, outDir, exe = '/usr/bin/chromium'] = process.argv.slice(2);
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
  page.setDefaultTimeout(20000);
  await page.goto(url);
  const card = page.locator('.vehicle[data-vehicle="uasA"]');
  await card.locator('rect.track[data-track="1"]').waitFor();
  await page.waitForFunction(() => {
    const img = document.querySelector('.vehicle[data-vehicle="uasA"] img.frame');
    return img && img.complete && img.naturalWidth > 0;
  });
  await page.locator('#plan circle.geo-track[data-vehicle="uasA"][data-track="1"]').waitFor();
  const firstAlert = page.locator('li.alert:not(.acked)').last();
  await firstAlert.waitFor();
  result.presence = await card.locator('.presence').textContent();
  result.track_ids = await card.locator('rect.track').evaluateAll(
    els => els.map(e => Number(e.dataset.track)));
  result.frame_width = await card.locator('img.frame').evaluate(e => e.naturalWidth);
  result.alert_texts = await page.locator('li.alert').allTextContents();
  result.health = await card.locator('.health').textContent();
  result.keep_in_view = await card.locator('.kiv').textContent();
  await page.screenshot({ path: join(outDir, 'view.png'), fullPage: true });
  const id = Number(await firstAlert.getAttribute('data-alert'));
  await firstAlert.locator('button.ack').click();
  await page.locator(`li.alert.acked[data-alert="${id}"]`).waitFor();
  result.acked_id = id;
  result.summary = await page.locator('#summary').textContent();
  await page.screenshot({ path: join(outDir, 'after_ack.png'), fullPage: true });
  result.ok = true;
} catch (e) {
  result.error = String(e);
  try { await ctx.pages()[0].screenshot({ path: join(outDir, 'failure.png'), fullPage: true }); } catch {}
} finally {
  await ctx.close();
  rmSync(profile, { recursive: true, force: true });
}
console.log(JSON.stringify(result));
process.exit(result.ok ? 0 : 1);
