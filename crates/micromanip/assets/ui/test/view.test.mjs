// Unit tests of the page's coordinate mapping: `node --test crates/micromanip/assets/ui/test/`
// (also run inside Chromium by tests/serve_browser.rs).
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { checks } from './view_checks.js';

for (const [name, check] of Object.entries(checks)) {
  test(name, () => check(assert));
}
