//! The daemon's background refinement (`serve --refine`): the served files are refined round by
//! round, in turn, on threads at the lowest scheduling priority; every step is written
//! atomically and swapped in by the file watcher like any replaced file.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

use tracing::{info, warn};

use super::RefineConfig;
use crate::db::Database;

/// Lowers the calling thread to the lowest scheduling priority.
fn lowest_priority() {
    super::pools::lower_priority(19);
}

/// One round per file in turn until every file is converged or out of budget, or the daemon
/// stops. A process that exits mid-round loses only the step in flight.
pub(super) fn refine_in_background(files: &[PathBuf], config: &RefineConfig, stop: &AtomicBool) {
    lowest_priority();
    let pool = match rayon::ThreadPoolBuilder::new()
        .num_threads(config.threads.max(1))
        .thread_name(|i| format!("latticedb-refine-{i}"))
        .start_handler(|_| lowest_priority())
        .build()
    {
        Ok(p) => p,
        Err(e) => {
            warn!("refinement not started: {e}");
            return;
        }
    };
    let mut active: Vec<(PathBuf, Box<dyn crate::subtask::Subtask>)> = Vec::new();
    for path in files {
        let subtask = Database::open(path)
            .map_err(|e| e.to_string())
            .and_then(|db| {
                let meta = db.metadata();
                crate::subtask::builtin_for(&meta.subtask, &meta.subtask_parameters)
                    .map_err(|e| e.to_string())
            });
        match subtask {
            Ok(t) => active.push((path.clone(), t)),
            Err(e) => warn!(path = %path.display(), "not refined: {e}"),
        }
    }
    let params = crate::refine::RefineParams {
        max_rounds: 1,
        ..config.params.clone()
    };
    while !active.is_empty() && !stop.load(Ordering::SeqCst) {
        let mut still = Vec::new();
        for (path, subtask) in active {
            if stop.load(Ordering::SeqCst) {
                return;
            }
            let result = pool.install(|| {
                crate::refine::refine_file(&path, subtask.as_ref(), &params, &mut |_, _| {}, &|| {})
            });
            match result {
                Ok(summary) => match summary.rounds.last() {
                    Some(round) => {
                        info!(
                            path = %path.display(),
                            round = round.round,
                            simulations = round.simulations,
                            added = round.directions_added,
                            directions = summary.directions,
                            total = summary.total_refinement_simulations,
                            "refinement round written"
                        );
                        still.push((path, subtask));
                    }
                    None => {
                        info!(path = %path.display(), stopped = summary.stopped, "refinement finished")
                    }
                },
                Err(e) => warn!(path = %path.display(), "refinement stopped: {e}"),
            }
        }
        active = still;
    }
}
