//! The checked-in C header is what cbindgen makes of src/lib.rs today. Regenerate it with
//! `LATTICEDB_WRITE_HEADER=1 cargo test -p latticedb-c --test header`.

use std::path::Path;

#[test]
fn the_checked_in_header_is_current() {
    let crate_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config = cbindgen::Config::from_file(crate_dir.join("cbindgen.toml")).unwrap();
    let mut generated = Vec::new();
    cbindgen::Builder::new()
        .with_crate(crate_dir)
        .with_config(config)
        .generate()
        .expect("cbindgen reads src/lib.rs")
        .write(&mut generated);
    let path = crate_dir.join("include/latticedb.h");
    if std::env::var_os("LATTICEDB_WRITE_HEADER").is_some() {
        std::fs::write(&path, &generated).unwrap();
    }
    let checked_in = std::fs::read(&path).unwrap_or_default();
    assert!(
        checked_in == generated,
        "include/latticedb.h is stale: regenerate it with LATTICEDB_WRITE_HEADER=1 cargo test -p latticedb-c --test header"
    );
}
