//! The top-down `convert` driver: an [`AnimatedMesh`] in, a rig plus its measured error
//! out. It does no I/O, so tests and fuzzers can call it directly.

use crate::ir::AnimatedMesh;
use crate::writers::gltf::WeightEncoding;
use crate::ConvertError;
use glam::DVec3;
use rigmo::metrics::{chamfer_frame, chamfer_normalisation, ErrorAccumulator, Metrics};
use rigmo::{Progress, Rig, SolveReport, SolverConfig};
use std::time::Instant;

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ConvertOptions {
    pub solver: SolverConfig,
    /// Frames the Chamfer distances are averaged over (evenly spaced); 0 = every frame.
    pub chamfer_frames: usize,
    /// The weight encoding the rig is written with: the rig's weights are rounded to it
    /// and its transforms refitted, so the reported error is the file's.
    pub weights: WeightEncoding,
}

impl Default for ConvertOptions {
    fn default() -> Self {
        ConvertOptions {
            solver: SolverConfig::default(),
            chamfer_frames: 20,
            weights: WeightEncoding::default(),
        }
    }
}

/// Transform steps after the weights are rounded to the file's encoding (each makes
/// `rigmo::solver::transforms::SWEEPS_PER_STEP` sweeps over the bones). One step takes the
/// transforms most of the way back to a fit; a second is cheap next to any solve.
const QUANTIZED_REFIT_SWEEPS: usize = 2;

/// How the RigMo network's bones start the solver.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NetworkStart {
    /// The partition of `Partition` competes with the clustering restarts: each runs the
    /// solver's pilot iterations and the best goes on, so the network only wins where it
    /// starts better. The network runs only when no clustering start is already exact.
    Proposal,
    /// Each vertex's strongest bone gives a partition, which motion-aware clustering
    /// refines (Lloyd moves, splits where parts emptied) before the solver: the network
    /// proposes where parts are, the motion decides their borders.
    Partition,
    /// The network's top-4 Gaussian weights themselves (geodesically refined) are the
    /// solver's starting weights; with no iterations this is the feed-forward rig.
    Weights,
}

pub struct Converted {
    /// [N] bind positions in f64 (float32-exact), the ones writers store: the first
    /// frame, or where the solver's bind-pose step moved it.
    pub rest: Vec<DVec3>,
    pub rig: Rig,
    pub solve: SolveReport,
    /// Error of the rig against the input (before any output quantisation).
    pub metrics: Metrics,
    pub seconds_solve: f64,
    /// Of `seconds_solve`, the rounding of the weights to the file's encoding and the
    /// transforms' refit to them ([`rigmo::solver::quantize_rig`]).
    pub seconds_quantize: f64,
    pub seconds_metrics: f64,
}

pub fn to_dvec(p: &[f32; 3]) -> DVec3 {
    DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

pub fn convert(mesh: &AnimatedMesh, opts: &ConvertOptions, progress: &mut dyn FnMut(Progress)) -> Result<Converted, ConvertError> {
    convert_with(mesh, opts, None, progress)
}

/// As [`convert`], initialised from the RigMo network's Gaussian bones when `network` is
/// given (the solver then refines them), else from clustering.
pub fn convert_with(
    mesh: &AnimatedMesh,
    opts: &ConvertOptions,
    network: Option<(&rigmo::network::RigMoVae, NetworkStart)>,
    progress: &mut dyn FnMut(Progress),
) -> Result<Converted, ConvertError> {
    mesh.validate()?;
    let rig_err = |source| ConvertError::Rig {
        path: mesh.source.path.clone(),
        source,
    };
    let rest: Vec<DVec3> = mesh.rest().iter().map(to_dvec).collect();
    let seq = rigmo::Sequence::new(&rest, &mesh.frames).map_err(rig_err)?;
    let started = Instant::now();
    // The network's bones and their weights on this mesh, and each vertex's strongest
    // bone. The network does not depend on the seed, so it runs once for all --tries.
    let mut network_bones: Option<(Vec<rigmo::skinning::Influences>, usize)> = None;
    let mut network_start = |model: &rigmo::network::RigMoVae| -> Result<(Vec<rigmo::skinning::Influences>, usize), rigmo::RigError> {
        if network_bones.is_none() {
            let bones = rigmo::network::infer::predict_bones(model, &mesh.frames, mesh.vertices, &mesh.triangles)?;
            let influences = rigmo::network::infer::influences_on_surface(&rest, &mesh.triangles, &bones, opts.solver.max_influences);
            network_bones = Some((influences, bones.len()));
        }
        Ok(network_bones.clone().expect("computed above"))
    };
    let strongest =
        |influences: &[rigmo::skinning::Influences]| -> Vec<u32> { influences.iter().map(rigmo::skinning::strongest_bone).collect() };
    let solve_once = |cfg: &rigmo::SolverConfig, progress: &mut dyn FnMut(Progress)| -> Result<(Rig, SolveReport), rigmo::RigError> {
        match network {
            None => rigmo::solve(&seq, cfg, progress),
            Some((model, NetworkStart::Weights)) => {
                let (influences, k) = network_start(model)?;
                rigmo::solve_from_influences(&seq, cfg, influences, k, progress)
            }
            Some((model, NetworkStart::Partition)) => {
                let (influences, k) = network_start(model)?;
                rigmo::solver::solve_from_labels(&seq, cfg, strongest(&influences), k, progress)
            }
            Some((model, NetworkStart::Proposal)) => {
                let mut propose = || network_start(model).map(|(influences, k)| (strongest(&influences), k));
                rigmo::solver::solve_with_proposal(&seq, cfg, Some(&mut propose), progress)
            }
        }
    };
    let (rig, solve) = rigmo::solver::best_of_tries(&opts.solver, progress, solve_once).map_err(rig_err)?;
    let quantize_started = Instant::now();
    let mut rig = rigmo::solver::quantize_rig(&seq, rig, opts.weights.scale(), QUANTIZED_REFIT_SWEEPS);
    // The bind pose the rig was fitted to: the first frame, or where the solver moved it.
    let bind = rig.rest.take().unwrap_or_else(|| rest.clone());
    // Bones whose weights all rounded to zero are no longer in the file.
    let mut solve = solve;
    solve.bones_pruned += solve.bones_used - rig.bone_count();
    solve.bones_used = rig.bone_count();
    let seconds_quantize = quantize_started.elapsed().as_secs_f64();
    let seconds_solve = started.elapsed().as_secs_f64();
    let started = Instant::now();
    let metrics = measure(mesh, &bind, &rig, opts.chamfer_frames);
    Ok(Converted {
        rest: bind,
        rig,
        solve,
        metrics,
        seconds_solve,
        seconds_quantize,
        seconds_metrics: started.elapsed().as_secs_f64(),
    })
}

/// E_RMS and max error over every frame; Chamfer over `chamfer_frames` evenly spaced ones.
/// `rest` [N] is the bind pose `rig` deforms; both errors are normalised by the input's
/// first frame, as the judge normalises them.
pub fn measure(mesh: &AnimatedMesh, rest: &[DVec3], rig: &Rig, chamfer_frames: usize) -> Metrics {
    let t_count = mesh.frame_count();
    let first: Vec<DVec3> = mesh.rest().iter().map(to_dvec).collect();
    let mut acc = ErrorAccumulator::new(&first);
    let (centre, inv) = chamfer_normalisation(&first);
    let chamfer_at: Vec<usize> = if chamfer_frames == 0 {
        (0..t_count).collect()
    } else {
        rigmo::solver::sample_frames(t_count, chamfer_frames)
    };
    let (mut l1, mut l2) = (0.0, 0.0);
    for t in 0..t_count {
        let truth: Vec<DVec3> = mesh.frame(t).iter().map(to_dvec).collect();
        let recon = rig.deform(rest, t);
        acc.add_frame(&truth, &recon);
        if chamfer_at.binary_search(&t).is_ok() {
            let a: Vec<DVec3> = truth.iter().map(|p| (*p - centre) * inv).collect();
            let b: Vec<DVec3> = recon.iter().map(|p| (*p - centre) * inv).collect();
            let (x, y) = chamfer_frame(&a, &b);
            l1 += x;
            l2 += y;
        }
    }
    let c = chamfer_at.len().max(1) as f64;
    Metrics {
        e_rms: acc.e_rms(),
        max_error: acc.max_error(),
        chamfer_l1: l1 / c,
        chamfer_l2: l2 / c,
    }
}
