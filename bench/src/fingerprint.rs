//! `fingerprint`: a hash of every answer the library gives on a database (single predictions,
//! batches, verdicts, verdicts along lines, probabilities of every estimator and verdict), so
//! that a change meant to keep behaviour (a refactor, a faster path) can show the same bits
//! before and after: run it with both binaries and compare the lines.

use std::path::PathBuf;

use anyhow::Result;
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
        println!(
            "{}",
            fingerprint(&setup::open_database(file)?, args.errors)?
        );
    }
    Ok(())
}

/// One line: the file's name and a hash of each family of answers.
fn fingerprint(db: &Database, n: usize) -> Result<String> {
    let p = Predictor::new(db);
    let errors = errors(db, n);
    let model = p.fit_smooth()?;
    let smooth = p.with_smooth(&model);
    let one_by_one = one_by_one(&p, &smooth, &errors)?;
    let batch = batch(&p, &errors)?;
    let probabilities = probabilities(db, &p)?;
    let name = db
        .path()
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    Ok(format!(
        "{name}: single {:016x} smooth {:016x} verdicts {:016x} lines {:016x} batch {:016x} \
         probabilities {:016x}",
        one_by_one.single.0,
        one_by_one.smooth.0,
        one_by_one.verdicts.0,
        one_by_one.lines.0,
        batch.0,
        probabilities.0
    ))
}

/// `n` random errors inside the sampled region, with some beyond D, the origin, and some on a
/// lattice direction among them.
fn errors(db: &Database, n: usize) -> Vec<Vec<f64>> {
    let mut errors = setup::random_errors(db, n, 7);
    for (i, e) in errors.iter_mut().enumerate().step_by(97) {
        e.iter_mut()
            .for_each(|x| *x *= if i % 2 == 0 { 1.25 } else { 0.0 });
    }
    errors
}

/// The hashes of the answers asked one error at a time.
struct OneByOne {
    /// `predict` without the smooth model.
    single: Hash,
    /// `predict` with it.
    smooth: Hash,
    /// `verdicts`.
    verdicts: Hash,
    /// `verdicts_on_line` at six steps along a line through each error.
    lines: Hash,
}

fn one_by_one(p: &Predictor<'_>, smooth: &Predictor<'_>, errors: &[Vec<f64>]) -> Result<OneByOne> {
    let mut h = OneByOne {
        single: Hash::new(),
        smooth: Hash::new(),
        verdicts: Hash::new(),
        lines: Hash::new(),
    };
    for e in errors {
        let (pred, e_y) = p.predict(e)?;
        h.single.prediction(&pred, &e_y);
        let (pred, e_y) = smooth.predict(e)?;
        h.smooth.prediction(&pred, &e_y);
        let (v, cell) = smooth.verdicts(e, None)?;
        h.verdicts.verdicts(&v, cell);
        let velocity: Vec<f64> = e.iter().rev().map(|x| x * 0.5 + 1e-4).collect();
        let mut line = smooth.line(e, &velocity)?;
        for step in 0..6 {
            let (v, cell) = smooth.verdicts_on_line(&mut line, f64::from(step) * 0.37)?;
            h.lines.verdicts(&v, cell);
        }
    }
    Ok(h)
}

/// The hash of `predict_batch` over every error at once.
fn batch(p: &Predictor<'_>, errors: &[Vec<f64>]) -> Result<Hash> {
    let m = p.output_dims();
    let flat: Vec<f64> = errors.iter().flatten().copied().collect();
    let mut e_y = vec![0.0; errors.len() * m];
    let mut out = vec![Err(latticedb::predict::PredictError::TooLarge); errors.len()];
    p.predict_batch(&flat, &mut e_y, &mut out)?;
    let mut batch = Hash::new();
    for (i, answer) in out.iter().enumerate() {
        let answer = answer.as_ref().map_err(|e| anyhow::anyhow!("{e}"))?;
        batch.prediction(answer, &e_y[i * m..(i + 1) * m]);
    }
    Ok(batch)
}

/// The hash of the success probabilities of an off-centre Gaussian, for three verdicts with
/// both estimators.
fn probabilities(db: &Database, p: &Predictor<'_>) -> Result<Hash> {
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
            let i = integrate(p, &gaussian, &params)?;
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
    Ok(probabilities)
}
