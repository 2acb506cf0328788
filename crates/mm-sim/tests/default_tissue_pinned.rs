//! The default tissue specimen, pinned: the ground-truth labels, the cell list and the first
//! frame of the tissue scene (the default architecture, stain and thickness) for a few seeds,
//! hashed. Adding specimen varieties must leave every existing config and seed rendering as
//! before; this fails if it does not. If a change is intended, regenerate with
//! `MM_REGENERATE=1 cargo test --profile ci -p mm-sim --test default_tissue_pinned` and commit
//! the file.

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

mod common;

use common::{grab_hashes, small};
use mm_sim::{Scene, SimConfig, Simulator};

const PINNED: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/data/default_tissue_hashes.txt"
);

/// FNV-1a over a byte stream.
fn fnv(bytes: impl IntoIterator<Item = u8>) -> u64 {
    bytes.into_iter().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

fn line(name: &str, config: SimConfig, seed: u64) -> String {
    let sim = Simulator::new(config, seed).unwrap();
    let truth = sim.ground_truth();
    let labels = fnv(truth.labels().iter().flat_map(|l| l.to_le_bytes()));
    let cells = fnv(format!("{:?}", truth.cells()).into_bytes());
    let frame = grab_hashes(&sim, 1)[0];
    format!(
        "{name} seed {seed}: {} cells, labels {labels:016x}, cells {cells:016x}, frame {frame:016x}\n",
        truth.cells().len()
    )
}

#[test]
fn default_tissue_labels_and_frames_are_unchanged() {
    let mut text = String::new();
    for seed in [1, 3, 11] {
        text += &line("320x256", small(Scene::Tissue, 320, 256), seed);
    }
    text += &line("1280x1024", SimConfig::for_scene(Scene::Tissue), 3);
    if std::env::var_os("MM_REGENERATE").is_some() {
        std::fs::write(PINNED, &text).unwrap();
        return;
    }
    let pinned = std::fs::read_to_string(PINNED).expect("pinned file missing: run with MM_REGENERATE=1");
    assert_eq!(
        text, pinned,
        "the default tissue specimen changed; if intended, regenerate with MM_REGENERATE=1"
    );
}
