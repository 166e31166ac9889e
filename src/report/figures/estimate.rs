//! A rare-failure estimate's samples: level 0 and the last level's on the
//! two factors that separate failures most, and the levels' thresholds.

use super::*;

/// The samples of one gain set's estimate for the figure.
pub struct EstimateView<'a> {
    /// The gain set.
    pub gain: &'a str,
    /// The x factor's name and each shown sample's value.
    pub x: (String, Vec<f64>),
    /// The y factor's name (or `margin`) and each shown sample's value.
    pub y: (String, Vec<f64>),
    /// Per shown sample: 0 level 0, 1 the last level's states, 2 failing.
    pub kind: Vec<u8>,
    /// Per level: its index and the probability of reaching its threshold.
    pub levels: Vec<(u32, f64)>,
}

/// Left: the samples; right: `log10 P(margin ≥ threshold)` against level.
pub fn estimate_samples<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, v: &EstimateView) -> Drawn {
    root.fill(&WHITE).map_err(e)?;
    let area = root.titled(&format!("gain set {}: where the failures are", v.gain), (FONT, 24)).map_err(e)?;
    let (left, right) = area.split_horizontally((62).percent_width());
    let (xlo, xhi) = span(v.x.1.iter().copied(), None);
    let (ylo, yhi) = span(v.y.1.iter().copied(), None);
    let mut chart = frame(
        &left,
        "level 0 (grey), the last level (blue), failing runs (red)",
        false,
        true,
        axis(xlo, xhi, &v.x.0),
        axis(ylo, yhi, &v.y.0),
    )?;
    let colours = [RGBColor(170, 170, 170).mix(0.5), RGBColor(40, 90, 200).mix(0.7), RED.mix(0.9)];
    for k in 0..3u8 {
        let pts = (0..v.kind.len()).filter(|&i| v.kind[i] == k).map(|i| (v.x.1[i], v.y.1[i]));
        let c = colours[k as usize];
        chart.draw_series(pts.map(|p| Circle::new(p, if k == 2 { 4 } else { 2 }, c.filled()))).map_err(e)?;
    }
    let lp: Vec<(f64, f64)> = v.levels.iter().map(|&(l, p)| (f64::from(l), p.max(1e-300).log10())).collect();
    let (llo, lhi) = span(lp.iter().map(|p| p.1), Some(0.0));
    let top = v.levels.last().map_or(1.0, |l| f64::from(l.0).max(1.0));
    let mut c2 = frame(
        &right,
        "probability of each level's region",
        false,
        true,
        axis(-0.2, top + 0.2, "level"),
        axis(llo, lhi, "log10 P(margin ≥ threshold)"),
    )?;
    c2.draw_series(LineSeries::new(lp.iter().copied(), BLUE.stroke_width(2))).map_err(e)?;
    c2.draw_series(lp.iter().map(|&p| Circle::new(p, 5, BLUE.filled()))).map_err(e)?;
    Ok(())
}
