//! `memory`: a gauge of the host, not of latticedb. A dependent-load pointer chase through one
//! random cycle of cache lines, at working sets from 64 KB to 64 MB: the time per step is the
//! latency of the level of the memory hierarchy that holds that much.
//!
//! Why it is here: a 6D query reads a few cell records that no other query of a random batch
//! shares, so its time depends on whether the 7 MB database stays in a cache. On a shared VM
//! that is not what `lscpu` says but what the neighbours leave; figures of different runs are
//! comparable only with this beside them (bench/README.md).

use std::time::Instant;

use anyhow::Result;
use clap::Args;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::json;

#[derive(Args)]
pub struct MemoryArgs {
    /// A short run (fewer steps per size).
    #[arg(long)]
    pub quick: bool,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// Bytes per element of the chase: one cache line, so that every step is one line.
const LINE: usize = 64;

/// Slots of [`LINE`] bytes of which slot `i` starts at element `i * STRIDE`.
const STRIDE: usize = LINE / std::mem::size_of::<usize>();

/// One random cycle through `n` line-sized slots: the first element of each slot holds the
/// element index of the next slot, so following it from 0 visits every slot once before it
/// returns (a random order defeats the prefetchers; a single cycle, the short loops a random
/// permutation would have).
fn cycle(n: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(1));
    let mut next = vec![0usize; n * STRIDE];
    for w in 0..n {
        next[order[w] * STRIDE] = order[(w + 1) % n] * STRIDE;
    }
    next
}

/// Nanoseconds per dependent load through a random cycle over `bytes` of memory.
fn chase(bytes: usize, steps: usize) -> f64 {
    let n = (bytes / LINE).max(2);
    let next = cycle(n);
    let mut at = 0usize;
    for _ in 0..steps.min(4 * n) {
        at = next[at];
    }
    let started = Instant::now();
    for _ in 0..steps {
        at = next[at];
    }
    let elapsed = started.elapsed();
    std::hint::black_box(at);
    elapsed.as_secs_f64() * 1e9 / steps as f64
}

pub fn run(args: &MemoryArgs) -> Result<()> {
    let steps = if args.quick { 1_000_000 } else { 5_000_000 };
    let sizes_kib: Vec<usize> = (6..=16).map(|p| 1usize << p).collect();
    let rows: Vec<(usize, f64)> = sizes_kib
        .iter()
        .map(|&kib| (kib, chase(kib * 1024, steps)))
        .collect();
    if args.json {
        let out = json!({
            "command": "memory",
            "steps": steps,
            "chase": rows
                .iter()
                .map(|&(kib, ns)| json!({"working_set_kib": kib, "ns_per_load": ns}))
                .collect::<Vec<_>>(),
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!("dependent loads through a random cycle of cache lines ({steps} steps each)");
        println!("{:>14}  {:>10}", "working set", "ns/load");
        for (kib, ns) in rows {
            println!("{:>11} KB  {:>10.1}", kib, ns);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_chase_is_one_cycle_through_every_line() {
        for n in [2, 3, 64, 1000] {
            let next = cycle(n);
            let mut seen = vec![false; n];
            let mut at = 0;
            for _ in 0..n {
                assert_eq!(at % STRIDE, 0, "a step lands at the start of a line");
                assert!(
                    !seen[at / STRIDE],
                    "slot {} visited twice (n = {n})",
                    at / STRIDE
                );
                seen[at / STRIDE] = true;
                at = next[at];
            }
            assert_eq!(at, 0, "the cycle closes after n steps (n = {n})");
            assert!(seen.iter().all(|&s| s));
        }
    }
}
