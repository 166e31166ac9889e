//! The objective seam: a batch of points in, one margin per point out, or a
//! typed error. The optimisers ([`super::cmaes`], the random baseline) and
//! the rare-failure estimator ([`super::subset`]) see nothing else, so each
//! is tested on analytic functions; the simulator is one implementation
//! ([`super::estimate::StudyLimitState`] for the estimate).

use thiserror::Error;

/// Why an objective could not score a batch.
#[derive(Debug, Error)]
pub enum ObjectiveError {
    /// The worker threads could not be started.
    #[error(transparent)]
    Threads(#[from] crate::study::ThreadsError),
    /// Scores could not be recorded (a cache or table write failed).
    #[error("could not record the scores: {0}")]
    Record(Box<dyn std::error::Error + Send + Sync>),
}

impl ObjectiveError {
    /// A failure to record scores, with its cause.
    pub fn record(e: impl std::error::Error + Send + Sync + 'static) -> Self {
        ObjectiveError::Record(Box::new(e))
    }
}

/// A function scored a batch at a time.
pub trait Objective {
    /// One point of the space.
    type Point;

    /// The dimension of the space.
    fn dims(&self) -> usize;

    /// The margin of each point of `batch`, in order (positive: the run
    /// fails; NaN is never returned for a point that ran).
    fn evaluate(&mut self, batch: &[Self::Point]) -> Result<Vec<f64>, ObjectiveError>;
}

/// An analytic objective: `f` of each point, for tests and examples.
pub struct Analytic<P, F> {
    /// The dimension.
    pub dims: usize,
    /// The function.
    pub f: F,
    /// Points evaluated so far.
    pub calls: u64,
    point: std::marker::PhantomData<fn(&P)>,
}

impl<P, F: FnMut(&P) -> f64> Analytic<P, F> {
    /// `f` on `dims` dimensions.
    pub fn new(dims: usize, f: F) -> Self {
        Analytic { dims, f, calls: 0, point: std::marker::PhantomData }
    }
}

impl<P, F: FnMut(&P) -> f64> Objective for Analytic<P, F> {
    type Point = P;

    fn dims(&self) -> usize {
        self.dims
    }

    fn evaluate(&mut self, batch: &[P]) -> Result<Vec<f64>, ObjectiveError> {
        self.calls += batch.len() as u64;
        Ok(batch.iter().map(|p| (self.f)(p)).collect())
    }
}

/// A function of a whole batch of points of `[0, 1]^d` (for tests and
/// analytic problems).
pub struct Batch<F> {
    /// The dimension.
    pub dims: usize,
    /// The function.
    pub f: F,
}

impl<F: FnMut(&[Vec<f64>]) -> Vec<f64>> Objective for Batch<F> {
    type Point = Vec<f64>;

    fn dims(&self) -> usize {
        self.dims
    }

    fn evaluate(&mut self, batch: &[Vec<f64>]) -> Result<Vec<f64>, ObjectiveError> {
        Ok((self.f)(batch))
    }
}
