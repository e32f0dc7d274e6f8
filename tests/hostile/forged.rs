//! Forged counts and iceoryx2 header fields: a hostile client speaking iceoryx2 directly gets
//! an error status or exactly the answers its request holds, while honest clients' answers stay
//! bit-identical.

use std::sync::Arc;
use std::time::{Duration, Instant};

use iceoryx2::port::client::Client as Port;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use latticedb_ipc_types as wire;

use crate::common::{self, Daemon};
use crate::Honest;

/// The offset of `number_of_elements` in iceoryx2's request header (a `#[repr(C)]` struct whose
/// last two fields are `number_of_elements` and `payload_offset`, both u64), checked against
/// the header's own accessor.
fn count_offset(header: &iceoryx2::service::header::request_response::RequestHeader) -> usize {
    let size = std::mem::size_of_val(header);
    let bytes = header as *const _ as *const u8;
    for offset in [size - 16, size - 24] {
        // SAFETY: within the header.
        let value = unsafe { std::ptr::read_unaligned(bytes.add(offset) as *const u64) };
        if value == header.number_of_elements() {
            return offset;
        }
    }
    panic!("no number_of_elements field found in the request header");
}

/// Overwrites the header's element count, as a hostile client can: the header lies in the
/// client's own shared memory.
fn forge_count(header: &iceoryx2::service::header::request_response::RequestHeader, value: u64) {
    let offset = count_offset(header);
    // SAFETY: a write into the request's header in shared memory, which the client owns; what a
    // hostile peer does with no Rust in between.
    unsafe {
        std::ptr::write_volatile(
            (header as *const _ as *mut u8).add(offset) as *mut u64,
            value,
        )
    };
}

/// A hostile client: iceoryx2 directly, as any process of the machine can speak it, with the
/// batch and empirical services of one daemon open.
struct Hostile {
    bell: Notifier<ipc::Service>,
    bell_probability: Notifier<ipc::Service>,
    batch: Port<ipc::Service, wire::BatchRequest, (), [wire::PredictResponse], ()>,
    empirical: Port<ipc::Service, wire::EmpiricalRequest, (), wire::ProbabilityResponse, ()>,
    // Dropped last, after its ports.
    _node: Node<ipc::Service>,
}

impl Hostile {
    fn connect(daemon: &str) -> Hostile {
        let node = NodeBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .unwrap();
        let name = |kind: &str| -> ServiceName {
            wire::service_name(daemon, kind)
                .as_str()
                .try_into()
                .unwrap()
        };
        let bell = |kind: &str| {
            let service = node.service_builder(&name(kind)).event().open().unwrap();
            service.notifier_builder().create().unwrap()
        };
        let batch = node
            .service_builder(&name("batch"))
            .request_response::<wire::BatchRequest, [wire::PredictResponse]>()
            .open()
            .unwrap()
            .client_builder()
            .create()
            .unwrap();
        let empirical = node
            .service_builder(&name("probability-empirical"))
            .request_response::<wire::EmpiricalRequest, wire::ProbabilityResponse>()
            .open()
            .unwrap()
            .client_builder()
            .create()
            .unwrap();
        Hostile {
            bell: bell("doorbell"),
            bell_probability: bell("doorbell-probability"),
            batch,
            empirical,
            _node: node,
        }
    }

    /// Sends `request` with `count` and the header's element count forged to `elements`;
    /// returns the statuses and how many answers came back.
    fn batch(
        &self,
        request: &wire::BatchRequest,
        count: u32,
        elements: Option<u64>,
    ) -> (Vec<u32>, usize) {
        let mut r = *request;
        r.count = count;
        let loan = self.batch.loan_uninit().unwrap().write_payload(r);
        if let Some(value) = elements {
            forge_count(loan.header(), value);
        }
        let pending = loan.send().unwrap();
        self.bell.notify().unwrap();
        let started = Instant::now();
        loop {
            if let Some(response) = pending.receive().unwrap() {
                let items = response.payload();
                let statuses = items.iter().map(|p| p.header.status).collect::<Vec<_>>();
                return (statuses, items.len());
            }
            assert!(started.elapsed() < Duration::from_secs(10), "no answer");
            std::thread::yield_now();
        }
    }

    /// Sends `chunk` with `samples` and the header's element count forged to `elements`.
    fn empirical(
        &self,
        chunk: &wire::EmpiricalRequest,
        samples: u32,
        elements: Option<u64>,
    ) -> wire::ProbabilityResponse {
        let mut r = *chunk;
        r.samples = samples;
        let loan = self.empirical.loan_uninit().unwrap().write_payload(r);
        if let Some(value) = elements {
            forge_count(loan.header(), value);
        }
        let pending = loan.send().unwrap();
        self.bell_probability.notify().unwrap();
        let started = Instant::now();
        loop {
            if let Some(response) = pending.receive().unwrap() {
                return *response.payload();
            }
            assert!(started.elapsed() < Duration::from_secs(10), "no answer");
            std::thread::yield_now();
        }
    }
}

/// A daemon of the 3D grasp (at most 400 errors a batch), the errors its honest clients ask,
/// and three honest clients asking.
fn served_to_honest_clients(
    test: &str,
) -> (
    Daemon,
    Arc<latticedb::db::Database>,
    Arc<Vec<Vec<f64>>>,
    Honest,
) {
    let daemon = Daemon::start("grasp-3d-42.ldb", test, &["--max-batch", "400"]);
    let db = Arc::new(daemon.database());
    daemon.connect();
    let errors = Arc::new(common::random_errors(&db, 60, 3));
    let honest = Honest::start(&daemon, &db, &errors, 3);
    (daemon, db, errors, honest)
}

/// The honest clients saw only their own, correct answers throughout, and the daemon answers on.
fn honest_answers_held(
    daemon: Daemon,
    db: &latticedb::db::Database,
    errors: &[Vec<f64>],
    honest: Honest,
) {
    std::thread::sleep(Duration::from_millis(200));
    let checked = honest.finish();
    assert!(checked > 300, "{checked} answers checked");
    common::assert_answer(
        db,
        &errors[0],
        &daemon.connect().predict(&errors[0]).unwrap(),
    );
    daemon.terminate();
}

#[test]
fn forged_batch_counts_and_headers_get_a_status_while_other_clients_stay_bit_identical() {
    let (daemon, db, errors, honest) = served_to_honest_clients("forged");
    let hostile = Hostile::connect(&daemon.name);
    let mut request = Box::new(wire::BatchRequest {
        layout_version: wire::LAYOUT_VERSION,
        count: 0,
        requests: [wire::PredictRequest {
            layout_version: wire::LAYOUT_VERSION,
            dims: 3,
            verdict: wire::verdict::CAUTIOUS,
            reserved: 0,
            error: [0.0; wire::MAX_DIMS],
        }; wire::BATCH_CAPACITY],
    });
    for (slot, e) in request.requests.iter_mut().zip(errors.iter().cycle()) {
        slot.error[..3].copy_from_slice(e);
    }
    // Counts beyond the request's capacity, beyond the daemon's limit, and zero: one error.
    for count in [0, 401, wire::BATCH_CAPACITY as u32 + 1, 1 << 31, u32::MAX] {
        let (statuses, n) = hostile.batch(&request, count, None);
        assert_eq!(
            (n, statuses[0]),
            (1, wire::Status::OverLimit as u32),
            "count {count}"
        );
    }
    // Counts below what was written answer exactly that many, correctly.
    for count in [1, 17, 400] {
        let (statuses, n) = hostile.batch(&request, count, None);
        assert_eq!(n, count as usize);
        assert!(statuses.iter().all(|&s| s == 0));
    }
    // iceoryx2's own element count, forged smaller, larger, and far past any memory: the
    // daemon reads the request's fixed size regardless, and answers the request's own count.
    for elements in [0, 2, 1 << 32, 1 << 63, u64::MAX] {
        let (statuses, n) = hostile.batch(&request, 40, Some(elements));
        assert_eq!(n, 40, "forged element count {elements}");
        assert!(statuses.iter().all(|&s| s == 0));
    }
    honest_answers_held(daemon, &db, &errors, honest);
}

#[test]
fn forged_empirical_counts_get_a_status_while_other_clients_stay_bit_identical() {
    let (daemon, db, errors, honest) = served_to_honest_clients("forgedp");
    let hostile = Hostile::connect(&daemon.name);
    let chunk = Box::new(wire::EmpiricalRequest {
        layout_version: wire::LAYOUT_VERSION,
        dims: 3,
        verdict: wire::verdict::BOUNDARY,
        samples: 0,
        weighted: 0,
        reserved: 0,
        criterion: wire::Criterion::RECORDED,
        values: [0.001; wire::EMPIRICAL_CAPACITY],
    });
    // Sample counts past the chunk's capacity for the dimension.
    let capacity = (wire::EMPIRICAL_CAPACITY / 3) as u32;
    for samples in [0, capacity + 1, 1 << 31, u32::MAX] {
        assert_eq!(
            hostile.empirical(&chunk, samples, None).header.status,
            wire::Status::OverLimit as u32
        );
    }
    for elements in [0, 1 << 63, u64::MAX] {
        let r = hostile.empirical(&chunk, capacity, Some(elements));
        assert_eq!((r.header.status, r.samples), (0, capacity as u64));
    }
    honest_answers_held(daemon, &db, &errors, honest);
}
