//! Version 1: every cell's inverse corner matrix and one success radius per ray; the rays'
//! boundaries are rebuilt from the simulated samples and the brackets refinement kept.

use std::path::Path;

use bytemuck::{Pod, Zeroable};
use serde::Deserialize;

use super::{read, read_sections, stored_outputs};
use crate::cells::Cells;
use crate::db::{Contents, DbError, Metadata};
use crate::radial::{
    boundaries_from_observations, origin_success, RadialSchedule, Rays, SampleLayout,
};
use crate::subtask::StatusFlags;

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct HeaderV1 {
    magic: [u8; 8],
    version: u32,
    header_bytes: u32,
    dims: u32,
    outputs: u32,
    directions: u32,
    cells: u32,
    radial_steps: u32,
    guide_resolution: u32,
    section_count: u32,
    checksum: u32,
    max_radius: f64,
    epsilon: f64,
    generation: u64,
    reserved: [u64; 8],
}

/// The part of a version-1 metadata record that version 2 keeps elsewhere.
#[derive(Deserialize)]
struct MetadataV1Extra {
    #[serde(default)]
    refinement: Option<RefinementV1Extra>,
}

#[derive(Deserialize)]
struct RefinementV1Extra {
    #[serde(default)]
    failure_radii: Vec<Option<f64>>,
}

const SECTIONS_V1: usize = 11;

/// Parses and checks a version-1 file and converts it to current [`Contents`].
pub(super) fn read_v1(path: &Path, bytes: &[u8]) -> Result<Contents, DbError> {
    let header_len = std::mem::size_of::<HeaderV1>();
    let header = read_header_v1(path, bytes)?;
    let (k, m, n, c, steps) = (
        header.dims as usize,
        header.outputs as usize,
        header.directions as usize,
        header.cells as usize,
        header.radial_steps as usize,
    );
    let samples = SampleLayout::new(n, steps).samples();
    let guide = crate::cells::guide_len(k, header.guide_resolution.clamp(1, 64));
    let expected = [
        n * k * 8,
        c * k * 4,
        c * k * k * 8,
        c * k * 4,
        n * 4,
        guide * 4,
        k * 8,
        samples * 4,
        samples * m * 8,
        n * 8,
    ];
    let mut expected: Vec<Option<usize>> = expected.iter().map(|&e| Some(e)).collect();
    expected.push(None);
    let payloads = read_sections(path, bytes, header_len, &expected, "version-1 section")?;
    let content = |detail: String| DbError::BadContent {
        path: path.to_path_buf(),
        section: "version-1 content",
        detail,
    };
    let outputs = stored_outputs(payloads[8], m).map_err(content)?;
    let mut metadata: Metadata =
        serde_json::from_slice(payloads[10]).map_err(|e| content(e.to_string()))?;
    let extra: MetadataV1Extra =
        serde_json::from_slice(payloads[10]).map_err(|e| content(e.to_string()))?;
    let corners = read::<u32>(payloads[1])
        .iter()
        .map(|&x| u16::try_from(x).map_err(|_| content(format!("corner index {x}"))))
        .collect::<Result<Vec<u16>, _>>()?;
    let cells = Cells::from_triangulation(
        k,
        metadata.hull_jitter,
        read(payloads[0]),
        corners,
        read(payloads[3]),
        read(payloads[4]),
    )
    .map_err(content)?;
    let schedule = schedule_v1(&header, &metadata, steps).map_err(content)?;
    metadata.max_radius = schedule.max_radius;
    let flags: Vec<u32> = read(payloads[7]);
    let failures = extra
        .refinement
        .map(|r| r.failure_radii)
        .filter(|f| f.len() == n)
        .unwrap_or_else(|| vec![None; n]);
    let rays = rays_v1(&flags, &read(payloads[9]), &failures, &schedule, n);
    Ok(Contents {
        metadata,
        cells,
        radial_steps: steps as u32,
        flags,
        outputs,
        rays,
    })
}

/// The radial schedule of a version-1 file, whose metadata must agree with its header (epsilon,
/// D, generation) and whose step count must follow from epsilon and D.
fn schedule_v1(
    header: &HeaderV1,
    metadata: &Metadata,
    steps: usize,
) -> Result<RadialSchedule, String> {
    if metadata.epsilon.to_bits() != header.epsilon.to_bits()
        || metadata.max_radius.to_bits() != header.max_radius.to_bits()
        || metadata.generation != header.generation
    {
        return Err(format!(
            "the metadata's epsilon {}, D {} and generation {} are not the header's {}, {} \
             and {}",
            metadata.epsilon,
            metadata.max_radius,
            metadata.generation,
            header.epsilon,
            header.max_radius,
            header.generation
        ));
    }
    // Version 1 recorded D as given, even where it was not a whole number of steps.
    let schedule =
        RadialSchedule::new(header.epsilon, header.max_radius).map_err(|e| e.to_string())?;
    if schedule.steps() != steps {
        return Err(format!(
            "{steps} steps do not follow from epsilon {} and D {}",
            header.epsilon, header.max_radius
        ));
    }
    Ok(schedule)
}

/// The header of a version-1 file, its checksum and counts checked.
fn read_header_v1(path: &Path, bytes: &[u8]) -> Result<HeaderV1, DbError> {
    let bad = |detail: String| DbError::BadHeader {
        path: path.to_path_buf(),
        detail,
    };
    let header_len = std::mem::size_of::<HeaderV1>();
    let table_end = header_len + std::mem::size_of::<super::Entry>() * SECTIONS_V1;
    let first = table_end + crate::db::format::padding(table_end);
    if bytes.len() < first {
        return Err(DbError::TooShort {
            path: path.to_path_buf(),
            len: bytes.len() as u64,
        });
    }
    let header: HeaderV1 = bytemuck::pod_read_unaligned(&bytes[..header_len]);
    if header.section_count as usize != SECTIONS_V1 || header.header_bytes as usize != table_end {
        return Err(bad("not a version-1 section table".into()));
    }
    let mut h = header;
    h.checksum = 0;
    let mut hasher = crc32fast::Hasher::new();
    hasher.update(bytemuck::bytes_of(&h));
    hasher.update(&bytes[header_len..first]);
    if hasher.finalize() != header.checksum {
        return Err(bad("header checksum mismatch".into()));
    }
    let (k, m, n, c, steps) = (
        header.dims as usize,
        header.outputs as usize,
        header.directions as usize,
        header.cells as usize,
        header.radial_steps as usize,
    );
    if !(crate::lattice::MIN_DIMS..=crate::lattice::MAX_DIMS).contains(&k)
        || m > 64
        || n <= k
        || n > crate::cells::MAX_CELL_DIRECTIONS
        || c == 0
        || steps == 0
        || steps > crate::radial::MAX_STEPS
    {
        return Err(bad(format!(
            "implausible sizes: K={k}, M={m}, N={n}, cells={c}, steps={steps}"
        )));
    }
    Ok(header)
}

/// The rays of a version-1 file: each ray's boundaries from its simulated samples plus, for a
/// refined ray, the bracket its metadata kept (`radii` as the last success, `failures` as the
/// first failure).
fn rays_v1(
    flags: &[u32],
    radii: &[f64],
    failures: &[Option<f64>],
    schedule: &RadialSchedule,
    n: usize,
) -> Rays {
    let layout = SampleLayout::new(n, schedule.steps());
    let ok = StatusFlags::succeeded;
    let origin = origin_success(flags);
    Rays::from_lists((0..n).map(|j| {
        let mut observations: Vec<(f64, bool)> = layout
            .ray(j)
            .enumerate()
            .filter(|&(_, i)| flags[i] & StatusFlags::UNSIMULATED.0 == 0)
            .map(|(s, i)| (schedule.radius(s + 1), ok(flags[i])))
            .collect();
        if origin && radii[j] > 0.0 && radii[j] < schedule.max_radius {
            observations.push((radii[j], true));
        }
        if let Some(f) = failures[j] {
            observations.push((f.min(schedule.max_radius), false));
        }
        observations.sort_by(|a, b| a.0.total_cmp(&b.0));
        observations.dedup_by(|a, b| a.0 == b.0);
        boundaries_from_observations(origin, observations)
    }))
}
