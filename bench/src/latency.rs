//! `latency`: round trips of predict requests from this process to the daemon, interleaved
//! block by block with the transport floor, the Unix-socket alternative and the in-process
//! call, in both wait modes. Servers not being measured are suspended (SIGSTOP) so that spinning
//! servers never compete for the two cores.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use hdrhistogram::Histogram;
use latticedb::db::Database;
use latticedb::predict::Predictor;
use latticedb_ipc_types as wire;
use serde_json::{json, Value};

use crate::c_client::CClient;
use crate::floor::FloorClient;
use crate::report::{self, Curve, Summary, Target};
use crate::setup::{self, Pinning, Server};
use crate::uds::{self, UdsClient};
use crate::Wait;

/// Options of `latency`.
#[derive(Debug, clap::Args)]
pub struct LatencyArgs {
    /// A short run (under a minute): fewer rounds and smaller blocks.
    #[arg(long)]
    pub quick: bool,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Only this wait mode (default: both).
    #[arg(long, value_enum)]
    pub wait: Option<Wait>,
    /// Interleaved rounds (each measures every transport once; the first is warm-up).
    #[arg(long)]
    pub rounds: Option<usize>,
    /// Timed round trips per transport per round.
    #[arg(long)]
    pub block: Option<usize>,
    /// The 6D database (default: a 6D/1004 star database built once into target/bench).
    #[arg(long)]
    pub db6: Option<PathBuf>,
    /// The 2D database (default: data/grasp-2d-12.ldb).
    #[arg(long)]
    pub db2: Option<PathBuf>,
    /// Do not pin the client and the servers to separate cores.
    #[arg(long)]
    pub no_pin: bool,
    /// Where the CDF picture goes (default: target/bench/latency.{png,svg}).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// The transports, in the order of the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Transport {
    Floor,
    Daemon(usize),
    /// The daemon through the C client's ABI.
    CClient(usize),
    Uds(usize),
    InProcess(usize),
}

impl Transport {
    fn key(self) -> String {
        let d = |i: usize| if i == 0 { "6d" } else { "2d" };
        match self {
            Transport::Floor => "floor".into(),
            Transport::Daemon(i) => format!("daemon_{}", d(i)),
            Transport::CClient(i) => format!("c_client_{}", d(i)),
            Transport::Uds(i) => format!("uds_{}", d(i)),
            Transport::InProcess(i) => format!("in_process_{}", d(i)),
        }
    }
}

struct Links {
    names: [String; 2],
    dir: tempfile_lite::Dir,
}

/// Service names unique to this run: the databases are linked into a private directory under
/// per-run stems (the daemon serves a file under its stem).
fn link_databases(files: [&Path; 2]) -> Result<Links> {
    let dir = tempfile_lite::Dir::new("latticedb-bench")?;
    let pid = std::process::id();
    let names = [format!("bench{pid}-6d"), format!("bench{pid}-2d")];
    for (file, name) in files.iter().zip(&names) {
        let target =
            std::fs::canonicalize(file).with_context(|| format!("database {}", file.display()))?;
        std::os::unix::fs::symlink(&target, dir.path().join(format!("{name}.ldb")))?;
    }
    Ok(Links { names, dir })
}

/// Minimal private temporary directory, removed on drop.
mod tempfile_lite {
    use std::path::{Path, PathBuf};

    pub struct Dir(PathBuf);

    impl Dir {
        pub fn new(prefix: &str) -> std::io::Result<Dir> {
            let nanos = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.subsec_nanos())
                .unwrap_or(0);
            let path =
                std::env::temp_dir().join(format!("{prefix}-{}-{nanos}", std::process::id()));
            std::fs::create_dir_all(&path)?;
            Ok(Dir(path))
        }

        pub fn path(&self) -> &Path {
            &self.0
        }
    }

    impl Drop for Dir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// Runs `latency`.
pub fn run(args: &LatencyArgs) -> Result<()> {
    let pinning = Pinning::detect(args.no_pin);
    let db6 = setup::database_6d(args.db6.as_deref())?;
    let db2 = setup::database_2d(args.db2.as_deref());
    let dbs = [
        Database::open(&db6).with_context(|| format!("opening {}", db6.display()))?,
        Database::open(&db2).with_context(|| format!("opening {}", db2.display()))?,
    ];
    if dbs[0].dims() > wire::MAX_DIMS || dbs[1].dims() > wire::MAX_DIMS {
        bail!(
            "the databases must have at most {} error dimensions",
            wire::MAX_DIMS
        );
    }
    let rounds = args
        .rounds
        .unwrap_or(if args.quick { 8 } else { 40 })
        .max(1);
    let block = args
        .block
        .unwrap_or(if args.quick { 1000 } else { 5000 })
        .max(10);
    let links = link_databases([&db6, &db2])?;
    let modes: Vec<Wait> = match args.wait {
        Some(w) => vec![w],
        None => vec![Wait::Spin, Wait::Events],
    };
    let mut results = serde_json::Map::new();
    let mut panels = Vec::new();
    let mut tables = Vec::new();
    for wait in modes {
        let (value, curves, rows) = measure_mode(wait, &dbs, &links, pinning, rounds, block)?;
        results.insert(wait.name().to_string(), value);
        panels.push((format!("{} mode", wait.name()), curves));
        tables.push((wait, rows));
    }
    let stem = args
        .out
        .clone()
        .unwrap_or_else(|| setup::cache_dir().join("latency"));
    let pictures = report::cdf_picture(&stem, &panels)?;
    let describe = |db: &Database, path: &Path| {
        json!({
            "path": path.display().to_string(),
            "subtask": db.metadata().subtask,
            "dims": db.dims(),
            "directions": db.direction_count(),
        })
    };
    let ratio = |mode: &str, key: &str| {
        results
            .get(mode)
            .and_then(|m| m[key].as_f64())
            .unwrap_or(f64::NAN)
    };
    let mut targets = Vec::new();
    if results.contains_key("spin") {
        targets.push(Target::at_most(
            "spin: daemon p50 / floor p50 (6D)",
            ratio("spin", "p50_ratio_to_floor"),
            1.3,
        ));
        targets.push(Target::at_most(
            "spin: daemon p50 / floor p50 (2D)",
            results["spin"]["2d"]["p50_ratio_to_floor"]
                .as_f64()
                .unwrap_or(f64::NAN),
            1.3,
        ));
        targets.push(Target::at_most(
            "spin: daemon p99.9 / its p50 (6D)",
            ratio("spin", "p999_ratio_to_p50"),
            5.0,
        ));
        targets.push(Target::at_least(
            "spin: UDS p50 / daemon p50 (6D)",
            ratio("spin", "uds_p50_ratio"),
            1.5,
        ));
    }
    if results.contains_key("events") {
        targets.push(Target::at_most(
            "events: daemon p50 / floor p50 (6D)",
            ratio("events", "p50_ratio_to_floor"),
            1.3,
        ));
        targets.push(Target::at_most(
            "events: daemon p50 / floor p50 (2D)",
            results["events"]["2d"]["p50_ratio_to_floor"]
                .as_f64()
                .unwrap_or(f64::NAN),
            1.3,
        ));
        targets.push(Target::at_least(
            "events: UDS p50 / daemon p50 (6D)",
            ratio("events", "uds_p50_ratio"),
            1.5,
        ));
    }
    for mode in ["spin", "events"] {
        if results.contains_key(mode) {
            targets.push(Target::at_most(
                &format!("{mode}: C client p50 / Rust client p50 (6D)"),
                ratio(mode, "c_client_p50_ratio"),
                1.1,
            ));
        }
    }
    let out = json!({
        "command": "latency",
        "unix_time_s": std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0),
        "quick": args.quick,
        // Counted before pinning: asked now, the pinned client thread would see one core.
        "cores": pinning.cores,
        "pinned": pinning.enabled,
        "client_core": pinning.client,
        "server_core": pinning.server,
        "rounds": rounds,
        "warm_up_rounds": 1,
        "block": block,
        "databases": {"6d": describe(&dbs[0], &db6), "2d": describe(&dbs[1], &db2)},
        "modes": results,
        "pictures": pictures.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        "targets": targets,
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "predict round trips, {} rounds x {block} per transport (first round warm-up), pinned: {}",
            rounds,
            if pinning.enabled {
                format!("client core {}, servers core {}", pinning.client, pinning.server)
            } else {
                "no".to_string()
            }
        );
        for (wait, rows) in &tables {
            report::print_table(&format!("\n{} mode", wait.name()), rows);
            let m = &out["modes"][wait.name()];
            let f = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
            println!(
                "  daemon/floor p50 {:.2} (2D {:.2}); (daemon - in-process)/floor p50 {:.2} (2D {:.2})",
                f(&m["p50_ratio_to_floor"]),
                f(&m["2d"]["p50_ratio_to_floor"]),
                f(&m["overhead_p50_ratio_to_floor"]),
                f(&m["2d"]["overhead_p50_ratio_to_floor"]),
            );
            println!(
                "  UDS/daemon p50 {:.2} (2D {:.2}); daemon p99.9/p50 {:.2} (floor {:.2})",
                f(&m["uds_p50_ratio"]),
                f(&m["2d"]["uds_p50_ratio"]),
                f(&m["p999_ratio_to_p50"]),
                f(&m["floor_p999_ratio_to_p50"]),
            );
            println!(
                "  C client/Rust client p50 {:.3} (2D {:.3})",
                f(&m["c_client_p50_ratio"]),
                f(&m["2d"]["c_client_p50_ratio"]),
            );
        }
        report::print_targets(&targets);
        println!(
            "\npictures: {}",
            pictures
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    Ok(())
}

type ModeResult = (Value, Vec<Curve>, Vec<(String, Summary)>);

fn measure_mode(
    wait: Wait,
    dbs: &[Database; 2],
    links: &Links,
    pinning: Pinning,
    rounds: usize,
    block: usize,
) -> Result<ModeResult> {
    let pin_arg = |args: &mut Vec<String>| {
        if pinning.enabled {
            args.push("--pin".into());
            args.push(pinning.server.to_string());
        }
    };
    let files: Vec<String> = links
        .names
        .iter()
        .map(|n| {
            links
                .dir
                .path()
                .join(format!("{n}.ldb"))
                .display()
                .to_string()
        })
        .collect();
    let mut daemon_args = vec!["serve-daemon".into(), "--wait".into(), wait.name().into()];
    pin_arg(&mut daemon_args);
    daemon_args.extend(files.iter().cloned());
    let floor_name = format!("{}-{}", links.names[0], wait.name());
    let mut floor_args = vec![
        "serve-floor".into(),
        "--wait".into(),
        wait.name().into(),
        "--name".into(),
        floor_name.clone(),
    ];
    pin_arg(&mut floor_args);
    let socket = links.dir.path().join(format!("uds-{}.sock", wait.name()));
    let mut uds_args = vec![
        "serve-uds".into(),
        "--wait".into(),
        wait.name().into(),
        "--socket".into(),
        socket.display().to_string(),
    ];
    pin_arg(&mut uds_args);
    uds_args.extend(files.iter().cloned());

    let mut daemon = Server::start("daemon", &daemon_args)?;
    let mut floor = Server::start("floor", &floor_args)?;
    let mut uds_server = Server::start("uds", &uds_args)?;
    let timeout = Duration::from_secs(30);
    let clients = [
        latticedb_client::Client::connect_with_timeout(&links.names[0], timeout)?,
        latticedb_client::Client::connect_with_timeout(&links.names[1], timeout)?,
    ];
    let c_clients = [
        CClient::connect(&links.names[0], timeout)?,
        CClient::connect(&links.names[1], timeout)?,
    ];
    let floor_client = FloorClient::connect(&floor_name, wait)?;
    let mut uds_client = UdsClient::connect(&socket, wait)?;
    let predictors = [Predictor::new(&dbs[0]), Predictor::new(&dbs[1])];
    // Pin only now: the connections above are made; the timed loops run on the client core.
    pinning.pin_client();

    let errors = [
        setup::random_errors(&dbs[0], 4096, 1),
        setup::random_errors(&dbs[1], 4096, 2),
    ];
    let wire_requests: [Vec<wire::PredictRequest>; 2] = [0, 1].map(|i| {
        errors[i]
            .iter()
            .map(|e| {
                let mut error = [0.0; wire::MAX_DIMS];
                error[..e.len()].copy_from_slice(e);
                wire::PredictRequest {
                    layout_version: wire::LAYOUT_VERSION,
                    dims: e.len() as u32,
                    error,
                }
            })
            .collect()
    });
    let uds_requests: [Vec<uds::Request>; 2] = [0, 1].map(|i| {
        errors[i]
            .iter()
            .map(|e| uds::Request {
                database: i as u32,
                error: e.clone(),
            })
            .collect()
    });

    // Every transport answers the same question the same way (a check, not a measurement).
    for i in 0..2 {
        let mut e_y = vec![0.0; dbs[i].output_dims()];
        for e in errors[i].iter().take(200) {
            let local = predictors[i].predict_into(e, &mut e_y)?;
            let served = clients[i].predict(e)?;
            let over_c = c_clients[i].predict(e)?;
            let over_uds = uds_client.call(&uds::Request {
                database: i as u32,
                error: e.clone(),
            })?;
            if served.margin_lattice_units.to_bits() != local.margin_lattice_units.to_bits()
                || over_uds.margin_lattice_units.to_bits() != local.margin_lattice_units.to_bits()
                || over_c.margin_lattice_units.to_bits() != local.margin_lattice_units.to_bits()
                || over_c.e_y[..e_y.len()]
                    .iter()
                    .zip(&e_y)
                    .any(|(a, b)| a.to_bits() != b.to_bits())
            {
                bail!("the transports disagree on the prediction for {e:?}");
            }
        }
    }

    let transports = [
        Transport::Floor,
        Transport::Daemon(0),
        Transport::CClient(0),
        Transport::Uds(0),
        Transport::InProcess(0),
        Transport::Daemon(1),
        Transport::CClient(1),
        Transport::Uds(1),
        Transport::InProcess(1),
    ];
    let mut histograms: Vec<Histogram<u64>> =
        transports.iter().map(|_| report::histogram()).collect();
    let servers_of = |t: Transport| match t {
        Transport::Floor => Some(1),
        Transport::Daemon(_) | Transport::CClient(_) => Some(0),
        Transport::Uds(_) => Some(2),
        Transport::InProcess(_) => None,
    };
    let servers = [&daemon, &floor, &uds_server];
    for s in &servers {
        s.pause();
    }
    let mut cursor = 0usize;
    let mut e_y = [
        vec![0.0; dbs[0].output_dims()],
        vec![0.0; dbs[1].output_dims()],
    ];
    for round in 0..=rounds {
        for step in 0..transports.len() {
            let ti = (step + round) % transports.len();
            let t = transports[ti];
            if let Some(s) = servers_of(t) {
                servers[s].resume();
            }
            // Warm-up calls after a resume are not timed.
            let warm = 100.min(block);
            for n in 0..warm + block {
                let j = (cursor + n) % 4096;
                let started = Instant::now();
                match t {
                    Transport::Floor => {
                        std::hint::black_box(floor_client.call(&wire_requests[0][j])?);
                    }
                    Transport::Daemon(i) => {
                        std::hint::black_box(clients[i].predict(&errors[i][j])?);
                    }
                    Transport::CClient(i) => {
                        std::hint::black_box(c_clients[i].predict(&errors[i][j])?);
                    }
                    Transport::Uds(i) => {
                        std::hint::black_box(uds_client.call(&uds_requests[i][j])?);
                    }
                    Transport::InProcess(i) => {
                        std::hint::black_box(
                            predictors[i].predict_into(&errors[i][j], &mut e_y[i])?,
                        );
                    }
                }
                let ns = started.elapsed().as_nanos() as u64;
                if round > 0 && n >= warm {
                    histograms[ti].record(ns.max(1))?;
                }
            }
            cursor += block;
            if let Some(s) = servers_of(t) {
                servers[s].pause();
            }
        }
    }
    for s in &servers {
        s.resume();
    }
    daemon.check_alive()?;
    floor.check_alive()?;
    uds_server.check_alive()?;
    drop(clients);
    drop(c_clients);

    let summaries: Vec<Summary> = histograms.iter().map(Summary::of).collect();
    let by = |t: Transport| summaries[transports.iter().position(|&x| x == t).unwrap()];
    let mut per_transport = serde_json::Map::new();
    for (t, s) in transports.iter().zip(&summaries) {
        per_transport.insert(t.key(), serde_json::to_value(s)?);
    }
    let ratios = |i: usize| {
        json!({
            "p50_ratio_to_floor": by(Transport::Daemon(i)).p50_us / by(Transport::Floor).p50_us,
            "uds_p50_ratio": by(Transport::Uds(i)).p50_us / by(Transport::Daemon(i)).p50_us,
            "p999_ratio_to_p50": by(Transport::Daemon(i)).p999_us / by(Transport::Daemon(i)).p50_us,
            "c_client_p50_ratio": by(Transport::CClient(i)).p50_us / by(Transport::Daemon(i)).p50_us,
            // What the daemon adds beyond the prediction itself, relative to the floor.
            "overhead_p50_ratio_to_floor": (by(Transport::Daemon(i)).p50_us - by(Transport::InProcess(i)).p50_us) / by(Transport::Floor).p50_us,
        })
    };
    let r6 = ratios(0);
    let value = json!({
        "transports": per_transport,
        "p50_ratio_to_floor": r6["p50_ratio_to_floor"],
        "uds_p50_ratio": r6["uds_p50_ratio"],
        "p999_ratio_to_p50": r6["p999_ratio_to_p50"],
        "overhead_p50_ratio_to_floor": r6["overhead_p50_ratio_to_floor"],
        "c_client_p50_ratio": r6["c_client_p50_ratio"],
        "floor_p999_ratio_to_p50": by(Transport::Floor).p999_us / by(Transport::Floor).p50_us,
        "2d": ratios(1),
    });
    let curves = transports
        .iter()
        .zip(&histograms)
        .map(|(t, h)| Curve::of(&t.key(), h))
        .collect();
    let rows = transports
        .iter()
        .zip(&summaries)
        .map(|(t, s)| (t.key(), *s))
        .collect();
    Ok((value, curves, rows))
}
