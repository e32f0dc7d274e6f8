//! Importing outcomes: every line of an outcome file checked against the plan (its identity,
//! an id of the plan exactly once, flags, one output length throughout, finite values within
//! f32), rays that stop at their first failure completed, and the database contents built as a
//! simulated build would.

use std::path::Path;

use super::{check_axis_names, outcome_flags, OutcomeLine, Plan, PlanError};
use crate::db::{metadata::creation_time, Contents, Metadata};
use crate::input;
use crate::radial::{Rays, SampleLayout};
use crate::subtask::{OutputAxis, StatusFlags, Subtask, Unit};

/// What an outcome line must look like, for error messages.
const OUTCOME_LINE_HINT: &str = "(an outcome line is {\"id\": .., \"flags\": .. or \"success\": true|false, \"e_y\": [..]}, optionally \"plan\"; NaN and infinity are not JSON: report a failed execution with its flags)";

/// The outcomes read so far, by sample.
struct Observed {
    flags: Vec<u32>,
    outputs: Vec<f32>,
    /// The line each sample's outcome came from (0: none yet; `usize::MAX`: filled in beyond a
    /// ray's first failure).
    seen_at: Vec<usize>,
    /// Outputs per sample, once known (from the axes, or the first line).
    m: Option<usize>,
}

impl Plan {
    /// Builds the database contents from an outcomes file for this plan. `output_axes`: names
    /// and units of `e_y` (default: the built-in subtask's when the plan names one, else
    /// `y1..yM`, dimensionless).
    pub fn import(
        self,
        outcomes: &Path,
        output_axes: Option<Vec<OutputAxis>>,
    ) -> Result<Contents, PlanError> {
        let ones = vec![1.0; output_axes.as_ref().map_or(0, |a| a.len())];
        self.import_converted(outcomes, output_axes, &ones)
    }

    /// [`Self::import`] with each output value multiplied by `to_si[j]` (outcomes given in mm
    /// are stored in metres). `to_si` has one factor per output axis (ignored without axes).
    pub fn import_converted(
        self,
        outcomes: &Path,
        output_axes: Option<Vec<OutputAxis>>,
        to_si: &[f64],
    ) -> Result<Contents, PlanError> {
        // A plan made for a built-in subtask imports into the very database `build` writes.
        let builtin =
            crate::subtask::builtin_for(&self.header.subtask, &self.header.subtask_parameters)
                .ok()
                .filter(|t| {
                    t.parameters() == self.header.subtask_parameters
                        && t.error_axes() == self.header.error_axes.as_slice()
                });
        if let Some(axes) = &output_axes {
            check_axis_names(
                "output",
                &axes.iter().map(|a| a.name.as_str()).collect::<Vec<_>>(),
            )?;
        }
        let expected = match (&output_axes, &builtin) {
            (Some(_), _) => "--outputs names {m} axes".to_string(),
            (None, Some(_)) => format!("the subtask {} has {{m}} outputs", self.header.subtask),
            (None, None) => "the first outcome line has {m}".to_string(),
        };
        let output_axes =
            output_axes.or_else(|| builtin.as_ref().map(|t| t.output_axes().to_vec()));
        let mut observed = Observed {
            flags: vec![0u32; self.header.samples as usize],
            outputs: Vec::new(),
            seen_at: vec![0usize; self.header.samples as usize],
            m: output_axes.as_ref().map(|a| a.len()),
        };
        self.read_outcomes(outcomes, to_si, &expected, &mut observed)?;
        if self.rays_may_stop && observed.m.is_some() && observed.seen_at[0] != 0 {
            observed.fill_beyond_failures(&self.layout());
        }
        self.check_complete(outcomes, &observed)?;
        Ok(self.contents(observed, output_axes, builtin.as_deref(), outcomes))
    }

    /// Reads every line of `outcomes` into `observed`; `expected` says where the output count
    /// comes from (`{m}` stands for it), for the message when a line has another.
    fn read_outcomes(
        &self,
        outcomes: &Path,
        to_si: &[f64],
        expected: &str,
        observed: &mut Observed,
    ) -> Result<(), PlanError> {
        let path = outcomes.display().to_string();
        let identity = self.identity();
        let samples = self.header.samples as usize;
        let bad = |line: usize, detail: String| PlanError::BadLine {
            path: path.clone(),
            line,
            detail,
        };
        for line in input::lines(outcomes)? {
            let (number, line) = line?;
            if line.trim().is_empty() {
                continue;
            }
            let o: OutcomeLine = serde_json::from_str(&line)
                .map_err(|e| bad(number, format!("{e} {OUTCOME_LINE_HINT}")))?;
            if let Some(p) = o.plan.as_ref().filter(|p| **p != identity) {
                return Err(bad(
                    number,
                    format!("the outcome is for plan {p}, this plan is {identity}"),
                ));
            }
            let id = o.id as usize;
            if id >= samples {
                return Err(bad(
                    number,
                    format!("sample id {id} is not in the plan (0..{samples})"),
                ));
            }
            if observed.seen_at[id] != 0 {
                let first = observed.seen_at[id];
                return Err(bad(
                    number,
                    format!("sample {id} again (first on line {first})"),
                ));
            }
            let f = outcome_flags(o.flags, o.success).map_err(|d| bad(number, d))?;
            let m = *observed.m.get_or_insert(o.e_y.len());
            if m == 0 || o.e_y.len() != m {
                let expected = expected.replace("{m}", &m.to_string());
                let detail = format!("e_y has {} values, but {expected}", o.e_y.len());
                return Err(bad(number, detail));
            }
            if let Some(i) = o.e_y.iter().position(|v| !v.is_finite()) {
                return Err(bad(number, format!("e_y[{i}] is not finite")));
            }
            if observed.outputs.is_empty() {
                observed.outputs = vec![0.0; samples * m];
            }
            observed.seen_at[id] = number;
            observed.flags[id] = f;
            for (j, v) in o.e_y.iter().enumerate() {
                let si = v * to_si.get(j).copied().unwrap_or(1.0);
                observed.outputs[id * m + j] = crate::db::store_output(si).ok_or_else(|| {
                    let what = "beyond the f32 range the database stores";
                    bad(number, format!("e_y[{j}] is {si:e} in SI units, {what}"))
                })?;
            }
        }
        Ok(())
    }

    /// Refuses outcomes that leave a sample out (before its ray's first failure, where rays
    /// may stop there).
    fn check_complete(&self, outcomes: &Path, observed: &Observed) -> Result<(), PlanError> {
        let Some(id) = observed.seen_at.iter().position(|&s| s == 0) else {
            return Ok(());
        };
        let path = outcomes.display().to_string();
        Err(if self.rays_may_stop {
            PlanError::MissingBeforeFailure {
                path,
                id: id as u64,
            }
        } else {
            PlanError::Missing {
                path,
                id: id as u64,
                samples: self.header.samples,
            }
        })
    }

    /// The database contents of complete outcomes.
    fn contents(
        self,
        observed: Observed,
        output_axes: Option<Vec<OutputAxis>>,
        builtin: Option<&dyn Subtask>,
        outcomes: &Path,
    ) -> Contents {
        let m = observed.m.unwrap_or(0);
        let output_axes = output_axes.unwrap_or_else(|| {
            (1..=m)
                .map(|i| OutputAxis::new(&format!("y{i}"), Unit::Dimensionless))
                .collect()
        });
        let schedule = self.schedule();
        let rays = Rays::from_grid(&observed.flags, &self.layout(), &schedule);
        let simulator = match builtin {
            Some(task) => task.simulator(),
            None => serde_json::json!({
                "imported_from": outcomes.file_name().map(|n| n.to_string_lossy().into_owned())
            }),
        };
        let metadata = Metadata {
            subtask: self.header.subtask.clone(),
            subtask_parameters: self.header.subtask_parameters.clone(),
            error_axes: self.header.error_axes.clone(),
            output_axes,
            lattice: self.header.lattice,
            hull_jitter: self.cells.jitter(),
            epsilon: self.header.epsilon,
            max_radius: self.header.max_radius,
            simulator,
            samples: self.header.samples,
            created_unix_s: creation_time(),
            generation: 1,
            refinement: None,
        };
        Contents {
            metadata,
            cells: self.cells,
            radial_steps: schedule.steps() as u32,
            flags: observed.flags,
            outputs: observed.outputs,
            rays,
        }
    }
}

impl Observed {
    /// Fills each ray beyond its first observed failure: the samples left out are failures not
    /// simulated, with the failure's output.
    fn fill_beyond_failures(&mut self, layout: &SampleLayout) {
        let m = self.m.unwrap_or(0);
        for k in 0..layout.directions {
            // A failed origin ends every ray at once.
            let mut failed_at = (self.flags[0] & StatusFlags::SUCCESS.0 == 0).then_some(0);
            for i in layout.ray(k) {
                match (self.seen_at[i] != 0, failed_at) {
                    (true, None) if self.flags[i] & StatusFlags::SUCCESS.0 == 0 => {
                        failed_at = Some(i)
                    }
                    (false, Some(f)) => {
                        self.seen_at[i] = usize::MAX;
                        self.flags[i] = StatusFlags::UNSIMULATED.0;
                        let failure = self.outputs[f * m..(f + 1) * m].to_vec();
                        self.outputs[i * m..(i + 1) * m].copy_from_slice(&failure);
                    }
                    _ => {}
                }
            }
        }
    }
}
