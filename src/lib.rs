//! latticedb: reuse simulated robot subtask executions through a hyperspherical lattice of
//! input-error directions (Buch et al., "Reusing simulated robot subtask executions", ICINCO 2016).
//!
//! The concepts, each in its module (see ARCHITECTURE.md for the bird's-eye view):
//! - [`lattice`]: direction sets on the unit sphere (the paper's Lovisolo-da Silva construction,
//!   the circle, the icosahedron and its geodesic subdivisions);
//! - [`cells`]: their triangulation into spherical simplices, and O(1) location of any direction
//!   in its cell with barycentric weights;
//! - [`subtask`]: the `Subtask` trait (a deterministic action mapping input error to outcome) and
//!   analytic subtasks with exact ground truth;
//! - [`build`] and [`db`]: simulating every radial sample of every direction, and the `.ldb`
//!   file that stores them (memory-mapped, validated, replaced atomically);
//! - [`predict`]: interpolated output error and success for any input error;
//! - [`criterion`]: a user's own success criterion `S_Y` over the stored outcomes;
//! - [`integrate`]: the success probability for an error density (paper eq. 5);
//! - [`plan`]: sample points for outcomes measured elsewhere, and their import;
//! - [`validate`] and [`plot`]: the paper's validation against real simulations, with pictures.

#![warn(missing_docs)]

pub mod build;
pub mod cells;
pub mod criterion;
pub mod daemon;
pub mod db;
pub mod fuzzing;
pub mod integrate;
pub mod lattice;
pub mod plan;
pub mod plot;
pub mod predict;
pub mod radial;
pub mod sampler;
pub mod subtask;
pub mod validate;
pub mod wire;
