//! What commands write to the terminal, in one place: status lines on
//! standard error unless `--quiet`; a progress line redrawn in place on a
//! terminal, or in a log (CI) a line at every tenth of the work, so a log
//! is neither silent for minutes nor flooded.

use std::io::IsTerminal as _;

/// Writes a command's status lines (see the module docs).
#[derive(Clone, Debug)]
pub struct Printer {
    quiet: bool,
    terminal: bool,
    /// Tenths of the work logged so far (not on a terminal).
    logged: u64,
    /// Whether a progress line is drawn and not yet ended.
    drawn: bool,
}

impl Printer {
    /// A printer that is silent when `quiet`, drawing progress in place when
    /// standard error is a terminal.
    pub fn new(quiet: bool) -> Self {
        Printer { quiet, terminal: std::io::stderr().is_terminal(), logged: 0, drawn: false }
    }

    /// Whether it writes anything.
    pub fn is_quiet(&self) -> bool {
        self.quiet
    }

    /// A status line.
    pub fn line(&mut self, text: impl std::fmt::Display) {
        if !self.quiet {
            self.end_progress();
            eprintln!("{text}");
        }
    }

    /// Status text as it is (it ends its own lines).
    pub fn text(&mut self, text: &str) {
        if !self.quiet && !text.is_empty() {
            self.end_progress();
            eprint!("{text}");
        }
    }

    /// Progress: `done` of `total` units, described by `what` (redrawn in
    /// place on a terminal; in a log, `logged` once per tenth of `total`).
    pub fn progress(&mut self, done: u64, total: u64, what: impl FnOnce() -> String, logged: impl FnOnce() -> String) {
        if self.quiet {
            return;
        }
        if self.terminal {
            eprint!("\r{}", what());
            self.drawn = true;
        } else {
            let tenth = done * 10 / total.max(1);
            if tenth > self.logged {
                self.logged = tenth;
                eprintln!("{}", logged());
            }
        }
    }

    /// A progress line redrawn in place on a terminal, nothing in a log
    /// (for work whose total is not known ahead).
    pub fn redraw(&mut self, text: impl FnOnce() -> String) {
        if !self.quiet && self.terminal {
            eprint!("\r{}", text());
            self.drawn = true;
        }
    }

    /// Ends a progress line drawn in place, if one is.
    pub fn end_progress(&mut self) {
        if self.drawn {
            eprintln!();
            self.drawn = false;
        }
    }
}
