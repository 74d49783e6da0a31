//! Progress reporting: the drivers say what they do, a front end decides how to show it.
//!
//! Why a trait rather than indicatif: the binary draws bars, a Python caller draws its own or
//! none, and a test wants silence; the drivers never know which.

/// What a driver counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unit {
    /// Environment steps (training).
    Steps,
    /// Episodes (evaluation).
    Episodes,
    /// Sweep cells.
    Cells,
}

/// How a counted task ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Finish {
    /// Done; the final state may stay on screen.
    Keep,
    /// Done; the display may be cleared.
    Clear,
    /// Stopped early (interrupted).
    Abandon,
}

/// Receives a driver's progress. Every method has a do-nothing default.
pub trait Progress {
    /// A counted task starts at `position` of `total`.
    fn begin(&mut self, _unit: Unit, _total: u64, _position: u64) {}
    /// The count reached `position`.
    fn set_position(&mut self, _position: u64) {}
    /// A one-line summary of the current state (training speed, loss, …).
    fn set_message(&mut self, _message: &str) {}
    /// A line for the user (a periodic evaluation, a resumed run, a failed cell).
    fn note(&mut self, _line: &str) {}
    /// The counted task ended.
    fn finish(&mut self, _how: Finish) {}
}

/// Shows nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct Silent;

impl Progress for Silent {}
