//! A gain set's PRIM failure boxes over a scatter of the two parameters
//! they restrict most.

use super::*;

/// One box as drawn: its number and its sides on the two axes, `(lo, hi)`,
/// already widened by the jitter on a discrete axis; `None` where the box
/// leaves a side open.
pub struct DrawnBox {
    /// The box's number (1 first).
    pub number: u64,
    /// Its sides on x then y.
    pub sides: [(Option<f64>, Option<f64>); 2],
}

/// A gain set's failure boxes over a scatter of two of the parameters they
/// restrict: what [`failure_box`] draws.
pub struct BoxView {
    /// The figure's title.
    pub title: String,
    /// Axis labels (parameter and unit), x then y.
    pub labels: [String; 2],
    /// Per run shown: its x and y (discrete parameters already jittered),
    /// whether it fails and whether it lies inside a box on every
    /// parameter that box restricts.
    pub points: Vec<(f64, f64, bool, bool)>,
    /// The boxes, drawn over the runs on the same axes.
    pub boxes: Vec<DrawnBox>,
    /// The axis ranges `(lo, hi)` (the varied ranges, with the jitter).
    pub ranges: [(f64, f64); 2],
    /// Per axis, the values of a discrete parameter (ticks only there).
    pub discrete: [Option<Vec<f64>>; 2],
    /// Lines under the legend: what each box restricts on the other axes.
    pub notes: Vec<String>,
}

/// A scatter of one gain set's runs in the two parameters its failure boxes
/// restrict most (failing runs red, darker inside a box on every parameter
/// it restricts; passing runs grey) with each box drawn over them and
/// numbered, and the legend beside the chart.
pub fn failure_box<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, v: &BoxView) -> Drawn {
    root.fill(&WHITE).map_err(e)?;
    let pad = |(lo, hi): (f64, f64)| {
        let p = 0.03 * (hi - lo).max(1e-12);
        (lo - p, hi + p)
    };
    let ((x0, x1), (y0, y1)) = (pad(v.ranges[0]), pad(v.ranges[1]));
    let area = root.titled(&v.title, (FONT, 22)).map_err(e)?;
    let (w, _) = area.dim_in_pixel();
    let (plot, side) = area.split_horizontally(w.saturating_sub(330));
    let mut c = ChartBuilder::on(&plot)
        .margin(14)
        .x_label_area_size(48)
        .y_label_area_size(78)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(e)?;
    let (fx, fy) = (ticker(x0, x1), ticker(y0, y1));
    // A discrete axis gets a tick at each of its values and nowhere else.
    let tick = |d: &Option<Vec<f64>>, f: &dyn Fn(&f64) -> String, x: &f64| match d {
        Some(vals) => {
            let step = vals.windows(2).map(|w| (w[1] - w[0]).abs()).fold(f64::INFINITY, f64::min);
            vals.iter()
                .find(|u| (*u - x).abs() < 1e-6 * step.min(1e300).max(u.abs()))
                .map_or_else(String::new, |u| if u.fract() == 0.0 { format!("{u:.0}") } else { format!("{u}") })
        }
        None => f(x),
    };
    let nx = v.discrete[0].as_ref().map_or(6, |d| d.len() + 1);
    let ny = v.discrete[1].as_ref().map_or(6, |d| d.len() + 1);
    c.configure_mesh()
        .disable_mesh()
        .x_desc(v.labels[0].as_str())
        .y_desc(v.labels[1].as_str())
        .x_labels(nx)
        .y_labels(ny)
        .x_label_formatter(&|x| tick(&v.discrete[0], &fx, x))
        .y_label_formatter(&|y| tick(&v.discrete[1], &fy, y))
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .draw()
        .map_err(e)?;
    let grey = RGBColor(150, 150, 150).mix(0.45);
    let pale = RGBColor(240, 130, 130).mix(0.8);
    let red = RGBColor(190, 0, 0);
    // Passing runs first, so no failure hides under them.
    c.draw_series(v.points.iter().filter(|p| !p.2).map(|p| Circle::new((p.0, p.1), 2, grey.filled()))).map_err(e)?;
    c.draw_series(v.points.iter().filter(|p| p.2 && !p.3).map(|p| Circle::new((p.0, p.1), 3, pale.filled())))
        .map_err(e)?;
    c.draw_series(v.points.iter().filter(|p| p.2 && p.3).map(|p| Circle::new((p.0, p.1), 3, red.filled())))
        .map_err(e)?;
    let at = |s: Option<f64>, open: f64| s.unwrap_or(open);
    let dashes = [None, Some(10u32), Some(4u32)];
    for (k, b) in v.boxes.iter().enumerate() {
        let (bx0, bx1) = (at(b.sides[0].0, x0), at(b.sides[0].1, x1));
        let (by0, by1) = (at(b.sides[1].0, y0), at(b.sides[1].1, y1));
        let corners = [(bx0, by0), (bx1, by0), (bx1, by1), (bx0, by1), (bx0, by0)];
        match dashes[k % dashes.len()] {
            None => {
                c.draw_series(std::iter::once(PathElement::new(corners.to_vec(), BLACK.stroke_width(3)))).map_err(e)?;
            }
            Some(d) => {
                c.draw_series(corners.windows(2).map(|w| {
                    plotters::element::DashedPathElement::new(w.iter().copied(), d, d, BLACK.stroke_width(3))
                }))
                .map_err(e)?;
            }
        }
        // The number inside the box's upper-left corner.
        let (px, py) = c.backend_coord(&(bx0, by1));
        plot.draw(&Text::new(format!("{}", b.number), (px + 6, py + 4), (FONT, 20).into_font().style(FontStyle::Bold)))
            .map_err(e)?;
    }
    // The legend, beside the chart so it hides no run.
    let font = (FONT, 15).into_font();
    let entries: [(&str, ShapeStyle); 3] =
        [("passes", grey.filled()), ("fails, outside the boxes", pale.filled()), ("fails, inside a box", red.filled())];
    let mut y = 40;
    for (text, style) in entries {
        side.draw(&Circle::new((16, y), 5, style)).map_err(e)?;
        side.draw(&Text::new(text, (30, y - 9), font.clone())).map_err(e)?;
        y += 26;
    }
    side.draw(&PathElement::new(vec![(6, y), (26, y)], BLACK.stroke_width(3))).map_err(e)?;
    side.draw(&Text::new("a box, numbered (an open", (30, y - 9), font.clone())).map_err(e)?;
    side.draw(&Text::new("side runs to the axis edge)", (30, y + 9), font.clone())).map_err(e)?;
    y += 50;
    for line in &v.notes {
        side.draw(&Text::new(line.as_str(), (6, y), font.clone())).map_err(e)?;
        y += 22;
    }
    Ok(())
}
