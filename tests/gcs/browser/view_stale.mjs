// Opens the gcs-ground operator view of a payload that has gone silent (token there, no
// messages) and reads how vehicle uas1, its track 4 and its plan dot are shown.
// Prints one JSON line; exit code 1 on failure.
// usage: node view_stale.mjs <url> [chromium path]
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
const result = { ok: false, page_errors: [] };
try {
  const page = ctx.pages()[0] ?? await ctx.newPage();
  page.on('pageerror', e => result.page_errors.push(String(e)));
  page.setDefaultTimeout(10000);
  await page.goto(url);
  const card = page.locator('.vehicle[data-vehicle="uas1"]');
  await card.locator('rect.track[data-track="4"]').waitFor();
  await page.waitForTimeout(600);  // a poll or two
  Object.assign(result, await page.evaluate(() => {
    const card = document.querySelector('.vehicle[data-vehicle="uas1"]');
    const q = sel => card.querySelector(sel);
    const dot = document.querySelector('#plan circle.geo-track[data-track="4"]');
    return {
      presence: q('.presence').textContent, presence_class: q('.presence').className,
      health: q('.health').textContent, tracks_stale: q('.tracks-stale')?.textContent ?? null,
      box_class: q('rect.track[data-track="4"]').getAttribute('class'),
      dot_class: dot ? dot.getAttribute('class') : null,
    };
  }));
  result.ok = true;
} catch (e) {
  result.error = String(e);
} finally {
  await ctx.close();
  rmSync(profile, { recursive: true, force: true });
}
console.log(JSON.stringify(result));
process.exit(result.ok ? 0 : 1);
