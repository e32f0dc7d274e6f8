//! Batches answered without holding up the predictions served beside them: the serving thread
//! takes a batch request, hands its computation to the batch pool and goes on answering
//! predictions; each round it sends the batches the pool has finished. A request's port stays
//! with the serving thread that received it (iceoryx2 ports are not shared between threads);
//! only a copy of the request goes to the pool, which wakes the serving thread when it is done
//! (a byte on a socket its wait set watches). Batches smaller than the pool's chunk are
//! computed by the serving thread itself: handing them over would cost more than they take.

use std::sync::mpsc::{sync_channel, Receiver, TryRecvError};
use std::sync::{Arc, Mutex};

use iceoryx2::prelude::*;
use iceoryx2_bb_posix::socket_pair::StreamingSocket;
use latticedb_ipc_types as wire;
use tracing::warn;

use super::answers;
use super::pools::Pools;
use super::ports::ipc;
use super::{DaemonError, Served};

/// Batches of one database computed at once: as many as a client keeps in flight, so a second
/// request is computing while the first one's answer is sent.
const MAX_PENDING: usize = 2;

type BatchServer = iceoryx2::port::server::Server<
    ipc::Service,
    wire::BatchRequest,
    (),
    [wire::PredictResponse],
    (),
>;
type BatchRequest = iceoryx2::active_request::ActiveRequest<
    ipc::Service,
    wire::BatchRequest,
    (),
    [wire::PredictResponse],
    (),
>;

/// A batch request received and computing on the pool.
struct Pending {
    request: BatchRequest,
    answers: Receiver<Vec<wire::PredictResponse>>,
}

/// A database's batch server and the batches it is computing.
pub(super) struct Batches {
    served: Arc<Served>,
    server: BatchServer,
    max_batch: usize,
    pools: Arc<Pools>,
    pending: Vec<Pending>,
    /// Answer buffers of sent batches, for the next ones.
    spare: Vec<Vec<wire::PredictResponse>>,
    /// The pool's side of the serving thread's wake-up socket.
    wake: Arc<Mutex<StreamingSocket>>,
}

impl Batches {
    pub(super) fn new(
        served: &Arc<Served>,
        server: BatchServer,
        max_batch: usize,
        pools: &Arc<Pools>,
        wake: &Arc<Mutex<StreamingSocket>>,
    ) -> Batches {
        Batches {
            served: Arc::clone(served),
            server,
            max_batch,
            pools: Arc::clone(pools),
            pending: Vec::with_capacity(MAX_PENDING),
            spare: Vec::new(),
            wake: Arc::clone(wake),
        }
    }

    /// Whether batches are computing (their answers are due soon: the serving loop then waits
    /// briefly instead of for the next doorbell).
    pub(super) fn computing(&self) -> bool {
        !self.pending.is_empty()
    }

    /// Sends every finished batch's answer and starts the next requests waiting, up to
    /// [`MAX_PENDING`] computing; returns how many requests it sent or started.
    pub(super) fn handle(&mut self) -> Result<usize, DaemonError> {
        let mut handled = self.send_finished();
        while self.pending.len() < MAX_PENDING {
            let Some(request) = self.server.receive().map_err(ipc("batch receive"))? else {
                break;
            };
            self.start(request);
            handled += 1;
        }
        Ok(handled)
    }

    /// Starts computing `request` on the batch pool (or computes it here, if it is small).
    fn start(&mut self, request: BatchRequest) {
        let loaded = self.served.get();
        let max_batch = self.max_batch;
        let mut buffer = self.spare.pop().unwrap_or_default();
        let (done, answers) = sync_channel(1);
        if (request.payload().count as usize) < answers::PARALLEL_BATCH {
            answers::batch(&loaded, request.payload(), max_batch, &mut buffer);
            let _ = done.send(buffer);
        } else {
            let payload = Box::new(*request.payload());
            let wake = Arc::clone(&self.wake);
            self.pools.batch.spawn(move || {
                answers::batch(&loaded, &payload, max_batch, &mut buffer);
                let _ = done.send(buffer);
                let _ = wake.lock().map(|w| w.try_send(&[1]));
            });
        }
        self.pending.push(Pending { request, answers });
    }

    /// Sends the answers of the batches the pool has finished, in any order; how many.
    fn send_finished(&mut self) -> usize {
        let mut sent = 0;
        let mut i = 0;
        while i < self.pending.len() {
            let answers = match self.pending[i].answers.try_recv() {
                Ok(answers) => answers,
                Err(TryRecvError::Empty) => {
                    i += 1;
                    continue;
                }
                Err(TryRecvError::Disconnected) => {
                    // The computation panicked: answer with a status rather than not at all.
                    let generation = self.served.get().db.generation();
                    vec![wire::PredictResponse::error(
                        wire::Status::Internal,
                        generation,
                    )]
                }
            };
            let Pending { request, .. } = self.pending.swap_remove(i);
            let mut answers = answers;
            for a in answers.iter_mut() {
                a.header.instance = self.served.instance;
            }
            let delivered = request
                .loan_slice_uninit(answers.len())
                .map_err(|e| format!("{e:?}"))
                .and_then(|r| {
                    r.write_from_slice(&answers)
                        .send()
                        .map_err(|e| format!("{e:?}"))
                });
            if let Err(e) = delivered {
                warn!("batch response of {} not delivered: {e}", answers.len());
            }
            self.spare.push(answers);
            sent += 1;
        }
        sent
    }
}
