//! What the varied ranges can reach: the scenario must be valid for every
//! value each distribution can produce, at the corners of the box the
//! ranges span (limits that couple parameters, such as `ss_window` below
//! `duration`), and the reference trajectory must stay in the workspace.

use super::config::{Study, StudyError};
use super::dist::{Dist, NORMAL_REACH};
use super::raw::{Ctx, join};
use crate::model::{Scenario, short};
use crate::sim::Reference;
use crate::sim::reference::REFERENCE_PARAMS;

/// Checks the fixed scenario against the varied ranges: valid with every
/// varied parameter at its lowest value (not at its default, which no run
/// uses: a varied `ss_window` below its default 2 s is valid with
/// `duration = 1.5`), with each parameter at either end of its range, and
/// over the box of the ranges ([`check_box`]). A refusal names the varied
/// range at fault, or the fixed value when no range is.
pub(super) fn check_reach(cx: &Ctx, scenario: &Scenario, vary: &[(String, Dist)]) -> Result<(), StudyError> {
    let mut probe = scenario.clone();
    for (name, d) in vary {
        probe.set(name, d.support().0);
    }
    let probed = probe.validate();
    if let Err(e) = &probed
        && !vary.iter().any(|(n, _)| n == e.key)
    {
        // A fixed value at fault, or one a varied range puts at fault
        // (a varied duration below a fixed ss_window): name the range.
        let culprit = vary.iter().find_map(|(name, d)| {
            let mut s = scenario.clone();
            s.set(name, d.support().0);
            s.validate().err().filter(|_| scenario.validate().is_ok()).map(|e| (name, d.support().0, e))
        });
        return match culprit {
            Some((name, v, e)) => {
                cx.err(join("vary", name), format!("the value {} would make {} invalid: {}", short(v), e.key, e.reason))
            }
            None => cx.err(join("scenario", e.key), e.reason.clone()),
        };
    }
    // Every value each distribution can produce must make a valid scenario.
    for (name, dist) in vary {
        let path = join("vary", name);
        let (lo, hi) = dist.support();
        for end in [lo, hi] {
            let mut s = probe.clone();
            s.set(name, end);
            let mut alone = scenario.clone();
            alone.set(name, end);
            // A value valid on its own but not with another varied
            // range's is a coupling: the box check below names both.
            if let (Err(e), Err(_)) = (s.validate(), alone.validate()) {
                let what = match dist {
                    Dist::Normal { min: None, .. } | Dist::Normal { max: None, .. } => {
                        format!("an unbounded normal reaches {} (mean ± {NORMAL_REACH} std), which", short(end))
                    }
                    _ => format!("the value {}", short(end)),
                };
                let fix = if matches!(dist, Dist::Normal { .. }) { "; bound it with `min`/`max`" } else { "" };
                return cx.err(&path, format!("{what} would make {} invalid: {}{fix}", e.key, e.reason));
            }
        }
    }
    check_box(cx, &probe, vary)?;
    if let Err(e) = probed {
        return cx.err(join("vary", e.key), e.reason);
    }
    Ok(())
}

/// Each varied parameter with the ends of its range.
type Ends<'a> = [(&'a str, [f64; 2])];

/// The corner `bits` of the parameters `subset` (indices into `ends`):
/// `base` with the `b`-th of them at its low end where bit `b` is 0, at its
/// high end where it is 1; and the values set, in `subset` order, for the
/// message.
fn corner<'a>(base: &Scenario, ends: &Ends<'a>, subset: &[usize], bits: usize) -> (Scenario, Vec<(&'a str, f64)>) {
    let mut s = base.clone();
    let mut set = Vec::with_capacity(subset.len());
    for (b, &i) in subset.iter().enumerate() {
        let (name, range) = ends[i];
        let v = range[(bits >> b) & 1];
        s.set(name, v);
        set.push((name, v));
    }
    (s, set)
}

/// Every corner of the parameters `subset` on `base`.
fn corners<'a, 's>(
    base: &'s Scenario,
    ends: &'s Ends<'a>,
    subset: &'s [usize],
) -> impl Iterator<Item = (Scenario, Vec<(&'a str, f64)>)> + 's {
    (0..1usize << subset.len()).map(move |bits| corner(base, ends, subset, bits))
}

/// `a = 1 and b = 2`, for the message naming a corner.
fn describe(set: &[(&str, f64)]) -> String {
    set.iter().map(|(n, v)| format!("{n} = {}", short(*v))).collect::<Vec<_>>().join(" and ")
}

/// Checks limits that couple parameters over the whole box of the varied
/// ranges: the scenario must be valid at every corner of every set of two
/// or three varied parameters (each at an end of its range, the rest as in
/// `scenario`; a single parameter's ends are checked before), so that for
/// instance a varied `ss_window` never exceeds a varied `duration`; and the
/// reference trajectory must stay in the workspace at every corner of the
/// varied reference parameters (at the longest duration).
fn check_box(cx: &Ctx, scenario: &Scenario, vary: &[(String, Dist)]) -> Result<(), StudyError> {
    let ends: Vec<(&str, [f64; 2])> = vary
        .iter()
        .map(|(n, d)| {
            let (lo, hi) = d.support();
            (n.as_str(), [lo, hi])
        })
        .collect();
    // Every subset of two or three parameters, every corner of it.
    let mut subsets: Vec<Vec<usize>> = Vec::new();
    let d = ends.len();
    for i in 0..d {
        for j in i + 1..d {
            subsets.push(vec![i, j]);
            for k in j + 1..d {
                subsets.push(vec![i, j, k]);
            }
        }
    }
    for subset in &subsets {
        for (s, set) in corners(scenario, &ends, subset) {
            if let Err(e) = s.validate() {
                let key = set.iter().find(|(n, _)| *n == e.key).map_or(set[0].0, |(n, _)| *n);
                return cx.err(
                    join("vary", key),
                    format!(
                        "the varied ranges reach {} together, where {}: {} (limits that couple parameters must hold \
                         over the whole box of the ranges; narrow one of them)",
                        describe(&set),
                        e.key,
                        e.reason
                    ),
                );
            }
        }
    }
    // The reference at the corners of its varied parameters (timing held at
    // its longest duration, which sees the most of the sweep).
    let timing = ["duration", "control_period", "substeps"];
    let refs: Vec<usize> =
        (0..d).filter(|&i| REFERENCE_PARAMS.contains(&ends[i].0) && !timing.contains(&ends[i].0)).collect();
    if refs.is_empty() {
        return Ok(());
    }
    let mut base = scenario.clone();
    for (n, [_, hi]) in &ends {
        if *n == "duration" {
            base.set(n, *hi);
        }
    }
    let grid = (base.duration / base.step()).max(1.0);
    let mut sets: Vec<Vec<usize>> = refs.iter().map(|&i| vec![i]).collect();
    if refs.len() <= 4 && grid * f64::from(1u32 << refs.len()) <= 5e7 {
        sets = vec![refs.clone()];
    }
    for subset in &sets {
        for (s, set) in corners(&base, &ends, subset) {
            if s.validate().is_ok()
                && let Err(e) = Reference::new(&s)
            {
                return cx.err(join("vary", set[0].0), format!("with {}: {e}; narrow the range", describe(&set)));
            }
        }
    }
    Ok(())
}

/// Checks that the reference trajectory of a study whose varied parameters
/// leave it alone stays in the workspace (one that varies it was checked
/// at the corners of its ranges).
pub(super) fn check_reference(cx: &Ctx, study: &Study) -> Result<(), StudyError> {
    if !study.trajectory_varies()
        && let Err(e) = Reference::new(&study.scenario)
    {
        return cx.err("scenario", e.to_string());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_corner_sets_each_parameter_of_its_subset_at_the_end_its_bit_picks() {
        let base = Scenario::default();
        let ends = [("duration", [1.0, 3.0]), ("ss_window", [0.2, 0.4]), ("m3", [0.5, 2.0])];
        let (s, set) = corner(&base, &ends, &[0, 2], 0b10);
        assert_eq!(set, vec![("duration", 1.0), ("m3", 2.0)]);
        assert_eq!((s.duration, s.m3, s.ss_window), (1.0, 2.0, base.ss_window));
        let all: Vec<Vec<(&str, f64)>> = corners(&base, &ends, &[1, 0]).map(|(_, set)| set).collect();
        assert_eq!(
            all,
            vec![
                vec![("ss_window", 0.2), ("duration", 1.0)],
                vec![("ss_window", 0.4), ("duration", 1.0)],
                vec![("ss_window", 0.2), ("duration", 3.0)],
                vec![("ss_window", 0.4), ("duration", 3.0)],
            ]
        );
        assert_eq!(describe(&all[3]), "ss_window = 0.4 and duration = 3");
    }
}
