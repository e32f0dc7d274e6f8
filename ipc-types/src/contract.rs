//! The wire contract as data: every service a database is served on, with its request and
//! response types; every type with each field's offset, size, type and meaning; every code with
//! its value and meaning; the doorbell protocol, the daemon's limits and the conventions a
//! client must follow. `latticedb ipc-layout --json` prints it and `contract.json` beside this
//! crate is its checked-in copy (tests/contract.rs keeps it current), so a client written in any
//! language from that file alone talks to the daemon.
//!
//! The descriptions are the doc comments of the Rust items (the `wire_struct!`, `wire_codes!`
//! and `wire_status!` macros carry them over), so the contract and the code cannot drift apart.

use serde::Serialize;

mod rules;
use rules::{CONVENTIONS, PROTOCOL};

use crate::{
    criterion, daemon_defaults, density, estimator, flag, unit, verdict, Status, LAYOUT_VERSION,
};

/// The whole contract.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Contract {
    /// [`LAYOUT_VERSION`]: every request carries it, every response answers with it.
    pub layout_version: u32,
    /// How the pieces fit together, in a sentence.
    pub summary: &'static str,
    /// Capacities and versions the types are built from.
    pub constants: Vec<Constant>,
    /// Every service of one database; `{database}` in a name is the served file's stem.
    pub services: Vec<Service>,
    /// What a client does, step by step.
    pub protocol: Vec<Rule>,
    /// The limits a daemon creates its services with by default.
    pub daemon_defaults: Vec<Constant>,
    /// Units, encodings and edge cases every field follows.
    pub conventions: Vec<Rule>,
    /// Every enumeration and bit set, with the fields that carry it.
    pub codes: Vec<CodeSet>,
    /// Every payload type.
    pub types: Vec<Layout>,
}

/// A named constant.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Constant {
    /// Its name in the Rust crate.
    pub name: &'static str,
    /// Its value.
    pub value: u64,
    /// What it bounds (its doc comment).
    pub doc: String,
}

/// One iceoryx2 service of a database.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Service {
    /// Short name (`predict`).
    pub kind: &'static str,
    /// Full iceoryx2 service name, `{database}` standing for the served name.
    pub name: &'static str,
    /// `request-response` or `event`.
    pub pattern: &'static str,
    /// The request payload (request-response only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub request: Option<Payload>,
    /// The response payload (request-response only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub response: Option<Payload>,
    /// The event service to notify after sending a request (request-response only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub doorbell: Option<&'static str>,
    /// What the daemon publishes (publish-subscribe only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub publishes: Option<Payload>,
    /// What it answers.
    pub doc: &'static str,
}

/// A request or response payload of a service.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Payload {
    /// The type (an entry of [`Contract::types`]).
    #[serde(rename = "type")]
    pub ty: &'static str,
    /// Its iceoryx2 type name.
    pub type_name: &'static str,
    /// Whether the payload is a slice of `type` (iceoryx2 `[T]`, a dynamic type) rather than one
    /// value.
    pub slice: bool,
    /// The longest slice the daemon allocates (slices only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_slice_len: Option<usize>,
    /// The user header's type (`None`: iceoryx2's `()`, no header).
    pub user_header: Option<&'static str>,
}

impl Payload {
    fn one(layout: Layout) -> Payload {
        Payload {
            ty: layout.name,
            type_name: layout.type_name,
            slice: false,
            max_slice_len: None,
            user_header: None,
        }
    }

    fn slice(layout: Layout, max_len: usize) -> Payload {
        Payload {
            slice: true,
            max_slice_len: Some(max_len),
            ..Payload::one(layout)
        }
    }
}

/// A named rule of the protocol or the conventions.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Rule {
    /// Short name.
    pub name: &'static str,
    /// The rule.
    pub rule: &'static str,
}

/// An enumeration or bit set.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CodeSet {
    /// Its name (the Rust module or enum).
    pub name: &'static str,
    /// `enum` (one value) or `bits` (a union of values).
    pub kind: &'static str,
    /// The fields that carry it, `Type.field`.
    pub fields: Vec<&'static str>,
    /// What happens to a value not listed.
    pub otherwise: &'static str,
    /// Every value.
    pub codes: Vec<Code>,
}

/// One value of a [`CodeSet`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Code {
    /// Its name (lower snake case).
    pub name: String,
    /// Its value.
    pub value: u32,
    /// What it means.
    pub meaning: String,
    /// The short message clients print (statuses only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub message: Option<&'static str>,
}

/// The layout of one wire type.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Layout {
    /// The Rust type's name.
    pub name: &'static str,
    /// The iceoryx2 type name.
    pub type_name: &'static str,
    /// Size in bytes.
    pub size: usize,
    /// Alignment in bytes.
    pub align: usize,
    /// What it is.
    pub doc: String,
    /// Every field, in memory order.
    pub fields: Vec<Field>,
}

/// One field of a type.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Field {
    /// Field name.
    pub name: &'static str,
    /// Byte offset.
    pub offset: usize,
    /// Byte size.
    pub size: usize,
    /// Its type: `u8`, `u32`, `u64` or `f64` (native byte order), `T[N]` an array of N, or
    /// another type of the contract by name.
    #[serde(rename = "type")]
    pub ty: String,
    /// What it holds.
    pub doc: String,
}

/// A type's name in the contract.
pub trait WireType {
    /// `u32`, `f64[8]`, `PredictRequest`, ...
    fn wire_type() -> String;
}

macro_rules! primitive {
    ($($t:ty),*) => {$(
        impl WireType for $t {
            fn wire_type() -> String {
                stringify!($t).to_string()
            }
        }
    )*};
}
primitive!(u8, u32, u64, f64);

impl<T: WireType, const N: usize> WireType for [T; N] {
    fn wire_type() -> String {
        format!("{}[{N}]", T::wire_type())
    }
}

/// A doc comment's lines as one paragraph, without rustdoc's link brackets.
pub fn doc_text(lines: &[&str]) -> String {
    let joined = lines.iter().map(|l| l.trim()).collect::<Vec<_>>().join(" ");
    joined.replace("[`", "`").replace("`]", "`")
}

/// `BadDimension` -> `bad_dimension`.
pub fn snake_case(camel: &str) -> String {
    let mut out = String::new();
    for (i, c) in camel.chars().enumerate() {
        if c.is_uppercase() && i > 0 {
            out.push('_');
        }
        out.extend(c.to_lowercase());
    }
    out
}

fn code_sets() -> Vec<CodeSet> {
    vec![
        CodeSet {
            name: "status",
            kind: "enum",
            fields: vec!["ResponseHeader.status"],
            otherwise: "Never sent; a client treats it as internal (8).",
            codes: Status::codes(),
        },
        CodeSet {
            name: "density",
            kind: "enum",
            fields: vec!["ProbabilityRequest.density"],
            otherwise: "Refused with status 6 (bad_request).",
            codes: density::codes(),
        },
        CodeSet {
            name: "estimator",
            kind: "enum",
            fields: vec![
                "ProbabilityRequest.estimator",
                "ProbabilityResponse.estimator",
            ],
            otherwise: "Refused with status 6 (bad_request).",
            codes: estimator::codes(),
        },
        CodeSet {
            name: "verdict",
            kind: "enum",
            fields: vec![
                "ProbabilityRequest.verdict",
                "EmpiricalRequest.verdict",
                "InfoResponse.default_verdict",
                "InfoResponse.default_probability_verdict",
            ],
            otherwise: "Refused with status 6 (bad_request).",
            codes: verdict::codes(),
        },
        CodeSet {
            name: "criterion",
            kind: "enum",
            fields: vec!["Criterion.kind"],
            otherwise: "Refused with status 4 (unknown_criterion).",
            codes: criterion::codes(),
        },
        CodeSet {
            name: "flag",
            kind: "bits",
            fields: vec!["Criterion.required_flags", "Criterion.forbidden_flags"],
            otherwise: "Bits 8 to 31 are the subtask's own failure reasons; bits 3 to 7 are \
                        never set.",
            codes: flag::codes(),
        },
        CodeSet {
            name: "unit",
            kind: "enum",
            fields: vec!["InfoResponse.units"],
            otherwise: "Never sent by this layout version.",
            codes: unit::codes(),
        },
    ]
}

fn services() -> Vec<Service> {
    use crate::*;
    let rr = |kind, name, request, response, doorbell, doc| Service {
        kind,
        name,
        pattern: "request-response",
        request: Some(request),
        response: Some(response),
        doorbell: Some(doorbell),
        publishes: None,
        doc,
    };
    let event = |kind, name, doc| Service {
        kind,
        name,
        pattern: "event",
        request: None,
        response: None,
        doorbell: None,
        publishes: None,
        doc,
    };
    vec![
        rr(
            "info",
            "latticedb/{database}/info",
            Payload::one(InfoRequest::layout()),
            Payload::one(InfoResponse::layout()),
            "doorbell",
            "The database's description: dimensions, units, scales, default verdicts.",
        ),
        rr(
            "predict",
            "latticedb/{database}/predict",
            Payload::one(PredictRequest::layout()),
            Payload::one(PredictResponse::layout()),
            "doorbell",
            "The prediction for one input error.",
        ),
        rr(
            "batch",
            "latticedb/{database}/batch",
            Payload::one(BatchRequest::layout()),
            Payload::slice(PredictResponse::layout(), BATCH_CAPACITY),
            "doorbell",
            "Predictions for up to BATCH_CAPACITY errors in one round trip.",
        ),
        rr(
            "probability",
            "latticedb/{database}/probability",
            Payload::one(ProbabilityRequest::layout()),
            Payload::one(ProbabilityResponse::layout()),
            "doorbell-probability",
            "The success probability (paper eq. 5) for a Gaussian or uniform-box error density.",
        ),
        rr(
            "probability-empirical",
            "latticedb/{database}/probability-empirical",
            Payload::one(EmpiricalRequest::layout()),
            Payload::one(ProbabilityResponse::layout()),
            "doorbell-probability",
            "The fraction of a chunk of empirical error samples predicted successful.",
        ),
        event(
            "doorbell",
            "latticedb/{database}/doorbell",
            "Rung after each info, predict and batch request.",
        ),
        event(
            "doorbell-probability",
            "latticedb/{database}/doorbell-probability",
            "Rung after each probability and probability-empirical request.",
        ),
        snapshot_service(),
    ]
}

/// The publish-subscribe service of published snapshots.
fn snapshot_service() -> Service {
    Service {
        kind: "snapshot",
        name: "latticedb/{database}/snapshot",
        pattern: "publish-subscribe",
        request: None,
        response: None,
        doorbell: None,
        publishes: Some(Payload {
            ty: "u8",
            type_name: "u8",
            slice: true,
            max_slice_len: None,
            user_header: Some("u64"),
        }),
        doc: "Each generation of the database as the daemon validated it: the whole .ldb \
              file's bytes, once per generation, the daemon's instance in the user header; \
              the latest is kept as history (size 1), so a subscriber that comes later \
              receives it. For clients that predict in their own process (local mode): \
              copy the bytes out before checking them, and check them as a file.",
    }
}

/// The wire contract of this layout version.
pub fn contract() -> Contract {
    Contract {
        layout_version: LAYOUT_VERSION,
        summary: "A latticedb daemon serves each database on five iceoryx2 request-response \
                  services and two doorbell event services named latticedb/{database}/{kind}, \
                  and publishes each generation on a publish-subscribe service; every \
                  request-response payload is a fixed-size C struct listed in `types`.",
        constants: crate::constants(),
        services: services(),
        protocol: PROTOCOL.to_vec(),
        daemon_defaults: daemon_defaults::constants(),
        conventions: CONVENTIONS.to_vec(),
        codes: code_sets(),
        types: crate::layouts(),
    }
}
