//! The report of `throughput` as tables, one per measurement, read from its JSON so that the
//! tables and `--json` never disagree.

use serde_json::Value;

/// Every measurement's table, in the order they are measured.
pub fn print(out: &Value) {
    print_batches(out);
    print_probabilities(&out["success_probability"]);
    print_precision(&out["probability_to_standard_error"]);
    print_clients(&out["concurrent_clients"]);
    print_build(&out["build"]);
}

/// The rows of a JSON array (none when it is not one).
fn rows(v: &Value) -> impl Iterator<Item = &Value> {
    v.as_array().into_iter().flatten()
}

/// A number of the report, 0 when it is missing.
fn number(v: &Value) -> f64 {
    v.as_f64().unwrap_or(0.0)
}

fn print_batches(out: &Value) {
    println!(
        "batch predict through the daemon (6D, {} directions)",
        out["database"]["directions"]
    );
    println!(
        "  {:>6} {:>14} {:>12}",
        "batch", "predictions/s", "us/batch"
    );
    let b = &out["batch_predict"];
    for row in rows(&b["daemon"]) {
        println!(
            "  {:>6} {:>14.0} {:>12.1}",
            row["batch"],
            number(&row["predictions_per_s"]),
            number(&row["us_per_batch"])
        );
    }
    println!(
        "  in process (predict_batch): {:.0}/s on 1 thread, {:.0}/s on {} threads; one \
         predict_into per error: {:.0}/s on 1 thread; local-mode batches of 1024: {:.0}/s on 1 \
         thread",
        number(&b["in_process_1_thread_per_s"]),
        number(&b["in_process_all_threads_per_s"]),
        out["threads"],
        number(&b["in_process_single_calls_1_thread_per_s"]),
        number(&b["local_batch_1024_1_thread_per_s"]),
    );
}

fn print_probabilities(probability: &Value) {
    println!("\nsuccess probability (6D Gaussian, in process)");
    for (k, v) in probability.as_object().into_iter().flatten() {
        println!(
            "  {:<12} {:>10} samples  {:>12.0} evaluations/s  {:>12.0} per core  {:.3} s",
            k,
            v["samples"],
            number(&v["evaluations_per_s"]),
            number(&v["evaluations_per_s_per_core"]),
            number(&v["elapsed_s"])
        );
    }
}

fn print_precision(p: &Value) {
    println!(
        "\nsuccess probability to a standard error of {} (6D Gaussian, smooth; one in-process \
         prediction: {:.0} ns)",
        p["standard_error_asked"],
        number(&p["in_process_prediction_ns"])
    );
    for way in ["in_process", "daemon"] {
        let v = &p[way];
        println!(
            "  {:<11} {:>6} directions  {:.4} s  = {:>8.0} predictions  (p {:.4}, se {:.5})",
            way,
            v["directions"],
            number(&v["elapsed_s"]),
            number(&v["in_predictions"]),
            number(&v["probability"]),
            number(&v["standard_error"])
        );
    }
}

fn print_clients(concurrent: &Value) {
    println!(
        "\nconcurrent clients (one thread each, a request every {} us)",
        concurrent["period_us"]
    );
    println!(
        "  {:>7} {:>9} {:>9} {:>9} {:>10} {:>11}",
        "clients", "p50 us", "p99 us", "p99.9 us", "requests", "p99 ratio"
    );
    for row in rows(&concurrent["levels"]) {
        let latency = &row["latency"];
        println!(
            "  {:>7} {:>9.1} {:>9.1} {:>9.1} {:>10} {:>11.2}",
            row["clients"],
            number(&latency["p50_us"]),
            number(&latency["p99_us"]),
            number(&latency["p999_us"]),
            latency["count"],
            number(&row["p99_ratio_to_single"])
        );
    }
}

fn print_build(build: &Value) {
    println!("\ndatabase build (Rapier episodes, 6D pose errors)");
    for row in rows(build) {
        println!(
            "  {:<6} {} thread(s): {:>7.1} episodes/s ({} episodes)",
            row["subtask"].as_str().unwrap_or(""),
            row["threads"],
            number(&row["episodes_per_s"]),
            row["episodes"]
        );
    }
}
