//! Progress on stderr for long work: runs done, runs/s and the time left.

use std::io::IsTerminal;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::study::Progress;

/// Progress on stderr: an indicatif bar on a terminal, a plain line every
/// 10 % (at most every 5 s) otherwise, nothing when quiet. A resumed run
/// starts the count at the runs already done; the rate and the time left
/// count only the runs of this process.
pub struct Reporter {
    quiet: bool,
    state: OnceLock<State>,
}

struct State {
    bar: Option<ProgressBar>,
    plain: Option<Mutex<(Instant, u64)>>,
    started: Instant,
    first: u64,
    done: AtomicU64,
    total: u64,
    label: String,
}

impl Reporter {
    /// A reporter (silent when `quiet`); it draws from [`Progress::begin`].
    pub fn new(quiet: bool) -> Self {
        Reporter { quiet, state: OnceLock::new() }
    }
}

/// `secs` as `1h02m`, `3m05s` or `12s`.
fn short_duration(secs: f64) -> String {
    let s = secs.max(0.0).round() as u64;
    match s {
        0..60 => format!("{s}s"),
        60..3600 => format!("{}m{:02}s", s / 60, s % 60),
        _ => format!("{}h{:02}m", s / 3600, (s % 3600) / 60),
    }
}

impl Progress for Reporter {
    fn begin(&self, label: &str, total: u64, done: u64) {
        if self.quiet {
            return;
        }
        let terminal = std::io::stderr().is_terminal();
        let bar = terminal.then(|| {
            let pb = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
            pb.set_style(
                ProgressStyle::with_template(
                    "{prefix} [{elapsed_precise}] {wide_bar} {human_pos}/{human_len} runs ({rate}, eta {eta})",
                )
                .expect("valid template")
                // `231/s`, not indicatif's `230.7268/s`.
                .with_key("rate", |s: &indicatif::ProgressState, w: &mut dyn std::fmt::Write| {
                    let _ = write!(w, "{:.0}/s", s.per_sec());
                }),
            );
            pb.set_prefix(label.to_string());
            pb.set_position(done);
            pb.reset_eta();
            pb
        });
        let plain = (!terminal).then(|| Mutex::new((Instant::now(), done)));
        let _ = self.state.set(State {
            bar,
            plain,
            started: Instant::now(),
            first: done,
            done: AtomicU64::new(done),
            total,
            label: label.to_string(),
        });
    }

    fn advance(&self, runs: u64) {
        let Some(st) = self.state.get() else { return };
        let done = st.done.fetch_add(runs, Ordering::Relaxed) + runs;
        if let Some(b) = &st.bar {
            b.inc(runs);
        }
        if let Some(p) = &st.plain {
            let mut last = p.lock().expect("progress lock");
            let step = (st.total / 10).max(1);
            if done == st.total
                || (done >= last.1 + step && last.0.elapsed() >= Duration::from_secs(5))
                || done >= last.1 + 5 * step
            {
                let secs = st.started.elapsed().as_secs_f64();
                let rate = (done - st.first) as f64 / secs.max(1e-9);
                let left = if rate > 0.0 { (st.total - done) as f64 / rate } else { f64::INFINITY };
                let eta = if left.is_finite() { short_duration(left) } else { "?".into() };
                eprintln!(
                    "{}: {done}/{} runs ({:.0} %), {rate:.0} runs/s, {eta} left",
                    st.label,
                    st.total,
                    100.0 * done as f64 / st.total.max(1) as f64
                );
                *last = (Instant::now(), done);
            }
        }
    }

    fn finish(&self) {
        if let Some(b) = self.state.get().and_then(|s| s.bar.as_ref()) {
            // The bar goes; the summary that follows starts on its own line.
            b.finish_and_clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_read_short() {
        assert_eq!(short_duration(12.4), "12s");
        assert_eq!(short_duration(185.0), "3m05s");
        assert_eq!(short_duration(3720.0), "1h02m");
    }
}
