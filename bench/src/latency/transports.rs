//! The transports `latency` compares, the servers behind them and the clients that call them.

use std::path::PathBuf;

use anyhow::{bail, Result};
use latticedb::local::LocalClient;
use latticedb::predict::Predictor;
use latticedb_ipc_types as wire;

use super::Setup;
use crate::c_client::CClient;
use crate::floor::FloorClient;
use crate::setup::{self, Server};
use crate::uds::{self, UdsClient};
use crate::Wait;

/// The transports, in the order of the table; the index is the database's (0: 6D, 1: 2D).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transport {
    Floor,
    Daemon(usize),
    /// The daemon through the C client's ABI.
    CClient(usize),
    Uds(usize),
    InProcess(usize),
    /// Local mode: this process predicting on the daemon's published snapshot.
    Local(usize),
}

/// Every transport, in the order of the table and of the first round.
pub const TRANSPORTS: [Transport; 11] = [
    Transport::Floor,
    Transport::Daemon(0),
    Transport::CClient(0),
    Transport::Uds(0),
    Transport::InProcess(0),
    Transport::Local(0),
    Transport::Daemon(1),
    Transport::CClient(1),
    Transport::Uds(1),
    Transport::InProcess(1),
    Transport::Local(1),
];

impl Transport {
    /// The transport's name in the table, the JSON and the picture.
    pub fn key(self) -> String {
        let d = |i: usize| if i == 0 { "6d" } else { "2d" };
        match self {
            Transport::Floor => "floor".into(),
            Transport::Daemon(i) => format!("daemon_{}", d(i)),
            Transport::CClient(i) => format!("c_client_{}", d(i)),
            Transport::Uds(i) => format!("uds_{}", d(i)),
            Transport::InProcess(i) => format!("in_process_{}", d(i)),
            Transport::Local(i) => format!("local_{}", d(i)),
        }
    }
}

/// The three servers of one wait mode, each a child process of this binary.
pub struct Servers {
    daemon: Server,
    floor: Server,
    uds: Server,
    /// The floor's service name.
    floor_name: String,
    /// The Unix-socket server's socket.
    socket: PathBuf,
}

impl Servers {
    /// Starts the daemon serving both databases, the floor and the Unix-socket server serving
    /// them too, all pinned to the servers' core when pinning is done.
    pub fn start(wait: Wait, setup: &Setup) -> Result<Servers> {
        let pin = setup.pinning.server_core();
        let files = setup.links.files();
        let mut daemon_args = setup::server_args("serve-daemon", wait, pin);
        daemon_args.extend(files.iter().cloned());
        let floor_name = format!("{}-{}", setup.links.names[0], wait.name());
        let mut floor_args = setup::server_args("serve-floor", wait, pin);
        floor_args.extend(["--name".into(), floor_name.clone()]);
        let socket = setup
            .links
            .dir
            .path()
            .join(format!("uds-{}.sock", wait.name()));
        let mut uds_args = setup::server_args("serve-uds", wait, pin);
        uds_args.extend(["--socket".into(), socket.display().to_string()]);
        uds_args.extend(files);
        Ok(Servers {
            daemon: Server::start("daemon", &daemon_args)?,
            floor: Server::start("floor", &floor_args)?,
            uds: Server::start("uds", &uds_args)?,
            floor_name,
            socket,
        })
    }

    /// The server that answers `t`; none for the in-process call.
    pub fn serving(&self, t: Transport) -> Option<&Server> {
        match t {
            Transport::Floor => Some(&self.floor),
            Transport::Daemon(_) | Transport::CClient(_) => Some(&self.daemon),
            Transport::Uds(_) => Some(&self.uds),
            Transport::InProcess(_) | Transport::Local(_) => None,
        }
    }

    /// Suspends every server (SIGSTOP).
    pub fn pause_all(&self) {
        for s in [&self.daemon, &self.floor, &self.uds] {
            s.pause();
        }
    }

    /// Resumes every server (SIGCONT).
    pub fn resume_all(&self) {
        for s in [&self.daemon, &self.floor, &self.uds] {
            s.resume();
        }
    }

    /// Fails if a server has exited during the measurement.
    pub fn check_alive(&mut self) -> Result<()> {
        self.daemon.check_alive()?;
        self.floor.check_alive()?;
        self.uds.check_alive()
    }
}

/// A local-mode client of `name`, once it predicts on its own copy of the snapshot.
fn local(name: &str) -> Result<LocalClient> {
    let local = LocalClient::connect(name, setup::CONNECT_TIMEOUT)?;
    if !local.wait_for_snapshot(setup::CONNECT_TIMEOUT) {
        bail!("no published snapshot of {name}: {:?}", local.status());
    }
    Ok(local)
}

/// The same 4096 random errors per database for every transport, and each transport's request
/// for them, built before timing.
pub struct Inputs {
    /// The errors (physical units), 6D first.
    errors: [Vec<Vec<f64>>; 2],
    /// The floor's requests (the 6D ones are sent).
    wire: [Vec<wire::PredictRequest>; 2],
    /// The Unix-socket server's requests.
    uds: [Vec<uds::Request>; 2],
}

/// The number of inputs per database; the blocks go round them.
pub const INPUTS: usize = 4096;

impl Inputs {
    pub fn new(setup: &Setup) -> Inputs {
        let errors = [
            setup::random_errors(&setup.dbs[0], INPUTS, 1),
            setup::random_errors(&setup.dbs[1], INPUTS, 2),
        ];
        let wire = [0, 1].map(|i| errors[i].iter().map(|e| wire_request(e)).collect());
        let uds = [0, 1].map(|i| {
            errors[i]
                .iter()
                .map(|e| uds::Request {
                    database: i as u32,
                    error: e.clone(),
                })
                .collect()
        });
        Inputs { errors, wire, uds }
    }
}

/// The daemon's wire request for `error`, as the floor receives it.
fn wire_request(e: &[f64]) -> wire::PredictRequest {
    let mut error = [0.0; wire::MAX_DIMS];
    error[..e.len()].copy_from_slice(e);
    wire::PredictRequest {
        layout_version: wire::LAYOUT_VERSION,
        dims: e.len() as u32,
        verdict: wire::verdict::CAUTIOUS,
        reserved: 0,
        error,
    }
}

/// A connected client of every transport, and the predictors of the in-process call.
pub struct Connections<'a> {
    /// The Rust client per database, 6D first.
    clients: [latticedb_client::Client; 2],
    /// The C client per database.
    c_clients: [CClient; 2],
    floor: FloorClient,
    uds: UdsClient,
    predictors: [Predictor<'a>; 2],
    /// Local-mode clients per database.
    local: [LocalClient; 2],
    /// The in-process call's output buffers.
    e_y: [Vec<f64>; 2],
}

impl<'a> Connections<'a> {
    /// Connects to every server of `servers`, waiting for each to come up.
    pub fn open(setup: &'a Setup, servers: &Servers, wait: Wait) -> Result<Connections<'a>> {
        let names = &setup.links.names;
        let timeout = setup::CONNECT_TIMEOUT;
        Ok(Connections {
            clients: [setup::connect(&names[0])?, setup::connect(&names[1])?],
            c_clients: [
                CClient::connect(&names[0], timeout)?,
                CClient::connect(&names[1], timeout)?,
            ],
            floor: FloorClient::connect(&servers.floor_name, wait)?,
            uds: UdsClient::connect(&servers.socket, wait)?,
            predictors: [Predictor::new(&setup.dbs[0]), Predictor::new(&setup.dbs[1])],
            local: [local(&names[0])?, local(&names[1])?],
            e_y: [
                vec![0.0; setup.dbs[0].output_dims()],
                vec![0.0; setup.dbs[1].output_dims()],
            ],
        })
    }

    /// Checks that every transport answers the first 200 inputs of each database with the
    /// in-process prediction's bits (a check, not a measurement).
    pub fn check_agreement(&mut self, inputs: &Inputs) -> Result<()> {
        for i in 0..2 {
            let mut e_y = vec![0.0; self.e_y[i].len()];
            for (e, request) in inputs.errors[i].iter().zip(&inputs.uds[i]).take(200) {
                let local = self.predictors[i].predict_into(e, &mut e_y)?;
                let served = self.clients[i].predict(e)?;
                let over_c = self.c_clients[i].predict(e)?;
                let over_uds = self.uds.call(request)?;
                let locally = self.local[i].predict(e)?;
                let mut local_e_y = vec![0.0; e_y.len()];
                let fastest = self.local[i].predict_into(e, &mut local_e_y)?;
                if format!("{locally:?}") != format!("{served:?}")
                    || format!("{fastest:?}") != format!("{local:?}")
                    || local_e_y
                        .iter()
                        .zip(&e_y)
                        .any(|(a, b)| a.to_bits() != b.to_bits())
                {
                    bail!("the local mode disagrees with the daemon for {e:?}");
                }
                let margin = local.margin_lattice_units.to_bits();
                if served.margin_lattice_units.to_bits() != margin
                    || over_uds.margin_lattice_units.to_bits() != margin
                    || over_c.margin_lattice_units.to_bits() != margin
                    || over_c.e_y[..e_y.len()]
                        .iter()
                        .zip(&e_y)
                        .any(|(a, b)| a.to_bits() != b.to_bits())
                {
                    bail!("the transports disagree on the prediction for {e:?}");
                }
            }
        }
        Ok(())
    }

    /// One round trip of transport `t` (or one in-process call) with input `j`, its answer
    /// kept from the optimiser. Inlined so that the timed loop around it is the whole cost.
    #[inline(always)]
    pub fn call(&mut self, t: Transport, inputs: &Inputs, j: usize) -> Result<()> {
        match t {
            Transport::Floor => {
                std::hint::black_box(self.floor.call(&inputs.wire[0][j])?);
            }
            Transport::Daemon(i) => {
                std::hint::black_box(self.clients[i].predict(&inputs.errors[i][j])?);
            }
            Transport::CClient(i) => {
                std::hint::black_box(self.c_clients[i].predict(&inputs.errors[i][j])?);
            }
            Transport::Uds(i) => {
                std::hint::black_box(self.uds.call(&inputs.uds[i][j])?);
            }
            Transport::InProcess(i) => {
                std::hint::black_box(
                    self.predictors[i].predict_into(&inputs.errors[i][j], &mut self.e_y[i])?,
                );
            }
            Transport::Local(i) => {
                std::hint::black_box(
                    self.local[i].predict_into(&inputs.errors[i][j], &mut self.e_y[i])?,
                );
            }
        }
        Ok(())
    }
}
