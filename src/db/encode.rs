//! Writing the file format: the contents checked for what a reader will demand, then the
//! header, the section table and the sections with their checksums, in memory.

use super::format::{
    first_section, header_checksum, padding, Header, SectionEntry, ENTRY_BYTES, FORMAT_VERSION,
    HEADER_BYTES, MAGIC, SECTIONS, SECTION_ALIGN, SECTION_COUNT,
};
use super::{Contents, DbError, Metadata};

/// Serialises `contents` to the file format, in memory.
pub fn encode(contents: &Contents) -> Result<Vec<u8>, DbError> {
    check(contents)?;
    let metadata = metadata_record(&contents.metadata)?;
    let view = contents.cells.as_ref();
    let scales = contents.scales();
    let payloads: [&[u8]; SECTION_COUNT] = [
        bytemuck::cast_slice(view.directions),
        view.records,
        bytemuck::cast_slice(view.start),
        bytemuck::cast_slice(view.guide),
        bytemuck::cast_slice(&scales),
        bytemuck::cast_slice(&contents.flags),
        bytemuck::cast_slice(&contents.outputs),
        bytemuck::cast_slice(&contents.rays.offsets),
        bytemuck::cast_slice(&contents.rays.boundaries),
        &metadata,
    ];
    let mut offset = first_section();
    let mut entries = Vec::with_capacity(SECTION_COUNT);
    for (section, payload) in SECTIONS.iter().zip(payloads) {
        let mut hasher = crc32fast::Hasher::new();
        hasher.update(payload);
        hasher.update(&[0u8; SECTION_ALIGN][..padding(payload.len())]);
        entries.push(SectionEntry {
            kind: *section as u32,
            checksum: hasher.finalize(),
            offset: offset as u64,
            length: payload.len() as u64,
            reserved: 0,
        });
        offset += payload.len() + padding(payload.len());
    }
    let mut header = header(contents);
    let mut table: Vec<u8> = bytemuck::cast_slice(&entries).to_vec();
    table.resize(first_section() - HEADER_BYTES, 0);
    header.checksum = header_checksum(&header, &table);
    let mut out = Vec::with_capacity(offset);
    out.extend_from_slice(bytemuck::bytes_of(&header));
    out.extend_from_slice(&table);
    for (entry, payload) in entries.iter().zip(payloads) {
        out.resize(entry.offset as usize, 0);
        out.extend_from_slice(payload);
    }
    out.resize(offset, 0);
    Ok(out)
}

/// The counts a reader checks the sections against, checked here first.
fn check(contents: &Contents) -> Result<(), DbError> {
    let view = contents.cells.as_ref();
    let k = view.dims;
    let m = contents.metadata.output_axes.len();
    let n = view.direction_count();
    let samples = contents.layout().samples();
    let check = |ok: bool, what: &str| {
        if ok {
            Ok(())
        } else {
            Err(DbError::Inconsistent(what.to_string()))
        }
    };
    check(
        contents.metadata.error_axes.len() == k,
        "one error axis per lattice dimension",
    )?;
    check(
        view.len() <= crate::cells::MAX_CELLS,
        "at most 2^24 cells (24-bit neighbour indices)",
    )?;
    check(contents.flags.len() == samples, "one flag word per sample")?;
    check(
        contents.outputs.len() == samples * m,
        "M outputs per sample",
    )?;
    check(
        contents.rays.offsets.len() == n + 1,
        "one boundary list per direction",
    )?;
    check(
        contents.metadata.samples == samples as u64,
        "metadata sample count",
    )?;
    check(
        contents.rays.boundaries.len() <= u32::MAX as usize,
        "at most 2^32 boundaries",
    )
}

/// The metadata as JSON, refused where it would not read back as itself (a non-finite number
/// JSON turns into null, say): never write a file that would not open again.
fn metadata_record(metadata: &Metadata) -> Result<Vec<u8>, DbError> {
    let bytes = serde_json::to_vec(metadata).map_err(|e| DbError::Inconsistent(e.to_string()))?;
    match serde_json::from_slice::<Metadata>(&bytes) {
        Ok(back) if back == *metadata => Ok(bytes),
        Ok(_) => Err(DbError::Inconsistent(
            "the metadata does not read back as written (a non-finite number?)".into(),
        )),
        Err(e) => Err(DbError::Inconsistent(format!(
            "the metadata would not read back: {e}"
        ))),
    }
}

/// The header of `contents`, its checksum not yet computed.
fn header(contents: &Contents) -> Header {
    let view = contents.cells.as_ref();
    Header {
        magic: MAGIC,
        version: FORMAT_VERSION,
        header_bytes: (HEADER_BYTES + ENTRY_BYTES * SECTION_COUNT) as u32,
        dims: view.dims as u32,
        outputs: contents.metadata.output_axes.len() as u32,
        directions: view.direction_count() as u32,
        cells: view.len() as u32,
        radial_steps: contents.radial_steps,
        guide_resolution: view.guide_resolution,
        section_count: SECTION_COUNT as u32,
        checksum: 0,
        boundaries: contents.rays.boundaries.len() as u32,
        reserved0: 0,
        max_radius: contents.metadata.max_radius,
        epsilon: contents.metadata.epsilon,
        generation: contents.metadata.generation,
        reserved: [0; 6],
    }
}
