//! The `lattice` command: build a lattice of error directions and report its size and coverage.

use anyhow::{bail, Context, Result};
use clap::ValueEnum;
use latticedb::cells::Cells;
use latticedb::lattice::{self, DirectionSet};
use serde_json::json;
use std::time::Instant;

#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum FamilyArg {
    /// The paper's Lovisolo-da Silva construction (any dimension).
    Lovisolo,
    /// Equally spaced angles (2 dimensions).
    Circle,
    /// The icosahedron and its geodesic subdivisions (3 dimensions).
    Geodesic,
}

#[derive(clap::Args)]
pub(crate) struct LatticeArgs {
    #[command(flatten)]
    pub(crate) lattice: LatticeChoice,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub(crate) json: bool,
}

/// With no size given, the paper's lattices: delta 0.8 for lovisolo (98 directions in 6D),
/// 12 directions for circle, 42 for geodesic.
#[derive(clap::Args)]
#[command(group(clap::ArgGroup::new("size").args(["delta", "count"])))]
pub(crate) struct LatticeChoice {
    /// Error dimension K (2 to 8); 6 is a full pose error.
    #[arg(long, default_value_t = 6)]
    pub(crate) dims: usize,
    /// Angular spacing between neighbouring directions, in radians.
    #[arg(long, allow_negative_numbers = true)]
    pub(crate) delta: Option<f64>,
    /// Number of directions wanted (the nearest the family can make, for lovisolo).
    #[arg(long)]
    pub(crate) count: Option<usize>,
    /// Construction to use.
    #[arg(long, value_enum, default_value = "lovisolo")]
    pub(crate) family: FamilyArg,
}

pub(crate) fn make_directions(args: &LatticeChoice) -> Result<DirectionSet> {
    let set = match (args.family, args.delta, args.count) {
        (FamilyArg::Lovisolo, Some(delta), _) => lattice::lovisolo(args.dims, delta)?,
        (FamilyArg::Lovisolo, None, Some(count)) => lattice::lovisolo_with_count(args.dims, count)?,
        (FamilyArg::Lovisolo, None, None) => lattice::lovisolo(args.dims, 0.8)?,
        (FamilyArg::Circle, delta, count) => {
            let n = match (delta, count) {
                (_, Some(n)) => n,
                (Some(delta), None) => {
                    if !(delta.is_finite() && delta > 0.0) {
                        bail!("--delta must be a positive angle in radians");
                    }
                    (2.0 * std::f64::consts::PI / delta).round() as usize
                }
                (None, None) => 12,
            };
            lattice::build(args.dims, lattice::Family::Circle { n })?
        }
        (FamilyArg::Geodesic, None, count) => {
            let subdivisions = lattice::geodesic_subdivisions_for(count.unwrap_or(42))?;
            lattice::build(args.dims, lattice::Family::Geodesic { subdivisions })?
        }
        (FamilyArg::Geodesic, Some(_), _) => {
            bail!("the geodesic family is chosen by --count (12, 42, 162, 642, ...), not --delta")
        }
    };
    Ok(set)
}

pub(crate) fn lattice_command(args: &LatticeArgs) -> Result<()> {
    let t0 = Instant::now();
    let set = make_directions(&args.lattice)?;
    let lattice_s = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let cells = Cells::build(&set).context("triangulating the directions")?;
    let cells_s = t1.elapsed().as_secs_f64();
    let covering = cells.covering_radius_rad();
    let min_angle = set.min_neighbour_angle_rad();
    let family = serde_json::to_value(set.family())?;
    if args.json {
        let out = json!({
            "dims": set.dims(),
            "family": family,
            "directions": set.len(),
            "cells": cells.len(),
            "covering_radius": covering,
            "min_neighbour_angle": min_angle,
            "hull_jitter": cells.jitter(),
            "build_seconds": { "lattice": lattice_s, "cells": cells_s },
        });
        outln!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        outln!("dimensions            {}", set.dims());
        outln!("family                {}", family);
        outln!("directions            {}", set.len());
        outln!("cells                 {}", cells.len());
        outln!(
            "covering radius       {:.4} rad ({:.2} deg)",
            covering,
            covering.to_degrees()
        );
        outln!("hull jitter           {:e}", cells.jitter());
        outln!(
            "min neighbour angle   {:.4} rad ({:.2} deg)",
            min_angle,
            min_angle.to_degrees()
        );
        outln!(
            "build time            {:.3} s (lattice {:.3} s, cells {:.3} s)",
            lattice_s + cells_s,
            lattice_s,
            cells_s
        );
    }
    Ok(())
}
