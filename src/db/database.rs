//! A validated database: opened into a snapshot, every section and invariant checked, then
//! read through zero-copy views.

use std::io::Read;
use std::path::{Path, PathBuf};

use bytemuck::Pod;

use super::format::{self, Plan, Section};
use super::snapshot::{Frozen, Snapshot};
use super::{open_regular, simulations, DbError, Metadata};
use crate::cells::CellsRef;
use crate::radial::{Boundary, RadialSchedule, RaysRef, SampleLayout};

/// A validated database, held in a private read-only snapshot of its file. All accessors are
/// zero-copy views into it.
#[derive(Debug)]
pub struct Database {
    path: PathBuf,
    map: Frozen,
    plan: Plan,
    metadata: Metadata,
    /// [`crate::radial::min_success_radius`] of the recorded rays, computed once at open so
    /// that a prediction at the exact origin, which any client can ask for, is O(1).
    min_success_radius: f64,
}

impl Database {
    /// Reads and validates the file at `path` (see the module documentation).
    pub fn open(path: impl AsRef<Path>) -> Result<Database, DbError> {
        let path = path.as_ref().to_path_buf();
        let (mut file, len) = open_regular(&path)?;
        let io = |error| DbError::Io {
            path: path.clone(),
            error,
        };
        let changed = || DbError::Changed { path: path.clone() };
        let mut prefix = vec![0u8; (len as usize).min(format::first_section())];
        file.read_exact(&mut prefix).map_err(|e| match e.kind() {
            std::io::ErrorKind::UnexpectedEof => changed(),
            _ => io(e),
        })?;
        let plan = super::table::read_table(&path, &prefix, len)?;
        // The private copy: anonymous memory, filled from the file, then read-only.
        let mut snapshot = Snapshot::new(len as usize).map_err(io)?;
        let bytes = snapshot.bytes_mut();
        bytes[..prefix.len()].copy_from_slice(&prefix);
        file.read_exact(&mut bytes[prefix.len()..])
            .map_err(|e| match e.kind() {
                std::io::ErrorKind::UnexpectedEof => changed(),
                _ => io(e),
            })?;
        let mut more = [0u8; 1];
        if file.read(&mut more).map_err(io)? != 0 {
            return Err(changed());
        }
        let map = snapshot.freeze().map_err(io)?;
        format::check_sections(&path, &plan, &map)?;
        if super::table::read_table(&path, &map[..prefix.len()], len)?.header != plan.header {
            return Err(changed());
        }
        Database::from_snapshot(path, map, plan)
    }

    /// Reads a database from `bytes` (a file's whole content) with every check of
    /// [`Database::open`]; `label` names it in errors. For tools, tests and fuzzing.
    pub fn from_bytes(label: impl AsRef<Path>, bytes: &[u8]) -> Result<Database, DbError> {
        let path = label.as_ref().to_path_buf();
        let io = |error| DbError::Io {
            path: path.clone(),
            error,
        };
        let prefix = &bytes[..bytes.len().min(format::first_section())];
        let plan = super::table::read_table(&path, prefix, bytes.len() as u64)?;
        let mut snapshot = Snapshot::new(bytes.len()).map_err(io)?;
        snapshot.bytes_mut().copy_from_slice(bytes);
        let map = snapshot.freeze().map_err(io)?;
        format::check_sections(&path, &plan, &map)?;
        Database::from_snapshot(path, map, plan)
    }

    fn from_snapshot(path: PathBuf, map: Frozen, plan: Plan) -> Result<Database, DbError> {
        let (start, end) = plan.range(Section::Metadata);
        let metadata: Metadata =
            serde_json::from_slice(&map[start..end]).map_err(|e| DbError::BadContent {
                path: path.clone(),
                section: Section::Metadata.name(),
                detail: e.to_string(),
            })?;
        let mut db = Database {
            path,
            map,
            plan,
            metadata,
            min_success_radius: f64::INFINITY,
        };
        db.validate_content()?;
        db.min_success_radius =
            crate::radial::min_success_radius(db.origin_success(), &db.rays(), db.max_radius());
        Ok(db)
    }

    fn bad(&self, section: Section, detail: impl Into<String>) -> DbError {
        DbError::BadContent {
            path: self.path.clone(),
            section: section.name(),
            detail: detail.into(),
        }
    }

    fn validate_content(&self) -> Result<(), DbError> {
        let h = &self.plan.header;
        let k = h.dims as usize;
        let meta = &self.metadata;
        if meta.error_axes.len() != k || meta.output_axes.len() != h.outputs as usize {
            return Err(self.bad(
                Section::Metadata,
                "axes do not match the header's dimensions",
            ));
        }
        if meta.samples != self.sample_count() as u64 || meta.generation != h.generation {
            return Err(self.bad(
                Section::Metadata,
                "sample count or generation differ from the header",
            ));
        }
        if meta.epsilon.to_bits() != h.epsilon.to_bits()
            || meta.max_radius.to_bits() != h.max_radius.to_bits()
        {
            return Err(self.bad(Section::Metadata, "epsilon or D differ from the header"));
        }
        if let Some(refinement) = &meta.refinement {
            refinement
                .check(k, meta.max_radius)
                .map_err(|detail| self.bad(Section::Metadata, detail))?;
        }
        for (axis, scale) in meta.error_axes.iter().zip(self.scales()) {
            if !(scale.is_finite() && *scale > 0.0)
                || axis.physical_per_lattice_unit.to_bits() != scale.to_bits()
            {
                return Err(self.bad(
                    Section::Scales,
                    format!("scale of axis {} is invalid", axis.name),
                ));
            }
        }
        self.cells()
            .validate()
            .map_err(|detail| self.bad(Section::Cells, detail))?;
        if let Some(i) = self.outputs().iter().position(|x| !x.is_finite()) {
            return Err(self.bad(
                Section::Outputs,
                format!(
                    "sample {} has a non-finite output",
                    i / h.outputs.max(1) as usize
                ),
            ));
        }
        self.rays()
            .validate(self.direction_count(), &self.schedule())
            .and_then(|()| {
                self.rays()
                    .check_samples(self.flags(), &self.layout(), &self.schedule())
            })
            .map_err(|detail| self.bad(Section::Boundaries, detail))?;
        Ok(())
    }

    fn slice<T: Pod>(&self, section: Section) -> &[T] {
        let (start, end) = self.plan.range(section);
        // Checked at open: in bounds, 64-byte aligned (the mapping is page aligned), a whole
        // number of elements.
        bytemuck::cast_slice(&self.map[start..end])
    }

    /// Payload bytes of each section, in file order (the header, the section table and the
    /// padding to each section's alignment make up the rest of [`Self::file_bytes`]): where a
    /// file's size goes.
    pub fn section_bytes(&self) -> Vec<(Section, u64)> {
        format::SECTIONS
            .iter()
            .map(|&section| {
                let (start, end) = self.plan.range(section);
                (section, (end - start) as u64)
            })
            .collect()
    }

    /// The whole file as it was read and validated (the private snapshot): what the daemon
    /// publishes to clients that predict in their own process.
    pub fn bytes(&self) -> &[u8] {
        &self.map
    }

    /// The file this database was read from.
    pub fn path(&self) -> &Path {
        &self.path
    }
    /// The metadata record.
    pub fn metadata(&self) -> &Metadata {
        &self.metadata
    }
    /// Error dimension K.
    pub fn dims(&self) -> usize {
        self.plan.header.dims as usize
    }
    /// Output dimension M.
    pub fn output_dims(&self) -> usize {
        self.plan.header.outputs as usize
    }
    /// Number of lattice directions N.
    pub fn direction_count(&self) -> usize {
        self.plan.header.directions as usize
    }
    /// Radial steps per direction.
    pub fn radial_steps(&self) -> usize {
        self.plan.header.radial_steps as usize
    }
    /// Number of samples, the origin included.
    pub fn sample_count(&self) -> usize {
        self.layout().samples()
    }
    /// The sample layout.
    pub fn layout(&self) -> SampleLayout {
        SampleLayout::new(self.direction_count(), self.radial_steps())
    }
    /// The radial schedule.
    pub fn schedule(&self) -> RadialSchedule {
        RadialSchedule {
            epsilon: self.epsilon(),
            max_radius: self.max_radius(),
        }
    }
    /// Radial step epsilon, scaled units.
    pub fn epsilon(&self) -> f64 {
        self.plan.header.epsilon
    }
    /// Maximal radius D, scaled units.
    pub fn max_radius(&self) -> f64 {
        self.plan.header.max_radius
    }
    /// Generation number.
    pub fn generation(&self) -> u64 {
        self.plan.header.generation
    }
    /// Bytes of the file (and of the snapshot this database holds).
    pub fn file_bytes(&self) -> usize {
        self.map.len()
    }
    /// Simulations behind the database: the build's plus every refinement round's.
    pub fn simulations(&self) -> u64 {
        simulations(self.flags(), self.metadata.refinement.as_ref())
    }
    /// The triangulation, zero-copy.
    pub fn cells(&self) -> CellsRef<'_> {
        CellsRef {
            dims: self.dims(),
            directions: self.slice(Section::Directions),
            records: self.slice(Section::Cells),
            start: self.slice(Section::Start),
            guide_resolution: self.plan.header.guide_resolution,
            guide: self.slice(Section::Guide),
        }
    }
    /// Physical units per lattice unit, per error coordinate.
    pub fn scales(&self) -> &[f64] {
        self.slice(Section::Scales)
    }
    /// Status flags per sample.
    pub fn flags(&self) -> &[u32] {
        self.slice(Section::Flags)
    }
    /// Output errors per sample, `M` per sample, as stored (see [`store_output`]).
    pub fn outputs(&self) -> &[f32] {
        self.slice(Section::Outputs)
    }
    /// Whether the simulation at the origin (no input error) succeeded.
    pub fn origin_success(&self) -> bool {
        crate::radial::origin_success(self.flags())
    }
    /// Per ray, the paper's success radius `d_k` (see [`crate::radial::success_radius`]).
    pub fn success_radii(&self) -> Vec<f64> {
        crate::radial::success_radii(self.origin_success(), &self.rays(), self.max_radius())
    }
    /// The smallest success radius of any ray (0 if the origin failed, D if no ray has a
    /// boundary), in lattice units: the conservative boundary at the exact origin. Computed
    /// once at open.
    pub fn min_success_radius(&self) -> f64 {
        self.min_success_radius
    }
    /// Every ray's success boundaries, zero-copy.
    pub fn rays(&self) -> RaysRef<'_> {
        RaysRef {
            offsets: self.slice(Section::RayOffsets),
            boundaries: self.slice::<Boundary>(Section::Boundaries),
        }
    }
}
