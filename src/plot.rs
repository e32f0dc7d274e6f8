//! Pictures of a validation (plotters), as PNG and SVG, with an embedded font so that no system
//! font is needed: the histogram of signed distances to the estimated boundary per class with
//! the confusion matrix (the paper's figures 3-8 and 11-16), and for 2D databases the estimated
//! success regions over the coloured perturbations (figures 2 and 10).

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::db::Database;
use crate::predict::Predictor;
use crate::validate::{Validation, CLASSES};

/// Why a picture could not be drawn.
#[derive(Debug, thiserror::Error)]
#[error("drawing {path}: {detail}")]
pub struct PlotError {
    /// The picture.
    pub path: PathBuf,
    /// What went wrong.
    pub detail: String,
}

static FONT: Once = Once::new();

/// Registers the embedded font (Ubuntu Light, from `epaint_default_fonts`) under the family
/// name plotters uses by default (public so that other pictures, e.g. the bench harness's, use it).
pub fn register_font() {
    FONT.call_once(|| {
        // The bytes are a valid TrueType font shipped by the crate; failure would be a build bug.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            epaint_default_fonts::UBUNTU_LIGHT,
        );
    });
}

const CLASS_COLOURS: [RGBColor; 4] = [
    RGBColor(46, 139, 87),  // true positive: green
    RGBColor(220, 20, 60),  // false positive: red
    RGBColor(70, 130, 180), // true negative: blue
    RGBColor(255, 165, 0),  // false negative: orange
];

/// The histogram with the confusion matrix, `stem.png` and `stem.svg`.
pub fn histogram(stem: &Path, v: &Validation, title: &str) -> Result<Vec<PathBuf>, PlotError> {
    struct Draw<'a>(&'a Validation, &'a str);
    impl Draw<'_> {
        fn run<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
            let (v, title) = (self.0, self.1);
            let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
            root.fill(&WHITE).map_err(e)?;
            let h = &v.histogram;
            let lo = h.edges[0];
            let hi = *h.edges.last().unwrap_or(&1.0);
            let top = h
                .counts
                .iter()
                .flat_map(|c| c.iter().copied())
                .max()
                .unwrap_or(1)
                .max(1);
            let (chart_area, table_area) = root.split_horizontally(620);
            let mut chart = ChartBuilder::on(&chart_area)
                .caption(title, ("sans-serif", 22))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(50)
                .build_cartesian_2d(lo..hi, 0usize..(top + top / 10 + 1))
                .map_err(e)?;
            chart
                .configure_mesh()
                .x_desc("signed distance to the estimated boundary (lattice units; < 0 inside)")
                .y_desc("perturbations")
                .label_style(("sans-serif", 14))
                .draw()
                .map_err(e)?;
            let bins = h.edges.len() - 1;
            for (class, counts) in h.counts.iter().enumerate() {
                let colour = CLASS_COLOURS[class];
                // Four bars side by side within each bin.
                chart
                    .draw_series((0..bins).filter(|&b| counts[b] > 0).map(|b| {
                        let w = (h.edges[b + 1] - h.edges[b]) / 4.0;
                        let x0 = h.edges[b] + class as f64 * w;
                        Rectangle::new([(x0, 0), (x0 + w, counts[b])], colour.filled())
                    }))
                    .map_err(e)?
                    .label(CLASSES[class])
                    .legend(move |(x, y)| {
                        Rectangle::new([(x, y - 5), (x + 10, y + 5)], colour.filled())
                    });
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 14))
                .draw()
                .map_err(e)?;
            // The confusion matrices as text.
            let c = &v.conservative;
            let b = &v.cautious;
            let lines = [
                format!("{} perturbations", c.total()),
                format!("{} directions", v.directions),
                String::new(),
                "conservative verdict".to_string(),
                format!("TP {:.2} %", 100.0 * c.share(c.true_positive)),
                format!("FP {:.2} %", 100.0 * c.share(c.false_positive)),
                format!("TN {:.2} %", 100.0 * c.share(c.true_negative)),
                format!("FN {:.2} %", 100.0 * c.share(c.false_negative)),
                format!("correct {:.2} %", 100.0 * c.accuracy()),
                format!("FP among failures {:.2} %", 100.0 * c.false_positive_rate()),
                String::new(),
                "cautious verdict (default)".to_string(),
                format!("correct {:.2} %", 100.0 * b.accuracy()),
                format!("FP among failures {:.2} %", 100.0 * b.false_positive_rate()),
                format!("beyond D {}", v.beyond),
            ];
            for (n, line) in lines.iter().enumerate() {
                table_area
                    .draw(&Text::new(
                        line.as_str(),
                        (10, 50 + 24 * n as i32),
                        ("sans-serif", 16).into_font(),
                    ))
                    .map_err(e)?;
            }
            Ok(())
        }
    }
    let d = Draw(v, title);
    both_dyn(stem, (900, 500), |a| d.run(a), |a| d.run(a))
}

/// `both` for two closures (one per backend type).
fn both_dyn(
    stem: &Path,
    size: (u32, u32),
    png_draw: impl Fn(&DrawingArea<BitMapBackend<'_>, Shift>) -> Result<(), String>,
    svg_draw: impl Fn(&DrawingArea<SVGBackend<'_>, Shift>) -> Result<(), String>,
) -> Result<Vec<PathBuf>, PlotError> {
    register_font();
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    let err = |path: &Path, detail: String| PlotError {
        path: path.to_path_buf(),
        detail,
    };
    {
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        png_draw(&root).map_err(|e| err(&png, e))?;
        root.present().map_err(|e| err(&png, e.to_string()))?;
    }
    {
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        svg_draw(&root).map_err(|e| err(&svg, e))?;
        root.present().map_err(|e| err(&svg, e.to_string()))?;
    }
    Ok(vec![png, svg])
}

/// The conservative boundary `r*(u)` of a 2D database around the circle, as physical points.
fn boundary_polygon(db: &Database, samples: usize) -> Vec<(f64, f64)> {
    let predictor = Predictor::new(db);
    let scales = db.scales();
    (0..=samples)
        .filter_map(|i| {
            let a = std::f64::consts::TAU * i as f64 / samples as f64;
            let u = [a.cos() * scales[0], a.sin() * scales[1]];
            let (p, _) = predictor.predict(&u).ok()?;
            let r = p
                .conservative_boundary_radius_lattice_units
                .min(db.max_radius());
            Some((r * a.cos() * scales[0], r * a.sin() * scales[1]))
        })
        .collect()
}

/// A region's outline (physical points), its colour and its number of directions.
type Outline = (Vec<(f64, f64)>, RGBColor, usize);

/// For a 2D database: the estimated (conservative) success regions of `db` (black) and of
/// `overlay` (green) over the perturbations coloured by their simulated verdict.
pub fn regions(
    stem: &Path,
    v: &Validation,
    db: &Database,
    overlay: Option<&Database>,
    title: &str,
) -> Result<Vec<PathBuf>, PlotError> {
    let mut polygons = vec![(boundary_polygon(db, 1440), BLACK, v.directions)];
    if let Some(o) = overlay {
        polygons.push((
            boundary_polygon(o, 1440),
            RGBColor(0, 160, 0),
            o.direction_count(),
        ));
    }
    // Centimetres for metre axes, as the paper plots them.
    let unit = |i: usize| {
        let axis = &db.metadata().error_axes[i];
        match axis.unit {
            crate::subtask::Unit::Metre => (100.0, format!("{} (cm)", axis.name)),
            u => (1.0, format!("{} ({})", axis.name, u.symbol())),
        }
    };
    let ((fx, xl), (fy, yl)) = (unit(0), unit(1));
    let points: Vec<(f64, f64, bool)> = v
        .perturbations
        .iter()
        .map(|p| (p.error[0] * fx, p.error[1] * fy, p.success))
        .collect();
    let extent = points
        .iter()
        .map(|p| p.0.abs().max(p.1.abs()))
        .fold(0.0f64, f64::max)
        .max(1e-9)
        * 1.05;
    struct Draw<'a> {
        points: &'a [(f64, f64, bool)],
        polygons: &'a [Outline],
        scale: (f64, f64),
        labels: (&'a str, &'a str),
        extent: f64,
        title: &'a str,
    }
    impl Draw<'_> {
        fn run<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
            let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
            root.fill(&WHITE).map_err(e)?;
            let r = self.extent;
            let mut chart = ChartBuilder::on(root)
                .caption(self.title, ("sans-serif", 22))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(50)
                .build_cartesian_2d(-r..r, -r..r)
                .map_err(e)?;
            chart
                .configure_mesh()
                .x_desc(self.labels.0)
                .y_desc(self.labels.1)
                .label_style(("sans-serif", 14))
                .draw()
                .map_err(e)?;
            let success = RGBColor(230, 180, 0);
            let failure = RGBColor(40, 90, 200);
            for (ok, colour, label) in [
                (false, failure, "simulated failure"),
                (true, success, "simulated success"),
            ] {
                chart
                    .draw_series(
                        self.points
                            .iter()
                            .filter(|p| p.2 == ok)
                            .map(|p| Circle::new((p.0, p.1), 2, colour.filled())),
                    )
                    .map_err(e)?
                    .label(label)
                    .legend(move |(x, y)| Circle::new((x + 5, y), 4, colour.filled()));
            }
            for (polygon, colour, directions) in self.polygons {
                let colour = *colour;
                chart
                    .draw_series(LineSeries::new(
                        polygon
                            .iter()
                            .map(|(x, y)| (x * self.scale.0, y * self.scale.1)),
                        colour.stroke_width(2),
                    ))
                    .map_err(e)?
                    .label(format!("estimated region, {directions} directions"))
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 15, y)], colour.stroke_width(2))
                    });
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 14))
                .draw()
                .map_err(e)?;
            Ok(())
        }
    }
    let d = Draw {
        points: &points,
        polygons: &polygons,
        scale: (fx, fy),
        labels: (&xl, &yl),
        extent,
        title,
    };
    both_dyn(stem, (700, 700), |a| d.run(a), |a| d.run(a))
}

/// One series of [`curves`]: a label and its (x, y) points, with a marker at every point.
pub type Series = (String, Vec<(f64, f64)>);

/// Line charts of `series` against a shared x axis, `stem.png` and `stem.svg`: e.g. the false
/// negatives of refinement rounds against the simulations spent, beside fixed lattices.
pub fn curves(
    stem: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<Vec<PathBuf>, PlotError> {
    let points = || series.iter().flat_map(|s| s.1.iter().copied());
    let x_max = points().map(|p| p.0).fold(0.0, f64::max).max(1.0) * 1.05;
    let y_max = points().map(|p| p.1).fold(0.0, f64::max).max(1e-9) * 1.1;
    fn run<DB: DrawingBackend>(
        root: &DrawingArea<DB, Shift>,
        title: &str,
        labels: (&str, &str),
        range: (f64, f64),
        legend: SeriesLabelPosition,
        series: &[Series],
    ) -> Result<(), String> {
        let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
        root.fill(&WHITE).map_err(e)?;
        let mut chart = ChartBuilder::on(root)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..range.0, 0.0..range.1)
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc(labels.0)
            .y_desc(labels.1)
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(e)?;
        // Distinct colours for up to eight series before any repeats.
        let colours = [
            RGBColor(220, 20, 60),
            RGBColor(70, 130, 180),
            RGBColor(46, 139, 87),
            RGBColor(255, 140, 0),
            BLACK,
            RGBColor(128, 0, 128),
            RGBColor(139, 69, 19),
            RGBColor(128, 128, 128),
        ];
        for (i, (label, pts)) in series.iter().enumerate() {
            let c = colours[i % colours.len()];
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(2)))
                .map_err(e)?
                .label(label.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2))
                });
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled())))
                .map_err(e)?;
        }
        chart
            .configure_series_labels()
            .position(legend)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(e)?;
        Ok(())
    }
    // The legend goes in the right-hand corner the curves leave free: upper right unless the
    // points on the right-hand side of the chart lie mostly in its upper half.
    let right: Vec<f64> = points()
        .filter(|p| p.0 >= 0.6 * x_max)
        .map(|p| p.1)
        .collect();
    let upper = right.iter().filter(|&&y| y > 0.5 * y_max).count();
    let legend = if 2 * upper > right.len() {
        SeriesLabelPosition::LowerRight
    } else {
        SeriesLabelPosition::UpperRight
    };
    let range = (x_max, y_max);
    both_dyn(
        stem,
        (800, 480),
        |a| run(a, title, (x_label, y_label), range, legend.clone(), series),
        |a| run(a, title, (x_label, y_label), range, legend.clone(), series),
    )
}
