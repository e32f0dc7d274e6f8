//! The bench harness runs end to end on a fresh checkout and its JSON carries what
//! bench/README.md promises (no timing is asserted: figures are the harness's output, not a
//! test's verdict).

use std::process::Command;

fn run(args: &[&str]) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_latticedb-bench"))
        .args(args)
        .output()
        .expect("running latticedb-bench");
    assert!(
        out.status.success(),
        "latticedb-bench {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON on stdout")
}

#[test]
fn latency_and_throughput_report_every_figure() {
    let dir = std::env::temp_dir().join(format!("latticedb-bench-smoke-{}", std::process::id()));
    let stem = dir.join("latency");
    let stem = stem.to_str().unwrap();
    let latency = run(&[
        "latency", "--quick", "--json", "--rounds", "1", "--block", "50", "--out", stem,
    ]);
    for mode in ["spin", "events"] {
        check_mode(mode, &latency["modes"][mode]);
    }
    assert_eq!(latency["databases"]["6d"]["directions"], 1004);
    assert_eq!(latency["databases"]["6d"]["dims"], 6);
    // The cores the bench may use, not the one its pinned client thread sees: pinning is done
    // on two cores or more, so a pinned run that reports one counted after pinning.
    let cores = latency["cores"].as_u64().expect("cores");
    assert!(cores >= 1);
    if latency["pinned"] == true {
        assert!(cores >= 2, "pinned, yet {cores} core(s) reported");
    }
    assert!(latency["targets"].as_array().unwrap().len() >= 6);
    for ext in ["png", "svg"] {
        let picture = dir.join(format!("latency.{ext}"));
        assert!(
            std::fs::metadata(&picture)
                .map(|m| m.len() > 1000)
                .unwrap_or(false),
            "{picture:?}"
        );
    }
    check_throughput(&run(&["throughput", "--quick", "--json"]));
    let _ = std::fs::remove_dir_all(&dir);
}

/// One wait mode of the latency report: its ratios, and every transport's figures.
fn check_mode(mode: &str, m: &serde_json::Value) {
    for key in [
        "p50_ratio_to_floor",
        "uds_p50_ratio",
        "p999_ratio_to_p50",
        "c_client_p50_ratio",
    ] {
        let v = m[key]
            .as_f64()
            .unwrap_or_else(|| panic!("{mode}.{key} in {m}"));
        assert!(v.is_finite() && v > 0.0, "{mode}.{key} = {v}");
    }
    for transport in [
        "floor",
        "daemon_6d",
        "c_client_6d",
        "uds_6d",
        "in_process_6d",
        "daemon_2d",
        "c_client_2d",
    ] {
        let t = &m["transports"][transport];
        // 50 timed round trips per round, one measured round.
        assert_eq!(t["count"], 50, "{mode}.{transport}: {t}");
        let (min, p50, max) = (
            t["min_us"].as_f64().unwrap(),
            t["p50_us"].as_f64().unwrap(),
            t["max_us"].as_f64().unwrap(),
        );
        assert!(
            0.0 < min && min <= p50 && p50 <= max,
            "{mode}.{transport}: {t}"
        );
    }
}

/// The throughput report: every batch row, both estimators, every client level, the builds.
fn check_throughput(throughput: &serde_json::Value) {
    let rows = throughput["batch_predict"]["daemon"].as_array().unwrap();
    assert_eq!(rows.len(), 7);
    assert!(rows
        .iter()
        .all(|r| r["predictions_per_s"].as_f64().unwrap() > 0.0));
    for e in ["qmc", "directional"] {
        let p = &throughput["success_probability"][e];
        assert!(
            p["evaluations"].as_u64().unwrap() >= p["samples"].as_u64().unwrap(),
            "{p}"
        );
    }
    let levels = throughput["concurrent_clients"]["levels"]
        .as_array()
        .unwrap();
    assert_eq!(
        levels
            .iter()
            .map(|l| l["clients"].as_u64().unwrap())
            .collect::<Vec<_>>(),
        [1, 4, 16, 32]
    );
    assert!(levels
        .iter()
        .all(|l| l["latency"]["count"].as_u64().unwrap() > 0));
    assert_eq!(throughput["build"].as_array().unwrap().len(), 4);
}
