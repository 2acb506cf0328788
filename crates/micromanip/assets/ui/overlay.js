// Overlays drawn in image pixels (the caller has set the canvas transform). Every state has a
// word as well as a colour; the legend in the page lists them.

export const PATH_COLOURS = {
  planned: '#4fc3f7',
  preview: '#4fc3f7',
  cutting: '#ffb300',
  intact: '#66bb6a',
  done: '#66bb6a',
  damaged: '#ef5350',
  not_freed: '#ce93d8',
  not_completed: '#9e9e9e',
  refused: '#ef5350',
};
export const TIP_COLOURS = { tracking: '#00e676', lost: '#ff1744', seeking: '#ffea00' };

// Outlines of the segmentation as an image of the label image's size: boundary pixels white,
// selected cells yellow, refused ones red.
export function outlineImage(labels, selected, refused) {
  const { width, height } = labels;
  const l = labels.labels;
  const canvas = new OffscreenCanvas(width, height);
  const ctx = canvas.getContext('2d');
  const img = ctx.createImageData(width, height);
  const px = img.data;
  for (let y = 0; y < height; y++) {
    for (let x = 0; x < width; x++) {
      const i = y * width + x;
      const v = l[i];
      if (v === 0) continue;
      const edge = x === 0 || y === 0 || x === width - 1 || y === height - 1 ||
        l[i - 1] !== v || l[i + 1] !== v || l[i - width] !== v || l[i + width] !== v;
      const isSelected = selected.has(v);
      const isRefused = refused.has(v);
      if (!edge && !isSelected) continue;
      const o = 4 * i;
      if (isRefused) {
        px.set(edge ? [239, 83, 80, 255] : [239, 83, 80, 50], o);
      } else if (isSelected) {
        px.set(edge ? [255, 235, 59, 255] : [255, 235, 59, 45], o);
      } else {
        px.set([255, 255, 255, 150], o);
      }
    }
  }
  ctx.putImageData(img, 0, 0);
  return canvas;
}

export function polyline(ctx, points, closed, colour, widthPx, dashed, zoom) {
  if (!points || points.length < 2) return;
  ctx.save();
  ctx.strokeStyle = colour;
  ctx.lineWidth = widthPx / zoom;
  if (dashed) ctx.setLineDash([6 / zoom, 4 / zoom]);
  ctx.beginPath();
  const [x0, y0] = pt(points[0]);
  ctx.moveTo(x0, y0);
  for (const p of points.slice(1)) ctx.lineTo(...pt(p));
  if (closed) ctx.closePath();
  ctx.stroke();
  ctx.restore();
}

// Points come as {x, y} (the library's Point2) or [x, y].
export function pt(p) {
  return Array.isArray(p) ? p : [p.x, p.y];
}

export function label(ctx, text, x, y, colour, zoom) {
  ctx.save();
  ctx.font = `${13 / zoom}px system-ui, sans-serif`;
  ctx.lineWidth = 3 / zoom;
  ctx.strokeStyle = 'rgba(0,0,0,0.8)';
  ctx.fillStyle = colour;
  ctx.strokeText(text, x, y);
  ctx.fillText(text, x, y);
  ctx.restore();
}

export function marker(ctx, x, y, colour, kind, zoom) {
  const r = 9 / zoom;
  ctx.save();
  ctx.strokeStyle = colour;
  ctx.lineWidth = 2 / zoom;
  ctx.beginPath();
  if (kind === 'circle') {
    ctx.arc(x, y, r, 0, 2 * Math.PI);
  } else if (kind === 'diamond') {
    ctx.moveTo(x, y - r);
    ctx.lineTo(x + r, y);
    ctx.lineTo(x, y + r);
    ctx.lineTo(x - r, y);
    ctx.closePath();
  } else {
    ctx.moveTo(x - r, y);
    ctx.lineTo(x + r, y);
    ctx.moveTo(x, y - r);
    ctx.lineTo(x, y + r);
  }
  ctx.stroke();
  ctx.restore();
}

// The centre of a path's points (for its caption).
export function centre(points) {
  let sx = 0;
  let sy = 0;
  for (const p of points) {
    const [x, y] = pt(p);
    sx += x;
    sy += y;
  }
  return [sx / points.length, sy / points.length];
}
