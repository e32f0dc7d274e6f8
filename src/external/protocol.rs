//! The persistent simulator protocol: its lines (hello, request, response) and the reference
//! server that answers them with a built-in subtask (`latticedb simulate --stdio`).

use std::io::{BufRead, Write};

use serde::{Deserialize, Serialize};

use crate::subtask::{ErrorAxis, OutputAxis, Subtask};

/// The version of the simulator protocol.
pub const SIMULATOR_PROTOCOL_VERSION: u32 = 1;

/// One point sent to a persistent simulator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimulatorRequest {
    /// A sequence number; the response must carry it back.
    pub id: u64,
    /// The input error, physical units.
    pub e_x: Vec<f64>,
}

/// A persistent simulator's answer to one [`SimulatorRequest`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulatorResponse {
    /// The request's id.
    pub id: u64,
    /// Status flags (bit 0 = success).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flags: Option<u32>,
    /// Success, for simulators without flags.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub success: Option<bool>,
    /// Output error.
    pub e_y: Vec<f64>,
    /// Set instead of an outcome when the simulation itself failed; refinement stops with it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// The first line a persistent simulator receives: what it simulates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimulatorHello {
    /// Always [`SIMULATOR_PROTOCOL_VERSION`].
    pub protocol: u32,
    /// The database's subtask name.
    pub subtask: String,
    /// Its recorded parameters.
    pub subtask_parameters: serde_json::Value,
    /// Error axes of `e_x`.
    pub error_axes: Vec<ErrorAxis>,
    /// Output axes `e_y` must hold.
    pub output_axes: Vec<OutputAxis>,
}

/// Serves the simulator protocol on `input` and `output` (the other end of
/// [`ExternalSimulator`]; `latticedb simulate --stdio`): reads the hello line, makes the subtask
/// it names with `make`, and answers every request. A reference implementation, and the way to
/// run a built-in subtask as an external simulator.
pub fn serve_protocol(
    make: impl FnOnce(&SimulatorHello) -> Result<Box<dyn Subtask>, String>,
    input: impl BufRead,
    mut output: impl Write,
) -> Result<(), String> {
    // Lines read with the input caps: an endless line costs a bounded buffer, then an error.
    let mut lines = crate::input::Lines::new(input, "standard input");
    let subtask = match lines.next() {
        Some(Ok((_, first))) => {
            #[derive(Deserialize)]
            struct First {
                hello: SimulatorHello,
            }
            let hello = serde_json::from_str::<First>(&first)
                .map_err(|e| format!("the first line must be {{\"hello\": ..}} ({e})"))?
                .hello;
            if hello.protocol != SIMULATOR_PROTOCOL_VERSION {
                return Err(format!(
                    "protocol version {}; this build speaks {SIMULATOR_PROTOCOL_VERSION}",
                    hello.protocol
                ));
            }
            make(&hello)?
        }
        Some(Err(e)) => return Err(e.to_string()),
        None => return Ok(()),
    };
    for line in lines {
        let (_, line) = line.map_err(|e| e.to_string())?;
        if line.trim().is_empty() {
            continue;
        }
        let request: SimulatorRequest =
            serde_json::from_str(&line).map_err(|e| format!("request line: {e}"))?;
        let response = match subtask.simulate(&request.e_x) {
            Ok(o) => SimulatorResponse {
                id: request.id,
                flags: Some(o.flags.0),
                success: None,
                e_y: o.output,
                error: None,
            },
            Err(e) => SimulatorResponse {
                id: request.id,
                flags: None,
                success: None,
                e_y: Vec::new(),
                error: Some(e.to_string()),
            },
        };
        let text = serde_json::to_string(&response).map_err(|e| e.to_string())?;
        writeln!(output, "{text}")
            .and_then(|_| output.flush())
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}
