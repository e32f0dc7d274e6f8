//! The Slurm scripts (scripts/slurm/) on a real single-node Slurm: a build sharded over a job
//! array equals a local build, and ask/tell refinement steps as dependent job arrays equal
//! local ones, byte for byte. (Ask/tell itself: tests/ask_tell.rs; plan and import:
//! tests/plan.rs, tests/import.rs.)

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use common::{ask, json, ok, run, s, simulate_ask, star_3d_built, tell, PINNED_TIME};

/// A running single-node Slurm cluster, stopped when dropped.
struct Slurm {
    dir: PathBuf,
    conf: String,
}

impl Slurm {
    fn script() -> PathBuf {
        common::repo("tests/scripts/slurm-cluster.sh")
    }

    fn start(dir: PathBuf) -> Slurm {
        let out = ok(Command::new("bash")
            .arg(Slurm::script())
            .args(["start", s(&dir)])
            .output()
            .unwrap());
        let text = String::from_utf8_lossy(&out.stdout);
        let conf = text
            .trim()
            .strip_prefix("export SLURM_CONF=")
            .expect("the script prints SLURM_CONF")
            .to_string();
        Slurm { dir, conf }
    }

    fn command(&self, program: impl AsRef<std::ffi::OsStr>) -> Command {
        let mut c = Command::new(program);
        c.env("SLURM_CONF", &self.conf)
            .env("LATTICEDB", common::bin())
            .env("SOURCE_DATE_EPOCH", PINNED_TIME);
        c
    }

    /// Waits until no job of ours is queued or running.
    fn wait_idle(&self, limit: Duration) {
        let started = Instant::now();
        loop {
            let out = ok(self
                .command("squeue")
                .args(["-h", "-o", "%i %j %T"])
                .output()
                .unwrap());
            if out.stdout.is_empty() {
                return;
            }
            assert!(
                started.elapsed() < limit,
                "jobs still queued: {}",
                String::from_utf8_lossy(&out.stdout)
            );
            std::thread::sleep(Duration::from_millis(250));
        }
    }
}

impl Drop for Slurm {
    fn drop(&mut self) {
        let _ = Command::new("bash")
            .arg(Slurm::script())
            .args(["stop", s(&self.dir)])
            .output();
    }
}

#[test]
fn slurm_job_arrays_build_and_refine_as_a_local_run_does() {
    // Needs slurm-wlm and munge (installed by .ci/run, which sets LATTICEDB_REQUIRE_SLURM so that
    // the test cannot pass there without running).
    let have = Command::new("sh")
        .args([
            "-c",
            "command -v sbatch && command -v slurmctld && command -v munged",
        ])
        .output()
        .is_ok_and(|o| o.status.success());
    if !have {
        assert!(
            std::env::var_os("LATTICEDB_REQUIRE_SLURM").is_none(),
            "slurm is required here but not installed"
        );
        eprintln!("SKIPPED: no slurm-wlm and munge on this machine (.ci/run installs them)");
        return;
    }
    let started = Instant::now();
    let dir = tempfile::tempdir().unwrap();
    let slurm = Slurm::start(dir.path().join("slurm"));
    let scripts = common::repo("scripts/slurm");
    // A build sharded over a job array of 3, imported by a dependent job: equal to a local build.
    let local = star_3d_built(dir.path(), "local.ldb");
    let cluster = dir.path().join("cluster.ldb");
    ok(slurm
        .command("bash")
        .arg(scripts.join("build.sh"))
        .args([s(&cluster), "3"])
        .args(common::star_3d("0.1"))
        .env("WAIT", "1")
        .output()
        .unwrap());
    assert_eq!(
        std::fs::read(&local).unwrap(),
        std::fs::read(&cluster).unwrap(),
        "the sharded build differs from the local one"
    );
    // Two ask/tell steps as dependent job arrays, against two local ask/tell steps.
    let options = ["--max-simulations", "250", "--sigma", "0.5"];
    ok(slurm
        .command("bash")
        .arg(scripts.join("refine.sh"))
        .args([s(&cluster), "2", "2"])
        .args(options)
        .output()
        .unwrap());
    let asked = dir.path().join("ask.jsonl");
    let told = dir.path().join("told.jsonl");
    for _ in 0..2 {
        assert_eq!(ask(&local, &asked, &options), "asked");
        simulate_ask(&asked, &told);
        assert_eq!(tell(&local, &told, &options)["status"], "applied");
    }
    slurm.wait_idle(Duration::from_secs(120));
    let generation = |p: &Path| json(run(&["info", s(p), "--json"]))["generation"].as_u64();
    assert_eq!(generation(&cluster), Some(3));
    assert_eq!(
        std::fs::read(&local).unwrap(),
        std::fs::read(&cluster).unwrap(),
        "the Slurm refinement differs from the local one"
    );
    eprintln!("slurm test: {:.1} s", started.elapsed().as_secs_f64());
}
