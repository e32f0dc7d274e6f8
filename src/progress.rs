//! Progress of long commands (builds, refinement, validation) on standard error: a bar on a
//! terminal; elsewhere (a CI log, `nohup`, a pipe) a line at every tenth of the work, so that a
//! run of minutes never looks hung and its log says how far it got.

use std::io::IsTerminal;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};

/// A progress report for `total` units of work (simulations).
#[derive(Debug)]
pub struct Progress {
    bar: ProgressBar,
    lines: Option<Lines>,
}

/// The report without a terminal: a line at every tenth.
#[derive(Debug)]
struct Lines {
    what: String,
    total: u64,
    done: AtomicU64,
    started: Instant,
}

impl Progress {
    /// A report of `what` (e.g. "validate") over `total` units named `units`, of which `done`
    /// are done already (a resumed build); nothing at all unless `visible`.
    pub fn new(what: &str, units: &str, total: u64, done: u64, visible: bool) -> Progress {
        if !visible {
            return Progress {
                bar: ProgressBar::hidden(),
                lines: None,
            };
        }
        if !std::io::stderr().is_terminal() {
            return Progress {
                bar: ProgressBar::hidden(),
                lines: Some(Lines {
                    what: format!("{what}: {{done}}/{total} {units}"),
                    total,
                    done: AtomicU64::new(done),
                    started: Instant::now(),
                }),
            };
        }
        let bar = ProgressBar::new(total);
        bar.set_style(
            ProgressStyle::with_template(&format!(
                "{what} [{{elapsed_precise}}] {{wide_bar}} {{pos}}/{{len}} {units} ({{per_sec}}, \
                 ETA {{eta}}) {{msg}}"
            ))
            .expect("a valid template"),
        );
        bar.set_position(done.min(total));
        bar.reset_eta();
        Progress { bar, lines: None }
    }

    /// `n` more units done.
    pub fn inc(&self, n: u64) {
        self.bar.inc(n);
        if let Some(lines) = &self.lines {
            let before = lines.done.fetch_add(n, Ordering::Relaxed);
            let after = before + n;
            let tenth = |d: u64| (d * 10).checked_div(lines.total).unwrap_or(10);
            if tenth(after) > tenth(before) {
                eprintln!(
                    "{} ({} %, {:.0} s)",
                    lines
                        .what
                        .replace("{done}", &after.min(lines.total).to_string()),
                    100 * after.min(lines.total) / lines.total.max(1),
                    lines.started.elapsed().as_secs_f64()
                );
            }
        }
    }

    /// A note beside the bar (the round a refinement is in); a line of its own without a
    /// terminal.
    pub fn message(&self, text: String) {
        if let Some(lines) = &self.lines {
            let what = lines.what.split(':').next().unwrap_or_default();
            eprintln!("{what}: {text}");
        }
        self.bar.set_message(text);
    }

    /// The work is done: the bar is cleared.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}
