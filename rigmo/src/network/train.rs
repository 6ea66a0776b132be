//! Self-supervised training (section 3.1 of the paper): vertex MSE of frames 1..T-1 plus
//! λ_KL·KL with the KL weight annealed in over the first part of training; AdamW with
//! warm-up and cosine decay, gradient clipping, an EMA of the weights, top-4 skinning in
//! the loop for the last part, fixed seeds. The data source is a closure so the CLI can mix
//! generated figures with caches read from disk.

use super::data::{batch, Rng, Window};
use super::{Config, RigMoVae};
use candle_core::{DType, Device, Result, Tensor, Var};
use candle_nn::{Optimizer, ParamsAdamW, VarBuilder, VarMap};

#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct TrainConfig {
    pub steps: usize,
    pub batch: usize,
    pub lr: f64,
    pub warmup: usize,
    pub weight_decay: f64,
    pub clip: f64,
    pub ema: f64,
    pub kl_weight: f64,
    /// Fraction of steps over which the KL weight ramps from 0 to `kl_weight`.
    pub kl_anneal: f64,
    /// Fraction of steps after which skinning keeps 4 weights per point in the loop.
    pub top4_from: f64,
    pub seed: u64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            steps: 2000,
            batch: 4,
            lr: 3e-4,
            warmup: 100,
            weight_decay: 1e-4,
            clip: 1.0,
            ema: 0.999,
            kl_weight: 1e-6,
            kl_anneal: 0.3,
            top4_from: 0.7,
            seed: 0,
        }
    }
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct StepLog {
    pub step: usize,
    pub loss: f64,
    pub mse: f64,
    pub kl: f64,
    pub lr: f64,
}

/// Learning rate at `step`: linear warm-up, then cosine decay to 10%.
pub fn learning_rate(cfg: &TrainConfig, step: usize) -> f64 {
    warmup_cosine(cfg.lr, cfg.warmup, cfg.steps, step, 0.1)
}

/// `lr` ramped linearly over `warmup` steps, then cosine-decayed to `floor`·`lr` at `steps`.
pub fn warmup_cosine(lr: f64, warmup: usize, steps: usize, step: usize, floor: f64) -> f64 {
    if step < warmup {
        return lr * (step + 1) as f64 / warmup as f64;
    }
    let p = (step - warmup) as f64 / (steps.saturating_sub(warmup)).max(1) as f64;
    lr * (floor + (1.0 - floor) * 0.5 * (1.0 + (std::f64::consts::PI * p.min(1.0)).cos()))
}

/// Overwrites every variable with seeded values, so the same seed gives the same network
/// on any machine. Constant-initialised variables (norm scales, zero-initialised heads)
/// keep their values; biases start at zero; embedding tables have σ = 0.02; every other
/// matrix [out, in] is uniform with σ = 1/√in.
pub fn seed_variables(varmap: &VarMap, seed: u64) -> Result<()> {
    let mut rng = Rng::new(seed);
    let data = varmap.data().lock().unwrap();
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    for name in names {
        let var = &data[name];
        let t = var.as_tensor();
        let values: Vec<f32> = t.flatten_all()?.to_vec1()?;
        if values.iter().all(|v| *v == values[0]) {
            continue;
        }
        let fresh: Vec<f32> = if name.ends_with("bias") {
            vec![0.0; values.len()]
        } else {
            let std = if name.ends_with("embedding") {
                0.02
            } else {
                1.0 / (*t.dims().last().unwrap_or(&1) as f64).sqrt()
            };
            (0..values.len())
                .map(|_| (std * 3f64.sqrt() * rng.range(-1.0, 1.0)) as f32)
                .collect()
        };
        var.set(&Tensor::from_vec(fresh, t.shape(), t.device())?)?;
    }
    Ok(())
}

/// Scales `grads` so their global norm over `vars` is at most `clip`; returns the norm
/// before clipping. A non-finite norm is returned as it is and nothing is scaled (callers
/// skip that step).
pub fn clip_gradients(grads: &mut candle_core::backprop::GradStore, vars: &[Var], clip: f64) -> Result<f64> {
    let mut norm2 = 0.0;
    for v in vars {
        if let Some(g) = grads.get(v.as_tensor()) {
            norm2 += g.sqr()?.sum_all()?.to_scalar::<f32>()? as f64;
        }
    }
    let norm = norm2.sqrt();
    if norm.is_finite() && norm > clip {
        let scale = clip / norm;
        for v in vars {
            if let Some(g) = grads.remove(v.as_tensor()) {
                grads.insert(v.as_tensor(), (g * scale)?);
            }
        }
    }
    Ok(norm)
}

/// Variables in name order, so every sum over them (the gradient norm) is taken in the
/// same order on every run; `VarMap::all_vars` follows a HashMap.
pub fn sorted_vars(varmap: &VarMap) -> Vec<Var> {
    let data = varmap.data().lock().unwrap();
    let mut named: Vec<(&String, &Var)> = data.iter().collect();
    named.sort_by(|a, b| a.0.cmp(b.0));
    named.into_iter().map(|(_, v)| v.clone()).collect()
}

/// The model and its variables, freshly seeded.
pub fn new_model(cfg: &Config, seed: u64, device: &Device) -> Result<(RigMoVae, VarMap)> {
    seeded_model(seed, device, |vb| RigMoVae::new(cfg, vb))
}

/// Builds a model on a fresh f32 `VarMap` and seeds its variables (`seed_variables`).
pub fn seeded_model<T>(seed: u64, device: &Device, build: impl FnOnce(VarBuilder) -> Result<T>) -> Result<(T, VarMap)> {
    let varmap = VarMap::new();
    let model = build(VarBuilder::from_varmap(&varmap, DType::F32, device))?;
    seed_variables(&varmap, seed)?;
    Ok((model, varmap))
}

pub struct Trainer {
    pub cfg: TrainConfig,
    pub model: RigMoVae,
    pub varmap: VarMap,
    opt: candle_nn::AdamW,
    ema: Vec<(Var, Tensor)>,
    pub step: usize,
    device: Device,
    noise: Rng,
}

impl Trainer {
    pub fn new(model_cfg: &Config, cfg: TrainConfig, device: &Device) -> Result<Trainer> {
        let (model, varmap) = new_model(model_cfg, cfg.seed, device)?;
        let noise_seed = cfg.seed.wrapping_add(0x5eed);
        let opt = candle_nn::AdamW::new(
            sorted_vars(&varmap),
            ParamsAdamW {
                lr: cfg.lr,
                beta1: 0.9,
                beta2: 0.999,
                eps: 1e-8,
                weight_decay: cfg.weight_decay,
            },
        )?;
        let mut ema = Vec::new();
        for v in sorted_vars(&varmap) {
            let copy = v.as_tensor().copy()?;
            ema.push((v, copy));
        }
        Ok(Trainer {
            cfg,
            model,
            varmap,
            opt,
            ema,
            step: 0,
            device: device.clone(),
            noise: Rng::new(noise_seed),
        })
    }

    /// Continues from saved weights (`save_ema`) at step `step`: the weights and their EMA
    /// start from the file and the learning-rate schedule from `step`. Optimiser moments
    /// start afresh (they are not saved).
    pub fn resume(&mut self, path: &std::path::Path, step: usize) -> Result<()> {
        self.varmap.load(path)?;
        for (v, e) in &mut self.ema {
            *e = v.as_tensor().copy()?;
        }
        self.step = step;
        Ok(())
    }

    /// One optimisation step on `windows` (all of one size). Returns the logged losses.
    pub fn step(&mut self, windows: &[Window]) -> Result<StepLog> {
        let b = batch(windows, self.model.cfg.neighbors, &self.device)?;
        let top4 = self.step as f64 >= self.cfg.top4_from * self.cfg.steps as f64;
        let out = self.model.forward(&b, Some(&mut self.noise), top4)?;
        let t = b.frames.dim(1)?;
        let target = b.frames.narrow(1, 1, t - 1)?;
        let mse = (&out.recon - &target)?.sqr()?.mean_all()?;
        let anneal = ((self.step as f64) / (self.cfg.kl_anneal * self.cfg.steps as f64).max(1.0)).min(1.0);
        let loss = (&mse + (&out.kl * (self.cfg.kl_weight * anneal))?)?;
        let mut grads = loss.backward()?;
        let vars = sorted_vars(&self.varmap);
        let norm = clip_gradients(&mut grads, &vars, self.cfg.clip)?;
        let lr = learning_rate(&self.cfg, self.step);
        self.opt.set_learning_rate(lr);
        if norm.is_finite() {
            self.opt.step(&grads)?;
        }
        for (v, e) in &mut self.ema {
            *e = ((&*e * self.cfg.ema)? + (v.as_tensor() * (1.0 - self.cfg.ema))?)?;
        }
        self.step += 1;
        Ok(StepLog {
            step: self.step,
            loss: loss.to_scalar::<f32>()? as f64,
            mse: mse.to_scalar::<f32>()? as f64,
            kl: out.kl.to_scalar::<f32>()? as f64,
            lr,
        })
    }

    /// Saves the EMA weights (what inference uses) as safetensors.
    pub fn save_ema(&self, path: &std::path::Path) -> Result<()> {
        let live: Vec<Tensor> = self.ema.iter().map(|(v, _)| v.as_tensor().copy()).collect::<Result<_>>()?;
        for (v, e) in &self.ema {
            v.set(e)?;
        }
        let r = self.varmap.save(path);
        for ((v, _), l) in self.ema.iter().zip(&live) {
            v.set(l)?;
        }
        r
    }
}

/// Mean reconstruction MSE (normalised units) of `model` on `windows`, posterior means.
pub fn evaluate(model: &RigMoVae, windows: &[Window], device: &Device) -> Result<f64> {
    let mut total = 0.0;
    for w in windows {
        let b = batch(std::slice::from_ref(w), model.cfg.neighbors, device)?;
        let out = model.forward(&b, None, true)?;
        let t = b.frames.dim(1)?;
        total += (&out.recon - b.frames.narrow(1, 1, t - 1)?)?
            .sqr()?
            .mean_all()?
            .to_scalar::<f32>()? as f64;
    }
    Ok(total / windows.len().max(1) as f64)
}

#[cfg(test)]
mod tests {
    use super::super::data::{generate_sequence, prepare_window, Surface};
    use super::*;

    const GOLDEN_KL: f32 = 0.955_994_8;

    fn windows(cfg: &Config, count: usize, seed: u64) -> Vec<Window> {
        let mut rng = Rng::new(seed);
        (0..count)
            .map(|_| {
                let frames = generate_sequence(&mut rng, cfg.points, cfg.frames);
                prepare_window(&frames, cfg.points, Surface::Points, cfg).0
            })
            .collect()
    }

    #[test]
    fn shapes_of_every_output_on_the_tiny_config() {
        let cfg = Config::tiny();
        let dev = Device::Cpu;
        let (model, _) = new_model(&cfg, 1, &dev).unwrap();
        let w = windows(&cfg, 2, 3);
        let b = batch(&w, cfg.neighbors, &dev).unwrap();
        let out = model.forward(&b, None, false).unwrap();
        let (n, k, t) = (cfg.points, cfg.bones, cfg.frames - 1);
        assert_eq!(out.centers.dims(), [2, k, 3]);
        assert_eq!(out.scales.dims(), [2, k, 3]);
        assert_eq!(out.quats.dims(), [2, k, 4]);
        assert_eq!(out.weights.dims(), [2, n, k]);
        assert_eq!(out.local_q.dims(), [2, t, k, 4]);
        assert_eq!(out.local_t.dims(), [2, t, k, 3]);
        assert_eq!(out.root_q.dims(), [2, t, 4]);
        assert_eq!(out.root_t.dims(), [2, t, 3]);
        assert_eq!(out.recon.dims(), [2, t, n, 3]);
        // An untrained decoder predicts identity motion: the reconstruction is frame 0.
        let rest = b.frames.narrow(1, 0, 1).unwrap().broadcast_as((2, t, n, 3)).unwrap();
        let diff: f32 = (&out.recon - rest).unwrap().abs().unwrap().max_all().unwrap().to_scalar().unwrap();
        assert!(diff < 1e-5, "{diff}");
    }

    /// A numeric golden of one forward pass from fixed seeds: the KL of the posteriors
    /// (the zero-initialised heads make the geometry trivial at initialisation, the
    /// posteriors are not). Changing the architecture or the initialisation changes it.
    #[test]
    fn fixed_seed_forward_pass_golden() {
        let cfg = Config::tiny();
        let dev = Device::Cpu;
        let w = windows(&cfg, 1, 5);
        let kl = || {
            let (m, _) = new_model(&cfg, 1, &dev).unwrap();
            let b = batch(&w, cfg.neighbors, &dev).unwrap();
            m.forward(&b, None, false).unwrap().kl.to_scalar::<f32>().unwrap()
        };
        let a = kl();
        assert_eq!(a, kl(), "the same seed must give the same forward pass");
        println!("golden KL {a}");
        assert!((a - GOLDEN_KL).abs() <= 1e-4 * GOLDEN_KL.abs(), "KL {a}, golden {GOLDEN_KL}");
        // Training from the same seed on the same data gives the same weights.
        let train = || {
            let mut tr = Trainer::new(
                &cfg,
                TrainConfig {
                    steps: 3,
                    batch: 1,
                    ..Default::default()
                },
                &dev,
            )
            .unwrap();
            for _ in 0..2 {
                tr.step(&w).unwrap();
            }
            sorted_vars(&tr.varmap)
                .iter()
                .flat_map(|v| v.as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap())
                .collect::<Vec<f32>>()
        };
        assert!(train() == train(), "two seeded training runs differ");
    }

    #[test]
    fn every_trainable_variable_receives_a_gradient() {
        let cfg = Config::tiny();
        let dev = Device::Cpu;
        let (model, varmap) = new_model(&cfg, 2, &dev).unwrap();
        // Move the zero-initialised heads off zero first: at exactly zero, the layers
        // before them get no gradient by construction.
        for v in varmap.all_vars() {
            let t = v.as_tensor();
            v.set(&(t + t.randn_like(0.0, 0.01).unwrap()).unwrap()).unwrap();
        }
        let w = windows(&cfg, 2, 7);
        let b = batch(&w, cfg.neighbors, &dev).unwrap();
        let out = model.forward(&b, Some(&mut Rng::new(1)), false).unwrap();
        let t = b.frames.dim(1).unwrap();
        let loss = ((&out.recon - b.frames.narrow(1, 1, t - 1).unwrap())
            .unwrap()
            .sqr()
            .unwrap()
            .mean_all()
            .unwrap()
            + (&out.kl * 1e-3).unwrap())
        .unwrap();
        let grads = loss.backward().unwrap();
        let data = varmap.data().lock().unwrap();
        let mut missing = Vec::new();
        for (name, var) in data.iter() {
            let nonzero = grads
                .get(var.as_tensor())
                .map(|g| g.abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap() > 0.0)
                .unwrap_or(false);
            if !nonzero {
                missing.push(name.clone());
            }
        }
        missing.sort();
        assert!(missing.is_empty(), "no gradient reaches: {missing:?}");
    }

    #[test]
    fn a_short_training_run_lowers_the_loss() {
        let cfg = Config::tiny();
        let dev = Device::Cpu;
        let train = windows(&cfg, 8, 11);
        let mut tr = Trainer::new(
            &cfg,
            TrainConfig {
                steps: 60,
                batch: 4,
                lr: 3e-3,
                warmup: 5,
                ema: 0.0,
                ..Default::default()
            },
            &dev,
        )
        .unwrap();
        let before = evaluate(&tr.model, &train, &dev).unwrap();
        for s in 0..60 {
            let chunk: Vec<Window> = (0..4).map(|i| train[(s * 4 + i) % train.len()].clone()).collect();
            tr.step(&chunk).unwrap();
        }
        let after = evaluate(&tr.model, &train, &dev).unwrap();
        assert!(after < 0.8 * before, "MSE {before} -> {after}");
    }
}
