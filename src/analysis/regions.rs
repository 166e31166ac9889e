//! Failure regions by PRIM, the patient rule induction method (Friedman &
//! Fisher 1999), as used in scenario discovery.
//!
//! Inputs are the varied parameters of each run (one column per parameter)
//! and whether it failed. One box is found at a time:
//!
//! 1. **Peeling.** Starting from the box holding every run, each step tries,
//!    for every parameter, to cut off the `alpha` share (5 %) of the runs in
//!    the box with the lowest values, and the share with the highest (ties
//!    go together, so a discrete parameter loses its whole end value), and
//!    keeps the cut that leaves the highest failure density. It stops when
//!    no cut keeps at least the minimum support (5 % of all runs) or the
//!    density is already 1. Each step's box is one point of the *peeling
//!    trajectory*, from large and diluted to small and pure.
//! 2. **Choosing the box.** The candidates are the trajectory's boxes and
//!    every one-sided box `x_j ≤ v` or `x_j ≥ v` of one parameter, each
//!    holding at least the minimum support and at most half of the runs
//!    searched (a box of most of the runs says nothing about where). With
//!    `b` the failure rate of those runs, the chosen box has the highest
//!    score `coverage · (density − b) / (1 − b)` (then the most failures):
//!    its share of the failures times the share of the way from the base
//!    rate to purity. The whole range scores 0 and a pure region its
//!    coverage; diluting it with passing runs or cutting failures off it
//!    scores less (F1, used before, chose the whole range whenever most runs
//!    fail).
//! 3. **Pasting.** The chosen box is then widened, one `alpha` share of its
//!    runs at a time along one side of one parameter, while that does not
//!    lower the density and the box holds at most half of the runs (the
//!    densest widening first, then the largest).
//! 4. **Dropping idle sides.** A side whose removal lowers the density by
//!    at most 0.01 (within the half) does not describe the region and goes,
//!    the least costly first.
//!
//! **Covering.** The runs in the box are set aside and the search repeats
//! on the rest, for up to `max_boxes` boxes. A box is kept only if it is a
//! region worth reading: at least [`MIN_BOX_FAILURES`] failures, a density
//! that reaches `d*` or twice `b` (its *lift*, density / `b`, is reported),
//! the lower end of the 95 % Wilson interval of its density above `b` (not
//! noise), and, after the first, at least 5 % of all failures. When the
//! first box is not, the whole range is returned alone (failures spread
//! everywhere: no region). Each restricted parameter gets its quasi-p-value
//! (the EMA Workbench's). The numbers of a box count the runs it was
//! searched among (those outside earlier boxes), so coverages add up.

use super::stats::{binomial_upper_tail, wilson};

/// Settings of the search.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PrimOptions {
    /// Share of the box's runs one peeling or pasting step moves (0.05).
    pub alpha: f64,
    /// Least share of all runs a box must hold (0.05).
    pub min_support: f64,
    /// Most boxes (3).
    pub max_boxes: usize,
}

impl Default for PrimOptions {
    fn default() -> Self {
        PrimOptions { alpha: 0.05, min_support: 0.05, max_boxes: 3 }
    }
}

/// One failure region.
#[derive(Clone, Debug, PartialEq)]
pub struct FailureBox {
    /// Per parameter, the inclusive bounds `(lo, hi)`; `None` where the box
    /// does not restrict that side.
    pub bounds: Vec<(Option<f64>, Option<f64>)>,
    /// Share of all failures inside the box.
    pub coverage: f64,
    /// Share of the runs inside that fail.
    pub density: f64,
    /// `density` over the failure rate of the runs it was searched among.
    pub lift: f64,
    /// Per parameter the box restricts, the quasi-p-value of that
    /// restriction (as the EMA Workbench computes it): the chance that a
    /// box of as many runs, drawn from the box without this restriction,
    /// holds at least as many failures, `P(X ≥ failures)` with
    /// `X ~ Binomial(runs, density without it)`. Small: the side matters.
    pub quasi_p: Vec<Option<f64>>,
    /// Runs inside (not counting runs of earlier boxes).
    pub runs: usize,
    /// Failing runs inside (not counting runs of earlier boxes).
    pub failures: usize,
}

impl FailureBox {
    /// Whether the box restricts any parameter.
    pub fn is_restricted(&self) -> bool {
        self.bounds.iter().any(|(lo, hi)| lo.is_some() || hi.is_some())
    }
}

/// The inclusive bounds `(lo, hi)` of one parameter, `None` where open.
type Side = (Option<f64>, Option<f64>);

type Bounds = Vec<Side>;

/// A run's index among the inputs (4 bytes, so the row lists of a search
/// over millions of runs stay small).
type Row = u32;

fn inside(x: &[Vec<f64>], bounds: &Bounds, r: Row) -> bool {
    let r = r as usize;
    bounds.iter().zip(x).all(|((lo, hi), col)| lo.is_none_or(|l| col[r] >= l) && hi.is_none_or(|h| col[r] <= h))
}

/// Inside on every parameter but `skip`.
fn inside_but(x: &[Vec<f64>], bounds: &Bounds, r: Row, skip: usize) -> bool {
    let r = r as usize;
    bounds
        .iter()
        .zip(x)
        .enumerate()
        .all(|(j, ((lo, hi), col))| j == skip || (lo.is_none_or(|l| col[r] >= l) && hi.is_none_or(|h| col[r] <= h)))
}

fn count(rows: &[Row], fail: &[bool]) -> (usize, usize) {
    (rows.len(), rows.iter().filter(|&&r| fail[r as usize]).count())
}

/// One candidate cut: the new bound on one side of one parameter, and what
/// it removes.
struct Cut {
    dim: usize,
    upper: bool,
    bound: f64,
    removed: usize,
    removed_fail: usize,
}

/// The cuts of `alpha` of `rows` from both ends of parameter `dim`.
fn cuts(col: &[f64], rows: &[Row], fail: &[bool], dim: usize, alpha: f64, scratch: &mut Vec<f64>) -> [Option<Cut>; 2] {
    let n = rows.len();
    scratch.clear();
    scratch.extend(rows.iter().map(|&r| col[r as usize]));
    let m = ((alpha * n as f64).ceil() as usize).clamp(1, n.saturating_sub(1).max(1));
    let (min, max) = scratch.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    if n < 2 || min == max {
        return [None, None];
    }
    let mut side = |upper: bool| -> Option<Cut> {
        let k = if upper { n - 1 - m } else { m };
        let (_, v, _) = scratch.select_nth_unstable_by(k, f64::total_cmp);
        let mut v = *v;
        // Ties go together: the cut removes values strictly beyond `v`; if
        // that is nothing, the whole end value goes.
        if upper && v == max {
            v = scratch.iter().copied().filter(|&x| x < max).fold(f64::NEG_INFINITY, f64::max);
        } else if !upper && v == min {
            v = scratch.iter().copied().filter(|&x| x > min).fold(f64::INFINITY, f64::min);
        }
        let gone = |x: f64| if upper { x > v } else { x < v };
        let (mut removed, mut removed_fail) = (0, 0);
        for &r in rows {
            if gone(col[r as usize]) {
                removed += 1;
                removed_fail += usize::from(fail[r as usize]);
            }
        }
        (removed > 0).then_some(Cut { dim, upper, bound: v, removed, removed_fail })
    };
    [side(false), side(true)]
}

fn apply(bounds: &mut Bounds, c: &Cut) {
    if c.upper {
        bounds[c.dim].1 = Some(c.bound);
    } else {
        bounds[c.dim].0 = Some(c.bound);
    }
}

/// The rule that picks a box among the candidates (see the module docs):
/// the highest [`box_score`], then the most failures; only boxes of `min_n`
/// to `max_n` runs are candidates.
struct Chooser {
    min_n: usize,
    max_n: usize,
    base: f64,
    total_fail: usize,
    best: Option<((f64, usize), Bounds)>,
}

impl Chooser {
    fn key(&self, fails: usize, n: usize) -> Option<(f64, usize)> {
        if n < self.min_n || n > self.max_n || fails == 0 {
            return None;
        }
        Some((box_score(fails, n, self.total_fail, self.base), fails))
    }

    fn offer(&mut self, fails: usize, n: usize, bounds: impl FnOnce() -> Bounds) {
        let Some(k) = self.key(fails, n) else { return };
        if self.best.as_ref().is_none_or(|(b, _)| k.0 > b.0 || (k.0 == b.0 && k.1 > b.1)) {
            self.best = Some((k, bounds()));
        }
    }
}

/// How good a box of `fails` failures in `n` runs is among runs holding
/// `total_fail` failures at rate `base`: its coverage times the share of the
/// way its density goes from the base rate to purity,
/// `(fails / total_fail) · (d − base) / (1 − base)`. The whole range scores
/// 0, a pure box its coverage; diluting a pure region with passing runs, or
/// cutting failures off it, lowers it.
pub fn box_score(fails: usize, n: usize, total_fail: usize, base: f64) -> f64 {
    let d = fails as f64 / n as f64;
    let excess = if base < 1.0 { (d - base) / (1.0 - base) } else { 0.0 };
    fails as f64 / total_fail as f64 * excess
}

/// The density a box must reach among runs failing at rate `base`, unless
/// it has twice that rate: halfway from the base rate to purity.
pub fn density_threshold(base: f64) -> f64 {
    base + 0.5 * (1.0 - base)
}

/// The box of `active` runs found by peeling, choosing, pasting and dropping
/// the sides that do not change its density; `None` when no box of `min_n`
/// to half of the runs holds a failure.
fn find_box(x: &[Vec<f64>], fail: &[bool], active: &[Row], min_n: usize, alpha: f64) -> Option<Bounds> {
    let k = x.len();
    let (n_all, total_fail) = count(active, fail);
    let base = total_fail as f64 / n_all as f64;
    let max_n = n_all / 2;
    let mut chooser = Chooser { min_n, max_n, base, total_fail, best: None };
    let mut bounds: Bounds = vec![(None, None); k];
    let mut rows = active.to_vec();
    let mut scratch = Vec::with_capacity(rows.len());
    loop {
        let (n, nf) = count(&rows, fail);
        if nf == n {
            break;
        }
        let mut pick: Option<(f64, Cut)> = None;
        for (dim, col) in x.iter().enumerate() {
            for c in cuts(col, &rows, fail, dim, alpha, &mut scratch).into_iter().flatten() {
                let left = n - c.removed;
                if left < min_n {
                    continue;
                }
                let density = (nf - c.removed_fail) as f64 / left as f64;
                let better = match &pick {
                    None => true,
                    Some((d, p)) => density > *d || (density == *d && c.removed < p.removed),
                };
                if better {
                    pick = Some((density, c));
                }
            }
        }
        let Some((_, c)) = pick else { break };
        apply(&mut bounds, &c);
        let col = &x[c.dim];
        rows.retain(|&r| if c.upper { col[r as usize] <= c.bound } else { col[r as usize] >= c.bound });
        let (n, nf) = count(&rows, fail);
        chooser.offer(nf, n, || bounds.clone());
    }
    drop((rows, scratch));
    // The greedy trajectory peels whichever side raises the density most,
    // and with a high base failure rate it can wander off a pure region
    // (every run with a short link fails) into a small corner. One-sided
    // boxes of each parameter alone are candidates too, so such a region
    // is never thrown away.
    for (dim, col) in x.iter().enumerate() {
        one_sided(col, fail, active, &mut chooser, dim, k);
    }
    let (_, chosen) = chooser.best?;
    let pasted = paste(x, fail, active, chosen, alpha, max_n);
    Some(drop_idle_sides(x, fail, active, pasted, max_n))
}

/// Offers `chooser` every box `col ≤ v` and `col ≥ v` over `active`
/// (parameter `dim` of `k`), cut between distinct values.
fn one_sided(col: &[f64], fail: &[bool], active: &[Row], chooser: &mut Chooser, dim: usize, k: usize) {
    let mut order: Vec<Row> = active.to_vec();
    order.sort_by(|&a, &b| col[a as usize].total_cmp(&col[b as usize]));
    let n = order.len();
    let mut prefix = Vec::with_capacity(n + 1);
    prefix.push(0usize);
    for &r in &order {
        prefix.push(prefix.last().copied().unwrap_or(0) + usize::from(fail[r as usize]));
    }
    let side = |s: Side| {
        move || {
            let mut b: Bounds = vec![(None, None); k];
            b[dim] = s;
            b
        }
    };
    for m in 1..n {
        // Cut only between distinct values, so a bound holds whole ties.
        let (here, next) = (col[order[m - 1] as usize], col[order[m] as usize]);
        if here == next {
            continue;
        }
        chooser.offer(prefix[m], m, side((None, Some(here))));
        chooser.offer(prefix[n] - prefix[m], n - m, side((Some(next), None)));
    }
}

/// Removes, one at a time, the side whose removal lowers the density of the
/// box among `active` least, while that lowers it by at most 0.01 and the
/// box stays within `max_n` runs: a side that does not change the density
/// does not describe the region.
fn drop_idle_sides(x: &[Vec<f64>], fail: &[bool], active: &[Row], mut bounds: Bounds, max_n: usize) -> Bounds {
    let density_of = |b: &Bounds| {
        let (n, nf) = active.iter().fold((0usize, 0usize), |(n, nf), &r| {
            if inside(x, b, r) { (n + 1, nf + usize::from(fail[r as usize])) } else { (n, nf) }
        });
        (n, if n == 0 { 0.0 } else { nf as f64 / n as f64 })
    };
    loop {
        let (_, d) = density_of(&bounds);
        let mut pick: Option<(f64, Bounds)> = None;
        for j in 0..bounds.len() {
            for upper in [false, true] {
                let mut b = bounds.clone();
                let side = if upper { &mut b[j].1 } else { &mut b[j].0 };
                if side.take().is_none() {
                    continue;
                }
                let (n2, d2) = density_of(&b);
                if n2 <= max_n && d2 >= d - 0.01 && pick.as_ref().is_none_or(|(p, _)| d2 > *p) {
                    pick = Some((d2, b));
                }
            }
        }
        match pick {
            Some((_, b)) => bounds = b,
            None => return bounds,
        }
    }
}

/// Widens `bounds` while that does not lower the density of the box among
/// `active` and the box holds at most `max_n` runs.
fn paste(x: &[Vec<f64>], fail: &[bool], active: &[Row], mut bounds: Bounds, alpha: f64, max_n: usize) -> Bounds {
    loop {
        let rows: Vec<Row> = active.iter().copied().filter(|&r| inside(x, &bounds, r)).collect();
        let (n, nf) = count(&rows, fail);
        let density = nf as f64 / n as f64;
        let step = ((alpha * n as f64).ceil() as usize).max(1);
        let mut pick: Option<(f64, usize, bool, Option<f64>, usize)> = None;
        for (dim, col) in x.iter().enumerate() {
            for upper in [false, true] {
                let bound = if upper { bounds[dim].1 } else { bounds[dim].0 };
                let Some(b) = bound else { continue };
                // Runs just beyond this side, nearest first.
                let mut beyond: Vec<Row> = active
                    .iter()
                    .copied()
                    .filter(|&r| {
                        let v = col[r as usize];
                        inside_but(x, &bounds, r, dim) && if upper { v > b } else { v < b }
                    })
                    .collect();
                if beyond.is_empty() {
                    continue;
                }
                beyond.sort_by(|&p, &q| {
                    let o = col[p as usize].total_cmp(&col[q as usize]);
                    if upper { o } else { o.reverse() }
                });
                let edge = col[beyond[step.min(beyond.len()) - 1] as usize];
                let added: Vec<Row> = beyond
                    .iter()
                    .copied()
                    .filter(|&r| if upper { col[r as usize] <= edge } else { col[r as usize] >= edge })
                    .collect();
                let (an, af) = count(&added, fail);
                if n + an > max_n {
                    continue;
                }
                let d = (nf + af) as f64 / (n + an) as f64;
                let new = if added.len() == beyond.len() { None } else { Some(edge) };
                // Strictly denser, or as dense and larger (a pure box grows
                // while what it adds all fails).
                if d >= density && pick.as_ref().is_none_or(|p| d > p.0 || (d == p.0 && an > p.4)) {
                    pick = Some((d, dim, upper, new, an));
                }
            }
        }
        let Some((_, dim, upper, new, _)) = pick else { return bounds };
        if upper {
            bounds[dim].1 = new;
        } else {
            bounds[dim].0 = new;
        }
    }
}

/// Fewest failing runs a box must hold: a box of a handful of failures is a
/// fragment of noise, not a region.
pub const MIN_BOX_FAILURES: usize = 10;

/// Up to `opts.max_boxes` boxes that hold most of the failing runs.
/// `x[j][r]` is parameter `j` of run `r`; `fail[r]` whether run `r` failed.
/// No failures: no boxes.
pub fn prim(x: &[Vec<f64>], fail: &[bool], opts: PrimOptions) -> Vec<FailureBox> {
    let n_all = fail.len();
    let all_fail = fail.iter().filter(|f| **f).count();
    if all_fail == 0 {
        return Vec::new();
    }
    let min_n = ((opts.min_support * n_all as f64).ceil() as usize).max(1);
    let n_rows = Row::try_from(n_all).expect("at most 2³² runs per search");
    let mut active: Vec<Row> = (0..n_rows).collect();
    let mut boxes: Vec<FailureBox> = Vec::new();
    // No region: the whole range, with every failure, alone.
    let whole = |n: usize, nf: usize| FailureBox {
        bounds: vec![(None, None); x.len()],
        coverage: nf as f64 / all_fail as f64,
        density: nf as f64 / n as f64,
        lift: 1.0,
        quasi_p: vec![None; x.len()],
        runs: n,
        failures: nf,
    };
    while boxes.len() < opts.max_boxes {
        let (n, nf) = count(&active, fail);
        if nf == 0 || n < min_n {
            break;
        }
        let base = nf as f64 / n as f64;
        let found = find_box(x, fail, &active, min_n, opts.alpha);
        let Some(mut bounds) = found else {
            if boxes.is_empty() {
                boxes.push(whole(n, nf));
            }
            break;
        };
        // A side that excludes none of the searched runs is no restriction.
        for (j, (lo, hi)) in bounds.iter_mut().enumerate() {
            let (min, max) = active
                .iter()
                .map(|&r| x[j][r as usize])
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
            if lo.is_some_and(|l| l <= min) {
                *lo = None;
            }
            if hi.is_some_and(|h| h >= max) {
                *hi = None;
            }
        }
        let (inside_rows, rest): (Vec<Row>, Vec<Row>) = active.iter().copied().partition(|&r| inside(x, &bounds, r));
        let (bn, bf) = count(&inside_rows, fail);
        let density = bf as f64 / bn.max(1) as f64;
        // A region worth reading: enough failures, clearly denser than the
        // runs it was searched among (halfway to purity, or twice the base
        // rate), and not by chance (Wilson's lower end above the base).
        let clear = density >= density_threshold(base) || density >= 2.0 * base;
        let real = bf >= MIN_BOX_FAILURES && clear && wilson(bf as u64, bn as u64, 0.95).0 > base;
        let restricted = bounds.iter().any(|(lo, hi)| lo.is_some() || hi.is_some());
        if !real || !restricted || (!boxes.is_empty() && (bf as f64 / all_fail as f64) < 0.05) {
            if boxes.is_empty() {
                boxes.push(whole(n, nf));
            }
            break;
        }
        let quasi_p = (0..x.len())
            .map(|j| {
                let (lo, hi) = bounds[j];
                (lo.is_some() || hi.is_some()).then(|| {
                    let (nj, fj) = active
                        .iter()
                        .filter(|&&r| inside_but(x, &bounds, r, j))
                        .fold((0u64, 0u64), |(n, f), &r| (n + 1, f + u64::from(fail[r as usize])));
                    binomial_upper_tail(bf as u64, bn as u64, fj as f64 / nj as f64)
                })
            })
            .collect();
        boxes.push(FailureBox {
            bounds,
            coverage: bf as f64 / all_fail as f64,
            density,
            lift: density / base,
            quasi_p,
            runs: bn,
            failures: bf,
        });
        active = rest;
    }
    boxes
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::study::sampling::stream;
    use rand::Rng;

    /// 5000 runs on a grid of step 0.02 in three parameters; failures where
    /// x0 < 0.5 and x1 ≥ 0.5, with 2 % of the labels flipped.
    fn planted() -> (Vec<Vec<f64>>, Vec<bool>) {
        let mut rng = stream(42, 0);
        let n = 5000;
        let x: Vec<Vec<f64>> =
            (0..3).map(|_| (0..n).map(|_| rng.random_range(0..50) as f64 * 0.02).collect()).collect();
        let fail = (0..n)
            .map(|r| {
                let f = x[0][r] < 0.5 && x[1][r] >= 0.5;
                if rng.random_range(0.0..1.0) < 0.02 { !f } else { f }
            })
            .collect();
        (x, fail)
    }

    #[test]
    fn a_handful_of_failures_is_no_region() {
        // Eight failures, all in one corner: too few for a box of their own.
        let mut rng = stream(3, 2);
        let x: Vec<Vec<f64>> = (0..2).map(|_| (0..1000).map(|_| rng.random_range(0.0..1.0)).collect()).collect();
        let mut fail = vec![false; 1000];
        let mut corner: Vec<usize> = (0..1000).filter(|&r| x[0][r] > 0.9 && x[1][r] > 0.9).collect();
        corner.truncate(8);
        for r in &corner {
            fail[*r] = true;
        }
        let boxes = prim(&x, &fail, PrimOptions::default());
        assert_eq!(boxes.len(), 1);
        assert!(!boxes[0].is_restricted() && boxes[0].failures == 8, "{:?}", boxes[0]);
    }

    #[test]
    fn a_pure_region_survives_a_high_base_failure_rate() {
        // As uncertainty.toml's seed gains: every run with x0 < 0.43 fails
        // (a link too short to touch), and elsewhere 37 % fail, more with a
        // high x1 and a high x2, so the greedy peel is drawn off x0.
        let mut rng = stream(7, 1);
        let n = 8000;
        let x: Vec<Vec<f64>> = (0..4).map(|_| (0..n).map(|_| rng.random_range(0.0..1.0)).collect()).collect();
        let fail: Vec<bool> = (0..n)
            .map(|r| x[0][r] < 0.43 || rng.random_range(0.0..1.0) < 0.07 + 0.3 * x[1][r] + 0.3 * x[2][r])
            .collect();
        let boxes = prim(&x, &fail, PrimOptions::default());
        let b = &boxes[0];
        assert!(b.density >= 0.95, "density {}", b.density);
        assert!(b.bounds[0].0.is_none() && b.bounds[0].1.is_some_and(|h| (h - 0.43).abs() < 0.03), "{:?}", b.bounds);
        assert!(b.coverage > 0.5, "coverage {}", b.coverage);
    }

    #[test]
    fn with_most_runs_failing_the_first_box_is_the_pure_region_not_the_whole_range() {
        // As a short-link study under the seed gains: 74 % fail; every run
        // with x0 < 0.2 fails (a link too short to touch), elsewhere 67.5 %,
        // more with a high x1. F1 chose the whole range here.
        let mut rng = stream(11, 4);
        let n = 2000;
        let x: Vec<Vec<f64>> = (0..3).map(|_| (0..n).map(|_| rng.random_range(0.0..1.0)).collect()).collect();
        let fail: Vec<bool> =
            (0..n).map(|r| x[0][r] < 0.2 || rng.random_range(0.0..1.0) < 0.475 + 0.4 * x[1][r]).collect();
        let base = fail.iter().filter(|f| **f).count() as f64 / n as f64;
        assert!((0.70..0.78).contains(&base), "base {base}");
        let b = &prim(&x, &fail, PrimOptions::default())[0];
        assert_eq!(b.density, 1.0, "{b:?}");
        assert!(b.bounds[0].0.is_none() && b.bounds[0].1.is_some_and(|h| (h - 0.2).abs() < 0.01), "{b:?}");
        assert_eq!((b.bounds[1], b.bounds[2]), ((None, None), (None, None)), "{b:?}");
        assert!((b.lift - 1.0 / base).abs() < 1e-12, "{b:?}");
        // Without its one side the box is the whole range: P(X ≥ n | n, b) = bⁿ.
        let p = b.quasi_p[0].expect("x0 restricted");
        assert!((p.ln() - b.runs as f64 * base.ln()).abs() < 1e-6, "{p} vs {base}^{}", b.runs);
        assert_eq!(&b.quasi_p[1..], &[None, None]);
    }

    #[test]
    fn a_planted_box_is_recovered_within_one_grid_step() {
        let (x, fail) = planted();
        let boxes = prim(&x, &fail, PrimOptions::default());
        let b = &boxes[0];
        assert!(b.coverage >= 0.9 && b.density >= 0.9, "{b:?}");
        assert_eq!(b.bounds[0].0, None, "{b:?}");
        assert_eq!(b.bounds[1].1, None, "{b:?}");
        assert_eq!(b.bounds[2], (None, None), "{b:?}");
        // Largest value inside is 0.48, smallest 0.5 (one step = 0.02).
        let hi0 = b.bounds[0].1.expect("x0 is bounded above");
        let lo1 = b.bounds[1].0.expect("x1 is bounded below");
        assert!((hi0 - 0.48).abs() <= 0.02 + 1e-9 && (lo1 - 0.5).abs() <= 0.02 + 1e-9, "{b:?}");
        // The scattered flipped labels make no further box.
        assert_eq!(boxes.len(), 1, "{boxes:?}");
        assert_eq!(b.failures, (0..fail.len()).filter(|&r| fail[r] && inside(&x, &b.bounds, r as Row)).count());
    }

    #[test]
    fn two_planted_boxes_are_found_by_covering() {
        let (x, _) = planted();
        let fail: Vec<bool> =
            (0..x[0].len()).map(|r| (x[0][r] < 0.3 && x[1][r] < 0.3) || (x[2][r] >= 0.7 && x[0][r] >= 0.6)).collect();
        let boxes = prim(&x, &fail, PrimOptions::default());
        assert_eq!(boxes.len(), 2, "{boxes:?}");
        let total: f64 = boxes.iter().map(|b| b.coverage).sum();
        assert!(total > 0.95 && boxes.iter().all(|b| b.density > 0.95), "{boxes:?}");
    }

    #[test]
    fn no_failures_give_no_boxes_and_all_failing_one_unrestricted() {
        let (x, _) = planted();
        assert!(prim(&x, &vec![false; x[0].len()], PrimOptions::default()).is_empty());
        let all = prim(&x, &vec![true; x[0].len()], PrimOptions::default());
        assert_eq!(all.len(), 1);
        assert!(!all[0].is_restricted());
        assert_eq!((all[0].coverage, all[0].density, all[0].runs), (1.0, 1.0, x[0].len()));
    }

    #[test]
    fn a_box_keeps_the_minimum_support() {
        // A single failing run cannot make a box smaller than 5 % of the runs.
        let (x, _) = planted();
        let mut fail = vec![false; x[0].len()];
        fail[17] = true;
        let b = &prim(&x, &fail, PrimOptions::default())[0];
        assert!(b.runs >= 250 && b.failures == 1, "{b:?}");
    }
}
