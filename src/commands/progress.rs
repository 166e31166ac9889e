//! Progress on stderr for long work.

use std::io::IsTerminal;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::study::Progress;

/// Progress on stderr: an indicatif bar on a terminal, a plain line every
/// 10 % (at most every 5 s) otherwise, nothing when quiet.
pub struct Reporter {
    bar: Option<ProgressBar>,
    plain: Option<Mutex<(Instant, u64)>>,
    done: AtomicU64,
    total: u64,
    label: String,
}

impl Reporter {
    /// A reporter for `total` runs.
    pub fn new(total: u64, label: &str, quiet: bool) -> Self {
        let terminal = std::io::stderr().is_terminal();
        let bar = (!quiet && terminal).then(|| {
            let pb = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
            pb.set_style(
                ProgressStyle::with_template(
                    "{prefix} [{elapsed_precise}] {wide_bar} {pos}/{len} runs ({per_sec}, eta {eta})",
                )
                .expect("valid template"),
            );
            pb.set_prefix(label.to_string());
            pb
        });
        let plain = (!quiet && !terminal).then(|| Mutex::new((Instant::now(), 0)));
        Reporter { bar, plain, done: AtomicU64::new(0), total, label: label.to_string() }
    }

    /// Ends the bar.
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish();
        }
    }
}

impl Progress for Reporter {
    fn advance(&self, runs: u64) {
        let done = self.done.fetch_add(runs, Ordering::Relaxed) + runs;
        if let Some(b) = &self.bar {
            b.inc(runs);
        }
        if let Some(p) = &self.plain {
            let mut state = p.lock().expect("progress lock");
            let step = (self.total / 10).max(1);
            if done == self.total
                || (done >= state.1 + step && state.0.elapsed() >= Duration::from_secs(5))
                || done >= state.1 + 5 * step
            {
                eprintln!(
                    "{}: {done}/{} runs ({:.0} %)",
                    self.label,
                    self.total,
                    100.0 * done as f64 / self.total.max(1) as f64
                );
                *state = (Instant::now(), done);
            }
        }
    }
}
