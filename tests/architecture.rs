//! The library's modules depend on each other in one direction only (ARCHITECTURE.md, "Layers"):
//! each may name (`crate::x`, outside doc comments) only modules of a lower layer. A new arrow
//! that points up, or a cycle, fails here with the file and line.

use std::path::Path;

/// The layers, lowest first. A module may use any module of a strictly lower layer.
const LAYERS: &[&[&str]] = &[
    &["input", "lattice", "progress"],
    &["cells"],
    &["subtask"],
    &["radial"],
    &["db"],
    &["build", "plan"],
    &["criterion", "smooth"],
    &["predict"],
    &["integrate"],
    &["refine", "validate"],
    &["plot", "wire", "external"],
    &["daemon"],
    &["fuzzing"],
];

fn layer(module: &str) -> Option<usize> {
    LAYERS.iter().position(|l| l.contains(&module))
}

fn rust_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The modules named as `crate::name` in `line`.
fn named(line: &str) -> Vec<&str> {
    line.match_indices("crate::")
        .map(|(i, _)| {
            let rest = &line[i + "crate::".len()..];
            let end = rest
                .find(|c: char| !(c.is_ascii_lowercase() || c == '_'))
                .unwrap_or(rest.len());
            &rest[..end]
        })
        .collect()
}

#[test]
fn modules_depend_on_lower_layers_only() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let mut checked = 0;
    let mut violations = Vec::new();
    for file in &files {
        let relative = file.strip_prefix(&src).unwrap();
        let first = relative.components().next().unwrap().as_os_str();
        let module = Path::new(first).file_stem().unwrap().to_str().unwrap();
        if ["lib", "main", "cli"].contains(&module) {
            continue; // the crate root and the binary's command line may use everything
        }
        let own = layer(module).unwrap_or_else(|| {
            panic!(
                "src/{} is in no layer: add `{module}` to LAYERS and ARCHITECTURE.md",
                relative.display()
            )
        });
        let text = std::fs::read_to_string(file).unwrap();
        for (n, line) in text.lines().enumerate() {
            let code = line.trim_start();
            if code.starts_with("//") {
                continue;
            }
            for used in named(code) {
                checked += 1;
                match layer(used) {
                    Some(l) if l < own || used == module => {}
                    _ => violations.push(format!(
                        "src/{}:{}: `{module}` uses `{used}`",
                        relative.display(),
                        n + 1
                    )),
                }
            }
        }
    }
    assert!(
        checked > 100,
        "only {checked} uses found: is the scan broken?"
    );
    assert!(violations.is_empty(), "{}", violations.join("\n"));
}

#[test]
fn the_scan_sees_an_upward_use() {
    // The check itself: a use of a higher layer is named, a doc comment is not scanned.
    assert_eq!(
        named("use crate::predict::{Predictor, Status};"),
        ["predict"]
    );
    assert_eq!(
        named("let x = crate::db::open(crate::radial::X);"),
        ["db", "radial"]
    );
    assert!(layer("daemon").unwrap() > layer("predict").unwrap());
}
