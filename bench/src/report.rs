//! What every mode reports with: percentile summaries (HdrHistogram), the human tables, the CDF
//! picture, the targets, and the choice between JSON and tables.

use std::path::{Path, PathBuf};

use anyhow::Result;
use hdrhistogram::Histogram;
use latticedb::plot::Picture;
use plotters::coord::Shift;
use plotters::prelude::*;
use serde::Serialize;
use serde_json::Value;

/// A latency histogram in nanoseconds (1 ns to 10 s, 3 significant digits).
pub fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 10_000_000_000, 3).expect("valid bounds")
}

/// The percentiles we publish, in microseconds.
#[derive(Debug, Clone, Copy, Serialize, serde::Deserialize)]
pub struct Summary {
    pub count: u64,
    pub min_us: f64,
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
}

impl Summary {
    pub fn of(h: &Histogram<u64>) -> Summary {
        let us = |ns: u64| ns as f64 / 1000.0;
        Summary {
            count: h.len(),
            min_us: us(h.min()),
            p50_us: us(h.value_at_quantile(0.5)),
            p90_us: us(h.value_at_quantile(0.9)),
            p99_us: us(h.value_at_quantile(0.99)),
            p999_us: us(h.value_at_quantile(0.999)),
            max_us: us(h.max()),
        }
    }
}

/// Prints `rows` (name, summary) as a table.
pub fn print_table(title: &str, rows: &[(String, Summary)]) {
    println!("{title}");
    println!(
        "  {:<22} {:>9} {:>9} {:>9} {:>9} {:>9} {:>10} {:>8}",
        "transport", "min us", "p50 us", "p90 us", "p99 us", "p99.9 us", "max us", "count"
    );
    for (name, s) in rows {
        println!(
            "  {:<22} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>10.1} {:>8}",
            name, s.min_us, s.p50_us, s.p90_us, s.p99_us, s.p999_us, s.max_us, s.count
        );
    }
}

/// One curve of the CDF picture: (latency in us, cumulative fraction) points.
pub struct Curve {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

impl Curve {
    pub fn of(label: &str, h: &Histogram<u64>) -> Curve {
        let mut points = Vec::new();
        for v in h.iter_quantiles(4) {
            let x = (v.value_iterated_to() as f64 / 1000.0).max(0.01);
            points.push((x, v.quantile_iterated_to()));
        }
        Curve {
            label: label.to_string(),
            points,
        }
    }
}

const COLOURS: [RGBColor; 8] = [
    RGBColor(0, 0, 0),
    RGBColor(220, 20, 60),
    RGBColor(255, 140, 0),
    RGBColor(148, 0, 211),
    RGBColor(30, 144, 255),
    RGBColor(46, 139, 87),
    RGBColor(154, 205, 50),
    RGBColor(70, 130, 180),
];

/// Draws one CDF panel per (title, curves) side by side, to `stem.png` and `stem.svg`.
pub fn cdf_picture(stem: &Path, panels: &[(String, Vec<Curve>)]) -> Result<Vec<PathBuf>> {
    if let Some(dir) = stem.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let size = (560 * panels.len().max(1) as u32, 460);
    Ok(latticedb::plot::save(stem, size, &CdfPicture(panels))?)
}

/// The panels of the CDF picture, one per wait mode.
struct CdfPicture<'a>(&'a [(String, Vec<Curve>)]);

impl Picture for CdfPicture<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
        root.fill(&WHITE).map_err(e)?;
        let areas = root.split_evenly((1, self.0.len().max(1)));
        for (area, (title, curves)) in areas.iter().zip(self.0) {
            draw_panel(area, title, curves).map_err(e)?;
        }
        Ok(())
    }
}

/// One panel: the curves' CDFs over a logarithmic latency axis that spans them all.
fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    curves: &[Curve],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let lo = curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.0))
        .fold(f64::INFINITY, f64::min)
        .max(0.01);
    let hi = curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.0))
        .fold(0.0, f64::max)
        .max(lo * 10.0);
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d((lo * 0.8..hi * 1.2).log_scale(), 0.0..1.0)?;
    chart
        .configure_mesh()
        .x_desc("round-trip latency (us, log scale)")
        .y_desc("fraction of requests")
        .label_style(("sans-serif", 13))
        .draw()?;
    for (i, c) in curves.iter().enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        chart
            .draw_series(LineSeries::new(
                c.points.iter().copied(),
                colour.stroke_width(2),
            ))?
            .label(c.label.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
}

/// One published target and how this run fared.
#[derive(Debug, Clone, Serialize)]
pub struct Target {
    pub name: String,
    pub target: String,
    pub value: f64,
    pub met: bool,
}

impl Target {
    /// `value <= limit`.
    pub fn at_most(name: &str, value: f64, limit: f64) -> Target {
        Target {
            name: name.to_string(),
            target: format!("<= {limit}"),
            value,
            met: value <= limit,
        }
    }

    /// `value >= limit`.
    pub fn at_least(name: &str, value: f64, limit: f64) -> Target {
        Target {
            name: name.to_string(),
            target: format!(">= {limit}"),
            value,
            met: value >= limit,
        }
    }
}

/// Prints the targets.
pub fn print_targets(targets: &[Target]) {
    println!("\ntargets");
    for t in targets {
        println!(
            "  {:<48} {:>12.3} {:<10} {}",
            t.name,
            t.value,
            t.target,
            if t.met { "met" } else { "MISSED" }
        );
    }
}

/// Seconds since the Unix epoch, for the report's `unix_time_s`.
pub fn unix_time_s() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

/// Prints the report `out` as JSON when `json` is asked for, else the tables `tables` prints.
pub fn emit(json: bool, out: &Value, tables: impl FnOnce()) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(out)?);
    } else {
        tables();
    }
    Ok(())
}
