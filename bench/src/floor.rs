//! The transport floor: a bare iceoryx2 request-response ping-pong carrying the daemon's own
//! payload types (a `PredictRequest` in, a `PredictResponse` out) and waiting the same way (busy
//! polling, or a doorbell event and a waitset), but computing nothing. The daemon's latency
//! divided by this one, measured in the same run, is what the daemon adds to the transport.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{anyhow, Result};
use iceoryx2::port::client::Client as IpcClient;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use latticedb_ipc_types as wire;

use crate::Wait;

fn err<E: std::fmt::Debug>(context: &'static str) -> impl FnOnce(E) -> anyhow::Error {
    move |e| anyhow!("{context}: {e:?}")
}

/// A node of its own and the floor's two service names (request-response, doorbell).
fn node_and_names(name: &str) -> Result<(Node<ipc::Service>, ServiceName, ServiceName)> {
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(err("node"))?;
    let rr = format!("latticedb-bench/{name}/floor");
    let bell = format!("latticedb-bench/{name}/floor-doorbell");
    let rr: ServiceName = rr.as_str().try_into().map_err(err("name"))?;
    let bell: ServiceName = bell.as_str().try_into().map_err(err("name"))?;
    Ok((node, rr, bell))
}

/// The floor's server loop (run in its own process by `serve-floor`).
pub fn serve(name: &str, wait: Wait, stop: &AtomicBool) -> Result<()> {
    let (node, rr, bell) = node_and_names(name)?;
    let server = node
        .service_builder(&rr)
        .request_response::<wire::PredictRequest, wire::PredictResponse>()
        .open_or_create()
        .map_err(err("floor service"))?
        .server_builder()
        .create()
        .map_err(err("floor server"))?;
    let listener = node
        .service_builder(&bell)
        .event()
        .open_or_create()
        .map_err(err("doorbell"))?
        .listener_builder()
        .create()
        .map_err(err("listener"))?;
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(err("waitset"))?;
    let _guard = waitset
        .attach_notification(&listener)
        .map_err(err("attach"))?;
    // A fixed answer of the daemon's size, written in place into the loaned response.
    let template = wire::PredictResponse::error(wire::Status::Ok, 1);
    while !stop.load(Ordering::Relaxed) {
        let mut handled = 0;
        while let Some(request) = server.receive().map_err(err("receive"))? {
            let response = request.loan_uninit().map_err(err("loan"))?;
            let response = response.write_payload(template);
            response.send().map_err(err("send"))?;
            handled += 1;
        }
        if handled == 0 {
            match wait {
                Wait::Spin => std::hint::spin_loop(),
                Wait::Events => {
                    waitset
                        .wait_and_process_once_with_timeout(
                            |_| CallbackProgression::Continue,
                            Duration::from_millis(50),
                        )
                        .map_err(err("wait"))?;
                    let _ = listener.try_wait(|_| {});
                }
            }
        }
    }
    Ok(())
}

/// The floor's client: sends, rings the doorbell in events mode, spins on the response.
pub struct FloorClient {
    client: IpcClient<ipc::Service, wire::PredictRequest, (), wire::PredictResponse, ()>,
    doorbell: Notifier<ipc::Service>,
    wait: Wait,
    _node: Node<ipc::Service>,
}

impl FloorClient {
    /// Connects to the floor server `name`, waiting up to 10 s for it to come up.
    pub fn connect(name: &str, wait: Wait) -> Result<FloorClient> {
        let started = Instant::now();
        loop {
            match FloorClient::try_connect(name, wait) {
                Ok(c) => return Ok(c),
                Err(e) if started.elapsed() > Duration::from_secs(10) => return Err(e),
                Err(_) => std::thread::sleep(Duration::from_millis(20)),
            }
        }
    }

    fn try_connect(name: &str, wait: Wait) -> Result<FloorClient> {
        let (node, rr, bell) = node_and_names(name)?;
        let client = node
            .service_builder(&rr)
            .request_response::<wire::PredictRequest, wire::PredictResponse>()
            .open()
            .map_err(err("floor service"))?
            .client_builder()
            .create()
            .map_err(err("floor client"))?;
        let doorbell = node
            .service_builder(&bell)
            .event()
            .open()
            .map_err(err("doorbell"))?
            .notifier_builder()
            .create()
            .map_err(err("notifier"))?;
        let c = FloorClient {
            client,
            doorbell,
            wait,
            _node: node,
        };
        // A first round trip proves the server is there.
        c.call(&wire::PredictRequest {
            layout_version: wire::LAYOUT_VERSION,
            dims: 0,
            verdict: wire::verdict::CAUTIOUS,
            reserved: 0,
            error: [0.0; wire::MAX_DIMS],
        })?;
        Ok(c)
    }

    /// One round trip.
    pub fn call(&self, request: &wire::PredictRequest) -> Result<wire::PredictResponse> {
        let pending = self.client.send_copy(*request).map_err(err("send"))?;
        if self.wait == Wait::Events {
            self.doorbell.notify().map_err(err("notify"))?;
        }
        let started = Instant::now();
        loop {
            if let Some(r) = pending.receive().map_err(err("receive"))? {
                return Ok(*r.payload());
            }
            if started.elapsed() > Duration::from_secs(2) {
                return Err(anyhow!("the floor server did not answer within 2 s"));
            }
            std::hint::spin_loop();
        }
    }
}
