//! Per-sequence rig solver: finds K rigid bones, their per-frame SE(3) motion and sparse
//! skinning weights for one vertex cache, by alternating closed-form steps:
//! motion-aware clustering (init) → [weights by simplex-constrained least squares →
//! transforms by residual weighted Procrustes]*, then Gaussian bones fitted to the weights.
//!
//! Shapes: rest [N], frames [T, N] (i = vertex, t = frame, k = bone). Bone motions
//! `world` are [T, K]: `world[t*K + k]` maps rest positions to frame t.

pub mod coarse;
pub mod init;
pub mod qp;
pub mod rest;
pub mod scale;
pub mod transforms;
pub mod weights;

use crate::error::RigError;
use crate::gaussian::GaussianBone;
use crate::math::{ProcrustesSums, Rigid};
use crate::metrics::bbox;
use crate::rig::Rig;
use crate::skinning::{Influences, MAX_INFLUENCES};
use glam::DVec3;
use rayon::prelude::*;
use serde::Serialize;
use std::time::Instant;

/// Solver settings; every field is a CLI flag of `rigmo convert`.
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SolverConfig {
    /// Bones requested (K).
    pub bones: usize,
    /// Influences per vertex (1..=4).
    pub max_influences: usize,
    /// Upper bound on weight/transform alternations: a number, or `auto` (the default),
    /// which sizes it to the sequence ([`Iterations::limit`]).
    pub iterations: Iterations,
    /// A stall is E_RMS improving by less than this fraction for `patience` iterations;
    /// the solve stops at one, after moving a bone if that still helps (see `alternate`).
    /// A number, or `auto` (the default), which sizes it to the iteration bound
    /// ([`Tolerance::at`]).
    pub tolerance: Tolerance,
    pub patience: usize,
    /// Picks among near-worst vertices when splitting clusters; the same seed gives the
    /// same bytes.
    pub seed: u64,
    /// Candidate bones per vertex in the weight step, beyond the ones it already uses.
    pub candidates: usize,
    /// Frames used by clustering (evenly spaced, incl. first/last).
    pub sample_frames: usize,
    /// Independent initialisations (split seeds `seed`, then hashes of it: [`init::restart_seed`]); each runs
    /// `pilot_iterations`, then successive halving picks the one carried on. Alternation
    /// from one clustering lands in a local minimum; a few starts are cheap next to the
    /// full solve.
    pub restarts: usize,
    pub pilot_iterations: usize,
    /// Sequences with more than twice this many vertices are searched on this many first
    /// (farthest point sampling in the rest pose; at least 16 per requested bone) and the
    /// full mesh is refined from that rig ([`coarse::subsample_size`]); 0 solves every
    /// sequence at full resolution.
    pub coarse_vertices: usize,
    /// Coarse searches on that subsample, with seeds `seed` and then hashes of it
    /// ([`init::coarse_seed`]); the one that ends at the lowest error on the subsample is
    /// refined on the full mesh ([`coarse_search`]). Only large meshes run them.
    pub coarse_tries: usize,
    /// Largest factor by which each alternation first carries the bone tracks further
    /// along their last step ([`Momentum`]); 0 turns it off.
    pub extrapolation: f64,
    /// Most rounds of bind-pose, weight and transform steps after the alternation
    /// ([`rest::refine`]; the weight step in one round of every
    /// [`rest::ROUNDS_PER_WEIGHT_STEP`]); `Auto` allows that many times the full-mesh
    /// alternation's bound ([`SolverConfig::rest_limit`]), and `Fixed(0)` keeps the first
    /// frame as the bind pose.
    pub rest_iterations: Iterations,
    /// Largest factor by which each bind-pose round first carries the tracks along their
    /// last round's step ([`rest::refine`]); 0, the default, keeps the rounds plain.
    pub rest_extrapolation: f64,
    /// Most stretch rounds after the bind-pose rounds ([`scale::refine`]: each bone's
    /// motion fitted as any affine map whose singular values lie in 0.5..2, rounded at the
    /// end to products of two float16 values, with the bind pose moved on where the bind-pose rounds
    /// may run and a weight step in one round of every [`rest::ROUNDS_PER_WEIGHT_STEP`]);
    /// `Auto` allows [`scale::AUTO_ROUNDS_FACTOR`] times as many as the bind-pose rounds ([`SolverConfig::scale_limit`]), and
    /// `Fixed(0)` keeps every bone rigid (SE(3) tracks only, v0.20.0's rigs).
    pub scale_iterations: Iterations,
    /// Largest factor by which each stretch round first carries the stretched tracks
    /// along their last round's step ([`scale::refine`], [`DEFAULT_SCALE_EXTRAPOLATION`]);
    /// 0 keeps the rounds plain.
    pub scale_extrapolation: f64,
    /// Whole solves with seeds `seed`, `seed + 1`, ... ([`best_of_tries`]); the rig that
    /// ends at the lowest error is kept. Rigs of different seeds differ by chance, so more
    /// tries buy a lower error for proportionally more time. The single-solve functions
    /// ([`solve`] and the other starts) run one solve at `seed`.
    pub tries: usize,
}

impl Default for SolverConfig {
    fn default() -> Self {
        SolverConfig {
            bones: DEFAULT_BONES,
            max_influences: 4,
            iterations: Iterations::Auto,
            tolerance: Tolerance::Auto,
            patience: 3,
            seed: 0,
            // More candidates let the weight step find the blends a vertex needs: at 60
            // iterations, 10 instead of 6 lowered E_RMS on 10 of the 12 non-exact shared
            // sequences (by 8-23% on the articulated ones) for 20-50% more time, and beat
            // 6 candidates with 90 iterations on all 5 compared. 12-20 were no better.
            candidates: 10,
            sample_frames: 24,
            restarts: 3,
            pilot_iterations: 5,
            coarse_vertices: coarse::DEFAULT_COARSE_VERTICES,
            coarse_tries: coarse::DEFAULT_COARSE_TRIES,
            extrapolation: DEFAULT_EXTRAPOLATION,
            rest_iterations: Iterations::Auto,
            rest_extrapolation: 0.0,
            scale_iterations: Iterations::Auto,
            scale_extrapolation: DEFAULT_SCALE_EXTRAPOLATION,
            tries: 1,
        }
    }
}

impl SolverConfig {
    /// The most bind-pose rounds for a sequence whose full-mesh alternation was bound to
    /// `iteration_limit` iterations. `Auto` gives the rounds [`rest::ROUNDS_PER_WEIGHT_STEP`]
    /// times that bound: a round with a weight step costs about one full-mesh iteration and
    /// one without about half (on cesium1 of `tools/large_caches.py`, the same bound with
    /// half the weight steps took 0.91× the whole solve's time, the rounds being about 0.4
    /// of its iterations), so they add at most about 1.5 times the alternation's time, and the rounds
    /// stop at the tolerance of a bound of at least 1000 ([`rest::rest_tolerance`]). A fixed
    /// 100 (the default before v0.14.0) stopped most rounds of long solves at the bound
    /// while they still gained (session-23 note on issue 6), and so did the alternation's
    /// own bound on large meshes (session 28).
    pub fn rest_limit(&self, iteration_limit: usize) -> usize {
        rounds_limit(self.rest_iterations, iteration_limit)
    }

    /// The most scale rounds for a sequence whose full-mesh alternation was bound to
    /// `iteration_limit` iterations: `Auto` gives [`scale::AUTO_ROUNDS_FACTOR`] times what
    /// `Auto` gives the bind-pose rounds ([`SolverConfig::rest_limit`]); the rounds stop
    /// at the same stall level, on the MD2 characters long before it.
    pub fn scale_limit(&self, iteration_limit: usize) -> usize {
        match self.scale_iterations {
            Iterations::Auto => rounds_limit(Iterations::Auto, iteration_limit).saturating_mul(scale::AUTO_ROUNDS_FACTOR),
            fixed => rounds_limit(fixed, iteration_limit),
        }
    }
}

/// The bound of rounds after an alternation bound to `iteration_limit`: `Auto` gives
/// [`rest::ROUNDS_PER_WEIGHT_STEP`] times it.
fn rounds_limit(bound: Iterations, iteration_limit: usize) -> usize {
    match bound {
        Iterations::Fixed(n) => n,
        Iterations::Auto => iteration_limit.saturating_mul(rest::ROUNDS_PER_WEIGHT_STEP),
    }
}

/// The solver's upper bound on alternations.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Iterations {
    /// As many as fit [`AUTO_ITERATION_WORK`] vertex-frame-iterations, within
    /// [`AUTO_ITERATIONS_MIN`]..=[`AUTO_ITERATIONS_MAX`].
    Auto,
    Fixed(usize),
}

/// The work `Iterations::Auto` spends, in vertices × frames × iterations. A solve costs
/// about 50-170 ns per vertex-frame-iteration on the 2-core development machine (K = 32;
/// the most on short sequences, where the per-vertex work that does not grow with the
/// frames weighs more), so this caps an automatic solve at roughly 15-50 s there up to the
/// 3,000,000 vertex-frames where [`AUTO_ITERATIONS_MIN`] takes over (dembones_bone's 994
/// iterations took 33 s with v0.9.0; a mesh searched on a subsample has a bound for each
/// stage: 8,640 × 35 vertex-frames took 53 s); beyond, the
/// 100 iterations take longer (84 s and 486 MB for a 40,000-vertex, 500-frame sheet from
/// `tools/large_caches.py sheet DIR --frames 500`, v0.9.0). The alternation keeps
/// gaining long after 100 iterations where its bone swaps still pay: against a fixed 100,
/// this lowered E_RMS by 12% in geometric mean over 11 non-exact shared sequences and a
/// 10,000-vertex soft body (fox_walk by 40%, morphsphere by 47%) for 1.97× the time, and
/// raised it on none: a longer solve follows the same descent until the last iterations
/// of the shorter one (which stop re-seeding and swapping), and the best rig is kept. The
/// tolerance still ends converged solves early (session-10 note on issue 6).
pub const AUTO_ITERATION_WORK: f64 = 3e8;
/// Fewest iterations `auto` allows: the fixed default before it, which large sequences keep.
pub const AUTO_ITERATIONS_MIN: usize = 100;
/// Most iterations `auto` allows, so that tiny sequences end in bounded time too.
pub const AUTO_ITERATIONS_MAX: usize = 1000;

impl Iterations {
    /// The bound for a sequence of `vertices` × `frames`.
    pub fn limit(self, vertices: usize, frames: usize) -> usize {
        self.limit_for_work(vertices, frames, AUTO_ITERATION_WORK)
    }

    /// The bound of the full-mesh alternation that follows a coarse search: `Auto` spends
    /// [`coarse::FULL_MESH_WORK_FACTOR`] times the work there, within the same range.
    pub fn full_mesh_limit(self, vertices: usize, frames: usize) -> usize {
        self.limit_for_work(vertices, frames, coarse::FULL_MESH_WORK_FACTOR * AUTO_ITERATION_WORK)
    }

    fn limit_for_work(self, vertices: usize, frames: usize, budget: f64) -> usize {
        match self {
            Iterations::Fixed(n) => n,
            Iterations::Auto => {
                let work = (vertices.max(1) as f64) * (frames.max(1) as f64);
                ((budget / work).floor() as usize).clamp(AUTO_ITERATIONS_MIN, AUTO_ITERATIONS_MAX)
            }
        }
    }
}

impl std::fmt::Display for Iterations {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Iterations::Auto => f.write_str("auto"),
            Iterations::Fixed(n) => write!(f, "{n}"),
        }
    }
}

impl std::str::FromStr for Iterations {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s.eq_ignore_ascii_case("auto") {
            return Ok(Iterations::Auto);
        }
        s.parse::<usize>()
            .map(Iterations::Fixed)
            .map_err(|_| format!("expected a non-negative integer or \"auto\", found {s:?}"))
    }
}

impl Serialize for Iterations {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        match self {
            Iterations::Auto => serializer.serialize_str("auto"),
            Iterations::Fixed(n) => serializer.serialize_u64(*n as u64),
        }
    }
}

impl<'de> serde::Deserialize<'de> for Iterations {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        // A visitor rather than an untagged enum, so a bad value is named in the error.
        struct Visitor;
        impl serde::de::Visitor<'_> for Visitor {
            type Value = Iterations;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a non-negative integer or \"auto\"")
            }
            fn visit_u64<E: serde::de::Error>(self, n: u64) -> Result<Iterations, E> {
                usize::try_from(n)
                    .map(Iterations::Fixed)
                    .map_err(|_| E::custom(format!("{n} iterations is too many")))
            }
            fn visit_i64<E: serde::de::Error>(self, n: i64) -> Result<Iterations, E> {
                u64::try_from(n)
                    .map_err(|_| E::invalid_value(serde::de::Unexpected::Signed(n), &self))
                    .and_then(|n| self.visit_u64(n))
            }
            fn visit_str<E: serde::de::Error>(self, s: &str) -> Result<Iterations, E> {
                s.parse().map_err(E::custom)
            }
        }
        deserializer.deserialize_any(Visitor)
    }
}

/// The solver's stall level: the relative E_RMS gain per iteration below which an
/// iteration counts towards a stall.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Tolerance {
    /// [`AUTO_TOLERANCE_GAIN`] over the stage's iteration bound: a pace that would gain
    /// less than that over the whole bound is a stall.
    Auto,
    Fixed(f64),
}

/// The gain over a whole iteration bound that `Tolerance::Auto` calls a stall: 1e-3 per
/// iteration at 100 iterations (the fixed default before it, which large sequences keep),
/// 1e-4 at 1000. A fixed level made a long solve swap bones (which starts at 10× the
/// level) as eagerly as a short one, although it had ten times the iterations to let each
/// bone layout settle. Against the fixed 1e-3, at the other defaults: E_RMS 0.927× in
/// geometric mean over 39 solves (the 10 non-exact shared sequences at seeds 0-2, five
/// larger caches at seeds 0-1), 24 of them more than 2% better and four more than 2%
/// worse (at most 5.5%), for 1.10× the time at seed 0. A gain of 0.03 instead was worse
/// than 0.1 on 9 of 14 of those sequences at seed 0 (session-22 note on issue 6).
pub const AUTO_TOLERANCE_GAIN: f64 = 0.1;

impl Tolerance {
    /// The level for a stage of at most `limit` iterations.
    pub fn at(self, limit: usize) -> f64 {
        match self {
            Tolerance::Fixed(level) => level,
            Tolerance::Auto => AUTO_TOLERANCE_GAIN / limit.max(1) as f64,
        }
    }
}

impl std::fmt::Display for Tolerance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Tolerance::Auto => f.write_str("auto"),
            Tolerance::Fixed(level) => write!(f, "{level}"),
        }
    }
}

impl std::str::FromStr for Tolerance {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s.eq_ignore_ascii_case("auto") {
            return Ok(Tolerance::Auto);
        }
        match s.parse::<f64>() {
            Ok(level) if level >= 0.0 && level.is_finite() => Ok(Tolerance::Fixed(level)),
            _ => Err(format!("expected a non-negative number or \"auto\", found {s:?}")),
        }
    }
}

impl Serialize for Tolerance {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        match self {
            Tolerance::Auto => serializer.serialize_str("auto"),
            Tolerance::Fixed(level) => serializer.serialize_f64(*level),
        }
    }
}

impl<'de> serde::Deserialize<'de> for Tolerance {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        // A visitor rather than an untagged enum, so a bad value is named in the error.
        struct Visitor;
        impl serde::de::Visitor<'_> for Visitor {
            type Value = Tolerance;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a non-negative number or \"auto\"")
            }
            fn visit_f64<E: serde::de::Error>(self, level: f64) -> Result<Tolerance, E> {
                if level >= 0.0 && level.is_finite() {
                    Ok(Tolerance::Fixed(level))
                } else {
                    Err(E::custom(format!("tolerance {level} is not a non-negative number")))
                }
            }
            fn visit_u64<E: serde::de::Error>(self, n: u64) -> Result<Tolerance, E> {
                self.visit_f64(n as f64)
            }
            fn visit_i64<E: serde::de::Error>(self, n: i64) -> Result<Tolerance, E> {
                self.visit_f64(n as f64)
            }
            fn visit_str<E: serde::de::Error>(self, s: &str) -> Result<Tolerance, E> {
                s.parse().map_err(E::custom)
            }
        }
        deserializer.deserialize_any(Visitor)
    }
}

/// Longest run of the inner dimension one matrix-kernel call sums over. gemm splits a
/// longer one into blocks sized from the CPU's L1 cache (never below 512), and the blocks
/// decide the order of the additions, so without this cap a sequence of more than 170
/// frames (the weight step's inner dimension is 3T) could give other bytes on a CPU with
/// another cache.
const MAX_INNER_RUN: usize = 512;

/// `dst = lhs · rhs` in f64 with `lhs` [rows, inner] row-major and `rhs` [inner, cols]:
/// row-major, or with `rhs_transposed` the transpose of a row-major [cols, inner]. `dst`
/// is resized to [rows, cols] row-major. Single-threaded: callers run it per fixed-size
/// block of vertices in parallel, so the result does not depend on the thread count. The
/// inner dimension is summed in equal runs of at most [`MAX_INNER_RUN`], added in order,
/// so it does not depend on the CPU's cache sizes either.
pub(crate) fn block_product(dst: &mut Vec<f64>, lhs: &[f64], rhs: &[f64], rows: usize, inner: usize, cols: usize, rhs_transposed: bool) {
    assert!(
        lhs.len() >= rows * inner && rhs.len() >= inner * cols,
        "block product operands too short"
    );
    dst.clear();
    dst.resize(rows * cols, 0.0);
    let (rhs_cs, rhs_rs) = if rhs_transposed { (inner as isize, 1) } else { (1, cols as isize) };
    let runs = inner.div_ceil(MAX_INNER_RUN).max(1);
    let run = inner.div_ceil(runs);
    let mut start = 0;
    while start < inner {
        let len = run.min(inner - start);
        let rhs_offset = if rhs_transposed { start } else { start * cols };
        // SAFETY: the lengths were checked above against the strides given; this run reads
        // columns start..start+len of `lhs` and the matching rows of `rhs`, and `dst` is a
        // separate, live buffer of exactly rows×cols elements.
        unsafe {
            gemm::gemm(
                rows,
                cols,
                len,
                dst.as_mut_ptr(),
                1,
                cols as isize,
                start > 0,
                lhs.as_ptr().add(start),
                1,
                inner as isize,
                rhs.as_ptr().add(rhs_offset),
                rhs_cs,
                rhs_rs,
                1.0,
                1.0,
                false,
                false,
                false,
                gemm::Parallelism::None,
            );
        }
        start += len;
    }
}

/// What happened during a solve, for reports.
#[derive(Clone, Debug, Default, Serialize)]
pub struct SolveReport {
    pub bones_requested: usize,
    pub bones_used: usize,
    /// Bones removed at the end because no vertex kept weight on them.
    pub bones_pruned: usize,
    /// Bones re-seeded on a badly fit region: ones that lost all weight during the
    /// alternation, and the least useful one, moved when the solve stalled.
    pub bones_reseeded: usize,
    pub iterations: usize,
    /// The bound `iterations` was held to (`SolverConfig::iterations` for this sequence;
    /// after a coarse search, [`Iterations::full_mesh_limit`]).
    pub iteration_limit: usize,
    /// The stall level of the full-mesh alternation (`SolverConfig::tolerance` at
    /// [`Iterations::limit`] of this sequence, which is `iteration_limit` unless a coarse
    /// search ran).
    pub tolerance: f64,
    /// Vertices of the coarse search ([`coarse`]); 0 when the whole solve ran on all of them.
    pub coarse_vertices: usize,
    /// Iterations of the coarse search whose rig was kept, before the `iterations` on the
    /// full mesh.
    pub coarse_iterations: usize,
    /// E_RMS on the subsample at the end of each coarse search ([`coarse_search`]), in
    /// the order they ran (empty without one), and the index of the one kept.
    pub coarse_e_rms: Vec<f64>,
    pub coarse_picked: usize,
    /// Starts set aside by the halving that took over the rest of the bound after the
    /// picked one ended early ([`continue_set_aside`]; in the coarse search on a large
    /// mesh), and the iterations they ran. `iterations` and `e_rms_history` are those of
    /// the start whose rig was kept.
    pub set_aside_starts: usize,
    pub set_aside_iterations: usize,
    /// E_RMS after initialisation and after each iteration.
    pub e_rms_history: Vec<f64>,
    /// Rounds of the bind-pose refinement after the alternation ([`rest::refine`]), the
    /// E_RMS they ended at, and the farthest any bind position moved from the first
    /// frame by the end of the solve (the stretch rounds move it on), as a fraction of its
    /// bounding-box diagonal; `rest_limit` is the bound the rounds were held to
    /// ([`SolverConfig::rest_limit`]).
    pub rest_iterations: usize,
    pub rest_limit: usize,
    pub rest_e_rms: f64,
    pub rest_moved: f64,
    /// Rounds of the stretch refinement after the bind-pose rounds ([`scale::refine`]),
    /// the bound they were held to ([`SolverConfig::scale_limit`]), the E_RMS they ended at
    /// (the solve's last; `rest_e_rms` when none ran), and how many bones' tracks carry a
    /// scale other than 1 in some frame.
    pub scale_iterations: usize,
    pub scale_limit: usize,
    pub scale_e_rms: f64,
    pub scaled_bones: usize,
    /// The seed of the solve whose rig was kept (`SolverConfig::seed`, or a later one of
    /// its `tries`).
    pub seed: u64,
    /// Wall-clock seconds of the kept solve's stages. The only part of a report that
    /// changes from run to run.
    pub seconds: StageSeconds,
}

/// Wall-clock seconds per stage of one solve, so that a user can see where a long solve
/// went and which bound (`--iterations`, `--rest-iterations`, `--scale-iterations`) to
/// lower.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct StageSeconds {
    /// From the start of the solve to the end of the alternation: the starts (clustering,
    /// the network's proposal), the pilots, the coarse search and the full-mesh
    /// alternation.
    pub search: f64,
    /// The bind-pose rounds ([`rest::refine`]).
    pub bind_pose: f64,
    /// The stretch rounds ([`scale::refine`]) with the dropping of small stretches and
    /// their rounding to what the files hold.
    pub stretch: f64,
}

/// One progress event: which stage and, during the alternation, the current E_RMS.
#[derive(Clone, Debug)]
pub enum Progress {
    Clustering {
        clusters: usize,
        target: usize,
    },
    /// `vertices`: how many the iteration ran on (fewer than the mesh's in a coarse search).
    Iteration {
        iteration: usize,
        of: usize,
        e_rms: f64,
        vertices: usize,
    },
    /// A bind-pose round after the alternation ([`rest::refine`]), counting from 1 to at
    /// most `of`.
    BindPose {
        round: usize,
        of: usize,
        e_rms: f64,
    },
    /// A scale round after the bind-pose rounds ([`scale::refine`]), counting from 1 to at
    /// most `of`.
    Scale {
        round: usize,
        of: usize,
        e_rms: f64,
    },
    /// Whole solve `index` (from 1) of `of` in [`best_of_tries`], with seed `seed`; the
    /// counts that follow start again from the beginning.
    Try {
        index: usize,
        of: usize,
        seed: u64,
    },
    /// Coarse search `index` (from 1) of `of` ([`SolverConfig::coarse_tries`]) on a
    /// subsample of `vertices` vertices, sent only when there is more than one; its
    /// iterations count from the beginning again.
    CoarseSearch {
        index: usize,
        of: usize,
        vertices: usize,
    },
}

/// Borrowed view of a sequence: rest positions and frames as stored by the converter.
pub struct Sequence<'a> {
    /// [N] rest pose (the first frame).
    pub rest: &'a [DVec3],
    /// [T, N] positions, frame-major.
    pub frames: &'a [[f32; 3]],
    pub vertices: usize,
    pub frame_count: usize,
}

impl<'a> Sequence<'a> {
    pub fn new(rest: &'a [DVec3], frames: &'a [[f32; 3]]) -> Result<Self, RigError> {
        let n = rest.len();
        if n == 0 {
            return Err(RigError::NoVertices);
        }
        if frames.is_empty() {
            return Err(RigError::NoFrames);
        }
        if !frames.len().is_multiple_of(n) {
            return Err(RigError::FrameSizeMismatch {
                got: frames.len(),
                frames: frames.len() / n,
                vertices: n,
            });
        }
        for (idx, p) in frames.iter().enumerate() {
            if !p.iter().all(|c| c.is_finite()) {
                return Err(RigError::NonFinite {
                    frame: idx / n,
                    vertex: idx % n,
                });
            }
        }
        for (i, p) in rest.iter().enumerate() {
            if !p.is_finite() {
                return Err(RigError::NonFinite { frame: 0, vertex: i });
            }
        }
        Ok(Sequence {
            rest,
            frames,
            vertices: n,
            frame_count: frames.len() / n,
        })
    }

    #[inline]
    pub fn pos(&self, t: usize, i: usize) -> DVec3 {
        let p = self.frames[t * self.vertices + i];
        DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)
    }

    pub fn diagonal(&self) -> f64 {
        let (lo, hi) = bbox(self.rest);
        (hi - lo).length()
    }
}

/// Evenly spaced frame indices, first and last included, at most `count`.
pub fn sample_frames(frames: usize, count: usize) -> Vec<usize> {
    let count = count.clamp(1, frames);
    if count == 1 {
        return vec![0];
    }
    let mut out: Vec<usize> = (0..count)
        .map(|j| ((j * (frames - 1)) as f64 / (count - 1) as f64).round() as usize)
        .collect();
    out.dedup();
    out
}

/// Runs `solve_once` (any of the solve functions, for one start) `cfg.tries` times with
/// seeds `cfg.seed`, `cfg.seed + 1`, ..., and keeps the rig whose solve ended at the
/// lowest error (`SolveReport::scale_e_rms`, its last stage's; the earlier of equal
/// ones). A try that fails ends the whole run with its error; `tries` = 0 is refused by the first solve. With more
/// than one try, each starts with [`Progress::Try`], so that a progress display can say
/// which solve its counts belong to; `solve_once` reports to the `progress` it is given.
pub fn best_of_tries(
    cfg: &SolverConfig,
    progress: &mut dyn FnMut(Progress),
    mut solve_once: impl FnMut(&SolverConfig, &mut dyn FnMut(Progress)) -> Result<(Rig, SolveReport), RigError>,
) -> Result<(Rig, SolveReport), RigError> {
    let mut best: Option<(Rig, SolveReport)> = None;
    let tries = cfg.tries.max(1);
    for t in 0..tries {
        let one = SolverConfig {
            seed: cfg.seed.wrapping_add(t as u64),
            ..cfg.clone()
        };
        if tries > 1 {
            progress(Progress::Try {
                index: t + 1,
                of: tries,
                seed: one.seed,
            });
        }
        let (rig, report) = solve_once(&one, progress)?;
        if best.as_ref().is_none_or(|(_, kept)| report.scale_e_rms < kept.scale_e_rms) {
            best = Some((rig, report));
        }
    }
    Ok(best.expect("at least one try"))
}

/// Finds the rig. `progress` is called from the solving thread only.
pub fn solve(seq: &Sequence, cfg: &SolverConfig, progress: &mut dyn FnMut(Progress)) -> Result<(Rig, SolveReport), RigError> {
    solve_with_proposal(seq, cfg, None, progress)
}

/// A partition into `k` parts proposed as a start (labels, k), made only when needed.
pub type Proposal<'a> = &'a mut dyn FnMut() -> Result<(Vec<u32>, usize), RigError>;

/// A [`Proposal`] borrowed for less than its closure lives, so that several searches can
/// use one in turn.
type ProposalFor<'r, 'f> = &'r mut (dyn FnMut() -> Result<(Vec<u32>, usize), RigError> + 'f);

/// As [`solve`], with a proposed partition (for example each vertex's strongest bone under
/// the RigMo network) as one more start after the clustering restarts: it is refined as
/// [`solve_from_labels`] refines it, runs the same pilot, and goes on only if it beats
/// them. It is made and tried last, so where clustering is already exact it costs nothing.
/// On a large mesh ([`coarse::subsample_size`]) the starts and the search run on a
/// subsample, the proposal read at its vertices, and the alternation then goes on over
/// the whole mesh from the rig found there.
pub fn solve_with_proposal(
    seq: &Sequence,
    cfg: &SolverConfig,
    proposal: Option<Proposal>,
    progress: &mut dyn FnMut(Progress),
) -> Result<(Rig, SolveReport), RigError> {
    let started = Instant::now();
    validate(cfg)?;
    let n = seq.vertices;
    let t_count = seq.frame_count;
    let k_req = cfg.bones.min(n);
    let diag = seq.diagonal();
    let limit = cfg.iterations.limit(n, t_count);
    let report = SolveReport {
        bones_requested: cfg.bones,
        iteration_limit: limit,
        tolerance: cfg.tolerance.at(limit),
        ..Default::default()
    };
    let Some(size) = coarse::subsample_size(n, cfg.coarse_vertices, cfg.bones) else {
        let state = search(seq, cfg, proposal, progress)?;
        let report = SolveReport {
            set_aside_starts: state.set_aside.0,
            set_aside_iterations: state.set_aside.1,
            ..report
        };
        return Ok(finish(seq, cfg, state, report, k_req, started, progress));
    };
    // 1-2 on a subsample, then 2 again on the full mesh from its rig.
    let sub = coarse::subsample(seq, size);
    let sub_seq = sub.sequence();
    let (coarse_state, coarse_e_rms, coarse_picked) = match proposal {
        Some(make) => {
            let mut on_subsample = || -> Result<(Vec<u32>, usize), RigError> {
                let (labels, k) = make()?;
                check_labels(seq, &labels, k)?;
                Ok((sub.picked.iter().map(|&i| labels[i as usize]).collect(), k))
            };
            coarse_search(&sub_seq, cfg, Some(&mut on_subsample), progress)?
        }
        None => coarse_search(&sub_seq, cfg, None, progress)?,
    };
    // The stall level stays the sequence's own (`report.tolerance`): the longer bound only
    // lets a solve that still gains at that level go on.
    let full_limit = cfg.iterations.full_mesh_limit(n, t_count);
    let report = SolveReport {
        iteration_limit: full_limit,
        coarse_vertices: sub_seq.vertices,
        coarse_iterations: coarse_state.iterations_done,
        coarse_e_rms,
        coarse_picked,
        set_aside_starts: coarse_state.set_aside.0,
        set_aside_iterations: coarse_state.set_aside.1,
        ..report
    };
    let influences = coarse::lift(&coarse_state.influences, &sub.nearest);
    let mut state = State::start(seq, influences, coarse_state.world, coarse_state.k, diag);
    state.reseeded = coarse_state.reseeded;
    alternate(seq, cfg, &mut state, full_limit, true, diag, progress);
    Ok(finish(seq, cfg, state, report, k_req, started, progress))
}

/// The searches of a coarse solve: `cfg.coarse_tries` of them on the subsample, the first
/// with `cfg.seed` and the others with [`init::coarse_seed`]s, each a whole [`search`];
/// the state of the lowest error (of equal ones, the first) is returned, with every
/// search's E_RMS on the subsample and the kept one's index; once one is exact, no more
/// run. A search ends in a local minimum that its seed decides (seeds 0-2 of six large
/// caches ended up to 19% apart), and the error at the end of a whole search ranks them
/// better than the short pilots inside one, though not perfectly: of 8 second searches
/// kept over 18 solves, 3 ended worse on the full mesh (session-26 note on issue 6). On a
/// large mesh a search costs a fraction of the full-mesh refinement that follows it.
fn coarse_search(
    sub_seq: &Sequence,
    cfg: &SolverConfig,
    proposal: Option<ProposalFor<'_, '_>>,
    progress: &mut dyn FnMut(Progress),
) -> Result<(State, Vec<f64>, usize), RigError> {
    let tries = cfg.coarse_tries.max(1);
    let (n, t_count, diag) = (sub_seq.vertices, sub_seq.frame_count, sub_seq.diagonal());
    // The proposal is made once, for the first search that asks for it.
    let mut made: Option<(Vec<u32>, usize)> = None;
    let mut cached = proposal.map(|make| {
        let made = &mut made;
        move || -> Result<(Vec<u32>, usize), RigError> {
            if made.is_none() {
                *made = Some(make()?);
            }
            Ok(made.clone().expect("made above"))
        }
    });
    let mut errors = Vec::with_capacity(tries);
    let mut best: Option<(State, usize)> = None;
    for index in 0..tries {
        if best
            .as_ref()
            .is_some_and(|(b, _)| crate::metrics::e_rms_from_sum(b.err, n, t_count, diag) <= EXACT_E_RMS)
        {
            break;
        }
        if tries > 1 {
            progress(Progress::CoarseSearch {
                index: index + 1,
                of: tries,
                vertices: n,
            });
        }
        let cfg_try = SolverConfig {
            seed: init::coarse_seed(cfg.seed, index),
            ..cfg.clone()
        };
        let proposal = cached.as_mut().map(|f| f as ProposalFor<'_, '_>);
        let state = search(sub_seq, &cfg_try, proposal, progress)?;
        errors.push(crate::metrics::e_rms_from_sum(state.err, n, t_count, diag));
        if best.as_ref().is_none_or(|(b, _)| state.err < b.err) {
            best = Some((state, index));
        }
    }
    let (state, picked) = best.expect("at least one coarse search");
    Ok((state, errors, picked))
}

/// Steps 1-2 of a solve: the starts, their pilots and halving, and the alternation of the
/// one carried on.
fn search(
    seq: &Sequence,
    cfg: &SolverConfig,
    proposal: Option<ProposalFor<'_, '_>>,
    progress: &mut dyn FnMut(Progress),
) -> Result<State, RigError> {
    let n = seq.vertices;
    let t_count = seq.frame_count;
    let k_req = cfg.bones.min(n);
    let diag = seq.diagonal();
    let samples = sample_frames(t_count, cfg.sample_frames);

    let limit = cfg.iterations.limit(n, t_count);
    // 1. Motion-aware clustering into at most K rigid parts, from a few split seeds, and the
    //    proposal; each start runs a short pilot and the best one goes on.
    let restarts = cfg.restarts.max(1);
    let pilot = if restarts + proposal.is_some() as usize > 1 {
        cfg.pilot_iterations.min(limit)
    } else {
        0
    };
    let exact = |c: &State| crate::metrics::e_rms_from_sum(c.err, n, t_count, diag) <= EXACT_E_RMS;
    let mut starts: Vec<State> = Vec::new();
    let consider = |labels: Vec<u32>, starts: &mut Vec<State>, progress: &mut dyn FnMut(Progress)| {
        let mut state = State::from_labels(seq, &labels, diag);
        alternate(seq, cfg, &mut state, pilot, false, diag, progress);
        starts.push(state);
    };
    for r in 0..restarts {
        let labels = init::cluster(seq, &samples, k_req, init::restart_seed(cfg.seed, r), progress);
        consider(labels, &mut starts, progress);
        if starts.iter().any(exact) {
            break;
        }
    }
    if let Some(make) = proposal {
        if !starts.iter().any(exact) {
            let (labels, k) = make()?;
            check_labels(seq, &labels, k)?;
            let labels = partition_start(seq, cfg, &samples, labels, k, progress);
            consider(labels, &mut starts, progress);
        }
    }
    let (mut state, runners_up) = successive_halving(seq, cfg, starts, diag, progress);
    let left = limit.saturating_sub(state.iterations_done);
    alternate(seq, cfg, &mut state, left, true, diag, progress);
    Ok(continue_set_aside(seq, cfg, state, runners_up, diag, progress))
}

/// A solve that ended before its bound (its swap cycles stopped paying) hands the rest of
/// the bound to the starts [`successive_halving`] set aside, best first, each going on
/// while at least [`HALVING_GROWTH`] times its iterations so far are left; the best rig
/// wins. The halving's ranking after 20 iterations is a weak guide where swaps decide the
/// layout: on morphsphere at seed 2 the start it picked ended at E_RMS 0.60 after 213 of
/// 740 iterations, and the one it set aside reached 0.26 alone.
fn continue_set_aside(
    seq: &Sequence,
    cfg: &SolverConfig,
    mut state: State,
    set_aside: Vec<State>,
    diag: f64,
    progress: &mut dyn FnMut(Progress),
) -> State {
    let (n, t_count) = (seq.vertices, seq.frame_count);
    let limit = cfg.iterations.limit(n, t_count);
    let picked_done = state.iterations_done;
    let mut spent = picked_done;
    let mut continued = 0;
    for mut other in set_aside {
        if crate::metrics::e_rms_from_sum(state.err, n, t_count, diag) <= EXACT_E_RMS {
            break;
        }
        let left = limit.saturating_sub(spent).min(limit.saturating_sub(other.iterations_done));
        if left < HALVING_GROWTH * other.iterations_done.max(1) {
            continue;
        }
        let before = other.iterations_done;
        other.progress_offset = spent.saturating_sub(before);
        alternate(seq, cfg, &mut other, left, true, diag, progress);
        spent += other.iterations_done - before;
        continued += 1;
        if other.err < state.err {
            state = other;
        }
    }
    state.set_aside = (continued, spent - picked_done);
    state
}

/// How much longer each round of [`successive_halving`] runs its survivors: to 4× the
/// iterations they have done. Doubling left the ranking too early: over 28 seeded solves
/// of 7 shared sequences, 4× picked a better rig than 2× in 4 and a worse one in none, for
/// 8-12% more time (`--init auto`).
const HALVING_GROWTH: usize = 4;

/// Picks one of the piloted starts: the better half (by error; of equal ones, the earlier)
/// goes on to [`HALVING_GROWTH`] times its iterations, and so on until one is left. The
/// ranking after a few iterations is a weak guide: on fox_walk a start that led after 5
/// iterations ended 40% worse after 60 than one it beat. Against picking the best pilot,
/// over the same 28 solves (growth 2) it picked a better final rig in 12 (by up to 38%) and
/// a worse one in 3 (by up to 6%).
fn successive_halving(
    seq: &Sequence,
    cfg: &SolverConfig,
    mut starts: Vec<State>,
    diag: f64,
    progress: &mut dyn FnMut(Progress),
) -> (State, Vec<State>) {
    let limit = cfg.iterations.limit(seq.vertices, seq.frame_count);
    let mut set_aside: Vec<State> = Vec::new();
    loop {
        let mut order: Vec<usize> = (0..starts.len()).collect();
        order.sort_by(|&a, &b| starts[a].err.total_cmp(&starts[b].err).then(a.cmp(&b)));
        let keep = starts.len().div_ceil(2);
        let mut kept: Vec<usize> = order[..keep].to_vec();
        kept.sort_unstable();
        let mut slots: Vec<Option<State>> = starts.into_iter().map(Some).collect();
        starts = kept.iter().map(|&i| slots[i].take().expect("kept once")).collect();
        // The later a start was set aside, the further it got: those of this round, best
        // first, go before the earlier rounds'.
        let dropped = order[keep..].iter().map(|&i| slots[i].take().expect("dropped once"));
        set_aside.splice(0..0, dropped);
        if starts.len() == 1 {
            return (starts.pop().expect("one start"), set_aside);
        }
        for state in starts.iter_mut() {
            let more = ((HALVING_GROWTH - 1) * state.iterations_done).min(limit.saturating_sub(state.iterations_done));
            alternate(seq, cfg, state, more, false, diag, progress);
        }
    }
}

/// 3-4. The bind-pose rounds ([`rest::refine`]), then drops bones without weight,
/// describes each kept bone as a Gaussian, factors out the root track, and completes the
/// report.
fn finish(
    seq: &Sequence,
    cfg: &SolverConfig,
    mut state: State,
    mut report: SolveReport,
    k_req: usize,
    started: Instant,
    progress: &mut dyn FnMut(Progress),
) -> (Rig, SolveReport) {
    report.seconds.search = started.elapsed().as_secs_f64();
    let stage = Instant::now();
    let diag = seq.diagonal();
    report.seed = cfg.seed;
    report.iterations = state.iterations_done;
    report.e_rms_history = state.history.clone();
    report.bones_reseeded = state.reseeded;
    // No iterations asked for means the start's own rig (the network's, for one): its
    // weights stay as they are, and so do the bind pose and the bones' rigidity.
    let no_iterations = report.iteration_limit == 0;
    let rounds = if no_iterations { 0 } else { cfg.rest_limit(report.iteration_limit) };
    report.rest_limit = rounds;
    let refined = rest::refine(
        seq,
        cfg,
        &mut state.influences,
        &mut state.world,
        state.k,
        state.err,
        rounds,
        diag,
        progress,
    );
    report.rest_iterations = refined.rounds;
    report.seconds.bind_pose = stage.elapsed().as_secs_f64();
    let stage = Instant::now();
    report.rest_e_rms = crate::metrics::e_rms_from_sum(refined.err, seq.vertices, seq.frame_count, diag);
    let scale_rounds = if no_iterations {
        0
    } else {
        cfg.scale_limit(report.iteration_limit)
    };
    report.scale_limit = scale_rounds;
    let mut bind_rest = refined.rest;
    let scaled = scale::refine(
        seq,
        &mut bind_rest,
        cfg,
        &mut state.influences,
        &mut state.world,
        state.k,
        rounds > 0,
        refined.err,
        scale_rounds,
        diag,
        progress,
    );
    report.scale_iterations = scaled.rounds;
    let bind = Sequence { rest: &bind_rest, ..*seq };
    let err = scale::drop_small_scales(&bind, &state.influences, &mut state.world, state.k, scaled.err);
    let err = if scaled.rounds > 0 {
        transforms::round_stretches(&bind, &state.influences, &mut state.world, state.k)
    } else {
        err
    };
    report.scale_e_rms = crate::metrics::e_rms_from_sum(err, seq.vertices, seq.frame_count, diag);
    report.seconds.stretch = stage.elapsed().as_secs_f64();
    let moved = bind_rest.iter().zip(seq.rest).map(|(a, b)| (*a - *b).length()).fold(0.0, f64::max);
    report.rest_moved = if diag > 0.0 { moved / diag } else { 0.0 };
    let (influences, world, kept) = prune(state.influences, state.world, state.k, seq.frame_count);
    let kept = kept.len();
    report.bones_used = kept;
    report.bones_pruned = k_req - kept.min(k_req);
    let bones = fit_gaussians(&bind_rest, &influences, kept, diag);
    let root = root_track(seq);
    let mut rig = Rig::from_world_tracks(bones, influences, root, &world);
    report.scaled_bones = rig.scaled_bones();
    if refined.rounds > 0 || bind_rest.as_slice() != seq.rest {
        rig.rest = Some(bind_rest);
    }
    (rig, report)
}

/// The rig as a file with integer weights carries it: every vertex's weights rounded to
/// sum to `scale` (255 or 65535), then the transforms refitted to those weights by
/// `sweeps` transform steps, so the error rigmo reports is the error of the file.
/// Without the refit, bones that cancel each other through tiny weights (for example
/// ±10⁴-diagonal motions of a bone weighted 1e-7) stop cancelling once a weight rounds to
/// zero. Each sweep lowers the error for the rounded weights (a rig with scale tracks keeps
/// them, refitted as [`transforms::update_scaled`] fits them); the Gaussians are kept. A
/// bone all of whose weights round to zero is dropped (the rest keep their order), so the
/// file has no joint that moves nothing. The rig's own bind pose, where it has one, is kept.
pub fn quantize_rig(seq: &Sequence, rig: Rig, scale: u32, sweeps: usize) -> Rig {
    let influences: Vec<Influences> = rig
        .influences
        .iter()
        .map(|inf| crate::skinning::quantize_influences(inf, scale))
        .collect();
    let world: Vec<Rigid> = (0..rig.frame_count()).flat_map(|t| rig.bone_transforms(t)).collect();
    let (influences, mut world, kept) = prune(influences, world, rig.bone_count(), rig.frame_count());
    let bones: Vec<GaussianBone> = kept.iter().map(|&b| rig.bones[b]).collect();
    let k = bones.len();
    let bind = Sequence {
        rest: rig.bind_pose(seq.rest),
        ..*seq
    };
    // Stretched bones are refitted as the stretch rounds fit them, the others rigidly.
    let stretch: Vec<bool> = kept.iter().map(|&b| rig.is_scaled(b)).collect();
    let scaled = stretch.iter().any(|&m| m);
    for _ in 0..sweeps {
        if scaled {
            transforms::update_scaled(&bind, &influences, &mut world, k, &stretch, Some(crate::math::round_to_f16_pair));
        } else {
            transforms::update(&bind, &influences, &mut world, k);
        }
    }
    let rest = rig.rest.clone();
    Rig {
        rest,
        ..Rig::from_world_tracks(bones, influences, rig.root, &world)
    }
}

/// Solves from given initial weights (for example the RigMo network's Gaussian skinning)
/// instead of clustering: transforms are fitted to them, then the same alternation,
/// pruning and Gaussian fitting as [`solve`] run. With more than `cfg.bones` bones, the
/// heaviest `cfg.bones` are kept; with fewer, fewer are used.
/// `influences`: [N] over `k` bones.
pub fn solve_from_influences(
    seq: &Sequence,
    cfg: &SolverConfig,
    influences: Vec<Influences>,
    k: usize,
    progress: &mut dyn FnMut(Progress),
) -> Result<(Rig, SolveReport), RigError> {
    let started = Instant::now();
    validate(cfg)?;
    let n = seq.vertices;
    if influences.len() != n || k == 0 {
        return Err(RigError::InvalidOption {
            name: "initial weights",
            reason: format!("{} rows over {k} bones for {n} vertices", influences.len()),
        });
    }
    let (influences, k) = if k > cfg.bones {
        (keep_heaviest_bones(seq.rest, &influences, k, cfg.bones), cfg.bones)
    } else {
        (influences, k)
    };
    let diag = seq.diagonal();
    let labels: Vec<u32> = influences.iter().map(crate::skinning::strongest_bone).collect();
    let mut world = transforms::fit_hard(seq, &labels, k);
    transforms::update(seq, &influences, &mut world, k);
    Ok(refine_from(
        seq,
        cfg,
        State::start(seq, influences, world, k, diag),
        started,
        progress,
    ))
}

/// Each bone's total weight and weighted rest-pose centroid (the origin for a bone
/// without weight). `influences`: [N] over `k` bones.
pub(crate) fn weighted_centroids(rest: &[DVec3], influences: &[Influences], k: usize) -> (Vec<f64>, Vec<DVec3>) {
    let mut mass = vec![0.0f64; k];
    let mut sum = vec![DVec3::ZERO; k];
    for (p, inf) in rest.iter().zip(influences) {
        for (b, w) in inf.iter() {
            mass[b as usize] += w;
            sum[b as usize] += w * *p;
        }
    }
    let centroid = sum
        .iter()
        .zip(&mass)
        .map(|(&s, &m)| if m > 0.0 { s / m } else { DVec3::ZERO })
        .collect();
    (mass, centroid)
}

/// Keeps the `keep` bones with the most total weight (of equal ones, the lower index) and
/// renumbers them 0..keep in their order. Each vertex keeps its weights on them,
/// renormalised; a vertex with none goes wholly to the kept bone whose weighted rest-pose
/// centroid is nearest. The alternation afterwards re-solves every weight, so this only
/// has to be a sensible start. `influences`: [N] over `k` bones.
fn keep_heaviest_bones(rest: &[DVec3], influences: &[Influences], k: usize, keep: usize) -> Vec<Influences> {
    let (mass, centroid) = weighted_centroids(rest, influences, k);
    let mut order: Vec<usize> = (0..k).collect();
    order.sort_by(|&a, &b| mass[b].total_cmp(&mass[a]).then(a.cmp(&b)));
    let mut kept: Vec<usize> = order[..keep.min(k)].to_vec();
    kept.sort_unstable();
    let mut new_index = vec![u32::MAX; k];
    for (j, &b) in kept.iter().enumerate() {
        new_index[b] = j as u32;
    }
    let centroid: Vec<DVec3> = kept.iter().map(|&b| centroid[b]).collect();
    rest.iter()
        .zip(influences)
        .map(|(p, inf)| {
            let renumber = |b: u32| Some(new_index[b as usize]).filter(|&nb| nb != u32::MAX);
            crate::skinning::retain_influences(inf, renumber)
                .unwrap_or_else(|| Influences::one_hot(init::nearest_point(&centroid, *p) as u32))
        })
        .collect()
}

/// Solves from a partition of the vertices into at most `k` parts (for example each
/// vertex's strongest bone under the RigMo network's weights): motion-aware Lloyd
/// iterations first move vertices to the part whose rigid motion explains them best, then
/// the alternation, pruning and Gaussian fitting of [`solve`] run. The bone count is
/// `cfg.bones`: the smallest parts of a finer partition are merged into their nearest
/// neighbours, and a coarser one is split as clustering splits.
pub fn solve_from_labels(
    seq: &Sequence,
    cfg: &SolverConfig,
    labels: Vec<u32>,
    k: usize,
    progress: &mut dyn FnMut(Progress),
) -> Result<(Rig, SolveReport), RigError> {
    let started = Instant::now();
    validate(cfg)?;
    check_labels(seq, &labels, k)?;
    let diag = seq.diagonal();
    let samples = sample_frames(seq.frame_count, cfg.sample_frames);
    let labels = partition_start(seq, cfg, &samples, labels, k, progress);
    Ok(refine_from(seq, cfg, State::from_labels(seq, &labels, diag), started, progress))
}

fn check_labels(seq: &Sequence, labels: &[u32], k: usize) -> Result<(), RigError> {
    if labels.len() != seq.vertices || k == 0 || labels.iter().any(|&l| l as usize >= k) {
        return Err(RigError::InvalidOption {
            name: "initial labels",
            reason: format!("{} labels over {k} parts for {} vertices", labels.len(), seq.vertices),
        });
    }
    Ok(())
}

/// A proposed partition into `k` parts, brought to the requested bone count (extra parts
/// merge into their neighbours, missing ones come from splitting), refined by the motion
/// (Lloyd moves), then by merge-and-split exchanges ([`init::exchange_parts`]): a
/// partition drawn from the rest shape spends parts on pieces that move as one. On the 10
/// shared sequences that are not exact, the exchanges halved the network start's E_RMS
/// before any solver iteration on fox_walk (1.048 to 0.487) and faerie_md2 (3.017 to
/// 1.897); after the solve, `--init network` ended at 0.988× the E_RMS in geometric mean
/// in 0.84× the time, and the default `--init auto` at 1.000× (session-15 note on issue
/// 6). Clustering starts are not exchanged: their parts come from splitting the worst fit
/// already, and exchanging them too left the default at 1.003× on the shared sequences
/// and 1.010× and 1.034× (seeds 0, 1) on five meshes of 8,640-40,000 vertices.
fn partition_start(
    seq: &Sequence,
    cfg: &SolverConfig,
    samples: &[usize],
    labels: Vec<u32>,
    k: usize,
    progress: &mut dyn FnMut(Progress),
) -> Vec<u32> {
    let target = cfg.bones.min(seq.vertices);
    let (mut labels, mut k) = (labels, k);
    if k > target {
        init::merge_smallest(seq.rest, &mut labels, k, target);
        k = target;
    }
    let labels = init::cluster_from(seq, samples, labels, k, target, cfg.seed, progress);
    init::exchange_parts(seq, samples, labels, cfg.seed)
}

/// The alternation from a given start, then [`finish`]: the part the solves from a given
/// start share.
fn refine_from(
    seq: &Sequence,
    cfg: &SolverConfig,
    mut state: State,
    started: Instant,
    progress: &mut dyn FnMut(Progress),
) -> (Rig, SolveReport) {
    let diag = seq.diagonal();
    let k = state.k;
    let limit = cfg.iterations.limit(seq.vertices, seq.frame_count);
    alternate(seq, cfg, &mut state, limit, true, diag, progress);
    let report = SolveReport {
        bones_requested: cfg.bones,
        iteration_limit: limit,
        tolerance: cfg.tolerance.at(limit),
        ..Default::default()
    };
    finish(seq, cfg, state, report, k, started, progress)
}

/// E_RMS at which a fit counts as exact: written positions are float32, whose relative
/// precision (6e-8) is about 6e-5 in E_RMS units, so iterating further changes nothing a
/// reader of the file can see.
const EXACT_E_RMS: f64 = 1e-4;

/// The alternation's state; `influences`/`world` always hold the best rig seen so far.
struct State {
    k: usize,
    influences: Vec<Influences>,
    world: Vec<Rigid>,
    /// Σ|v − v̂|² of the best rig.
    err: f64,
    iterations_done: usize,
    history: Vec<f64>,
    reseeded: usize,
    /// Added to `iterations_done` in progress events, so that the bar goes on counting
    /// when a set-aside start takes over the rest of the bound.
    progress_offset: usize,
    /// Set-aside starts continued after this one's search, and their iterations.
    set_aside: (usize, usize),
}

impl State {
    /// One bone per part of a partition (labels 0..K), each with the rigid motion that
    /// fits its vertices.
    fn from_labels(seq: &Sequence, labels: &[u32], diag: f64) -> State {
        let k = labels.iter().copied().max().map_or(1, |m| m as usize + 1);
        let influences: Vec<Influences> = labels.iter().map(|&l| Influences::one_hot(l)).collect();
        let world = transforms::fit_hard(seq, labels, k);
        State::start(seq, influences, world, k, diag)
    }

    fn start(seq: &Sequence, influences: Vec<Influences>, world: Vec<Rigid>, k: usize, diag: f64) -> State {
        let err = transforms::total_error(seq, &influences, &world, k);
        State {
            k,
            influences,
            world,
            err,
            iterations_done: 0,
            history: vec![crate::metrics::e_rms_from_sum(err, seq.vertices, seq.frame_count, diag)],
            reseeded: 0,
            progress_offset: 0,
            set_aside: (0, 0),
        }
    }
}

/// Iterations a bone swap needs at least, and gets before its outcome is judged: the moved
/// bone and its neighbours take a few alternations to settle (on the shared MD2 sequences
/// the next stall came 7-10 iterations after a swap).
const SWAP_MIN_ITERATIONS: usize = 8;

/// With swaps on, a stall first means improving by less than this many times `tolerance`
/// per iteration. Swapping at the 0.1% stall alone left most solves descending slowly
/// towards a poor bone layout: over 10 shared sequences and a soft-body cache, starting at
/// 10× lowered E_RMS by 4.5% (geometric mean) at 60 and at 120 iterations, against 0.4%
/// and 0.2% for 3× (measured with `rigmo convert`, in the session-7 note on issue 6).
const SWAP_LEVEL_START: f64 = 10.0;

/// Each swap that does not pay divides the stall level by this, so after two the solve is
/// back at `tolerance`, where the next unpaid stall ends the swap cycle (and the solve,
/// unless the cycle improved the best rig). Where swaps keep failing (smooth soft bodies)
/// the plain descent gets the iterations. A swap that gains nothing at all sets the level
/// to `tolerance` instead, and more such swaps keep it there, so a solve whose every swap
/// fails outright swaps on to its bound (cesium1 cut to 6,890 vertices: 12 in a row from
/// iteration 248 of 1000). Ending the cycle there gave 0.93-1.04× the E_RMS over five
/// caches of 6,890-11,920 vertices, no gain overall; also asking each cycle to gain
/// `tolerance` per iteration saved up to 44% of the time but lost 7-21% of E_RMS on three
/// of them (session-32 note on issue 6).
const SWAP_LEVEL_STEP: f64 = 3.162_277_660_168_379_5; // √10

/// The default [`SolverConfig::bones`]: the paper's K (its section 4 samples K = 48 or 128
/// Gaussian bones; v0.18.0 and before requested 32). Against 32, at the other defaults and
/// seed 0 (session 33, `rigmo convert`; README, `--bones`): E_RMS 0.45× in geometric mean
/// over the 10 non-exact shared sequences (0.11× on flag_md2, 0.24-0.25× on fox_walk and
/// fox_run, 0.84-0.91× on the three MD2 characters) for 1.42× the time, and 0.73× over four
/// caches of 6,890-11,920 vertices (0.62-0.67× on three, 1.06× on morphsphere ×2) for
/// 1.16×; at seed 1, 0.76× over morphsphere, morphsphere ×2, faerie_md2 and dembones_bone,
/// none worse. The `.glb` carries the tracks of 16 more bones: 9-15% larger on those
/// caches, 18-45% on the shared sequences whose frames outweigh their mesh. 64 bones
/// lowered E_RMS further (0.25× and 0.54× of 32's) for 1.37× and 1.31× the time and files
/// 23-89% larger; 48 keeps the paper's count and the smaller files, and `--bones` buys more
/// where error matters more than size.
pub const DEFAULT_BONES: usize = 48;

/// The default [`SolverConfig::extrapolation`]. Against none, at the other defaults
/// (session 16, `rigmo convert`, same run): E_RMS 0.881× in geometric mean over the 10
/// non-exact shared sequences for 1.08× the time, and 0.833× over five caches of
/// 8,000-40,000 vertices from `tools/large_caches.py` for 0.99×. With a growth of 1.25,
/// factors of 1.5 and 2 gave 0.994× and 1.043× of this one's E_RMS on the shared
/// sequences, 2 also 1.007× on the larger ones, in 1.28× the time.
pub const DEFAULT_EXTRAPOLATION: f64 = 1.0;

/// The default [`SolverConfig::scale_extrapolation`]. Against none, at the other defaults
/// (session 37, `rigmo convert`, seed 0, with [`scale::DRIFT_COST`]): E_RMS 0.84× in
/// geometric mean over the 10 non-exact shared sequences (fox_walk 0.61×, fox_run 0.68×,
/// morphsphere 0.78×; the MD2 characters 0.98-0.99×) for 1.00-1.04× the .glb. Without the
/// drift charge, a factor of 2 gave 0.884× of none's E_RMS on four of them and 1 gave
/// 0.823× (same run), for 1.0× and 1.1× the time.
pub const DEFAULT_SCALE_EXTRAPOLATION: f64 = 1.0;

/// Most [`SolverConfig::tries`] accepted (each is a whole solve), and most
/// [`SolverConfig::coarse_tries`].
pub const MAX_TRIES: usize = 64;

/// Largest [`SolverConfig::extrapolation`] accepted: beyond it nearly every
/// extrapolated iteration would be undone.
pub const MAX_EXTRAPOLATION: f64 = 8.0;

/// Each accepted extrapolation lets the next go this much further, up to the maximum; a
/// rejected one halves it. Against 1.25 (session 16, `rigmo convert` at the defaults),
/// 2 gave E_RMS 0.951× in geometric mean over the 10 non-exact shared sequences, and
/// 0.978× and 0.934× (seeds 0, 1) over the five larger caches, none of the 20 more than
/// 2% worse; 1.5 gave 0.947×, 0.996× and 0.956×, 1.1 gave 0.982× on the shared ones.
const EXTRAPOLATION_GROWTH: f64 = 2.0;

/// Extrapolation of the bone tracks between alternations. The alternation converges
/// linearly and slowly where weights and motions are coupled (each step undoes part of
/// the last one's error), so each iteration first moves the tracks `alpha` times their
/// last step further, then solves the weights and tracks from there. An iteration that ends
/// worse than where it started is undone: the alternation goes on from the tracks it had,
/// with a plain step and half the factor.
struct Momentum {
    /// The tracks before the last accepted iteration, [T, K]; none after anything other
    /// than a plain iteration moved them (a swap, a reseed, a return to the best rig).
    last: Option<Vec<Rigid>>,
    alpha: f64,
    max: f64,
    /// Whether the tracks are affine motions ([`transforms::extrapolate`]) rather than
    /// rigid ones.
    affine: bool,
}

impl Momentum {
    fn new(max: f64) -> Self {
        Momentum {
            last: None,
            alpha: max,
            max,
            affine: false,
        }
    }

    /// For affine tracks ([`scale::refine`]).
    fn affine(max: f64) -> Self {
        Momentum {
            affine: true,
            ..Momentum::new(max)
        }
    }

    fn on(&self) -> bool {
        self.max > 0.0
    }

    /// Moves `world` (the tracks of the last iteration) along its last step; false when
    /// there is no step to follow.
    fn extrapolate(&mut self, seq: &Sequence, influences: &[Influences], world: &mut Vec<Rigid>, k: usize) -> bool {
        match self.last.take() {
            Some(last) if self.alpha > 0.0 => {
                *world = transforms::extrapolate(seq.rest, influences, &last, world, k, self.alpha, self.affine);
                true
            }
            _ => false,
        }
    }

    /// An iteration from `before` that improved (or was not extrapolated).
    fn accept(&mut self, extrapolated: bool, before: Vec<Rigid>) {
        if extrapolated {
            self.alpha = (self.alpha * EXTRAPOLATION_GROWTH).min(self.max);
        }
        self.last = Some(before);
    }

    fn reject(&mut self) {
        self.alpha *= 0.5;
        self.forget();
    }

    /// The tracks were moved by something other than a step: the next step is plain.
    fn forget(&mut self) {
        self.last = None;
    }

    /// Starts a round of the rounds after the alternation ([`rest::refine`],
    /// [`scale::refine`]): keeps what an undone round goes back to, then carries `world`
    /// along its last step.
    fn begin_round(&mut self, seq: &Sequence, influences: &[Influences], world: &mut Vec<Rigid>, k: usize) -> RoundStart {
        let world_before = self.on().then(|| world.clone());
        let extrapolated = self.extrapolate(seq, influences, world, k);
        RoundStart {
            extrapolated,
            world: world_before,
            influences: extrapolated.then(|| influences.to_vec()),
        }
    }

    /// Ends a round begun at `start` with error `start_err` that ended at `err`: an
    /// extrapolated round that ended worse is undone (`world` and `influences` put back,
    /// the factor halved) and gives true; any other is accepted.
    fn end_round(&mut self, start: RoundStart, err: f64, start_err: f64, world: &mut Vec<Rigid>, influences: &mut Vec<Influences>) -> bool {
        match (start.world, start.influences) {
            (Some(world_before), Some(influences_before)) if err > start_err => {
                self.reject();
                (*world, *influences) = (world_before, influences_before);
                true
            }
            (world_before, _) => {
                if let Some(world_before) = world_before {
                    self.accept(start.extrapolated, world_before);
                }
                false
            }
        }
    }
}

/// What a round after the alternation goes back to if it is undone
/// ([`Momentum::begin_round`]): the tracks and weights it started from, kept only where it
/// could be (the tracks while momentum is on, the weights where it was extrapolated).
struct RoundStart {
    extrapolated: bool,
    world: Option<Vec<Rigid>>,
    influences: Option<Vec<Influences>>,
}

/// A bone swap whose outcome is not judged yet.
#[derive(Clone, Copy)]
struct PendingSwap {
    /// The best Σ|v − v̂|² when the swap was made.
    best_err: f64,
    /// The descent's pace before it ([`descent_pace`]).
    pace: f64,
    /// `iterations_done` when it was made.
    at: usize,
}

/// Relative E_RMS fall per iteration over the last `span` iterations of `history`.
fn descent_pace(history: &[f64], span: usize) -> f64 {
    let span = span.min(history.len().saturating_sub(1)).max(1);
    match (history.last(), history.len().checked_sub(1 + span).map(|i| history[i])) {
        (Some(&now), Some(then)) if then > 0.0 => (1.0 - (now / then).powf(1.0 / span as f64)).max(0.0),
        _ => 0.0,
    }
}

/// Runs up to `iterations` weight/transform alternations on `state`; keeps the best rig.
/// Without `swaps` (starts being compared: pilots, halving) it stops at a stall: `patience`
/// iterations improving by less than `tolerance`. With `swaps`, a stall (at a level that
/// starts at [`SWAP_LEVEL_START`]× `tolerance`) moves the least useful bone of the best rig
/// to the region holding the most error ([`swap_weakest_bone`]) and the alternation goes on. A swap
/// pays when, [`SWAP_MIN_ITERATIONS`] or more iterations later, the best rig beats the
/// pace the descent had before it; one that does not pay sends the solve back to the best
/// rig, lowers the level by [`SWAP_LEVEL_STEP`] (to `tolerance` where it gained nothing at
/// all), and the next swap tries the next-ranked
/// region. Below `tolerance` the swap cycle is over: the solve stops if the cycle left the
/// best rig as it found it, and starts another cycle (the level back at its start) if it
/// improved it. A stall is often a local minimum of the bone layout, not convergence: a
/// bone whose removal costs little is worth more where the fit is worst.
///
/// The stage's bound (bones stop being re-seeded in its last iterations; progress counts
/// against it) is the sequence's own, or `iterations` where a stage asks for more: the
/// full mesh after a coarse search ([`Iterations::full_mesh_limit`]). The stall level stays
/// the sequence's own either way.
fn alternate(
    seq: &Sequence,
    cfg: &SolverConfig,
    state: &mut State,
    iterations: usize,
    swaps: bool,
    diag: f64,
    progress: &mut dyn FnMut(Progress),
) {
    let (n, t_count, k) = (seq.vertices, seq.frame_count, state.k);
    let own_limit = cfg.iterations.limit(n, t_count);
    let limit = own_limit.max(iterations);
    let tolerance = cfg.tolerance.at(own_limit);
    let mut influences = state.influences.clone();
    let mut world = state.world.clone();
    let mut err_now = state.err;
    let e_rms_of = |err: f64| crate::metrics::e_rms_from_sum(err, n, t_count, diag);
    let mut momentum = Momentum::new(cfg.extrapolation);
    let mut stalls = 0;
    let mut done = 0;
    // The stall level starts above --tolerance when swaps are on; each swap that does not
    // pay lowers it, and an unpaid stall below --tolerance ends the swap cycle.
    let mut level = if swaps { tolerance * SWAP_LEVEL_START } else { tolerance };
    let mut pending_swap: Option<PendingSwap> = None;
    let mut failed_from: Option<f64> = None;
    // The best error when the current swap cycle (the level's walk from its start down to
    // --tolerance) began, and how many swaps in a row have not paid.
    let mut cycle_err = state.err;
    let mut unpaid = 0usize;
    while done < iterations {
        // E_RMS where this iteration starts.
        let e_rms = e_rms_of(err_now);
        if e_rms <= EXACT_E_RMS {
            break;
        }
        let iteration = state.iterations_done;
        let world_before = momentum.on().then(|| world.clone());
        let extrapolated = momentum.extrapolate(seq, &influences, &mut world, k);
        // What an undone iteration goes back to (the tracks are in `world_before`).
        let influences_before = extrapolated.then(|| influences.clone());
        // Weights: per-vertex simplex least squares over candidate bones.
        let vertex_err = weights::update(seq, &world, k, cfg, &mut influences);
        // Bones nobody uses any more are moved to where the fit is worst.
        let may_reseed = iteration + 3 < limit;
        let reseeded = if may_reseed {
            reseed_dead_bones(seq, &mut influences, &mut world, k, &vertex_err, diag, Placement::WorstVertex)
        } else {
            0
        };
        // Transforms: residual weighted Procrustes, bone by bone, each frame.
        let mut err = transforms::update(seq, &influences, &mut world, k);
        let mut rejected = false;
        if let Some(world_before) = world_before {
            match influences_before {
                Some(influences_before) if err > err_now => {
                    momentum.reject();
                    (world, influences, err) = (world_before, influences_before, err_now);
                    rejected = true;
                }
                _ if reseeded == 0 => momentum.accept(extrapolated, world_before),
                _ => {}
            }
        }
        if !rejected {
            state.reseeded += reseeded;
        }
        err_now = err;
        let next = e_rms_of(err);
        state.history.push(next);
        state.iterations_done += 1;
        done += 1;
        progress(Progress::Iteration {
            iteration: state.progress_offset + state.iterations_done,
            of: limit,
            e_rms: next,
            vertices: n,
        });
        if err < state.err {
            state.err = err;
            state.influences.clone_from(&influences);
            state.world.clone_from(&world);
        }
        let improvement = if e_rms > 0.0 { (e_rms - next) / e_rms } else { 0.0 };
        let settling = pending_swap.is_some_and(|p| state.iterations_done - p.at < SWAP_MIN_ITERATIONS);
        // An undone extrapolation is not a stall: the next iteration is a plain step.
        if reseeded > 0 || improvement >= level || settling || rejected {
            stalls = 0;
            continue;
        }
        stalls += 1;
        if stalls < cfg.patience {
            continue;
        }
        // A stall.
        if !swaps || k < 2 || iterations - done < SWAP_MIN_ITERATIONS {
            break;
        }
        // How the last swap did: one that brought no gain at all sends the level straight
        // back to --tolerance; one that gained less than the descent's pace before it (or
        // one that would repeat a failed swap from the same best rig) divides it.
        let pending = pending_swap.take();
        let (failed, useless) = match pending {
            Some(p) => {
                let since = (state.iterations_done - p.at) as i32;
                // Squared error: the E_RMS pace, squared, per iteration.
                (
                    state.err >= p.best_err * ((1.0 - p.pace) * (1.0 - p.pace)).powi(since),
                    state.err >= p.best_err,
                )
            }
            None => (failed_from == Some(state.err), false),
        };
        if failed {
            unpaid += 1;
            // Back to the best rig, and a stricter stall before the next swap.
            failed_from = Some(state.err);
            level = if useless { tolerance } else { level / SWAP_LEVEL_STEP };
            if level < tolerance * (1.0 - 1e-9) {
                // The cycle is over. One that improved the best rig starts another: the
                // new best rig has new weak bones and worst regions to try.
                if state.err >= cycle_err {
                    break;
                }
                cycle_err = state.err;
                level = tolerance * SWAP_LEVEL_START;
                failed_from = None;
            }
            influences.clone_from(&state.influences);
            world.clone_from(&state.world);
            err_now = state.err;
            stalls = 0;
            momentum.forget();
            continue;
        }
        if pending.is_some() {
            unpaid = 0;
        }
        pending_swap = Some(PendingSwap {
            best_err: state.err,
            pace: descent_pace(&state.history, cfg.patience),
            at: state.iterations_done,
        });
        influences.clone_from(&state.influences);
        world.clone_from(&state.world);
        let vertex_err = transforms::vertex_errors(seq, &influences, &world, k);
        if !swap_weakest_bone(seq, &mut influences, &mut world, k, &vertex_err, diag, unpaid) {
            break;
        }
        state.reseeded += 1;
        err_now = transforms::update(seq, &influences, &mut world, k);
        stalls = 0;
        momentum.forget();
    }
}

/// Most bones a solve takes: the weight step's per-pair moments are K² entries of 104
/// bytes (1.7 GB at 4096), so more would exhaust memory rather than fail clearly. Well
/// below glTF's 16-bit joint indices.
pub const MAX_BONES: usize = 4096;

fn validate(cfg: &SolverConfig) -> Result<(), RigError> {
    if cfg.bones == 0 {
        return Err(RigError::InvalidOption {
            name: "bones",
            reason: "must be at least 1".into(),
        });
    }
    if cfg.bones > MAX_BONES {
        return Err(RigError::InvalidOption {
            name: "bones",
            reason: format!("at most {MAX_BONES} (the weight step's tables of bone pairs grow as K²: 1.7 GB at {MAX_BONES})"),
        });
    }
    if !(1..=MAX_INFLUENCES).contains(&cfg.max_influences) {
        return Err(RigError::InvalidOption {
            name: "max_influences",
            reason: format!("must be 1..={MAX_INFLUENCES}"),
        });
    }
    if let Tolerance::Fixed(level) = cfg.tolerance {
        if !(level >= 0.0 && level.is_finite()) {
            return Err(RigError::InvalidOption {
                name: "tolerance",
                reason: "must be a finite number >= 0, or auto".into(),
            });
        }
    }
    for (name, factor) in [
        ("extrapolation", cfg.extrapolation),
        ("rest_extrapolation", cfg.rest_extrapolation),
        ("scale_extrapolation", cfg.scale_extrapolation),
    ] {
        if !(0.0..=MAX_EXTRAPOLATION).contains(&factor) {
            return Err(RigError::InvalidOption {
                name,
                reason: format!("must be 0..={MAX_EXTRAPOLATION}"),
            });
        }
    }
    if !(1..=MAX_TRIES).contains(&cfg.coarse_tries) {
        return Err(RigError::InvalidOption {
            name: "coarse_tries",
            reason: format!("must be 1..={MAX_TRIES}"),
        });
    }
    if !(1..=MAX_TRIES).contains(&cfg.tries) {
        return Err(RigError::InvalidOption {
            name: "tries",
            reason: format!("must be 1..={MAX_TRIES}"),
        });
    }
    if cfg.candidates + MAX_INFLUENCES > qp::MAX_CANDIDATES {
        return Err(RigError::InvalidOption {
            name: "candidates",
            reason: format!("at most {}", qp::MAX_CANDIDATES - MAX_INFLUENCES),
        });
    }
    if cfg.sample_frames == 0 {
        return Err(RigError::InvalidOption {
            name: "sample_frames",
            reason: "must be at least 1".into(),
        });
    }
    Ok(())
}

/// The worst-fit vertices whose regions a swapped bone chooses from. The single worst
/// vertex is often a lone outlier of a soft or quantised surface, where a bone buys
/// little. With the swap cycles of [`alternate`], against the worst vertex's region and a
/// solve that ended at its first unpaid cycle, E_RMS was 0.91, 0.88 and 0.89 times as
/// large in geometric mean over 8 non-exact shared sequences at seeds 0-2 (none more than
/// 2% worse; morphsphere 0.71, fox_run 0.72-0.87) for about twice the time, and 0.94 over
/// five meshes of 8,640-40,000 vertices for 1.27× (session-12 note on issue 6). 16 and
/// 256 candidates (without the cycles) did about as well as 64 at seed 0.
pub const SWAP_REGION_CANDIDATES: usize = 64;

/// Where [`reseed_dead_bones`] puts a bone.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Placement {
    /// On the region of the vertex with the largest residual (bones that lost all weight
    /// during the alternation: cheap, and such bones are free to move again).
    WorstVertex,
    /// On one of the regions around the [`SWAP_REGION_CANDIDATES`] worst-fit vertices,
    /// ranked by the error they hold: `rank` 0 is the region with the most. A swap that
    /// did not pay is followed by one on the next-ranked region, since the same best rig
    /// would otherwise give the same swap again.
    WorstRegion { rank: usize },
}

/// Re-seeds bones that lost all weight on a badly fit region ([`Placement`]): a vertex and
/// its rest-pose neighbourhood become the bone's, and its motion is fitted to them.
/// Returns how many bones were re-seeded.
fn reseed_dead_bones(
    seq: &Sequence,
    influences: &mut [Influences],
    world: &mut [Rigid],
    k: usize,
    vertex_err: &[f64],
    diag: f64,
    placement: Placement,
) -> usize {
    let n = seq.vertices;
    let mut mass = vec![0.0; k];
    for inf in influences.iter() {
        for (b, w) in inf.iter() {
            mass[b as usize] += w;
        }
    }
    let dead: Vec<usize> = (0..k).filter(|&b| mass[b] < 1e-9).collect();
    if dead.is_empty() {
        return 0;
    }
    // A vertex only counts as badly fit when its RMS error is above 1e-5 of the diagonal.
    let floor = (1e-5 * diag).powi(2) * seq.frame_count as f64;
    let region = (n / (2 * k)).max(3).min(n);
    let mut taken = vec![false; n];
    let mut count = 0;
    for b in dead {
        let worst = (0..n).filter(|&i| !taken[i]).max_by(|&a, &c| {
            vertex_err[a]
                .partial_cmp(&vertex_err[c])
                .unwrap_or(std::cmp::Ordering::Equal)
                .then(c.cmp(&a))
        });
        let Some(worst) = worst else { break };
        if vertex_err[worst] <= floor {
            break;
        }
        let members = match placement {
            Placement::WorstVertex => region_around(seq, worst, &taken, region),
            Placement::WorstRegion { rank } => ranked_region(seq, vertex_err, &taken, region, rank),
        };
        for &i in &members {
            taken[i] = true;
            influences[i] = Influences::one_hot(b as u32);
        }
        let fitted: Vec<Rigid> = (0..seq.frame_count)
            .into_par_iter()
            .map(|t| {
                let mut sums = ProcrustesSums::default();
                for &i in &members {
                    sums.add(1.0, seq.rest[i], seq.pos(t, i));
                }
                sums.solve(&world[t * k + b].rot).unwrap_or(world[t * k + b])
            })
            .collect();
        for (t, m) in fitted.into_iter().enumerate() {
            world[t * k + b] = m;
        }
        count += 1;
    }
    count
}

/// The `size` vertices not yet `taken` nearest `centre`'s rest position (it included), ties
/// to the lower index.
fn region_around(seq: &Sequence, centre: usize, taken: &[bool], size: usize) -> Vec<usize> {
    let c = seq.rest[centre];
    let mut near: Vec<(f64, usize)> = (0..seq.vertices)
        .filter(|&i| !taken[i])
        .map(|i| ((seq.rest[i] - c).length_squared(), i))
        .collect();
    let m = size.min(near.len());
    near.select_nth_unstable_by(m - 1, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    near.truncate(m);
    near.into_iter().map(|p| p.1).collect()
}

/// [`Placement::WorstRegion`]: the regions around the [`SWAP_REGION_CANDIDATES`] worst-fit
/// free vertices, ordered by the error they hold (ties to the lower centre index), and the
/// one at `rank` (cycling past the last).
fn ranked_region(seq: &Sequence, vertex_err: &[f64], taken: &[bool], size: usize, rank: usize) -> Vec<usize> {
    let mut centres: Vec<usize> = (0..seq.vertices).filter(|&i| !taken[i]).collect();
    let m = SWAP_REGION_CANDIDATES.min(centres.len());
    centres.select_nth_unstable_by(m - 1, |&a, &b| vertex_err[b].total_cmp(&vertex_err[a]).then(a.cmp(&b)));
    centres.truncate(m);
    let mut scored: Vec<(f64, usize)> = centres
        .into_par_iter()
        .map(|c| (region_around(seq, c, taken, size).iter().map(|&i| vertex_err[i]).sum::<f64>(), c))
        .collect();
    scored.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    region_around(seq, scored[rank % scored.len()].1, taken, size)
}

/// Frees the bone whose removal costs least and re-seeds it on a badly fit region
/// ([`Placement::WorstRegion`] at `rank`, as [`reseed_dead_bones`] places it). The cost of
/// dropping bone b from vertex i is the rise in i's error over all frames with its other
/// weights scaled up to sum to one, or, where b is i's only bone, with i on the other bone
/// that fits it best (which then takes it). `vertex_err`: [N] errors of the rig given.
/// Returns whether a bone was moved.
fn swap_weakest_bone(
    seq: &Sequence,
    influences: &mut [Influences],
    world: &mut [Rigid],
    k: usize,
    vertex_err: &[f64],
    diag: f64,
    rank: usize,
) -> bool {
    let costs: Vec<[RemovalCost; MAX_INFLUENCES]> = (0..seq.vertices)
        .into_par_iter()
        .map(|i| removal_costs(seq, &influences[i], world, k, i, vertex_err[i]))
        .collect();
    let mut cost = vec![0.0f64; k];
    for c in costs.iter().flatten().filter(|c| c.bone != u32::MAX) {
        cost[c.bone as usize] += c.rise;
    }
    let weakest = (0..k).min_by(|&a, &b| cost[a].total_cmp(&cost[b]).then(a.cmp(&b))).expect("k >= 1") as u32;
    for (inf, costs) in influences.iter_mut().zip(&costs) {
        let Some(c) = costs.iter().find(|c| c.bone == weakest) else {
            continue;
        };
        *inf = crate::skinning::retain_influences(inf, |b| (b != weakest).then_some(b)).unwrap_or(Influences::one_hot(c.fallback));
    }
    reseed_dead_bones(seq, influences, world, k, vertex_err, diag, Placement::WorstRegion { rank }) > 0
}

/// What dropping one of a vertex's bones would cost; `bone` is `u32::MAX` in unused slots.
#[derive(Clone, Copy)]
struct RemovalCost {
    bone: u32,
    /// Rise in Σ_t |v − v̂|².
    rise: f64,
    /// Where the vertex goes when `bone` was its only one.
    fallback: u32,
}

/// [`RemovalCost`] of each of vertex `i`'s bones; `err`: its current Σ_t |v − v̂|².
fn removal_costs(seq: &Sequence, inf: &Influences, world: &[Rigid], k: usize, i: usize, err: f64) -> [RemovalCost; MAX_INFLUENCES] {
    let p = seq.rest[i];
    let mut out = [RemovalCost {
        bone: u32::MAX,
        rise: 0.0,
        fallback: 0,
    }; MAX_INFLUENCES];
    for (slot, (b, wb)) in inf.iter().enumerate() {
        let mut fallback = b;
        let mut e = 0.0;
        if inf.count() == 1 {
            e = f64::INFINITY;
            for j in (0..k as u32).filter(|&j| j != b) {
                let mut ej = 0.0;
                for t in 0..seq.frame_count {
                    ej += (world[t * k + j as usize].apply(p) - seq.pos(t, i)).length_squared();
                    if ej >= e {
                        break;
                    }
                }
                if ej < e {
                    e = ej;
                    fallback = j;
                }
            }
        } else {
            for t in 0..seq.frame_count {
                let frame = &world[t * k..(t + 1) * k];
                let rest_of: DVec3 = inf
                    .iter()
                    .filter(|(j, _)| *j != b)
                    .map(|(j, w)| w * frame[j as usize].apply(p))
                    .sum();
                e += (rest_of / (1.0 - wb) - seq.pos(t, i)).length_squared();
            }
        }
        out[slot] = RemovalCost {
            bone: b,
            rise: (e - err).max(0.0),
            fallback,
        };
    }
    out
}

/// Removes bones that carry no weight and renumbers the rest in their original order.
/// Returns the influences, the tracks [T, K'] and the original index of each kept bone.
fn prune(mut influences: Vec<Influences>, world: Vec<Rigid>, k: usize, frames: usize) -> (Vec<Influences>, Vec<Rigid>, Vec<usize>) {
    let mut used = vec![false; k];
    for inf in &influences {
        for (b, _) in inf.iter() {
            used[b as usize] = true;
        }
    }
    let mut remap = vec![u32::MAX; k];
    for (next, b) in (0..k).filter(|&b| used[b]).enumerate() {
        remap[b] = next as u32;
    }
    for inf in influences.iter_mut() {
        for slot in 0..MAX_INFLUENCES {
            if inf.weights[slot] > 0.0 {
                inf.bones[slot] = remap[inf.bones[slot] as usize];
            } else {
                inf.bones[slot] = 0;
            }
        }
        *inf = crate::skinning::canonical_influences(inf);
    }
    let kept: Vec<usize> = (0..k).filter(|&b| used[b]).collect();
    let mut out = Vec::with_capacity(frames * kept.len());
    for frame in world.chunks(k.max(1)).take(frames) {
        out.extend(kept.iter().map(|&b| frame[b]));
    }
    (influences, out, kept)
}

/// Moment-matched Gaussian per bone from its weighted rest-pose vertices.
pub fn fit_gaussians(rest: &[DVec3], influences: &[Influences], k: usize, diag: f64) -> Vec<GaussianBone> {
    let mut per_bone: Vec<Vec<f64>> = vec![vec![0.0; rest.len()]; k];
    for (i, inf) in influences.iter().enumerate() {
        for (b, w) in inf.iter() {
            per_bone[b as usize][i] = w;
        }
    }
    let min_scale = (1e-3 * diag).max(1e-9);
    per_bone
        .iter()
        .map(|w| {
            GaussianBone::fit(rest, w, min_scale).unwrap_or(GaussianBone {
                center: DVec3::ZERO,
                scale: DVec3::splat(min_scale),
                rotation: glam::DQuat::IDENTITY,
            })
        })
        .collect()
}

/// Root track: the best rigid motion of the whole mesh per frame, so bone tracks are local
/// to the body's overall motion (what the paper's T_root carries).
pub fn root_track(seq: &Sequence) -> Vec<Rigid> {
    (0..seq.frame_count)
        .into_par_iter()
        .map(|t| {
            let mut sums = ProcrustesSums::default();
            for i in 0..seq.vertices {
                sums.add(1.0, seq.rest[i], seq.pos(t, i));
            }
            sums.solve(&glam::DMat3::IDENTITY).unwrap_or_default()
        })
        .collect()
}

#[cfg(test)]
mod tests;

/// Synthetic test data shared by tests and benchmarks.
pub mod synthetic;
