//! From a sequence in world units to generated world-space bone tracks: fill the frames
//! that are not observed, encode the window with the VAE (rig + observed latents), sample
//! the missing latents with the DiT, decode them, and express every bone's SE(3) in the
//! sequence's coordinates so writers get an ordinary [`crate::Rig`]. Animations longer
//! than the VAE's window are made window by window ([`generate_animation`]).

use super::condition::RigCondition;
use super::model::{MotionDit, MotionLatents};
use super::sample::sample;
use super::schedule::NoiseSchedule;
use super::train::{mask_tensor, scale_latents, unscale_latents};
use crate::gaussian::GaussianBone;
use crate::math::Rigid;
use crate::network::data::{batch, prepare_window, Normalization, Rng, Surface};
use crate::network::infer::bones_to_world;
use crate::network::RigMoVae;
use crate::skinning::Influences;
use crate::Rig;
use candle_core::{Device, Result, Tensor};
use glam::{DQuat, DVec3};

/// The window's frames [window, N, 3]: observed frames as given, others linear between
/// the observed frames around them, or held at the last observed one after it.
/// `observed` is sorted, starts at 0, and every index is < `frames.len() / n`.
pub fn fill_window(frames: &[[f32; 3]], n: usize, observed: &[usize], window: usize) -> Vec<[f32; 3]> {
    let mut out = Vec::with_capacity(window * n);
    for f in 0..window {
        let before = *observed.iter().rev().find(|&&o| o <= f).unwrap_or(&0);
        let after = observed.iter().find(|&&o| o >= f).copied();
        match after {
            Some(a) if a != before => {
                let u = (f - before) as f32 / (a - before) as f32;
                let (p, q) = (&frames[before * n..(before + 1) * n], &frames[a * n..(a + 1) * n]);
                out.extend(
                    p.iter()
                        .zip(q)
                        .map(|(p, q)| [p[0] + u * (q[0] - p[0]), p[1] + u * (q[1] - p[1]), p[2] + u * (q[2] - p[2])]),
                );
            }
            _ => out.extend_from_slice(&frames[before * n..(before + 1) * n]),
        }
    }
    out
}

/// A window encoded by the VAE: the rig condition, the (unscaled) latents of every frame
/// (meaningful at observed frames), the world-space bones and the normalisation.
pub struct Prepared {
    pub cond: RigCondition,
    pub latents: MotionLatents,
    pub bones: Vec<GaussianBone>,
    pub norm: Normalization,
    /// [L] true where latent frame l (frame l + 1) is observed.
    pub mask: Vec<bool>,
}

pub fn prepare(vae: &RigMoVae, frames: &[[f32; 3]], n: usize, surface: Surface, observed: &[usize]) -> Result<Prepared> {
    let window = vae.cfg.frames;
    let filled = fill_window(frames, n, observed, window);
    let (w, norm, _) = prepare_window(&filled, n, surface, &vae.cfg);
    let b = batch(std::slice::from_ref(&w), vae.cfg.neighbors, &Device::Cpu)?;
    let enc = vae.encode(&b)?;
    let weights = enc.weights(4)?;
    let bones = bones_to_world(&enc.rig.centers, &enc.rig.scales, &enc.rig.quats, &norm)?;
    Ok(Prepared {
        cond: RigCondition {
            tokens: enc.rig.tokens,
            centers: enc.rig.centers,
            scales: enc.rig.scales,
            weights,
            rest: enc.rest,
        },
        latents: MotionLatents {
            local: enc.post.local_mu,
            root: enc.post.root_mu,
        },
        bones,
        norm,
        mask: (1..window).map(|f| observed.contains(&f)).collect(),
    })
}

/// Samples the unobserved latents; returns unscaled latents for every frame.
pub fn generate_latents(dit: &MotionDit, prepared: &Prepared, steps: usize, seed: u64) -> Result<MotionLatents> {
    let schedule = NoiseSchedule::scaled_linear(dit.cfg.timesteps, dit.cfg.beta_start, dit.cfg.beta_end);
    let observed = scale_latents(&prepared.latents, &dit.cfg)?;
    let mask = mask_tensor(std::slice::from_ref(&prepared.mask), &Device::Cpu)?;
    let mut rng = Rng::new(seed);
    let x = sample(dit, &schedule, &prepared.cond, &observed, &mask, steps, &mut rng)?;
    unscale_latents(&x, &dit.cfg)
}

fn quat(v: &[f32]) -> DQuat {
    DQuat::from_xyzw(v[1] as f64, v[2] as f64, v[3] as f64, v[0] as f64).normalize()
}

fn vec3(v: &[f32]) -> DVec3 {
    DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64)
}

/// Bone tracks in world units for frames 0..=L (frame 0 is the rest pose): root [L+1]
/// and full bone motions [(L+1)·K], each mapping rest points to the frame.
pub fn world_tracks(vae: &RigMoVae, prepared: &Prepared, latents: &MotionLatents) -> Result<(Vec<Rigid>, Vec<Rigid>)> {
    let (lq, lt, rq, rt) = vae.decode_motion(&latents.local, &latents.root)?;
    let (_, l, k, _) = lq.dims4()?;
    let flat = |t: &Tensor| -> Result<Vec<f32>> { t.flatten_all()?.to_vec1() };
    let (lq, lt, rq, rt) = (flat(&lq)?, flat(&lt)?, flat(&rq)?, flat(&rt)?);
    let pivots = flat(&prepared.cond.centers)?;
    let (c, s) = (DVec3::from(prepared.norm.centre), prepared.norm.scale);
    // x_n = s (x − c); a normalised motion x_n ↦ R x_n + u is x ↦ R x + (u / s + c − R c).
    let to_world = |m: Rigid| Rigid::new(m.rot, m.trans / s + c - m.rot * c);
    let mut root = vec![Rigid::IDENTITY];
    let mut world = vec![Rigid::IDENTITY; k];
    for f in 0..l {
        let r = Rigid::from_quat_trans(quat(&rq[4 * f..4 * f + 4]), vec3(&rt[3 * f..3 * f + 3]));
        root.push(to_world(r));
        for b in 0..k {
            let i = f * k + b;
            let q = quat(&lq[4 * i..4 * i + 4]);
            let p = vec3(&pivots[3 * b..3 * b + 3]);
            // x ↦ R (x − p) + p + t.
            let local = Rigid::from_quat_trans(q, p - q * p + vec3(&lt[3 * i..3 * i + 3]));
            world.push(to_world(r.compose(&local)));
        }
    }
    Ok((root, world))
}

/// Where each window of a generation starts: the first at frame 0, each next one
/// `window − context` frames after the one before, so that it observes the last
/// `context` frames made so far. The last window may reach past `frames`. Up to
/// `window` frames there is one window whatever the context; beyond, it needs
/// 1 ≤ `context` < `window`.
pub fn window_starts(frames: usize, window: usize, context: usize) -> Vec<usize> {
    let mut starts = vec![0];
    if frames <= window {
        return starts;
    }
    assert!(context >= 1 && context < window, "context {context} for a window of {window}");
    while let Some(&s) = starts.last() {
        if s + window >= frames {
            break;
        }
        starts.push(s + window - context);
    }
    starts
}

/// What a generation asks for: output length, the frames each later window observes from
/// the one before, DDIM steps and the seed.
#[derive(Clone, Copy, Debug)]
pub struct GenerateOptions {
    pub frames: usize,
    pub context: usize,
    pub steps: usize,
    pub seed: u64,
}

/// A generated animation: one rig over every output frame (the first window's bones and
/// weights), the window starts, and per later window how far the shared rig's refit is
/// from that window's own rig (RMS distance over its new frames, a fraction of the rest
/// bounding-box diagonal).
pub struct Generation {
    pub rig: Rig,
    pub starts: Vec<usize>,
    pub refit_errors: Vec<f64>,
}

/// Transform steps that fit the shared rig to a later window's frames.
const REFIT_STEPS: usize = 4;

/// Generates `opts.frames` frames from `input` ([T_in, N] frame-major, frame 0 the rest
/// pose) with `observed` input frames kept (sorted, 0 first, each < T_in and
/// < `opts.frames`).
///
/// One window holds the VAE's `frames`. A longer animation is made window by window
/// ([`window_starts`]): each later window is encoded with the last `context` frames made
/// so far as its observed prefix (its rest pose is the first of them) and with any
/// observed input frame inside it, and the DiT fills the rest. Every window has its own
/// network rig, but a skinned file has one: the first window's bones and weights are
/// kept, and each new frame's bone motions are fitted to the frame the window's rig made
/// (hard-label Procrustes, then [`REFIT_STEPS`] transform steps with the weights fixed).
/// The root of a new frame is the window's root composed with the root at its start.
/// `progress` hears (windows done, windows) after each window.
#[allow(clippy::too_many_arguments)]
pub fn generate_animation(
    vae: &RigMoVae,
    dit: &MotionDit,
    input: &[[f32; 3]],
    n: usize,
    surface: Surface,
    observed: &[usize],
    opts: GenerateOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Generation> {
    use crate::network::infer::influences_from_bones;
    use crate::skinning::skin_points_lbs;

    let window = vae.cfg.frames;
    let starts = window_starts(opts.frames, window, opts.context);
    let to_f32 = |p: &DVec3| [p.x as f32, p.y as f32, p.z as f32];
    let to_f64 = |p: &[f32; 3]| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
    let rest: Vec<DVec3> = input[..n].iter().map(to_f64).collect();
    let first_observed: Vec<usize> = observed.iter().copied().filter(|&f| f < window).collect();
    let prepared = prepare(vae, input, n, surface, &first_observed)?;
    let latents = generate_latents(dit, &prepared, opts.steps, opts.seed)?;
    let (mut root, mut world) = world_tracks(vae, &prepared, &latents)?;
    let k = prepared.bones.len();
    let made = window.min(opts.frames);
    root.truncate(made);
    world.truncate(made * k);
    let influences = influences_from_bones(&rest, &prepared.bones, 4);
    let diagonal = crate::math::bbox_diagonal(rest.iter().copied()).max(f64::MIN_POSITIVE);
    let mut refit_errors = Vec::new();
    progress(1, starts.len());
    for (j, &start) in starts.iter().enumerate().skip(1) {
        // The window: the context frames as the shared rig makes them, observed input
        // frames inside it; the other frames are filled by `prepare`.
        let mut frames = vec![[0.0f32; 3]; window * n];
        let mut local_observed: Vec<usize> = (0..opts.context).collect();
        for p in 0..opts.context {
            let pose = skin_points_lbs(&rest, &influences, &world[(start + p) * k..(start + p + 1) * k]);
            frames[p * n..(p + 1) * n].iter_mut().zip(&pose).for_each(|(d, s)| *d = to_f32(s));
        }
        for &f in observed.iter().filter(|&&f| f >= start + opts.context && f < start + window) {
            frames[(f - start) * n..(f - start + 1) * n].copy_from_slice(&input[f * n..(f + 1) * n]);
            local_observed.push(f - start);
        }
        let window_rest: Vec<DVec3> = frames[..n].iter().map(to_f64).collect();
        let seed = opts.seed.wrapping_add((j as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let prepared_j = prepare(vae, &frames, n, surface, &local_observed)?;
        let latents_j = generate_latents(dit, &prepared_j, opts.steps, seed)?;
        let (root_j, world_j) = world_tracks(vae, &prepared_j, &latents_j)?;
        let k_j = prepared_j.bones.len();
        let influences_j = influences_from_bones(&window_rest, &prepared_j.bones, 4);
        let new: Vec<usize> = (opts.context..window).filter(|p| start + p < opts.frames).collect();
        let mut targets = Vec::with_capacity(new.len() * n);
        for &p in &new {
            let pose = skin_points_lbs(&window_rest, &influences_j, &world_j[p * k_j..(p + 1) * k_j]);
            targets.extend(pose.iter().map(to_f32));
            root.push(root_j[p].compose(&root[start]));
        }
        let (fitted, error) = refit_tracks(
            &rest,
            &influences,
            &targets,
            &world[(start + opts.context - 1) * k..(start + opts.context) * k],
        )
        .map_err(|e| candle_core::Error::Msg(format!("window at frame {start}: {e}")))?;
        refit_errors.push((error / (n * new.len()).max(1) as f64).sqrt() / diagonal);
        world.extend(fitted);
        progress(j + 1, starts.len());
    }
    let rig = Rig::from_world_tracks(prepared.bones, influences, root, &world);
    Ok(Generation { rig, starts, refit_errors })
}

/// Bone motions [T, K] for fixed `influences` [N] (over K = `fallback.len()` bones) that
/// reproduce `targets` [T, N] from `rest` [N], and the error Σ|v − v̂|² they leave. Hard
/// labels (each vertex's strongest bone) give every bone a closed-form start; a bone that
/// is nobody's strongest starts from its motion in `fallback` [K]. Then
/// [`REFIT_STEPS`] transform steps.
pub fn refit_tracks(
    rest: &[DVec3],
    influences: &[Influences],
    targets: &[[f32; 3]],
    fallback: &[Rigid],
) -> std::result::Result<(Vec<Rigid>, f64), crate::RigError> {
    use crate::skinning::strongest_bone;
    use crate::solver::{transforms, Sequence};
    let k = fallback.len();
    let seq = Sequence::new(rest, targets)?;
    let labels: Vec<u32> = influences.iter().map(strongest_bone).collect();
    let mut labelled = vec![false; k];
    labels.iter().for_each(|&b| labelled[b as usize] = true);
    let mut fitted = transforms::fit_hard(&seq, &labels, k);
    for frame in fitted.chunks_mut(k) {
        for (b, m) in frame.iter_mut().enumerate() {
            if !labelled[b] {
                *m = fallback[b];
            }
        }
    }
    let error = (0..REFIT_STEPS)
        .map(|_| transforms::update(&seq, influences, &mut fitted, k))
        .last()
        .unwrap_or_else(|| transforms::total_error(&seq, influences, &fitted, k));
    Ok((fitted, error))
}
