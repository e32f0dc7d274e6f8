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
    &["plot", "convert", "external"],
    &["daemon"],
    &["local"],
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

/// The source files a newcomer reads: the library, the clients, the wire, the bench, the tests
/// and scripts (Rust and Python).
fn sources() -> Vec<std::path::PathBuf> {
    fn walk(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for entry in entries {
            let path = entry.unwrap().path();
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            if path.is_dir() {
                if !["target", "build", "__pycache__", "corpus", "artifacts"].contains(&&*name) {
                    walk(&path, out);
                }
            } else if name.ends_with(".rs") || name.ends_with(".py") {
                out.push(path);
            }
        }
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    for dir in [
        "src",
        "clients",
        "ipc-types",
        "bench",
        "benches",
        "tests",
        "scripts",
        "fuzz",
        "docs",
    ] {
        walk(&root.join(dir), &mut files);
    }
    files
}

/// The functions of a Rust file longer than `limit` lines, counted from the `fn` line to the
/// closing brace at the same indentation: `(line, name, lines)`.
fn long_functions(text: &str, limit: usize) -> Vec<(usize, String, usize)> {
    let lines: Vec<&str> = text.lines().collect();
    let mut long = Vec::new();
    for (i, line) in lines.iter().enumerate() {
        let code = line.trim_start();
        let indent = &line[..line.len() - code.len()];
        let words: Vec<&str> = code.split_whitespace().collect();
        let Some(at) = words.iter().position(|w| *w == "fn") else {
            continue;
        };
        let qualifiers_only = words[..at].iter().all(|w| {
            ["pub", "const", "async", "unsafe", "extern", "\"C\""].contains(w)
                || w.starts_with("pub(")
        });
        if !qualifiers_only || code.starts_with("//") {
            continue;
        }
        // A declaration without a body (a trait's) ends with `;` before any `{`.
        let Some(open) = (i..lines.len()).find(|&j| {
            let l = lines[j].trim_end();
            l.ends_with('{') || l.ends_with(';')
        }) else {
            continue;
        };
        if lines[open].trim_end().ends_with(';') {
            continue;
        }
        let close = format!("{indent}}}");
        let end = (open + 1..lines.len())
            .find(|&j| lines[j].trim_end() == close)
            .unwrap_or(lines.len() - 1);
        let length = end - i + 1;
        if length > limit {
            let name = words
                .get(at + 1)
                .map_or("?", |w| w.split(['(', '<']).next().unwrap_or(w))
                .to_string();
            long.push((i + 1, name, length));
        }
    }
    long
}

#[test]
fn no_source_file_over_600_lines_and_no_function_over_80() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let files = sources();
    assert!(files.len() > 100, "only {} source files found", files.len());
    let mut problems = Vec::new();
    let (mut largest, mut longest) = ((0, String::new()), (0, String::new()));
    for file in &files {
        let text = std::fs::read_to_string(file).unwrap();
        let shown = file.strip_prefix(root).unwrap().display().to_string();
        let lines = text.lines().count();
        if lines > largest.0 {
            largest = (lines, shown.clone());
        }
        if lines > 600 {
            problems.push(format!("{shown}: {lines} lines"));
        }
        if shown.ends_with(".rs") {
            for (line, name, length) in long_functions(&text, 0) {
                if length > longest.0 {
                    longest = (length, format!("{shown}:{line} {name}"));
                }
                if length > 80 {
                    problems.push(format!("{shown}:{line}: fn {name} has {length} lines"));
                }
            }
        }
    }
    eprintln!(
        "largest file {} ({} lines), longest function {} ({} lines)",
        largest.1, largest.0, longest.1, longest.0
    );
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

#[test]
fn the_length_scan_finds_functions_and_skips_declarations() {
    let text = "fn a() {\n    x();\n}\n\n    pub(crate) fn b<T>(\n        t: T,\n    ) -> u8 {\n        1\n    }\ntrait T {\n    fn c(&self);\n}\n";
    assert_eq!(
        long_functions(text, 0),
        [(1, "a".to_string(), 3), (5, "b".to_string(), 5)]
    );
    assert!(long_functions(text, 4).iter().all(|(_, n, _)| n == "b"));
}
