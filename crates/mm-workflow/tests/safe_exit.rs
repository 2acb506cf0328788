//! The one safe exit, in every phase that moves the tool near the specimen: `dissect`'s
//! approach, lowering, cutting and lifting, and `dfts`'s servo. In each, a device fault, a stop
//! request and a failing observer end the run; the test asserts that the last commands are a
//! Stop and then a lift straight up, that the tool ends above the section (simulator truth),
//! that no command left the rig's limits, and that the report names the cause.
//!
//! The dissection runs at 320x256 with a 16 µm trial circle (no segmentation), so each run is
//! short; the phases and the exit are the same code as at full size.

#![allow(clippy::unwrap_used)] // test code: a panic is the failure report

use std::sync::{Arc, Mutex};

use mm_rig::{Command, MotionLimits, RigErrorKind};
use mm_sim::{Scene, SimConfig};
use mm_workflow::dfts::{run_dfts, DftsConfig, DftsPath, Vertices};
use mm_workflow::dissect::{run_dissect, DissectConfig, Trial};
use mm_workflow::event::{AbortCause, DeviceRole, Ending, Event};
use mm_workflow::sim::{sim_rig, Scheduled, SimAction};
use mm_workflow::{CancelToken, Disturbance, Observer, ObserverError, Observers, Phase, Run, Workflow};

/// Every event, in order.
#[derive(Clone, Default)]
struct Collect(Arc<Mutex<Vec<Event>>>);

impl Observer for Collect {
    fn name(&self) -> String {
        "collect".into()
    }
    fn on_event(&mut self, event: &Event) -> Result<(), ObserverError> {
        self.0.lock().unwrap().push(event.clone());
        Ok(())
    }
}

/// Fails as soon as the run enters `phase`.
struct FailIn(Phase);

impl Observer for FailIn {
    fn name(&self) -> String {
        "report writer".into()
    }
    fn on_event(&mut self, event: &Event) -> Result<(), ObserverError> {
        match event {
            Event::Phase { phase } if *phase == self.0 => Err(ObserverError::new("disk full: trace.csv")),
            _ => Ok(()),
        }
    }
}

/// Trips the cancel token before frame `frame` of `phase` (as a stop button would).
struct CancelAt {
    phase: Phase,
    frame: u64,
    token: CancelToken,
}

impl Disturbance for CancelAt {
    fn before_frame(&mut self, phase: Phase, frames_in_phase: u64) {
        if phase == self.phase && frames_in_phase == self.frame {
            self.token.cancel("the stop button");
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Kind {
    DeviceFault,
    Cancel,
    ObserverFailure,
}

/// Frames into the phase where the fault or the stop comes.
const AT_FRAME: u64 = 2;

fn commands(events: &[Event]) -> Vec<(Command, Option<Command>, bool)> {
    events
        .iter()
        .filter_map(|e| match e {
            Event::Command(c) => Some((c.requested, c.sent, c.accepted)),
            _ => None,
        })
        .collect()
}

/// The end of the run: the Stop, then a lift straight up (same x, y; higher z) that the
/// device accepted; and every command inside `limits`.
fn assert_stop_then_lift(events: &[Event], limits: MotionLimits, label: &str) {
    let all = commands(events);
    let exit = events
        .iter()
        .position(|e| {
            matches!(
                e,
                Event::Phase {
                    phase: Phase::SafeExit
                }
            )
        })
        .unwrap_or_else(|| panic!("{label}: no safe exit"));
    let after: Vec<_> = commands(&events[exit..]);
    assert!(after.len() >= 2, "{label}: commands after the exit: {after:?}");
    assert_eq!(
        after[0].0,
        Command::Stop,
        "{label}: the first command of the exit"
    );
    assert!(after[0].2, "{label}: the Stop was refused");
    let Some(Command::MoveTo { target, .. }) = after[1].1 else {
        panic!("{label}: the second command is not a move: {:?}", after[1]);
    };
    assert!(after[1].2, "{label}: the lift was refused");
    // The position the lift started from is in the report; here: it is a z move.
    let ending = events.iter().rev().find_map(|e| match e {
        Event::Finished { ending } => Some(ending.clone()),
        _ => None,
    });
    let Some(Ending::Stopped { safe_exit, .. }) = ending else {
        panic!("{label}: the run did not stop: {ending:?}")
    };
    let from = safe_exit.lift_from_um.unwrap();
    assert!(
        (target.x - from.x).abs() < 1e-9 && (target.y - from.y).abs() < 1e-9 && target.z > from.z,
        "{label}: the lift {target:?} is not straight up from {from:?}"
    );
    assert!(safe_exit.stopped && safe_exit.lifted, "{label}: {safe_exit:?}");
    for (requested, sent, _) in &all {
        let Some(Command::MoveTo {
            target,
            speed_um_per_s,
        }) = sent
        else {
            continue;
        };
        assert!(
            limits.workspace.contains(*target) && *speed_um_per_s <= limits.max_speed_um_per_s + 1e-9,
            "{label}: {requested:?} reached the device as {sent:?}, outside {limits:?}"
        );
    }
}

fn assert_cause(ending: &Ending, kind: Kind, phase: Phase, label: &str) {
    let Ending::Stopped {
        phase: stopped_in,
        cause,
        reason,
        ..
    } = ending
    else {
        panic!("{label}: completed")
    };
    assert_eq!(
        *stopped_in, phase,
        "{label}: stopped in the wrong phase ({reason})"
    );
    match kind {
        Kind::DeviceFault => assert_eq!(
            *cause,
            AbortCause::DeviceFault {
                device: DeviceRole::Manipulator,
                fault: RigErrorKind::LimitSwitch
            },
            "{label}: {reason}"
        ),
        Kind::Cancel => {
            assert_eq!(*cause, AbortCause::Cancelled, "{label}");
            assert!(reason.contains("the stop button"), "{label}: {reason}");
        }
        Kind::ObserverFailure => {
            assert_eq!(
                *cause,
                AbortCause::Observer {
                    observer: "report writer".into()
                },
                "{label}"
            );
            assert!(reason.contains("disk full"), "{label}: {reason}");
        }
    }
}

/// Observers and the cancel token for `kind` in `phase`, and the rig's disturbance.
fn set_up(kind: Kind, phase: Phase) -> (Observers, Collect, CancelToken, Vec<Scheduled>, Option<CancelAt>) {
    let collect = Collect::default();
    let mut observers = Observers::default();
    observers.add(Box::new(collect.clone())).unwrap();
    let token = CancelToken::new();
    let mut schedule = Vec::new();
    let mut cancel = None;
    match kind {
        Kind::DeviceFault => schedule.push(Scheduled {
            phase,
            frame: AT_FRAME,
            action: SimAction::Fault(RigErrorKind::LimitSwitch),
        }),
        Kind::Cancel => {
            cancel = Some(CancelAt {
                phase,
                frame: AT_FRAME,
                token: token.clone(),
            })
        }
        Kind::ObserverFailure => observers.add(Box::new(FailIn(phase))).unwrap(),
    }
    (observers, collect, token, schedule, cancel)
}

fn dissect_in(phase: Phase, kind: Kind) {
    let label = format!("dissect {phase:?} {kind:?}");
    let mut config = SimConfig::for_scene(Scene::Tissue);
    config.camera.width_px = 320;
    config.camera.height_px = 256;
    let thickness = config.specimen.thickness_um;
    config.optics.focal_plane_z_um = thickness + 1.0;
    config.manipulator.start_focus_offset_um = 0.0;
    let (observers, collect, token, schedule, cancel) = set_up(kind, phase);
    let (mut rig, _sim) = sim_rig(config, 7, "tissue", schedule).unwrap();
    if let Some(c) = cancel {
        rig.set_disturbance(Some(Box::new(c)));
    }
    let limits = rig.limits();
    let dissect = DissectConfig {
        trial: Some(Trial::Circle),
        trial_size_um: 16.0,
        section_thickness_um: thickness,
        ..DissectConfig::default()
    };
    let mut run = Run::start(&mut rig, Workflow::Dissect, observers, token);
    let report = run_dissect(&mut run, &dissect, None).unwrap();
    run.close();
    let events = collect.0.lock().unwrap().clone();
    assert_cause(&report.ending, kind, phase, &label);
    assert_stop_then_lift(&events, limits, &label);
    let above = report.truth_final_tip_above_section_um.unwrap();
    assert!(above > 0.0, "{label}: the tip ends {above} µm above the section");
}

#[test]
fn dissect_approach_device_fault_stops_and_lifts() {
    dissect_in(Phase::Approach, Kind::DeviceFault);
}

#[test]
fn dissect_approach_cancel_stops_and_lifts() {
    dissect_in(Phase::Approach, Kind::Cancel);
}

#[test]
fn dissect_approach_observer_failure_stops_and_lifts() {
    dissect_in(Phase::Approach, Kind::ObserverFailure);
}

#[test]
fn dissect_lowering_device_fault_stops_and_lifts() {
    dissect_in(Phase::Lowering, Kind::DeviceFault);
}

#[test]
fn dissect_lowering_cancel_stops_and_lifts() {
    dissect_in(Phase::Lowering, Kind::Cancel);
}

#[test]
fn dissect_lowering_observer_failure_stops_and_lifts() {
    dissect_in(Phase::Lowering, Kind::ObserverFailure);
}

#[test]
fn dissect_cutting_device_fault_stops_and_lifts() {
    dissect_in(Phase::Cutting, Kind::DeviceFault);
}

#[test]
fn dissect_cutting_cancel_stops_and_lifts() {
    dissect_in(Phase::Cutting, Kind::Cancel);
}

#[test]
fn dissect_cutting_observer_failure_stops_and_lifts() {
    dissect_in(Phase::Cutting, Kind::ObserverFailure);
}

#[test]
fn dissect_lifting_device_fault_stops_and_lifts() {
    dissect_in(Phase::Lifting, Kind::DeviceFault);
}

#[test]
fn dissect_lifting_cancel_stops_and_lifts() {
    dissect_in(Phase::Lifting, Kind::Cancel);
}

#[test]
fn dissect_lifting_observer_failure_stops_and_lifts() {
    dissect_in(Phase::Lifting, Kind::ObserverFailure);
}

fn dfts_in(kind: Kind) {
    let label = format!("dfts servo {kind:?}");
    let mut config = SimConfig::for_scene(Scene::Dfts);
    config.camera.width_px = 640;
    config.camera.height_px = 512;
    config.manipulator.start_focus_offset_um = 375.0;
    let (observers, collect, token, schedule, cancel) = set_up(kind, Phase::Servo);
    let (mut rig, _sim) = sim_rig(config, 7, "dfts", schedule).unwrap();
    if let Some(c) = cancel {
        rig.set_disturbance(Some(Box::new(c)));
    }
    let limits = rig.limits();
    let path = DftsPath::new(
        "a 100 µm square",
        Vertices::UmFromTip(
            [(0.0, 0.0), (100.0, 0.0), (100.0, 100.0), (0.0, 100.0), (0.0, 0.0)]
                .iter()
                .map(|&(x, y)| mm_core::Vector2::new(x, y))
                .collect(),
        ),
    )
    .unwrap();
    let dfts = DftsConfig::default();
    let mut run = Run::start(&mut rig, Workflow::Dfts, observers, token);
    let report = run_dfts(&mut run, &dfts, &path).unwrap();
    run.close();
    let events = collect.0.lock().unwrap().clone();
    assert_cause(&report.ending, kind, Phase::Servo, &label);
    assert_stop_then_lift(&events, limits, &label);
    let Ending::Stopped { safe_exit, .. } = &report.ending else {
        unreachable!()
    };
    let (from, to) = (
        safe_exit.lift_from_um.unwrap(),
        safe_exit.final_position_um.unwrap(),
    );
    assert!(
        to.z - from.z >= dfts.lift_um - 1.0,
        "{label}: lifted {} µm of {}",
        to.z - from.z,
        dfts.lift_um
    );
}

#[test]
fn dfts_servo_device_fault_stops_and_lifts() {
    dfts_in(Kind::DeviceFault);
}

#[test]
fn dfts_servo_cancel_stops_and_lifts() {
    dfts_in(Kind::Cancel);
}

#[test]
fn dfts_servo_observer_failure_stops_and_lifts() {
    dfts_in(Kind::ObserverFailure);
}

/// Trips the rig's stop latch before frame `frame` of `phase` (the STOP button of the UI).
struct LatchAt {
    phase: Phase,
    frame: u64,
    latch: mm_workflow::StopLatch,
}

impl Disturbance for LatchAt {
    fn before_frame(&mut self, phase: Phase, frames_in_phase: u64) {
        if phase == self.phase && frames_in_phase == self.frame {
            self.latch.trip("STOP ALL MOTION");
        }
    }
}

#[test]
fn a_tripped_stop_latch_stops_lifts_and_keeps_everything_still_until_reset() {
    let mut config = SimConfig::for_scene(Scene::Tissue);
    config.camera.width_px = 320;
    config.camera.height_px = 256;
    let thickness = config.specimen.thickness_um;
    config.optics.focal_plane_z_um = thickness + 1.0;
    config.manipulator.start_focus_offset_um = 0.0;
    let (mut rig, _sim) = sim_rig(config, 7, "tissue", Vec::new()).unwrap();
    let latch = rig.stop_latch();
    rig.set_disturbance(Some(Box::new(LatchAt {
        phase: Phase::Cutting,
        frame: AT_FRAME,
        latch: latch.clone(),
    })));
    let limits = rig.limits();
    let dissect = DissectConfig {
        trial: Some(Trial::Circle),
        trial_size_um: 16.0,
        section_thickness_um: thickness,
        ..DissectConfig::default()
    };
    let collect = Collect::default();
    let mut observers = Observers::default();
    observers.add(Box::new(collect.clone())).unwrap();
    let mut run = Run::start(&mut rig, Workflow::Dissect, observers, CancelToken::new());
    let report = run_dissect(&mut run, &dissect, None).unwrap();
    run.close();
    let events = collect.0.lock().unwrap().clone();
    let Ending::Stopped { cause, reason, .. } = &report.ending else {
        panic!("completed")
    };
    assert_eq!(*cause, AbortCause::Cancelled);
    assert!(reason.contains("STOP ALL MOTION"), "{reason}");
    assert_stop_then_lift(&events, limits, "latched cut");
    assert!(report.truth_final_tip_above_section_um.unwrap() > 0.0);
    // Latched: a jog and a new workflow move nothing.
    rig.set_disturbance(None);
    let jog = rig.jog(mm_core::Vector3::new(5.0, 0.0, 0.0), 10.0);
    assert!(jog.unwrap_err().to_string().contains("latched"));
    let collect = Collect::default();
    let mut observers = Observers::default();
    observers.add(Box::new(collect.clone())).unwrap();
    let mut run = Run::start(&mut rig, Workflow::Calibrate, observers, CancelToken::new());
    let again = mm_workflow::calibrate::run_calibrate(&mut run, &Default::default()).unwrap();
    run.close();
    assert!(!again.ending.is_completed(), "a workflow ran on a latched rig");
    let events = collect.0.lock().unwrap().clone();
    let moved = commands(&events)
        .into_iter()
        .filter(|(requested, _, accepted)| *accepted && *requested != Command::Stop)
        .count();
    assert_eq!(moved, 0, "something moved on a latched rig");
    // A deliberate reset releases it.
    latch.reset();
    rig.jog(mm_core::Vector3::new(0.0, 0.0, 5.0), 10.0).unwrap();
}
