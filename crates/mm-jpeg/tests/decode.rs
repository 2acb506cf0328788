//! Round trips through an independent decoder (the `image` crate's, zune-jpeg underneath):
//! sizes, formats, strides, quality against PSNR thresholds, and the file's structure.
#![allow(clippy::unwrap_used)]

use mm_jpeg::{Encoder, Error, Image, Options, Subsampling};
use proptest::prelude::*;

/// A smooth pattern with texture: two slow waves (structure a JPEG keeps well), a fine
/// oblique grating of period ~6 px (texture that costs bits), and ±6 of hashed noise (the
/// camera's grain). `channel` shifts the phases so R, G and B differ.
fn pattern(x: usize, y: usize, channel: usize) -> u8 {
    let (xf, yf, c) = (x as f64, y as f64, channel as f64);
    let slow = 60.0 * (xf / 37.0 + c).sin() * (yf / 29.0 - c).cos();
    let grating = 18.0 * ((xf + 0.6 * yf) / 6.0 + 2.0 * c).sin();
    let hash = (x as u64 * 73_856_093) ^ (y as u64 * 19_349_663) ^ (channel as u64 * 83_492_791);
    let noise = (hash.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 60) as f64 - 7.5;
    (128.0 + slow + grating + 0.8 * noise).round().clamp(0.0, 255.0) as u8
}

fn grey_image(width: usize, height: usize) -> Vec<u8> {
    (0..width * height)
        .map(|i| pattern(i % width, i / width, 0))
        .collect()
}

fn rgb_image(width: usize, height: usize) -> Vec<u8> {
    (0..width * height * 3)
        .map(|i| pattern((i / 3) % width, i / 3 / width, i % 3))
        .collect()
}

/// Decodes `jpeg`: width, height, channels, samples.
fn decode(jpeg: &[u8]) -> (u32, u32, usize, Vec<u8>) {
    let image = image::load_from_memory_with_format(jpeg, image::ImageFormat::Jpeg).unwrap();
    let (width, height) = (image.width(), image.height());
    match image {
        image::DynamicImage::ImageLuma8(grey) => (width, height, 1, grey.into_raw()),
        image::DynamicImage::ImageRgb8(rgb) => (width, height, 3, rgb.into_raw()),
        other => panic!("decoded as {:?}", other.color()),
    }
}

fn psnr(a: &[u8], b: &[u8]) -> f64 {
    assert_eq!(a.len(), b.len());
    let squared: f64 = a
        .iter()
        .zip(b)
        .map(|(&x, &y)| (f64::from(x) - f64::from(y)).powi(2))
        .sum();
    let mse = squared / a.len() as f64;
    10.0 * (255.0f64 * 255.0 / mse.max(1e-12)).log10()
}

fn encode(image: &Image<'_>, options: Options) -> Vec<u8> {
    let mut out = Vec::new();
    Encoder::new().encode_with(image, &options, &mut out).unwrap();
    out
}

/// PSNR of the 256x192 pattern through the encoder and the decoder, and the file's size.
fn round_trip_psnr(channels: usize, options: Options) -> (f64, usize) {
    let (width, height) = (256, 192);
    let pixels = if channels == 1 {
        grey_image(width, height)
    } else {
        rgb_image(width, height)
    };
    let image = if channels == 1 {
        Image::grey8(&pixels, width as u32, height as u32)
    } else {
        Image::rgb8(&pixels, width as u32, height as u32)
    };
    let jpeg = encode(&image, options);
    let (w, h, c, decoded) = decode(&jpeg);
    assert_eq!((w, h, c), (width as u32, height as u32, channels));
    (psnr(&pixels, &decoded), jpeg.len())
}

/// Thresholds about 1 dB under what this encoder measures on the 256x192 pattern (printed
/// with `--nocapture`: grey 36.7, 37.8, 39.2, 42.6 dB at q50, 80, 90, 95; colour 36.1 dB at
/// q80 4:2:0, 36.5 at q80 4:4:4, 37.1 at q90 4:4:4). The pattern's ±6 of noise is what the
/// higher qualities spend their bits on, so the steps are small; a wrong table, a transposed
/// DCT or a lost sign drops PSNR below 25 dB, far under these.
#[test]
fn quality_buys_psnr_on_a_textured_pattern() {
    let mut last = (0.0, 0);
    for (quality, grey_min) in [(50u8, 35.5), (80, 36.8), (90, 38.2), (95, 41.5)] {
        let (db, bytes) = round_trip_psnr(1, Options::new(quality));
        println!("grey q{quality}: {db:.2} dB, {bytes} bytes");
        assert!(db >= grey_min, "grey q{quality}: {db:.2} dB < {grey_min}");
        assert!(db > last.0 && bytes > last.1, "higher quality, more dB and bytes");
        last = (db, bytes);
    }
    // Colour: the pattern's chroma is smooth next to its luma, so 4:2:0 loses only ~0.5 dB
    // against 4:4:4 at q80, for two thirds of the bytes.
    for (quality, subsampling, rgb_min) in [
        (80u8, Subsampling::Half420, 35.0),
        (80, Subsampling::Full444, 35.5),
        (90, Subsampling::Full444, 36.0),
    ] {
        let options = Options {
            subsampling,
            ..Options::new(quality)
        };
        let (db, bytes) = round_trip_psnr(3, options);
        println!("rgb q{quality} {subsampling:?}: {db:.2} dB, {bytes} bytes");
        assert!(
            db >= rgb_min,
            "rgb q{quality} {subsampling:?}: {db:.2} dB < {rgb_min}"
        );
    }
}

/// The same image through `jpeg-encoder` 0.7 (the encoder the live view used before, also
/// with the Annex K tables scaled as IJG does): PSNR no more than 0.3 dB below it and the file
/// within 5 %, so a quality here means what it meant there. (Grey comes out the same to
/// 0.01 dB; 4:2:0 colour about 0.9 dB better here, from the chroma averaging.)
#[test]
fn quality_and_size_match_jpeg_encoder_at_the_same_quality() {
    let (width, height) = (256usize, 192usize);
    let grey = grey_image(width, height);
    let rgb = rgb_image(width, height);
    for (quality, channels) in [(80u8, 1usize), (80, 3), (95, 1), (95, 3)] {
        let pixels = if channels == 1 { &grey } else { &rgb };
        let (image, colour) = if channels == 1 {
            (
                Image::grey8(pixels, width as u32, height as u32),
                jpeg_encoder::ColorType::Luma,
            )
        } else {
            (
                Image::rgb8(pixels, width as u32, height as u32),
                jpeg_encoder::ColorType::Rgb,
            )
        };
        let ours = encode(&image, Options::new(quality));
        let mut theirs = Vec::new();
        jpeg_encoder::Encoder::new(&mut theirs, quality)
            .encode(pixels, width as u16, height as u16, colour)
            .unwrap();
        let (db_ours, db_theirs) = (psnr(pixels, &decode(&ours).3), psnr(pixels, &decode(&theirs).3));
        println!(
            "q{quality} {channels} ch: mm-jpeg {db_ours:.2} dB {} B, jpeg-encoder {db_theirs:.2} dB {} B",
            ours.len(),
            theirs.len()
        );
        assert!(
            db_ours > db_theirs - 0.3,
            "q{quality} {channels}: {db_ours:.2} vs {db_theirs:.2} dB"
        );
        let ratio = ours.len() as f64 / theirs.len() as f64;
        assert!(
            (0.95..1.05).contains(&ratio),
            "q{quality} {channels}: size ratio {ratio:.3}"
        );
    }
}

#[test]
fn a_flat_image_decodes_to_its_value() {
    let mut encoder = Encoder::new();
    let mut out = Vec::new();
    for value in [0u8, 1, 17, 127, 128, 200, 254, 255] {
        let grey = vec![value; 40 * 24];
        out.clear();
        encoder
            .encode(&Image::grey8(&grey, 40, 24), 80, &mut out)
            .unwrap();
        let (_, _, _, decoded) = decode(&out);
        assert!(decoded.iter().all(|&v| v.abs_diff(value) <= 1), "grey {value}");
        // A grey colour has Cb = Cr = 128 exactly, so RGB stays within ±1 too.
        let rgb = vec![value; 40 * 24 * 3];
        out.clear();
        encoder.encode(&Image::rgb8(&rgb, 40, 24), 80, &mut out).unwrap();
        let (_, _, _, decoded) = decode(&out);
        assert!(decoded.iter().all(|&v| v.abs_diff(value) <= 1), "rgb {value}");
    }
    // A colour goes through YCbCr rounding (±½ each) and the decoder's conversion back:
    // within 2 of each channel.
    let colour: Vec<u8> = [200u8, 90, 30].repeat(40 * 24);
    out.clear();
    encoder
        .encode(&Image::rgb8(&colour, 40, 24), 80, &mut out)
        .unwrap();
    let (_, _, _, decoded) = decode(&out);
    for (got, want) in decoded.iter().zip(&colour) {
        assert!(got.abs_diff(*want) <= 2, "{got} vs {want}");
    }
}

#[test]
fn odd_sizes_keep_their_dimensions_and_content() {
    for (width, height) in [(1usize, 1usize), (7, 9), (17, 33), (1281, 1025), (9, 1), (1, 17)] {
        let grey = grey_image(width, height);
        let rgb = rgb_image(width, height);
        for (name, image, pixels) in [
            ("grey", Image::grey8(&grey, width as u32, height as u32), &grey),
            ("rgb", Image::rgb8(&rgb, width as u32, height as u32), &rgb),
        ] {
            for subsampling in [Subsampling::Half420, Subsampling::Full444] {
                let options = Options {
                    subsampling,
                    ..Options::new(90)
                };
                let (w, h, _, decoded) = decode(&encode(&image, options));
                assert_eq!((w, h), (width as u32, height as u32), "{name}");
                let db = psnr(pixels, &decoded);
                // A tiny image has its few pixels smeared by the chroma upsampler's edge
                // handling; 24 dB still fails a shifted or mirrored edge block.
                assert!(db > 24.0, "{name} {width}x{height} {subsampling:?}: {db:.1} dB");
            }
        }
    }
}

#[test]
fn a_16_bit_image_encodes_as_its_shifted_8_bit_copy() {
    let (width, height) = (37, 29);
    let grey = grey_image(width, height);
    // 12 significant bits: the 8-bit value on top, noise in the low four bits.
    let deep: Vec<u16> = grey
        .iter()
        .enumerate()
        .map(|(i, &g)| (u16::from(g) << 4) | (i as u16 % 16))
        .collect();
    let expected = encode(
        &Image::grey8(&grey, width as u32, height as u32),
        Options::new(80),
    );
    let got = encode(
        &Image::grey16(&deep, width as u32, height as u32, 4),
        Options::new(80),
    );
    assert_eq!(got, expected);
    // A shift too small for the data saturates at 255 rather than wrapping.
    let bright = vec![4095u16; 64];
    let (_, _, _, decoded) = decode(&encode(&Image::grey16(&bright, 8, 8, 2), Options::new(90)));
    assert!(decoded.iter().all(|&v| v >= 254));
}

#[test]
fn a_window_with_a_stride_encodes_as_a_packed_copy_of_it() {
    let (width, height) = (100, 60);
    let (x0, y0, w, h) = (13, 7, 41, 23);
    let grey = grey_image(width, height);
    let packed: Vec<u8> = (y0..y0 + h)
        .flat_map(|y| grey[y * width + x0..y * width + x0 + w].to_vec())
        .collect();
    let window = Image::grey8(&grey[y0 * width + x0..], w as u32, h as u32).with_stride(width);
    assert_eq!(
        encode(&window, Options::new(80)),
        encode(&Image::grey8(&packed, w as u32, h as u32), Options::new(80))
    );

    let rgb = rgb_image(width, height);
    let packed: Vec<u8> = (y0..y0 + h)
        .flat_map(|y| rgb[3 * (y * width + x0)..3 * (y * width + x0 + w)].to_vec())
        .collect();
    let window = Image::rgb8(&rgb[3 * (y0 * width + x0)..], w as u32, h as u32).with_stride(3 * width);
    for quality in [80, 95] {
        assert_eq!(
            encode(&window, Options::new(quality)),
            encode(&Image::rgb8(&packed, w as u32, h as u32), Options::new(quality))
        );
    }
}

/// The marker segments in order, up to SOS: (marker, segment start), then the entropy-coded
/// data between SOS and EOI.
fn structure(jpeg: &[u8]) -> (Vec<u8>, &[u8]) {
    assert_eq!(&jpeg[..2], &[0xFF, 0xD8], "SOI");
    assert_eq!(&jpeg[jpeg.len() - 2..], &[0xFF, 0xD9], "EOI");
    let mut markers = vec![0xD8];
    let mut at = 2;
    loop {
        assert_eq!(jpeg[at], 0xFF, "a marker at {at}");
        let marker = jpeg[at + 1];
        let len = usize::from(u16::from_be_bytes([jpeg[at + 2], jpeg[at + 3]]));
        markers.push(marker);
        at += 2 + len;
        if marker == 0xDA {
            return (markers, &jpeg[at..jpeg.len() - 2]);
        }
    }
}

#[test]
fn the_file_has_the_baseline_markers_and_stuffed_entropy_data() {
    let rgb = rgb_image(200, 120);
    let jpeg = encode(&Image::rgb8(&rgb, 200, 120), Options::new(80));
    let (markers, data) = structure(&jpeg);
    // SOI, APP0 (JFIF), DQT, SOF0, DHT, SOS.
    assert_eq!(markers, [0xD8, 0xE0, 0xDB, 0xC0, 0xC4, 0xDA]);
    assert_eq!(&jpeg[6..11], b"JFIF\0");
    // SOF0: 8 bits, 120 rows, 200 columns, 3 components, Y sampled 2x2.
    let sof = jpeg.windows(2).position(|w| w == [0xFF, 0xC0]).unwrap();
    assert_eq!(&jpeg[sof + 4..sof + 10], &[8, 0, 120, 0, 200, 3]);
    assert_eq!(jpeg[sof + 11], 0x22);
    let mut stuffed = 0;
    for pair in data.windows(2) {
        if pair[0] == 0xFF {
            assert_eq!(pair[1], 0x00, "0xFF not stuffed");
            stuffed += 1;
        }
    }
    assert_ne!(data.last(), Some(&0xFF));
    // About one byte in 256 of entropy-coded data is 0xFF: this 7 KB file has a few to stuff.
    assert!(stuffed > 0, "{stuffed} stuffed bytes");

    let grey = grey_image(200, 120);
    let (markers, _) = structure(&encode(&Image::grey8(&grey, 200, 120), Options::new(80)));
    assert_eq!(markers, [0xD8, 0xE0, 0xDB, 0xC0, 0xC4, 0xDA]);
}

#[test]
fn restart_markers_cycle_and_the_file_still_decodes() {
    let (width, height) = (200, 120);
    let rgb = rgb_image(width, height);
    let image = Image::rgb8(&rgb, width as u32, height as u32);
    let plain = encode(&image, Options::new(80));
    let options = Options {
        restart_interval: 5,
        ..Options::new(80)
    };
    let jpeg = encode(&image, options);
    let (markers, data) = structure(&jpeg);
    assert_eq!(markers, [0xD8, 0xE0, 0xDB, 0xC0, 0xC4, 0xDD, 0xDA]);
    // 13 x 8 MCUs of 16x16: 104, so 20 restarts (none after the last interval).
    let mut restarts = Vec::new();
    for pair in data.windows(2) {
        if pair[0] == 0xFF && pair[1] != 0 {
            restarts.push(pair[1]);
        }
    }
    assert_eq!(restarts.len(), 104usize.div_ceil(5) - 1);
    for (i, &marker) in restarts.iter().enumerate() {
        assert_eq!(marker, 0xD0 + (i % 8) as u8);
    }
    // Same pixels as without restarts: the predictors restart, the blocks do not change.
    assert_eq!(decode(&jpeg).3, decode(&plain).3);

    // Grey, one block an MCU: 25 x 15 MCUs, intervals of 7 that end mid-row and mid-batch.
    let grey = grey_image(width, height);
    let image = Image::grey8(&grey, width as u32, height as u32);
    let options = Options {
        restart_interval: 7,
        ..Options::new(80)
    };
    let jpeg = encode(&image, options);
    let (_, data) = structure(&jpeg);
    let restarts = data.windows(2).filter(|p| p[0] == 0xFF && p[1] != 0).count();
    assert_eq!(restarts, (25usize * 15).div_ceil(7) - 1);
    assert_eq!(decode(&jpeg).3, decode(&encode(&image, Options::new(80))).3);
}

#[test]
fn bad_input_is_an_error_naming_the_value() {
    let pixels = vec![0u8; 100];
    let mut encoder = Encoder::new();
    let mut out = Vec::new();
    let mut fails = |image: Image<'_>, quality: u8| encoder.encode(&image, quality, &mut out).unwrap_err();
    assert_eq!(
        fails(Image::grey8(&pixels, 0, 10), 80),
        Error::Size { width: 0, height: 10 }
    );
    let wide = Image::grey8(&pixels, 70_000, 1);
    assert_eq!(
        fails(wide, 80),
        Error::Size {
            width: 70_000,
            height: 1
        }
    );
    assert_eq!(
        fails(Image::grey8(&pixels, 10, 10).with_stride(9), 80),
        Error::Stride {
            stride: 9,
            row_len: 10
        }
    );
    assert!(matches!(
        fails(Image::rgb8(&pixels, 10, 10), 80),
        Error::Buffer {
            len: 100,
            needed: 300,
            ..
        }
    ));
    // A window's last row may end short of a whole stride.
    let mut fine = Vec::new();
    Encoder::new()
        .encode(&Image::grey8(&pixels, 10, 10).with_stride(10), 80, &mut fine)
        .unwrap();
    assert!(matches!(
        fails(Image::grey8(&pixels, 5, 10).with_stride(11), 80),
        Error::Buffer { needed: 104, .. }
    ));
    assert_eq!(
        fails(Image::grey8(&pixels, 10, 10), 0),
        Error::Quality { quality: 0 }
    );
    assert_eq!(
        fails(Image::grey8(&pixels, 10, 10), 101),
        Error::Quality { quality: 101 }
    );
    let deep = vec![0u16; 100];
    assert_eq!(
        fails(Image::grey16(&deep, 10, 10, 16), 80),
        Error::Shift { shift: 16 }
    );
    let message = Error::Size { width: 0, height: 10 }.to_string();
    assert!(message.contains("0x10"), "{message}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    /// Any small size, either format and subsampling, any quality: the decoder reads the
    /// size back, and the content survives.
    #[test]
    fn any_size_round_trips(width in 1usize..80, height in 1usize..80, rgb in any::<bool>(),
                            half in any::<bool>(), quality in 70u8..=100) {
        let subsampling = if half { Subsampling::Half420 } else { Subsampling::Full444 };
        let options = Options { subsampling, ..Options::new(quality) };
        let pixels = if rgb { rgb_image(width, height) } else { grey_image(width, height) };
        let image = if rgb {
            Image::rgb8(&pixels, width as u32, height as u32)
        } else {
            Image::grey8(&pixels, width as u32, height as u32)
        };
        let (w, h, c, decoded) = decode(&encode(&image, options));
        prop_assert_eq!((w as usize, h as usize, c), (width, height, if rgb { 3 } else { 1 }));
        let db = psnr(&pixels, &decoded);
        prop_assert!(db > 24.0, "{} dB", db);
    }
}
