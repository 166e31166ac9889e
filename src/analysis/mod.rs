//! Statistics that read finished tables: pass-rate intervals, bootstrap
//! intervals and the analyses built on them. Pure functions of their inputs
//! (columns in, numbers out): `output` reads and writes the files, `report`
//! draws the results.

pub mod compare;
pub mod stats;

pub mod bins;
pub mod regions;
pub mod sensitivity;
pub mod summary;
pub mod verdict;

pub use compare::{
    Arm, CompareError, CompareSettings, Comparison, GateOutcome, MetricChange, RequirementChange, Verdict, p_text,
    sig3, sig3_opt,
};
pub use stats::{
    binomial_half_cdf, bootstrap_interval, fisher_exact, mcnemar_exact, mcnemar_exact_worse, newcombe_paired,
    newcombe_unpaired, quantile_sorted, wilson,
};
pub use verdict::{GainSetVerdict, percent, thousands};
