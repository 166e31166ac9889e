//! `forcesweep simulate`.

use std::path::Path;

use anyhow::Result;

use super::{input_err, metrics_table};
use crate::control::Gains;
use crate::model::Scenario;
use crate::output::write_trace;
use crate::sim::simulate_scenario;
use crate::study::sampling::{NOISE_STREAM, stream};

/// `forcesweep simulate`: one run of a scenario; prints its metrics and
/// optionally writes its trace.
pub fn simulate(scenario: &Scenario, gains: &Gains, seed: u64, trace: Option<&Path>, force: bool) -> Result<String> {
    if let Some(path) = trace {
        crate::output::results::check_output_file(
            path,
            "--trace",
            crate::output::results::OutputKind::Trace,
            force,
            None,
        )
        .map_err(super::refusal)?;
    }
    scenario.validate().map_err(|e| input_err(format!("--{}: {}", e.key.replace('_', "-"), e.reason)))?;
    gains
        .validate(Some(scenario.duration))
        .map_err(|e| input_err(format!("--{}: {}", e.key.replace('_', "-"), e.reason)))?;
    crate::sim::Reference::new(scenario).map_err(|e| input_err(e.to_string()))?;
    let mut rows = Vec::new();
    let out = simulate_scenario(scenario, gains, stream(seed, NOISE_STREAM), trace.is_some().then_some(&mut rows));
    if let Some(path) = trace {
        write_trace(&rows, path)?;
    }
    Ok(metrics_table(&out))
}
