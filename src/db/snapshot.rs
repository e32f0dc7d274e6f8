//! A snapshot's memory: a file's bytes in private anonymous pages, made read-only, aligned so
//! that a large one lies wholly on huge pages.

use memmap2::{Mmap, MmapMut};

/// The size of a transparent huge page on x86_64 and most aarch64 kernels.
const HUGE_PAGE: usize = 2 << 20;

/// A snapshot's memory: private anonymous pages holding a file's `len` bytes from `start`,
/// which lies on a huge-page boundary when the file is at least a huge page long.
///
/// Why the boundary: a 6D database spans thousands of 4 KiB pages, more than the TLB holds,
/// and every walk step lands on a random one; under a VM each TLB miss is a two-level page
/// walk. The kernel backs with huge pages only the aligned 2 MiB blocks that lie wholly inside
/// a mapping, and an anonymous mapping starts wherever the kernel puts it: a 6.65 MB snapshot
/// mapped as is gets two huge pages and 2.4 MB of small ones (`/proc/PID/smaps` shows it).
/// So a large file's mapping is made one huge page longer than its length rounded up to huge
/// pages, and the file starts at the first boundary inside it. The pages before that boundary
/// are never touched (no memory), and those after the file's end fill its last huge page.
/// Only advice: where the kernel says no (THP disabled, other systems) nothing changes.
pub(super) struct Snapshot {
    map: MmapMut,
    start: usize,
    len: usize,
}

impl Snapshot {
    pub(super) fn new(len: usize) -> std::io::Result<Snapshot> {
        let padded = len
            .checked_next_multiple_of(HUGE_PAGE)
            .and_then(|rounded| Some((rounded, rounded.checked_add(HUGE_PAGE)?)));
        let (rounded, mapped) = match padded {
            Some(sizes) if len >= HUGE_PAGE && cfg!(target_os = "linux") => sizes,
            // Small, or so large that the padding overflows (the kernel refuses it anyway).
            _ => {
                return Ok(Snapshot {
                    map: MmapMut::map_anon(len)?,
                    start: 0,
                    len,
                })
            }
        };
        let map = MmapMut::map_anon(mapped)?;
        let start = (HUGE_PAGE - map.as_ptr() as usize % HUGE_PAGE) % HUGE_PAGE;
        #[cfg(target_os = "linux")]
        let _ = map.advise_range(memmap2::Advice::HugePage, start, rounded);
        #[cfg(not(target_os = "linux"))]
        let _ = rounded;
        Ok(Snapshot { map, start, len })
    }

    /// The file's bytes, to fill.
    pub(super) fn bytes_mut(&mut self) -> &mut [u8] {
        &mut self.map[self.start..self.start + self.len]
    }

    /// Made read-only, for a [`Database`] to hold.
    pub(super) fn freeze(self) -> std::io::Result<Frozen> {
        Ok(Frozen {
            map: self.map.make_read_only()?,
            start: self.start,
            len: self.len,
        })
    }
}

/// A [`Snapshot`] made read-only.
#[derive(Debug)]
pub(super) struct Frozen {
    map: Mmap,
    start: usize,
    len: usize,
}

impl std::ops::Deref for Frozen {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        &self.map[self.start..self.start + self.len]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_large_snapshot_starts_on_a_huge_page_boundary_and_holds_exactly_the_file() {
        let len = 3 * HUGE_PAGE + 12_345;
        let mut snapshot = Snapshot::new(len).unwrap();
        let bytes = snapshot.bytes_mut();
        assert_eq!(bytes.len(), len);
        if cfg!(target_os = "linux") {
            assert_eq!(bytes.as_ptr() as usize % HUGE_PAGE, 0);
        }
        for (i, b) in bytes.iter_mut().enumerate() {
            *b = i as u8;
        }
        let frozen = snapshot.freeze().unwrap();
        assert_eq!(frozen.len(), len);
        assert!(frozen.iter().enumerate().all(|(i, &b)| b == i as u8));
        // A small file is mapped as it is: the padding would cost more than its TLB entries.
        let small = Snapshot::new(4096).unwrap();
        assert_eq!((small.start, small.len, small.map.len()), (0, 4096, 4096));
        // A length whose padding would overflow is an error from the kernel, not a panic.
        assert!(Snapshot::new(usize::MAX - 10).is_err());
    }
}
