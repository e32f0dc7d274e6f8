//! The alternative a user would otherwise pick: the same prediction served over a Unix domain
//! socket, with requests and responses encoded by serde (bincode) in length-prefixed frames.
//! One thread per connection; in spin mode both ends poll non-blocking sockets, in events mode
//! they block in the kernel, matching the daemon's two wait modes.

use std::io::{ErrorKind, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use latticedb::db::Database;
use latticedb::predict::{Predictor, Status};
use serde::{Deserialize, Serialize};

use crate::Wait;

/// A prediction request: which of the served databases, and the error (physical units).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Request {
    pub database: u32,
    pub error: Vec<f64>,
}

/// The same fields as the daemon's `PredictResponse`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Response {
    pub status: u32,
    pub known: bool,
    pub success: bool,
    pub success_conservative: bool,
    pub cell: u32,
    pub success_interpolated: f64,
    pub radius_lattice_units: f64,
    pub boundary_radius_lattice_units: f64,
    pub margin_lattice_units: f64,
    pub e_y: Vec<f64>,
    pub generation: u64,
}

fn answer(db: &Database, predictor: &Predictor<'_>, request: &Request) -> Response {
    let mut e_y = vec![0.0; db.output_dims()];
    match predictor.predict_into(&request.error, &mut e_y) {
        Ok(p) => Response {
            status: 0,
            known: p.status == Status::Ok,
            success: p.success,
            success_conservative: p.success_conservative,
            cell: p.cell,
            success_interpolated: p.success_interpolated,
            radius_lattice_units: p.radius_lattice_units,
            boundary_radius_lattice_units: p.boundary_radius_lattice_units,
            margin_lattice_units: p.margin_lattice_units,
            e_y,
            generation: db.generation(),
        },
        Err(_) => Response {
            status: 1,
            known: false,
            success: false,
            success_conservative: false,
            cell: 0,
            success_interpolated: f64::NAN,
            radius_lattice_units: f64::NAN,
            boundary_radius_lattice_units: f64::NAN,
            margin_lattice_units: f64::NAN,
            e_y: Vec::new(),
            generation: db.generation(),
        },
    }
}

/// Reads exactly `buf.len()` bytes, spinning on `WouldBlock` when the socket is non-blocking.
fn read_exact(stream: &mut UnixStream, buf: &mut [u8], stop: &AtomicBool) -> std::io::Result<()> {
    let mut at = 0;
    while at < buf.len() {
        match stream.read(&mut buf[at..]) {
            Ok(0) => return Err(ErrorKind::UnexpectedEof.into()),
            Ok(n) => at += n,
            Err(e) if e.kind() == ErrorKind::WouldBlock || e.kind() == ErrorKind::Interrupted => {
                if stop.load(Ordering::Relaxed) {
                    return Err(ErrorKind::Interrupted.into());
                }
                std::hint::spin_loop();
            }
            Err(e) => return Err(e),
        }
    }
    Ok(())
}

fn write_frame(stream: &mut UnixStream, frame: &mut Vec<u8>, body: &impl Serialize) -> Result<()> {
    frame.clear();
    frame.extend_from_slice(&[0; 4]);
    bincode::serialize_into(&mut *frame, body)?;
    let len = (frame.len() - 4) as u32;
    frame[..4].copy_from_slice(&len.to_le_bytes());
    // Non-blocking writes of a few hundred bytes into an idle socket buffer complete at once.
    stream.write_all(frame)?;
    Ok(())
}

fn read_frame<T: for<'de> Deserialize<'de>>(
    stream: &mut UnixStream,
    body: &mut Vec<u8>,
    stop: &AtomicBool,
) -> std::io::Result<T> {
    let mut len = [0u8; 4];
    read_exact(stream, &mut len, stop)?;
    let len = u32::from_le_bytes(len) as usize;
    if len > 1 << 20 {
        return Err(ErrorKind::InvalidData.into());
    }
    body.resize(len, 0);
    read_exact(stream, body, stop)?;
    bincode::deserialize(body).map_err(|_| ErrorKind::InvalidData.into())
}

/// The server loop (run in its own process by `serve-uds`): one thread per connection.
pub fn serve(
    socket: &Path,
    files: &[std::path::PathBuf],
    wait: Wait,
    stop: Arc<AtomicBool>,
) -> Result<()> {
    let dbs: Arc<Vec<Database>> = Arc::new(
        files
            .iter()
            .map(|f| Database::open(f).with_context(|| format!("opening {}", f.display())))
            .collect::<Result<_>>()?,
    );
    let _ = std::fs::remove_file(socket);
    let listener =
        UnixListener::bind(socket).with_context(|| format!("binding {}", socket.display()))?;
    listener.set_nonblocking(true)?;
    while !stop.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((mut stream, _)) => {
                let dbs = Arc::clone(&dbs);
                let stop = Arc::clone(&stop);
                stream.set_nonblocking(wait == Wait::Spin)?;
                std::thread::spawn(move || {
                    let predictors: Vec<Predictor<'_>> = dbs.iter().map(Predictor::new).collect();
                    let (mut body, mut frame) = (Vec::new(), Vec::new());
                    loop {
                        let request: Request = match read_frame(&mut stream, &mut body, &stop) {
                            Ok(r) => r,
                            Err(_) => return,
                        };
                        let i = (request.database as usize).min(dbs.len() - 1);
                        let response = answer(&dbs[i], &predictors[i], &request);
                        if write_frame(&mut stream, &mut frame, &response).is_err() {
                            return;
                        }
                    }
                });
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(5));
            }
            Err(e) => return Err(e.into()),
        }
    }
    let _ = std::fs::remove_file(socket);
    Ok(())
}

/// The client end.
pub struct UdsClient {
    stream: UnixStream,
    body: Vec<u8>,
    frame: Vec<u8>,
    never: AtomicBool,
}

impl UdsClient {
    /// Connects, waiting up to 10 s for the server to bind its socket.
    pub fn connect(socket: &Path, wait: Wait) -> Result<UdsClient> {
        let started = Instant::now();
        let stream = loop {
            match UnixStream::connect(socket) {
                Ok(s) => break s,
                Err(e) if started.elapsed() > Duration::from_secs(10) => {
                    bail!("connecting to {}: {e}", socket.display())
                }
                Err(_) => std::thread::sleep(Duration::from_millis(20)),
            }
        };
        stream.set_nonblocking(wait == Wait::Spin)?;
        Ok(UdsClient {
            stream,
            body: Vec::new(),
            frame: Vec::new(),
            never: AtomicBool::new(false),
        })
    }

    /// One round trip.
    pub fn call(&mut self, request: &Request) -> Result<Response> {
        write_frame(&mut self.stream, &mut self.frame, request)?;
        Ok(read_frame(&mut self.stream, &mut self.body, &self.never)?)
    }
}
