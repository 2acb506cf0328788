//! # mm-drivers: manipulator drivers, and fakes that speak their protocols
//!
//! ## Overview
//! Real drivers for the manipulators of `docs/hardware.md`, each implementing
//! [`mm_rig::Manipulator`] with its own error type that maps to [`mm_rig::RigErrorKind`], and
//! for each a protocol fake (feature `fake`, on by default) that speaks the same wire protocol
//! over loopback UDP or a pty pair, moves the simulator's manipulator mechanics, and injects
//! the faults a real link has. Tests drive the real driver against the fake; a lab points the
//! same driver at the device.
//!
//! Every driver is written from protocol facts (command tables, byte layouts, timing rules);
//! no vendor code is translated. Encoding and decoding are pure functions on byte slices
//! ([`smcp`], [`scientifica::proto`], [`sutter::proto`]), tested against golden bytes.
//!
//! ## Entry points
//! - [`sensapex::Sensapex::open`]: a Sensapex uMp-3/uMp-4 over UDP (SMCP v1), unicast to a
//!   configured address; [`sensapex::discover`] pings configured addresses.
//! - [`scientifica::Scientifica::open`]: a Scientifica LinLab v2/v3 card (ASCII over serial).
//! - [`sutter::Sutter::open`]: a Sutter MPC-200/325/385 (binary over serial, 128000 baud).
//! - [`transport::SerialTransport`]: the serial port (or a pty pair for tests) under the
//!   serial drivers, behind the small [`transport::Transport`] trait.
//! - [`time::DriverClock`]: the time a driver runs on: [`time::RealTime`] on a rig,
//!   [`time::VirtualTime`] in lockstep with fakes in tests.
//! - `genicam::GenicamCamera` (feature `genicam`): GigE Vision / USB3 Vision cameras through
//!   the system's Aravis, opened by address.
//! - `fake::{sensapex, scientifica, sutter}`: the fakes; `fake::axis::AxisModel` the axes
//!   they move.
//!
//! ## Conventions
//! Positions are µm in the manipulator's own axes ([`mm_core::Point3<Um>`]), speeds µm/s along
//! the path. Moves return once the device accepted them; `status()` reports them finished, and
//! each driver has a `wait_until_idle(max_wait)`. Device time (motion, polls, settle and
//! completion rules) runs on the injected clock; I/O timeouts are real time. Nothing here
//! broadcasts or multicasts: every datagram is unicast to a configured address.
//!
//! ## Example
//! ```
//! use std::sync::Arc;
//! use std::time::Duration;
//! use mm_core::Point3;
//! use mm_drivers::fake::sensapex::{SensapexFake, SensapexFakeConfig};
//! use mm_drivers::sensapex::{Sensapex, SensapexConfig};
//! use mm_drivers::time::{DriverClock, FakeTime, VirtualTime};
//! use mm_rig::Manipulator;
//!
//! let time = VirtualTime::new();
//! let fake = SensapexFake::start(SensapexFakeConfig::default(), FakeTime::Virtual(time.follower())).unwrap();
//! let clock: Arc<dyn DriverClock> = Arc::new(time.clone());
//! let mut arm = Sensapex::open(SensapexConfig::new(fake.local_addr(), 1), clock).unwrap();
//! arm.move_to(Point3::new(10_100.0, 10_000.0, 9_950.0), 500.0).unwrap();
//! arm.wait_until_idle(Duration::from_secs(10)).unwrap();
//! assert!((fake.true_position_um()[0] - 10_100.0).abs() < 0.4);
//! ```
#![deny(missing_docs)]

#[cfg(feature = "fake")]
pub mod fake;
#[cfg(feature = "genicam")]
pub mod genicam;
pub mod scientifica;
pub mod sensapex;
pub mod smcp;
pub mod sutter;
pub mod time;
pub mod transport;
