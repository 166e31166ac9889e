//! A finished results folder as the report draws it, loaded once: the
//! verified study (its `study.toml` the study the manifest records), the
//! runs table (the columns the figures need, and every varied parameter's
//! values), the summary and the analysis tables. Every section of the study
//! page reads this model, never the files.

use std::path::Path;

use polars::prelude::DataFrame;

use super::{ReportError, Result, floats};
use crate::metrics::Metric;
use crate::output::analyses::{REGIONS_TABLE, SENSITIVITY_TABLE};
use crate::output::{columns, read_parquet, results};
use crate::sim::RunOutcome;
use crate::study::{Plan, Study};

/// The model of a study page (see the module docs).
pub(crate) struct Model {
    /// Its study.
    pub study: Study,
    /// The study's sample plan (to re-simulate the runs shown).
    pub plan: Plan,
    /// The runs table.
    pub runs: Runs,
    /// The summary table.
    pub summary: DataFrame,
    /// The Sobol' indices, when the study has them.
    pub sensitivity: Option<DataFrame>,
    /// The PRIM boxes, when the study has them.
    pub regions: Option<DataFrame>,
}

impl Model {
    /// Opens the complete results folder `dir` (verified against its
    /// manifest, see [`results::open_complete`]) and reads its tables once.
    pub fn load(dir: &Path) -> Result<Model> {
        let (study, _) = results::open_complete(dir, &[])?;
        let runs = Runs::load(&dir.join(results::RUNS_TABLE), &study)?;
        let summary = read_parquet(&dir.join(results::SUMMARY_TABLE))?;
        let optional = |name: &str| -> Result<Option<DataFrame>> {
            let path = dir.join(name);
            if !path.exists() {
                return Ok(None);
            }
            read_parquet(&path).map(Some).map_err(|source| ReportError::Table { path, source })
        };
        let (sensitivity, regions) = (optional(SENSITIVITY_TABLE)?, optional(REGIONS_TABLE)?);
        let plan = Plan::new(&study);
        Ok(Model { study, plan, runs, summary, sensitivity, regions })
    }

    /// Re-simulates run `run` (row `i` of the runs table), with its trace,
    /// and checks it bit for bit against its row (see
    /// [`crate::study::rerun_checked`]).
    pub fn resimulate(&self, i: usize) -> Result<(Vec<crate::sim::TraceRow>, Vec<crate::requirement::Robustness>)> {
        let run = self.runs.run[i];
        let mut trace = Vec::new();
        let again = crate::study::rerun_checked(&self.study, &self.plan, run, &self.runs.outcome(i), Some(&mut trace));
        again.same.map_err(|d| ReportError::mismatch(run, d))?;
        Ok((trace, again.robustness))
    }
}

/// The runs table, as the report needs it.
pub(crate) struct Runs {
    pub run: Vec<u64>,
    pub gain_set: Vec<String>,
    pub stiffness: Vec<f64>,
    pub noise: Vec<f64>,
    pub noise_label: &'static str,
    /// Each metric's column, in [`Metric::ALL`] order (see [`Runs::metric`]).
    pub metrics: Vec<Vec<Option<f64>>>,
    pub pass: Vec<bool>,
    pub diverged: Vec<bool>,
    /// Each requirement's robustness column (`req_<name>`), in file order.
    pub requirements: Vec<Vec<Option<f64>>>,
    /// Per varied parameter (study order), its value in each run (its first
    /// joint's, for a per-joint one).
    pub varied: Vec<Vec<f64>>,
}

impl Runs {
    /// Row `i` as a run's outcome (metrics, divergence, robustness).
    pub fn outcome(&self, i: usize) -> RunOutcome {
        RunOutcome::read_back_with(
            crate::metrics::Metrics::from_values(|m| self.metric(m)[i]),
            self.diverged[i],
            self.requirements.iter().map(|c| c[i].unwrap_or(f64::NAN)).collect(),
        )
    }

    /// The column of metric `m`.
    pub fn metric(&self, m: Metric) -> &[Option<f64>] {
        &self.metrics[m.index()]
    }

    /// Why the runs of gain set `name` fail (see
    /// [`crate::study::tolerance::FailureCounts`]).
    pub fn failures(&self, study: &Study, name: &str) -> crate::study::tolerance::FailureCounts {
        let mut c = crate::study::tolerance::FailureCounts::default();
        for i in (0..self.run.len()).filter(|&i| self.gain_set[i] == name) {
            c.add(&study.tolerance, &self.outcome(i));
        }
        c
    }

    /// The runs table at `path` of `study`, read once.
    fn load(path: &Path, study: &Study) -> Result<Runs> {
        let table = |source| ReportError::Table { path: path.to_path_buf(), source };
        // read_parquet's errors name the file already.
        let df = read_parquet(path)?;
        let f64s = |name: &str| -> Result<Vec<Option<f64>>> { floats(&df, name).map_err(table) };
        let dense = |v: Vec<Option<f64>>| v.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect::<Vec<f64>>();
        let sk = dense(f64s("stiffness_noise_std")?);
        let sf = dense(f64s("force_noise_std")?);
        let varies = |v: &[f64]| v.iter().any(|x| *x != v[0]);
        let (noise, noise_label) =
            if !varies(&sk) && varies(&sf) { (sf, "force noise σ_f (N)") } else { (sk, "stiffness noise σ_k (N/m)") };
        let metrics = Metric::ALL.iter().map(|m| f64s(m.name())).collect::<Result<Vec<_>>>()?;
        let req_names: Vec<String> = df
            .get_column_names()
            .iter()
            .filter(|n| n.starts_with(columns::REQUIREMENT_PREFIX))
            .map(|n| n.to_string())
            .collect();
        let requirements = req_names.iter().map(|n| f64s(n)).collect::<Result<Vec<_>>>()?;
        let varied = study
            .vary
            .iter()
            .map(|(p, _)| Ok(dense(f64s(&crate::model::value_column(p))?)))
            .collect::<Result<Vec<_>>>()?;
        Ok(Runs {
            run: df.column(columns::RUN)?.u64()?.iter().map(|x| x.unwrap_or(0)).collect(),
            gain_set: df.column(columns::GAIN_SET)?.str()?.iter().map(|x| x.unwrap_or("").to_string()).collect(),
            stiffness: dense(f64s("wall_stiffness")?),
            noise,
            noise_label,
            metrics,
            pass: df.column(columns::PASS)?.bool()?.iter().map(|x| x.unwrap_or(false)).collect(),
            diverged: df.column(columns::DIVERGED)?.bool()?.iter().map(|x| x.unwrap_or(false)).collect(),
            requirements,
            varied,
        })
    }

    /// Each run's value of the varied parameter `p` of `study`.
    pub fn values(&self, study: &Study, p: &str) -> &[f64] {
        let j = study.vary.iter().position(|(q, _)| q == p).expect("a varied parameter");
        &self.varied[j]
    }

    /// Row indices of gain set `g`.
    pub fn of(&self, g: &str) -> Vec<usize> {
        (0..self.run.len()).filter(|&i| self.gain_set[i] == g).collect()
    }
}
