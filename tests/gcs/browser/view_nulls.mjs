// Opens the gcs-ground operator view while the payload sends nulls (its NaNs) in health and
// track fields, and reads what the page shows of vehicle uas1 and track 4; any uncaught page
// error is reported. Prints one JSON line; exit code 1 on failure.
// usage: node view_nulls.mjs <url> [chromium path]
import { chromium } from 'playwright-core';
import { mkdtempSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';

const [url, exe = '/usr/bin/chromium'] = process.argv.slice(2);
const profile = mkdtempSync(join(tmpdir(), 'gcs-chromium-'));
const ctx = await chromium.launchPersistentContext(profile, {
  executablePath: exe, headless: true, timeout: 30000, viewport: { width: 1280, height: 900 },
  args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
         '--disable-background-networking', '--disable-component-update', '--disable-sync'],
});
const result = { ok: false, page_errors: [], console_errors: [] };
try {
  const page = ctx.pages()[0] ?? await ctx.newPage();
  page.on('pageerror', e => result.page_errors.push(String(e)));
  page.on('console', m => { if (m.type() === 'error') result.console_errors.push(m.text()); });
  page.setDefaultTimeout(10000);
  await page.goto(url);
  const card = page.locator('.vehicle[data-vehicle="uas1"]');
  await card.locator('tr.trow[data-track="4"]').waitFor();
  await page.locator('li.alert').first().waitFor();
  await page.waitForTimeout(1000);  // a few more polls: the page keeps updating
  result.row = await card.locator('tr.trow[data-track="4"]').textContent();
  result.health = await card.locator('.health').textContent();
  result.summary = await page.locator('#summary').textContent();
  result.alerts = await page.locator('li.alert').count();
  result.ok = true;
} catch (e) {
  result.error = String(e);
  try { result.summary = await ctx.pages()[0].locator('#summary').textContent(); } catch {}
} finally {
  await ctx.close();
  rmSync(profile, { recursive: true, force: true });
}
console.log(JSON.stringify(result));
process.exit(result.ok ? 0 : 1);
