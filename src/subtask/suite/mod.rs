//! The region suite: analytic subtasks drawn from seeded families, so that a claim about the
//! verdicts or the success probability is measured over many regions no one tuned for, not on
//! one friendly shape.
//!
//! A family names a kind of success region a real subtask can have (see [`Family`]); a seed
//! draws one instance of it (rotation, proportions, position of its features). `latticedb build
//! --subtask suite-wedge --seed 7 --dims 6` builds a database of instance 7; its recorded
//! parameters (family, seed, and a checksum of every number the seed drew) let `validate`,
//! `refine` and `import` re-create exactly that instance, and refuse a binary that would draw
//! another.
//!
//! The error axes are the paper's pose axes (metres, then radians at 1 cm : 0.3 rad), so 6D
//! instances mix units and every conversion at the edges is exercised; the regions are defined
//! in scaled lattice units, inside radius 2, with the origin well inside.

mod shapes;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde_json::json;

use super::analytic::{check_dims, mirrored_outputs, scaled};
use super::{
    check_error, pose_axes, ErrorAxis, Outcome, OutputAxis, StatusFlags, Subtask, SubtaskError,
};
use shapes::Shape;

/// A family of success regions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Family {
    /// Rotated, anisotropic, off-centre ellipsoids (convex, smooth).
    Ellipsoid,
    /// Lobed star-shaped regions, rotated (non-convex, smooth).
    Star,
    /// Stars with a narrow failure wedge: directions near a hyperplane, on one side, fail
    /// beyond a small radius.
    Wedge,
    /// Stars with a failure cone around one direction, beyond a small radius.
    Cone,
    /// Balls with an off-centre hole (not star-shaped).
    Hole,
    /// Thin slabs through the origin, cut to a ball.
    Slab,
    /// A core ball with two to four balls around it (not star-shaped in general).
    Lobes,
    /// Convex polytopes of 2K + 2 random faces: corners and edges.
    Corner,
    /// A boundary radius that jumps between neighbouring directions (a quadrant of directions
    /// reaches far, the rest near).
    Jump,
}

impl Family {
    /// Every family.
    pub const ALL: [Family; 9] = [
        Family::Ellipsoid,
        Family::Star,
        Family::Wedge,
        Family::Cone,
        Family::Hole,
        Family::Slab,
        Family::Lobes,
        Family::Corner,
        Family::Jump,
    ];

    /// The subtask kind it records: `suite-wedge`.
    pub fn kind(self) -> &'static str {
        match self {
            Family::Ellipsoid => "suite-ellipsoid",
            Family::Star => "suite-star",
            Family::Wedge => "suite-wedge",
            Family::Cone => "suite-cone",
            Family::Hole => "suite-hole",
            Family::Slab => "suite-slab",
            Family::Lobes => "suite-lobes",
            Family::Corner => "suite-corner",
            Family::Jump => "suite-jump",
        }
    }

    /// The family of a subtask kind, if it is one.
    pub fn of_kind(kind: &str) -> Option<Family> {
        Family::ALL.into_iter().find(|f| f.kind() == kind)
    }

    /// Whether every ray meets the region's boundary once (the paper's assumption).
    pub fn star_shaped(self) -> bool {
        !matches!(self, Family::Hole | Family::Lobes)
    }
}

/// Bumped whenever a family draws differently from the same seed: the recorded version then
/// tells an old database from this binary's instance.
const SUITE_VERSION: u32 = 1;

/// One instance of a family: a subtask with exact ground truth.
#[derive(Debug, Clone)]
pub struct Region {
    name: String,
    family: Family,
    seed: u64,
    axes: Vec<ErrorAxis>,
    outputs: Vec<OutputAxis>,
    shape: Shape,
}

impl Region {
    /// Instance `seed` of `family` in `dims` dimensions.
    pub fn new(family: Family, dims: usize, seed: u64) -> Result<Region, SubtaskError> {
        check_dims(dims)?;
        // One stream per family and seed: instance 3 of the wedge shares nothing with
        // instance 3 of the cone.
        let stream = Family::ALL.iter().position(|f| *f == family).unwrap_or(0) as u64;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream + 1);
        let shape = Shape::draw(family, dims, &mut rng);
        let axes = pose_axes(dims);
        let outputs = mirrored_outputs(&axes);
        Ok(Region {
            name: format!("{}-{dims}d", family.kind()),
            family,
            seed,
            axes,
            outputs,
            shape,
        })
    }

    /// The instance a database recorded, from its subtask name (`suite-wedge-6d`) and
    /// parameters; `None` when the name is not a suite family's.
    pub fn recorded(
        name: &str,
        parameters: &serde_json::Value,
    ) -> Option<Result<Region, SubtaskError>> {
        let (kind, dims) = name.rsplit_once('-')?;
        let family = Family::of_kind(kind)?;
        let dims = dims.strip_suffix('d')?.parse::<usize>().ok()?;
        let Some(seed) = parameters.get("seed").and_then(|s| s.as_u64()) else {
            return Some(Err(SubtaskError::InvalidParameters(format!(
                "{name}: the recorded parameters {parameters} have no seed"
            ))));
        };
        Some(Region::new(family, dims, seed))
    }

    /// The family.
    pub fn family(&self) -> Family {
        self.family
    }

    /// The seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Whether the error `s` in scaled lattice units succeeds: the exact ground truth.
    pub fn inside_scaled(&self, s: &[f64]) -> bool {
        self.shape.inside(s)
    }

    /// FNV-1a over the bits of every number the seed drew.
    fn checksum(&self) -> String {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for x in self.shape.numbers() {
            for b in x.to_bits().to_le_bytes() {
                h = (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
            }
        }
        format!("{h:016x}")
    }
}

impl Subtask for Region {
    crate::subtask::named_axes!();
    fn parameters(&self) -> serde_json::Value {
        json!({
            "kind": self.family.kind(),
            "seed": self.seed,
            "suite_version": SUITE_VERSION,
            "shape_checksum": self.checksum(),
        })
    }
    fn simulate(&self, error: &[f64]) -> Result<Outcome, SubtaskError> {
        check_error(&self.axes, error)?;
        let k = self.axes.len();
        let (s, _) = scaled(&self.axes, error);
        let s = &s[..k];
        // A smooth nonlinear e_y in the error's units: sin of the own coordinate plus a
        // quadratic coupling to the next.
        let output = (0..k)
            .map(|i| self.axes[i].to_physical(s[i].sin() + 0.25 * s[(i + 1) % k].powi(2)))
            .collect();
        let flags = if self.shape.inside(s) {
            StatusFlags::SUCCESS
        } else {
            StatusFlags::default()
        };
        Ok(Outcome { flags, output })
    }
}
