//! `estimate.parquet`: one row per evaluated sample of a rare-failure
//! estimate, in evaluation order.
//!
//! Columns: `gain_set` (string), `stratum` (u32, the index of the
//! combination of `values` parameters), `repetition`, `level`, `chain`,
//! `step` (u32: where the sample sits; level 0's chain is the sample's
//! index and its step 0), `seed` (u64, the run's noise seed: `forcesweep
//! simulate --seed` repeats it), `state` (bool: the sample became a state
//! of its level; a rejected proposal is false), one column per varied
//! parameter (the value simulated: the continuous ones, then the strata's),
//! `margin` (f64, positive: the run fails).

use crate::output::columns;
use std::path::Path;

use polars::prelude::*;

/// The table of every sample.
pub const ESTIMATE_TABLE: &str = "estimate.parquet";
/// The estimate, as `forcesweep estimate --json` prints it.
pub const ESTIMATE_SUMMARY: &str = "estimate.json";
/// The manifest of an estimate folder (written last; it vouches for
/// `study.toml`, [`ESTIMATE_TABLE`] and [`ESTIMATE_SUMMARY`]).
pub const ESTIMATE_MANIFEST: &str = "estimate-manifest.json";
/// Where an estimate keeps the margins of finished batches until it commits.
pub const ESTIMATE_CACHE: &str = "estimate-cache";

/// One evaluated sample, as a table row.
#[derive(Clone, Debug, PartialEq)]
pub struct EstimateRow {
    /// Gain-set name.
    pub gain_set: String,
    /// Stratum index.
    pub stratum: u32,
    /// Repetition.
    pub repetition: u32,
    /// Level.
    pub level: u32,
    /// Chain.
    pub chain: u32,
    /// Step along the chain.
    pub step: u32,
    /// Noise seed.
    pub seed: u64,
    /// Whether it became a state of its level.
    pub state: bool,
    /// Values of the varied parameters.
    pub params: Vec<f64>,
    /// Its margin.
    pub margin: f64,
}

/// The table of `rows`, with `params` naming the parameter columns.
pub fn estimate_frame(params: &[String], rows: &[EstimateRow]) -> PolarsResult<DataFrame> {
    let u32s = |f: fn(&EstimateRow) -> u32| rows.iter().map(f).collect::<Vec<u32>>();
    let mut cols: Vec<Column> = vec![
        Column::new(columns::GAIN_SET.into(), rows.iter().map(|r| r.gain_set.as_str()).collect::<Vec<_>>()),
        Column::new("stratum".into(), u32s(|r| r.stratum)),
        Column::new("repetition".into(), u32s(|r| r.repetition)),
        Column::new("level".into(), u32s(|r| r.level)),
        Column::new("chain".into(), u32s(|r| r.chain)),
        Column::new("step".into(), u32s(|r| r.step)),
        Column::new(columns::SEED.into(), rows.iter().map(|r| r.seed).collect::<Vec<u64>>()),
        Column::new("state".into(), rows.iter().map(|r| r.state).collect::<Vec<bool>>()),
    ];
    for (j, p) in params.iter().enumerate() {
        cols.push(Column::new(p.as_str().into(), rows.iter().map(|r| r.params[j]).collect::<Vec<f64>>()));
    }
    cols.push(Column::new("margin".into(), rows.iter().map(|r| r.margin).collect::<Vec<f64>>()));
    DataFrame::new(rows.len(), cols)
}

/// Reads `estimate.parquet` back (`params` names the parameter columns).
pub fn read_estimate(path: &Path, params: &[String]) -> PolarsResult<Vec<EstimateRow>> {
    let df = super::read_parquet(path)?;
    let u32s =
        |n: &str| -> PolarsResult<Vec<u32>> { Ok(df.column(n)?.u32()?.iter().map(|x| x.unwrap_or(0)).collect()) };
    let f64s = |n: &str| -> PolarsResult<Vec<f64>> {
        Ok(df.column(n)?.cast(&DataType::Float64)?.f64()?.iter().map(|x| x.unwrap_or(f64::NAN)).collect())
    };
    let gain: Vec<String> = df.column(columns::GAIN_SET)?.str()?.iter().map(|s| s.unwrap_or("").to_string()).collect();
    let (stratum, repetition, level, chain, step) =
        (u32s("stratum")?, u32s("repetition")?, u32s("level")?, u32s("chain")?, u32s("step")?);
    let seed: Vec<u64> = df.column(columns::SEED)?.u64()?.iter().map(|x| x.unwrap_or(0)).collect();
    let state: Vec<bool> = df.column("state")?.bool()?.iter().map(|x| x.unwrap_or(false)).collect();
    let pcols: Vec<Vec<f64>> = params.iter().map(|p| f64s(p)).collect::<PolarsResult<_>>()?;
    let margin = f64s("margin")?;
    Ok((0..df.height())
        .map(|i| EstimateRow {
            gain_set: gain[i].clone(),
            stratum: stratum[i],
            repetition: repetition[i],
            level: level[i],
            chain: chain[i],
            step: step[i],
            seed: seed[i],
            state: state[i],
            params: pcols.iter().map(|c| c[i]).collect(),
            margin: margin[i],
        })
        .collect())
}
