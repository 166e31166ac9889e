//! A run's time series (`--trace`): Parquet or CSV, as the extension says.

use super::*;

/// The file formats a trace is written in, named by the file's extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TraceFormat {
    /// `.parquet`.
    Parquet,
    /// `.csv`: a header line, then one line per sample, every number at
    /// full precision (it reads back to the same bits).
    Csv,
}

impl TraceFormat {
    /// The format `path`'s extension names (case-insensitive), if any.
    pub fn of(path: &Path) -> Option<TraceFormat> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "parquet" => Some(TraceFormat::Parquet),
            "csv" => Some(TraceFormat::Csv),
            _ => None,
        }
    }
}

/// The trace's columns, in order.
pub const TRACE_COLUMNS: [&str; 19] = [
    "t",
    "theta1",
    "d2",
    "theta3",
    "theta1_dot",
    "d2_dot",
    "theta3_dot",
    "theta1_ref",
    "d2_ref",
    "theta3_ref",
    "f_n",
    "fhat_x",
    "engaged",
    "fhat",
    "pen",
    "v",
    "u1",
    "u2",
    "u3",
];

/// One sample's values in [`TRACE_COLUMNS`] order (`engaged` as 1 or 0).
fn trace_values(r: &TraceRow) -> [f64; 19] {
    [
        r.t,
        r.q[0],
        r.q[1],
        r.q[2],
        r.qd[0],
        r.qd[1],
        r.qd[2],
        r.q_ref[0],
        r.q_ref[1],
        r.q_ref[2],
        r.f_n,
        r.fhat_x,
        f64::from(u8::from(r.engaged)),
        r.fhat,
        r.pen * 1e3,
        r.v * 1e3,
        r.u[0],
        r.u[1],
        r.u[2],
    ]
}

/// Writes a recorded time series in the format `path`'s extension names
/// ([`TraceFormat`]; the caller has checked it), via a temporary file and a
/// rename: `t`, `theta1`, `d2`, `theta3`, their rates `*_dot`, references
/// `*_ref`, `f_n`, `fhat_x` (the raw reading), `engaged`, then the
/// requirements' signals at the sample: `fhat` (N, the filtered reading
/// `−f̄_x`), `pen` (mm), `v` (mm/s), `u1 … u3`.
pub fn write_trace(rows: &[TraceRow], path: &Path) -> PolarsResult<()> {
    match TraceFormat::of(path) {
        Some(TraceFormat::Csv) => write_trace_csv(rows, path),
        _ => write_trace_parquet(rows, path),
    }
}

fn write_trace_csv(rows: &[TraceRow], path: &Path) -> PolarsResult<()> {
    use std::fmt::Write as _;
    let mut text = TRACE_COLUMNS.join(",");
    text.push('\n');
    for r in rows {
        for (i, x) in trace_values(r).iter().enumerate() {
            let sep = if i == 0 { "" } else { "," };
            let _ = if TRACE_COLUMNS[i] == "engaged" {
                write!(text, "{sep}{}", *x != 0.0)
            } else {
                write!(text, "{sep}{x:?}")
            };
        }
        text.push('\n');
    }
    results::write_atomic(path, text.as_bytes()).map_err(|e| PolarsError::ComputeError(e.to_string().into()))
}

fn write_trace_parquet(rows: &[TraceRow], path: &Path) -> PolarsResult<()> {
    let values: Vec<[f64; 19]> = rows.iter().map(trace_values).collect();
    let cols: Vec<Column> = TRACE_COLUMNS
        .iter()
        .enumerate()
        .map(|(i, name)| {
            if *name == "engaged" {
                Column::new((*name).into(), rows.iter().map(|r| r.engaged).collect::<Vec<bool>>())
            } else {
                Column::new((*name).into(), values.iter().map(|v| v[i]).collect::<Vec<f64>>())
            }
        })
        .collect();
    let mut df = DataFrame::new(rows.len(), cols)?;
    write_parquet(&mut df, path)
}
