//! One wait mode's measurement: its servers started, every transport connected and checked, then
//! the interleaved rounds of timed blocks.

use std::time::Instant;

use anyhow::Result;
use hdrhistogram::Histogram;

use super::report::ModeFigures;
use super::transports::{Connections, Inputs, Servers, Transport, INPUTS, TRANSPORTS};
use super::Setup;
use crate::report;
use crate::Wait;

/// Untimed calls after each switch of transport (fewer when the block is smaller), so that the
/// resumed server and the caches have settled before timing.
const WARM_CALLS: usize = 100;

/// Measures every transport in wait mode `wait`.
pub fn mode(wait: Wait, setup: &Setup) -> Result<ModeFigures> {
    let mut servers = Servers::start(wait, setup)?;
    let mut connections = Connections::open(setup, &servers, wait)?;
    // Pin only now: the connections above are made; the timed loops run on the client core.
    setup.pinning.pin_client();
    let inputs = Inputs::new(setup);
    connections.check_agreement(&inputs)?;
    let histograms = interleave(&mut connections, &servers, &inputs, setup)?;
    servers.check_alive()?;
    // The clients disconnect before their servers are stopped.
    drop(connections);
    Ok(ModeFigures::new(histograms))
}

/// A histogram per transport (in [`TRANSPORTS`] order) of `setup.rounds` rounds after one
/// warm-up round. Each round measures a block of every transport in turn, starting one
/// transport further on than the round before, so that no transport always follows the same
/// one; only the measured transport's server runs, the others are suspended.
fn interleave(
    connections: &mut Connections<'_>,
    servers: &Servers,
    inputs: &Inputs,
    setup: &Setup,
) -> Result<Vec<Histogram<u64>>> {
    let mut histograms: Vec<Histogram<u64>> =
        TRANSPORTS.iter().map(|_| report::histogram()).collect();
    servers.pause_all();
    let mut cursor = 0usize;
    for round in 0..=setup.rounds {
        for step in 0..TRANSPORTS.len() {
            let ti = (step + round) % TRANSPORTS.len();
            let t = TRANSPORTS[ti];
            if let Some(s) = servers.serving(t) {
                s.resume();
            }
            let record = (round > 0).then_some(&mut histograms[ti]);
            time_block(connections, inputs, t, cursor, setup.block, record)?;
            cursor += setup.block;
            if let Some(s) = servers.serving(t) {
                s.pause();
            }
        }
    }
    servers.resume_all();
    Ok(histograms)
}

/// One block of transport `t` from input `cursor` on: the warm-up calls, then `block` calls
/// timed one by one into `record` (none in the warm-up round).
fn time_block(
    connections: &mut Connections<'_>,
    inputs: &Inputs,
    t: Transport,
    cursor: usize,
    block: usize,
    mut record: Option<&mut Histogram<u64>>,
) -> Result<()> {
    let warm = WARM_CALLS.min(block);
    for n in 0..warm + block {
        let j = (cursor + n) % INPUTS;
        let started = Instant::now();
        connections.call(t, inputs, j)?;
        let ns = started.elapsed().as_nanos() as u64;
        if let (Some(h), true) = (record.as_deref_mut(), n >= warm) {
            h.record(ns.max(1))?;
        }
    }
    Ok(())
}
