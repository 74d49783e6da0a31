//! Shared by the driver tests: a real interruption of a driver, at the point a Ctrl-C would land.

use std::sync::atomic::{AtomicBool, Ordering};

/// A [`runs::Progress`] that sets `cancel` once the driver reports position `after` (steps
/// trained, episodes evaluated).
pub struct CancelAfter<'a> {
    /// The position at which to cancel.
    pub after: u64,
    /// The driver's cancellation flag.
    pub cancel: &'a AtomicBool,
}

impl runs::Progress for CancelAfter<'_> {
    fn set_position(&mut self, position: u64) {
        if position >= self.after {
            self.cancel.store(true, Ordering::SeqCst);
        }
    }
}
