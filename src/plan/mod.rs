//! Outcomes measured elsewhere: `plan` writes the sample points a lattice and radial schedule
//! need, `import` builds the database from outcomes computed for them by anything (the paper's
//! laboratory runs, another simulator, a cluster running `latticedb simulate` in shards).
//!
//! Both files are JSON lines, so shell tools, Slurm job arrays and ten-line Python scripts can
//! shard, process and concatenate them:
//! - plan: line 1 is `{"plan": PlanHeader}`; every further line is a sample
//!   `{"id": 12, "e_x": [..physical units..], "direction": 0, "step": 12}` (id 0 is the origin,
//!   shared by every direction).
//! - outcomes: one line per sample, `{"id": 12, "flags": 1, "e_y": [..]}` or, for a simulator
//!   that knows only success, `{"id": 12, "success": true, "e_y": [..]}`. Any order; blank lines
//!   are ignored.
//!
//! Import applies the validation of a simulated build: every id of the plan exactly once, finite
//! values, one output length throughout; the first bad line is named in the error.

mod import;

use std::io::Write;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::cells::Cells;
use crate::input::{self, InputError};
use crate::lattice::{self, DirectionSet, Family};
use crate::radial::{RadialSchedule, SampleLayout};
use crate::subtask::{ErrorAxis, StatusFlags};

/// The format tag of a plan's first line.
pub const PLAN_FORMAT: &str = "latticedb-plan";
/// The version of the plan format.
pub const PLAN_VERSION: u32 = 1;

/// Everything `import` needs to rebuild the lattice and check the outcomes against it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanHeader {
    /// Always [`PLAN_FORMAT`].
    pub format: String,
    /// Always [`PLAN_VERSION`].
    pub version: u32,
    /// Name recorded as the database's subtask.
    pub subtask: String,
    /// Parameters recorded as the subtask's (free-form).
    pub subtask_parameters: serde_json::Value,
    /// Error axes: names, units and scales of `e_x`.
    pub error_axes: Vec<ErrorAxis>,
    /// The lattice family and parameters.
    pub lattice: Family,
    /// CRC-32 of the triangulated (jittered) direction coordinates: the samples lie on these.
    pub directions_crc: u32,
    /// Number of directions.
    pub directions: usize,
    /// Radial step (scaled lattice units).
    pub epsilon: f64,
    /// Maximal radius D (scaled lattice units).
    pub max_radius: f64,
    /// Number of samples (lines after the header).
    pub samples: u64,
    /// CRC-32 of the sample lines as written (each with its `\n`): a plan changed after it was
    /// written is refused where it is read (`simulate`, `import`), and any tool can check it.
    /// Absent in plans written before it was recorded, whose lines are still checked.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub samples_crc: Option<u32>,
}

/// One sample line of a plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanSample {
    /// Sample id (index in the database).
    pub id: u64,
    /// The input error, physical units.
    pub e_x: Vec<f64>,
    /// Direction index (absent for the origin).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub direction: Option<u64>,
    /// Radial step number along the direction (0 for the origin).
    pub step: u64,
}

/// One outcome line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutcomeLine {
    /// Sample id from the plan.
    pub id: u64,
    /// Status flags (bit 0 = success).
    #[serde(default)]
    pub flags: Option<u32>,
    /// Success, for simulators without flags.
    #[serde(default)]
    pub success: Option<bool>,
    /// Output error.
    pub e_y: Vec<f64>,
    /// The plan's identity (its header's `directions_crc` and sample count as
    /// `"CRC-SAMPLES"`, see [`Plan::identity`]); optional, but checked when given, so that
    /// outcomes computed for another plan are refused. `latticedb simulate` writes it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plan: Option<String>,
}

/// The status flags of an outcome given as `flags` or as a boolean `success` (exactly one of
/// them): the rule of import's outcome lines, and of ask/tell and external simulators.
pub fn outcome_flags(flags: Option<u32>, success: Option<bool>) -> Result<u32, String> {
    match (flags, success) {
        (Some(f), None) => Ok(f),
        (None, Some(true)) => Ok(StatusFlags::SUCCESS.0),
        (None, Some(false)) => Ok(0),
        (Some(_), Some(_)) => Err("give flags or success, not both".into()),
        (None, None) => Err("missing flags (or success)".into()),
    }
}

/// Why a plan or an import failed.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    /// Reading or writing failed.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        error: std::io::Error,
    },
    /// A line is malformed or inconsistent.
    #[error("{path} line {line}: {detail}")]
    BadLine {
        /// The file.
        path: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        detail: String,
    },
    /// A sample has no outcome.
    #[error("{path}: no outcome for sample {id} (of {samples}); every sample of the plan needs exactly one")]
    Missing {
        /// The outcomes file.
        path: String,
        /// First missing id.
        id: u64,
        /// Total samples.
        samples: u64,
    },
    /// A sample before its ray's first failure has no outcome (rays may stop at a failure).
    #[error("{path}: no outcome for sample {id}, which lies before its ray's first failure (a ray may stop only after a failure)")]
    MissingBeforeFailure {
        /// The outcomes file.
        path: String,
        /// First such id.
        id: u64,
    },
    /// The plan's lattice cannot be rebuilt here.
    #[error("the plan's lattice: {0}")]
    Lattice(String),
    /// Output axes given do not fit the outcomes.
    #[error("{0}")]
    Axes(String),
    /// A file that is no regular file, too large, or not text (see [`crate::input`]).
    #[error(transparent)]
    Input(#[from] InputError),
}

/// The header and the triangulated lattice of a plan.
#[derive(Debug)]
pub struct Plan {
    /// The header.
    pub header: PlanHeader,
    cells: Cells,
    rays_may_stop: bool,
}

/// Error axes a plan can be written with and imported into a database: each named, no name
/// twice (columns and reports are keyed by name), and a scale that is finite and positive with
/// `D` lattice units finite in physical units (a plan's farthest points; beyond `f64` they
/// would be written as JSON `null`).
fn check_axes(axes: &[ErrorAxis], max_radius: f64) -> Result<(), PlanError> {
    check_axis_names(
        "error",
        &axes.iter().map(|a| a.name.as_str()).collect::<Vec<_>>(),
    )?;
    for axis in axes {
        let scale = axis.physical_per_lattice_unit;
        if !(scale.is_finite() && scale > 0.0 && (scale * max_radius).is_finite()) {
            return Err(PlanError::Axes(format!(
                "error axis {:?}: {scale:?} per lattice unit is not a positive scale whose D = \
                 {max_radius:?} lattice units are finite",
                axis.name
            )));
        }
    }
    Ok(())
}

/// Axis names of one `kind` (error, output): each non-blank, none twice.
fn check_axis_names(kind: &str, names: &[&str]) -> Result<(), PlanError> {
    for (i, name) in names.iter().enumerate() {
        if name.trim().is_empty() {
            return Err(PlanError::Axes(format!("{kind} axis {i} has no name")));
        }
        if names[..i].contains(name) {
            return Err(PlanError::Axes(format!(
                "{kind} axis name {name:?} is given twice"
            )));
        }
    }
    Ok(())
}

impl Plan {
    /// A plan for `set` and `schedule` with the given error axes.
    pub fn new(
        subtask: &str,
        subtask_parameters: serde_json::Value,
        error_axes: Vec<ErrorAxis>,
        set: &DirectionSet,
        schedule: RadialSchedule,
    ) -> Result<Plan, PlanError> {
        if error_axes.len() != set.dims() {
            return Err(PlanError::Axes(format!(
                "{} error axes for a {}-dimensional lattice",
                error_axes.len(),
                set.dims()
            )));
        }
        let schedule = RadialSchedule::new(schedule.epsilon, schedule.max_radius)
            .map_err(|e| PlanError::Lattice(e.to_string()))?;
        check_axes(&error_axes, schedule.max_radius)?;
        let cells = Cells::build(set).map_err(|e| PlanError::Lattice(e.to_string()))?;
        let samples = SampleLayout::new(set.len(), schedule.steps()).samples() as u64;
        let mut plan = Plan {
            rays_may_stop: false,
            header: PlanHeader {
                format: PLAN_FORMAT.into(),
                version: PLAN_VERSION,
                subtask: subtask.into(),
                subtask_parameters,
                error_axes,
                lattice: set.family(),
                directions_crc: crc32fast::hash(bytemuck::cast_slice(cells.directions())),
                directions: set.len(),
                epsilon: schedule.epsilon,
                max_radius: schedule.max_radius,
                samples,
                samples_crc: None,
            },
            cells,
        };
        plan.header.samples_crc = Some(plan.samples_crc());
        Ok(plan)
    }

    /// Rebuilds the plan of a header (the lattice is deterministic), checking that this machine
    /// produces the same directions.
    pub fn from_header(header: PlanHeader) -> Result<Plan, PlanError> {
        if header.format != PLAN_FORMAT || header.version != PLAN_VERSION {
            return Err(PlanError::Lattice(format!(
                "not a version {PLAN_VERSION} latticedb plan (format {:?}, version {})",
                header.format, header.version
            )));
        }
        let schedule = RadialSchedule::new(header.epsilon, header.max_radius)
            .map_err(|e| PlanError::Lattice(e.to_string()))?;
        check_axes(&header.error_axes, schedule.max_radius)?;
        let set = lattice::build(header.error_axes.len(), header.lattice)
            .map_err(|e| PlanError::Lattice(e.to_string()))?;
        let cells = Cells::build(&set).map_err(|e| PlanError::Lattice(e.to_string()))?;
        let crc = crc32fast::hash(bytemuck::cast_slice(cells.directions()));
        if crc != header.directions_crc || set.len() != header.directions {
            return Err(PlanError::Lattice(
                "the lattice rebuilt here differs from the planned one (directions checksum)"
                    .into(),
            ));
        }
        let samples = SampleLayout::new(set.len(), schedule.steps()).samples() as u64;
        if header.samples != samples {
            return Err(PlanError::Lattice(format!(
                "the header says {} samples; its lattice and radial schedule have {samples}",
                header.samples
            )));
        }
        Ok(Plan {
            header,
            cells,
            rays_may_stop: false,
        })
    }

    /// Reads a plan file: its header line, from which the plan is rebuilt, then every sample
    /// line, each of which must be the sample the header implies (a plan changed after it was
    /// written would import outcomes measured at other points than the database records).
    pub fn read(path: &Path) -> Result<Plan, PlanError> {
        let bad = |line: usize, detail: String| PlanError::BadLine {
            path: path.display().to_string(),
            line,
            detail,
        };
        let mut lines = input::lines(path)?;
        let (_, first) = lines
            .next()
            .ok_or_else(|| bad(1, "an empty file, not a plan".into()))??;
        #[derive(Deserialize)]
        struct Line1 {
            plan: PlanHeader,
        }
        let line: Line1 =
            serde_json::from_str(&first).map_err(|e| bad(1, format!("not a plan header ({e})")))?;
        let plan = Plan::from_header(line.plan)?;
        let mut hasher = crc32fast::Hasher::new();
        let mut id = 0u64;
        for line in lines {
            let (number, text) = line?;
            if text.trim().is_empty() {
                continue;
            }
            if id >= plan.header.samples || text != plan.sample_line(id) {
                return Err(bad(
                    number,
                    format!(
                        "not sample {id} of the {} the header implies: the plan was changed \
                         after it was written (write it again with `latticedb plan`)",
                        plan.header.samples
                    ),
                ));
            }
            hasher.update(text.as_bytes());
            hasher.update(b"\n");
            id += 1;
        }
        if id != plan.header.samples {
            return Err(bad(
                id as usize + 2,
                format!("{id} sample lines of {} (a cut file?)", plan.header.samples),
            ));
        }
        if plan
            .header
            .samples_crc
            .is_some_and(|crc| crc != hasher.finalize())
        {
            return Err(bad(
                1,
                "the header's samples_crc is not its samples' checksum".into(),
            ));
        }
        Ok(plan)
    }

    /// Sample `id`'s line as [`Self::write`] writes it (without its `\n`).
    fn sample_line(&self, id: u64) -> String {
        serde_json::to_string(&self.sample(id)).expect("a sample serialises")
    }

    /// The CRC-32 of every sample line with its `\n` ([`PlanHeader::samples_crc`]).
    fn samples_crc(&self) -> u32 {
        let mut hasher = crc32fast::Hasher::new();
        for id in 0..self.header.samples {
            hasher.update(self.sample_line(id).as_bytes());
            hasher.update(b"\n");
        }
        hasher.finalize()
    }

    /// The schedule.
    pub fn schedule(&self) -> RadialSchedule {
        RadialSchedule {
            epsilon: self.header.epsilon,
            max_radius: self.header.max_radius,
        }
    }

    /// The sample layout.
    pub fn layout(&self) -> SampleLayout {
        SampleLayout::new(self.header.directions, self.schedule().steps())
    }

    /// Sample `id` in physical units.
    pub fn sample(&self, id: u64) -> PlanSample {
        let schedule = self.schedule();
        let view = self.cells.as_ref();
        let scaled = self
            .layout()
            .point(view.directions, view.dims, &schedule, id as usize);
        let e_x = self
            .header
            .error_axes
            .iter()
            .zip(&scaled)
            .map(|(a, s)| a.to_physical(*s))
            .collect();
        let (direction, step) = match self.layout().position(id as usize) {
            None => (None, 0),
            Some((d, s)) => (Some(d as u64), s as u64),
        };
        PlanSample {
            id,
            e_x,
            direction,
            step,
        }
    }

    /// Writes the plan: header line, then every sample.
    pub fn write(&self, mut out: impl Write) -> std::io::Result<()> {
        serde_json::to_writer(&mut out, &serde_json::json!({ "plan": self.header }))?;
        out.write_all(b"\n")?;
        for id in 0..self.header.samples {
            out.write_all(self.sample_line(id).as_bytes())?;
            out.write_all(b"\n")?;
        }
        out.flush()
    }

    /// Lets a ray's outcomes stop at its first failure: the samples beyond it may be left
    /// out (an experiment that ends a ray once it fails, as refinement does), and are
    /// recorded as failures not simulated (`UNSIMULATED`, with the failure's output), so that
    /// the ray's first boundary is known and refinement can fill the rest. Right for a success
    /// region that is star-shaped along each ray; a ray that could succeed again beyond a
    /// failure needs every sample.
    pub fn rays_may_stop_at_first_failure(mut self, allow: bool) -> Plan {
        self.rays_may_stop = allow;
        self
    }

    /// What identifies this plan in outcome lines: `"CRC-SAMPLES"` (the directions' checksum in
    /// hex and the sample count, both from the header).
    pub fn identity(&self) -> String {
        format!("{:08x}-{}", self.header.directions_crc, self.header.samples)
    }
}
