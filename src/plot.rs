//! Pictures of a validation (plotters), as PNG and SVG, with an embedded font so that no system
//! font is needed: the histogram of signed distances to the estimated boundary per class with
//! the confusion matrix (the paper's figures 3-8 and 11-16), and for 2D databases the estimated
//! success regions over the coloured perturbations (figures 2 and 10).

use std::fmt::Display;
use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::ranged1d::{Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::{CoordTranslate, Shift};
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

/// A picture drawn the same way on any backend, so that one description gives both the PNG and
/// the SVG (public so that other pictures, e.g. the bench harness's, are saved the same way).
pub trait Picture {
    /// Draws the whole picture on `root`; the error is plotters' message.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String>;
}

/// Draws `picture` at `size` pixels to `stem.png` and `stem.svg`, with the embedded font.
pub fn save(
    stem: &Path,
    size: (u32, u32),
    picture: &impl Picture,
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
        picture.draw(&root).map_err(|e| err(&png, e))?;
        root.present().map_err(|e| err(&png, e.to_string()))?;
    }
    {
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        picture.draw(&root).map_err(|e| err(&svg, e))?;
        root.present().map_err(|e| err(&svg, e.to_string()))?;
    }
    Ok(vec![png, svg])
}

/// A plotters error as the message [`Picture::draw`] returns.
fn message(e: impl Display) -> String {
    e.to_string()
}

/// The axes of a chart: both descriptions, the tick labels at 14 points.
fn draw_mesh<DB, X, Y, XT, YT>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<X, Y>>,
    x_desc: &str,
    y_desc: &str,
) -> Result<(), String>
where
    DB: DrawingBackend,
    X: Ranged<ValueType = XT> + ValueFormatter<XT>,
    Y: Ranged<ValueType = YT> + ValueFormatter<YT>,
{
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(message)
}

/// The legend of a chart's labelled series at `position`, on a white background of `opacity`.
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
    opacity: f64,
) -> Result<(), String> {
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(opacity))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(message)
}

const CLASS_COLOURS: [RGBColor; 4] = [
    RGBColor(46, 139, 87),  // true positive: green
    RGBColor(220, 20, 60),  // false positive: red
    RGBColor(70, 130, 180), // true negative: blue
    RGBColor(255, 165, 0),  // false negative: orange
];

/// The histogram with the confusion matrix, `stem.png` and `stem.svg`.
pub fn histogram(stem: &Path, v: &Validation, title: &str) -> Result<Vec<PathBuf>, PlotError> {
    save(stem, (900, 500), &HistogramPicture { v, title })
}

/// The histogram of signed distances on the left, the confusion matrices as text on the right.
struct HistogramPicture<'a> {
    v: &'a Validation,
    title: &'a str,
}

impl Picture for HistogramPicture<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(message)?;
        let (chart_area, table_area) = root.split_horizontally(620);
        self.draw_bars(&chart_area)?;
        for (n, line) in confusion_lines(self.v).iter().enumerate() {
            table_area
                .draw(&Text::new(
                    line.as_str(),
                    (10, 50 + 24 * n as i32),
                    ("sans-serif", 16).into_font(),
                ))
                .map_err(message)?;
        }
        Ok(())
    }
}

impl HistogramPicture<'_> {
    /// Four bars side by side within each bin, one per class, with their legend.
    fn draw_bars<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let h = &self.v.histogram;
        let lo = h.edges[0];
        let hi = *h.edges.last().unwrap_or(&1.0);
        let top = h
            .counts
            .iter()
            .flat_map(|c| c.iter().copied())
            .max()
            .unwrap_or(1)
            .max(1);
        let mut chart = ChartBuilder::on(area)
            .caption(self.title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(lo..hi, 0usize..(top + top / 10 + 1))
            .map_err(message)?;
        draw_mesh(
            &mut chart,
            "signed distance to the estimated boundary (lattice units; < 0 inside)",
            "perturbations",
        )?;
        let bins = h.edges.len() - 1;
        for (class, counts) in h.counts.iter().enumerate() {
            let colour = CLASS_COLOURS[class];
            chart
                .draw_series((0..bins).filter(|&b| counts[b] > 0).map(|b| {
                    let w = (h.edges[b + 1] - h.edges[b]) / 4.0;
                    let x0 = h.edges[b] + class as f64 * w;
                    Rectangle::new([(x0, 0), (x0 + w, counts[b])], colour.filled())
                }))
                .map_err(message)?
                .label(CLASSES[class])
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 10, y + 5)], colour.filled())
                });
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperRight, 0.8)
    }
}

/// The confusion matrices as lines of text: the conservative verdict's in full, the cautious
/// (default) verdict's summary.
fn confusion_lines(v: &Validation) -> [String; 15] {
    let c = &v.conservative;
    let b = &v.cautious;
    [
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
    ]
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
    save(
        stem,
        (700, 700),
        &RegionsPicture::new(v, db, overlay, title),
    )
}

/// A chart with both axes in `f64`.
type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// The perturbations and the outlines of the estimated regions, in the units of the axes.
struct RegionsPicture<'a> {
    /// Each perturbation's error on the axes and its simulated verdict.
    points: Vec<(f64, f64, bool)>,
    polygons: Vec<Outline>,
    /// From physical units to the units of the axes.
    scale: (f64, f64),
    labels: (String, String),
    /// Half the width of the square shown.
    extent: f64,
    title: &'a str,
}

impl<'a> RegionsPicture<'a> {
    fn new(
        v: &Validation,
        db: &Database,
        overlay: Option<&Database>,
        title: &'a str,
    ) -> RegionsPicture<'a> {
        let mut polygons = vec![(boundary_polygon(db, 1440), BLACK, v.directions)];
        if let Some(o) = overlay {
            polygons.push((
                boundary_polygon(o, 1440),
                RGBColor(0, 160, 0),
                o.direction_count(),
            ));
        }
        let ((fx, xl), (fy, yl)) = (axis_unit(db, 0), axis_unit(db, 1));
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
        RegionsPicture {
            points,
            polygons,
            scale: (fx, fy),
            labels: (xl, yl),
            extent,
            title,
        }
    }

    /// The perturbations as dots, failures first, coloured by their simulated verdict.
    fn draw_points<DB: DrawingBackend>(&self, chart: &mut Chart<'_, DB>) -> Result<(), String> {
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
                .map_err(message)?
                .label(label)
                .legend(move |(x, y)| Circle::new((x + 5, y), 4, colour.filled()));
        }
        Ok(())
    }

    /// Each estimated region's outline, labelled with its number of directions.
    fn draw_outlines<DB: DrawingBackend>(&self, chart: &mut Chart<'_, DB>) -> Result<(), String> {
        for (polygon, colour, directions) in &self.polygons {
            let colour = *colour;
            chart
                .draw_series(LineSeries::new(
                    polygon
                        .iter()
                        .map(|(x, y)| (x * self.scale.0, y * self.scale.1)),
                    colour.stroke_width(2),
                ))
                .map_err(message)?
                .label(format!("estimated region, {directions} directions"))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 15, y)], colour.stroke_width(2))
                });
        }
        Ok(())
    }
}

impl Picture for RegionsPicture<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(message)?;
        let r = self.extent;
        let mut chart = ChartBuilder::on(root)
            .caption(self.title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(-r..r, -r..r)
            .map_err(message)?;
        draw_mesh(&mut chart, &self.labels.0, &self.labels.1)?;
        self.draw_points(&mut chart)?;
        self.draw_outlines(&mut chart)?;
        draw_legend(&mut chart, SeriesLabelPosition::UpperRight, 0.85)
    }
}

/// Axis `i` of `db`'s error space: the factor from its unit to the plotted one, and its label.
/// Metre axes are plotted in centimetres, as the paper plots them.
fn axis_unit(db: &Database, i: usize) -> (f64, String) {
    let axis = &db.metadata().error_axes[i];
    match axis.unit {
        crate::subtask::Unit::Metre => (100.0, format!("{} (cm)", axis.name)),
        u => (1.0, format!("{} ({})", axis.name, u.symbol())),
    }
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
    let picture = CurvesPicture {
        title,
        labels: (x_label, y_label),
        range: (x_max, y_max),
        legend: legend_position(points(), x_max, y_max),
        series,
    };
    save(stem, (800, 480), &picture)
}

/// The legend goes in the right-hand corner the curves leave free: upper right unless the
/// points on the right-hand side of the chart lie mostly in its upper half.
fn legend_position(
    points: impl Iterator<Item = (f64, f64)>,
    x_max: f64,
    y_max: f64,
) -> SeriesLabelPosition {
    let right: Vec<f64> = points.filter(|p| p.0 >= 0.6 * x_max).map(|p| p.1).collect();
    let upper = right.iter().filter(|&&y| y > 0.5 * y_max).count();
    if 2 * upper > right.len() {
        SeriesLabelPosition::LowerRight
    } else {
        SeriesLabelPosition::UpperRight
    }
}

/// Distinct colours for up to eight series before any repeats.
const SERIES_COLOURS: [RGBColor; 8] = [
    RGBColor(220, 20, 60),
    RGBColor(70, 130, 180),
    RGBColor(46, 139, 87),
    RGBColor(255, 140, 0),
    BLACK,
    RGBColor(128, 0, 128),
    RGBColor(139, 69, 19),
    RGBColor(128, 128, 128),
];

/// Line charts from the origin to `range`, a marker at every point.
struct CurvesPicture<'a> {
    title: &'a str,
    labels: (&'a str, &'a str),
    /// The largest x and y shown.
    range: (f64, f64),
    legend: SeriesLabelPosition,
    series: &'a [Series],
}

impl Picture for CurvesPicture<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(message)?;
        let mut chart = ChartBuilder::on(root)
            .caption(self.title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..self.range.0, 0.0..self.range.1)
            .map_err(message)?;
        draw_mesh(&mut chart, self.labels.0, self.labels.1)?;
        for (i, (label, pts)) in self.series.iter().enumerate() {
            let c = SERIES_COLOURS[i % SERIES_COLOURS.len()];
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(2)))
                .map_err(message)?
                .label(label.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2))
                });
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled())))
                .map_err(message)?;
        }
        draw_legend(&mut chart, self.legend.clone(), 0.85)
    }
}
