//! What `latency` reports: each mode's percentiles and ratios, the targets, the CDF picture, as
//! JSON or as tables.

use std::path::Path;

use anyhow::Result;
use hdrhistogram::Histogram;
use latticedb::db::Database;
use serde_json::{json, Map, Value};

use super::transports::{Transport, TRANSPORTS};
use super::{LatencyArgs, Setup};
use crate::report::{self, Curve, Summary, Target};
use crate::Wait;

/// One wait mode's figures: a histogram and its summary per transport, in [`TRANSPORTS`] order.
pub struct ModeFigures {
    histograms: Vec<Histogram<u64>>,
    summaries: Vec<Summary>,
}

impl ModeFigures {
    pub fn new(histograms: Vec<Histogram<u64>>) -> ModeFigures {
        let summaries = histograms.iter().map(Summary::of).collect();
        ModeFigures {
            histograms,
            summaries,
        }
    }

    /// The summary of transport `t`.
    fn of(&self, t: Transport) -> Summary {
        self.summaries[TRANSPORTS.iter().position(|&x| x == t).unwrap()]
    }

    /// The ratios of database `i` (0: 6D, 1: 2D), each over the figure it is compared to.
    fn ratios(&self, i: usize) -> Value {
        let daemon = self.of(Transport::Daemon(i));
        let floor = self.of(Transport::Floor);
        json!({
            "p50_ratio_to_floor": daemon.p50_us / floor.p50_us,
            "uds_p50_ratio": self.of(Transport::Uds(i)).p50_us / daemon.p50_us,
            "p999_ratio_to_p50": daemon.p999_us / daemon.p50_us,
            "c_client_p50_ratio": self.of(Transport::CClient(i)).p50_us / daemon.p50_us,
            "local_p50_ratio_to_in_process":
                self.of(Transport::Local(i)).p50_us / self.of(Transport::InProcess(i)).p50_us,
            "local_p50_ratio_to_floor": self.of(Transport::Local(i)).p50_us / floor.p50_us,
            // What the daemon adds beyond the prediction itself, relative to the floor.
            "overhead_p50_ratio_to_floor":
                (daemon.p50_us - self.of(Transport::InProcess(i)).p50_us) / floor.p50_us,
        })
    }

    /// The mode's JSON: every transport's percentiles, the 6D ratios, the 2D ones under `2d`.
    fn json(&self) -> Result<Value> {
        let mut per_transport = Map::new();
        for (t, s) in TRANSPORTS.iter().zip(&self.summaries) {
            per_transport.insert(t.key(), serde_json::to_value(s)?);
        }
        let floor = self.of(Transport::Floor);
        let mut value = self.ratios(0);
        value["transports"] = Value::Object(per_transport);
        value["floor_p999_ratio_to_p50"] = json!(floor.p999_us / floor.p50_us);
        value["2d"] = self.ratios(1);
        Ok(value)
    }

    /// The CDF of every transport, for the picture.
    fn curves(&self) -> Vec<Curve> {
        TRANSPORTS
            .iter()
            .zip(&self.histograms)
            .map(|(t, h)| Curve::of(&t.key(), h))
            .collect()
    }

    /// The rows of the table.
    fn rows(&self) -> Vec<(String, Summary)> {
        TRANSPORTS
            .iter()
            .zip(&self.summaries)
            .map(|(t, s)| (t.key(), *s))
            .collect()
    }
}

/// Draws the picture and prints the report of the measured `modes`.
pub fn report(
    args: &LatencyArgs,
    setup: &Setup,
    modes: &[(Wait, ModeFigures)],
    stem: &Path,
) -> Result<()> {
    let mut results = Map::new();
    for (wait, figures) in modes {
        results.insert(wait.name().to_string(), figures.json()?);
    }
    let panels: Vec<(String, Vec<Curve>)> = modes
        .iter()
        .map(|(wait, figures)| (format!("{} mode", wait.name()), figures.curves()))
        .collect();
    let pictures = report::cdf_picture(stem, &panels)?;
    let targets = targets(&results);
    let out = json!({
        "command": "latency",
        "unix_time_s": report::unix_time_s(),
        "quick": args.quick,
        "cores": setup.pinning.cores,
        "pinned": setup.pinning.enabled,
        "client_core": setup.pinning.client,
        "server_core": setup.pinning.server,
        "rounds": setup.rounds,
        "warm_up_rounds": 1,
        "block": setup.block,
        "databases": {
            "6d": describe(&setup.dbs[0], &setup.paths[0]),
            "2d": describe(&setup.dbs[1], &setup.paths[1]),
        },
        "modes": results,
        "pictures": pictures.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        "targets": targets,
    });
    report::emit(args.json, &out, || {
        print_tables(setup, modes, &out["modes"]);
        report::print_targets(&targets);
        println!(
            "\npictures: {}",
            pictures
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
    })
}

/// What the report says of a database.
fn describe(db: &Database, path: &Path) -> Value {
    json!({
        "path": path.display().to_string(),
        "subtask": db.metadata().subtask,
        "dims": db.dims(),
        "directions": db.direction_count(),
    })
}

/// A published target on one figure of each mode.
struct ModeTarget {
    /// The target's name after the mode's.
    name: &'static str,
    /// The figure's place in the mode's JSON.
    figure: &'static [&'static str],
    /// `Target::at_most` or `Target::at_least`.
    bound: fn(&str, f64, f64) -> Target,
    limit: f64,
    /// Whether only the spin mode has it: an events-mode round trip is bimodal (the server is
    /// awake or must be woken), so its tail is the host's wake-ups.
    spin_only: bool,
}

/// Each mode's targets, in the order of the report.
const MODE_TARGETS: [ModeTarget; 8] = [
    ModeTarget {
        name: "local p50 / in-process p50 (6D)",
        figure: &["local_p50_ratio_to_in_process"],
        bound: Target::at_most,
        limit: 1.1,
        spin_only: false,
    },
    ModeTarget {
        name: "local p50 / in-process p50 (2D)",
        figure: &["2d", "local_p50_ratio_to_in_process"],
        bound: Target::at_most,
        limit: 1.1,
        spin_only: false,
    },
    ModeTarget {
        name: "local p50 / floor p50 (6D)",
        figure: &["local_p50_ratio_to_floor"],
        bound: Target::at_most,
        limit: 1.0,
        spin_only: false,
    },
    ModeTarget {
        name: "local p50 / floor p50 (2D)",
        figure: &["2d", "local_p50_ratio_to_floor"],
        bound: Target::at_most,
        limit: 1.0,
        spin_only: false,
    },
    ModeTarget {
        name: "daemon p50 / floor p50 (6D)",
        figure: &["p50_ratio_to_floor"],
        bound: Target::at_most,
        limit: 1.3,
        spin_only: false,
    },
    ModeTarget {
        name: "daemon p50 / floor p50 (2D)",
        figure: &["2d", "p50_ratio_to_floor"],
        bound: Target::at_most,
        limit: 1.3,
        spin_only: false,
    },
    ModeTarget {
        name: "daemon p99.9 / its p50 (6D)",
        figure: &["p999_ratio_to_p50"],
        bound: Target::at_most,
        limit: 5.0,
        spin_only: true,
    },
    ModeTarget {
        name: "UDS p50 / daemon p50 (6D)",
        figure: &["uds_p50_ratio"],
        bound: Target::at_least,
        limit: 1.5,
        spin_only: false,
    },
];

/// The C client's target, after every mode's others.
const C_CLIENT_TARGET: ModeTarget = ModeTarget {
    name: "C client p50 / Rust client p50 (6D)",
    figure: &["c_client_p50_ratio"],
    bound: Target::at_most,
    limit: 1.1,
    spin_only: false,
};

/// The published targets of the measured modes (`results`: each mode's JSON by name).
fn targets(results: &Map<String, Value>) -> Vec<Target> {
    let measured: Vec<&str> = ["spin", "events"]
        .into_iter()
        .filter(|m| results.contains_key(*m))
        .collect();
    let target = |mode: &str, t: &ModeTarget| {
        let value = t
            .figure
            .iter()
            .fold(&results[mode], |v, key| &v[*key])
            .as_f64()
            .unwrap_or(f64::NAN);
        (t.bound)(&format!("{mode}: {}", t.name), value, t.limit)
    };
    let mut targets = Vec::new();
    for &mode in &measured {
        for t in MODE_TARGETS
            .iter()
            .filter(|t| mode == "spin" || !t.spin_only)
        {
            targets.push(target(mode, t));
        }
    }
    for &mode in &measured {
        targets.push(target(mode, &C_CLIENT_TARGET));
    }
    targets
}

/// The tables: the run's sizes, then per mode every transport's percentiles and the ratios
/// (`results`: each mode's JSON by name).
fn print_tables(setup: &Setup, modes: &[(Wait, ModeFigures)], results: &Value) {
    let pinning = setup.pinning;
    println!(
        "predict round trips, {} rounds x {} per transport (first round warm-up), pinned: {}",
        setup.rounds,
        setup.block,
        if pinning.enabled {
            format!(
                "client core {}, servers core {}",
                pinning.client, pinning.server
            )
        } else {
            "no".to_string()
        }
    );
    for (wait, figures) in modes {
        report::print_table(&format!("\n{} mode", wait.name()), &figures.rows());
        let m = &results[wait.name()];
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
}
