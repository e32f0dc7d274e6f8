//! `fingerprint`: a hash of every answer the library gives on a database (single predictions,
//! batches, verdicts, verdicts along lines, probabilities of every estimator and verdict), so
//! that a change meant to keep behaviour (a refactor, a faster path) can show the same bits
//! before and after: run it with both binaries and compare the lines.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use latticedb::db::Database;
use latticedb::integrate::{integrate, Density, Estimator, IntegrationParams};
use latticedb::predict::{Prediction, Predictor, Verdict, Verdicts};

use crate::setup;

/// Options of `fingerprint`.
#[derive(Debug, Args)]
pub struct FingerprintArgs {
    /// Random errors per database (uniform directions, radii up to 1.1 D).
    #[arg(long, default_value_t = 4096)]
    pub errors: usize,
    /// Database files (default: every file of data/ and the 6D/1004 star of the bench).
    pub files: Vec<PathBuf>,
}

/// FNV-1a over 64-bit words.
struct Hash(u64);

impl Hash {
    fn new() -> Hash {
        Hash(0xcbf2_9ce4_8422_2325)
    }

    fn word(&mut self, w: u64) {
        for byte in w.to_le_bytes() {
            self.0 ^= u64::from(byte);
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }

    fn f64(&mut self, x: f64) {
        self.word(x.to_bits());
    }

    fn prediction(&mut self, p: &Prediction, e_y: &[f64]) {
        self.word(u64::from(p.status == latticedb::predict::Status::Ok));
        for b in [
            p.success,
            p.success_boundary,
            p.success_conservative,
            p.success_optimistic,
            p.e_y_extrapolated,
        ] {
            self.word(u64::from(b));
        }
        self.word(match p.success_smooth {
            None => 2,
            Some(b) => u64::from(b),
        });
        for x in [
            p.success_interpolated,
            p.radius_lattice_units,
            p.boundary_radius_lattice_units,
            p.margin_lattice_units,
            p.unbiased_boundary_radius_lattice_units,
            p.conservative_boundary_radius_lattice_units,
        ] {
            self.f64(x);
        }
        self.word(u64::from(p.cell));
        for &y in e_y {
            self.f64(y);
        }
    }

    fn verdicts(&mut self, v: &Verdicts, cell: u32) {
        for verdict in Verdict::ALL {
            self.word(u64::from(v.get(verdict)));
        }
        self.word(u64::from(v.beyond));
        self.word(u64::from(cell));
    }
}

/// Runs `fingerprint`.
pub fn run(args: &FingerprintArgs) -> Result<()> {
    let files = if args.files.is_empty() {
        let mut files: Vec<PathBuf> = std::fs::read_dir(setup::workspace_root().join("data"))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "ldb"))
            .collect();
        files.sort();
        files.push(setup::database_6d(None)?);
        files
    } else {
        args.files.clone()
    };
    for file in &files {
        let db = Database::open(file).with_context(|| format!("opening {}", file.display()))?;
        println!("{}", fingerprint(&db, args.errors)?);
    }
    Ok(())
}

/// One line: the file's name and a hash of each family of answers.
fn fingerprint(db: &Database, n: usize) -> Result<String> {
    let p = Predictor::new(db);
    let m = p.output_dims();
    let mut errors = setup::random_errors(db, n, 7);
    // Some beyond D, the origin, and on a lattice direction.
    for (i, e) in errors.iter_mut().enumerate().step_by(97) {
        e.iter_mut()
            .for_each(|x| *x *= if i % 2 == 0 { 1.25 } else { 0.0 });
    }
    let model = p.fit_smooth()?;
    let smooth = p.with_smooth(&model);

    let mut single = Hash::new();
    let mut with_smooth = Hash::new();
    let mut verdicts = Hash::new();
    let mut lines = Hash::new();
    for e in &errors {
        let (pred, e_y) = p.predict(e)?;
        single.prediction(&pred, &e_y);
        let (pred, e_y) = smooth.predict(e)?;
        with_smooth.prediction(&pred, &e_y);
        let (v, cell) = smooth.verdicts(e, None)?;
        verdicts.verdicts(&v, cell);
        let velocity: Vec<f64> = e.iter().rev().map(|x| x * 0.5 + 1e-4).collect();
        let mut line = smooth.line(e, &velocity)?;
        for step in 0..6 {
            let (v, cell) = smooth.verdicts_on_line(&mut line, f64::from(step) * 0.37)?;
            lines.verdicts(&v, cell);
        }
    }

    let flat: Vec<f64> = errors.iter().flatten().copied().collect();
    let mut e_y = vec![0.0; errors.len() * m];
    let mut out = vec![Err(latticedb::predict::PredictError::TooLarge); errors.len()];
    p.predict_batch(&flat, &mut e_y, &mut out)?;
    let mut batch = Hash::new();
    for (i, answer) in out.iter().enumerate() {
        let answer = answer.as_ref().map_err(|e| anyhow::anyhow!("{e}"))?;
        batch.prediction(answer, &e_y[i * m..(i + 1) * m]);
    }

    let sigma: Vec<f64> = db
        .scales()
        .iter()
        .map(|s| s * db.max_radius() / 4.0)
        .collect();
    let mean: Vec<f64> = sigma.iter().map(|s| s * 0.3).collect();
    let gaussian = Density::Gaussian(latticedb::integrate::Gaussian::diagonal(&mean, &sigma)?);
    let mut probabilities = Hash::new();
    for verdict in [Verdict::Smooth, Verdict::Boundary, Verdict::Cautious] {
        for (estimator, samples) in [
            (Estimator::QuasiMonteCarlo, 1 << 14),
            (Estimator::Directional, 512),
        ] {
            let params = IntegrationParams {
                samples,
                estimator,
                verdict,
                seed: 3,
            };
            let i = integrate(&p, &gaussian, &params)?;
            for x in [
                i.probability,
                i.standard_error,
                i.probability_conservative,
                i.probability_optimistic,
                i.mass_beyond,
            ] {
                probabilities.f64(x);
            }
            probabilities.word(i.evaluations as u64);
        }
    }
    let name = db
        .path()
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    Ok(format!(
        "{name}: single {:016x} smooth {:016x} verdicts {:016x} lines {:016x} batch {:016x} \
         probabilities {:016x}",
        single.0, with_smooth.0, verdicts.0, lines.0, batch.0, probabilities.0
    ))
}
