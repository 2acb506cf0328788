//! Image enhancement (paper §2.2, Fig. 3): flatten the non-uniform illumination, binarise,
//! separate the embryo from the pipettes by morphology, keep the embryo-sized object and
//! redraw it filled.
//!
//! 1. **Flatten**: the background (clear medium) is estimated once per illumination
//!    ([`Illumination::estimate`], module [`crate::illumination`]); each frame is then
//!    multiplied by `flat_level / background`.
//! 2. **Binarise**: Otsu's threshold on the region of interest; darker is foreground (rim,
//!    yolk, pipette walls).
//! 3. **Morphology**: a closing (small disk) bridges gaps in the rim, hole filling makes the
//!    embryo solid whatever its interior brightness, an opening with a disk wider than the
//!    injection pipette removes it and cuts the narrow joins to the pipettes.
//! 4. **Contours**: 4-connected objects; objects below `min_area_px` are dropped; the embryo
//!    is the object under the previous centroid, else the largest one not touching the
//!    region's border, else the largest; it is redrawn filled (255) on black.
//!
//! After the first frame the tracker passes a region of interest around the previous contour
//! (plus a margin), so the per-frame cost follows the embryo's size, not the frame's.

use mm_core::{ImageView, Point2, Px};
use mm_vision::filters::Plane;

use crate::error::{check_range, DeformError};
pub use crate::illumination::Illumination;
use crate::illumination::GAIN_SHIFT;
use crate::morphology::Morphology;
use crate::rim::PipetteFootprint;

/// Pixels this far in front of the pipette's end face are cleared with it, px.
const FACE_SKIRT_PX: f64 = 1.5;

/// A rectangle of the frame, px.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct Roi {
    /// Left column.
    pub x: u32,
    /// Top row.
    pub y: u32,
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
}

impl Roi {
    /// The whole `width × height` frame.
    pub fn full(width: u32, height: u32) -> Self {
        Self {
            x: 0,
            y: 0,
            width,
            height,
        }
    }

    /// The bounding box of `points` grown by `margin` px, clipped to the frame; `None` when
    /// no point is finite or the box misses the frame.
    pub fn around(points: &[Point2<Px>], margin: u32, width: u32, height: u32) -> Option<Self> {
        let finite = points.iter().filter(|p| p.is_finite());
        let (mut x0, mut y0, mut x1, mut y1) =
            (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
        for p in finite {
            x0 = x0.min(p.x);
            y0 = y0.min(p.y);
            x1 = x1.max(p.x);
            y1 = y1.max(p.y);
        }
        let m = f64::from(margin);
        let left = (x0 - m).floor().max(0.0);
        let top = (y0 - m).floor().max(0.0);
        let right = (x1 + m).ceil().min(f64::from(width) - 1.0);
        let bottom = (y1 + m).ceil().min(f64::from(height) - 1.0);
        (right >= left && bottom >= top && x0.is_finite()).then(|| Self {
            x: left as u32,
            y: top as u32,
            width: (right - left) as u32 + 1,
            height: (bottom - top) as u32 + 1,
        })
    }
}

/// Parameters of the enhancement.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EnhanceParams {
    /// Side of the blocks of the background estimate, px.
    pub background_block_px: u32,
    /// Quantile of each block taken as its background (objects are darker).
    pub background_quantile: f64,
    /// Radius, in blocks, of the grey closing that fills blocks covered by objects.
    pub background_fill_blocks: u32,
    /// Grey level the background is flattened to.
    pub flat_level: f64,
    /// Radius of the closing that bridges rim gaps, px.
    pub close_radius_px: u32,
    /// Radius of the opening that removes the pipettes, px (more than their outer radius).
    pub open_radius_px: u32,
    /// Objects smaller than this are not the embryo, px.
    pub min_area_px: usize,
    /// Objects larger than this are not the embryo, px.
    pub max_area_px: usize,
    /// The two classes of the threshold must differ by at least this in mean grey level
    /// (flattened); a flatter region holds no embryo.
    pub min_class_contrast: f64,
}

impl Default for EnhanceParams {
    fn default() -> Self {
        Self {
            background_block_px: 32,
            background_quantile: 0.9,
            background_fill_blocks: 4,
            flat_level: 200.0,
            close_radius_px: 2,
            open_radius_px: 15,
            min_area_px: 4000,
            max_area_px: 400_000,
            min_class_contrast: 40.0,
        }
    }
}

impl EnhanceParams {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), DeformError> {
        check_range(
            "enhance.background_block_px",
            f64::from(self.background_block_px),
            4.0,
            1024.0,
        )?;
        check_range("enhance.background_quantile", self.background_quantile, 0.0, 1.0)?;
        check_range(
            "enhance.background_fill_blocks",
            f64::from(self.background_fill_blocks),
            0.0,
            64.0,
        )?;
        check_range("enhance.flat_level", self.flat_level, 1.0, 255.0)?;
        check_range(
            "enhance.close_radius_px",
            f64::from(self.close_radius_px),
            0.0,
            50.0,
        )?;
        check_range(
            "enhance.open_radius_px",
            f64::from(self.open_radius_px),
            0.0,
            200.0,
        )?;
        check_range("enhance.min_area_px", self.min_area_px as f64, 1.0, 1e9)?;
        check_range(
            "enhance.max_area_px",
            self.max_area_px as f64,
            self.min_area_px as f64,
            1e10,
        )?;
        check_range("enhance.min_class_contrast", self.min_class_contrast, 0.0, 255.0)
    }
}

/// The embryo object found by [`Enhancer::enhance`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EmbryoBlob {
    /// Area of the redrawn (filled) object, px.
    pub area_px: usize,
    /// Its centroid, frame px.
    pub centroid_px: Point2<Px>,
    /// Whether it touches the border of the region of interest.
    pub touches_roi_border: bool,
    /// Otsu threshold on the flattened image.
    pub threshold: u8,
}

/// The enhancement with its buffers, reused from frame to frame.
#[derive(Debug)]
pub struct Enhancer {
    params: EnhanceParams,
    illumination: Option<Illumination>,
    roi: Roi,
    flat: Plane<u8>,
    mask: Vec<u8>,
    enhanced: Plane<u8>,
    morphology: Morphology,
}

impl Enhancer {
    /// An enhancer (validated parameters) without an illumination estimate yet.
    pub fn new(params: EnhanceParams) -> Result<Self, DeformError> {
        params.validate()?;
        Ok(Self {
            params,
            illumination: None,
            roi: Roi::default(),
            flat: Plane::default(),
            mask: Vec::new(),
            enhanced: Plane::default(),
            morphology: Morphology::new(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &EnhanceParams {
        &self.params
    }

    /// Estimates (or re-estimates) the illumination from `frame`.
    pub fn estimate_illumination(&mut self, frame: ImageView<'_, u8>) -> Result<(), DeformError> {
        self.illumination = Some(Illumination::estimate(frame, &self.params)?);
        Ok(())
    }

    /// The illumination estimate, if any.
    pub fn illumination(&self) -> Option<&Illumination> {
        self.illumination.as_ref()
    }

    /// Enhances `roi` of `frame` and finds the embryo (see the module docs); `seed` is the
    /// previous centroid; the detected injection pipette's footprint, when given, is cleared
    /// from the binary image (pixel centres at `x ≥ tip_x − 1.5` in its band: the face and its
    /// blurred edge), so the embryo ends at the end face. Estimates the illumination first if there is none, or if the frame size
    /// changed.
    pub fn enhance(
        &mut self,
        frame: ImageView<'_, u8>,
        roi: Roi,
        seed: Option<Point2<Px>>,
        pipette: Option<&PipetteFootprint>,
    ) -> Result<EmbryoBlob, DeformError> {
        let stale = self
            .illumination
            .as_ref()
            .is_none_or(|il| il.width != frame.width() || il.height != frame.height());
        if stale {
            self.estimate_illumination(frame)?;
        }
        let view = frame.sub(roi.x, roi.y, roi.width, roi.height)?;
        self.roi = roi;
        self.flatten(view);
        let (threshold, contrast) = otsu_with_contrast(self.flat.as_slice());
        if contrast < self.params.min_class_contrast {
            return Err(DeformError::NoEmbryo {
                largest_area_px: 0,
                min_area_px: self.params.min_area_px,
            });
        }
        let width = roi.width as usize;
        self.mask.clear();
        self.mask
            .extend(self.flat.as_slice().iter().map(|&v| u8::from(v <= threshold)));
        // Before the closing, which would bridge a membrane near the tip to the pipette.
        if let Some(fp) = pipette {
            self.clear_footprint(fp);
        }
        self.morphology
            .close(&mut self.mask, width, self.params.close_radius_px);
        self.morphology.fill_holes(&mut self.mask, width);
        self.morphology
            .open(&mut self.mask, width, self.params.open_radius_px);
        let count = self.morphology.label(&self.mask, width);
        let chosen = self.choose(count, seed, roi);
        let Some(label) = chosen else {
            let largest = (1..=count).map(|l| self.morphology.area(l)).max().unwrap_or(0);
            return Err(DeformError::NoEmbryo {
                largest_area_px: largest,
                min_area_px: self.params.min_area_px,
            });
        };
        let touches = self.morphology.touches_border(label);
        for (m, &l) in self.mask.iter_mut().zip(self.morphology.labels()) {
            *m = u8::from(l == label);
        }
        self.morphology.fill_holes(&mut self.mask, width);
        self.enhanced.resize(roi.width, roi.height)?;
        let (mut area, mut sx, mut sy) = (0usize, 0.0f64, 0.0f64);
        for (i, (e, &m)) in self
            .enhanced
            .as_mut_slice()
            .iter_mut()
            .zip(&self.mask)
            .enumerate()
        {
            *e = if m != 0 { 255 } else { 0 };
            if m != 0 {
                area += 1;
                sx += (i % width) as f64;
                sy += (i / width) as f64;
            }
        }
        Ok(EmbryoBlob {
            area_px: area,
            centroid_px: Point2::new(
                f64::from(roi.x) + sx / area as f64,
                f64::from(roi.y) + sy / area as f64,
            ),
            touches_roi_border: touches,
            threshold,
        })
    }

    fn clear_footprint(&mut self, fp: &PipetteFootprint) {
        let roi = self.roi;
        let width = roi.width as usize;
        // The pipette's blurred edge darkens the pixels just in front of its end face too.
        let x0 = (fp.tip_x_px - FACE_SKIRT_PX - f64::from(roi.x)).ceil().max(0.0) as usize;
        let y0 = (fp.axis_y_px - fp.half_width_px - f64::from(roi.y))
            .ceil()
            .max(0.0) as usize;
        let y1 = (fp.axis_y_px + fp.half_width_px - f64::from(roi.y)).floor();
        if x0 >= width || y1 < 0.0 {
            return;
        }
        let y1 = (y1 as usize).min(roi.height as usize - 1);
        for y in y0..=y1 {
            self.mask[y * width + x0..(y + 1) * width].fill(0);
        }
    }

    fn choose(&self, count: u32, seed: Option<Point2<Px>>, roi: Roi) -> Option<u32> {
        let big =
            |l: u32| (self.params.min_area_px..=self.params.max_area_px).contains(&self.morphology.area(l));
        let at_seed = seed.and_then(|s| {
            let (x, y) = (s.x.round() - f64::from(roi.x), s.y.round() - f64::from(roi.y));
            let inside = x >= 0.0 && y >= 0.0 && x < f64::from(roi.width) && y < f64::from(roi.height);
            inside.then(|| self.morphology.labels()[y as usize * roi.width as usize + x as usize])
        });
        if let Some(l) = at_seed.filter(|&l| l != 0 && big(l)) {
            return Some(l);
        }
        let largest = |free: bool| {
            (1..=count)
                .filter(|&l| big(l) && (!free || !self.morphology.touches_border(l)))
                .max_by_key(|&l| self.morphology.area(l))
        };
        largest(true).or_else(|| largest(false))
    }

    fn flatten(&mut self, view: ImageView<'_, u8>) {
        let roi = self.roi;
        // A failed resize leaves the old size; `enhance` already checked the ROI.
        let _ = self.flat.resize(roi.width, roi.height);
        let Some(il) = self.illumination.as_ref() else {
            return;
        };
        let fw = il.width as usize;
        for y in 0..roi.height {
            let start = (roi.y + y) as usize * fw + roi.x as usize;
            let gain = &il.gain[start..start + roi.width as usize];
            for ((o, &v), &g) in self.flat.row_mut(y).iter_mut().zip(view.row(y)).zip(gain) {
                *o = ((u32::from(v) * u32::from(g) + (1 << (GAIN_SHIFT - 1))) >> GAIN_SHIFT).min(255) as u8;
            }
        }
    }

    /// The region of interest of the last [`Enhancer::enhance`].
    pub fn roi(&self) -> Roi {
        self.roi
    }

    /// The redrawn embryo (255) on black, ROI coordinates.
    pub fn enhanced(&self) -> ImageView<'_, u8> {
        self.enhanced.view()
    }

    /// The flattened ROI (where the rim is looked for: a blur would pull the rim's minimum
    /// towards the darker interior).
    pub fn flat(&self) -> &Plane<u8> {
        &self.flat
    }
}

/// Otsu's threshold of 8-bit samples: the level `t` maximising the between-class variance of
/// `≤ t` and `> t`.
pub fn otsu(samples: &[u8]) -> u8 {
    otsu_with_contrast(samples).0
}

/// [`otsu`] and the difference of the two classes' means there (0 for one class).
pub fn otsu_with_contrast(samples: &[u8]) -> (u8, f64) {
    let mut hist = [0u64; 256];
    for &v in samples {
        hist[v as usize] += 1;
    }
    let total = samples.len() as f64;
    let sum_all: f64 = hist.iter().enumerate().map(|(v, &c)| v as f64 * c as f64).sum();
    let (mut weight_low, mut sum_low) = (0.0, 0.0);
    let (mut best, mut best_t, mut contrast) = (-1.0, 0u8, 0.0);
    for (t, &c) in hist.iter().enumerate() {
        weight_low += c as f64;
        sum_low += t as f64 * c as f64;
        let weight_high = total - weight_low;
        if weight_low == 0.0 || weight_high == 0.0 {
            continue;
        }
        let mean_low = sum_low / weight_low;
        let mean_high = (sum_all - sum_low) / weight_high;
        let between = weight_low * weight_high * (mean_low - mean_high).powi(2);
        if between > best {
            best = between;
            best_t = t as u8;
            contrast = mean_high - mean_low;
        }
    }
    (best_t, contrast)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn otsu_splits_two_levels() {
        let mut s = vec![60u8; 100];
        s.extend(vec![190u8; 300]);
        let t = otsu(&s);
        assert!((60..190).contains(&t), "{t}");
        assert_eq!(otsu_with_contrast(&s).1, 130.0);
        assert_eq!(otsu_with_contrast(&[7u8; 10]).1, 0.0);
    }

    #[test]
    fn finds_a_disk_under_a_gradient_and_drops_a_thin_tube() {
        let (w, h) = (160u32, 120u32);
        let pixels: Vec<u8> = (0..w * h)
            .map(|i| {
                let (x, y) = (f64::from(i % w), f64::from(i / w));
                let light = 0.8 + 0.4 * x / f64::from(w);
                let r = (x - 70.0).hypot(y - 60.0);
                let tube = x > 95.0 && (y - 60.0).abs() < 5.0;
                let v = if r < 30.0 || tube { 110.0 } else { 190.0 };
                (v * light) as u8
            })
            .collect();
        let frame = ImageView::from_slice(&pixels, w, h, 1).unwrap();
        let params = EnhanceParams {
            background_block_px: 16,
            open_radius_px: 7,
            min_area_px: 500,
            ..EnhanceParams::default()
        };
        let mut enhancer = Enhancer::new(params).unwrap();
        let blob = enhancer.enhance(frame, Roi::full(w, h), None, None).unwrap();
        assert!(
            (blob.centroid_px.x - 70.0).abs() < 1.0 && (blob.centroid_px.y - 60.0).abs() < 1.0,
            "{blob:?}"
        );
        let area = std::f64::consts::PI * 900.0;
        assert!(
            (blob.area_px as f64 / area - 1.0).abs() < 0.05,
            "{}",
            blob.area_px
        );
        assert_eq!(enhancer.enhanced().get(130, 60, 0), Some(&0), "tube removed");
        let roi = Roi::around(&[Point2::new(40.0, 30.0), Point2::new(100.0, 90.0)], 10, w, h).unwrap();
        assert_eq!(
            roi,
            Roi {
                x: 30,
                y: 20,
                width: 81,
                height: 81
            }
        );
        let blob2 = enhancer
            .enhance(frame, roi, Some(blob.centroid_px), None)
            .unwrap();
        assert_eq!(blob2.area_px, blob.area_px);
        let tiny = EnhanceParams {
            min_area_px: 100_000,
            ..params
        };
        let mut enhancer = Enhancer::new(tiny).unwrap();
        assert!(matches!(
            enhancer.enhance(frame, Roi::full(w, h), None, None),
            Err(DeformError::NoEmbryo { .. })
        ));
    }
}
