//! `--record` and `micromanip replay`: a recorded run replays to the same tip estimates on the
//! same build, and a recording whose frames changed is reported as differing, with a non-zero
//! exit and a `FAILED` marker, from the frame that changed on.

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

mod common;

use std::path::Path;

use common::{micromanip, stderr};

fn report(folder: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(folder.join("report.json")).unwrap()).unwrap()
}

#[test]
fn a_recorded_track_replays_identically_and_a_changed_frame_is_found() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let o = micromanip(&[
        "track",
        "--sim",
        "dfts",
        "--seed",
        "5",
        "--count",
        "60",
        "--record",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let frames = run.join("record/frames");
    let mut names: Vec<_> = std::fs::read_dir(&frames)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    names.sort();
    // The motion cue's seek comes before the 60 tracked frames.
    let grabbed = report(&run)["frames"].as_u64().unwrap();
    assert!(grabbed > 60, "{grabbed}");
    assert_eq!(
        names.len() as u64,
        grabbed,
        "one lossless frame per grabbed frame"
    );
    let events = std::fs::read_to_string(run.join("record/events.jsonl")).unwrap();
    assert!(
        events.lines().count() > 60,
        "frames, tips, commands: {}",
        events.len()
    );

    let same = dir.path().join("same");
    let o = micromanip(&["replay", run.to_str().unwrap(), "--out", same.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r = report(&same);
    assert!(r["compared"].as_u64().unwrap() >= 50, "{r}");
    assert_eq!(r["compared"], r["identical"], "{r}");
    assert_eq!(r["max_distance_px"], 0.0, "{r}");
    assert!(!same.join("FAILED").exists());
    let csv = std::fs::read_to_string(same.join("replay.csv")).unwrap();
    assert_eq!(csv.lines().count() as u64, r["compared"].as_u64().unwrap() + 1);

    // Frame 40 of the recording shifted 6 px right: the tracker follows the shifted tip there.
    let changed = 40;
    let path = &names[changed];
    let image = image::open(path).unwrap();
    let (w, h) = (image.width(), image.height());
    let src = image.as_bytes();
    let mut dst = src.to_vec();
    let row = src.len() / h as usize;
    let shift = 6 * row / w as usize;
    for y in 0..h as usize {
        dst[y * row + shift..(y + 1) * row].copy_from_slice(&src[y * row..(y + 1) * row - shift]);
    }
    image::save_buffer(path, &dst, w, h, image.color()).unwrap();
    let differs = dir.path().join("differs");
    let o = micromanip(&[
        "replay",
        run.to_str().unwrap(),
        "--out",
        differs.to_str().unwrap(),
    ]);
    assert!(
        !o.status.success(),
        "a changed recording must not replay as a success"
    );
    assert!(
        stderr(&o).contains("differs from the recording"),
        "{}",
        stderr(&o)
    );
    assert!(differs.join("FAILED").exists());
    let r = report(&differs);
    let first = r["first_difference"].as_u64().unwrap();
    assert!(
        (changed as u64..changed as u64 + 2).contains(&first),
        "first difference at frame {first}, the changed frame is {changed}: {r}"
    );
    assert!(r["max_distance_px"].as_f64().unwrap() > 1.0, "{r}");

    // A frame that is not an image any more: the error names it, and nothing looks complete.
    std::fs::write(&names[10], b"not a png").unwrap();
    let broken = dir.path().join("broken");
    let o = micromanip(&["replay", run.to_str().unwrap(), "--out", broken.to_str().unwrap()]);
    assert!(!o.status.success());
    let name = names[10].file_name().unwrap().to_str().unwrap();
    assert!(stderr(&o).contains(name), "{}", stderr(&o));
    assert!(!broken.join("report.json").exists());

    // A folder without a recording says how to make one.
    let o = micromanip(&[
        "replay",
        same.to_str().unwrap(),
        "--out",
        dir.path().join("x").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--record"), "{}", stderr(&o));
}
