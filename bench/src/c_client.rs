//! The C client (`clients/c`) as a C or C++ program calls it: through its `extern "C"`
//! functions, the same machine code a program linking `liblatticedb_c` runs, so its round trip
//! can be measured beside the Rust client's in one run.

use std::ffi::CString;
use std::mem::MaybeUninit;
use std::time::Duration;

use anyhow::{bail, Result};
use latticedb_c::{
    ldb_client, ldb_close, ldb_connect, ldb_last_error, ldb_predict, ldb_prediction,
};

/// A connected `ldb_client` handle, closed on drop.
pub struct CClient(*mut ldb_client);

/// The C client's last error message of this thread.
fn last_error() -> String {
    let mut buffer = [0u8; 512];
    // SAFETY: the buffer is writable for its length; ldb_last_error NUL-terminates within it.
    let n = unsafe { ldb_last_error(buffer.as_mut_ptr().cast(), buffer.len()) };
    String::from_utf8_lossy(&buffer[..n.min(buffer.len() - 1)]).into_owned()
}

impl CClient {
    /// `ldb_connect(name, timeout)`.
    pub fn connect(name: &str, timeout: Duration) -> Result<CClient> {
        let name = CString::new(name)?;
        let mut handle: *mut ldb_client = std::ptr::null_mut();
        let ms = timeout.as_millis().min(u32::MAX as u128) as u32;
        // SAFETY: `name` is NUL-terminated and `handle` a valid out pointer.
        let status = unsafe { ldb_connect(name.as_ptr(), ms, &mut handle) };
        if status != 0 || handle.is_null() {
            bail!("ldb_connect: {}", last_error());
        }
        Ok(CClient(handle))
    }

    /// `ldb_predict(error)`.
    pub fn predict(&self, error: &[f64]) -> Result<ldb_prediction> {
        let mut out = MaybeUninit::<ldb_prediction>::uninit();
        // SAFETY: the handle is live (closed only on drop), `error` holds `error.len()` values
        // and `out` is writable; ldb_predict fills it completely when it returns 0.
        let status = unsafe { ldb_predict(self.0, error.as_ptr(), error.len(), out.as_mut_ptr()) };
        if status != 0 {
            bail!("ldb_predict: {}", last_error());
        }
        // SAFETY: status 0: written.
        Ok(unsafe { out.assume_init() })
    }
}

impl Drop for CClient {
    fn drop(&mut self) {
        // SAFETY: the handle came from ldb_connect and is closed once.
        unsafe { ldb_close(self.0) };
    }
}
