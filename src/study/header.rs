//! The `[study]` table: name, description, seed, sampler, the number of
//! sample points (which depends on the sampler and the varied parameters),
//! and the `group_by` parameters of the summary.

use toml::Value;

use super::config::{
    MAX_GROUP_BINS, MAX_LHS_POINTS, MAX_NAME_LEN, MAX_POINTS, MAX_SOBOL_DIMS, MAX_SOBOL_POINTS, MIN_SALTELLI_BASE,
    Sampler, StudyError,
};
use super::dist::Dist;
use super::raw::{Ctx, RawHeader, did_you_mean, join};
use crate::model::{PARAMS, ParamKind};

/// The `[study]` table, validated but for what needs the varied
/// parameters (the point count and `group_by`).
pub(super) struct Header {
    /// Output folder name.
    pub(super) name: String,
    /// Free text.
    pub(super) description: String,
    /// Study seed.
    pub(super) seed: u64,
    /// Sampler.
    pub(super) sampler: Sampler,
    /// `runs` as given (at least 1).
    pub(super) runs: Option<i64>,
    /// Bins for continuous `group_by` parameters.
    pub(super) group_bins: u32,
    /// `group_by` as written.
    pub(super) group_by: Option<Value>,
}

/// The samplers, as a study file names them.
const SAMPLERS: [&str; 5] = ["random", "lhs", "grid", "sobol", "saltelli"];

/// Validates the `[study]` table `v` (it must be there: it names the study).
pub(super) fn parse_header(cx: &Ctx, v: Option<Value>) -> Result<Header, StudyError> {
    let Some(v) = v else {
        return cx.err("study", "missing table [study] (it needs at least `name`)");
    };
    let st: RawHeader = cx.read("study", v, RawHeader::KEYS, "key")?;
    let name = match &st.name {
        Some(v) => cx.string("study.name", v)?.to_string(),
        None => return cx.err("study.name", "missing (it names the output folder)"),
    };
    if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c)) || name.starts_with('.')
    {
        return cx.err("study.name", "must be a folder name: letters, digits, '-', '_', '.', not starting with '.'");
    }
    if name.len() > MAX_NAME_LEN {
        return cx.err("study.name", format!("is {} characters long; at most {MAX_NAME_LEN}", name.len()));
    }
    let description =
        st.description.as_ref().map(|v| cx.string("study.description", v)).transpose()?.unwrap_or("").to_string();
    let seed = st.seed.as_ref().map(|v| cx.integer("study.seed", v, 0)).transpose()?.unwrap_or(0) as u64;
    let sampler = match st.sampler.as_ref().map(|v| cx.string("study.sampler", v)).transpose()? {
        None | Some("random") => Sampler::Random,
        Some("lhs") => Sampler::Lhs,
        Some("grid") => Sampler::Grid,
        Some("sobol") => Sampler::Sobol,
        Some("saltelli") => Sampler::Saltelli,
        Some(other) => {
            let hint = did_you_mean(other, SAMPLERS);
            return cx.err("study.sampler", format!("`{other}` is not one of {}{hint}", SAMPLERS.join(", ")));
        }
    };
    let runs = st.runs.as_ref().map(|v| cx.integer("study.runs", v, 1)).transpose()?;
    let group_bins = st.group_bins.as_ref().map(|v| cx.integer("study.group_bins", v, 1)).transpose()?.unwrap_or(4);
    if group_bins > MAX_GROUP_BINS {
        return cx.err(
            "study.group_bins",
            format!(
                "{group_bins} bins is more than {MAX_GROUP_BINS} (each bin is a summary row per gain set and cell)"
            ),
        );
    }
    Ok(Header { name, description, seed, sampler, runs, group_bins: group_bins as u32, group_by: st.group_by })
}

/// The powers of two around `n`, for the message refusing it.
fn nearest_powers(n: u64) -> String {
    let up = n.next_power_of_two();
    if up / 2 >= 1 && up / 2 != n { format!("{} or {up}", up / 2) } else { up.to_string() }
}

/// The number of sample points: the grid's size, `runs` base points times
/// `d + 3` for saltelli, else `runs`; each sampler's limits checked.
pub(super) fn points(cx: &Ctx, head: &Header, vary: &[(String, Dist)]) -> Result<u64, StudyError> {
    let runs = head.runs;
    let points = match head.sampler {
        Sampler::Grid => {
            if vary.is_empty() {
                return cx.err("vary", "sampler = \"grid\" needs at least one [vary.<param>] with `values`");
            }
            let mut n: u64 = 1;
            for (name, d) in vary {
                match d {
                    Dist::Values(v) => n = n.saturating_mul(v.len() as u64),
                    _ => {
                        return cx.err(join("vary", name), "sampler = \"grid\" takes only `values` lists");
                    }
                }
            }
            if let Some(r) = runs.filter(|r| *r as u64 != n) {
                return cx
                    .err("study.runs", format!("is {r} but the grid has {n} points; remove `runs` or make it {n}"));
            }
            n
        }
        Sampler::Saltelli => {
            let Some(n) = runs.map(|r| r as u64) else {
                return cx.err("study.runs", "missing (how many base points N; the study runs N (d + 2) points)");
            };
            if vary.len() < 2 {
                return cx.err(
                    "study.sampler",
                    format!("sampler = \"saltelli\" needs at least 2 varied parameters, found {}", vary.len()),
                );
            }
            if 2 * vary.len() > MAX_SOBOL_DIMS {
                return cx.err("vary", format!("saltelli varies at most {} parameters", MAX_SOBOL_DIMS / 2));
            }
            if !n.is_power_of_two() {
                return cx.err(
                    "study.runs",
                    format!(
                        "saltelli needs a power of two base points (the Sobol' sequence is balanced only then): \
                         {n} is not; use {}",
                        nearest_powers(n)
                    ),
                );
            }
            if n > MAX_SOBOL_POINTS {
                return cx
                    .err("study.runs", format!("{n} base points is more than saltelli allows ({MAX_SOBOL_POINTS})"));
            }
            if n < MIN_SALTELLI_BASE {
                return cx.err(
                    "study.runs",
                    format!(
                        "{n} base points cannot estimate Sobol' indices (each index is a ratio of variances over \
                         the base points, and its interval a bootstrap of them): give at least {MIN_SALTELLI_BASE}"
                    ),
                );
            }
            n * (vary.len() as u64 + 3)
        }
        Sampler::Sobol => {
            let Some(n) = runs.map(|r| r as u64) else {
                return cx.err("study.runs", "missing (how many sample points to draw)");
            };
            if n > MAX_SOBOL_POINTS {
                return cx.err("study.runs", format!("{n} points is more than sobol allows ({MAX_SOBOL_POINTS})"));
            }
            if vary.len() > MAX_SOBOL_DIMS {
                return cx.err("vary", format!("sobol varies at most {MAX_SOBOL_DIMS} parameters"));
            }
            n
        }
        _ => match runs {
            Some(r) => r as u64,
            None => return cx.err("study.runs", "missing (how many sample points to draw)"),
        },
    };
    // LHS keeps one stratum index (u32) per point and parameter in memory.
    let limit = if head.sampler == Sampler::Lhs { MAX_LHS_POINTS } else { MAX_POINTS };
    if points > limit {
        return cx
            .err("study.runs", format!("{points} points is more than this sampler allows ({limit}); split the study"));
    }
    Ok(points)
}

/// Validates `group_by` (as written in `[study]`): varied parameters with
/// one column each, none twice.
pub(super) fn parse_group_by(cx: &Ctx, v: Option<&Value>, vary: &[(String, Dist)]) -> Result<Vec<String>, StudyError> {
    let Some(v) = v else { return Ok(Vec::new()) };
    let arr = v.as_array().map_or_else(|| cx.err("study.group_by", "expected an array of parameter names"), Ok)?;
    let mut out = Vec::new();
    for (i, g) in arr.iter().enumerate() {
        let key = format!("study.group_by[{i}]");
        let g = cx.string(&key, g)?;
        if !vary.iter().any(|(n, _)| n == g) {
            let hint = did_you_mean(g, vary.iter().map(|(n, _)| n.as_str()));
            return cx.err(key, format!("`{g}` is not a varied parameter{hint}"));
        }
        if PARAMS.iter().any(|p| p.name == g && p.kind == ParamKind::PerJoint) {
            return cx.err(key, format!("`{g}` has one column per joint; it cannot be grouped by"));
        }
        if out.iter().any(|o| o == g) {
            return cx.err(key, format!("`{g}` is named twice"));
        }
        out.push(g.to_string());
    }
    Ok(out)
}
