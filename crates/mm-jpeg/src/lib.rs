//! # mm-jpeg: a baseline JPEG encoder for live views
//!
//! ## Overview
//! Encodes 8-bit grey, 16-bit grey and 8-bit RGB images as baseline sequential JPEG/JFIF
//! files (ITU T.81, Huffman coded, 8-bit samples), written from the standard for speed on the
//! live view of `micromanip serve`: about 2.2 ms a 1280x1024 grey frame and 5.6 ms an RGB one
//! (q80, 4:2:0) on one core of the 2-core test VM, three times `jpeg-encoder`'s speed
//! (`docs/benchmarks.md`, "Web UI"). An [`Encoder`] owns all its scratch memory and, once it
//! has seen a frame of a size, encodes further frames of that size without allocating.
//!
//! The image goes through one row of MCUs (8 or 16 rows) at a time: the rows are converted to
//! 8-bit component strips (grey copied or shifted, RGB to YCbCr, chroma averaged for 4:2:0),
//! the strip's blocks are transformed and quantised eight at a time, then Huffman coded in
//! MCU order with the typical tables of Annex K.
//!
//! ## Entry points
//! - [`Image::grey8`], [`Image::grey16`], [`Image::rgb8`]: borrow the samples of an image,
//!   [`Image::with_stride`] for a cropped view of a larger buffer.
//! - [`Encoder::encode`]: appends a JPEG of the image at a quality 1..=100 to a `Vec<u8>`,
//!   with colour subsampled 4:2:0 below quality 90 and kept 4:4:4 from 90.
//! - [`Encoder::encode_with`]: the same with explicit [`Options`] (subsampling, restart
//!   interval).
//!
//! ## Conventions
//! - Quality scales the example tables of Annex K.1/K.2 as the IJG library does
//!   (`5000 / q` percent below 50, `200 − 2q` from 50), so a quality means what it means
//!   elsewhere.
//! - Colour is JFIF's full-range BT.601 YCbCr; 4:2:0 chroma is the mean of 2x2 pixels.
//! - Images of any size 1..=65535 a side; edge blocks repeat the last column and row.
//! - A stride is counted in samples (`u8` or `u16`), from one row's start to the next.
//! - `unsafe` lives in the private `simd` module only: the colour conversion compiled for
//!   AVX2 (chosen at run time) and an SSE2 gather, each tested against the safe code.
//!
//! ## Example
//! ```
//! use mm_jpeg::{Encoder, Image};
//!
//! let (width, height) = (64, 48);
//! let pixels: Vec<u8> = (0..width * height).map(|i| (i % 251) as u8).collect();
//! let mut encoder = Encoder::new();
//! let mut jpeg = Vec::new();
//! encoder.encode(&Image::grey8(&pixels, width, height), 80, &mut jpeg).unwrap();
//! assert_eq!(&jpeg[..2], &[0xFF, 0xD8]); // SOI
//! assert_eq!(&jpeg[jpeg.len() - 2..], &[0xFF, 0xD9]); // EOI
//! ```
#![deny(missing_docs)]

mod dct;
mod entropy;
mod markers;
mod planes;
mod simd;
mod tables;

use dct::{Batch, NonzeroBatch, QuantBatch, Quantiser, LANES};
use entropy::{BitWriter, BlockCoder, PendingBits};
use planes::{Plane, RgbRows, Rows};
use tables::{CodeTable, TableClass, BLOCK_LEN};

/// The largest width or height a JPEG frame header can hold.
pub const MAX_SIDE: u32 = 65_535;

/// Why an image could not be encoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Error {
    /// Width or height is zero or above [`MAX_SIDE`].
    #[error("a JPEG is 1..=65535 px a side, not {width}x{height}")]
    Size {
        /// The image's width.
        width: u32,
        /// The image's height.
        height: u32,
    },
    /// The stride is shorter than a row.
    #[error("row stride {stride} is shorter than a row of {row_len} samples")]
    Stride {
        /// The given stride, samples.
        stride: usize,
        /// Samples in one row (width × channels).
        row_len: usize,
    },
    /// The sample buffer ends before the last row does.
    #[error("{len} samples, but {height} rows of {row_len} with stride {stride} need {needed}")]
    Buffer {
        /// Samples given.
        len: usize,
        /// Samples needed: `stride · (height − 1) + row_len`.
        needed: usize,
        /// Samples from one row's start to the next.
        stride: usize,
        /// Samples in one row.
        row_len: usize,
        /// Rows.
        height: u32,
    },
    /// The quality is outside 1..=100.
    #[error("JPEG quality {quality} is outside 1..=100")]
    Quality {
        /// The given quality.
        quality: u8,
    },
    /// A 16-bit image's right shift is 16 or more (nothing would be left).
    #[error("a right shift of {shift} leaves nothing of a 16-bit sample (0..=15)")]
    Shift {
        /// The given shift.
        shift: u8,
    },
}

/// The samples of an image, by format.
#[derive(Debug, Clone, Copy)]
pub enum Samples<'a> {
    /// 8-bit grey, one sample a pixel.
    Grey8(&'a [u8]),
    /// 16-bit grey, each sample shifted right by `shift` and saturated to 8 bits (a 12-bit
    /// camera's 0..=4095 with shift 4 fills 0..=255).
    Grey16 {
        /// One sample a pixel.
        samples: &'a [u16],
        /// Right shift to 8 bits.
        shift: u8,
    },
    /// 8-bit RGB, three interleaved samples a pixel.
    Rgb8(&'a [u8]),
}

/// A borrowed image: samples, size and row stride.
#[derive(Debug, Clone, Copy)]
pub struct Image<'a> {
    samples: Samples<'a>,
    width: u32,
    height: u32,
    stride: usize,
}

impl<'a> Image<'a> {
    /// An 8-bit grey image, rows packed (`stride = width`).
    pub fn grey8(pixels: &'a [u8], width: u32, height: u32) -> Self {
        Self {
            samples: Samples::Grey8(pixels),
            width,
            height,
            stride: width as usize,
        }
    }

    /// A 16-bit grey image, rows packed, scaled to 8 bits by a right `shift` (for a camera
    /// of `bits` significant bits, `bits − 8`).
    pub fn grey16(samples: &'a [u16], width: u32, height: u32, shift: u8) -> Self {
        Self {
            samples: Samples::Grey16 { samples, shift },
            width,
            height,
            stride: width as usize,
        }
    }

    /// An 8-bit RGB image, samples interleaved `R G B`, rows packed (`stride = 3 · width`).
    pub fn rgb8(pixels: &'a [u8], width: u32, height: u32) -> Self {
        Self {
            samples: Samples::Rgb8(pixels),
            width,
            height,
            stride: 3 * width as usize,
        }
    }

    /// The same image with rows `stride` samples apart (a window of a larger buffer: start
    /// the slice at the window's first sample).
    pub fn with_stride(self, stride: usize) -> Self {
        Self { stride, ..self }
    }

    /// Width, px.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height, px.
    pub fn height(&self) -> u32 {
        self.height
    }

    fn channels(&self) -> usize {
        match self.samples {
            Samples::Grey8(_) | Samples::Grey16 { .. } => 1,
            Samples::Rgb8(_) => 3,
        }
    }

    fn len(&self) -> usize {
        match self.samples {
            Samples::Grey8(p) | Samples::Rgb8(p) => p.len(),
            Samples::Grey16 { samples, .. } => samples.len(),
        }
    }

    fn check(&self) -> Result<(), Error> {
        if !(1..=MAX_SIDE).contains(&self.width) || !(1..=MAX_SIDE).contains(&self.height) {
            return Err(Error::Size {
                width: self.width,
                height: self.height,
            });
        }
        let row_len = self.width as usize * self.channels();
        if self.stride < row_len {
            return Err(Error::Stride {
                stride: self.stride,
                row_len,
            });
        }
        // A stride so large that the product overflows needs more samples than any slice holds.
        let needed = self
            .stride
            .checked_mul(self.height as usize - 1)
            .and_then(|rows| rows.checked_add(row_len))
            .unwrap_or(usize::MAX);
        if self.len() < needed {
            return Err(Error::Buffer {
                len: self.len(),
                needed,
                stride: self.stride,
                row_len,
                height: self.height,
            });
        }
        if let Samples::Grey16 { shift, .. } = self.samples {
            if shift >= 16 {
                return Err(Error::Shift { shift });
            }
        }
        Ok(())
    }
}

/// How the chroma of a colour image is sampled (grey images have none).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Subsampling {
    /// Cb and Cr at full resolution.
    Full444,
    /// Cb and Cr at half resolution both ways, a quarter of the chroma blocks.
    Half420,
}

impl Subsampling {
    /// 4:4:4 from quality 90 (where chroma detail is worth its bytes), 4:2:0 below.
    pub fn for_quality(quality: u8) -> Self {
        if quality >= 90 {
            Self::Full444
        } else {
            Self::Half420
        }
    }
}

/// How to encode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Options {
    /// 1..=100.
    pub quality: u8,
    /// Chroma sampling of a colour image.
    pub subsampling: Subsampling,
    /// MCUs between restart markers (DRI, RSTn; T.81 B.2.4.4); 0 for none.
    pub restart_interval: u16,
}

impl Options {
    /// `quality`, the subsampling [`Subsampling::for_quality`] chooses, no restart markers.
    pub fn new(quality: u8) -> Self {
        Self {
            quality,
            subsampling: Subsampling::for_quality(quality),
            restart_interval: 0,
        }
    }
}

/// One component of the frame: its sampling factors and tables.
#[derive(Debug, Clone, Copy)]
struct Component {
    /// Blocks of this component across and down an MCU (H and V of T.81 A.1.1).
    blocks_across: usize,
    blocks_down: usize,
    /// Its quantisation and Huffman tables.
    class: TableClass,
}

/// A component's transformed strip: quantised blocks in batches of eight and their nonzero
/// masks, `batches_per_row` batches a block row.
#[derive(Debug, Default)]
struct Coefficients {
    batches: Vec<QuantBatch>,
    masks: Vec<[u64; LANES]>,
    batches_per_row: usize,
}

impl Coefficients {
    fn masks_of(&self, batch: usize) -> &[u64; LANES] {
        &self.masks[batch]
    }
}

/// Quantisers of the last quality seen, kept so an unchanged quality costs nothing.
#[derive(Debug)]
struct Quantisers {
    quality: u8,
    luma: Quantiser,
    chroma: Quantiser,
}

impl Quantisers {
    fn new(quality: u8) -> Self {
        Self {
            quality,
            luma: Quantiser::new(&tables::quant_table(TableClass::Luma, quality)),
            chroma: Quantiser::new(&tables::quant_table(TableClass::Chroma, quality)),
        }
    }
}

/// A JPEG encoder: the Huffman tables, the quantisers of the last quality, and the scratch
/// strips of the last image size, reused from frame to frame.
#[derive(Debug)]
pub struct Encoder {
    luma_dc: Box<CodeTable>,
    luma_ac: Box<CodeTable>,
    chroma_dc: Box<CodeTable>,
    chroma_ac: Box<CodeTable>,
    values: entropy::ValueTable,
    quantisers: Quantisers,
    planes: [Plane; 3],
    coefficients: [Coefficients; 3],
    /// One row of MCUs' entropy-coded bytes before they go to the caller's `Vec`.
    scan: Vec<u8>,
    /// R, G and B rows of the colour conversion.
    rgb_rows: RgbRows,
    /// Whether the colour conversion runs its AVX2 build (`simd`).
    avx2: bool,
}

impl Default for Encoder {
    fn default() -> Self {
        Self::new()
    }
}

/// Rounds `n` up to a multiple of `to`.
fn round_up(n: usize, to: usize) -> usize {
    n.div_ceil(to) * to
}

/// Samples across a batch of eight blocks.
const BATCH_WIDTH: usize = 8 * LANES;

impl Encoder {
    /// An encoder with no scratch memory yet (the first frame allocates it).
    pub fn new() -> Self {
        Self {
            luma_dc: Box::new(tables::code_table(&tables::LUMA_DC)),
            luma_ac: Box::new(tables::code_table(&tables::LUMA_AC)),
            chroma_dc: Box::new(tables::code_table(&tables::CHROMA_DC)),
            chroma_ac: Box::new(tables::code_table(&tables::CHROMA_AC)),
            values: entropy::ValueTable::default(),
            quantisers: Quantisers::new(75),
            planes: Default::default(),
            coefficients: Default::default(),
            scan: Vec::new(),
            rgb_rows: RgbRows::default(),
            avx2: simd::avx2_available(),
        }
    }

    /// Appends `image` as a JPEG of `quality` (1..=100) to `out`, with the subsampling of
    /// [`Subsampling::for_quality`] and no restart markers. Clear `out` first to reuse it.
    pub fn encode(&mut self, image: &Image<'_>, quality: u8, out: &mut Vec<u8>) -> Result<(), Error> {
        self.encode_with(image, &Options::new(quality), out)
    }

    /// Appends `image` as a JPEG to `out` as `options` say.
    pub fn encode_with(
        &mut self,
        image: &Image<'_>,
        options: &Options,
        out: &mut Vec<u8>,
    ) -> Result<(), Error> {
        image.check()?;
        if !(1..=100).contains(&options.quality) {
            return Err(Error::Quality {
                quality: options.quality,
            });
        }
        if self.quantisers.quality != options.quality {
            self.quantisers = Quantisers::new(options.quality);
        }
        let luma = Component {
            blocks_across: 1,
            blocks_down: 1,
            class: TableClass::Luma,
        };
        let chroma = Component {
            class: TableClass::Chroma,
            ..luma
        };
        let (components, subsampled): (&[Component], bool) = match (image.samples, options.subsampling) {
            (Samples::Grey8(_) | Samples::Grey16 { .. }, _) => (&[luma], false),
            (Samples::Rgb8(_), Subsampling::Full444) => (&[luma, chroma, chroma], false),
            (Samples::Rgb8(_), Subsampling::Half420) => (
                &[
                    Component {
                        blocks_across: 2,
                        blocks_down: 2,
                        ..luma
                    },
                    chroma,
                    chroma,
                ],
                true,
            ),
        };
        let (width, height) = (image.width as usize, image.height as usize);
        let mcu_side = if subsampled { 16 } else { 8 };
        let (mcus_across, mcus_down) = (width.div_ceil(mcu_side), height.div_ceil(mcu_side));

        markers::write_headers(
            out,
            &markers::Headers {
                width: image.width as u16,
                height: image.height as u16,
                quality: options.quality,
                components,
                restart_interval: options.restart_interval,
            },
        );

        for (index, component) in components.iter().enumerate() {
            let plane_width = round_up(mcus_across * component.blocks_across * 8, BATCH_WIDTH);
            self.planes[index].reshape(plane_width, component.blocks_down * 8);
            let coefficients = &mut self.coefficients[index];
            coefficients.batches_per_row = plane_width / BATCH_WIDTH;
            let batches = coefficients.batches_per_row * component.blocks_down;
            if coefficients.batches.len() < batches {
                coefficients.batches.resize(batches, [[0; LANES]; BLOCK_LEN]);
                coefficients.masks.resize(batches, [0; LANES]);
            }
        }

        let mut pending = PendingBits::default();
        let mut coders = [
            BlockCoder::new(&self.luma_dc, &self.luma_ac, &self.values),
            BlockCoder::new(&self.chroma_dc, &self.chroma_ac, &self.values),
            BlockCoder::new(&self.chroma_dc, &self.chroma_ac, &self.values),
        ];
        let mut restarts = Restarts {
            interval: usize::from(options.restart_interval),
            total_mcus: mcus_across * mcus_down,
            mcus_coded: 0,
            next_marker: 0,
        };
        for mcu_row in 0..mcus_down {
            fill_strips(
                image,
                mcu_row * mcu_side,
                subsampled,
                self.avx2,
                &mut self.rgb_rows,
                &mut self.planes,
            );
            for (index, component) in components.iter().enumerate() {
                let quantiser = match component.class {
                    TableClass::Luma => &self.quantisers.luma,
                    TableClass::Chroma => &self.quantisers.chroma,
                };
                transform_strip(&self.planes[index], quantiser, &mut self.coefficients[index]);
            }
            let blocks: usize = components.iter().map(|c| c.blocks_across * c.blocks_down).sum();
            // Every block at its largest, and at every MCU a flush (at most 4 bytes, each
            // stuffed) and a marker; the same again for the end.
            let most = (mcus_across + 1) * (blocks * entropy::MAX_BLOCK_BYTES + 10);
            if self.scan.len() < most {
                self.scan.resize(most, 0);
            }
            let mut writer = BitWriter::new(&mut self.scan, pending);
            code_mcu_row(
                components,
                &self.coefficients,
                mcus_across,
                &mut coders,
                &mut restarts,
                &mut writer,
            );
            if mcu_row + 1 == mcus_down {
                writer.flush();
                writer.marker(markers::EOI);
            }
            let len = writer.len;
            pending = writer.pending();
            out.extend_from_slice(&self.scan[..len]);
        }
        Ok(())
    }
}

/// Where the scan is in its restart intervals.
#[derive(Debug)]
struct Restarts {
    /// MCUs an interval, 0 for no restarts.
    interval: usize,
    total_mcus: usize,
    mcus_coded: usize,
    /// `m` of the next RSTm.
    next_marker: u8,
}

impl Restarts {
    /// MCUs until the current interval ends (all of them without restarts).
    fn mcus_left(&self) -> usize {
        if self.interval == 0 {
            usize::MAX
        } else {
            self.interval - self.mcus_coded % self.interval
        }
    }

    /// Counts `mcus` more coded (never past an interval's end), and writes a restart marker
    /// when an interval ends before the last MCU: byte-aligned, and every predictor starts
    /// over (T.81 F.1.2.1, B.2.1).
    fn coded(&mut self, mcus: usize, writer: &mut BitWriter<'_>, coders: &mut [BlockCoder<'_>]) {
        self.mcus_coded += mcus;
        if self.interval > 0
            && self.mcus_coded.is_multiple_of(self.interval)
            && self.mcus_coded < self.total_mcus
        {
            writer.flush();
            writer.marker(markers::RST0 + self.next_marker);
            self.next_marker = (self.next_marker + 1) % 8;
            for coder in coders {
                coder.predictor = 0;
            }
        }
    }
}

/// Huffman codes one row of MCUs from the components' transformed strips: in each MCU, each
/// component's blocks left to right, top to bottom (T.81 A.2.3), then a restart marker when
/// an interval ends.
#[inline(never)]
fn code_mcu_row(
    components: &[Component],
    coefficients: &[Coefficients; 3],
    mcus_across: usize,
    coders: &mut [BlockCoder<'_>; 3],
    restarts: &mut Restarts,
    writer: &mut BitWriter<'_>,
) {
    if let ([only], [coefficients, ..], [coder, ..]) = (components, coefficients, &mut *coders) {
        if only.blocks_across == 1 && only.blocks_down == 1 {
            // One block an MCU (grey): up to a batch of blocks a call, never past the end of a
            // restart interval.
            let mut column = 0;
            while column < mcus_across {
                let batch = column / LANES;
                let end = ((batch + 1) * LANES)
                    .min(mcus_across)
                    .min(column.saturating_add(restarts.mcus_left()));
                let masks = coefficients.masks_of(batch);
                coder.code(
                    writer,
                    &coefficients.batches[batch],
                    masks,
                    column % LANES..(end - 1) % LANES + 1,
                );
                restarts.coded(end - column, writer, std::slice::from_mut(coder));
                column = end;
            }
            return;
        }
    }
    // Where each block of an MCU comes from, in coding order (T.81 A.2.3): each component's
    // blocks left to right, top to bottom.
    let mut slots = [BlockSlot::default(); MAX_BLOCKS_IN_MCU];
    let mut count = 0;
    for (index, component) in components.iter().enumerate() {
        for block_row in 0..component.blocks_down {
            for offset in 0..component.blocks_across {
                slots[count] = BlockSlot {
                    component: index,
                    block_row,
                    offset,
                    blocks_across: component.blocks_across,
                };
                count += 1;
            }
        }
    }
    for mcu_column in 0..mcus_across {
        code_mcu(&slots[..count], coefficients, mcu_column, coders, writer);
        restarts.coded(1, writer, coders);
    }
}

/// The most blocks an MCU has here: four of Y and one each of Cb and Cr (4:2:0).
const MAX_BLOCKS_IN_MCU: usize = 6;

/// One block of an MCU: its component, block row in the strip, and place among the
/// component's blocks across the MCU.
#[derive(Debug, Clone, Copy, Default)]
struct BlockSlot {
    component: usize,
    block_row: usize,
    offset: usize,
    blocks_across: usize,
}

/// Codes the blocks of MCU `mcu_column` with a local copy of the writer (kept in registers).
/// One call an MCU measured 2 % faster than one a component.
#[inline(never)]
fn code_mcu(
    slots: &[BlockSlot],
    coefficients: &[Coefficients; 3],
    mcu_column: usize,
    coders: &mut [BlockCoder<'_>; 3],
    shared: &mut BitWriter<'_>,
) {
    let mut writer = shared.reborrow();
    for slot in slots {
        let strip = &coefficients[slot.component];
        let column = mcu_column * slot.blocks_across + slot.offset;
        let batch = slot.block_row * strip.batches_per_row + column / LANES;
        let lane = column % LANES;
        coders[slot.component].code_block(&mut writer, &strip.batches[batch], strip.masks[batch][lane], lane);
    }
    let position = writer.position();
    shared.set_position(position);
}

/// Converts image rows `y0..` into the component strips.
fn fill_strips(
    image: &Image<'_>,
    y0: usize,
    subsampled: bool,
    avx2: bool,
    rgb_rows: &mut RgbRows,
    planes: &mut [Plane; 3],
) {
    let row_len = image.width as usize * image.channels();
    let height = image.height as usize;
    let [y_plane, cb_plane, cr_plane] = planes;
    match image.samples {
        Samples::Grey8(samples) => {
            let rows = Rows {
                samples,
                stride: image.stride,
                row_len,
                height,
            };
            planes::grey8_strip(&rows, y0, y_plane);
        }
        Samples::Grey16 { samples, shift } => {
            let rows = Rows {
                samples,
                stride: image.stride,
                row_len,
                height,
            };
            planes::grey16_strip(&rows, u32::from(shift), y0, y_plane);
        }
        Samples::Rgb8(samples) => {
            let rows = Rows {
                samples,
                stride: image.stride,
                row_len,
                height,
            };
            simd::rgb_strip(
                avx2,
                &rows,
                y0,
                subsampled,
                rgb_rows,
                [y_plane, cb_plane, cr_plane],
            );
        }
    }
}

/// Transforms and quantises every block of `plane`, eight at a time: gather, DCT, quantise
/// and mark the nonzero coefficients. Each step is a function of its own, not inlined: all
/// four inlined into this loop measured 8 % slower (register pressure).
#[inline(never)]
fn transform_strip(plane: &Plane, quantiser: &Quantiser, out: &mut Coefficients) {
    let mut batch: Batch = [[[0.0; LANES]; 8]; 8];
    let mut nonzero: NonzeroBatch = [[0; LANES]; BLOCK_LEN];
    for block_row in 0..plane.rows / 8 {
        for batch_column in 0..out.batches_per_row {
            gather(plane, block_row, batch_column, &mut batch);
            dct::forward_dct(&mut batch);
            let index = block_row * out.batches_per_row + batch_column;
            quantiser.quantise(&batch, &mut out.batches[index], &mut nonzero);
            out.masks[index] = entropy::nonzero_masks(&nonzero);
        }
    }
}

/// The eight blocks of batch `batch_column` in block row `block_row` of `plane`, as floats in
/// the batch layout (`[row][column][lane]`): a transposition of each row's 8 x 8 samples
/// (with SSE2 on x86-64, `simd::gather_row`).
#[inline(never)]
fn gather(plane: &Plane, block_row: usize, batch_column: usize, batch: &mut Batch) {
    let x0 = batch_column * BATCH_WIDTH;
    for (row, batch_row) in batch.iter_mut().enumerate() {
        let Ok(samples) =
            <&[u8; BATCH_WIDTH]>::try_from(&plane.row(block_row * 8 + row)[x0..x0 + BATCH_WIDTH])
        else {
            unreachable!("a batch is 64 samples wide")
        };
        simd::gather_row(samples, batch_row);
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// A textured test image: `channels` samples a pixel.
    fn pattern(width: usize, height: usize, channels: usize) -> Vec<u8> {
        (0..width * height * channels)
            .map(|i| {
                let (x, y, c) = ((i / channels) % width, i / channels / width, i % channels);
                (128.0 + 90.0 * ((x as f64 / 9.0 + c as f64).sin() * (y as f64 / 7.0).cos())) as u8
            })
            .collect()
    }

    #[test]
    fn the_avx2_and_baseline_colour_conversions_give_the_same_bytes() {
        if !simd::avx2_available() {
            println!("no AVX2 on this CPU: only the baseline build can run");
            return;
        }
        // Odd sizes, so the repeated last column and row go through both builds too.
        let (width, height) = (1281, 67);
        let rgb = pattern(width, height, 3);
        let image = Image::rgb8(&rgb, width as u32, height as u32);
        for quality in [80, 95] {
            let mut outputs = Vec::new();
            for avx2 in [true, false] {
                let mut encoder = Encoder::new();
                encoder.avx2 = avx2;
                let mut out = Vec::new();
                encoder.encode(&image, quality, &mut out).unwrap();
                outputs.push(out);
            }
            assert_eq!(outputs[0], outputs[1], "q{quality}");
        }
    }
}
