//! Observers: who watches a run (a terminal, a run folder, a web page, a recorder), fed from
//! the run's thread without ever stalling it.
//!
//! Each observer runs on its own thread behind a bounded queue. The run only ever *tries* to
//! put an event in a queue, so an observer that blocks or is slow cannot hold up motion
//! control. What happens when a queue is full depends on the observer:
//! - [`Delivery::Lossless`] (a file writer: every row matters): on a real rig the observer has
//!   failed, and the run ends through the safe exit with that reason; on the simulator, whose
//!   time does not run on its own, the run waits for it (up to [`BLOCKING_LIMIT`]).
//! - [`Delivery::BestEffort`] (a live view): the event is dropped and counted.
//!
//! Frames are offered only to observers that ask ([`FrameInterest`]), so a run nobody watches
//! copies no pixels: `Newest` observers get the newest frame through a one-frame slot (a slow
//! viewer skips frames, it never builds a queue), `Every` observers (a recorder) get every
//! frame through a small pool of reused buffers. Neither allocates per frame once warm.
//!
//! An observer that returns an error stops receiving; the run sees the failure at its next
//! frame ([`Observers::failure`]) and ends through the safe exit, naming the observer.

use std::sync::mpsc::{self, Receiver, SyncSender, TryRecvError, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use mm_core::{Frame, PixelFormat};

use crate::event::Event;

/// Events queued per observer before it counts as behind.
pub const EVENT_QUEUE: usize = 4096;
/// Frames queued per `Every` observer (each a full copy of a frame).
pub const FRAME_QUEUE: usize = 32;
/// On the simulator, how long the run waits for a lossless observer that is behind before it
/// counts as failed.
pub const BLOCKING_LIMIT: Duration = Duration::from_secs(30);

/// An observer failed: it returned an error, or fell too far behind.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{message}")]
pub struct ObserverError {
    message: String,
}

impl ObserverError {
    /// An error with this message (name the file or the peer).
    pub fn new(message: impl Into<String>) -> Self {
        Self {
            message: message.into(),
        }
    }
}

/// Which frames an observer wants.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameInterest {
    /// None: no pixels are copied for it.
    None,
    /// The newest frame whenever it is ready for one (live views).
    Newest,
    /// Every frame, in order with the events (recorders).
    Every,
}

/// What a full queue means for an observer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Delivery {
    /// Every event must arrive (files): falling behind is a failure.
    Lossless,
    /// Events may be dropped (live views); the count is kept.
    BestEffort,
}

/// Something that watches a run. Called on its own thread, never on the run's.
pub trait Observer: Send {
    /// A name for messages ("trace.csv", "web client 2").
    fn name(&self) -> String;

    /// One event, in the order the run made them.
    fn on_event(&mut self, event: &Event) -> Result<(), ObserverError>;

    /// Which frames it wants.
    fn frames(&self) -> FrameInterest {
        FrameInterest::None
    }

    /// A frame (for observers that asked).
    fn on_frame(&mut self, _frame: &Frame) -> Result<(), ObserverError> {
        Ok(())
    }

    /// Lossless or best effort.
    fn delivery(&self) -> Delivery {
        Delivery::Lossless
    }

    /// The run has ended and every event was delivered: flush and close.
    fn finish(&mut self) -> Result<(), ObserverError> {
        Ok(())
    }
}

/// An observer's failure, as the run reports it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ObserverFailure {
    /// The observer's name.
    pub observer: String,
    /// What went wrong.
    pub message: String,
}

/// What the observers made of a finished run.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ObserverSummary {
    /// The first failure, if any observer failed.
    pub failure: Option<ObserverFailure>,
    /// Per observer: (name, events dropped, frames dropped); best-effort observers only drop.
    pub dropped: Vec<(String, u64, u64)>,
}

// Events go by value so that emitting one does not allocate; the small variants are rare.
#[allow(clippy::large_enum_variant)]
enum Message {
    Event(Event),
    NewestFrame,
    Frame(Frame),
    Finish,
}

/// The newest frame, for one `Newest` observer: the run copies into it, the observer swaps it
/// out; both keep their buffers.
struct NewestSlot {
    frame: Mutex<(Frame, bool)>,
}

struct Handle {
    name: String,
    tx: SyncSender<Message>,
    interest: FrameInterest,
    delivery: Delivery,
    newest: Option<Arc<NewestSlot>>,
    pool: Option<Receiver<Frame>>,
    outstanding_frames: usize,
    dropped_events: u64,
    dropped_frames: u64,
    thread: Option<JoinHandle<()>>,
}

type FailureSlot = Arc<Mutex<Option<ObserverFailure>>>;

fn record_failure(slot: &FailureSlot, observer: &str, message: String) {
    let mut f = slot.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    if f.is_none() {
        *f = Some(ObserverFailure {
            observer: observer.to_owned(),
            message,
        });
    }
}

fn blank_frame() -> Frame {
    // A 1x1 frame always builds; it is reshaped by the first copy.
    Frame::new(1, 1, PixelFormat::Gray8).unwrap_or_else(|_| unreachable!("a 1x1 frame is valid"))
}

/// The observers of one run.
pub struct Observers {
    handles: Vec<Handle>,
    failure: FailureSlot,
    blocking: bool,
}

impl std::fmt::Debug for Observers {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Observers")
            .field(
                "observers",
                &self.handles.iter().map(|h| &h.name).collect::<Vec<_>>(),
            )
            .field("blocking", &self.blocking)
            .finish()
    }
}

impl Default for Observers {
    fn default() -> Self {
        Self::new(false)
    }
}

impl Observers {
    /// No observers yet. `blocking`: the rig is simulated, so a lossless observer that is behind
    /// is waited for instead of failing (the simulator's time does not run on its own).
    pub fn new(blocking: bool) -> Self {
        Self {
            handles: Vec::new(),
            failure: Arc::new(Mutex::new(None)),
            blocking,
        }
    }

    /// Whether the run waits for lossless observers.
    pub fn is_blocking(&self) -> bool {
        self.blocking
    }

    /// Sets whether the run waits for lossless observers (the rig decides).
    pub fn set_blocking(&mut self, blocking: bool) {
        self.blocking = blocking;
    }

    /// Adds an observer on a thread of its own.
    pub fn add(&mut self, observer: Box<dyn Observer>) -> Result<(), ObserverError> {
        let name = observer.name();
        let interest = observer.frames();
        let delivery = observer.delivery();
        let (tx, rx) = mpsc::sync_channel(EVENT_QUEUE);
        let newest = (interest == FrameInterest::Newest).then(|| {
            Arc::new(NewestSlot {
                frame: Mutex::new((blank_frame(), false)),
            })
        });
        let (pool_tx, pool_rx) = mpsc::channel();
        let failure = self.failure.clone();
        let slot = newest.clone();
        let thread_name = name.clone();
        let thread = std::thread::Builder::new()
            .name(format!("observer {name}"))
            .spawn(move || serve(observer, rx, slot, pool_tx, failure, thread_name))
            .map_err(|e| ObserverError::new(format!("cannot start observer {name}: {e}")))?;
        self.handles.push(Handle {
            name,
            tx,
            interest,
            delivery,
            newest,
            pool: (interest == FrameInterest::Every).then_some(pool_rx),
            outstanding_frames: 0,
            dropped_events: 0,
            dropped_frames: 0,
            thread: Some(thread),
        });
        Ok(())
    }

    /// True when nobody watches.
    pub fn is_empty(&self) -> bool {
        self.handles.is_empty()
    }

    /// Whether any observer wants pixels (the run copies frames only then).
    pub fn want_frames(&self) -> bool {
        self.handles.iter().any(|h| h.interest != FrameInterest::None)
    }

    /// The first observer failure so far.
    pub fn failure(&self) -> Option<ObserverFailure> {
        self.failure
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
            .clone()
    }

    /// Hands `event` to every observer without waiting (see the module docs for full queues).
    pub fn emit(&mut self, event: &Event) {
        let blocking = self.blocking;
        for h in &mut self.handles {
            let message = Message::Event(event.clone());
            match h.delivery {
                Delivery::BestEffort => match h.tx.try_send(message) {
                    Ok(()) | Err(TrySendError::Disconnected(_)) => {}
                    Err(TrySendError::Full(_)) => h.dropped_events += 1,
                },
                Delivery::Lossless => {
                    if let Err(why) = send_lossless(&h.tx, message, blocking) {
                        record_failure(&self.failure, &h.name, why);
                    }
                }
            }
        }
    }

    /// Offers `frame` to the observers that want frames.
    pub fn frame(&mut self, frame: &Frame) {
        let blocking = self.blocking;
        for h in &mut self.handles {
            match h.interest {
                FrameInterest::None => {}
                FrameInterest::Newest => {
                    if let Some(slot) = &h.newest {
                        let mut s = slot.frame.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
                        s.0.copy_from(frame);
                        s.1 = true;
                    }
                    // A full queue is fine: the slot keeps the newest frame for the next call.
                    let _ = h.tx.try_send(Message::NewestFrame);
                }
                FrameInterest::Every => {
                    let Some(pool) = &h.pool else { continue };
                    let mut buffer = match pool.try_recv() {
                        Ok(b) => {
                            h.outstanding_frames -= 1;
                            Some(b)
                        }
                        Err(TryRecvError::Empty) if h.outstanding_frames < FRAME_QUEUE => Some(blank_frame()),
                        Err(TryRecvError::Empty) if blocking => match pool.recv_timeout(BLOCKING_LIMIT) {
                            Ok(b) => {
                                h.outstanding_frames -= 1;
                                Some(b)
                            }
                            Err(_) => None,
                        },
                        Err(_) => None,
                    };
                    let Some(b) = buffer.as_mut() else {
                        h.dropped_frames += 1;
                        continue;
                    };
                    b.copy_from(frame);
                    h.outstanding_frames += 1;
                    let message = Message::Frame(buffer.take().unwrap_or_else(blank_frame));
                    let sent = match h.delivery {
                        Delivery::Lossless => send_lossless(&h.tx, message, blocking),
                        Delivery::BestEffort => h.tx.try_send(message).map_err(|_| String::new()),
                    };
                    if let Err(why) = sent {
                        h.dropped_frames += 1;
                        if h.delivery == Delivery::Lossless {
                            record_failure(&self.failure, &h.name, why);
                        }
                    }
                }
            }
        }
    }

    /// Delivers what is queued, lets every observer finish, and joins their threads.
    pub fn finish(mut self) -> ObserverSummary {
        let mut dropped = Vec::new();
        for h in &mut self.handles {
            // A blocking send: the run is over, waiting costs nothing but time now. An observer
            // that has failed has dropped its queue, so this returns at once.
            let _ = h.tx.send(Message::Finish);
            if let Some(thread) = h.thread.take() {
                if thread.join().is_err() {
                    record_failure(&self.failure, &h.name, "the observer panicked".to_owned());
                }
            }
            dropped.push((h.name.clone(), h.dropped_events, h.dropped_frames));
        }
        ObserverSummary {
            failure: self.failure(),
            dropped,
        }
    }
}

/// Puts a message in a lossless observer's queue: at once on a real rig, or waiting up to
/// [`BLOCKING_LIMIT`] on the simulator. `Err` says why the observer counts as failed.
fn send_lossless(tx: &SyncSender<Message>, message: Message, blocking: bool) -> Result<(), String> {
    let mut message = message;
    let mut waited = Duration::ZERO;
    let pause = Duration::from_millis(1);
    loop {
        match tx.try_send(message) {
            Ok(()) => return Ok(()),
            // It failed earlier and said why.
            Err(TrySendError::Disconnected(_)) => return Ok(()),
            Err(TrySendError::Full(m)) => {
                if !blocking || waited >= BLOCKING_LIMIT {
                    return Err(format!(
                        "fell behind the run by {EVENT_QUEUE} events (it must not block the control loop)"
                    ));
                }
                message = m;
                std::thread::sleep(pause);
                waited += pause;
            }
        }
    }
}

fn serve(
    mut observer: Box<dyn Observer>,
    rx: Receiver<Message>,
    newest: Option<Arc<NewestSlot>>,
    pool: mpsc::Sender<Frame>,
    failure: FailureSlot,
    name: String,
) {
    let mut local = blank_frame();
    for message in rx {
        let result = match message {
            Message::Event(event) => observer.on_event(&event),
            Message::NewestFrame => match &newest {
                Some(slot) => {
                    let fresh = {
                        let mut s = slot.frame.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
                        let fresh = s.1;
                        if fresh {
                            std::mem::swap(&mut s.0, &mut local);
                            s.1 = false;
                        }
                        fresh
                    };
                    if fresh {
                        observer.on_frame(&local)
                    } else {
                        Ok(())
                    }
                }
                None => Ok(()),
            },
            Message::Frame(frame) => {
                let result = observer.on_frame(&frame);
                let _ = pool.send(frame);
                result
            }
            Message::Finish => {
                if let Err(e) = observer.finish() {
                    record_failure(&failure, &name, e.to_string());
                }
                return;
            }
        };
        if let Err(e) = result {
            record_failure(&failure, &name, e.to_string());
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

    use mm_core::Pixels;

    use super::*;
    use crate::event::Phase;

    struct Counting {
        events: Arc<AtomicU64>,
        frames: Arc<Mutex<Vec<u64>>>,
        interest: FrameInterest,
        delivery: Delivery,
        hold: Arc<AtomicBool>,
        fail_at: Option<u64>,
    }

    impl Observer for Counting {
        fn name(&self) -> String {
            "counting".into()
        }
        fn on_event(&mut self, _event: &Event) -> Result<(), ObserverError> {
            while self.hold.load(Ordering::SeqCst) {
                std::thread::sleep(Duration::from_millis(1));
            }
            let n = self.events.fetch_add(1, Ordering::SeqCst) + 1;
            if self.fail_at == Some(n) {
                return Err(ObserverError::new("disk full: trace.csv"));
            }
            Ok(())
        }
        fn frames(&self) -> FrameInterest {
            self.interest
        }
        fn on_frame(&mut self, frame: &Frame) -> Result<(), ObserverError> {
            self.frames.lock().unwrap().push(frame.info.index);
            Ok(())
        }
        fn delivery(&self) -> Delivery {
            self.delivery
        }
    }

    fn counting(
        interest: FrameInterest,
        delivery: Delivery,
    ) -> (Counting, Arc<AtomicU64>, Arc<Mutex<Vec<u64>>>) {
        let events = Arc::new(AtomicU64::new(0));
        let frames = Arc::new(Mutex::new(Vec::new()));
        let observer = Counting {
            events: events.clone(),
            frames: frames.clone(),
            interest,
            delivery,
            hold: Arc::new(AtomicBool::new(false)),
            fail_at: None,
        };
        (observer, events, frames)
    }

    fn frame(index: u64) -> Frame {
        let mut f = Frame::from_pixels(4, 2, Pixels::Gray8(vec![index as u8; 8])).unwrap();
        f.info.index = index;
        f
    }

    #[test]
    fn a_blocked_observer_never_stalls_the_run_and_a_lossless_one_then_fails() {
        for delivery in [Delivery::BestEffort, Delivery::Lossless] {
            let (mut observer, events, _) = counting(FrameInterest::Newest, delivery);
            let hold = observer.hold.clone();
            hold.store(true, Ordering::SeqCst);
            observer.hold = hold.clone();
            let mut hub = Observers::new(false);
            hub.add(Box::new(observer)).unwrap();
            let clock = mm_core::RealClock::new();
            let start = mm_core::Clock::now(&clock);
            for i in 0..(EVENT_QUEUE as u64 * 3) {
                hub.emit(&Event::Phase {
                    phase: Phase::Cutting,
                });
                hub.frame(&frame(i));
            }
            let took = mm_core::Clock::now(&clock).saturating_since(start);
            assert!(
                took < Duration::from_secs(5),
                "the run waited {took:?} for an observer"
            );
            match delivery {
                Delivery::BestEffort => assert!(hub.failure().is_none()),
                Delivery::Lossless => assert!(
                    hub.failure().unwrap().message.contains("fell behind"),
                    "{:?}",
                    hub.failure()
                ),
            }
            hold.store(false, Ordering::SeqCst);
            let summary = hub.finish();
            let delivered = events.load(Ordering::SeqCst);
            assert!(delivered <= EVENT_QUEUE as u64 + 1, "{delivered} delivered");
            if delivery == Delivery::BestEffort {
                let (_, dropped, _) = summary.dropped[0];
                assert_eq!(delivered + dropped, EVENT_QUEUE as u64 * 3);
            }
        }
    }

    #[test]
    fn an_observer_error_is_reported_with_its_name() {
        let (mut observer, _, _) = counting(FrameInterest::None, Delivery::Lossless);
        observer.fail_at = Some(3);
        let mut hub = Observers::new(false);
        hub.add(Box::new(observer)).unwrap();
        for _ in 0..10 {
            hub.emit(&Event::Phase { phase: Phase::Servo });
        }
        let summary = hub.finish();
        let failure = summary.failure.unwrap();
        assert_eq!(failure.observer, "counting");
        assert!(failure.message.contains("disk full"));
    }

    #[test]
    fn every_frame_arrives_in_order_with_reused_buffers_and_newest_skips() {
        let (every, _, every_frames) = counting(FrameInterest::Every, Delivery::Lossless);
        let (newest, _, newest_frames) = counting(FrameInterest::Newest, Delivery::BestEffort);
        let mut hub = Observers::new(true);
        hub.add(Box::new(every)).unwrap();
        hub.add(Box::new(newest)).unwrap();
        for i in 0..500 {
            hub.frame(&frame(i));
        }
        hub.finish();
        assert_eq!(*every_frames.lock().unwrap(), (0..500).collect::<Vec<_>>());
        let seen = newest_frames.lock().unwrap().clone();
        assert!(
            !seen.is_empty() && seen.windows(2).all(|w| w[0] < w[1]),
            "{seen:?}"
        );
        assert_eq!(*seen.last().unwrap(), 499, "the newest frame is delivered last");
    }
}
