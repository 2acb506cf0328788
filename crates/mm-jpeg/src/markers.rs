//! The marker segments before the entropy-coded data (T.81 Annex B, JFIF 1.02's APP0).

use crate::tables::{self, HuffmanSpec, TableClass, ZIGZAG};
use crate::Component;

/// Start of image.
const SOI: u8 = 0xD8;
/// JFIF's application segment.
const APP0: u8 = 0xE0;
/// Define quantisation tables.
const DQT: u8 = 0xDB;
/// Start of frame, baseline DCT.
const SOF0: u8 = 0xC0;
/// Define Huffman tables.
const DHT: u8 = 0xC4;
/// Define restart interval.
const DRI: u8 = 0xDD;
/// Start of scan.
const SOS: u8 = 0xDA;
/// The first restart marker; RSTm is `RST0 + m`, m = 0..=7.
pub const RST0: u8 = 0xD0;
/// End of image.
pub const EOI: u8 = 0xD9;

/// What the headers describe.
pub(crate) struct Headers<'a> {
    pub width: u16,
    pub height: u16,
    pub quality: u8,
    /// In frame order: Y (or grey), then Cb and Cr.
    pub components: &'a [Component],
    /// MCUs between restart markers, 0 for none (no DRI segment).
    pub restart_interval: u16,
}

/// A marker segment: marker, length (which counts itself), contents.
fn segment(out: &mut Vec<u8>, marker: u8, contents: &[&[u8]]) {
    let len: usize = 2 + contents.iter().map(|c| c.len()).sum::<usize>();
    out.extend_from_slice(&[0xFF, marker]);
    out.extend_from_slice(&(len as u16).to_be_bytes());
    for c in contents {
        out.extend_from_slice(c);
    }
}

/// The table destination (Tq, Th) of a class: 0 for luminance, 1 for chrominance.
fn destination(class: TableClass) -> u8 {
    match class {
        TableClass::Luma => 0,
        TableClass::Chroma => 1,
    }
}

fn huffman_table(out: &mut Vec<u8>, table_class: u8, class: TableClass, spec: &HuffmanSpec) {
    // Tc (0 DC, 1 AC) and Th, then L1..L16 and the values (B.2.4.2).
    out.push((table_class << 4) | destination(class));
    out.extend_from_slice(&spec.bits);
    out.extend_from_slice(spec.values);
}

/// Writes SOI, APP0 (JFIF 1.01, no density, no thumbnail), DQT, SOF0, DHT, DRI when there
/// are restart markers, and SOS: everything before the first entropy-coded byte.
pub(crate) fn write_headers(out: &mut Vec<u8>, headers: &Headers<'_>) {
    out.extend_from_slice(&[0xFF, SOI]);
    segment(out, APP0, &[b"JFIF\0", &[1, 1], &[0], &[0, 1, 0, 1], &[0, 0]]);

    let with_chroma = headers.components.iter().any(|c| c.class == TableClass::Chroma);
    let classes: &[TableClass] = if with_chroma {
        &[TableClass::Luma, TableClass::Chroma]
    } else {
        &[TableClass::Luma]
    };
    // Pq = 0 (8-bit entries) and Tq, then 64 entries in zigzag order (B.2.4.1).
    let mut dqt = [0u8; 2 * 65];
    for (chunk, &class) in dqt.chunks_exact_mut(65).zip(classes) {
        let table = tables::quant_table(class, headers.quality);
        chunk[0] = destination(class);
        for (entry, &position) in chunk[1..].iter_mut().zip(&ZIGZAG) {
            *entry = table[usize::from(position)] as u8;
        }
    }
    segment(out, DQT, &[&dqt[..65 * classes.len()]]);

    // P = 8 bits, Y, X, Nf, then per component C, H|V, Tq (B.2.2).
    let mut sof = [0u8; 6 + 3 * 3];
    sof[0] = 8;
    sof[1..3].copy_from_slice(&headers.height.to_be_bytes());
    sof[3..5].copy_from_slice(&headers.width.to_be_bytes());
    sof[5] = headers.components.len() as u8;
    for (index, component) in headers.components.iter().enumerate() {
        let at = 6 + 3 * index;
        sof[at] = index as u8 + 1;
        sof[at + 1] = ((component.blocks_across as u8) << 4) | component.blocks_down as u8;
        sof[at + 2] = destination(component.class);
    }
    segment(out, SOF0, &[&sof[..6 + 3 * headers.components.len()]]);

    let start = out.len();
    out.extend_from_slice(&[0xFF, DHT, 0, 0]);
    huffman_table(out, 0, TableClass::Luma, &tables::LUMA_DC);
    huffman_table(out, 1, TableClass::Luma, &tables::LUMA_AC);
    if with_chroma {
        huffman_table(out, 0, TableClass::Chroma, &tables::CHROMA_DC);
        huffman_table(out, 1, TableClass::Chroma, &tables::CHROMA_AC);
    }
    let len = (out.len() - start - 2) as u16;
    out[start + 2..start + 4].copy_from_slice(&len.to_be_bytes());

    if headers.restart_interval > 0 {
        segment(out, DRI, &[&headers.restart_interval.to_be_bytes()]);
    }

    // Ns, per component Cs and Td|Ta, then Ss = 0, Se = 63, Ah|Al = 0 (B.2.3).
    let mut sos = [0u8; 1 + 2 * 3 + 3];
    sos[0] = headers.components.len() as u8;
    for (index, component) in headers.components.iter().enumerate() {
        let table = destination(component.class);
        sos[1 + 2 * index] = index as u8 + 1;
        sos[2 + 2 * index] = (table << 4) | table;
    }
    let used = 1 + 2 * headers.components.len();
    sos[used..used + 3].copy_from_slice(&[0, 63, 0]);
    segment(out, SOS, &[&sos[..used + 3]]);
}
