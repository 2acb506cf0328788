//! Instance label images: 0 is background, every other value one object (a cell, a nucleus).
//!
//! This is the format Cellpose (`--save_png`/`--save_tif`), StarDist and the simulator's
//! `truth/labels.png` write, held in memory as one `u32` per pixel so 8-, 16- and 32-bit
//! sources all fit.

use std::collections::BTreeMap;

use crate::error::CoreError;
use crate::frame::sample_count;

/// Background label.
pub const BACKGROUND: u32 = 0;

/// An owned instance label image, row-major, one label per pixel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LabelImage {
    width: u32,
    height: u32,
    labels: Vec<u32>,
}

/// Pixel count and bounding box of one label.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LabelStats {
    /// Pixels carrying the label.
    pub area: usize,
    /// Leftmost column.
    pub min_x: u32,
    /// Topmost row.
    pub min_y: u32,
    /// Rightmost column (inclusive).
    pub max_x: u32,
    /// Bottom row (inclusive).
    pub max_y: u32,
}

impl LabelStats {
    /// Whether the label touches the image border.
    pub fn touches_border(&self, width: u32, height: u32) -> bool {
        self.min_x == 0 || self.min_y == 0 || self.max_x + 1 == width || self.max_y + 1 == height
    }
}

impl LabelImage {
    /// An all-background image.
    pub fn zeros(width: u32, height: u32) -> Result<Self, CoreError> {
        let n = sample_count(width, height, 1)?;
        Ok(Self {
            width,
            height,
            labels: vec![BACKGROUND; n],
        })
    }

    /// Wraps labels in row-major order; fails when their count is not `width × height`.
    pub fn from_vec(width: u32, height: u32, labels: Vec<u32>) -> Result<Self, CoreError> {
        let expected = sample_count(width, height, 1)?;
        if labels.len() != expected {
            return Err(CoreError::BufferSize {
                width,
                height,
                channels: 1,
                expected,
                actual: labels.len(),
            });
        }
        Ok(Self {
            width,
            height,
            labels,
        })
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Label at column `x`, row `y`; `None` outside the image.
    pub fn get(&self, x: u32, y: u32) -> Option<u32> {
        (x < self.width && y < self.height)
            .then(|| self.labels[y as usize * self.width as usize + x as usize])
    }

    /// Sets the label at column `x`, row `y`; does nothing outside the image.
    pub fn set(&mut self, x: u32, y: u32, label: u32) {
        if x < self.width && y < self.height {
            self.labels[y as usize * self.width as usize + x as usize] = label;
        }
    }

    /// All labels, row-major.
    pub fn as_slice(&self) -> &[u32] {
        &self.labels
    }

    /// All labels, row-major, for writing.
    pub fn as_mut_slice(&mut self) -> &mut [u32] {
        &mut self.labels
    }

    /// Takes the labels out.
    pub fn into_vec(self) -> Vec<u32> {
        self.labels
    }

    /// Largest label present (0 when all background).
    pub fn max_label(&self) -> u32 {
        self.labels.iter().copied().max().unwrap_or(BACKGROUND)
    }

    /// Area and bounding box of every non-background label, by label.
    pub fn stats(&self) -> BTreeMap<u32, LabelStats> {
        let mut stats: BTreeMap<u32, LabelStats> = BTreeMap::new();
        for (y, row) in self.labels.chunks_exact(self.width as usize).enumerate() {
            let y = y as u32;
            for (x, &label) in row.iter().enumerate() {
                if label == BACKGROUND {
                    continue;
                }
                let x = x as u32;
                stats
                    .entry(label)
                    .and_modify(|s| {
                        s.area += 1;
                        s.min_x = s.min_x.min(x);
                        s.max_x = s.max_x.max(x);
                        s.min_y = s.min_y.min(y);
                        s.max_y = s.max_y.max(y);
                    })
                    .or_insert(LabelStats {
                        area: 1,
                        min_x: x,
                        min_y: y,
                        max_x: x,
                        max_y: y,
                    });
            }
        }
        stats
    }

    /// The same objects numbered 1, 2, 3, … in the raster order of their first pixel
    /// (background stays 0), so ids are small and stable to read off an overlay.
    pub fn relabelled_sequential(&self) -> LabelImage {
        let mut map = std::collections::HashMap::new();
        let mut next = 1u32;
        let labels = self
            .labels
            .iter()
            .map(|&l| {
                if l == BACKGROUND {
                    BACKGROUND
                } else {
                    *map.entry(l).or_insert_with(|| {
                        next += 1;
                        next - 1
                    })
                }
            })
            .collect();
        LabelImage {
            width: self.width,
            height: self.height,
            labels,
        }
    }

    /// The non-background labels present, ascending.
    pub fn ids(&self) -> Vec<u32> {
        self.stats().into_keys().collect()
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn stats_give_area_and_box_per_label() {
        let mut l = LabelImage::zeros(5, 4).unwrap();
        l.set(1, 1, 3);
        l.set(2, 1, 3);
        l.set(4, 3, 9);
        let s = l.stats();
        assert_eq!(l.ids(), vec![3, 9]);
        assert_eq!(s[&3].area, 2);
        assert_eq!((s[&3].min_x, s[&3].max_x, s[&3].min_y, s[&3].max_y), (1, 2, 1, 1));
        assert!(!s[&3].touches_border(5, 4));
        assert!(s[&9].touches_border(5, 4));
        assert_eq!(l.max_label(), 9);
    }

    #[test]
    fn sequential_relabelling_keeps_the_objects() {
        let l = LabelImage::from_vec(3, 2, vec![0, 900, 900, 7, 0, 900]).unwrap();
        let r = l.relabelled_sequential();
        assert_eq!(r.as_slice(), &[0, 1, 1, 2, 0, 1]);
    }

    #[test]
    fn wrong_buffer_size_is_an_error() {
        assert!(matches!(
            LabelImage::from_vec(3, 3, vec![0; 8]),
            Err(CoreError::BufferSize {
                expected: 9,
                actual: 8,
                ..
            })
        ));
        assert!(LabelImage::zeros(0, 3).is_err());
        assert_eq!(LabelImage::zeros(2, 2).unwrap().get(2, 0), None);
    }
}
