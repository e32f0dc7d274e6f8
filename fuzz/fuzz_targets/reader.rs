//! Database files: arbitrary bytes, as written and resealed (`latticedb::fuzzing::file`).
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| latticedb::fuzzing::file(data));
