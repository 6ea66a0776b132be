//! Motion-DiT training: v-prediction on the VAE's scaled motion latents with random frame
//! masks (prediction from the rest frame, continuation, in-betweening, sparse keys), the
//! four losses of section 3.2 on generated frames only, AdamW with cosine annealing, and
//! fixed seeds. The VAE is frozen; only the DiT's variables are optimised.

use super::condition::RigCondition;
use super::config::DitConfig;
use super::latents::{stack, LatentWindow};
use super::model::{MotionDit, MotionLatents};
use super::schedule::NoiseSchedule;
use crate::network::data::Rng;
use crate::network::skinning_layer::skin_points_lbs;
use crate::network::train::{clip_gradients, seeded_model, sorted_vars, warmup_cosine};
use crate::network::RigMoVae;
use candle_core::{Device, Result, Tensor, Var, D};
use candle_nn::{Optimizer, ParamsAdamW, VarMap};

#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct DitTrainConfig {
    pub steps: usize,
    pub batch: usize,
    pub lr: f64,
    pub warmup: usize,
    pub weight_decay: f64,
    pub clip: f64,
    /// (λ_lat, λ_rot, λ_trans, λ_vert).
    pub loss_weights: [f64; 4],
    pub seed: u64,
}

impl Default for DitTrainConfig {
    fn default() -> Self {
        DitTrainConfig {
            steps: 2000,
            batch: 16,
            lr: 1e-4,
            warmup: 50,
            weight_decay: 0.01,
            clip: 1.0,
            loss_weights: [0.5, 1.0, 0.2, 0.1],
            seed: 0,
        }
    }
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct DitStepLog {
    pub step: usize,
    pub loss: f64,
    pub latent: f64,
    pub rotation: f64,
    pub translation: f64,
    pub vertex: f64,
    pub lr: f64,
}

/// Cosine annealing to zero after a linear warm-up.
pub fn learning_rate(cfg: &DitTrainConfig, step: usize) -> f64 {
    warmup_cosine(cfg.lr, cfg.warmup, cfg.steps, step, 0.0)
}

/// A random frame mask over L latent frames (true = observed), from the task families
/// the sampler is used for. At least one frame is always generated.
pub fn sample_mask(rng: &mut Rng, l: usize) -> Vec<bool> {
    let mut m = vec![false; l];
    let u = rng.uniform();
    if u < 0.3 {
        // Prediction from the rest frame alone (1→1 … 1→L).
    } else if u < 0.6 {
        // Continuation: the first p frames are known.
        let p = 1 + (rng.uniform() * (l - 1) as f64) as usize;
        m[..p.min(l - 1)].iter_mut().for_each(|x| *x = true);
    } else if u < 0.85 {
        // In-betweening: the last frame is known, sometimes a prefix too.
        m[l - 1] = true;
        if rng.uniform() < 0.5 && l > 2 {
            let p = (rng.uniform() * (l - 2) as f64) as usize;
            m[..p].iter_mut().for_each(|x| *x = true);
        }
    } else {
        for x in m.iter_mut() {
            *x = rng.uniform() < 0.3;
        }
    }
    if m.iter().all(|x| *x) {
        let i = (rng.uniform() * l as f64) as usize % l;
        m[i] = false;
    }
    m
}

/// Masks [B][L] as a [B, L] f32 tensor.
pub fn mask_tensor(masks: &[Vec<bool>], device: &Device) -> Result<Tensor> {
    let l = masks.first().map_or(0, |m| m.len());
    let flat: Vec<f32> = masks.iter().flat_map(|m| m.iter().map(|&o| if o { 1.0 } else { 0.0 })).collect();
    Tensor::from_vec(flat, (masks.len(), l), device)
}

/// Scaled latents (unit spread) from the VAE's, and back.
pub fn scale_latents(x: &MotionLatents, cfg: &DitConfig) -> Result<MotionLatents> {
    Ok(MotionLatents {
        local: (&x.local / cfg.latent_scale_local)?,
        root: (&x.root / cfg.latent_scale_root)?,
    })
}

pub fn unscale_latents(x: &MotionLatents, cfg: &DitConfig) -> Result<MotionLatents> {
    Ok(MotionLatents {
        local: (&x.local * cfg.latent_scale_local)?,
        root: (&x.root * cfg.latent_scale_root)?,
    })
}

/// Σ m·x / Σ m, with m broadcast to x.
fn masked_mean(x: &Tensor, m: &Tensor) -> Result<Tensor> {
    let m = m.broadcast_as(x.shape())?;
    (x * &m)?.sum_all()? / (m.sum_all()?.to_scalar::<f32>()? as f64 + 1e-6)
}

/// Rotation distance 1 − |⟨q̂, q⟩| = 1 − cos(θ/2), a monotone function of the SO(3)
/// geodesic angle θ; acos itself has an infinite gradient at θ = 0. [.., 4] → [..].
fn rotation_distance(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    1.0 - (a * b)?.sum(D::Minus1)?.abs()?
}

/// What one training batch draws: frame masks [B, L], diffusion steps [B] and noise.
pub fn draw_training_noise(rng: &mut Rng, x0: &MotionLatents, timesteps: usize) -> Result<(Tensor, Vec<usize>, MotionLatents)> {
    let (b, l) = (x0.root.dim(0)?, x0.root.dim(1)?);
    let masks: Vec<Vec<bool>> = (0..b).map(|_| sample_mask(rng, l)).collect();
    let mask = mask_tensor(&masks, x0.local.device())?;
    let ts: Vec<usize> = (0..b).map(|_| (rng.uniform() * timesteps as f64) as usize % timesteps).collect();
    let noise = MotionLatents {
        local: rng.normal_like(&x0.local)?,
        root: rng.normal_like(&x0.root)?,
    };
    Ok((mask, ts, noise))
}

pub struct DitLosses {
    pub total: Tensor,
    pub parts: [f64; 4],
}

/// The training objective for one batch: x₀ (scaled), noise, steps `ts`, masks.
#[allow(clippy::too_many_arguments)]
pub fn losses(
    dit: &MotionDit,
    vae: &RigMoVae,
    schedule: &NoiseSchedule,
    cond: &RigCondition,
    x0: &MotionLatents,
    target_frames: &Tensor,
    noise: &MotionLatents,
    ts: &[usize],
    mask: &Tensor,
    weights: [f64; 4],
) -> Result<DitLosses> {
    let (b, l) = mask.dims2()?;
    let mut x_t = x0.zip(noise, |x, e| schedule.add_noise(x, e, ts))?;
    // The variant without frame condition sees nothing and is scored on every frame.
    let (mask, generated) = if dit.cfg.variant.uses_frames() {
        x_t = x_t.keep_observed(x0, mask)?;
        (mask.clone(), (1.0 - mask)?)
    } else {
        (mask.zeros_like()?, mask.ones_like()?)
    };
    let v_hat = dit.forward(&x_t, ts, cond, x0, &mask)?;
    let v = x0.zip(noise, |x, e| schedule.velocity(x, e, ts))?;
    let g_local = generated.reshape((b, 1, l, 1))?;
    let g_root = generated.reshape((b, l, 1))?;
    let lat = (masked_mean(&(&v_hat.local - &v.local)?.sqr()?, &g_local)? + masked_mean(&(&v_hat.root - &v.root)?.sqr()?, &g_root)?)?;
    let x0_hat = x_t.zip(&v_hat, |x, v| schedule.predict_x0(x, v, ts))?;
    let un = |x: &MotionLatents| unscale_latents(x, &dit.cfg);
    let (lq, lt, rq, rt) = vae.decode_motion(&un(&x0_hat)?.local, &un(&x0_hat)?.root)?;
    let truth = un(x0)?;
    let (tq, tt, trq, trt) = vae.decode_motion(&truth.local.detach(), &truth.root.detach())?;
    let (tq, tt, trq, trt) = (tq.detach(), tt.detach(), trq.detach(), trt.detach());
    let g_bone = generated.reshape((b, l, 1))?; // against [B, L, K]
    let rot = (masked_mean(&rotation_distance(&lq, &tq)?, &g_bone)? + masked_mean(&rotation_distance(&rq, &trq)?, &generated)?)?;
    let g_bone3 = generated.reshape((b, l, 1, 1))?;
    let trans = (masked_mean(&(&lt - &tt)?.sqr()?, &g_bone3)? + masked_mean(&(&rt - &trt)?.sqr()?, &g_root)?)?;
    let recon = skin_points_lbs(&cond.rest, &cond.weights, &cond.centers, &lq, &lt, &rq, &rt)?; // [B, L, N, 3]
    let vert = masked_mean(&(&recon - target_frames)?.sqr()?, &g_bone3)?;
    let total = ((((&lat * weights[0])? + (&rot * weights[1])?)? + (&trans * weights[2])?)? + (&vert * weights[3])?)?;
    let s = |t: &Tensor| -> Result<f64> { Ok(t.to_scalar::<f32>()? as f64) };
    Ok(DitLosses {
        parts: [s(&lat)?, s(&rot)?, s(&trans)?, s(&vert)?],
        total,
    })
}

/// The objective on `windows` with masks, steps and noise drawn from `rng` (training
/// steps and the fixed-seed validation loss share it).
pub fn batch_losses(
    dit: &MotionDit,
    vae: &RigMoVae,
    schedule: &NoiseSchedule,
    weights: [f64; 4],
    windows: &[&LatentWindow],
    rng: &mut Rng,
) -> Result<DitLosses> {
    let (cond, latents, frames) = stack(windows)?;
    let x0 = scale_latents(&latents, &dit.cfg)?;
    let (mask, ts, noise) = draw_training_noise(rng, &x0, schedule.len())?;
    losses(dit, vae, schedule, &cond, &x0, &frames, &noise, &ts, &mask, weights)
}

pub fn new_dit(cfg: &DitConfig, vae: &RigMoVae, seed: u64, device: &Device) -> Result<(MotionDit, VarMap)> {
    seeded_model(seed, device, |vb| {
        MotionDit::new(cfg, vae.cfg.hidden, vae.cfg.z_local, vae.cfg.z_root, vb)
    })
}

pub struct DitTrainer {
    pub cfg: DitTrainConfig,
    pub model: MotionDit,
    pub varmap: VarMap,
    pub schedule: NoiseSchedule,
    opt: candle_nn::AdamW,
    vars: Vec<Var>,
    rng: Rng,
    pub step: usize,
}

impl DitTrainer {
    pub fn new(cfg: &DitConfig, tcfg: DitTrainConfig, vae: &RigMoVae, device: &Device) -> Result<Self> {
        let (model, varmap) = new_dit(cfg, vae, tcfg.seed, device)?;
        let vars = sorted_vars(&varmap);
        let opt = candle_nn::AdamW::new(
            vars.clone(),
            ParamsAdamW {
                lr: tcfg.lr,
                beta1: 0.9,
                beta2: 0.999,
                eps: 1e-8,
                weight_decay: tcfg.weight_decay,
            },
        )?;
        Ok(DitTrainer {
            schedule: NoiseSchedule::scaled_linear(cfg.timesteps, cfg.beta_start, cfg.beta_end),
            rng: Rng::new(tcfg.seed ^ 0x05ee_dd17),
            cfg: tcfg,
            model,
            varmap,
            opt,
            vars,
            step: 0,
        })
    }

    /// Continue from saved weights at `step` (the optimiser's moments start afresh).
    pub fn resume(&mut self, path: &std::path::Path, step: usize) -> Result<()> {
        self.varmap.load(path)?;
        self.step = step;
        self.rng = Rng::new(self.cfg.seed ^ 0x05ee_dd17 ^ (step as u64).wrapping_mul(0x9e37_79b9));
        Ok(())
    }

    pub fn save(&self, path: &std::path::Path) -> Result<()> {
        self.varmap.save(path)
    }

    /// One optimisation step on `windows` (same point count).
    pub fn step(&mut self, vae: &RigMoVae, windows: &[&LatentWindow]) -> Result<DitStepLog> {
        let out = batch_losses(&self.model, vae, &self.schedule, self.cfg.loss_weights, windows, &mut self.rng)?;
        let mut grads = out.total.backward()?;
        let norm = clip_gradients(&mut grads, &self.vars, self.cfg.clip)?;
        let lr = learning_rate(&self.cfg, self.step);
        self.opt.set_learning_rate(lr);
        if norm.is_finite() {
            self.opt.step(&grads)?;
        }
        self.step += 1;
        Ok(DitStepLog {
            step: self.step,
            loss: out.total.to_scalar::<f32>()? as f64,
            latent: out.parts[0],
            rotation: out.parts[1],
            translation: out.parts[2],
            vertex: out.parts[3],
            lr,
        })
    }
}
