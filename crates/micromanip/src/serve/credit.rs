//! Credit-based delivery of the live view: a client holds at most one credit; the server sends
//! a frame only against a credit, and always the newest one. A client asks for the next frame
//! (`{"cmd":"ready"}`) when it has taken the last (the page: decoded it, and drawn the one
//! before, so one frame's transfer overlaps the other's draw), so a slow client skips frames instead of
//! building a queue anywhere (the lesson of Micro-Manager's live mode: show the last image, never
//! a queue of them; docs/reference/ui-and-interop.md A.2).
//!
//! The newest frame lives in one slot (a `tokio::sync::watch`), written by the encoder and read
//! by every client's task; [`Credit`] is the per-client decision, kept free of I/O so it is
//! tested on its own.

/// One client's credit and what it was sent last.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Credit {
    credit: bool,
    last_sent: Option<u64>,
}

impl Default for Credit {
    fn default() -> Self {
        Self::new()
    }
}

impl Credit {
    /// A new client may take one frame at once.
    pub fn new() -> Self {
        Self {
            credit: true,
            last_sent: None,
        }
    }

    /// The client has taken what it got and takes one more (a second `ready` before a frame
    /// was sent changes nothing: credits do not add up).
    pub fn grant(&mut self) {
        self.credit = true;
    }

    /// The newest frame is `newest`: whether to send it now (then the credit is spent). A frame
    /// already sent, or older than it, is never sent again.
    pub fn take(&mut self, newest: u64) -> bool {
        let fresh = self.last_sent.is_none_or(|last| newest > last);
        if self.credit && fresh {
            self.credit = false;
            self.last_sent = Some(newest);
            true
        } else {
            false
        }
    }

    /// Whether the client may take a frame now.
    pub fn has_credit(&self) -> bool {
        self.credit
    }

    /// Frames sent and not yet drawn: 0 or 1.
    pub fn in_flight(&self) -> usize {
        usize::from(!self.credit && self.last_sent.is_some())
    }

    /// The id of the frame sent last.
    pub fn last_sent(&self) -> Option<u64> {
        self.last_sent
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// A producer at one frame a tick; a consumer that draws for `draw_ticks` ticks after each
    /// frame. The slot holds only the newest frame.
    fn simulate(frames: u64, draw_ticks: u64) -> (Vec<(u64, u64)>, usize) {
        let mut credit = Credit::new();
        let mut drawing_until = None;
        let mut received = Vec::new();
        let mut max_in_flight = 0;
        for tick in 0..frames {
            // The producer overwrites the one slot: there is no queue to grow.
            let slot = Some(tick);
            if drawing_until.is_some_and(|t| tick >= t) {
                drawing_until = None;
                credit.grant();
            }
            if let Some(newest) = slot {
                if credit.take(newest) {
                    received.push((tick, newest));
                    drawing_until = Some(tick + draw_ticks);
                }
            }
            max_in_flight = max_in_flight.max(credit.in_flight());
        }
        (received, max_in_flight)
    }

    #[test]
    fn a_slow_consumer_always_gets_the_newest_frame_and_never_more_than_one() {
        for draw_ticks in [1, 2, 7, 30] {
            let (received, max_in_flight) = simulate(300, draw_ticks);
            assert!(
                max_in_flight <= 1,
                "queue depth {max_in_flight} at draw {draw_ticks}"
            );
            for (tick, id) in &received {
                assert_eq!(tick, id, "sent frame {id} when {tick} was the newest");
            }
            let expected = 300_u64.div_ceil(draw_ticks);
            assert_eq!(
                received.len() as u64,
                expected,
                "draw {draw_ticks}: frames skipped, not queued"
            );
            assert!(received.windows(2).all(|w| w[0].1 < w[1].1), "ids only grow");
        }
    }

    #[test]
    fn credits_do_not_add_up_and_a_frame_is_sent_once() {
        let mut credit = Credit::new();
        assert!(credit.take(5));
        assert!(!credit.take(6), "no credit");
        credit.grant();
        credit.grant();
        assert!(!credit.take(5), "already sent");
        assert!(!credit.take(4), "older than the last sent");
        assert!(credit.take(9));
        assert!(!credit.take(10), "two grants gave one credit");
        assert_eq!(credit.in_flight(), 1);
        assert_eq!(credit.last_sent(), Some(9));
    }
}
