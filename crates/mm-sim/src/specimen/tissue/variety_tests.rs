//! Tests of the specimen varieties: architectures, stain, thickness, folds.
//!
//! Small views (480×384 at 0.4 µm/px, 192×154 µm) keep them to a few seconds; the cell sizes
//! are the survey presets' (`crates/micromanip/tests/data/varieties`).

use super::*;

const WIDTH: usize = 480;
const HEIGHT: usize = 384;
const UM_PER_PX: f64 = 0.4;

fn params(architecture: Architecture) -> TissueParams {
    let (d_min, d_max) = match architecture {
        Architecture::Epithelium => (20.0, 50.0),
        Architecture::Stroma => (11.0, 18.0),
        Architecture::Loose => (12.0, 26.0),
    };
    TissueParams {
        architecture,
        cell_diameter_min_um: d_min,
        cell_diameter_max_um: d_max,
        ..TissueParams::default()
    }
}

fn generate(p: &TissueParams, thickness_um: f64, seed: u64) -> SpecimenImage {
    generate_tissue(
        p,
        thickness_um,
        WIDTH,
        HEIGHT,
        UM_PER_PX,
        &mut SimRng::new(seed, 1),
    )
}

const ALL: [Architecture; 3] = [
    Architecture::Epithelium,
    Architecture::Stroma,
    Architecture::Loose,
];

/// Pixels reached by a 4-connected flood fill from `first` within its label.
fn flood(labels: &[u32], width: usize, first: usize) -> usize {
    let (id, height) = (labels[first], labels.len() / width);
    let mut seen = vec![false; labels.len()];
    let (mut stack, mut reached) = (vec![first], 0);
    seen[first] = true;
    while let Some(i) = stack.pop() {
        reached += 1;
        let (x, y) = (i % width, i / width);
        for (ok, j) in [
            (x > 0, i.wrapping_sub(1)),
            (x + 1 < width, i + 1),
            (y > 0, i.wrapping_sub(width)),
            (y + 1 < height, i + width),
        ] {
            if ok && !seen[j] && labels[j] == id {
                seen[j] = true;
                stack.push(j);
            }
        }
    }
    reached
}

/// `sqrt(λ_max / λ_min)` of the covariance of the cell's pixel positions.
fn moment_aspect(labels: &[u32], width: usize, id: u32) -> f64 {
    let points: Vec<(f64, f64)> = (0..labels.len())
        .filter(|&i| labels[i] == id)
        .map(|i| ((i % width) as f64, (i / width) as f64))
        .collect();
    let n = points.len() as f64;
    let (mx, my) = points
        .iter()
        .fold((0.0, 0.0), |(a, b), (x, y)| (a + x / n, b + y / n));
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for (x, y) in &points {
        sxx += (x - mx).powi(2) / n;
        syy += (y - my).powi(2) / n;
        sxy += (x - mx) * (y - my) / n;
    }
    let (mean, root) = (0.5 * (sxx + syy), (0.25 * (sxx - syy).powi(2) + sxy * sxy).sqrt());
    ((mean + root) / (mean - root).max(1e-9)).sqrt()
}

/// Mean over the selected pixels of the optical density `−ln T` averaged over R, G, B.
fn mean_od(image: &SpecimenImage, select: impl Fn(usize) -> bool) -> f64 {
    let (mut sum, mut count) = (0.0, 0usize);
    for i in (0..image.labels.len()).filter(|&i| select(i)) {
        sum += image.transmittance_rgb[3 * i..3 * i + 3]
            .iter()
            .map(|t| -f64::from(*t).ln())
            .sum::<f64>()
            / 3.0;
        count += 1;
    }
    assert!(count > 0, "no pixel selected");
    sum / count as f64
}

/// Share of pixels that are nearly clear glass (mean transmittance above 0.85).
fn clear_share(image: &SpecimenImage) -> f64 {
    let clear = image
        .transmittance_rgb
        .chunks_exact(3)
        .filter(|t| t.iter().sum::<f32>() / 3.0 > 0.85)
        .count();
    clear as f64 / (image.width * image.height) as f64
}

#[test]
fn every_architecture_gives_single_region_labels_that_match_truth_and_matter() {
    for architecture in ALL {
        for (seed, folds) in [(1, 0), (2, 0), (3, 1)] {
            let p = TissueParams {
                fold_count: folds,
                ..params(architecture)
            };
            let image = generate(&p, REFERENCE_THICKNESS_UM, seed);
            let what = format!("{architecture:?} seed {seed}, {folds} folds");
            assert!(image.cells.len() >= 3, "{what}: {} cells", image.cells.len());
            assert!(
                image
                    .transmittance_rgb
                    .iter()
                    .all(|t| t.is_finite() && *t > 0.0 && *t <= 1.0),
                "{what}: transmittance outside (0, 1]"
            );
            assert_eq!(image.matter.len(), image.labels.len());
            for (k, cell) in image.cells.iter().enumerate() {
                assert_eq!(cell.id as usize, k + 1, "{what}");
                let first = image.labels.iter().position(|&l| l == cell.id).unwrap();
                assert_eq!(
                    flood(&image.labels, WIDTH, first),
                    cell.area_px,
                    "{what}: cell {} is not one 4-connected region",
                    cell.id
                );
            }
            for (label, matter) in image.labels.iter().zip(&image.matter) {
                assert_eq!(
                    *label != 0,
                    *matter == Matter::Cell,
                    "{what}: label {label}, {matter:?}"
                );
            }
            if architecture != Architecture::Epithelium {
                // Bodies keep a gap: no two cells share a border.
                for i in 0..image.labels.len() {
                    let (a, x) = (image.labels[i], i % WIDTH);
                    for j in [i + 1, i + WIDTH] {
                        let b = image.labels.get(j).copied().unwrap_or(0);
                        let neighbour = j == i + WIDTH || x + 1 < WIDTH;
                        assert!(
                            !(neighbour && a != 0 && b != 0 && a != b),
                            "{what}: cells {a} and {b} touch"
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn stroma_cells_are_elongated_and_epithelial_cells_are_not() {
    let mean_aspect = |architecture: Architecture| {
        let image = generate(&params(architecture), REFERENCE_THICKNESS_UM, 4);
        let aspects: Vec<f64> = image
            .cells
            .iter()
            .filter(|c| !c.touches_border && c.area_px > 100)
            .map(|c| moment_aspect(&image.labels, WIDTH, c.id))
            .collect();
        assert!(
            aspects.len() >= 5,
            "{architecture:?}: {} inner cells",
            aspects.len()
        );
        aspects.iter().sum::<f64>() / aspects.len() as f64
    };
    let (stroma, epithelium) = (
        mean_aspect(Architecture::Stroma),
        mean_aspect(Architecture::Epithelium),
    );
    assert!(stroma > 2.5, "stroma: mean aspect {stroma:.2}");
    assert!(epithelium < 1.6, "epithelium: mean aspect {epithelium:.2}");
}

#[test]
fn loose_tissue_has_the_most_clear_area() {
    let share = |architecture: Architecture| {
        (5..7)
            .map(|seed| clear_share(&generate(&params(architecture), REFERENCE_THICKNESS_UM, seed)))
            .sum::<f64>()
            / 2.0
    };
    let (epithelium, stroma, loose) = (
        share(Architecture::Epithelium),
        share(Architecture::Stroma),
        share(Architecture::Loose),
    );
    assert!(
        loose > epithelium + 0.2 && loose > stroma + 0.2,
        "clear share: loose {loose:.2}, epithelium {epithelium:.2}, stroma {stroma:.2}"
    );
}

#[test]
fn red_cells_are_unlabelled_red_and_distinct_from_cells() {
    let image = generate(&params(Architecture::Loose), REFERENCE_THICKNESS_UM, 7);
    let red: Vec<usize> = (0..image.matter.len())
        .filter(|&i| image.matter[i] == Matter::RedCell)
        .collect();
    // At least a few 7 µm discs (38 px² each at 0.4 µm/px) in view.
    assert!(red.len() > 5 * 38, "{} red-cell pixels", red.len());
    assert!(red.iter().all(|&i| image.labels[i] == 0));
    let mean = |c: usize| {
        red.iter()
            .map(|&i| f64::from(image.transmittance_rgb[3 * i + c]))
            .sum::<f64>()
            / red.len() as f64
    };
    let (r, g, b) = (mean(0), mean(1), mean(2));
    assert!(r > 1.5 * g && r > b, "red cells not red: {r:.2} {g:.2} {b:.2}");
    // The other architectures have none.
    for architecture in [Architecture::Epithelium, Architecture::Stroma] {
        let image = generate(&params(architecture), REFERENCE_THICKNESS_UM, 7);
        assert!(!image.matter.contains(&Matter::RedCell), "{architecture:?}");
    }
}

#[test]
fn optical_density_scales_with_stain_strength_and_thickness() {
    for architecture in ALL {
        let od = |strength: f64, thickness_um: f64| {
            let p = TissueParams {
                stain_strength: strength,
                ..params(architecture)
            };
            let image = generate(&p, thickness_um, 8);
            let tissue = mean_od(&image, |i| image.labels[i] != 0);
            let glass = mean_od(&image, |i| image.matter[i] == Matter::Clear);
            (tissue, glass)
        };
        let ((half, glass), (one, _), (one_and_half, _)) = (od(0.5, 5.0), od(1.0, 5.0), od(1.5, 5.0));
        // Linear in the strength (the neutral densities do not scale), and steeply so.
        let curvature = (one_and_half - 2.0 * one + half).abs();
        assert!(
            curvature < 0.01 * one,
            "{architecture:?}: {half:.3} {one:.3} {one_and_half:.3}"
        );
        assert!(
            one_and_half > 1.8 * half,
            "{architecture:?}: {half:.3} → {one_and_half:.3}"
        );
        // Everything the tissue absorbs doubles with the thickness; the glass stays.
        let (thick, thick_glass) = od(1.0, 10.0);
        // The paraffin's density (its faint texture averages out).
        let paraffin = TissueParams::default().paraffin_od;
        let ratio = (thick - paraffin) / (one - paraffin);
        assert!(
            (ratio - 2.0).abs() < 0.02,
            "{architecture:?}: thickness ratio {ratio:.3}"
        );
        // Clear epithelial pixels are bare glass (in stroma and loose tissue some hold a trace
        // of fibres, which scales too).
        if architecture == Architecture::Epithelium {
            assert_eq!(thick_glass, glass);
        }
        let (thin, _) = od(1.0, 3.0);
        assert!(
            ((thin - paraffin) / (one - paraffin) - 0.6).abs() < 0.02,
            "{architecture:?}"
        );
    }
}

#[test]
fn stain_hue_moves_the_balance_between_haematoxylin_and_eosin() {
    let ratio = |hue: f64| {
        let p = TissueParams {
            stain_hue: hue,
            ..params(Architecture::Epithelium)
        };
        let image = generate(&p, REFERENCE_THICKNESS_UM, 9);
        // Red absorbs haematoxylin much more than eosin; green absorbs both.
        let mean = |c: usize| {
            image
                .labels
                .iter()
                .enumerate()
                .filter(|(_, l)| **l != 0)
                .map(|(i, _)| -f64::from(image.transmittance_rgb[3 * i + c]).ln())
                .sum::<f64>()
        };
        mean(0) / mean(1)
    };
    let (pink, neutral, purple) = (ratio(-1.0), ratio(0.0), ratio(1.0));
    assert!(
        pink < neutral && neutral < purple,
        "{pink:.3} {neutral:.3} {purple:.3}"
    );
    assert!(purple > 1.5 * pink, "{pink:.3} {purple:.3}");
}

#[test]
fn a_fold_doubles_the_density_and_takes_the_labels_of_its_cells() {
    let p = params(Architecture::Epithelium);
    let flat = generate(&p, REFERENCE_THICKNESS_UM, 10);
    let folded = generate(
        &TissueParams {
            fold_count: 1,
            ..p.clone()
        },
        REFERENCE_THICKNESS_UM,
        10,
    );
    let band: Vec<bool> = folded.matter.iter().map(|m| *m == Matter::Fold).collect();
    let band_px = band.iter().filter(|&&b| b).count();
    assert!(band_px > WIDTH * 10, "{band_px} fold pixels");
    let glass = mean_od(&flat, |i| flat.matter[i] == Matter::Clear);
    let (before, after) = (
        mean_od(&flat, |i| band[i]) - glass,
        mean_od(&folded, |i| band[i]) - glass,
    );
    assert!((1.6..2.6).contains(&(after / before)), "{before:.3} → {after:.3}");
    // The fold comes last: outside it every cell is as it was, or lost to it whole.
    assert!(folded.cells.len() < flat.cells.len());
    for ((&label, &before), &in_band) in folded.labels.iter().zip(&flat.labels).zip(&band) {
        assert!(label == 0 || before != 0);
        assert!(!(in_band && label != 0));
    }
}

#[test]
fn varieties_are_deterministic_per_seed() {
    for architecture in [Architecture::Stroma, Architecture::Loose] {
        let p = TissueParams {
            fold_count: 1,
            ..params(architecture)
        };
        let (a, b, c) = (
            generate(&p, REFERENCE_THICKNESS_UM, 11),
            generate(&p, REFERENCE_THICKNESS_UM, 11),
            generate(&p, REFERENCE_THICKNESS_UM, 12),
        );
        assert_eq!(a.transmittance_rgb, b.transmittance_rgb);
        assert_eq!((&a.labels, &a.matter), (&b.labels, &b.matter));
        assert_ne!(a.labels, c.labels);
    }
}

#[test]
fn every_key_is_documented_with_its_value_in_order() {
    let p = TissueParams {
        architecture: Architecture::Loose,
        ..TissueParams::default()
    };
    let table = match toml::Value::try_from(&p) {
        Ok(toml::Value::Table(t)) => t,
        other => panic!("{other:?}"),
    };
    assert_eq!(table.len(), TissueParams::KEYS.len());
    for (doc, number) in TissueParams::KEYS.iter().zip(p.numbers()) {
        let value = &table[doc.key];
        match value {
            toml::Value::String(s) => assert!(doc.min.is_nan() && s == "loose", "{}", doc.key),
            toml::Value::Integer(i) => assert_eq!(*i as f64, number, "{}", doc.key),
            toml::Value::Float(f) => assert_eq!(*f, number, "{}", doc.key),
            other => panic!("{}: {other:?}", doc.key),
        }
    }
}

#[test]
fn new_ranges_are_refused_naming_the_key() {
    let bad = |edit: fn(&mut TissueParams)| {
        let mut p = TissueParams::default();
        edit(&mut p);
        p.validate().unwrap_err().key
    };
    assert_eq!(bad(|p| p.stain_strength = 1.6), "stain_strength");
    assert_eq!(bad(|p| p.stain_strength = 0.4), "stain_strength");
    assert_eq!(bad(|p| p.stain_hue = -1.5), "stain_hue");
    assert_eq!(bad(|p| p.fold_count = 6), "fold_count");
    assert_eq!(bad(|p| p.fold_width_um = 1.0), "fold_width_um");
    assert_eq!(bad(|p| p.red_cell_diameter_um = 12.0), "red_cell_diameter_um");
    assert_eq!(bad(|p| p.spindle_aspect_min = 7.0), "spindle_aspect_min");
    assert_eq!(bad(|p| p.lumen_diameter_min_um = 90.0), "lumen_diameter_min_um");
    assert_eq!(bad(|p| p.bundle_waviness = f64::NAN), "bundle_waviness");
}
