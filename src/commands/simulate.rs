//! `forcesweep simulate`.

use std::path::Path;

use anyhow::Result;

use super::{input_err, metrics_table};
use crate::control::Gains;
use crate::model::Scenario;
use crate::output::write_trace;
use crate::requirement::{Requirement, RequirementSet, format_rho};
use crate::sim::simulate_robustness;
use crate::study::sampling::{NOISE_STREAM, stream};

/// `forcesweep simulate`: one run of a scenario; prints its metrics, then
/// `req_<i> <ρ> <t>` for each requirement formula (its 1-based position, its
/// robustness at full precision, the grid time of the sample that decides
/// it), and optionally writes its trace.
pub fn simulate(
    scenario: &Scenario,
    gains: &Gains,
    seed: u64,
    trace: Option<&Path>,
    force: bool,
    formulas: &[String],
) -> Result<String> {
    let mut list = Vec::new();
    for (i, f) in formulas.iter().enumerate() {
        let r = Requirement::new(&format!("{}", i + 1), f, None)
            .map_err(|e| input_err(format!("--requirement {} ({f}): {e}", i + 1)))?;
        list.push(r);
    }
    let requirements = RequirementSet::new(list);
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
    let reference = crate::sim::Reference::new(scenario).map_err(|e| input_err(e.to_string()))?;
    let mut rows = Vec::new();
    let (out, rob) = simulate_robustness(
        scenario,
        gains,
        &reference,
        stream(seed, NOISE_STREAM),
        trace.is_some().then_some(&mut rows),
        &requirements,
    );
    if let Some(path) = trace {
        write_trace(&rows, path)?;
    }
    let mut text = metrics_table(&out);
    for i in 0..requirements.len() {
        match rob.get(i) {
            Some(r) => text.push_str(&format!("req_{} {} {}\n", i + 1, format_rho(r.rho), r.at)),
            None => text.push_str(&format!("req_{} null\n", i + 1)),
        }
    }
    Ok(text)
}
