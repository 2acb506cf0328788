//! Planning benchmarks: a field of 1,000 nucleus-like cells (star-shaped outlines of radius
//! 4–9 px on a jittered grid), margin 2 px and turning radius 3 px, as for the DSB2018 tiles.
//!
//! - `plan_1000_separated_cells`: 34 px apart, every cell is cut (the isolated construction,
//!   verification and ordering of 1,000 paths; 33,283 px of travel, a serpentine is ≈ 33,970).
//! - `plan_1000_crowded_cells`: 21 px apart, so neighbours' offsets overlap: 302 cut, mostly by
//!   the split construction, 698 refused as too close (`NeighbourTooClose`).
//! - `verify_1000_separated_cells`: the verifier alone on the separated plan.
//!
//! Measured (2 shared cores, load ≈ 4.9): medians 607 ms, 472 ms and 111 ms; CPU time of the
//! separated plan 0.59 s (`perf stat` task-clock over 10 iterations).
//!
//! Run: `CARGO_TARGET_DIR=/tmp/target-plan cargo bench -p mm-plan --bench bench_plan` (the
//! bench profile is the optimised release profile; one thread).

use std::f64::consts::TAU;

use mm_core::LabelImage;
use mm_plan::{plan, verify_plan, Plan, PlanParams, Selection};

fn main() {
    divan::main();
}

const COLUMNS: u32 = 40;
const ROWS: u32 = 25;
const SEED: u64 = 2018;

/// SplitMix64: small, fast and deterministic.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
    }
}

/// 1,000 star-shaped cells on a grid of `spacing` px, jittered by up to a tenth of it.
fn field(spacing: f64) -> LabelImage {
    let mut rng = Rng(SEED);
    let width = (spacing * (COLUMNS + 1) as f64) as u32;
    let height = (spacing * (ROWS + 1) as f64) as u32;
    let mut labels = LabelImage::zeros(width, height).expect("field size");
    for row in 0..ROWS {
        for column in 0..COLUMNS {
            let label = row * COLUMNS + column + 1;
            let cx = spacing * (column + 1) as f64 + rng.uniform(-0.1, 0.1) * spacing;
            let cy = spacing * (row + 1) as f64 + rng.uniform(-0.1, 0.1) * spacing;
            let radius = rng.uniform(4.0, 9.0);
            let harmonics = [
                (2.0, rng.uniform(0.0, 0.15), rng.uniform(0.0, TAU)),
                (3.0, rng.uniform(0.0, 0.1), rng.uniform(0.0, TAU)),
            ];
            let reach = (radius * 1.3).ceil() as i64;
            for y in cy as i64 - reach..=cy as i64 + reach {
                for x in cx as i64 - reach..=cx as i64 + reach {
                    let (dx, dy) = (x as f64 - cx, y as f64 - cy);
                    let angle = dy.atan2(dx);
                    let r = radius
                        * (1.0
                            + harmonics
                                .iter()
                                .map(|&(k, a, p)| a * (k * angle + p).cos())
                                .sum::<f64>());
                    if dx.hypot(dy) <= r {
                        labels.set(x as u32, y as u32, label);
                    }
                }
            }
        }
    }
    labels
}

fn params() -> PlanParams {
    PlanParams::new(2.0, 3.0)
}

fn planned(labels: &LabelImage) -> Plan {
    plan(labels, &Selection::All, &params(), None).expect("valid input")
}

#[divan::bench(sample_count = 10, sample_size = 1)]
fn plan_1000_separated_cells(bencher: divan::Bencher) {
    let labels = field(34.0);
    assert_eq!(planned(&labels).cuts.len(), 1000);
    bencher.bench(|| planned(divan::black_box(&labels)));
}

#[divan::bench(sample_count = 10, sample_size = 1)]
fn plan_1000_crowded_cells(bencher: divan::Bencher) {
    let labels = field(21.0);
    let p = planned(&labels);
    assert_eq!(p.cuts.len() + p.refused.len(), 1000);
    bencher.bench(|| planned(divan::black_box(&labels)));
}

#[divan::bench(sample_count = 10, sample_size = 1)]
fn verify_1000_separated_cells(bencher: divan::Bencher) {
    let labels = field(34.0);
    let p = planned(&labels);
    bencher.bench(|| verify_plan(divan::black_box(&labels), &p));
}
