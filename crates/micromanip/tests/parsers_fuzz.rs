//! "Fuzz over bytes" for every file parser a user's file reaches (issue 19): arbitrary and
//! mutated bytes never panic; each parser returns a value or an error, and an error names the
//! file. Seeds are valid files, mutated by flipping, inserting and cutting bytes, plus raw
//! random bytes. A few hundred cases per parser, well under a second each.
#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

use std::fs;
use std::path::Path;

use micromanip::input::{read_frame, read_labels};
use proptest::prelude::*;

/// Cases per parser: enough to reach the header and body branches, fast in the ci profile.
const CASES: u32 = 256;

fn config() -> ProptestConfig {
    ProptestConfig {
        cases: CASES,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

/// An edit applied to a seed file.
#[derive(Debug, Clone)]
enum Edit {
    Flip(usize, u8),
    Insert(usize, Vec<u8>),
    Cut(usize, usize),
    Truncate(usize),
}

fn edits() -> impl Strategy<Value = Vec<Edit>> {
    let edit = prop_oneof![
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Edit::Flip(i, b)),
        (any::<usize>(), prop::collection::vec(any::<u8>(), 1..8)).prop_map(|(i, v)| Edit::Insert(i, v)),
        (any::<usize>(), 1usize..16).prop_map(|(i, n)| Edit::Cut(i, n)),
        any::<usize>().prop_map(Edit::Truncate),
    ];
    prop::collection::vec(edit, 1..6)
}

fn mutate(seed: &[u8], edits: &[Edit]) -> Vec<u8> {
    let mut v = seed.to_vec();
    for e in edits {
        let n = v.len().max(1);
        match e {
            Edit::Flip(i, b) => {
                if !v.is_empty() {
                    let i = i % v.len();
                    v[i] ^= b | 1;
                }
            }
            Edit::Insert(i, bytes) => {
                let i = i % (v.len() + 1);
                v.splice(i..i, bytes.iter().copied());
            }
            Edit::Cut(i, k) => {
                let i = i % n;
                let end = (i + k).min(v.len());
                if i < end {
                    v.drain(i..end);
                }
            }
            Edit::Truncate(i) => v.truncate(i % n),
        }
    }
    v
}

/// Mutated seeds, or (one case in four) raw random bytes.
fn bytes_from(seeds: Vec<Vec<u8>>) -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        3 => (prop::sample::select(seeds), edits()).prop_map(|(s, e)| mutate(&s, &e)),
        1 => prop::collection::vec(any::<u8>(), 0..256),
    ]
}

fn text_from(seeds: &[&str]) -> impl Strategy<Value = Vec<u8>> {
    bytes_from(seeds.iter().map(|s| s.as_bytes().to_vec()).collect())
}

/// Writes `bytes` to a file named `name` in a fresh folder and runs `parse` on it; an error
/// must name the file.
fn on_file<T>(
    name: &str,
    bytes: &[u8],
    parse: impl FnOnce(&Path) -> anyhow::Result<T>,
) -> Result<(), TestCaseError> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(name);
    fs::write(&path, bytes).unwrap();
    if let Err(e) = parse(&path) {
        let message = format!("{e:#}");
        prop_assert!(
            message.contains(name),
            "the error does not name {name}: {message}"
        );
    }
    Ok(())
}

fn encoded(format: image::ImageFormat, image: image::DynamicImage) -> Vec<u8> {
    let mut out = std::io::Cursor::new(Vec::new());
    image.write_to(&mut out, format).unwrap();
    out.into_inner()
}

fn image_seeds() -> Vec<Vec<u8>> {
    let grey = image::DynamicImage::ImageLuma8(image::GrayImage::from_fn(9, 7, |x, y| {
        image::Luma([(x * 20 + y) as u8])
    }));
    let grey16 = image::DynamicImage::ImageLuma16(image::ImageBuffer::from_fn(6, 5, |x, y| {
        image::Luma([(x * 900 + y) as u16])
    }));
    let rgb = image::DynamicImage::ImageRgb8(image::RgbImage::from_fn(8, 8, |x, y| {
        image::Rgb([x as u8 * 30, y as u8 * 30, 7])
    }));
    vec![
        encoded(image::ImageFormat::Png, grey.clone()),
        encoded(image::ImageFormat::Png, grey16.clone()),
        encoded(image::ImageFormat::Png, rgb.clone()),
        encoded(image::ImageFormat::Tiff, grey),
        encoded(image::ImageFormat::Tiff, grey16),
        encoded(image::ImageFormat::Jpeg, rgb),
    ]
}

/// A valid calibration file (0.2 µm/px).
const CALIB: &str = "format_version = 1\nmethod = \"AFFINE\"\ndate = \"2024-05-01T10:00:00Z\"\npoints = 12\n\
inliers = 12\nmagnification = 32.0\num_per_px = 0.2\nmeasured_um_per_px = 0.2\nrobot_z_um = 100.0\n\
[robot_from_image]\nmatrix = [[0.2, 0.0], [0.0, 0.2]]\ntranslation = [0.0, 0.0]\n\
[image_from_robot]\nmatrix = [[5.0, 0.0], [0.0, 5.0]]\ntranslation = [0.0, 0.0]\n\
[residuals_um]\ncount = 12\nmean = 0.1\nmedian = 0.1\nq1 = 0.05\nq3 = 0.15\nmin = 0.0\nmax = 0.3\nrms = 0.12\n";

/// Rig files as docs/hardware.md describes them.
const RIGS: [&str; 2] = [
    "pixel_size_um = 0.203\nmagnification = 32\ntool = \"steel\"\n[camera]\nkind = \"replay\"\npath = \"frames\"\nfps = 30\n\
[manipulator]\nkind = \"sensapex\"\naddress = \"169.254.55.1\"\ndev_id = 1\n[focus]\nkind = \"none\"\n\
[limits]\nmin_um = [9000, 9000, 9000]\nmax_um = [11000, 11000, 10500]\nmax_speed_um_per_s = 500\n",
    "[camera]\nkind = \"sim\"\nscene = \"dfts\"\n[manipulator]\nkind = \"sutter\"\nfake = true\n\
[limits]\nmin_um = [0, 0, 0]\nmax_um = [10, 10, 10]\nmax_speed_um_per_s = 100\n",
];

proptest! {
    #![proptest_config(config())]

    #[test]
    fn image_loader_never_panics(bytes in bytes_from(image_seeds())) {
        on_file("frame.png", &bytes, |p| read_frame(p).map(|_| ()))?;
    }

    #[test]
    fn label_images_never_panic(bytes in bytes_from(image_seeds())) {
        on_file("labels.tif", &bytes, |p| read_labels(p).map(|_| ()))?;
    }

    #[test]
    fn replay_sequences_never_panic(first in bytes_from(image_seeds()), second in bytes_from(image_seeds())) {
        let dir = tempfile::tempdir().unwrap();
        fs::write(dir.path().join("a.png"), &first).unwrap();
        fs::write(dir.path().join("b.jpg"), &second).unwrap();
        if let Ok(mut camera) = mm_rig::ReplayCamera::open(dir.path()) {
            let mut frame = mm_core::Frame::new(1, 1, mm_core::PixelFormat::Gray8).unwrap();
            for _ in 0..3 {
                let _ = mm_rig::Camera::grab(&mut camera, &mut frame);
            }
        }
    }

    #[test]
    fn sim_configs_never_panic(bytes in text_from(&[
        "[camera]\nwidth_px = 320\nheight_px = 256\n",
        "[manipulator]\nstart_focus_offset_um = 5.0\n[optics]\nmagnification = 40.0\n",
        "seed = 3\n[specimen]\nkind = \"blank\"\n",
    ]), scene in prop::sample::select(mm_sim::Scene::ALL.to_vec())) {
        let text = String::from_utf8_lossy(&bytes);
        let _ = mm_sim::SimConfig::from_toml_str(scene, &text);
        let _ = mm_sim::embryo::EmbryoConfig::from_toml_str(&text);
    }

    #[test]
    fn calibration_files_never_panic(bytes in text_from(&[CALIB])) {
        on_file("calib.toml", &bytes, |p| mm_calib::CalibrationFile::load(p).map(|_| ()).map_err(anyhow::Error::from))?;
    }

    #[test]
    fn click_csvs_never_panic(bytes in text_from(&["outline,x_px,y_px\n1,10,10\n1,20,10\n1,15,20\n", "x_px,outline,y_px,note\n3,1,4,a\n5,1,9,b\n"])) {
        on_file("clicks.csv", &bytes, |p| micromanip::plan_cmd::read_clicks(p).map(|_| ()))?;
    }

    #[test]
    fn displacement_csvs_never_panic(bytes in text_from(&["d_um\n0\n10\n20\n", "frame,d_um\n0,-50\n1,0\n# note\n2,10\n"])) {
        on_file("d.csv", &bytes, |p| micromanip::deform_cmd::read_displacements(p).map(|_| ()))?;
    }

    #[test]
    fn path_csvs_and_svgs_never_panic(
        csv in text_from(&["x_px,y_px\n10,10\n50,10\n50,50\n", "x_um,y_um\n0,0\n100,0\n"]),
        svg in text_from(&[
            "<svg xmlns=\"http://www.w3.org/2000/svg\"><path d=\"M 10 10 L 50 10 C 60 20 60 40 50 50 Z\"/></svg>",
            "<svg><polyline points=\"1,1 20,1 20,20\"/><rect x=\"3\" y=\"3\" width=\"9\" height=\"4\"/></svg>",
        ]),
    ) {
        on_file("path.csv", &csv, |p| micromanip::dfts::path_file::read(p).map(|_| ()))?;
        on_file("path.svg", &svg, |p| micromanip::dfts::path_file::read(p).map(|_| ()))?;
    }

    #[test]
    fn rig_files_never_panic(bytes in text_from(&RIGS)) {
        let text = String::from_utf8_lossy(&bytes);
        let _ = micromanip::rigs::file::RigFile::parse(&text, Path::new("rig.toml"));
    }
}

/// The seeds are valid files, so the mutations start from inputs that reach every parser's
/// body, not just its first check.
#[test]
fn the_seeds_parse() {
    mm_calib::CalibrationFile::from_toml_str(CALIB, Path::new("calib.toml")).unwrap();
    for rig in RIGS {
        micromanip::rigs::file::RigFile::parse(rig, Path::new("rig.toml")).unwrap();
    }
    mm_sim::SimConfig::from_toml_str(
        mm_sim::Scene::Tissue,
        "[camera]\nwidth_px = 320\nheight_px = 256\n",
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    for (i, seed) in image_seeds().iter().enumerate() {
        let path = dir.path().join(format!("seed{i}"));
        fs::write(&path, seed).unwrap();
        read_frame(&path).unwrap();
    }
}
