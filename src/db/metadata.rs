//! The metadata record of a database: what it is, how it was made, and how it was refined.
//!
//! Stored as JSON (serde) in the file's last section, so that it stays readable with any tool
//! and can grow fields without a format change. The refinement history it carries
//! ([`super::refinement`]) is stored with the file format, not with the refiner: a reader of
//! the file needs it (the simulation count) without depending on how rounds are computed.

use serde::{Deserialize, Serialize};

use super::refinement::Refinement;
use crate::lattice::Family;
use crate::subtask::{ErrorAxis, OutputAxis};

/// The metadata record: what the database is, how it was made, and how to reproduce it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metadata {
    /// The subtask's name (`star-3d`, `grasp-2d`, ...).
    pub subtask: String,
    /// The subtask's parameters, as it reports them.
    pub subtask_parameters: serde_json::Value,
    /// Error coordinates: names, units and scales.
    pub error_axes: Vec<ErrorAxis>,
    /// Output coordinates: names and units.
    pub output_axes: Vec<OutputAxis>,
    /// The lattice construction.
    pub lattice: Family,
    /// Jitter applied before triangulating (0 when none).
    pub hull_jitter: f64,
    /// Radial step, scaled lattice units.
    pub epsilon: f64,
    /// Maximal sampled radius D, scaled lattice units.
    pub max_radius: f64,
    /// Simulator settings (physics parameters), if any.
    pub simulator: serde_json::Value,
    /// Number of samples (origin included).
    pub samples: u64,
    /// Creation time, seconds since the Unix epoch.
    pub created_unix_s: u64,
    /// Generation: 1 for a fresh build, incremented by each refinement.
    pub generation: u64,
    /// The refinement history (`latticedb refine`, `serve --refine`); absent in a database
    /// that was never refined (and then not written, so such files stay unchanged).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refinement: Option<Refinement>,
}

/// The creation time recorded in a new database: `SOURCE_DATE_EPOCH` if set (the
/// reproducible-builds convention, so two builds can be compared byte for byte), else now.
pub fn creation_time() -> u64 {
    if let Some(t) = std::env::var("SOURCE_DATE_EPOCH")
        .ok()
        .and_then(|v| v.trim().parse::<u64>().ok())
    {
        return t;
    }
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}
