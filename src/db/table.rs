//! Reading the file's header and section table: magic, version, checksum, plausible counts,
//! and section lengths that follow from them and tile the file exactly, all before anything
//! beyond the table is read.

use std::path::Path;

use bytemuck::Zeroable;

use super::format::{
    first_section, header_checksum, padding, Header, Plan, SectionEntry, ENTRY_BYTES,
    FORMAT_VERSION, HEADER_BYTES, MAGIC, MAX_METADATA_BYTES, MAX_OUTPUTS, SECTIONS, SECTION_COUNT,
};
use super::DbError;
use crate::lattice::{MAX_DIMS, MIN_DIMS};
use crate::radial::{RadialSchedule, SampleLayout};

/// Checks the header and section table (the first [`first_section`] bytes of a file of `len`
/// bytes): magic, version, checksum, plausible counts, and section lengths that follow from
/// them and tile the file exactly. Nothing beyond the table is read.
pub(super) fn read_table(path: &Path, prefix: &[u8], len: u64) -> Result<Plan, DbError> {
    let header = read_header(path, prefix, len)?;
    let bad_header = |detail: String| DbError::BadHeader {
        path: path.to_path_buf(),
        detail,
    };
    let table = &prefix[HEADER_BYTES..first_section()];
    if header_checksum(&header, table) != header.checksum {
        return Err(bad_header("header checksum mismatch".into()));
    }
    let expected = section_lengths(&header).map_err(bad_header)?;
    let mut entries = [SectionEntry::zeroed(); SECTION_COUNT];
    let mut next = first_section() as u64;
    for (i, section) in SECTIONS.iter().enumerate() {
        let entry: SectionEntry =
            bytemuck::pod_read_unaligned(&table[i * ENTRY_BYTES..(i + 1) * ENTRY_BYTES]);
        if entry.kind != *section as u32 {
            return Err(bad_header(format!(
                "section {i} has kind {} (expected {})",
                entry.kind,
                section.name()
            )));
        }
        if entry.offset != next {
            return Err(bad_header(format!(
                "section {} at offset {} (expected {next})",
                section.name(),
                entry.offset
            )));
        }
        match expected[i] {
            Some(want) if entry.length != want => {
                return Err(bad_header(format!(
                    "section {} has {} bytes, the header implies {want}",
                    section.name(),
                    entry.length
                )))
            }
            None if entry.length > MAX_METADATA_BYTES => {
                return Err(bad_header(format!(
                    "section {} has {} bytes (at most {MAX_METADATA_BYTES} are read)",
                    section.name(),
                    entry.length
                )))
            }
            _ => {}
        }
        let end = entry.offset + entry.length;
        let padded_end = end + padding(end as usize) as u64;
        if padded_end > len {
            return Err(DbError::Truncated {
                path: path.to_path_buf(),
                section: section.name(),
                offset: entry.offset,
                end: padded_end,
                len,
            });
        }
        entries[i] = entry;
        next = padded_end;
    }
    if next != len {
        return Err(bad_header(format!(
            "{} bytes after the last section",
            len - next
        )));
    }
    Ok(Plan { header, entries })
}

/// The header of a file of `len` bytes whose first bytes are `prefix`, once its magic, version
/// and table size are right.
fn read_header(path: &Path, prefix: &[u8], len: u64) -> Result<Header, DbError> {
    let too_short = || DbError::TooShort {
        path: path.to_path_buf(),
        len,
    };
    if prefix.len() < 12 {
        return Err(too_short());
    }
    let magic: [u8; 8] = prefix[..8].try_into().expect("8 bytes");
    if magic != MAGIC {
        return Err(DbError::BadMagic {
            path: path.to_path_buf(),
            found: magic,
        });
    }
    let version = u32::from_le_bytes(prefix[8..12].try_into().expect("4 bytes"));
    if version != FORMAT_VERSION {
        return Err(DbError::UnsupportedVersion {
            path: path.to_path_buf(),
            found: version,
        });
    }
    if prefix.len() < first_section() {
        return Err(too_short());
    }
    let header: Header = bytemuck::pod_read_unaligned(&prefix[..HEADER_BYTES]);
    let table_end = HEADER_BYTES + ENTRY_BYTES * SECTION_COUNT;
    if header.section_count as usize != SECTION_COUNT || header.header_bytes as usize != table_end {
        return Err(DbError::BadHeader {
            path: path.to_path_buf(),
            detail: format!(
                "{} sections in {} header bytes (expected {SECTION_COUNT} in {table_end})",
                header.section_count, header.header_bytes,
            ),
        });
    }
    Ok(header)
}

/// Every section's length as the header's counts imply it (`None` for the metadata, which is
/// only bounded), once the counts are plausible.
fn section_lengths(header: &Header) -> Result<[Option<u64>; SECTION_COUNT], String> {
    let (k, m, n, c) = (
        header.dims as u64,
        header.outputs as u64,
        header.directions as u64,
        header.cells as u64,
    );
    if !(MIN_DIMS as u64..=MAX_DIMS as u64).contains(&k)
        || m > MAX_OUTPUTS
        || n <= k
        || n > crate::cells::MAX_CELL_DIRECTIONS as u64
        || c == 0
        || c > crate::cells::MAX_CELLS as u64
    {
        return Err(format!("implausible sizes: K={k}, M={m}, N={n}, cells={c}"));
    }
    let steps = header.radial_steps as usize;
    if steps == 0 || steps > crate::radial::MAX_STEPS {
        return Err(format!(
            "{steps} radial steps (1 to {} supported)",
            crate::radial::MAX_STEPS
        ));
    }
    let schedule = RadialSchedule {
        epsilon: header.epsilon,
        max_radius: header.max_radius,
    };
    schedule.check_recorded(steps)?;
    if header.guide_resolution == 0 || header.guide_resolution > 64 {
        return Err(format!("guide resolution {}", header.guide_resolution));
    }
    // All products below fit easily in u64: K <= 8, M <= 64, N < 2^16, C <= 2^24, B < 2^32,
    // steps <= 1e5, guide <= 16 * 64^7 = 2^46.
    let samples = SampleLayout::new(n as usize, steps).samples() as u64;
    let guide = crate::cells::guide_len(k as usize, header.guide_resolution) as u64;
    let boundaries = header.boundaries as u64;
    if boundaries > n * (steps as u64 + 1) {
        return Err(format!(
            "{boundaries} boundaries on {n} rays of {steps} steps"
        ));
    }
    Ok([
        Some(n * k * 8),
        Some(c * crate::cells::record_bytes(k as usize) as u64),
        Some(n * 4),
        Some(guide * 4),
        Some(k * 8),
        Some(samples * 4),
        Some(samples * m * 4),
        Some((n + 1) * 4),
        Some(boundaries * 16),
        None,
    ])
}
