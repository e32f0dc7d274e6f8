//! The checked-in `contract.json` is what `contract()` says today (and so what
//! `latticedb ipc-layout --json` prints). Regenerate it with
//! `LATTICEDB_WRITE_CONTRACT=1 cargo test -p latticedb-ipc-types --test contract`.

use std::collections::BTreeSet;
use std::path::Path;

use latticedb_ipc_types::{contract, layouts, Status};

#[test]
fn the_checked_in_contract_is_current() {
    let generated = serde_json::to_string_pretty(&contract()).unwrap() + "\n";
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("contract.json");
    if std::env::var_os("LATTICEDB_WRITE_CONTRACT").is_some() {
        std::fs::write(&path, &generated).unwrap();
    }
    let checked_in = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        checked_in == generated,
        "ipc-types/contract.json is stale: regenerate it with \
         LATTICEDB_WRITE_CONTRACT=1 cargo test -p latticedb-ipc-types --test contract"
    );
}

#[test]
fn every_type_a_service_or_field_names_is_in_the_contract_and_fields_tile_their_type() {
    let c = contract();
    let types: BTreeSet<&str> = c.types.iter().map(|t| t.name).collect();
    for s in &c.services {
        for p in s.request.iter().chain(&s.response) {
            assert!(types.contains(p.ty), "{}: {}", s.kind, p.ty);
        }
        if let Some(bell) = s.doorbell {
            assert!(c
                .services
                .iter()
                .any(|b| b.kind == bell && b.pattern == "event"));
        }
    }
    for t in &c.types {
        assert!(!t.doc.is_empty(), "{}", t.name);
        let mut end = 0;
        for f in &t.fields {
            assert!(f.offset >= end, "{}.{} overlaps", t.name, f.name);
            assert!(
                f.offset % 4 == 0 && !f.doc.is_empty(),
                "{}.{}",
                t.name,
                f.name
            );
            let base = f.ty.split('[').next().unwrap();
            assert!(
                ["u8", "u32", "u64", "f64"].contains(&base) || types.contains(base),
                "{}.{}: {}",
                t.name,
                f.name,
                f.ty
            );
            end = f.offset + f.size;
        }
        assert!(end <= t.size && t.size - end < t.align, "{} tail", t.name);
    }
    for set in &c.codes {
        for field in &set.fields {
            let (ty, name) = field.split_once('.').unwrap();
            let t = c.types.iter().find(|t| t.name == ty).unwrap();
            assert!(t.fields.iter().any(|f| f.name == name), "{field}");
        }
        let values: BTreeSet<u32> = set.codes.iter().map(|c| c.value).collect();
        assert_eq!(
            values.len(),
            set.codes.len(),
            "{} repeats a value",
            set.name
        );
    }
    assert_eq!(layouts().len(), c.types.len());
    let status = c.codes.iter().find(|s| s.name == "status").unwrap();
    assert_eq!(status.codes.len(), Status::ALL.len());
    for (code, s) in status.codes.iter().zip(Status::ALL) {
        assert_eq!(Status::from_code(code.value), *s);
        assert_eq!(code.message, Some(s.describe()));
    }
}

#[test]
fn docs_wire_md_names_every_service_type_and_code() {
    let page = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/wire.md"))
        .expect("docs/wire.md");
    let c = contract();
    let mut missing = Vec::new();
    for s in &c.services {
        if !page.contains(&format!("`{}`", s.name)) {
            missing.push(s.name.to_string());
        }
    }
    for t in &c.types {
        if !page.contains(&format!("`{}`", t.name)) {
            missing.push(t.name.to_string());
        }
    }
    for set in &c.codes {
        for code in &set.codes {
            if !page.contains(&format!("{} `{}`", code.value, code.name))
                && !page.contains(&format!("| {} | `{}` |", code.value, code.name))
            {
                missing.push(format!("{} {} {}", set.name, code.value, code.name));
            }
        }
    }
    assert!(missing.is_empty(), "docs/wire.md does not list {missing:?}");
}
