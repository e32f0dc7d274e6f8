//! [`Client::predict_batch`]: many errors sent as requests of up to
//! [`wire::BATCH_CAPACITY`] each, [`BATCHES_IN_FLIGHT`] of them in flight at once, each waited
//! for the way `wait.rs` chooses.

use std::collections::VecDeque;
use std::time::Instant;

use iceoryx2::prelude::*;
use latticedb_ipc_types::{self as wire, Status};

use crate::connection::Connection;
use crate::error::ipc;
use crate::wait::BatchWait;
use crate::{Client, ClientError, Prediction, RESEND_AFTER};

/// Batch requests one [`Client::predict_batch`] keeps in flight at once (the daemon admits
/// `max_active_requests_per_client`, 4 by default, per service).
pub const BATCHES_IN_FLIGHT: usize = 2;

/// A batch request in flight.
type PendingBatch = iceoryx2::pending_response::PendingResponse<
    ipc::Service,
    wire::BatchRequest,
    (),
    [wire::PredictResponse],
    (),
>;

/// The requests of one [`Client::predict_batch`] sent on one connection and not answered yet,
/// oldest first, each with the moment it was sent.
struct InFlight {
    pending: VecDeque<(PendingBatch, Instant)>,
    /// Requests sent so far.
    sent: usize,
    /// How many may be in flight at once: [`BATCHES_IN_FLIGHT`], or as many as the daemon
    /// admitted where it admits fewer.
    limit: usize,
}

impl Client {
    /// Predicts many input errors; `errors` holds K values per error. Sent as requests of up to
    /// [`wire::BATCH_CAPACITY`] errors, answered in order. Up to [`BATCHES_IN_FLIGHT`] requests
    /// are in flight at once, so that the daemon computes the next while this client reads an
    /// answer and writes the request after. A request unanswered for [`RESEND_AFTER`] is
    /// waited for as a single one is: on, while the daemon runs; if it does not, the rest of
    /// the batch goes to a fresh connection (a restarted daemon), one request at a time.
    /// A request of more than 64 errors is waited for the way this client has measured to be
    /// answered sooner on its host (`WaitChoice`): sleeping first for half the time the
    /// daemon's recent answers suggest (`BatchPace`), so that its polling does not take a core
    /// from the daemon's workers, or polling and yielding the core where sleeps are slow.
    pub fn predict_batch(&self, errors: &[f64]) -> Result<Vec<Prediction>, ClientError> {
        self.predict_batch_with(errors, wire::verdict::CAUTIOUS)
    }

    /// [`Self::predict_batch`] with every answer's `success` by `verdict` (a
    /// [`wire::verdict`] code, [`wire::verdict::SMOOTH`] among them).
    pub fn predict_batch_with(
        &self,
        errors: &[f64],
        verdict: u32,
    ) -> Result<Vec<Prediction>, ClientError> {
        let k = self.info.dims.max(1);
        Client::check_rows(errors, k)?;
        let chunks: Vec<&[f64]> = errors.chunks(k * wire::BATCH_CAPACITY).collect();
        let mut out = Vec::with_capacity(errors.len() / k);
        let (answered, daemon_gone) = self.predict_in_flight(&chunks, k, verdict, &mut out)?;
        if daemon_gone {
            self.reconnect(self.timeout.saturating_sub(RESEND_AFTER))?;
        }
        for chunk in &chunks[answered..] {
            let n = chunk.len() / k;
            out.extend(self.call(
                RESEND_AFTER,
                self.timeout,
                self.waits.faster_for(n).yield_for(),
                |c| self.send_batch(c, chunk, verdict),
                |p| receive_batch(p, n),
            )?);
        }
        Ok(out)
    }

    /// Sends `chunks` (`k` values per error) on the current connection, [`BATCHES_IN_FLIGHT`]
    /// at a time, and appends their answers to `out` in order. Returns how many were answered,
    /// and whether the daemon they went to is gone (the rest then goes to a fresh connection).
    fn predict_in_flight(
        &self,
        chunks: &[&[f64]],
        k: usize,
        verdict: u32,
        out: &mut Vec<Prediction>,
    ) -> Result<(usize, bool), ClientError> {
        let connection = self.connection.borrow();
        let mut in_flight = InFlight {
            pending: VecDeque::with_capacity(BATCHES_IN_FLIGHT),
            sent: 0,
            limit: BATCHES_IN_FLIGHT,
        };
        let mut previous_answer: Option<Instant> = None;
        let mut answered = 0;
        while answered < chunks.len() {
            self.send_batches(&connection, chunks, verdict, &mut in_flight)?;
            let Some((front, sent_at)) = in_flight.pending.front() else {
                break;
            };
            let n = chunks[answered].len() / k;
            // The daemon answers one connection's batches in order, so this one could
            // start when it was sent and the one before it had been answered.
            let start = previous_answer.map_or(*sent_at, |t| t.max(*sent_at));
            let wait = self.waits.choose(n);
            // Unanswered by a daemon that is gone: the rest goes to a fresh connection.
            let Some(answers) = self.await_batch(&connection, front, n, start, wait)? else {
                return Ok((answered, true));
            };
            let now = Instant::now();
            self.pace.answered(n, now - start);
            self.waits.answered(wait, n, now - start);
            previous_answer = Some(now);
            out.extend(answers);
            in_flight.pending.pop_front();
            answered += 1;
        }
        Ok((answered, false))
    }

    /// Sends the next of `chunks` until `in_flight` holds as many as it may or all are sent.
    fn send_batches(
        &self,
        connection: &Connection,
        chunks: &[&[f64]],
        verdict: u32,
        in_flight: &mut InFlight,
    ) -> Result<(), ClientError> {
        while in_flight.sent < chunks.len() && in_flight.pending.len() < in_flight.limit {
            match self.send_batch(connection, chunks[in_flight.sent], verdict) {
                Ok(p) => {
                    in_flight.pending.push_back((p, Instant::now()));
                    in_flight.sent += 1;
                }
                // A daemon that admits fewer requests in flight (`--max-active-requests`):
                // fewer. Any other cause fails again once nothing is in flight, and is
                // returned then.
                Err(_) if !in_flight.pending.is_empty() => {
                    in_flight.limit = in_flight.pending.len()
                }
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }

    /// Waits `wait`'s way for the answers to `front`, a request of `n` errors that could start
    /// at `start`: when sleeping, first for as long as the pace suggests. `None` if it went
    /// unanswered by a daemon that is gone.
    fn await_batch(
        &self,
        connection: &Connection,
        front: &PendingBatch,
        n: usize,
        start: Instant,
        wait: BatchWait,
    ) -> Result<Option<Vec<Prediction>>, ClientError> {
        if wait == BatchWait::Sleep {
            if let Some(sleep) = self.pace.first_sleep(n, start.elapsed()) {
                std::thread::sleep(sleep);
            }
        }
        self.answer(
            connection,
            RESEND_AFTER,
            self.timeout,
            wait.yield_for(),
            || receive_batch(front, n),
        )
    }

    /// Sends the errors of `chunk` (at most [`wire::BATCH_CAPACITY`]) as one batch request.
    fn send_batch(
        &self,
        c: &Connection,
        chunk: &[f64],
        verdict: u32,
    ) -> Result<PendingBatch, ClientError> {
        let k = self.info.dims.max(1);
        {
            let mut buffer = self.batch_buffer.borrow_mut();
            buffer.count = (chunk.len() / k) as u32;
            for (slot, e) in buffer.requests.iter_mut().zip(chunk.chunks_exact(k)) {
                *slot = Client::request(e, verdict)?;
            }
        }
        let port = c.batch_port()?;
        let loan = port.loan_uninit().map_err(ipc("loaning a batch"))?;
        let pending = loan
            .write_payload(**self.batch_buffer.borrow())
            .send()
            .map_err(ipc("sending a batch"))?;
        c.doorbell.notify().map_err(ipc("ringing the doorbell"))?;
        Ok(pending)
    }
}

/// The answers to a batch request of `n` errors, if they have come.
fn receive_batch(p: &PendingBatch, n: usize) -> Result<Option<Vec<Prediction>>, ClientError> {
    let Some(response) = p.receive().map_err(ipc("receiving a batch"))? else {
        return Ok(None);
    };
    let items = response.payload();
    if items.len() != n {
        let status = items.first().map_or(8, |r| r.header.status);
        return Err(ClientError::Refused(Status::from_code(status)));
    }
    items
        .iter()
        .map(Prediction::from_wire)
        .collect::<Result<Vec<_>, _>>()
        .map(Some)
}
