//! Huffman coding of quantised blocks (T.81 F.1.2) into a byte-stuffed bit stream (F.1.2.3).

use std::ops::Range;

use crate::dct::{NonzeroBatch, QuantBatch, LANES};
use crate::tables::CodeTable;

/// Which coefficients of each block of a batch are nonzero: bit `k` of `masks[lane]` is set
/// when zigzag coefficient `k` of block `lane` is.
///
/// Eight coefficients at a time: their 0/1 marks, one byte a lane, read as `u64`s and shifted
/// by the coefficient's place in the group, OR into one byte a lane; the eight groups' words
/// are then transposed bytewise into one `u64` a lane.
#[inline(always)]
pub fn nonzero_masks(nonzero: &NonzeroBatch) -> [u64; LANES] {
    let mut groups = [0u64; 8];
    for (bits, marks) in groups.iter_mut().zip(nonzero.chunks_exact(8)) {
        for (place, lanes) in marks.iter().enumerate() {
            *bits |= u64::from_le_bytes(*lanes) << place;
        }
    }
    transpose_bytes(groups)
}

/// The 8x8 byte matrix `rows` (byte `c` of `rows[r]`) transposed: swap the off-diagonal 4x4
/// blocks, then the 2x2 blocks within each, then single bytes.
#[inline(always)]
fn transpose_bytes(mut rows: [u64; 8]) -> [u64; 8] {
    for (span, mask) in [
        (4usize, 0x0000_0000_FFFF_FFFFu64),
        (2, 0x0000_FFFF_0000_FFFF),
        (1, 0x00FF_00FF_00FF_00FF),
    ] {
        let shift = 8 * span as u32;
        for r in 0..8 {
            if r & span == 0 {
                let t = ((rows[r] >> shift) ^ rows[r + span]) & mask;
                rows[r] ^= t << shift;
                rows[r + span] ^= t;
            }
        }
    }
    rows
}

/// The size category of `value` (T.81 Table F.1 / F.2): its magnitude's bit length.
#[inline(always)]
fn category(value: i32) -> u32 {
    u32::BITS - value.unsigned_abs().leading_zeros()
}

/// The `size` additional bits of `value` (F.1.2.1.1): its low bits when positive, those of
/// `value − 1` when negative.
#[inline(always)]
fn extra_bits(value: i32, size: u32) -> u32 {
    ((value + (value >> 31)) as u32) & ((1u32 << size) - 1)
}

/// Bits not yet written: the state a [`BitWriter`] carries from one row of MCUs to the next.
#[derive(Debug, Clone, Copy, Default)]
pub struct PendingBits {
    /// The newest bits lowest; only the low `count` are meaningful.
    accumulator: u64,
    count: u32,
}

/// The most bytes one block can take: a DC code with its bits (at most 11 + 11) and 63 AC
/// codes with theirs (16 + 10 each) are 1660 bits, 208 bytes, twice that if every byte were
/// 0xFF and stuffed.
pub const MAX_BLOCK_BYTES: usize = 2 * 208;

/// Appends bits to a byte slice, four bytes at a time, stuffing a zero after every 0xFF
/// (F.1.2.3). The slice is scratch sized by the caller for the blocks it will code
/// ([`MAX_BLOCK_BYTES`] each), so a full slice is a bug, not an input error: indexing past it
/// panics.
///
/// Writing to a slice rather than a `Vec` keeps capacity checks and reallocation calls out of
/// the coding loop, so its state stays in registers.
#[derive(Debug)]
pub struct BitWriter<'a> {
    bytes: &'a mut [u8],
    /// Bytes written.
    pub len: usize,
    pending: PendingBits,
}

impl<'a> BitWriter<'a> {
    /// A writer at the start of `bytes`, with the bits left `pending` from before.
    pub fn new(bytes: &'a mut [u8], pending: PendingBits) -> Self {
        Self {
            bytes,
            len: 0,
            pending,
        }
    }

    /// The bits not yet written, for the next writer.
    pub fn pending(&self) -> PendingBits {
        self.pending
    }

    /// A second writer over the same bytes, from the same position, as a separate value: a
    /// coding loop's local copy, which the compiler can keep in registers. Hand its
    /// [`BitWriter::position`] back with [`BitWriter::set_position`] when it is done.
    pub fn reborrow(&mut self) -> BitWriter<'_> {
        BitWriter {
            bytes: self.bytes,
            len: self.len,
            pending: self.pending,
        }
    }

    /// Bytes written and bits pending.
    pub fn position(&self) -> (usize, PendingBits) {
        (self.len, self.pending)
    }

    /// Moves on to where a [`BitWriter::reborrow`] of this writer stopped.
    pub fn set_position(&mut self, (len, pending): (usize, PendingBits)) {
        self.len = len;
        self.pending = pending;
    }

    /// Appends the low `len` (≤ 32) bits of `bits`.
    #[inline(always)]
    pub fn put(&mut self, bits: u32, len: u32) {
        // count < 32 before, len ≤ 32 (≤ 26 from the block coder): at most 63 bits held.
        let pending = &mut self.pending;
        pending.accumulator = (pending.accumulator << len) | u64::from(bits);
        pending.count += len;
        if pending.count >= 32 {
            pending.count -= 32;
            let word = (pending.accumulator >> pending.count) as u32;
            self.emit_word(word);
        }
    }

    /// Four bytes, with a zero after any 0xFF among them.
    #[inline(always)]
    fn emit_word(&mut self, word: u32) {
        let at = self.len;
        self.bytes[at..at + 4].copy_from_slice(&word.to_be_bytes());
        self.len += 4;
        // A byte of `word` is 0xFF exactly when that byte of `!word` is zero (the classic
        // has-zero-byte test); then write the word again, a byte at a time. (Computing the
        // word and storing it unconditionally, to spare the branch on a complete word, measured
        // 4 % slower.)
        let inverted = !word;
        if inverted.wrapping_sub(0x0101_0101) & !inverted & 0x8080_8080 != 0 {
            self.len = at;
            for byte in word.to_be_bytes() {
                self.push_stuffed(byte);
            }
        }
    }

    #[inline(always)]
    fn push_stuffed(&mut self, byte: u8) {
        self.bytes[self.len] = byte;
        self.len += 1;
        if byte == 0xFF {
            self.bytes[self.len] = 0;
            self.len += 1;
        }
    }

    /// Pads the last byte with one bits (F.1.2.3) and writes out everything pending, so a
    /// marker can follow.
    pub fn flush(&mut self) {
        let fill = (8 - self.pending.count % 8) % 8;
        self.put((1 << fill) - 1, fill);
        while self.pending.count >= 8 {
            self.pending.count -= 8;
            let byte = (self.pending.accumulator >> self.pending.count) as u8;
            self.push_stuffed(byte);
        }
    }

    /// A marker (two bytes, not stuffed); [`BitWriter::flush`] first.
    pub fn marker(&mut self, code: u8) {
        self.bytes[self.len..self.len + 2].copy_from_slice(&[0xFF, code]);
        self.len += 2;
    }
}

/// The size category and additional bits of every value a baseline block can hold, DC
/// differences included (−2047..=2047; an AC coefficient of 8-bit samples stays within ±1023,
/// a DC difference within ±2040): one load instead of an absolute value, a bit scan and a
/// mask per coefficient, which measured 7 % faster on a whole frame.
#[derive(Debug)]
pub struct ValueTable {
    /// `extra << 8 | size` for value `i − 2048`.
    entries: Box<[u32; 4096]>,
}

impl Default for ValueTable {
    fn default() -> Self {
        let mut entries = Box::new([0u32; 4096]);
        for (i, entry) in entries.iter_mut().enumerate() {
            let value = i as i32 - 2048;
            let size = category(value);
            *entry = (extra_bits(value, size) << 8) | size;
        }
        Self { entries }
    }
}

/// `(size, extra bits)` of `value` from a [`ValueTable`]'s entries; out of range only through
/// a bug in the transform, a panic on the index.
#[inline(always)]
fn size_and_bits(entries: &[u32; 4096], value: i32) -> (u32, u32) {
    let entry = entries[(value + 2048) as usize];
    (entry & 0xFF, entry >> 8)
}

/// One component's entropy coder: its Huffman tables and DC predictor (F.1.2.1).
#[derive(Debug)]
pub struct BlockCoder<'t> {
    dc: &'t CodeTable,
    ac: &'t CodeTable,
    /// The entries of a [`ValueTable`], borrowed past its box: one load fewer a coefficient.
    values: &'t [u32; 4096],
    /// The previous block's quantised DC, 0 at the start of the scan and of each restart
    /// interval.
    pub predictor: i32,
}

/// Run/size symbol of a run of 16 zeros (ZRL).
const ZERO_RUN_16: usize = 0xF0;
/// End of block.
const END_OF_BLOCK: usize = 0x00;

impl<'t> BlockCoder<'t> {
    /// A coder with the DC and AC tables of one component.
    pub fn new(dc: &'t CodeTable, ac: &'t CodeTable, values: &'t ValueTable) -> Self {
        Self {
            dc,
            ac,
            values: &values.entries,
            predictor: 0,
        }
    }

    /// Codes block `lane` of `batch`, whose nonzero coefficients are `mask` (zigzag bits):
    /// the DC difference (F.1.2.1), then each nonzero AC coefficient with the run of zeros
    /// before it, runs over 15 as ZRLs, and an EOB unless coefficient 63 is nonzero (F.1.2.2).
    ///
    /// Always inlined into a short loop with its own copy of the writer ([`BlockCoder::code`],
    /// or the encoder's MCU loop): inside the loops over MCUs and components the writer's
    /// state would not stay in registers.
    #[inline(always)]
    pub fn code_block(&mut self, writer: &mut BitWriter<'_>, batch: &QuantBatch, mask: u64, lane: usize) {
        let dc = i32::from(batch[0][lane]);
        let difference = dc - self.predictor;
        self.predictor = dc;
        let (size, extra) = size_and_bits(self.values, difference);
        let code = self.dc[size as usize];
        writer.put((code.code << size) | extra, code.len + size);

        let mut remaining = mask & !1;
        let mut previous = 0u32;
        while remaining != 0 {
            let k = remaining.trailing_zeros();
            remaining &= remaining - 1;
            let mut run = k - previous - 1;
            previous = k;
            while run >= 16 {
                let zrl = self.ac[ZERO_RUN_16];
                writer.put(zrl.code, zrl.len);
                run -= 16;
            }
            let (size, extra) = size_and_bits(self.values, i32::from(batch[k as usize][lane]));
            let code = self.ac[((run << 4) | size) as usize];
            writer.put((code.code << size) | extra, code.len + size);
        }
        if previous != 63 {
            let eob = self.ac[END_OF_BLOCK];
            writer.put(eob.code, eob.len);
        }
    }

    /// Codes blocks `lanes` of `batch` in order, whose nonzero coefficients are `masks` (one
    /// a lane), with a local copy of the writer: a grey row codes eight blocks a call.
    #[inline(never)]
    pub fn code(
        &mut self,
        shared: &mut BitWriter<'_>,
        batch: &QuantBatch,
        masks: &[u64; LANES],
        lanes: Range<usize>,
    ) {
        let mut writer = shared.reborrow();
        for lane in lanes {
            self.code_block(&mut writer, batch, masks[lane], lane);
        }
        let position = writer.position();
        shared.set_position(position);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tables::{code_table, LUMA_AC, LUMA_DC};

    #[test]
    fn categories_and_extra_bits_follow_table_f1() {
        assert_eq!(category(0), 0);
        assert_eq!(category(1), 1);
        assert_eq!(category(-1), 1);
        assert_eq!(category(-3), 2);
        assert_eq!(category(1023), 10);
        assert_eq!(category(-2047), 11);
        // −1 → 0, 1 → 1; −3 → 00, −2 → 01, 2 → 10, 3 → 11.
        assert_eq!(extra_bits(-1, 1), 0);
        assert_eq!(extra_bits(1, 1), 1);
        assert_eq!(extra_bits(-3, 2), 0b00);
        assert_eq!(extra_bits(-2, 2), 0b01);
        assert_eq!(extra_bits(2, 2), 0b10);
        assert_eq!(extra_bits(3, 2), 0b11);
    }

    #[test]
    fn ff_bytes_are_stuffed_and_the_last_byte_is_padded_with_ones() {
        let mut bytes = [0u8; 16];
        let mut writer = BitWriter::new(&mut bytes, PendingBits::default());
        writer.put(0xFF, 8);
        writer.put(0x12, 8);
        writer.put(0xFFFF, 16);
        writer.put(0b101, 3);
        writer.flush();
        let len = writer.len;
        let out = &bytes[..len];
        assert_eq!(out, [0xFF, 0x00, 0x12, 0xFF, 0x00, 0xFF, 0x00, 0b1011_1111]);
    }

    #[test]
    fn masks_mark_the_nonzero_coefficients_of_each_lane() {
        let mut nonzero = [[0u8; LANES]; 64];
        let marked = [
            (0usize, 0usize),
            (2, 0),
            (63, 3),
            (1, 7),
            (9, 7),
            (40, 7),
            (17, 5),
        ];
        for &(k, lane) in &marked {
            nonzero[k][lane] = 1;
        }
        let masks = nonzero_masks(&nonzero);
        for (lane, &mask) in masks.iter().enumerate() {
            let expected = marked
                .iter()
                .filter(|m| m.1 == lane)
                .fold(0u64, |m, &(k, _)| m | 1 << k);
            assert_eq!(mask, expected, "lane {lane}");
        }
    }

    #[test]
    fn bytes_transpose() {
        let rows: [u64; 8] =
            std::array::from_fn(|r| u64::from_le_bytes(std::array::from_fn(|c| (r * 8 + c) as u8)));
        let columns = transpose_bytes(rows);
        for (c, column) in columns.iter().enumerate() {
            assert_eq!(column.to_le_bytes(), std::array::from_fn(|r| (r * 8 + c) as u8));
        }
    }

    #[test]
    fn a_block_codes_as_its_dc_difference_runs_and_eob() {
        let (dc, ac, values) = (code_table(&LUMA_DC), code_table(&LUMA_AC), ValueTable::default());
        let mut batch = [[0i16; LANES]; 64];
        batch[0][2] = 3; // DC 3: category 2 (011), bits 11
        batch[20][2] = -1; // run 19 after DC: ZRL then 3/1, bit 0
        let mut masks = [0; LANES];
        masks[2] = (1 << 20) | 1;
        let mut bytes = [0u8; MAX_BLOCK_BYTES + 8];
        let mut writer = BitWriter::new(&mut bytes, PendingBits::default());
        let mut coder = BlockCoder::new(&dc, &ac, &values);
        coder.code(&mut writer, &batch, &masks, 2..3);
        writer.flush();
        let len = writer.len;
        let out = &bytes[..len];
        assert_eq!(coder.predictor, 3);
        let bits: String = out.iter().map(|b| format!("{b:08b}")).collect();
        let zrl = "11111111001";
        let run3_size1 = format!("{:0w$b}", ac[0x31].code, w = ac[0x31].len as usize);
        let expected = format!("01111{zrl}{run3_size1}01010");
        assert!(bits.starts_with(&expected), "{bits} vs {expected}");
        assert!(bits[expected.len()..].chars().all(|c| c == '1'), "padding");
    }
}
