//! The local client's loader thread: subscribes to the database's snapshots, copies each new
//! generation into private memory, opens it with every check, fits the smooth model, and
//! installs it for the predicting thread.
//!
//! A sample lies in memory that other processes of the daemon's user can write, and iceoryx2
//! takes a slice's length from the sample's header there: a forged length can point past the
//! publisher's segment. So nothing is read from a sample directly: its bytes are copied with
//! `process_vm_readv` on this very process ([`copy_checked`]), which reports memory that is not
//! mapped as an error where a plain read would crash; the header and section table are copied
//! and checked against the slice's length before the rest is allocated.

use std::path::Path;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use iceoryx2::service::port_factory::PortFactory as _;
use latticedb_ipc_types as wire;

use super::{lock, Generation, Shared};
use crate::daemon::answers::Loaded;
use crate::db::{self, Database};

/// How long the loader sleeps when no new snapshot is waiting.
const POLL: Duration = Duration::from_millis(1);

/// How long it waits before it looks again for a service that does not exist (no daemon yet)
/// or after a subscription failed.
const RETRY: Duration = Duration::from_millis(100);

/// How often the loader asks whether its service still has a publisher; after two looks
/// without one (a daemon gone, and its places reclaimed) it subscribes anew, so that a daemon
/// started later on a new service is found. A restarted daemon that reopens the same service
/// reaches the existing subscription by itself.
const PUBLISHER_CHECK: Duration = Duration::from_secs(1);

/// The largest snapshot copied: the largest file any reader of user files accepts.
pub(super) const MAX_SNAPSHOT_BYTES: usize = crate::input::MAX_FILE_BYTES as usize;

/// Bytes at the start of a snapshot that identify its content: the header and section table,
/// whose checksums cover every section.
const IDENTIFYING_BYTES: usize = 4096;

type Snapshots = PortFactory<ipc::Service, [u8], u64>;
type SnapshotSubscriber = Subscriber<ipc::Service, [u8], u64>;

/// What identifies the generation installed: the publisher's instance, the length, and the
/// header and section table (whose checksums cover every section). A sample that matches it is
/// the installed generation again (a new subscription gets the history) and is not copied.
/// A refused sample is not remembered: a later one with the same start may be a good one, and
/// a sample comes again only when the loader subscribes anew.
type Installed = Option<(u64, usize, Vec<u8>)>;

/// Runs until the client is dropped.
pub(super) fn run(name: &str, shared: &Shared) {
    let node = match NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
    {
        Ok(node) => node,
        Err(e) => {
            *lock(&shared.refused) = Some(format!("no iceoryx2 node: {e:?}"));
            return;
        }
    };
    let label = format!("the snapshot of {name}");
    let service = wire::service_name(name, "snapshot");
    let mut subscription: Option<(Snapshots, SnapshotSubscriber)> = None;
    let mut installed: Installed = None;
    let (mut checked, mut without_publisher) = (Instant::now(), 0);
    while !shared.stop.load(Ordering::Acquire) {
        let Some((snapshots, subscriber)) = subscription.as_ref() else {
            subscription = subscribe(&node, &service);
            if subscription.is_none() {
                std::thread::sleep(RETRY);
            }
            continue;
        };
        if checked.elapsed() >= PUBLISHER_CHECK {
            checked = Instant::now();
            let none = snapshots.dynamic_config().number_of_publishers() == 0;
            without_publisher = if none { without_publisher + 1 } else { 0 };
            if without_publisher >= 2 {
                subscription = None;
                without_publisher = 0;
                continue;
            }
        }
        let sample = match subscriber.receive() {
            Ok(Some(sample)) => sample,
            Ok(None) => {
                std::thread::sleep(POLL);
                continue;
            }
            Err(_) => {
                subscription = None;
                std::thread::sleep(RETRY);
                continue;
            }
        };
        let instance = *sample.user_header();
        let payload = sample.payload();
        let (ptr, len) = (payload.as_ptr(), payload.len());
        let mut key = vec![0u8; len.min(IDENTIFYING_BYTES)];
        let copied = copy_checked(ptr, &mut key).map_err(|e| format!("{label}: unreadable: {e}"));
        if copied.is_ok()
            && installed
                .as_ref()
                .is_some_and(|(i, l, k)| (*i, *l) == (instance, len) && *k == key)
        {
            continue;
        }
        let opened = copied
            .and_then(|()| copy_snapshot(&label, ptr, len, &key))
            .and_then(|copy| {
                drop(sample);
                Database::from_bytes(&label, &copy).map_err(|e| e.to_string())
            });
        if shared.stop.load(Ordering::Acquire) {
            return;
        }
        match opened {
            Ok(database) => {
                let generation = Generation::new(Loaded::new(database), instance);
                *lock(&shared.current) = Some(Arc::new(generation));
                *lock(&shared.refused) = None;
                shared.version.fetch_add(1, Ordering::Release);
                installed = Some((instance, len, key));
            }
            Err(why) => *lock(&shared.refused) = Some(why),
        }
    }
}

/// The whole sample of `len` bytes at `ptr`, copied into private memory once its header and
/// section table (`head`, already copied) describe exactly `len` bytes and `len` is within
/// [`MAX_SNAPSHOT_BYTES`].
fn copy_snapshot(label: &str, ptr: *const u8, len: usize, head: &[u8]) -> Result<Vec<u8>, String> {
    if len > MAX_SNAPSHOT_BYTES {
        return Err(format!(
            "{label}: a sample of {len} bytes was published; at most {MAX_SNAPSHOT_BYTES} are read"
        ));
    }
    db::check_prefix(Path::new(label), head, len as u64).map_err(|e| e.to_string())?;
    let mut copy = Vec::new();
    copy.try_reserve_exact(len)
        .map_err(|e| format!("{label}: no memory for {len} bytes: {e}"))?;
    copy.resize(len, 0);
    copy_checked(ptr, &mut copy).map_err(|e| format!("{label}: unreadable: {e}"))?;
    Ok(copy)
}

/// Copies `dst.len()` bytes from `src` in this process into `dst` with `process_vm_readv`,
/// which returns an error (EFAULT) for memory that is not mapped instead of crashing.
fn copy_checked(src: *const u8, dst: &mut [u8]) -> std::io::Result<()> {
    let mut done = 0;
    while done < dst.len() {
        let local = libc::iovec {
            iov_base: dst[done..].as_mut_ptr().cast(),
            iov_len: dst.len() - done,
        };
        let remote = libc::iovec {
            iov_base: src.wrapping_add(done) as *mut libc::c_void,
            iov_len: dst.len() - done,
        };
        // SAFETY: `local` is `dst`'s unfilled tail, which we own; the kernel checks `remote`
        // (memory of this very process) and fails for what is not mapped.
        let n = unsafe { libc::process_vm_readv(libc::getpid(), &local, 1, &remote, 1, 0) };
        match n {
            n if n < 0 => return Err(std::io::Error::last_os_error()),
            0 => return Err(std::io::ErrorKind::UnexpectedEof.into()),
            n => done += n as usize,
        }
    }
    Ok(())
}

/// A subscription to `service`, or `None` while nobody publishes it.
fn subscribe(node: &Node<ipc::Service>, service: &str) -> Option<(Snapshots, SnapshotSubscriber)> {
    let name: ServiceName = service.try_into().ok()?;
    let snapshots = node
        .service_builder(&name)
        .publish_subscribe::<[u8]>()
        .user_header::<u64>()
        .open()
        .ok()?;
    let subscriber = snapshots.subscriber_builder().create().ok()?;
    Some((snapshots, subscriber))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Memory that is not mapped is an error, not a crash: a forged slice length that runs past
    /// a mapping is refused.
    #[test]
    fn a_copy_past_a_mapping_is_an_error() {
        // SAFETY: an anonymous mapping of two pages, the second unmapped again.
        let page = 4096;
        let base = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                2 * page,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_PRIVATE | libc::MAP_ANONYMOUS,
                -1,
                0,
            )
        };
        assert_ne!(base, libc::MAP_FAILED);
        // SAFETY: the second page of the mapping made above.
        unsafe {
            std::ptr::write_bytes(base.cast::<u8>(), 7, page);
            assert_eq!(libc::munmap(base.cast::<u8>().add(page).cast(), page), 0);
        }
        let src = base.cast::<u8>() as *const u8;
        let mut inside = vec![0u8; page];
        copy_checked(src, &mut inside).unwrap();
        assert!(inside.iter().all(|&b| b == 7));
        let mut past = vec![0u8; 2 * page];
        assert!(copy_checked(src, &mut past).is_err());
        let mut beyond = vec![0u8; 16];
        assert!(copy_checked(src.wrapping_add(page), &mut beyond).is_err());
        // SAFETY: the first page, still mapped.
        unsafe { libc::munmap(base, page) };
    }
}
