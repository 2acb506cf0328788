//! Per-frame failures are values and the run goes on: a frame without pipette or embryo, a
//! snake that collapses onto a much smaller object; the next good frame starts afresh from the
//! Hough circle. Timings come from the injected clock.
#![allow(clippy::unwrap_used)]

use std::sync::atomic::{AtomicU64, Ordering};

use mm_core::{Clock, Frame, ImageView, PixelFormat, Timestamp};
use mm_deform::{DeformError, DeformTracker, FrameResult, TrackerConfig};
use mm_sim::embryo::{EmbryoConfig, EmbryoScene};

fn track<C: Clock>(tracker: &mut DeformTracker<C>, scene: &mut EmbryoScene, d: f64) -> FrameResult {
    let mut frame = Frame::new(1, 1, PixelFormat::Gray8).unwrap();
    scene.render(d, &mut frame);
    tracker.process(frame.gray8().unwrap(), d)
}

#[test]
fn a_blank_frame_fails_and_the_next_frame_restarts() {
    let mut scene = EmbryoScene::new(EmbryoConfig::default(), 4).unwrap();
    let mut tracker = DeformTracker::new(TrackerConfig::default()).unwrap();
    for d in [-40.0, 0.0, 10.0] {
        let r = track(&mut tracker, &mut scene, d);
        assert!(r.is_ok(), "{:?}", r.failures);
    }
    let blank = vec![190u8; 1280 * 1024];
    let r = tracker.process(ImageView::from_slice(&blank, 1280, 1024, 1).unwrap(), 20.0);
    assert!(r.contour_px.is_empty() && r.dimple.is_none());
    assert!(
        r.failures
            .iter()
            .any(|e| matches!(e, DeformError::PipetteNotFound { .. })),
        "{:?}",
        r.failures
    );
    assert!(
        r.failures
            .iter()
            .any(|e| matches!(e, DeformError::NoEmbryo { .. })),
        "{:?}",
        r.failures
    );
    let r = track(&mut tracker, &mut scene, 30.0);
    assert!(r.restarted && r.circle.is_some(), "{r:?}");
    assert!(r.is_ok() && r.dimple.is_some(), "{:?}", r.failures);
}

#[test]
fn a_much_smaller_embryo_loses_the_snake_and_the_next_frame_restarts() {
    let mut scene = EmbryoScene::new(EmbryoConfig::default(), 5).unwrap();
    let mut small_config = EmbryoConfig::default();
    small_config.embryo.radius_um *= 0.5;
    let mut small = EmbryoScene::new(small_config, 5).unwrap();
    let mut tracker = DeformTracker::new(TrackerConfig::default()).unwrap();
    for d in [-40.0, -20.0] {
        assert!(track(&mut tracker, &mut scene, d).is_ok());
    }
    let r = track(&mut tracker, &mut small, -20.0);
    // The old contour finds no rim where it is (or shrinks onto the new embryo and collapses).
    assert!(
        r.failures.iter().any(|e| matches!(
            e,
            DeformError::RimLost { .. } | DeformError::SnakeCollapsed { .. }
        )),
        "{:?}",
        r.failures
    );
    let r = track(&mut tracker, &mut small, -20.0);
    assert!(r.restarted && r.is_ok(), "{:?}", r.failures);
}

/// A clock that moves 1 µs on every reading.
#[derive(Debug, Default)]
struct TickClock(AtomicU64);

impl Clock for TickClock {
    fn now(&self) -> Timestamp {
        Timestamp::from_nanos(self.0.fetch_add(1000, Ordering::SeqCst))
    }
}

#[test]
fn step_timings_come_from_the_injected_clock_and_add_up() {
    let mut scene = EmbryoScene::new(EmbryoConfig::default(), 6).unwrap();
    let mut tracker = DeformTracker::with_clock(TrackerConfig::default(), TickClock::default()).unwrap();
    for d in [-40.0, 0.0] {
        let r = track(&mut tracker, &mut scene, d);
        let t = r.timings;
        assert_eq!(
            t.pipette_ns + t.enhance_ns + t.track_ns + t.dimple_ns,
            t.total_ns,
            "{t:?}"
        );
        assert!(
            t.total_ns % 1000 == 0 && t.pipette_ns > 0 && t.enhance_ns > 0,
            "{t:?}"
        );
    }
}

#[test]
fn an_area_drop_beyond_the_limit_is_a_collapsed_snake() {
    // The dimple takes area off the embryo; with a limit just under 1 that drop is a collapse.
    let mut scene = EmbryoScene::new(EmbryoConfig::default(), 7).unwrap();
    let config = TrackerConfig {
        collapse_area_ratio: 0.995,
        ..TrackerConfig::default()
    };
    let mut tracker = DeformTracker::new(config).unwrap();
    assert!(track(&mut tracker, &mut scene, 0.0).is_ok());
    let r = track(&mut tracker, &mut scene, 200.0);
    assert!(
        r.failures
            .iter()
            .any(|e| matches!(e, DeformError::SnakeCollapsed { area_ratio, .. } if *area_ratio < 0.995)),
        "{:?}",
        r.failures
    );
    assert!(track(&mut tracker, &mut scene, 200.0).restarted);
}
