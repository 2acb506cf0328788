// Image <-> screen coordinates with zoom and pan. Image pixels have their origin at the
// centre of the top-left pixel (ARCHITECTURE.md), so pixel (0, 0) covers -0.5..0.5.
// Screen coordinates are CSS pixels relative to the canvas's top-left corner.

export const MIN_ZOOM = 0.05;
export const MAX_ZOOM = 32;

export class Viewport {
  constructor(imageWidth, imageHeight) {
    this.imageWidth = imageWidth;
    this.imageHeight = imageHeight;
    this.zoom = 1; // screen px per image px
    this.left = 0; // screen x of the image's left edge
    this.top = 0; // screen y of the image's top edge
  }

  // Screen position of an image point.
  screenFromImage(x, y) {
    return [this.left + (x + 0.5) * this.zoom, this.top + (y + 0.5) * this.zoom];
  }

  // Image point under a screen position.
  imageFromScreen(sx, sy) {
    return [(sx - this.left) / this.zoom - 0.5, (sy - this.top) / this.zoom - 0.5];
  }

  // Whole image in a canvas of this CSS size, centred.
  fit(canvasWidth, canvasHeight) {
    const zoom = Math.min(canvasWidth / this.imageWidth, canvasHeight / this.imageHeight);
    this.zoom = clampZoom(zoom);
    this.left = (canvasWidth - this.imageWidth * this.zoom) / 2;
    this.top = (canvasHeight - this.imageHeight * this.zoom) / 2;
  }

  // Zooms by `factor` keeping the image point under (sx, sy) where it is.
  zoomAt(factor, sx, sy) {
    const [x, y] = this.imageFromScreen(sx, sy);
    this.zoom = clampZoom(this.zoom * factor);
    this.left = sx - (x + 0.5) * this.zoom;
    this.top = sy - (y + 0.5) * this.zoom;
  }

  panBy(dx, dy) {
    this.left += dx;
    this.top += dy;
  }

  // The canvas transform that draws in image pixels (for ctx.setTransform), at a device
  // pixel ratio.
  imageTransform(dpr) {
    const z = this.zoom * dpr;
    return [z, 0, 0, z, (this.left + 0.5 * this.zoom) * dpr, (this.top + 0.5 * this.zoom) * dpr];
  }

  // Whether an image point lies on the image.
  contains(x, y) {
    return x >= -0.5 && y >= -0.5 && x <= this.imageWidth - 0.5 && y <= this.imageHeight - 0.5;
  }
}

function clampZoom(z) {
  return Math.min(MAX_ZOOM, Math.max(MIN_ZOOM, z));
}

// robot_from_image rows [[a, b, tx], [c, d, ty]] applied to an image point: robot µm.
export function robotFromImage(rows, x, y) {
  return [rows[0][0] * x + rows[0][1] * y + rows[0][2], rows[1][0] * x + rows[1][1] * y + rows[1][2]];
}

// The inverse map, robot µm -> image px (null when singular).
export function imageFromRobot(rows, u, v) {
  const [a, b, tx] = rows[0];
  const [c, d, ty] = rows[1];
  const det = a * d - b * c;
  if (!Number.isFinite(det) || Math.abs(det) < 1e-12) return null;
  const du = u - tx;
  const dv = v - ty;
  return [(d * du - b * dv) / det, (-c * du + a * dv) / det];
}
