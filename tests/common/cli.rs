//! The `latticedb` binary: running it, reading what it printed, and the command lines the tests
//! repeat.

use std::ffi::OsStr;
use std::path::Path;
use std::process::{Command, Output};

/// The `latticedb` binary cargo built for these tests.
pub fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_latticedb")
}

/// A `latticedb` command with `args`.
pub fn command<S: AsRef<OsStr>>(args: &[S]) -> Command {
    let mut c = Command::new(bin());
    c.args(args);
    c
}

/// Runs `latticedb` with `args` to completion.
pub fn run<S: AsRef<OsStr>>(args: &[S]) -> Output {
    command(args).output().unwrap()
}

/// The creation time every database the tests compare byte for byte records (2025-12-14, the
/// time data/regenerate.sh pins).
pub const PINNED_TIME: &str = "1765670400";

/// A `latticedb` command with `args` and the creation time pinned to [`PINNED_TIME`] (the
/// reproducible-builds convention `build`, `import` and `refine` honour).
pub fn pinned<S: AsRef<OsStr>>(args: &[S]) -> Command {
    let mut c = command(args);
    c.env("SOURCE_DATE_EPOCH", PINNED_TIME);
    c
}

/// Runs `latticedb` with `args` and the creation time pinned, to completion.
pub fn run_pinned<S: AsRef<OsStr>>(args: &[S]) -> Output {
    pinned(args).output().unwrap()
}

/// `output` of a command that must have succeeded (its stderr in the panic otherwise).
pub fn ok(output: Output) -> Output {
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    output
}

/// The stderr of a command that must have failed.
pub fn failed(output: Output) -> String {
    assert!(
        !output.status.success(),
        "succeeded: {}",
        String::from_utf8_lossy(&output.stdout)
    );
    String::from_utf8_lossy(&output.stderr).into_owned()
}

/// The JSON a command that must have succeeded printed.
pub fn json(output: Output) -> serde_json::Value {
    serde_json::from_slice(&ok(output).stdout).unwrap()
}

/// The text a command that must have succeeded printed.
pub fn text(output: Output) -> String {
    String::from_utf8(ok(output).stdout).unwrap()
}

/// A path's string.
pub fn s(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// A command line as a user types it: `line` split at whitespace, then `tail` (paths, values
/// computed by the test).
pub fn args<'a>(line: &'a str, tail: &[&'a str]) -> Vec<&'a str> {
    line.split_whitespace()
        .chain(tail.iter().copied())
        .collect()
}

/// The subtask and lattice of the 3D star the command-line tests build, plan and refine: the
/// star on the 42-direction geodesic lattice up to D = 2, with radial step `epsilon`.
pub fn star_3d(epsilon: &str) -> Vec<String> {
    let lattice = "--subtask star --dims 3 --family geodesic --count 42 --max-radius 2";
    let mut a: Vec<String> = lattice.split_whitespace().map(String::from).collect();
    a.extend(["--epsilon".to_string(), epsilon.to_string()]);
    a
}

/// `build` (quiet) of the 3D star with epsilon 0.1 into `out`: 1 + 42 * 20 samples.
pub fn star_3d_args(out: &Path) -> Vec<String> {
    star_3d_args_with_epsilon(out, "0.1")
}

/// `build` (quiet) of the 3D star with step `epsilon` into `out`.
pub fn star_3d_args_with_epsilon(out: &Path, epsilon: &str) -> Vec<String> {
    let mut a = vec!["build".to_string(), "--quiet".to_string()];
    a.extend(star_3d(epsilon));
    a.extend(["--out".to_string(), s(out).to_string()]);
    a
}

/// The 3D star (epsilon 0.1) built by the command line into `dir/name`, its creation time
/// pinned so that files built and refined the same way are equal byte for byte.
pub fn star_3d_built(dir: &Path, name: &str) -> std::path::PathBuf {
    let path = dir.join(name);
    ok(run_pinned(&star_3d_args(&path)));
    path
}
