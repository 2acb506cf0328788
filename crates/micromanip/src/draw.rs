//! Drawing on a colour copy of a frame, for the overlay images of run folders.

use anyhow::Result;
use mm_core::{Frame, PixelFormat, Pixels, Point2, Px};

/// An RGB copy of a frame to draw on.
#[derive(Debug)]
pub struct Canvas {
    width: u32,
    height: u32,
    rgb: Vec<u8>,
}

impl Canvas {
    /// A colour copy of `image` (grey is repeated in the three channels).
    pub fn from_frame(image: &Frame) -> Self {
        let (width, height) = (image.width(), image.height());
        let rgb = match image.pixels() {
            Pixels::Rgb8(v) => v.clone(),
            _ => {
                let mut luma = Vec::new();
                image.luma8_into(&mut luma);
                luma.iter().flat_map(|&g| [g, g, g]).collect()
            }
        };
        Self { width, height, rgb }
    }

    /// A filled square of half-side `radius` px centred on `p`.
    pub fn dot(&mut self, p: Point2<Px>, radius: i64, colour: [u8; 3]) {
        if !(p.x.is_finite() && p.y.is_finite()) {
            return;
        }
        let (cx, cy) = (p.x.round() as i64, p.y.round() as i64);
        for dy in -radius..=radius {
            for dx in -radius..=radius {
                let (x, y) = (cx + dx, cy + dy);
                if x >= 0 && y >= 0 && x < i64::from(self.width) && y < i64::from(self.height) {
                    let i = 3 * (y as usize * self.width as usize + x as usize);
                    self.rgb[i..i + 3].copy_from_slice(&colour);
                }
            }
        }
    }

    /// A line from `a` to `b`, dots every half pixel.
    pub fn line(&mut self, a: Point2<Px>, b: Point2<Px>, radius: i64, colour: [u8; 3]) {
        let length = a.distance(&b);
        if !length.is_finite() {
            return;
        }
        let steps = (2.0 * length).ceil().max(1.0) as usize;
        for k in 0..=steps {
            let t = k as f64 / steps as f64;
            self.dot(a + (b - a) * t, radius, colour);
        }
    }

    /// A polyline through `points`, closed when `closed`.
    pub fn polyline(&mut self, points: &[Point2<Px>], closed: bool, radius: i64, colour: [u8; 3]) {
        for pair in points.windows(2) {
            self.line(pair[0], pair[1], radius, colour);
        }
        if let (true, Some(&first), Some(&last)) = (closed, points.first(), points.last()) {
            self.line(last, first, radius, colour);
        }
    }

    /// The drawing as an RGB frame.
    pub fn into_frame(self) -> Result<Frame> {
        let mut frame = Frame::new(self.width, self.height, PixelFormat::Rgb8)?;
        if let Pixels::Rgb8(out) = frame.pixels_mut() {
            out.copy_from_slice(&self.rgb);
        }
        Ok(frame)
    }
}
