//! Building a database: simulate the origin once and every radial sample `s_ik = i eps u_k`,
//! `i = 1..=ceil(D / eps)`, of every lattice direction (paper section 6), in parallel.
//!
//! Builds are resumable: [`build_file`] appends every finished sample to a [`checkpoint`] next
//! to the output, and rerunning the same build after a crash or Ctrl-C simulates only what is
//! missing. The result does not depend on interruptions (the file is assembled by sample index).

pub mod checkpoint;

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use rayon::prelude::*;

use crate::progress::Progress;

use checkpoint::{Checkpoint, CheckpointError, CheckpointHeader};

use crate::cells::{Cells, CellsError};
use crate::db::{Contents, Metadata};
use crate::lattice::DirectionSet;
use crate::radial::{RadialSchedule, Rays, SampleLayout, ScheduleError};
use crate::subtask::{Subtask, SubtaskError};

/// Why a build failed.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    /// The schedule is not usable.
    #[error(transparent)]
    BadSchedule(#[from] ScheduleError),
    /// The lattice and the subtask have different dimensions.
    #[error("the lattice has {lattice} dimensions, the subtask {subtask}")]
    DimensionMismatch {
        /// Lattice K.
        lattice: usize,
        /// Subtask K.
        subtask: usize,
    },
    /// Triangulation failed.
    #[error(transparent)]
    Cells(#[from] CellsError),
    /// A simulation failed.
    #[error("simulating sample {sample}: {cause}")]
    Simulation {
        /// The sample index.
        sample: usize,
        /// The cause (named so that it is printed once: a source would be printed again).
        cause: SubtaskError,
    },
    /// The checkpoint could not be used.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// Writing the database failed.
    #[error(transparent)]
    Db(#[from] crate::db::DbError),
    /// The subtask returned an output of the wrong length or one that is not finite in f32 (the
    /// stored type).
    #[error("sample {sample}: the subtask returned an invalid output ({detail})")]
    BadOutcome {
        /// The sample index.
        sample: usize,
        /// What was wrong.
        detail: String,
    },
}

/// How a build runs, beyond what it computes.
#[derive(Debug, Clone, Default)]
pub struct BuildOptions {
    /// Append finished samples to this checkpoint and resume from it if it exists (see
    /// [`checkpoint`]). `None`: nothing is kept if the build is interrupted.
    pub checkpoint: Option<PathBuf>,
    /// Draw a progress bar (rate and ETA) on stderr when it is a terminal.
    pub progress: bool,
}

/// Triangulates `set`, simulates every sample of `schedule` with `subtask` and returns the
/// database contents (generation 1). No checkpoint, no progress bar.
pub fn build(
    subtask: &dyn Subtask,
    set: &DirectionSet,
    schedule: RadialSchedule,
) -> Result<Contents, BuildError> {
    build_with(subtask, set, schedule, &BuildOptions::default())
}

/// [`build`] with options, then writes the database atomically to `out`, checkpointing to
/// `out.ckpt` on the way (resumed if present, deleted once `out` is safely written). Rerunning
/// an interrupted call continues where it stopped.
pub fn build_file(
    subtask: &dyn Subtask,
    set: &DirectionSet,
    schedule: RadialSchedule,
    out: &Path,
    progress: bool,
) -> Result<Contents, BuildError> {
    // Before anything is simulated: an output that cannot be written (a directory, a missing
    // folder) would only be found out after every simulation ran.
    crate::db::check_writable(out)?;
    let checkpoint = Checkpoint::path_for(out);
    let options = BuildOptions {
        checkpoint: Some(checkpoint.clone()),
        progress,
    };
    let contents = build_with(subtask, set, schedule, &options)?;
    crate::db::write_atomic(out, &contents)?;
    std::fs::remove_file(&checkpoint).map_err(|error| {
        BuildError::Checkpoint(CheckpointError::Io {
            path: checkpoint,
            error,
        })
    })?;
    Ok(contents)
}

/// [`build`] with a checkpoint and a progress bar as `options` say.
pub fn build_with(
    subtask: &dyn Subtask,
    set: &DirectionSet,
    schedule: RadialSchedule,
    options: &BuildOptions,
) -> Result<Contents, BuildError> {
    let schedule = RadialSchedule::new(schedule.epsilon, schedule.max_radius)?;
    if set.dims() != subtask.error_dims() {
        return Err(BuildError::DimensionMismatch {
            lattice: set.dims(),
            subtask: subtask.error_dims(),
        });
    }
    let cells = Cells::build(set)?;
    let layout = SampleLayout::new(cells.as_ref().direction_count(), schedule.steps());
    let header = CheckpointHeader::of(subtask, set, &cells, schedule);
    let (writer, header, mut finished) = match &options.checkpoint {
        Some(path) => {
            let (c, h, f) = Checkpoint::open(path, &header)?;
            (Some(Mutex::new(c)), h, f)
        }
        None => (None, header.clone(), vec![None; layout.samples()]),
    };
    let run = Run {
        subtask,
        cells: &cells,
        schedule,
        layout,
        writer: writer.as_ref(),
    };
    let bar = Progress::new(
        subtask.name(),
        "samples",
        layout.samples() as u64,
        finished.iter().filter(|f| f.is_some()).count() as u64,
        options.progress,
    );
    let done = run.simulate_missing(&finished, &bar)?;
    bar.finish();
    if let Some(writer) = writer {
        writer
            .into_inner()
            .unwrap_or_else(|e| e.into_inner())
            .sync()?;
    }
    for (index, f, y) in done {
        finished[index] = Some((f, y));
    }
    let (flags, outputs) = stored_samples(finished, subtask.output_dims())?;
    let rays = Rays::from_grid(&flags, &layout, &schedule);
    let metadata = Metadata {
        subtask: subtask.name().to_string(),
        subtask_parameters: subtask.parameters(),
        error_axes: subtask.error_axes().to_vec(),
        output_axes: subtask.output_axes().to_vec(),
        lattice: set.family(),
        hull_jitter: cells.jitter(),
        epsilon: schedule.epsilon,
        max_radius: schedule.max_radius,
        simulator: subtask.simulator(),
        samples: layout.samples() as u64,
        created_unix_s: header.created_unix_s,
        generation: 1,
        refinement: None,
    };
    Ok(Contents {
        metadata,
        cells,
        radial_steps: schedule.steps() as u32,
        flags,
        outputs,
        rays,
    })
}

/// What every sample's simulation of one build shares.
struct Run<'a> {
    subtask: &'a dyn Subtask,
    cells: &'a Cells,
    schedule: RadialSchedule,
    layout: SampleLayout,
    writer: Option<&'a Mutex<Checkpoint>>,
}

impl Run<'_> {
    /// Simulates every sample not `finished` yet, in parallel, each recorded in the checkpoint
    /// as it completes: (index, flags, outputs).
    fn simulate_missing(
        &self,
        finished: &[Option<(u32, Vec<f64>)>],
        bar: &Progress,
    ) -> Result<Vec<(usize, u32, Vec<f64>)>, BuildError> {
        let todo: Vec<usize> = (0..finished.len())
            .filter(|&i| finished[i].is_none())
            .collect();
        todo.into_par_iter()
            .map(|index| {
                let outcome = self.simulate(index)?;
                bar.inc(1);
                Ok((index, outcome.flags.0, outcome.output))
            })
            .collect()
    }

    /// Simulates sample `index` and records it in the checkpoint.
    fn simulate(&self, index: usize) -> Result<crate::subtask::Outcome, BuildError> {
        let view = self.cells.as_ref();
        let scaled = self
            .layout
            .point(view.directions, view.dims, &self.schedule, index);
        let physical: Vec<f64> = self
            .subtask
            .error_axes()
            .iter()
            .zip(&scaled)
            .map(|(a, s)| a.to_physical(*s))
            .collect();
        let outcome =
            self.subtask
                .simulate(&physical)
                .map_err(|source| BuildError::Simulation {
                    sample: index,
                    cause: source,
                })?;
        // Every output must be storable: finite, and within f32's range (see
        // `db::store_output`); a checkpoint keeps the f64 values, converted below.
        if outcome.output.len() != self.subtask.output_dims()
            || crate::db::first_unstorable(&outcome.output).is_some()
        {
            return Err(BuildError::BadOutcome {
                sample: index,
                detail: format!("{:?}", outcome.output),
            });
        }
        if let Some(writer) = self.writer {
            writer.lock().unwrap_or_else(|e| e.into_inner()).record(
                index,
                outcome.flags.0,
                &outcome.output,
            )?;
        }
        Ok(outcome)
    }
}

/// Every sample's flags and its `m` outputs as stored (f32).
fn stored_samples(
    finished: Vec<Option<(u32, Vec<f64>)>>,
    m: usize,
) -> Result<(Vec<u32>, Vec<f32>), BuildError> {
    let mut flags = Vec::with_capacity(finished.len());
    let mut outputs = vec![0.0f32; finished.len() * m];
    for (index, sample) in finished.into_iter().enumerate() {
        let (f, y) = sample.expect("every sample finished");
        flags.push(f);
        // A checkpoint of an older build may hold an output beyond f32's range.
        let out = &mut outputs[index * m..(index + 1) * m];
        crate::db::store_outputs(&y, out).map_err(|_| BuildError::BadOutcome {
            sample: index,
            detail: format!("{y:?} (not finite in f32, the stored type)"),
        })?;
    }
    Ok((flags, outputs))
}
