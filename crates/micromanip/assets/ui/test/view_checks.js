// Checks of view.js, written once and run by node's test runner and inside the browser.
import { Viewport, robotFromImage, imageFromRobot } from '../view.js';

const close = (assert, a, b, what) => assert.ok(Math.abs(a - b) < 1e-9, `${what}: ${a} vs ${b}`);

export const checks = {
  'fit centres the whole image and pixel centres map back': (assert) => {
    const v = new Viewport(1280, 1024);
    v.fit(640, 640);
    close(assert, v.zoom, 0.5, 'zoom');
    // The image's left edge at x = 0, its top edge centred: (640 - 512) / 2.
    const [sx, sy] = v.screenFromImage(-0.5, -0.5);
    close(assert, sx, 0, 'left edge');
    close(assert, sy, 64, 'top edge');
    const [x, y] = v.imageFromScreen(...v.screenFromImage(100, 200));
    close(assert, x, 100, 'x');
    close(assert, y, 200, 'y');
  },
  'zooming keeps the point under the cursor': (assert) => {
    const v = new Viewport(1280, 1024);
    v.fit(800, 600);
    const before = v.imageFromScreen(300, 250);
    v.zoomAt(4, 300, 250);
    const after = v.imageFromScreen(300, 250);
    close(assert, after[0], before[0], 'x');
    close(assert, after[1], before[1], 'y');
    close(assert, v.zoom, 4 * Math.min(800 / 1280, 600 / 1024), 'zoom');
    v.panBy(10, -5);
    const panned = v.imageFromScreen(310, 245);
    close(assert, panned[0], before[0], 'panned x');
    close(assert, panned[1], before[1], 'panned y');
  },
  'the canvas transform draws image pixels where screenFromImage says': (assert) => {
    const v = new Viewport(100, 80);
    v.zoomAt(3, 10, 10);
    const dpr = 2;
    const [a, , , d, e, f] = v.imageTransform(dpr);
    const [sx, sy] = v.screenFromImage(7, 9);
    close(assert, (a * 7 + e) / dpr, sx, 'x');
    close(assert, (d * 9 + f) / dpr, sy, 'y');
  },
  'robot and image maps invert each other': (assert) => {
    const rows = [[0.2, 0.01, 100], [-0.01, 0.19, 50]];
    const [u, w] = robotFromImage(rows, 640, 512);
    const back = imageFromRobot(rows, u, w);
    close(assert, back[0], 640, 'x');
    close(assert, back[1], 512, 'y');
    assert.equal(imageFromRobot([[0, 0, 0], [0, 0, 0]], 1, 1), null);
  },
};
