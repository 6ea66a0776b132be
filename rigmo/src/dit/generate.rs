//! From a sequence in world units to generated world-space bone tracks: fill the frames
//! that are not observed, encode the window with the VAE (rig + observed latents), sample
//! the missing latents with the DiT, decode them, and express every bone's SE(3) in the
//! sequence's coordinates so writers get an ordinary [`crate::Rig`].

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
