//! Camera frames: owned pixel buffers with metadata, and borrowed views into them.
//!
//! A [`Frame`] is allocated once and refilled by a camera each grab ([`Frame::reshape`] keeps
//! the allocation when the size and format do not change), so the per-frame loop does not
//! allocate. Algorithms take an [`ImageView`]: a borrowed, possibly strided window of samples.

use crate::clock::Timestamp;
use crate::error::CoreError;

/// How the pixels of a frame are stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PixelFormat {
    /// 8-bit grey, one byte a pixel.
    Gray8,
    /// 16-bit grey (the significant depth, e.g. 12 bits, is [`FrameInfo::bit_depth`]).
    Gray16,
    /// 8-bit RGB, three bytes a pixel, interleaved.
    Rgb8,
}

impl PixelFormat {
    /// Samples per pixel.
    pub const fn channels(self) -> u32 {
        match self {
            PixelFormat::Gray8 | PixelFormat::Gray16 => 1,
            PixelFormat::Rgb8 => 3,
        }
    }
}

impl std::fmt::Display for PixelFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            PixelFormat::Gray8 => "8-bit grey",
            PixelFormat::Gray16 => "16-bit grey",
            PixelFormat::Rgb8 => "8-bit RGB",
        })
    }
}

/// The size of one pixel projected onto the specimen plane.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PixelSize {
    /// Micrometres per pixel (camera pixel pitch divided by total magnification).
    pub um_per_px: f64,
}

impl PixelSize {
    /// Metres per pixel, the SI form of the same figure.
    pub fn metres_per_px(&self) -> f64 {
        self.um_per_px * 1e-6
    }
}

/// Metadata every frame carries.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct FrameInfo {
    /// Position of the frame in its stream, from 0.
    pub index: u64,
    /// When the exposure started, from the injected clock.
    pub timestamp: Timestamp,
    /// Size of a pixel on the specimen, when the optics are known.
    pub pixel_size: Option<PixelSize>,
    /// Significant bits per sample: 8 for 8-bit formats, 1..=16 for [`PixelFormat::Gray16`]
    /// (a 12-bit camera stores 0..=4095).
    pub bit_depth: u8,
}

/// Pixel storage by format.
#[derive(Clone, Debug, PartialEq)]
pub enum Pixels {
    /// One byte a pixel.
    Gray8(Vec<u8>),
    /// One `u16` a pixel.
    Gray16(Vec<u16>),
    /// Three bytes a pixel, R, G, B.
    Rgb8(Vec<u8>),
}

impl Pixels {
    /// The format of these pixels.
    pub fn format(&self) -> PixelFormat {
        match self {
            Pixels::Gray8(_) => PixelFormat::Gray8,
            Pixels::Gray16(_) => PixelFormat::Gray16,
            Pixels::Rgb8(_) => PixelFormat::Rgb8,
        }
    }
    fn len(&self) -> usize {
        match self {
            Pixels::Gray8(v) | Pixels::Rgb8(v) => v.len(),
            Pixels::Gray16(v) => v.len(),
        }
    }
}

/// An owned image from a camera, with its metadata.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    width: u32,
    height: u32,
    pixels: Pixels,
    /// Index, timestamp, pixel size and bit depth.
    pub info: FrameInfo,
}

pub(crate) fn sample_count(width: u32, height: u32, channels: u32) -> Result<usize, CoreError> {
    if width == 0 || height == 0 {
        return Err(CoreError::InvalidDimensions { width, height });
    }
    (width as usize)
        .checked_mul(height as usize)
        .and_then(|n| n.checked_mul(channels as usize))
        .filter(|&n| n <= isize::MAX as usize / 2)
        .ok_or(CoreError::InvalidDimensions { width, height })
}

impl Frame {
    /// A black frame of the given size and format.
    pub fn new(width: u32, height: u32, format: PixelFormat) -> Result<Self, CoreError> {
        let n = sample_count(width, height, format.channels())?;
        let pixels = match format {
            PixelFormat::Gray8 => Pixels::Gray8(vec![0; n]),
            PixelFormat::Gray16 => Pixels::Gray16(vec![0; n]),
            PixelFormat::Rgb8 => Pixels::Rgb8(vec![0; n]),
        };
        let bit_depth = if format == PixelFormat::Gray16 { 16 } else { 8 };
        Ok(Self {
            width,
            height,
            pixels,
            info: FrameInfo {
                bit_depth,
                ..FrameInfo::default()
            },
        })
    }

    /// Wraps existing pixels; fails when their count does not match the size.
    pub fn from_pixels(width: u32, height: u32, pixels: Pixels) -> Result<Self, CoreError> {
        let channels = pixels.format().channels();
        let expected = sample_count(width, height, channels)?;
        if pixels.len() != expected {
            return Err(CoreError::BufferSize {
                width,
                height,
                channels,
                expected,
                actual: pixels.len(),
            });
        }
        let bit_depth = if pixels.format() == PixelFormat::Gray16 {
            16
        } else {
            8
        };
        Ok(Self {
            width,
            height,
            pixels,
            info: FrameInfo {
                bit_depth,
                ..FrameInfo::default()
            },
        })
    }

    /// Changes size and format, keeping the allocation when it is large enough. Contents are
    /// unspecified afterwards (the caller refills them); metadata is kept.
    pub fn reshape(&mut self, width: u32, height: u32, format: PixelFormat) -> Result<(), CoreError> {
        let n = sample_count(width, height, format.channels())?;
        if self.pixels.format() != format {
            self.pixels = match format {
                PixelFormat::Gray8 => Pixels::Gray8(Vec::with_capacity(n)),
                PixelFormat::Gray16 => Pixels::Gray16(Vec::with_capacity(n)),
                PixelFormat::Rgb8 => Pixels::Rgb8(Vec::with_capacity(n)),
            };
        }
        match &mut self.pixels {
            Pixels::Gray8(v) | Pixels::Rgb8(v) => v.resize(n, 0),
            Pixels::Gray16(v) => v.resize(n, 0),
        }
        self.width = width;
        self.height = height;
        if format != PixelFormat::Gray16 {
            self.info.bit_depth = 8;
        } else if self.info.bit_depth < 1 || self.info.bit_depth > 16 {
            self.info.bit_depth = 16;
        }
        Ok(())
    }

    /// Makes this frame a copy of `other` (pixels and metadata), keeping this frame's
    /// allocation when it is large enough: a loop that copies every frame into the same buffer
    /// does not allocate once it has seen the largest frame.
    pub fn copy_from(&mut self, other: &Frame) {
        match (&mut self.pixels, &other.pixels) {
            (Pixels::Gray8(a), Pixels::Gray8(b)) | (Pixels::Rgb8(a), Pixels::Rgb8(b)) => {
                a.clear();
                a.extend_from_slice(b);
            }
            (Pixels::Gray16(a), Pixels::Gray16(b)) => {
                a.clear();
                a.extend_from_slice(b);
            }
            (mine, theirs) => *mine = theirs.clone(),
        }
        self.width = other.width;
        self.height = other.height;
        self.info = other.info;
    }

    /// Sets the significant bit depth of a 16-bit frame.
    pub fn set_bit_depth(&mut self, bits: u8) -> Result<(), CoreError> {
        let valid = match self.format() {
            PixelFormat::Gray16 => (1..=16).contains(&bits),
            _ => bits == 8,
        };
        if !valid {
            return Err(CoreError::InvalidBitDepth { bits });
        }
        self.info.bit_depth = bits;
        Ok(())
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }
    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }
    /// Pixel format.
    pub fn format(&self) -> PixelFormat {
        self.pixels.format()
    }
    /// The pixel storage.
    pub fn pixels(&self) -> &Pixels {
        &self.pixels
    }
    /// The pixel storage, writable (size and format stay fixed).
    pub fn pixels_mut(&mut self) -> &mut Pixels {
        &mut self.pixels
    }

    fn mismatch(&self, expected: PixelFormat) -> CoreError {
        CoreError::FormatMismatch {
            expected,
            actual: self.format(),
        }
    }

    /// The frame as an 8-bit grey view, or an error naming the format it holds.
    pub fn gray8(&self) -> Result<ImageView<'_, u8>, CoreError> {
        match &self.pixels {
            Pixels::Gray8(v) => Ok(ImageView::contiguous(v, self.width, self.height, 1)),
            _ => Err(self.mismatch(PixelFormat::Gray8)),
        }
    }
    /// The frame as a writable 8-bit grey view.
    pub fn gray8_mut(&mut self) -> Result<ImageViewMut<'_, u8>, CoreError> {
        let (w, h) = (self.width, self.height);
        let actual = self.pixels.format();
        match &mut self.pixels {
            Pixels::Gray8(v) => Ok(ImageViewMut::contiguous(v, w, h, 1)),
            _ => Err(CoreError::FormatMismatch {
                expected: PixelFormat::Gray8,
                actual,
            }),
        }
    }
    /// The frame as a 16-bit grey view.
    pub fn gray16(&self) -> Result<ImageView<'_, u16>, CoreError> {
        match &self.pixels {
            Pixels::Gray16(v) => Ok(ImageView::contiguous(v, self.width, self.height, 1)),
            _ => Err(self.mismatch(PixelFormat::Gray16)),
        }
    }
    /// The frame as a writable 16-bit grey view.
    pub fn gray16_mut(&mut self) -> Result<ImageViewMut<'_, u16>, CoreError> {
        let (w, h) = (self.width, self.height);
        let actual = self.pixels.format();
        match &mut self.pixels {
            Pixels::Gray16(v) => Ok(ImageViewMut::contiguous(v, w, h, 1)),
            _ => Err(CoreError::FormatMismatch {
                expected: PixelFormat::Gray16,
                actual,
            }),
        }
    }
    /// The frame as an interleaved RGB view (3 channels).
    pub fn rgb8(&self) -> Result<ImageView<'_, u8>, CoreError> {
        match &self.pixels {
            Pixels::Rgb8(v) => Ok(ImageView::contiguous(v, self.width, self.height, 3)),
            _ => Err(self.mismatch(PixelFormat::Rgb8)),
        }
    }
    /// The frame as a writable interleaved RGB view.
    pub fn rgb8_mut(&mut self) -> Result<ImageViewMut<'_, u8>, CoreError> {
        let (w, h) = (self.width, self.height);
        let actual = self.pixels.format();
        match &mut self.pixels {
            Pixels::Rgb8(v) => Ok(ImageViewMut::contiguous(v, w, h, 3)),
            _ => Err(CoreError::FormatMismatch {
                expected: PixelFormat::Rgb8,
                actual,
            }),
        }
    }

    /// Writes the luminance of this frame into `out` as 8-bit grey (resized to fit), without
    /// allocating when `out` already has the size. 16-bit samples are scaled by their bit depth;
    /// RGB uses Rec. 601 weights.
    pub fn luma8_into(&self, out: &mut Vec<u8>) {
        let n = self.width as usize * self.height as usize;
        out.resize(n, 0);
        match &self.pixels {
            Pixels::Gray8(v) => out.copy_from_slice(v),
            Pixels::Gray16(v) => {
                let shift = self.info.bit_depth.saturating_sub(8);
                for (o, &s) in out.iter_mut().zip(v) {
                    *o = (s >> shift).min(255) as u8;
                }
            }
            Pixels::Rgb8(v) => {
                for (o, px) in out.iter_mut().zip(v.chunks_exact(3)) {
                    // Rec. 601 luma in 8.8 fixed point: 0.299, 0.587, 0.114.
                    let y = 77 * px[0] as u32 + 150 * px[1] as u32 + 29 * px[2] as u32;
                    *o = ((y + 128) >> 8) as u8;
                }
            }
        }
    }
}

/// A borrowed rectangle of samples: `width × height` pixels of `channels` interleaved samples,
/// rows `stride` samples apart.
#[derive(Clone, Copy, Debug)]
pub struct ImageView<'a, T> {
    data: &'a [T],
    width: u32,
    height: u32,
    channels: u32,
    stride: usize,
}

/// A writable borrowed rectangle of samples (see [`ImageView`]).
#[derive(Debug)]
pub struct ImageViewMut<'a, T> {
    data: &'a mut [T],
    width: u32,
    height: u32,
    channels: u32,
    stride: usize,
}

fn check_roi(
    x: u32,
    y: u32,
    width: u32,
    height: u32,
    image_width: u32,
    image_height: u32,
) -> Result<(), CoreError> {
    let fits = width > 0
        && height > 0
        && x.checked_add(width).is_some_and(|r| r <= image_width)
        && y.checked_add(height).is_some_and(|b| b <= image_height);
    if fits {
        Ok(())
    } else {
        Err(CoreError::RoiOutOfBounds {
            x,
            y,
            width,
            height,
            image_width,
            image_height,
        })
    }
}

impl<'a, T> ImageView<'a, T> {
    fn contiguous(data: &'a [T], width: u32, height: u32, channels: u32) -> Self {
        Self {
            data,
            width,
            height,
            channels,
            stride: width as usize * channels as usize,
        }
    }

    /// Wraps a contiguous buffer; fails when its length is not `width × height × channels`.
    pub fn from_slice(data: &'a [T], width: u32, height: u32, channels: u32) -> Result<Self, CoreError> {
        let expected = sample_count(width, height, channels)?;
        if data.len() != expected {
            return Err(CoreError::BufferSize {
                width,
                height,
                channels,
                expected,
                actual: data.len(),
            });
        }
        Ok(Self::contiguous(data, width, height, channels))
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }
    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }
    /// Interleaved samples per pixel.
    pub fn channels(&self) -> u32 {
        self.channels
    }
    /// Distance between row starts, in samples.
    pub fn stride(&self) -> usize {
        self.stride
    }

    /// Row `y` as `width × channels` samples.
    ///
    /// # Panics
    /// When `y >= height` (a code invariant, not user input).
    #[inline]
    pub fn row(&self, y: u32) -> &'a [T] {
        assert!(
            y < self.height,
            "row {y} outside a view of height {}",
            self.height
        );
        let start = y as usize * self.stride;
        &self.data[start..start + self.width as usize * self.channels as usize]
    }

    /// Sample at column `x`, row `y`, channel `c`, or `None` outside the view.
    #[inline]
    pub fn get(&self, x: u32, y: u32, c: u32) -> Option<&'a T> {
        (x < self.width && y < self.height && c < self.channels)
            .then(|| &self.data[y as usize * self.stride + (x * self.channels + c) as usize])
    }

    /// A sub-rectangle, borrowed without copying.
    pub fn sub(&self, x: u32, y: u32, width: u32, height: u32) -> Result<ImageView<'a, T>, CoreError> {
        check_roi(x, y, width, height, self.width, self.height)?;
        let start = y as usize * self.stride + (x * self.channels) as usize;
        let end = start + (height as usize - 1) * self.stride + (width * self.channels) as usize;
        Ok(ImageView {
            data: &self.data[start..end],
            width,
            height,
            channels: self.channels,
            stride: self.stride,
        })
    }

    /// Iterates the rows from top to bottom.
    pub fn rows(&self) -> impl Iterator<Item = &'a [T]> + '_ {
        (0..self.height).map(move |y| self.row(y))
    }
}

impl<'a, T> ImageViewMut<'a, T> {
    fn contiguous(data: &'a mut [T], width: u32, height: u32, channels: u32) -> Self {
        Self {
            data,
            width,
            height,
            channels,
            stride: width as usize * channels as usize,
        }
    }

    /// Wraps a contiguous mutable buffer; fails when its length does not match.
    pub fn from_slice(data: &'a mut [T], width: u32, height: u32, channels: u32) -> Result<Self, CoreError> {
        let expected = sample_count(width, height, channels)?;
        if data.len() != expected {
            return Err(CoreError::BufferSize {
                width,
                height,
                channels,
                expected,
                actual: data.len(),
            });
        }
        Ok(Self::contiguous(data, width, height, channels))
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }
    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }
    /// Interleaved samples per pixel.
    pub fn channels(&self) -> u32 {
        self.channels
    }

    /// Row `y`, writable.
    ///
    /// # Panics
    /// When `y >= height`.
    #[inline]
    pub fn row_mut(&mut self, y: u32) -> &mut [T] {
        assert!(
            y < self.height,
            "row {y} outside a view of height {}",
            self.height
        );
        let start = y as usize * self.stride;
        let len = self.width as usize * self.channels as usize;
        &mut self.data[start..start + len]
    }

    /// A read-only view of the same samples.
    pub fn as_view(&self) -> ImageView<'_, T> {
        ImageView {
            data: self.data,
            width: self.width,
            height: self.height,
            channels: self.channels,
            stride: self.stride,
        }
    }

    /// A writable sub-rectangle.
    pub fn sub_mut(
        &mut self,
        x: u32,
        y: u32,
        width: u32,
        height: u32,
    ) -> Result<ImageViewMut<'_, T>, CoreError> {
        check_roi(x, y, width, height, self.width, self.height)?;
        let start = y as usize * self.stride + (x * self.channels) as usize;
        let end = start + (height as usize - 1) * self.stride + (width * self.channels) as usize;
        Ok(ImageViewMut {
            data: &mut self.data[start..end],
            width,
            height,
            channels: self.channels,
            stride: self.stride,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn copy_from_copies_pixels_and_metadata_and_keeps_the_allocation() {
        let mut source = Frame::from_pixels(3, 2, Pixels::Gray8((0..6).collect())).unwrap();
        source.info.index = 7;
        let mut copy = Frame::new(4, 4, PixelFormat::Gray8).unwrap();
        let before = copy.gray8().unwrap().row(0).as_ptr();
        copy.copy_from(&source);
        assert_eq!(copy, source);
        assert_eq!(copy.gray8().unwrap().row(0).as_ptr(), before, "reallocated");
        let rgb = Frame::from_pixels(1, 1, Pixels::Rgb8(vec![1, 2, 3])).unwrap();
        copy.copy_from(&rgb);
        assert_eq!(copy, rgb);
    }

    #[test]
    fn sub_view_borrows_the_right_samples() {
        let data: Vec<u8> = (0..20).collect();
        let v = ImageView::from_slice(&data, 5, 4, 1).unwrap();
        let s = v.sub(1, 2, 3, 2).unwrap();
        assert_eq!(s.row(0), &[11, 12, 13]);
        assert_eq!(s.row(1), &[16, 17, 18]);
        assert_eq!(s.get(2, 1, 0), Some(&18));
        assert_eq!(s.get(3, 0, 0), None);
        let ss = s.sub(1, 1, 2, 1).unwrap();
        assert_eq!(ss.row(0), &[17, 18]);
    }

    #[test]
    fn roi_outside_is_an_error() {
        let f = Frame::new(8, 6, PixelFormat::Gray8).unwrap();
        let v = f.gray8().unwrap();
        assert!(matches!(v.sub(6, 0, 3, 1), Err(CoreError::RoiOutOfBounds { .. })));
        assert!(v.sub(0, 0, 0, 1).is_err());
        assert!(v.sub(u32::MAX, 0, 2, 1).is_err());
    }

    #[test]
    fn format_mismatch_names_both_formats() {
        let f = Frame::new(2, 2, PixelFormat::Rgb8).unwrap();
        let e = f.gray8().unwrap_err();
        assert_eq!(e.to_string(), "frame holds 8-bit RGB pixels, not 8-bit grey");
    }

    #[test]
    fn reshape_keeps_allocation_for_same_size() {
        let mut f = Frame::new(64, 32, PixelFormat::Gray16).unwrap();
        f.set_bit_depth(12).unwrap();
        let ptr = match f.pixels() {
            Pixels::Gray16(v) => v.as_ptr(),
            _ => unreachable!(),
        };
        f.reshape(64, 32, PixelFormat::Gray16).unwrap();
        let ptr2 = match f.pixels() {
            Pixels::Gray16(v) => v.as_ptr(),
            _ => unreachable!(),
        };
        assert_eq!(ptr, ptr2);
        assert_eq!(f.info.bit_depth, 12);
        assert!(f.set_bit_depth(17).is_err());
    }

    #[test]
    fn zero_size_and_wrong_buffer_are_errors() {
        assert!(Frame::new(0, 5, PixelFormat::Gray8).is_err());
        assert!(matches!(
            Frame::from_pixels(3, 3, Pixels::Rgb8(vec![0; 10])),
            Err(CoreError::BufferSize {
                expected: 27,
                actual: 10,
                ..
            })
        ));
    }

    #[test]
    fn luma_of_rgb_and_gray16() {
        let f = Frame::from_pixels(2, 1, Pixels::Rgb8(vec![255, 255, 255, 255, 0, 0])).unwrap();
        let mut out = Vec::new();
        f.luma8_into(&mut out);
        assert_eq!(out, vec![255, 77]);
        let mut g = Frame::from_pixels(1, 1, Pixels::Gray16(vec![4095])).unwrap();
        g.set_bit_depth(12).unwrap();
        g.luma8_into(&mut out);
        assert_eq!(out, vec![255]);
    }

    #[test]
    fn mutable_sub_view_writes_through() {
        let mut f = Frame::new(4, 4, PixelFormat::Gray8).unwrap();
        {
            let mut v = f.gray8_mut().unwrap();
            let mut s = v.sub_mut(1, 1, 2, 2).unwrap();
            s.row_mut(1).fill(9);
        }
        let v = f.gray8().unwrap();
        assert_eq!(v.row(2), &[0, 9, 9, 0]);
    }
}
