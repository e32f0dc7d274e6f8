//! Plan header lines and outcome files (`latticedb::fuzzing::plan_text`).
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| latticedb::fuzzing::plan_text(data));
