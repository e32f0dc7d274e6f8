//! Local mode in C: predictions computed in the calling process on the snapshot the daemon
//! publishes of each generation (`latticedb::local::LocalClient`), at in-process speed; before
//! a first snapshot is installed they go through the daemon, as `ldb_predict` does.

use std::ffi::{c_char, CStr};
use std::time::Duration;

use latticedb::local::{LocalClient, LocalStatus};

use crate::{
    bad, failed, guarded, ldb_prediction, rows, to_c, values, write_predictions, LDB_TIMEOUT,
};

/// A local client of one database: its own copy of the daemon's current generation, kept
/// current by a thread of its own. Used by the thread that connected it.
pub struct ldb_local {
    client: LocalClient,
}

/// Starts a local client of the database `name`, returning at once: it subscribes to the
/// daemon's snapshots (a daemon started later is found, a restarted one followed) and keeps
/// answering on the last generation it installed if the daemon stops. `timeout_ms` bounds each
/// round trip it makes before its first snapshot. On success `*out` holds a handle to release
/// with `ldb_local_close`.
#[no_mangle]
pub unsafe extern "C" fn ldb_local_connect(
    name: *const c_char,
    timeout_ms: u32,
    out: *mut *mut ldb_local,
) -> i32 {
    guarded(|| {
        if name.is_null() || out.is_null() {
            return Err(bad("ldb_local_connect: null name or output pointer"));
        }
        *out = std::ptr::null_mut();
        let name = CStr::from_ptr(name)
            .to_str()
            .map_err(|_| bad("ldb_local_connect: the name is not UTF-8"))?;
        let client =
            LocalClient::connect(name, Duration::from_millis(timeout_ms.into())).map_err(failed)?;
        *out = Box::into_raw(Box::new(ldb_local { client }));
        Ok(())
    })
}

/// Releases a handle of `ldb_local_connect` (null is ignored); its thread ends.
#[no_mangle]
pub unsafe extern "C" fn ldb_local_close(local: *mut ldb_local) {
    if !local.is_null() {
        let _ =
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| drop(Box::from_raw(local))));
    }
}

/// Waits up to `limit_ms` for a first snapshot to be installed: `LDB_OK` once there is one,
/// `LDB_TIMEOUT` otherwise (with the reason a snapshot was refused, if one was, in
/// `ldb_last_error`). Predictions do not need it: they go through the daemon until then.
#[no_mangle]
pub unsafe extern "C" fn ldb_local_wait(local: *const ldb_local, limit_ms: u32) -> i32 {
    guarded(|| {
        if local.is_null() {
            return Err(bad("ldb_local_wait: null pointer"));
        }
        let client = &(*local).client;
        if client.wait_for_snapshot(Duration::from_millis(limit_ms.into())) {
            return Ok(());
        }
        Err((
            LDB_TIMEOUT,
            match client.refused() {
                Some(why) => format!("no snapshot installed within {limit_ms} ms: {why}"),
                None => format!("no snapshot received within {limit_ms} ms"),
            },
        ))
    })
}

/// Where answers come from now: `*local` is 1 and `*generation` the installed generation when
/// they are computed here, 0 and 0 while they go through the daemon.
#[no_mangle]
pub unsafe extern "C" fn ldb_local_status(
    local: *const ldb_local,
    is_local: *mut u32,
    generation: *mut u64,
) -> i32 {
    guarded(|| {
        if local.is_null() || is_local.is_null() || generation.is_null() {
            return Err(bad("ldb_local_status: null pointer"));
        }
        (*is_local, *generation) = match (*local).client.status() {
            LocalStatus::Local { generation } => (1, generation),
            LocalStatus::RoundTrip => (0, 0),
        };
        Ok(())
    })
}

/// Predicts the outcome of one input error of `dims` coordinates (physical units), `success`
/// by `verdict` (an `LDB_VERDICT_` code): the daemon's answer, bit for bit, computed here.
#[no_mangle]
pub unsafe extern "C" fn ldb_local_predict(
    local: *const ldb_local,
    error: *const f64,
    dims: usize,
    verdict: u32,
    out: *mut ldb_prediction,
) -> i32 {
    guarded(|| {
        if local.is_null() || out.is_null() {
            return Err(bad("ldb_local_predict: null pointer"));
        }
        let error = values(error, dims)?;
        let p = (*local)
            .client
            .predict_with(error, verdict)
            .map_err(failed)?;
        *out = to_c(&p);
        Ok(())
    })
}

/// Predicts for `count` input errors of `dims` coordinates each (row-major, physical units),
/// writing `count` predictions to `out`, every `success` by `verdict`, on this thread.
#[no_mangle]
pub unsafe extern "C" fn ldb_local_predict_batch(
    local: *const ldb_local,
    errors: *const f64,
    count: usize,
    dims: usize,
    verdict: u32,
    out: *mut ldb_prediction,
) -> i32 {
    guarded(|| {
        if local.is_null() || (count > 0 && out.is_null()) {
            return Err(bad("ldb_local_predict_batch: null pointer"));
        }
        let errors = rows("ldb_local_predict_batch", errors, count, dims)?;
        let answers = (*local)
            .client
            .predict_batch_with(errors, verdict)
            .map_err(failed)?;
        if answers.len() != count {
            return Err(bad(&format!(
                "ldb_local_predict_batch: {count} errors of {dims} coordinates do not fit the \
                 database's dimension"
            )));
        }
        write_predictions(out, &answers);
        Ok(())
    })
}
