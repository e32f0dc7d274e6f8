//! Watching the served files: a file replaced on disk (a new inode, length or modification
//! time) is opened with every check and swapped in between requests; an unusable replacement
//! is logged once per change of the file and the current generation goes on serving.

use std::sync::Arc;

use tracing::{info, warn};

use super::{Loaded, Served};
use crate::db::{Database, FileStamp};

/// The version of each served file last swapped in, and last found unusable.
pub(super) struct Watcher<'a> {
    served: &'a [Arc<Served>],
    swapped: Vec<Option<FileStamp>>,
    refused: Vec<Option<FileStamp>>,
}

impl<'a> Watcher<'a> {
    /// A watcher of `served`, whose files were at versions `stamps` when they were opened.
    pub(super) fn new(served: &'a [Arc<Served>], stamps: Vec<Option<FileStamp>>) -> Self {
        Watcher {
            served,
            refused: vec![None; stamps.len()],
            swapped: stamps,
        }
    }

    /// Looks at every file once, swapping in each usable replacement.
    pub(super) fn check(&mut self) {
        let versions = self.swapped.iter_mut().zip(self.refused.iter_mut());
        for (s, (old, refused)) in self.served.iter().zip(versions) {
            let new = crate::db::stamp(&s.path);
            if new.is_none() || new == *old || new == *refused {
                continue;
            }
            match Database::open(&s.path) {
                Ok(db) => {
                    info!(
                        name = s.name,
                        generation = db.generation(),
                        "database replaced; swapping"
                    );
                    *s.current.write().unwrap_or_else(|e| e.into_inner()) =
                        Arc::new(Loaded::new(db));
                    *old = new;
                    *refused = None;
                }
                Err(e) => {
                    warn!(
                        name = s.name,
                        "replacement not usable, still serving generation {}: {e}",
                        s.get().db.generation()
                    );
                    *refused = new;
                }
            }
        }
    }
}
