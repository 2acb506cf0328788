//! Golden frame hashes: the rendering of every scene, pinned. A change to the simulator that
//! changes its frames fails here; if the change is intended, regenerate with
//! `MM_REGENERATE=1 cargo test --profile ci -p mm-sim --test golden` and commit the file, so
//! recorded data sets stay reproducible from (seed, config, version).

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

mod common;

use common::{grab_hashes, small};
use mm_sim::{Scene, Simulator};

const GOLDEN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/golden_frame_hashes.txt");

#[test]
fn frames_match_the_golden_hashes() {
    let mut text = String::new();
    for scene in Scene::ALL {
        let hashes = grab_hashes(&Simulator::new(small(scene, 256, 192), 11).unwrap(), 3);
        let line: Vec<String> = hashes.iter().map(|h| format!("{h:016x}")).collect();
        text.push_str(&format!("{} {}\n", scene.name(), line.join(" ")));
    }
    if std::env::var_os("MM_REGENERATE").is_some() {
        std::fs::write(GOLDEN, &text).unwrap();
        return;
    }
    let golden = std::fs::read_to_string(GOLDEN).expect("golden file missing: run with MM_REGENERATE=1");
    assert_eq!(
        text, golden,
        "frames changed; if intended, regenerate with MM_REGENERATE=1"
    );
}
