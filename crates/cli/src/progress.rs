//! Progress bars for the library drivers (`runs::Progress` drawn with indicatif).
//!
//! Notes go above the bar while it is drawn, else to stderr (a bar is hidden when stderr is
//! not a terminal: logs of sweep cells, tests).

use indicatif::{ProgressBar, ProgressStyle};
use runs::{Finish, Unit};

/// One bar at a time, as the drivers count.
#[derive(Debug, Default)]
pub struct Bars {
    bar: Option<ProgressBar>,
}

impl runs::Progress for Bars {
    fn begin(&mut self, unit: Unit, total: u64, position: u64) {
        let style = match unit {
            Unit::Steps => ProgressStyle::with_template("{bar:30} {pos}/{len} steps  {msg}")
                .expect("static template")
                .progress_chars("=> "),
            Unit::Episodes => ProgressStyle::with_template("{bar:30} {pos}/{len} episodes  {elapsed}")
                .expect("static template"),
            Unit::Cells => {
                ProgressStyle::with_template("{bar:30} {pos}/{len} cells  {msg}").expect("template")
            }
        };
        let bar = ProgressBar::new(total);
        bar.set_style(style);
        bar.set_position(position);
        self.bar = Some(bar);
    }

    fn set_position(&mut self, position: u64) {
        if let Some(b) = &self.bar {
            b.set_position(position);
        }
    }

    fn set_message(&mut self, message: &str) {
        if let Some(b) = &self.bar {
            b.set_message(message.to_string());
        }
    }

    fn note(&mut self, line: &str) {
        match &self.bar {
            Some(b) if !b.is_hidden() => b.println(line),
            _ => eprintln!("{line}"),
        }
    }

    fn finish(&mut self, how: Finish) {
        if let Some(b) = self.bar.take() {
            match how {
                Finish::Keep => b.finish(),
                Finish::Clear => b.finish_and_clear(),
                Finish::Abandon => b.abandon(),
            }
        }
    }
}
