//! `forcesweep rerun`.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;

use super::{input_err, metrics_table, open_results, read_rows, refusal};
use crate::output::results;
use crate::output::write_trace;
use crate::study::{Plan, rerun_checked};

/// `forcesweep rerun`: re-simulates run `run` from the resolved study alone,
/// prints its metrics and compares them with its row.
pub fn rerun(dir: &Path, run: u64, trace: Option<&Path>, force: bool) -> Result<(String, bool)> {
    let (study, _) = open_results(dir)?;
    if run >= study.total_runs() {
        return Err(input_err(format!("--run {run}: the study has runs 0..{}", study.total_runs() - 1)));
    }
    if let Some(path) = trace {
        results::check_output_file(path, "--trace", results::OutputKind::Trace, force, None).map_err(refusal)?;
    }
    let stored = read_rows(dir, &study)?.swap_remove(run as usize);
    let plan = Plan::new(&study);
    let mut rows = Vec::new();
    let again = rerun_checked(&study, &plan, run, &stored.outcome, trace.is_some().then_some(&mut rows));
    let (row, matches) = (&again.row, &again.same);
    if let Some(path) = trace {
        write_trace(&rows, path)?;
    }
    let mut text =
        format!("run {run} of {} (seed {}, gain set {})\n", study.name, row.seed, study.gains[row.gain].name);
    let s = plan.scenario(run / study.gains.len() as u64);
    for (name, _) in &study.vary {
        let _ = writeln!(text, "{name:<22} {}", s.get(name).expect("known parameter"));
    }
    text.push_str(&metrics_table(&row.outcome));
    // Each requirement's robustness, and the sample and window that decide it.
    for (req, r) in study.tolerance.requirements.list().iter().zip(&again.robustness) {
        let _ = writeln!(text, "{:<22} {} ({})", req.column(), r.rho, req.decided(r, s.duration));
    }
    let _ = writeln!(text, "{:<22} {}", "pass", row.pass);
    let table = dir.join(results::RUNS_TABLE);
    let same = matches.is_ok() && stored.pass == row.pass;
    let verdict = if same { "identical, bit for bit, to its row in" } else { "DIFFERENT from its row in" };
    let _ = writeln!(text, "{verdict} {}", table.display());
    Ok((text, same))
}
