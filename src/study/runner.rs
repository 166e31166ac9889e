//! Runs a range of a study's runs in parallel, deterministically.
//!
//! The range is cut into windows (chunks); the runs of a window are grouped
//! by design and reference trajectory into batches of at most [`BATCH`] runs,
//! each simulated as SIMD lanes on rayon's threads, and the rows are put back
//! in run order. Every run is a pure function of (study, run index), so the
//! rows are the same for any thread count, grouping and split into shards.

use std::ops::Range;
use std::sync::Arc;

use rayon::prelude::*;

use super::config::Study;
use super::sampling::{NOISE_STREAM, Plan, stream};
pub use super::tolerance::Violation;
use crate::model::Scenario;
use crate::requirement::{RequirementSet, Robustness};
use crate::sim::{
    BATCH, Reference, RunInput, RunOutcome, RunStatus, TraceRow, simulate_batch_with, simulate_robustness,
};

/// One row of the runs table (the varied parameters are recomputed from the
/// plan when the table is written, so rows stay small).
#[derive(Clone, Debug, PartialEq)]
pub struct RunRow {
    /// Run index in the study.
    pub run: u64,
    /// The run's seed (its sample point's).
    pub seed: u64,
    /// Index of its gain set.
    pub gain: usize,
    /// What the simulation gave.
    pub outcome: RunOutcome,
    /// Whether it passed the study's tolerance.
    pub pass: bool,
}

impl RunRow {
    /// Its sample point in `study` (the run index over the number of gain sets).
    pub fn point(&self, study: &Study) -> u64 {
        self.run / study.gains.len() as u64
    }
}

/// Reports progress; implementations must be cheap and thread-safe.
pub trait Progress: Sync + Send {
    /// Work on `total` runs of `label` begins, `done` of them already done
    /// (a resumed run counts from where it resumes).
    fn begin(&self, _label: &str, _total: u64, _done: u64) {}
    /// `runs` more runs are done.
    fn advance(&self, runs: u64);
    /// The work is over.
    fn finish(&self) {}
}

/// Progress that reports nothing.
pub struct NoProgress;

impl Progress for NoProgress {
    fn advance(&self, _runs: u64) {}
}

/// Why a [`RowSink`] could not take rows (the runner stops at once).
pub type SinkError = Box<dyn std::error::Error + Send + Sync>;

/// Receives finished rows, in run order, one chunk at a time (argmin's
/// observers, hyperfine's exporters): the runner keeps no rows once they are
/// handed over, so its memory does not grow with the number of runs.
pub trait RowSink: Send {
    /// `rows` are the runs `rows[0].run ..= rows.last().run`, following the
    /// previous call's.
    fn accept(&mut self, rows: Vec<RunRow>) -> Result<(), SinkError>;
}

/// A sink that keeps every row (tests, small studies).
impl RowSink for Vec<RunRow> {
    fn accept(&mut self, rows: Vec<RunRow>) -> Result<(), SinkError> {
        self.extend(rows);
        Ok(())
    }
}

/// The chunks of `runs` cut at multiples of `chunk` (absolute run indices, so
/// a resumed run, a shard and a whole run cut the same boundaries).
pub fn chunk_ranges(runs: Range<u64>, chunk: u64) -> Vec<Range<u64>> {
    let chunk = chunk.max(1);
    let mut out = Vec::new();
    let mut at = runs.start;
    while at < runs.end {
        let end = ((at / chunk + 1) * chunk).min(runs.end);
        out.push(at..end);
        at = end;
    }
    out
}

/// Whether runs of gain sets `a` and `b` may share a batch: the same design,
/// under the same law.
fn same_law(a: &crate::control::Gains, b: &crate::control::Gains) -> bool {
    a.design() == b.design() && a.own_law == b.own_law
}

/// What [`run_range`] needs besides the study: the plan and, when the
/// trajectory is fixed, the one shared reference.
struct Shared<'a> {
    study: &'a Study,
    plan: &'a Plan,
    reference: Option<Arc<Reference>>,
}

impl Shared<'_> {
    /// The runs of `window` cut into batches of at most [`BATCH`] runs that
    /// share a design and a reference trajectory, each in run order. Runs
    /// are numbered point × gain set, so designs alternate run by run; a
    /// batch takes the runs of one design (and reference) from the whole
    /// window, so the lanes stay full. No row depends on this grouping.
    fn batches(&self, window: Range<u64>) -> Vec<Vec<u64>> {
        let g = self.study.gains.len() as u64;
        // Gain sets run by the same law share a class: the first such set.
        let gains = &self.study.gains;
        let class: Vec<usize> =
            (0..gains.len()).map(|i| (0..=i).find(|&j| same_law(&gains[j], &gains[i])).unwrap_or(i)).collect();
        let law = |run: u64| class[(run % g) as usize];
        let mut groups: Vec<Vec<u64>> = Vec::new();
        let mut index: std::collections::HashMap<(usize, [u64; 12]), usize> = std::collections::HashMap::new();
        let mut last_point: Option<(u64, [u64; 12])> = None;
        for run in window {
            let point = run / g;
            let reference = match (&self.reference, last_point) {
                (Some(_), _) => [0; 12],
                (None, Some((p, k))) if p == point => k,
                (None, _) => {
                    let k = Reference::key(&self.plan.scenario(point));
                    last_point = Some((point, k));
                    k
                }
            };
            let at = *index.entry((law(run), reference)).or_insert_with(|| {
                groups.push(Vec::new());
                groups.len() - 1
            });
            groups[at].push(run);
        }
        groups.into_iter().flat_map(|runs| runs.chunks(BATCH).map(<[u64]>::to_vec).collect::<Vec<_>>()).collect()
    }

    /// Simulates one batch of [`Shared::batches`] (runs of one design and
    /// one reference) and returns its rows in the batch's order.
    fn batch(&self, runs: &[u64]) -> Vec<RunRow> {
        let g = self.study.gains.len() as u64;
        let mut inputs: Vec<(u64, u64, usize, Scenario)> = Vec::with_capacity(runs.len());
        for &run in runs {
            let point = run / g;
            let scenario = match inputs.last() {
                Some((r, _, _, s)) if r / g == point => s.clone(),
                _ => self.plan.scenario(point),
            };
            inputs.push((run, self.plan.seed(point), (run % g) as usize, scenario));
        }
        let reference = match &self.reference {
            Some(r) => Ok(r.clone()),
            None => Reference::new(&inputs[0].3).map(Arc::new),
        };
        let outcomes = match reference {
            Ok(reference) => {
                let lanes: Vec<RunInput> = inputs
                    .iter()
                    .map(|(_, seed, g, s)| RunInput {
                        scenario: s,
                        gains: &self.study.gains[*g],
                        rng: stream(*seed, NOISE_STREAM),
                    })
                    .collect();
                simulate_batch_with(&lanes, &reference, &self.study.tolerance.requirements)
            }
            Err(e) => vec![RunOutcome::failed(RunStatus::Infeasible(e)); inputs.len()],
        };
        inputs
            .iter()
            .zip(outcomes)
            .map(|((run, seed, gain, _), outcome)| {
                let pass = self.study.tolerance.passes(&outcome);
                RunRow { run: *run, seed: *seed, gain: *gain, outcome, pass }
            })
            .collect()
    }
}

fn shared<'a>(study: &'a Study, plan: &'a Plan) -> Shared<'a> {
    let reference = if study.trajectory_varies() {
        None
    } else {
        Some(Arc::new(Reference::new(&study.scenario).expect("validated studies have a feasible reference")))
    };
    Shared { study, plan, reference }
}

/// Runs `runs` of `study` on `threads` threads (0: all cores) and returns the
/// rows in run order.
pub fn run_range(
    study: &Study,
    plan: &Plan,
    runs: Range<u64>,
    threads: usize,
    progress: &dyn Progress,
) -> Result<Vec<RunRow>, SinkError> {
    let mut rows = Vec::with_capacity((runs.end - runs.start) as usize);
    let chunk = (runs.end - runs.start).max(1);
    run_into(study, plan, std::slice::from_ref(&runs), chunk, threads, progress, &mut rows)?;
    Ok(rows)
}

/// Runs the runs of `ranges` (in order) of `study` on `threads` threads (0:
/// all cores), cut into chunks at multiples of `chunk` runs, and hands each
/// finished chunk to `sink` in run order. The sink works on its own thread
/// while the next chunk is simulated; its first error stops the run and is
/// returned.
pub fn run_into(
    study: &Study,
    plan: &Plan,
    ranges: &[Range<u64>],
    chunk: u64,
    threads: usize,
    progress: &dyn Progress,
    sink: &mut dyn RowSink,
) -> Result<(), SinkError> {
    let sh = shared(study, plan);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
    let windows: Vec<Range<u64>> = ranges.iter().flat_map(|r| chunk_ranges(r.clone(), chunk)).collect();
    std::thread::scope(|scope| {
        // One chunk in the channel, one being written, one being simulated.
        let (tx, rx) = std::sync::mpsc::sync_channel::<Vec<RunRow>>(1);
        let writer = scope.spawn(move || -> Result<(), SinkError> {
            for rows in rx {
                sink.accept(rows)?;
            }
            Ok(())
        });
        for w in windows {
            let batches = sh.batches(w.clone());
            let done: Vec<Vec<RunRow>> = pool.install(|| {
                batches
                    .into_par_iter()
                    .map(|runs| {
                        let r = sh.batch(&runs);
                        progress.advance(runs.len() as u64);
                        r
                    })
                    .collect()
            });
            // Back into run order.
            let mut rows: Vec<Option<RunRow>> = (w.start..w.end).map(|_| None).collect();
            for row in done.into_iter().flatten() {
                let at = (row.run - w.start) as usize;
                rows[at] = Some(row);
            }
            let rows: Vec<RunRow> = rows.into_iter().map(|r| r.expect("every run of the window ran once")).collect();
            if tx.send(rows).is_err() {
                break; // the sink failed: its error is returned below
            }
        }
        drop(tx);
        writer.join().unwrap_or_else(|p| std::panic::resume_unwind(p))
    })
}

/// Re-simulates run `run` alone on the scalar path, optionally recording its
/// trace; gives the same row as [`run_range`].
pub fn run_one(study: &Study, plan: &Plan, run: u64, trace: Option<&mut Vec<TraceRow>>) -> RunRow {
    run_one_robust(study, plan, run, trace).0
}

/// [`run_one`], also giving each requirement's robustness with the grid time
/// of the sample that decides it (empty when the run did not complete).
pub fn run_one_robust(
    study: &Study,
    plan: &Plan,
    run: u64,
    trace: Option<&mut Vec<TraceRow>>,
) -> (RunRow, Vec<Robustness>) {
    let g = study.gains.len() as u64;
    let point = run / g;
    let scenario = plan.scenario(point);
    let seed = plan.seed(point);
    let gains = &study.gains[(run % g) as usize];
    let (outcome, robust) = match Reference::new(&scenario) {
        Ok(reference) => simulate_robustness(
            &scenario,
            gains,
            &reference,
            stream(seed, NOISE_STREAM),
            trace,
            &study.tolerance.requirements,
        ),
        Err(e) => (RunOutcome::failed(RunStatus::Infeasible(e)), vec![]),
    };
    let pass = study.tolerance.passes(&outcome);
    (RunRow { run, seed, gain: (run % g) as usize, outcome, pass }, robust)
}

/// A run re-simulated alone and checked against its stored row.
pub struct Rerun {
    /// The re-simulated row.
    pub row: RunRow,
    /// Each requirement's robustness and deciding time (see [`run_one_robust`]).
    pub robustness: Vec<Robustness>,
    /// The first difference from the stored outcome, if any.
    pub same: Result<(), crate::sim::Difference>,
}

/// Re-simulates run `run` alone ([`run_one_robust`], its trace into `trace`
/// if given) and checks it bit for bit against `stored`, the outcome its row
/// holds: the one check `rerun` and the report's traces make.
pub fn rerun_checked(
    study: &Study,
    plan: &Plan,
    run: u64,
    stored: &RunOutcome,
    trace: Option<&mut Vec<TraceRow>>,
) -> Rerun {
    let (row, robustness) = run_one_robust(study, plan, run, trace);
    let same = row.outcome.rerun_matches(stored);
    Rerun { row, robustness, same }
}

/// The worker threads of a batch of jobs could not be started.
#[derive(Debug, thiserror::Error)]
#[error("could not start {threads} worker threads: {source}")]
pub struct ThreadsError {
    /// Threads asked for (0: all cores).
    pub threads: usize,
    /// What rayon said.
    #[source]
    pub source: rayon::ThreadPoolBuildError,
}

/// One run outside a study's plan: a scenario, its gains and its noise seed
/// (the run's noise is stream [`NOISE_STREAM`] of `seed`, as in a study, so
/// `forcesweep simulate --seed SEED` repeats it).
#[derive(Clone, Debug)]
pub struct Job<'a> {
    /// The scenario.
    pub scenario: Scenario,
    /// The gains.
    pub gains: &'a crate::control::Gains,
    /// The noise seed.
    pub seed: u64,
}

/// Simulates `jobs` on `threads` threads (0: all cores), evaluating
/// `requirements` on each, and returns their outcomes in order. Consecutive jobs sharing a reference trajectory are
/// simulated together on the SIMD lanes, [`BATCH`] at a time; the split into
/// batches depends on the jobs alone, so the outcomes are the same for any
/// thread count (and, bit for bit, those of [`simulate`] run one by one).
pub fn simulate_jobs(
    jobs: &[Job],
    threads: usize,
    requirements: &RequirementSet,
) -> Result<Vec<RunOutcome>, ThreadsError> {
    let mut batches: Vec<Range<usize>> = Vec::new();
    let mut start = 0;
    while start < jobs.len() {
        let key = Reference::key(&jobs[start].scenario);
        let mut end = start + 1;
        while end < jobs.len()
            && end - start < BATCH
            && same_law(jobs[end].gains, jobs[start].gains)
            && Reference::key(&jobs[end].scenario) == key
        {
            end += 1;
        }
        batches.push(start..end);
        start = end;
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|source| ThreadsError { threads, source })?;
    let out: Vec<Vec<RunOutcome>> = pool.install(|| {
        batches
            .into_par_iter()
            .map(|r| {
                let part = &jobs[r];
                match Reference::new(&part[0].scenario) {
                    Ok(reference) => {
                        let lanes: Vec<RunInput> = part
                            .iter()
                            .map(|j| RunInput {
                                scenario: &j.scenario,
                                gains: j.gains,
                                rng: stream(j.seed, NOISE_STREAM),
                            })
                            .collect();
                        simulate_batch_with(&lanes, &reference, requirements)
                    }
                    Err(e) => vec![RunOutcome::failed(RunStatus::Infeasible(e)); part.len()],
                }
            })
            .collect()
    });
    Ok(out.into_iter().flatten().collect())
}
