//! The fixed tables of ITU T.81: the zigzag order (Figure A.6), the example quantisation tables
//! of Annex K.1 scaled by quality, and the typical Huffman tables of Annex K.3 turned into
//! encoder code tables by the procedures of Annex C.

/// Coefficients in a block.
pub const BLOCK_LEN: usize = 64;

/// `ZIGZAG[k]` is the natural (row-major, row = vertical frequency) index of the `k`-th
/// coefficient in the zigzag sequence of T.81 Figure A.6.
pub const ZIGZAG: [u8; BLOCK_LEN] = zigzag();

/// Walks the 15 anti-diagonals of the 8x8 block (row + column = `diagonal`): on odd
/// diagonals down and to the left, on even ones up and to the right (Figure A.6).
const fn zigzag() -> [u8; BLOCK_LEN] {
    let mut order = [0u8; BLOCK_LEN];
    let mut k = 0;
    let mut diagonal = 0;
    while diagonal < 15 {
        let first_row = if diagonal < 8 { 0 } else { diagonal - 7 };
        let last_row = if diagonal < 8 { diagonal } else { 7 };
        let mut step = 0;
        while step <= last_row - first_row {
            let row = if diagonal % 2 == 1 {
                first_row + step
            } else {
                last_row - step
            };
            let column = diagonal - row;
            order[k] = (row * 8 + column) as u8;
            k += 1;
            step += 1;
        }
        diagonal += 1;
    }
    order
}

/// T.81 Table K.1, luminance quantisation, natural order.
const LUMA_QUANT: [u16; BLOCK_LEN] = [
    16, 11, 10, 16, 24, 40, 51, 61, //
    12, 12, 14, 19, 26, 58, 60, 55, //
    14, 13, 16, 24, 40, 57, 69, 56, //
    14, 17, 22, 29, 51, 87, 80, 62, //
    18, 22, 37, 56, 68, 109, 103, 77, //
    24, 35, 55, 64, 81, 104, 113, 92, //
    49, 64, 78, 87, 103, 121, 120, 101, //
    72, 92, 95, 98, 112, 100, 103, 99,
];

/// T.81 Table K.2, chrominance quantisation, natural order.
const CHROMA_QUANT: [u16; BLOCK_LEN] = [
    17, 18, 24, 47, 99, 99, 99, 99, //
    18, 21, 26, 66, 99, 99, 99, 99, //
    24, 26, 56, 99, 99, 99, 99, 99, //
    47, 66, 99, 99, 99, 99, 99, 99, //
    99, 99, 99, 99, 99, 99, 99, 99, //
    99, 99, 99, 99, 99, 99, 99, 99, //
    99, 99, 99, 99, 99, 99, 99, 99, //
    99, 99, 99, 99, 99, 99, 99, 99,
];

/// Which of the two table sets (Annex K's luminance or chrominance) a component uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TableClass {
    /// Y or the only grey component: Tables K.1, K.3, K.5.
    Luma,
    /// Cb and Cr: Tables K.2, K.4, K.6.
    Chroma,
}

/// The quantisation table of `class` at `quality` (1..=100), natural order.
///
/// The IJG scaling of the Annex K tables: a percentage `5000 / quality` below 50 and
/// `200 - 2 quality` from 50 (so 50 gives the tables as printed, 100 all ones), each entry
/// rounded and clamped to 1..=255, the range of an 8-bit table (B.2.4.1, `Pq = 0`).
pub fn quant_table(class: TableClass, quality: u8) -> [u16; BLOCK_LEN] {
    let quality = u32::from(quality.clamp(1, 100));
    let percent = if quality < 50 {
        5000 / quality
    } else {
        200 - 2 * quality
    };
    let base = match class {
        TableClass::Luma => &LUMA_QUANT,
        TableClass::Chroma => &CHROMA_QUANT,
    };
    base.map(|q| ((u32::from(q) * percent + 50) / 100).clamp(1, 255) as u16)
}

/// A Huffman table as a DHT segment carries it (B.2.4.2): how many codes of each length
/// 1..=16 (`BITS`), then the symbols in order of code length (`HUFFVAL`).
#[derive(Debug)]
pub struct HuffmanSpec {
    /// Number of codes of length 1..=16.
    pub bits: [u8; 16],
    /// The symbols, shortest codes first.
    pub values: &'static [u8],
}

/// T.81 Table K.3 as specified in K.3.3.1: luminance DC differences.
pub const LUMA_DC: HuffmanSpec = HuffmanSpec {
    bits: [0, 1, 5, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0],
    values: &[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11],
};

/// T.81 Table K.4 as specified in K.3.3.1: chrominance DC differences.
pub const CHROMA_DC: HuffmanSpec = HuffmanSpec {
    bits: [0, 3, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0],
    values: &[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11],
};

/// T.81 Table K.5 as specified in K.3.3.2: luminance AC run/size symbols.
pub const LUMA_AC: HuffmanSpec = HuffmanSpec {
    bits: [0, 2, 1, 3, 3, 2, 4, 3, 5, 5, 4, 4, 0, 0, 1, 0x7D],
    values: &[
        0x01, 0x02, 0x03, 0x00, 0x04, 0x11, 0x05, 0x12, 0x21, 0x31, 0x41, 0x06, 0x13, 0x51, 0x61,
        0x07, //
        0x22, 0x71, 0x14, 0x32, 0x81, 0x91, 0xA1, 0x08, 0x23, 0x42, 0xB1, 0xC1, 0x15, 0x52, 0xD1,
        0xF0, //
        0x24, 0x33, 0x62, 0x72, 0x82, 0x09, 0x0A, 0x16, 0x17, 0x18, 0x19, 0x1A, 0x25, 0x26, 0x27,
        0x28, //
        0x29, 0x2A, 0x34, 0x35, 0x36, 0x37, 0x38, 0x39, 0x3A, 0x43, 0x44, 0x45, 0x46, 0x47, 0x48,
        0x49, //
        0x4A, 0x53, 0x54, 0x55, 0x56, 0x57, 0x58, 0x59, 0x5A, 0x63, 0x64, 0x65, 0x66, 0x67, 0x68,
        0x69, //
        0x6A, 0x73, 0x74, 0x75, 0x76, 0x77, 0x78, 0x79, 0x7A, 0x83, 0x84, 0x85, 0x86, 0x87, 0x88,
        0x89, //
        0x8A, 0x92, 0x93, 0x94, 0x95, 0x96, 0x97, 0x98, 0x99, 0x9A, 0xA2, 0xA3, 0xA4, 0xA5, 0xA6,
        0xA7, //
        0xA8, 0xA9, 0xAA, 0xB2, 0xB3, 0xB4, 0xB5, 0xB6, 0xB7, 0xB8, 0xB9, 0xBA, 0xC2, 0xC3, 0xC4,
        0xC5, //
        0xC6, 0xC7, 0xC8, 0xC9, 0xCA, 0xD2, 0xD3, 0xD4, 0xD5, 0xD6, 0xD7, 0xD8, 0xD9, 0xDA, 0xE1,
        0xE2, //
        0xE3, 0xE4, 0xE5, 0xE6, 0xE7, 0xE8, 0xE9, 0xEA, 0xF1, 0xF2, 0xF3, 0xF4, 0xF5, 0xF6, 0xF7,
        0xF8, //
        0xF9, 0xFA,
    ],
};

/// T.81 Table K.6 as specified in K.3.3.2: chrominance AC run/size symbols.
pub const CHROMA_AC: HuffmanSpec = HuffmanSpec {
    bits: [0, 2, 1, 2, 4, 4, 3, 4, 7, 5, 4, 4, 0, 1, 2, 0x77],
    values: &[
        0x00, 0x01, 0x02, 0x03, 0x11, 0x04, 0x05, 0x21, 0x31, 0x06, 0x12, 0x41, 0x51, 0x07, 0x61,
        0x71, //
        0x13, 0x22, 0x32, 0x81, 0x08, 0x14, 0x42, 0x91, 0xA1, 0xB1, 0xC1, 0x09, 0x23, 0x33, 0x52,
        0xF0, //
        0x15, 0x62, 0x72, 0xD1, 0x0A, 0x16, 0x24, 0x34, 0xE1, 0x25, 0xF1, 0x17, 0x18, 0x19, 0x1A,
        0x26, //
        0x27, 0x28, 0x29, 0x2A, 0x35, 0x36, 0x37, 0x38, 0x39, 0x3A, 0x43, 0x44, 0x45, 0x46, 0x47,
        0x48, //
        0x49, 0x4A, 0x53, 0x54, 0x55, 0x56, 0x57, 0x58, 0x59, 0x5A, 0x63, 0x64, 0x65, 0x66, 0x67,
        0x68, //
        0x69, 0x6A, 0x73, 0x74, 0x75, 0x76, 0x77, 0x78, 0x79, 0x7A, 0x82, 0x83, 0x84, 0x85, 0x86,
        0x87, //
        0x88, 0x89, 0x8A, 0x92, 0x93, 0x94, 0x95, 0x96, 0x97, 0x98, 0x99, 0x9A, 0xA2, 0xA3, 0xA4,
        0xA5, //
        0xA6, 0xA7, 0xA8, 0xA9, 0xAA, 0xB2, 0xB3, 0xB4, 0xB5, 0xB6, 0xB7, 0xB8, 0xB9, 0xBA, 0xC2,
        0xC3, //
        0xC4, 0xC5, 0xC6, 0xC7, 0xC8, 0xC9, 0xCA, 0xD2, 0xD3, 0xD4, 0xD5, 0xD6, 0xD7, 0xD8, 0xD9,
        0xDA, //
        0xE2, 0xE3, 0xE4, 0xE5, 0xE6, 0xE7, 0xE8, 0xE9, 0xEA, 0xF2, 0xF3, 0xF4, 0xF5, 0xF6, 0xF7,
        0xF8, //
        0xF9, 0xFA,
    ],
};

/// One code of an encoder table: `len` bits of `code`, right-aligned (`len` 0: the symbol
/// has no code in this table).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Code {
    /// The code's bits, right-aligned.
    pub code: u32,
    /// Its length in bits, 1..=16 (0 for a symbol without a code).
    pub len: u32,
}

/// EHUFCO/EHUFSI of Annex C, indexed by symbol: for DC the size category, for AC `RRRRSSSS`.
pub type CodeTable = [Code; 256];

/// The encoder table of `spec` (T.81 C.2: Generate_size_table, Generate_code_table, then
/// Order_codes, Figures C.1–C.3): codes of one length are consecutive, and moving to the next
/// length appends a zero bit.
pub fn code_table(spec: &HuffmanSpec) -> CodeTable {
    let mut table = [Code::default(); 256];
    let mut code = 0u32;
    let mut symbols = spec.values.iter();
    for (length_minus_one, &count) in spec.bits.iter().enumerate() {
        for _ in 0..count {
            // A malformed spec (more counts than values) is a programming error in the
            // constant tables above; the tests check every table.
            let Some(&symbol) = symbols.next() else {
                break;
            };
            table[usize::from(symbol)] = Code {
                code,
                len: length_minus_one as u32 + 1,
            };
            code += 1;
        }
        code <<= 1;
    }
    table
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_zigzag_starts_and_ends_as_figure_a6_and_visits_every_coefficient_once() {
        assert_eq!(&ZIGZAG[..10], &[0, 1, 8, 16, 9, 2, 3, 10, 17, 24]);
        assert_eq!(&ZIGZAG[54..], &[39, 46, 53, 60, 61, 54, 47, 55, 62, 63]);
        let mut seen = [false; BLOCK_LEN];
        for &p in &ZIGZAG {
            assert!(!seen[usize::from(p)], "{p} twice");
            seen[usize::from(p)] = true;
        }
        // Neighbours in the sequence are neighbours in the block (a step along a diagonal or
        // along an edge).
        for pair in ZIGZAG.windows(2) {
            let (a, b) = (i32::from(pair[0]), i32::from(pair[1]));
            assert!(
                ((a / 8) - (b / 8)).abs() <= 1 && ((a % 8) - (b % 8)).abs() <= 1,
                "{a} → {b}"
            );
        }
    }

    #[test]
    fn quality_50_gives_the_annex_k_tables_and_100_gives_ones() {
        assert_eq!(quant_table(TableClass::Luma, 50), LUMA_QUANT);
        assert_eq!(quant_table(TableClass::Chroma, 50), CHROMA_QUANT);
        assert!(quant_table(TableClass::Luma, 100).iter().all(|&q| q == 1));
        // q80: 40 %, (16 · 40 + 50) / 100 = 6; q10: 500 %, 121 · 5 = 605 clamps to 255.
        assert_eq!(quant_table(TableClass::Luma, 80)[0], 6);
        assert_eq!(quant_table(TableClass::Luma, 10)[0], 80);
        assert_eq!(quant_table(TableClass::Luma, 10)[6 * 8 + 5], 255);
    }

    /// Every baseline AC symbol (EOB, ZRL, run 0..=15 with size 1..=10) once, and no other.
    fn baseline_ac_symbols() -> Vec<u8> {
        let mut symbols = vec![0x00, 0xF0];
        for run in 0..16u8 {
            for size in 1..=10u8 {
                symbols.push((run << 4) | size);
            }
        }
        symbols.sort_unstable();
        symbols
    }

    #[test]
    fn the_annex_k_tables_hold_every_symbol_once_and_their_counts_add_up() {
        for (name, spec, mut expected) in [
            ("K.3", &LUMA_DC, (0..12).collect::<Vec<u8>>()),
            ("K.4", &CHROMA_DC, (0..12).collect()),
            ("K.5", &LUMA_AC, baseline_ac_symbols()),
            ("K.6", &CHROMA_AC, baseline_ac_symbols()),
        ] {
            let counted: usize = spec.bits.iter().map(|&b| usize::from(b)).sum();
            assert_eq!(counted, spec.values.len(), "{name}");
            let mut values = spec.values.to_vec();
            values.sort_unstable();
            expected.sort_unstable();
            assert_eq!(values, expected, "{name}");
        }
    }

    #[test]
    fn generated_codes_match_the_printed_tables() {
        let code = |table: &CodeTable, symbol: usize| {
            let c = table[symbol];
            format!("{:0width$b}", c.code, width = c.len as usize)
        };
        // Table K.3: category 0 → 00, 5 → 110, 11 → 111111110.
        let dc = code_table(&LUMA_DC);
        assert_eq!(code(&dc, 0), "00");
        assert_eq!(code(&dc, 5), "110");
        assert_eq!(code(&dc, 11), "111111110");
        // Table K.4: category 0 → 00, 11 → 11111111110.
        assert_eq!(code(&code_table(&CHROMA_DC), 11), "11111111110");
        // Table K.5: 0/1 → 00, EOB → 1010, ZRL → 11111111001, F/A → 1111111111111110.
        let ac = code_table(&LUMA_AC);
        assert_eq!(code(&ac, 0x01), "00");
        assert_eq!(code(&ac, 0x00), "1010");
        assert_eq!(code(&ac, 0xF0), "11111111001");
        assert_eq!(code(&ac, 0xFA), "1111111111111110");
        // Table K.6: EOB → 00, ZRL → 1111111010.
        let ac = code_table(&CHROMA_AC);
        assert_eq!(code(&ac, 0x00), "00");
        assert_eq!(code(&ac, 0xF0), "1111111010");
        // No code is all ones (F.1.2.1.3's rule, which leaves room for the fill bits).
        for spec in [&LUMA_DC, &CHROMA_DC, &LUMA_AC, &CHROMA_AC] {
            for c in code_table(spec).iter().filter(|c| c.len > 0) {
                assert_ne!(c.code, (1 << c.len) - 1);
            }
        }
    }
}
