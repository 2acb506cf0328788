//! Behaviour of `ReplayCamera` on folders of frames generated in a temporary folder.

use std::path::{Path, PathBuf};

use image::{GrayImage, ImageBuffer, Luma, LumaA, Rgb, RgbImage, Rgba, RgbaImage};
use mm_core::{Frame, PixelFormat, PixelSize, Pixels};
use mm_rig::{Camera, DeviceError, ReplayCamera, RigError, RigErrorKind};

const WIDTH: u32 = 3;
const HEIGHT: u32 = 2;

/// A small 8-bit grey image whose samples are `base + x + WIDTH * y`.
fn gray8(base: u8) -> GrayImage {
    GrayImage::from_fn(WIDTH, HEIGHT, |x, y| Luma([base + (x + WIDTH * y) as u8]))
}

/// A 16-bit grey image with values above 255, so a byte-order slip shows.
fn gray16(base: u16) -> ImageBuffer<Luma<u16>, Vec<u16>> {
    ImageBuffer::from_fn(WIDTH, HEIGHT, |x, y| Luma([base + 257 * (x + WIDTH * y) as u16]))
}

fn empty_frame() -> Frame {
    Frame::new(1, 1, PixelFormat::Gray8).expect("a 1x1 frame is valid")
}

fn grab(camera: &mut ReplayCamera) -> Frame {
    let mut frame = empty_frame();
    camera.grab(&mut frame).expect("grab");
    frame
}

fn gray8_samples(frame: &Frame) -> Vec<u8> {
    match frame.pixels() {
        Pixels::Gray8(v) => v.clone(),
        other => panic!("expected 8-bit grey, got {:?}", other.format()),
    }
}

fn write_valid_png(path: &Path) {
    gray8(0).save(path).expect("write a PNG");
}

#[test]
fn missing_folder_and_file_instead_of_folder() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope");
    assert_eq!(
        ReplayCamera::open(&missing).unwrap_err(),
        RigError::MissingFolder {
            path: missing.clone()
        }
    );

    let file = dir.path().join("frame.png");
    write_valid_png(&file);
    assert_eq!(
        ReplayCamera::open(&file).unwrap_err(),
        RigError::MissingFolder { path: file }
    );
}

#[test]
fn folder_without_frames_is_empty() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("notes.txt"), "no frames here").unwrap();
    std::fs::create_dir(dir.path().join("sub.png")).unwrap(); // a folder named like a frame
    let e = ReplayCamera::open(dir.path()).unwrap_err();
    assert_eq!(
        e,
        RigError::EmptyFolder {
            path: dir.path().to_path_buf()
        }
    );
    assert_eq!(e.kind(), RigErrorKind::BadData);
}

#[test]
fn frames_play_in_natural_order_and_other_files_are_ignored() {
    let dir = tempfile::tempdir().unwrap();
    for (name, base) in [("frame_10.png", 100), ("frame_2.PNG", 20), ("frame_1.png", 10)] {
        gray8(base)
            .save_with_format(dir.path().join(name), image::ImageFormat::Png)
            .unwrap();
    }
    std::fs::write(dir.path().join("truth.csv"), "index,x,y\n").unwrap();
    std::fs::write(dir.path().join("config.toml"), "fps = 30\n").unwrap();
    std::fs::write(dir.path().join("._frame_3.png"), "macOS resource fork").unwrap();
    std::fs::create_dir(dir.path().join("nested")).unwrap();
    write_valid_png(&dir.path().join("nested").join("frame_0.png"));

    let mut camera = ReplayCamera::open(dir.path()).unwrap();
    let names: Vec<_> = camera
        .paths()
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, ["frame_1.png", "frame_2.PNG", "frame_10.png"]);
    assert_eq!((camera.len(), camera.is_empty()), (3, false));
    for base in [10, 20, 100] {
        assert_eq!(gray8_samples(&grab(&mut camera)), gray8(base).into_raw());
    }
}

#[test]
fn gray8_png_replays_exactly() {
    let dir = tempfile::tempdir().unwrap();
    gray8(7).save(dir.path().join("a.png")).unwrap();
    let mut camera = ReplayCamera::open(dir.path()).unwrap();
    let format = camera.format();
    assert_eq!(
        (format.width, format.height, format.pixel_format, format.bit_depth),
        (WIDTH, HEIGHT, PixelFormat::Gray8, 8)
    );
    let frame = grab(&mut camera);
    assert_eq!((frame.width(), frame.height()), (WIDTH, HEIGHT));
    assert_eq!(frame.info.bit_depth, 8);
    assert_eq!(gray8_samples(&frame), gray8(7).into_raw());
}

#[test]
fn gray16_png_and_tiff_replay_exactly() {
    for extension in ["png", "tif", "tiff"] {
        let dir = tempfile::tempdir().unwrap();
        gray16(1000)
            .save(dir.path().join(format!("a.{extension}")))
            .unwrap();
        let mut camera = ReplayCamera::open(dir.path()).unwrap();
        assert_eq!(camera.format().pixel_format, PixelFormat::Gray16, "{extension}");
        assert_eq!(camera.format().bit_depth, 16);
        // Start from an 8-bit frame with a stale bit depth: grab must reshape and set 16.
        let mut frame = empty_frame();
        frame.info.bit_depth = 3;
        camera.grab(&mut frame).unwrap();
        assert_eq!(frame.info.bit_depth, 16);
        let view = frame.gray16().unwrap();
        let samples: Vec<u16> = view.rows().flatten().copied().collect();
        assert_eq!(samples, gray16(1000).into_raw(), "{extension}");
    }
}

#[test]
fn gray8_tiff_replays_exactly() {
    let dir = tempfile::tempdir().unwrap();
    gray8(40)
        .save_with_format(dir.path().join("a.TIF"), image::ImageFormat::Tiff)
        .unwrap();
    let mut camera = ReplayCamera::open(dir.path()).unwrap();
    assert_eq!(gray8_samples(&grab(&mut camera)), gray8(40).into_raw());
}

#[test]
fn rgb_plays_as_rgb_and_alpha_is_dropped() {
    let rgb = RgbImage::from_fn(WIDTH, HEIGHT, |x, y| Rgb([x as u8, y as u8, 200]));
    let rgba = RgbaImage::from_fn(WIDTH, HEIGHT, |x, y| Rgba([x as u8, y as u8, 200, 17]));
    let expected = rgb.clone().into_raw();

    let dir = tempfile::tempdir().unwrap();
    rgb.save(dir.path().join("frame_0.png")).unwrap();
    rgba.save(dir.path().join("frame_1.png")).unwrap();
    rgba.save(dir.path().join("frame_2.tif")).unwrap();
    let mut camera = ReplayCamera::open(dir.path()).unwrap();
    assert_eq!(camera.format().pixel_format, PixelFormat::Rgb8);
    for _ in 0..3 {
        let frame = grab(&mut camera);
        let samples: Vec<u8> = frame.rgb8().unwrap().rows().flatten().copied().collect();
        assert_eq!(samples, expected);
    }
}

#[test]
fn gray_with_alpha_plays_as_gray() {
    let dir = tempfile::tempdir().unwrap();
    let image: ImageBuffer<LumaA<u8>, Vec<u8>> =
        ImageBuffer::from_fn(WIDTH, HEIGHT, |x, _| LumaA([x as u8 * 9, 128]));
    image.save(dir.path().join("a.png")).unwrap();
    let mut camera = ReplayCamera::open(dir.path()).unwrap();
    assert_eq!(gray8_samples(&grab(&mut camera)), [0, 9, 18, 0, 9, 18]);
}

#[test]
fn rgb16_is_unsupported_and_named() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("a.png");
    let image: ImageBuffer<Rgb<u16>, Vec<u16>> = ImageBuffer::from_pixel(WIDTH, HEIGHT, Rgb([1, 2, 3]));
    image.save(&path).unwrap();
    let e = ReplayCamera::open(dir.path()).unwrap_err();
    assert_eq!(
        e,
        RigError::UnsupportedPixels {
            color: "16-bit RGB".into(),
            path: path.clone()
        }
    );
    assert!(e.to_string().ends_with(&path.display().to_string()), "{e}");
}

/// Writes a good first frame and `bytes` as the second, and returns the second's path.
fn folder_with_bad_second_frame(dir: &Path, bytes: &[u8]) -> PathBuf {
    write_valid_png(&dir.join("frame_0.png"));
    let bad = dir.join("frame_1.png");
    std::fs::write(&bad, bytes).expect("write the bad frame");
    bad
}

fn assert_unreadable(e: RigError, path: &Path) {
    match &e {
        RigError::UnreadableFrame { reason, path: p } => {
            assert_eq!(p, path);
            assert!(!reason.is_empty());
        }
        other => panic!("expected UnreadableFrame, got {other:?}"),
    }
    assert_eq!(e.kind(), RigErrorKind::BadData);
    assert!(e.to_string().ends_with(&path.display().to_string()), "{e}");
}

#[test]
fn garbage_file_is_unreadable_and_named() {
    let dir = tempfile::tempdir().unwrap();
    let bad = folder_with_bad_second_frame(dir.path(), b"this is not a PNG at all");
    let mut camera = ReplayCamera::open(dir.path()).unwrap();
    let mut frame = empty_frame();
    camera.grab(&mut frame).unwrap();
    assert_unreadable(camera.grab(&mut frame).unwrap_err(), &bad);

    // The same file first fails at open.
    std::fs::remove_file(dir.path().join("frame_0.png")).unwrap();
    assert_unreadable(ReplayCamera::open(dir.path()).unwrap_err(), &bad);
}

#[test]
fn truncated_png_is_unreadable_and_named() {
    let dir = tempfile::tempdir().unwrap();
    let big = GrayImage::from_fn(64, 64, |x, y| Luma([(x * 7 + y * 13) as u8]));
    let mut encoded = Vec::new();
    big.write_to(&mut std::io::Cursor::new(&mut encoded), image::ImageFormat::Png)
        .unwrap();
    let truncated = &encoded[..encoded.len() / 2];

    let path = dir.path().join("frame.png");
    std::fs::write(&path, truncated).unwrap();
    assert_unreadable(ReplayCamera::open(dir.path()).unwrap_err(), &path);

    // Truncated mid-sequence: the first frame has the same size, so the error is the file's.
    let dir = tempfile::tempdir().unwrap();
    big.save(dir.path().join("frame_0.png")).unwrap();
    let path = dir.path().join("frame_1.png");
    std::fs::write(&path, truncated).unwrap();
    let mut camera = ReplayCamera::open(dir.path()).unwrap();
    let mut frame = empty_frame();
    camera.grab(&mut frame).unwrap();
    assert_unreadable(camera.grab(&mut frame).unwrap_err(), &path);
    // The bad frame is skipped: the next grab is the end, not the same error again.
    assert!(matches!(
        camera.grab(&mut frame),
        Err(RigError::EndOfStream { .. })
    ));
}

#[test]
fn size_mismatch_is_found_at_open_naming_both_sizes_and_the_file() {
    let dir = tempfile::tempdir().unwrap();
    write_valid_png(&dir.path().join("frame_0.png"));
    let other = dir.path().join("frame_1.png");
    GrayImage::new(5, 4).save(&other).unwrap();
    // Found when the sequence is opened, before any frame is used.
    let e = ReplayCamera::open(dir.path()).unwrap_err();
    assert_eq!(
        e,
        RigError::SizeMismatch {
            width: 5,
            height: 4,
            expected_width: WIDTH,
            expected_height: HEIGHT,
            path: other.clone()
        }
    );
    assert_eq!(
        e.to_string(),
        format!(
            "frame is 5x4 but the sequence started at 3x2: {}",
            other.display()
        )
    );
}

#[test]
fn pixel_format_change_is_an_error_naming_both_formats() {
    let dir = tempfile::tempdir().unwrap();
    write_valid_png(&dir.path().join("frame_0.png"));
    let deep = dir.path().join("frame_1.png");
    gray16(0).save(&deep).unwrap();
    let mut camera = ReplayCamera::open(dir.path()).unwrap();
    let mut frame = empty_frame();
    camera.grab(&mut frame).unwrap();
    let e = camera.grab(&mut frame).unwrap_err();
    assert_unreadable(e.clone(), &deep);
    let message = e.to_string();
    assert!(
        message.contains("pixels are 16-bit grey but the first frame's are 8-bit grey"),
        "{message}"
    );
}

#[test]
fn end_of_stream_without_looping() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["a.png", "b.png"] {
        write_valid_png(&dir.path().join(name));
    }
    let mut camera = ReplayCamera::open(dir.path()).unwrap();
    let mut frame = empty_frame();
    camera.grab(&mut frame).unwrap();
    camera.grab(&mut frame).unwrap();
    assert_eq!(camera.position(), 2);
    for _ in 0..2 {
        let e = camera.grab(&mut frame).unwrap_err();
        assert_eq!(
            e,
            RigError::EndOfStream {
                frames: 2,
                path: dir.path().to_path_buf()
            }
        );
        assert_eq!(e.kind(), RigErrorKind::EndOfStream);
    }
}

#[test]
fn looping_starts_over_with_increasing_indices() {
    let dir = tempfile::tempdir().unwrap();
    gray8(0).save(dir.path().join("a.png")).unwrap();
    gray8(50).save(dir.path().join("b.png")).unwrap();
    let mut camera = ReplayCamera::open(dir.path()).unwrap().looping(true);
    let mut frame = empty_frame();
    for index in 0..5u64 {
        camera.grab(&mut frame).unwrap();
        assert_eq!(frame.info.index, index);
        let base = if index % 2 == 0 { 0 } else { 50 };
        assert_eq!(gray8_samples(&frame), gray8(base).into_raw());
    }
}

#[test]
fn timestamps_are_index_over_fps_and_pixel_size_is_set() {
    let dir = tempfile::tempdir().unwrap();
    for frame_index in 0..4 {
        write_valid_png(&dir.path().join(format!("f{frame_index}.png")));
    }
    let pixel_size = PixelSize { um_per_px: 0.65 };
    let mut camera = ReplayCamera::open(dir.path())
        .unwrap()
        .with_fps(8.0)
        .unwrap()
        .with_pixel_size(pixel_size);
    assert_eq!(camera.format().fps, 8.0);
    let mut frame = empty_frame();
    for index in 0..4u64 {
        camera.grab(&mut frame).unwrap();
        assert_eq!(frame.info.index, index);
        assert_eq!(frame.info.timestamp.nanos, index * 125_000_000);
        assert_eq!(frame.info.pixel_size, Some(pixel_size));
    }

    let default = grab(&mut ReplayCamera::open(dir.path()).unwrap());
    assert_eq!(default.info.pixel_size, None);
    let mut camera = ReplayCamera::open(dir.path()).unwrap();
    assert_eq!(camera.format().fps, 30.0);
    camera.seek(3).unwrap();
    assert_eq!(grab(&mut camera).info.timestamp.nanos, 100_000_000);
}

#[test]
fn invalid_fps_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    write_valid_png(&dir.path().join("a.png"));
    for fps in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let e = ReplayCamera::open(dir.path()).unwrap().with_fps(fps).unwrap_err();
        assert_eq!(e.kind(), RigErrorKind::InvalidCommand, "{fps}");
    }
}

#[test]
fn seek_moves_the_next_grab_and_refuses_out_of_range() {
    let dir = tempfile::tempdir().unwrap();
    for (name, base) in [("f0.png", 0), ("f1.png", 10), ("f2.png", 20)] {
        gray8(base).save(dir.path().join(name)).unwrap();
    }
    let mut camera = ReplayCamera::open(dir.path()).unwrap();
    camera.seek(2).unwrap();
    assert_eq!(camera.position(), 2);
    let frame = grab(&mut camera);
    assert_eq!(
        (frame.info.index, gray8_samples(&frame)),
        (2, gray8(20).into_raw())
    );
    camera.seek(0).unwrap();
    assert_eq!(gray8_samples(&grab(&mut camera)), gray8(0).into_raw());

    let e = camera.seek(3).unwrap_err();
    assert!(matches!(e, RigError::InvalidCommand { .. }), "{e:?}");
    assert_eq!(camera.position(), 1);
}

/// The address of a frame's samples, to check that grabs refill rather than reallocate.
fn sample_address(frame: &Frame) -> usize {
    match frame.pixels() {
        Pixels::Gray8(v) | Pixels::Rgb8(v) => v.as_ptr() as usize,
        Pixels::Gray16(v) => v.as_ptr() as usize,
    }
}

#[test]
fn frame_buffer_is_reused_across_grabs() {
    // One folder per decoding path: in place (8-bit grey), via the camera's scratch buffer
    // (16-bit grey, RGBA).
    let root = tempfile::tempdir().unwrap();
    for kind in ["gray8", "gray16", "rgba"] {
        let dir = root.path().join(kind);
        std::fs::create_dir(&dir).unwrap();
        for frame_index in 0..3u8 {
            let path = dir.join(format!("f{frame_index}"));
            match kind {
                "gray8" => gray8(frame_index).save(path.with_extension("png")),
                "gray16" => gray16(frame_index.into()).save(path.with_extension("tif")),
                _ => RgbaImage::from_pixel(WIDTH, HEIGHT, Rgba([frame_index, 2, 3, 4]))
                    .save(path.with_extension("png")),
            }
            .unwrap();
        }
        let mut camera = ReplayCamera::open(&dir).unwrap();
        let mut frame = grab(&mut camera);
        let first = sample_address(&frame);
        for _ in 0..2 {
            camera.grab(&mut frame).unwrap();
            assert_eq!(sample_address(&frame), first, "{kind}");
        }
    }
}
