//! The coarse-to-fine search: hill climbing on exact scores, block scores and candidates.

use mm_core::ImageView;

use super::exact::{exact_score, score_from_sums, window_dot};
use super::fft::{fill_exact_map, SpectrumKey};
use super::score_map::{make_match, Rank};
use super::template::TemplateLevel;
use super::{Match, Matcher, Method, PixelOffset, ScoreMap, SearchBreadth, Template};
use crate::error::VisionError;

/// Most hill-climbing steps per candidate and level; a climb from a coarse peak moves one or
/// two pixels, so this only bounds pathological (e.g. plateau) cases.
const MAX_CLIMB_STEPS: usize = 16;

/// Radius of the final look-around of a climb at full resolution (see `climb`).
const POLISH_RADIUS: u32 = 2;

/// Side of the memo of exact scores around a climb's start: every position a climb of
/// [`MAX_CLIMB_STEPS`] steps of up to [`POLISH_RADIUS`] pixels can evaluate.
const MEMO_SIDE: usize = 2 * (POLISH_RADIUS as usize * (MAX_CLIMB_STEPS + 1)) + 1;

/// Largest block of placements scored together by the climb (a 5×5 look-around).
const MAX_BLOCK_SIDE: usize = 2 * POLISH_RADIUS as usize + 1;

/// A placement reached by the search, with the 3×3 neighbourhood for sub-pixel refinement.
#[derive(Clone, Copy, Debug)]
pub(super) struct Candidate {
    x: u32,
    y: u32,
    score: f64,
    rank: Rank,
    neighbourhood: [[Option<f64>; 3]; 3],
}

/// Scores evaluated around a climb's start, so no placement is scored twice. Entries are valid
/// when their stamp equals the current generation, so starting a climb costs nothing.
#[derive(Clone, Debug)]
pub(super) struct ClimbMemo {
    origin: (i64, i64),
    generation: u32,
    stamps: Vec<u32>,
    scores: Vec<f64>,
    /// Column sums of `I` and `I²` for [`score_block`], reused.
    column_sum: Vec<u64>,
    column_sum_sq: Vec<u64>,
}

impl ClimbMemo {
    pub(super) fn new() -> Self {
        Self {
            origin: (0, 0),
            generation: 0,
            stamps: vec![0; MEMO_SIDE * MEMO_SIDE],
            scores: vec![0.0; MEMO_SIDE * MEMO_SIDE],
            column_sum: Vec::new(),
            column_sum_sq: Vec::new(),
        }
    }

    fn reset(&mut self, x: u32, y: u32) {
        let half = (MEMO_SIDE / 2) as i64;
        self.origin = (i64::from(x) - half, i64::from(y) - half);
        self.generation = self.generation.wrapping_add(1);
        if self.generation == 0 {
            // After 2^32 climbs: clear the stamps once rather than mistake old entries for new.
            self.stamps.fill(0);
            self.generation = 1;
        }
    }

    fn slot(&self, x: u32, y: u32) -> Option<usize> {
        let (dx, dy) = (i64::from(x) - self.origin.0, i64::from(y) - self.origin.1);
        let side = MEMO_SIDE as i64;
        ((0..side).contains(&dx) && (0..side).contains(&dy)).then(|| (dy * side + dx) as usize)
    }

    fn get(&self, x: u32, y: u32) -> Option<f64> {
        self.slot(x, y)
            .filter(|&i| self.stamps[i] == self.generation)
            .map(|i| self.scores[i])
    }

    fn put(&mut self, x: u32, y: u32, score: f64) {
        if let Some(i) = self.slot(x, y) {
            self.stamps[i] = self.generation;
            self.scores[i] = score;
        }
    }
}

/// Scores every not yet memoised placement with top-left in `x0..=x1 × y0..=y1` (at most
/// [`MAX_BLOCK_SIDE`] a side, all valid). The window sums come from column sums over the block's
/// patch, shared by its placements, and only `Σ T·I` is summed per placement; the inputs to
/// [`score_from_sums`] are the same exact integers as [`window_correlation`]'s, so the scores
/// are bit-identical.
///
/// [`window_correlation`]: super::exact::window_correlation
#[allow(clippy::too_many_arguments)]
pub(super) fn score_block(
    memo: &mut ClimbMemo,
    method: Method,
    image: &ImageView<'_, u8>,
    tpl: &TemplateLevel,
    (x0, x1): (u32, u32),
    (y0, y1): (u32, u32),
) {
    let missing = (y0..=y1).any(|y| (x0..=x1).any(|x| memo.slot(x, y).is_some() && memo.get(x, y).is_none()));
    if !missing {
        return;
    }
    let (tw, th) = (tpl.width as usize, tpl.height as usize);
    let columns = (x1 - x0) as usize + tw;
    memo.column_sum.clear();
    memo.column_sum.resize(columns, 0);
    memo.column_sum_sq.clear();
    memo.column_sum_sq.resize(columns, 0);
    let span = |y: u32| &image.row(y)[x0 as usize..x0 as usize + columns];
    for r in 0..th as u32 {
        for ((s, q), &v) in memo
            .column_sum
            .iter_mut()
            .zip(memo.column_sum_sq.iter_mut())
            .zip(span(y0 + r))
        {
            let v = u64::from(v);
            *s += v;
            *q += v * v;
        }
    }
    let mut row_sums = [(0f64, 0f64); MAX_BLOCK_SIDE];
    for y in y0..=y1 {
        if y > y0 {
            // Slide the columns one row down.
            for (((s, q), &out), &inc) in memo
                .column_sum
                .iter_mut()
                .zip(memo.column_sum_sq.iter_mut())
                .zip(span(y - 1))
                .zip(span(y - 1 + th as u32))
            {
                let (out, inc) = (u64::from(out), u64::from(inc));
                *s = *s + inc - out;
                *q = *q + inc * inc - out * out;
            }
        }
        let mut s: u64 = memo.column_sum[..tw].iter().sum();
        let mut q: u64 = memo.column_sum_sq[..tw].iter().sum();
        for (k, slot) in row_sums.iter_mut().enumerate().take((x1 - x0) as usize + 1) {
            if k > 0 {
                s = s + memo.column_sum[k + tw - 1] - memo.column_sum[k - 1];
                q = q + memo.column_sum_sq[k + tw - 1] - memo.column_sum_sq[k - 1];
            }
            *slot = (s as f64, q as f64);
        }
        for x in x0..=x1 {
            if memo.slot(x, y).is_none() || memo.get(x, y).is_some() {
                continue;
            }
            let (s, q) = row_sums[(x - x0) as usize];
            let c = window_dot(image, tpl, x, y) as f64;
            memo.put(x, y, score_from_sums(method, &tpl.stats, s, q, c));
        }
    }
}

/// Hill-climbs from `(x, y)` on the exact scores of `tpl` over `image` to a local optimum: moves
/// to the best of the 8 neighbours while one is better; once none is, also looks at every
/// placement within `polish_radius` (Chebyshev) and climbs on from a better one. A radius of 2
/// steps over the small secondary maxima that noise leaves on a broad or ridge-like peak.
fn climb(
    memo: &mut ClimbMemo,
    method: Method,
    image: &ImageView<'_, u8>,
    tpl: &TemplateLevel,
    (x, y): (u32, u32),
    polish_radius: u32,
) -> Candidate {
    let out_width = image.width() - tpl.width + 1;
    let out_height = image.height() - tpl.height + 1;
    memo.reset(x, y);
    let score_at = |memo: &mut ClimbMemo, x: u32, y: u32| -> f64 {
        memo.get(x, y).unwrap_or_else(|| {
            let s = exact_score(method, image, tpl, x, y);
            memo.put(x, y, s);
            s
        })
    };
    let rank_of = |s: f64, x: u32, y: u32| Rank::new(method, s as f32, x, y, out_width);
    // The best placement within `radius` of the current one, if it beats it.
    let better_within = |memo: &mut ClimbMemo, cx: u32, cy: u32, current: f64, radius: u32| {
        let xs = (cx.saturating_sub(radius), (cx + radius).min(out_width - 1));
        let ys = (cy.saturating_sub(radius), (cy + radius).min(out_height - 1));
        score_block(memo, method, image, tpl, xs, ys);
        let mut best: Option<(u32, u32, f64)> = None;
        let mut best_rank = rank_of(current, cx, cy);
        for ny in ys.0..=ys.1 {
            for nx in xs.0..=xs.1 {
                if (nx, ny) == (cx, cy) {
                    continue;
                }
                let s = score_at(memo, nx, ny);
                let r = rank_of(s, nx, ny);
                if r.beats(&best_rank) {
                    best = Some((nx, ny, s));
                    best_rank = r;
                }
            }
        }
        best
    };
    let (mut cx, mut cy) = (x, y);
    let mut current = score_at(memo, cx, cy);
    for _ in 0..MAX_CLIMB_STEPS {
        let step = better_within(memo, cx, cy, current, 1).or_else(|| {
            (polish_radius > 1)
                .then(|| better_within(memo, cx, cy, current, polish_radius))
                .flatten()
        });
        match step {
            Some((nx, ny, s)) => (cx, cy, current) = (nx, ny, s),
            None => break,
        }
    }
    let mut neighbourhood = [[None; 3]; 3];
    for (dy, row) in neighbourhood.iter_mut().enumerate() {
        for (dx, cell) in row.iter_mut().enumerate() {
            let (nx, ny) = ((cx + dx as u32).checked_sub(1), (cy + dy as u32).checked_sub(1));
            if let (Some(nx), Some(ny)) = (nx, ny) {
                if nx < out_width && ny < out_height {
                    *cell = Some(method.goodness_f64(score_at(memo, nx, ny)));
                }
            }
        }
    }
    Candidate {
        x: cx,
        y: cy,
        score: current,
        rank: rank_of(current, cx, cy),
        neighbourhood,
    }
}

/// Inserts `candidate` into `best` (sorted best first, at most `limit` long), dropping duplicates.
fn insert_candidate(best: &mut Vec<Candidate>, candidate: Candidate, limit: usize) {
    if best.iter().any(|c| (c.x, c.y) == (candidate.x, candidate.y)) {
        return;
    }
    let at = best
        .iter()
        .position(|c| candidate.rank.beats(&c.rank))
        .unwrap_or(best.len());
    if at >= limit {
        return;
    }
    if best.len() == limit {
        best.pop();
    }
    best.insert(at, candidate);
}

/// The `limit` best local maxima of a map (each beats its 8 neighbours in [`Rank`] order).
fn local_maxima(map: &ScoreMap, limit: usize, out: &mut Vec<Candidate>) {
    out.clear();
    for y in 0..map.height {
        for x in 0..map.width {
            let Some(rank) = map.rank(x, y) else { continue };
            if out.len() == limit && !out.last().is_some_and(|worst| rank.beats(&worst.rank)) {
                continue;
            }
            let mut is_peak = true;
            'neighbours: for ny in y.saturating_sub(1)..=(y + 1).min(map.height - 1) {
                for nx in x.saturating_sub(1)..=(x + 1).min(map.width - 1) {
                    if (nx, ny) != (x, y) && map.rank(nx, ny).is_some_and(|r| r.beats(&rank)) {
                        is_peak = false;
                        break 'neighbours;
                    }
                }
            }
            if is_peak {
                let score = f64::from(map.scores[y as usize * map.width as usize + x as usize]);
                let candidate = Candidate {
                    x,
                    y,
                    score,
                    rank,
                    neighbourhood: [[None; 3]; 3],
                };
                insert_candidate(out, candidate, limit);
            }
        }
    }
}

impl Matcher {
    /// The deepest pyramid level worth starting from: the template still has
    /// [`MIN_COARSE_TEMPLATE_SIDE`] pixels a side and texture there, and fits in the area.
    ///
    /// [`MIN_COARSE_TEMPLATE_SIDE`]: super::MIN_COARSE_TEMPLATE_SIDE
    pub(super) fn start_level(&self, template: &Template, width: u32, height: u32) -> usize {
        let mut level = 0;
        for (l, tpl) in template.levels.iter().enumerate().skip(1) {
            let fits = tpl.width <= width >> l && tpl.height <= height >> l;
            let textured = self.method != Method::CcoeffNormed || tpl.stats.spread > 0.0;
            if !fits || !textured {
                break;
            }
            level = l;
        }
        level
    }

    /// Coarse-to-fine search of `area`; `fft_size` is the level-0 FFT size serving it.
    /// Hill-climbs at full resolution from `start` (a top-left placement in `area`'s
    /// coordinates, clamped into the valid range) to a local optimum; see [`climb`].
    pub(super) fn climb_from(
        &mut self,
        area: &ImageView<'_, u8>,
        template: &Template,
        origin: PixelOffset,
        start: (i64, i64),
    ) -> Match {
        let tpl = template.base();
        let max_x = i64::from(area.width() - tpl.width);
        let max_y = i64::from(area.height() - tpl.height);
        let (x, y) = (start.0.clamp(0, max_x) as u32, start.1.clamp(0, max_y) as u32);
        let best = climb(&mut self.memo, self.method, area, tpl, (x, y), POLISH_RADIUS);
        make_match(
            origin,
            best.x,
            best.y,
            best.score,
            &best.neighbourhood,
            (template.width(), template.height()),
        )
    }

    pub(super) fn search(
        &mut self,
        area: &ImageView<'_, u8>,
        template: &Template,
        origin: PixelOffset,
        fft_size: (usize, usize),
        breadth: SearchBreadth,
    ) -> Result<Match, VisionError> {
        let method = self.method;
        let start = self.start_level(template, area.width(), area.height());
        self.pyramid.compute_into(*area, start)?;
        let coarse_image = match start {
            0 => *area,
            l => self.pyramid.level(l).ok_or(VisionError::InvalidParameter {
                name: "pyramid level",
                value: l as f64,
                reason: "was not built",
            })?,
        };
        let key = SpectrumKey {
            template_id: template.id,
            level: start,
            fft_width: fft_size.0 >> start,
            fft_height: fft_size.1 >> start,
        };
        fill_exact_map(
            &mut self.ffts,
            &mut self.sliding,
            method,
            &coarse_image,
            key,
            &template.levels[start],
            PixelOffset::default(),
            &mut self.coarse,
        )?;
        if start == 0 {
            // The map is already exact at full resolution: take its peak and only rescore it.
            let (x, y) = self.coarse.argbest().ok_or(VisionError::EmptyTemplate)?;
            let best = climb(&mut self.memo, method, area, template.base(), (x, y), 1);
            return Ok(make_match(
                origin,
                best.x,
                best.y,
                best.score,
                &best.neighbourhood,
                (template.width(), template.height()),
            ));
        }
        local_maxima(&self.coarse, breadth.coarse, &mut self.candidates);
        for level in (0..start).rev() {
            let image = match level {
                0 => *area,
                l => self.pyramid.level(l).ok_or(VisionError::InvalidParameter {
                    name: "pyramid level",
                    value: l as f64,
                    reason: "was not built",
                })?,
            };
            let tpl = &template.levels[level];
            let max_x = image.width() - tpl.width;
            let max_y = image.height() - tpl.height;
            self.next_candidates.clear();
            for candidate in &self.candidates {
                let x = (candidate.x * 2).min(max_x);
                let y = (candidate.y * 2).min(max_y);
                let polish = if level == 0 { POLISH_RADIUS } else { 1 };
                let refined = climb(&mut self.memo, method, &image, tpl, (x, y), polish);
                insert_candidate(&mut self.next_candidates, refined, breadth.fine);
            }
            std::mem::swap(&mut self.candidates, &mut self.next_candidates);
        }
        let best = self.candidates.first().ok_or(VisionError::EmptyTemplate)?;
        Ok(make_match(
            origin,
            best.x,
            best.y,
            best.score,
            &best.neighbourhood,
            (template.width(), template.height()),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::matching::exact::window_correlation;
    use crate::matching::tests::textured;
    use crate::matching::SearchWindow;
    use mm_core::Point2;

    #[test]
    fn block_scores_equal_single_scores_bit_for_bit() {
        let (w, h) = (60, 50);
        let pixels = textured(w, h, 21);
        let full = ImageView::from_slice(&pixels, w, h, 1).unwrap();
        let frame = full.sub(1, 2, 57, 46).unwrap();
        // Widths with and without a remainder past the kernel's 8 lanes.
        for (tw, th) in [(16, 9), (13, 11), (5, 4), (24, 17)] {
            let template = Template::new(full.sub(20, 15, tw, th).unwrap()).unwrap();
            let tpl = template.base();
            for method in [Method::CcoeffNormed, Method::SqdiffNormed] {
                let mut memo = ClimbMemo::new();
                memo.reset(10, 10);
                score_block(&mut memo, method, &frame, tpl, (8, 12), (9, 13));
                for y in 9..=13 {
                    for x in 8..=12 {
                        let want = exact_score(method, &frame, tpl, x, y);
                        assert_eq!(memo.get(x, y), Some(want), "{method:?} {tw}x{th} at ({x}, {y})");
                        assert_eq!(
                            window_dot(&frame, tpl, x, y) as f64,
                            window_correlation(&frame, tpl, x, y).2
                        );
                    }
                }
            }
        }
    }

    /// Deterministic scenes like the benchmark's (`bench/baselines/make_inputs.py`): band-limited
    /// tissue texture, cells with dark membranes, a dark tapered needle, sensor noise.
    mod scenes {
        /// SplitMix64.
        pub struct Rng(pub u64);

        impl Rng {
            pub fn next_u64(&mut self) -> u64 {
                self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
                let mut z = self.0;
                z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
                z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
                z ^ (z >> 31)
            }
            pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
                lo + (hi - lo) * ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
            }
            pub fn normal(&mut self) -> f64 {
                let u1 = self.uniform(f64::MIN_POSITIVE, 1.0);
                let u2 = self.uniform(0.0, 1.0);
                (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
            }
        }

        /// One box-blur pass of radius `r` along rows or columns, clamped at the edges.
        fn pass(src: &[f64], dst: &mut [f64], w: usize, h: usize, r: usize, along_rows: bool) {
            let (lines, len) = if along_rows { (h, w) } else { (w, h) };
            let at = |l: usize, i: usize| if along_rows { l * w + i } else { i * w + l };
            for l in 0..lines {
                let s = |i: isize| src[at(l, i.clamp(0, len as isize - 1) as usize)];
                let mut acc: f64 = (-(r as isize)..=r as isize).map(s).sum();
                for i in 0..len {
                    dst[at(l, i)] = acc / (2 * r + 1) as f64;
                    acc += s(i as isize + r as isize + 1) - s(i as isize - r as isize);
                }
            }
        }

        /// Three box blurs of radius `r` in each direction (≈ a Gaussian).
        fn blur(img: &mut [f64], w: usize, h: usize, r: usize) {
            let mut tmp = vec![0.0; img.len()];
            for _ in 0..3 {
                pass(img, &mut tmp, w, h, r, true);
                pass(&tmp, img, w, h, r, false);
            }
        }

        /// A `w × h` frame with the needle tip at `tip`, pointing along `angle` (radians).
        pub fn frame(w: usize, h: usize, seed: u64, tip: (f64, f64), angle: f64) -> Vec<u8> {
            let mut rng = Rng(seed);
            let mut img = vec![0.0; w * h];
            for (amplitude, r) in [(5.0, 1), (6.0, 3), (7.0, 9)] {
                let mut n: Vec<f64> = (0..w * h).map(|_| rng.normal()).collect();
                blur(&mut n, w, h, r);
                let rms = (n.iter().map(|v| v * v).sum::<f64>() / n.len() as f64).sqrt();
                img.iter_mut()
                    .zip(&n)
                    .for_each(|(p, v)| *p += amplitude * v / rms);
            }
            for (i, p) in img.iter_mut().enumerate() {
                let (x, y) = ((i % w) as f64 / w as f64 - 0.5, (i / w) as f64 / h as f64 - 0.5);
                *p += 165.0 * (1.0 - 0.3 * (x * x + y * y));
            }
            for _ in 0..(w * h) / (40 * 40) {
                let (cx, cy) = (rng.uniform(0.0, w as f64), rng.uniform(0.0, h as f64));
                let a = rng.uniform(8.0, 20.0);
                let b = a * rng.uniform(0.6, 1.0);
                let th = rng.uniform(0.0, std::f64::consts::PI);
                let membrane = rng.uniform(16.0, 28.0);
                for (i, p) in img.iter_mut().enumerate() {
                    let (px, py) = ((i % w) as f64 - cx, (i / w) as f64 - cy);
                    if px.abs() > 2.0 * a || py.abs() > 2.0 * a {
                        continue;
                    }
                    let (u, v) = (th.cos() * px + th.sin() * py, -th.sin() * px + th.cos() * py);
                    let d = (((u / a).powi(2) + (v / b).powi(2)).sqrt() - 1.0) * b;
                    *p += 6.0 / (1.0 + d.exp()) - membrane * (-0.5 * (d / 1.1).powi(2)).exp();
                    *p -= 12.0 * (-0.5 * (u * u + v * v) / (0.35 * b).powi(2)).exp();
                }
            }
            let (dx, dy) = (angle.cos(), angle.sin());
            for (i, p) in img.iter_mut().enumerate() {
                let (rx, ry) = ((i % w) as f64 - tip.0, (i / w) as f64 - tip.1);
                let s = -(rx * dx + ry * dy);
                let t = (rx * dy - ry * dx).abs();
                let half = (1.8 + s.max(0.0) * 0.06).min(34.0);
                let sd = if s >= 0.0 { t - half } else { rx.hypot(ry) - 1.8 };
                let alpha = (0.5 - sd / 1.6).clamp(0.0, 1.0);
                let tone =
                    26.0 + 32.0 * (1.0 - (t / half).min(1.0).powi(2)) * (1.0 - (-s.max(0.0) / 25.0).exp());
                *p = *p * (1.0 - alpha) + tone * alpha;
                if sd > 0.0 {
                    *p += 14.0 * (-0.5 * (sd - 1.6).powi(2)).exp();
                }
            }
            img.iter()
                .map(|&v| (v + 1.5 * rng.normal()).round().clamp(0.0, 255.0) as u8)
                .collect()
        }
    }

    #[test]
    fn coarse_to_fine_finds_the_argmax_of_the_exact_map() {
        let mut checked = 0;
        let configs = [
            (320usize, 256usize, 32u32, 11u64, 155f64),
            (480, 384, 64, 12, 200.0),
            (400, 300, 48, 13, 60.0),
            (512, 400, 64, 14, 155.0),
        ];
        for (w, h, side, seed, angle_deg) in configs {
            let angle = angle_deg.to_radians();
            let tip0 = (0.42 * w as f64, 0.55 * h as f64);
            let first = scenes::frame(w, h, seed, tip0, angle);
            let first = ImageView::from_slice(&first, w as u32, h as u32, 1).unwrap();
            let half = f64::from(side / 2);
            let cut = first
                .sub(
                    (tip0.0 - half).round() as u32,
                    (tip0.1 - half).round() as u32,
                    side,
                    side,
                )
                .unwrap();
            let template = Template::new(cut).unwrap();
            for method in [Method::CcoeffNormed, Method::SqdiffNormed] {
                let mut matcher = Matcher::new(method);
                let mut map = ScoreMap::new();
                for step in 0..4u32 {
                    // The needle moves and turns a little; the texture is re-drawn (new seed).
                    let shift = f64::from(step);
                    let tip = (tip0.0 + 2.3 * shift, tip0.1 - 1.7 * shift);
                    let pixels = scenes::frame(w, h, seed * 100 + u64::from(step), tip, angle + 0.01 * shift);
                    let frame = ImageView::from_slice(&pixels, w as u32, h as u32, 1).unwrap();
                    matcher.score_map_full(frame, &template, &mut map).unwrap();
                    let peak = map.peak().unwrap();
                    let best = matcher.find_best_full(frame, &template).unwrap();
                    assert_eq!(best.top_left, peak.top_left, "{method:?} {w}x{h} step {step}");
                    let at = map.get(best.top_left.x, best.top_left.y).unwrap();
                    assert_eq!(best.score as f32, at);
                    assert!((best.position.x - peak.position.x).abs() < 1e-3);
                    // Tracking: a window around the previous tip gives the same placement.
                    let window =
                        SearchWindow::centred(Point2::new(tip.0 - 2.0, tip.1 + 1.5), 128, 128).unwrap();
                    let tracked = matcher.best_in_window(frame, &template, window).unwrap();
                    assert_eq!(tracked.top_left, best.top_left, "{method:?} window");
                    checked += 1;
                }
            }
        }
        assert_eq!(checked, 32);
    }
}
