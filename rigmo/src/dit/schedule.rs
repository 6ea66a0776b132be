//! The DDPM noise schedule (scaled-linear β, v-prediction) and the DDIM update used for
//! few-step sampling. Plain f64 arithmetic on schedule values; tensors only where latents
//! are combined.

use candle_core::{Result, Tensor};

#[derive(Clone, Debug)]
pub struct NoiseSchedule {
    /// [timesteps] β_t.
    pub betas: Vec<f64>,
    /// [timesteps] ᾱ_t = Π_{s ≤ t} (1 − β_s).
    pub alphas_cumprod: Vec<f64>,
}

impl NoiseSchedule {
    pub fn scaled_linear(timesteps: usize, beta_start: f64, beta_end: f64) -> NoiseSchedule {
        let (a, b) = (beta_start.sqrt(), beta_end.sqrt());
        let last = (timesteps.max(2) - 1) as f64;
        let betas: Vec<f64> = (0..timesteps)
            .map(|t| {
                let s = a + (b - a) * t as f64 / last;
                s * s
            })
            .collect();
        let mut prod = 1.0;
        let alphas_cumprod = betas
            .iter()
            .map(|beta| {
                prod *= 1.0 - beta;
                prod
            })
            .collect();
        NoiseSchedule { betas, alphas_cumprod }
    }

    pub fn len(&self) -> usize {
        self.betas.len()
    }

    pub fn is_empty(&self) -> bool {
        self.betas.is_empty()
    }

    /// (√ᾱ_t, √(1 − ᾱ_t)).
    pub fn coefficients(&self, t: usize) -> (f64, f64) {
        let a = self.alphas_cumprod[t];
        (a.sqrt(), (1.0 - a).sqrt())
    }

    /// Per-sample coefficients as [B, 1, ..] tensors shaped to broadcast against `like`.
    fn per_sample(&self, ts: &[usize], like: &Tensor) -> Result<(Tensor, Tensor)> {
        let mut shape = vec![ts.len()];
        shape.extend(std::iter::repeat_n(1, like.rank() - 1));
        let (a, s): (Vec<f32>, Vec<f32>) = ts
            .iter()
            .map(|&t| {
                let (a, s) = self.coefficients(t);
                (a as f32, s as f32)
            })
            .unzip();
        Ok((
            Tensor::from_vec(a, shape.clone(), like.device())?,
            Tensor::from_vec(s, shape, like.device())?,
        ))
    }

    /// x_t = √ᾱ_t x₀ + √(1−ᾱ_t) ε, per sample b of [B, ..].
    pub fn add_noise(&self, x0: &Tensor, noise: &Tensor, ts: &[usize]) -> Result<Tensor> {
        let (a, s) = self.per_sample(ts, x0)?;
        x0.broadcast_mul(&a)? + noise.broadcast_mul(&s)?
    }

    /// The v-prediction target v = √ᾱ_t ε − √(1−ᾱ_t) x₀.
    pub fn velocity(&self, x0: &Tensor, noise: &Tensor, ts: &[usize]) -> Result<Tensor> {
        let (a, s) = self.per_sample(ts, x0)?;
        noise.broadcast_mul(&a)? - x0.broadcast_mul(&s)?
    }

    /// x̂₀ = √ᾱ_t x_t − √(1−ᾱ_t) v̂.
    pub fn predict_x0(&self, x_t: &Tensor, v: &Tensor, ts: &[usize]) -> Result<Tensor> {
        let (a, s) = self.per_sample(ts, x_t)?;
        x_t.broadcast_mul(&a)? - v.broadcast_mul(&s)?
    }

    /// ε̂ = √(1−ᾱ_t) x_t + √ᾱ_t v̂.
    pub fn predict_noise(&self, x_t: &Tensor, v: &Tensor, ts: &[usize]) -> Result<Tensor> {
        let (a, s) = self.per_sample(ts, x_t)?;
        x_t.broadcast_mul(&s)? + v.broadcast_mul(&a)?
    }

    /// The timesteps a `steps`-step DDIM sampler visits, from noisiest to cleanest
    /// ("trailing" spacing, so the first step starts at t = timesteps − 1).
    pub fn ddim_timesteps(&self, steps: usize) -> Vec<usize> {
        let n = self.len();
        let steps = steps.clamp(1, n);
        let mut ts: Vec<usize> = (0..steps)
            .map(|i| ((n as f64 * (steps - i) as f64 / steps as f64).round() as usize).saturating_sub(1))
            .collect();
        ts.dedup();
        ts
    }

    /// One deterministic DDIM step (η = 0) from t to `prev` (None: the clean end).
    /// Returns (x_prev, x̂₀).
    pub fn ddim_step(&self, x_t: &Tensor, v: &Tensor, t: usize, prev: Option<usize>) -> Result<(Tensor, Tensor)> {
        let b = x_t.dim(0)?;
        let ts = vec![t; b];
        let x0 = self.predict_x0(x_t, v, &ts)?;
        match prev {
            None => Ok((x0.clone(), x0)),
            Some(p) => {
                let eps = self.predict_noise(x_t, v, &ts)?;
                let (a, s) = self.coefficients(p);
                Ok((((&x0 * a)? + (eps * s)?)?, x0))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn schedule_matches_closed_form() {
        let s = NoiseSchedule::scaled_linear(1000, 0.00085, 0.012);
        assert_eq!(s.len(), 1000);
        assert!((s.betas[0] - 0.00085).abs() < 1e-15);
        assert!((s.betas[999] - 0.012).abs() < 1e-15);
        // β at the midpoint of the square-root ramp.
        let mid = (0.00085f64.sqrt() + (0.012f64.sqrt() - 0.00085f64.sqrt()) * 500.0 / 999.0).powi(2);
        assert!((s.betas[500] - mid).abs() < 1e-15);
        // ᾱ_t is the running product, computed here in log space.
        for t in [0usize, 10, 499, 999] {
            let log: f64 = (0..=t).map(|i| (1.0 - s.betas[i]).ln()).sum();
            assert!((s.alphas_cumprod[t] - log.exp()).abs() < 1e-12, "t={t}");
        }
        // Lin et al. 2024 ("Common diffusion noise schedules are flawed") give
        // √ᾱ_999 = 0.068265 for this schedule: ᾱ_999 ≈ 0.004660.
        assert!((s.alphas_cumprod[999] - 0.004660).abs() < 2e-5, "{}", s.alphas_cumprod[999]);
        assert!(s.alphas_cumprod.windows(2).all(|w| w[1] < w[0]));
    }

    #[test]
    fn v_prediction_round_trip_is_exact() {
        let dev = Device::Cpu;
        let s = NoiseSchedule::scaled_linear(1000, 0.00085, 0.012);
        let x0 = Tensor::randn(0f32, 1.0, (3, 5, 4, 2), &dev).unwrap();
        let eps = Tensor::randn(0f32, 1.0, (3, 5, 4, 2), &dev).unwrap();
        let ts = [0usize, 400, 999];
        let xt = s.add_noise(&x0, &eps, &ts).unwrap();
        let v = s.velocity(&x0, &eps, &ts).unwrap();
        let back = s.predict_x0(&xt, &v, &ts).unwrap();
        let noise = s.predict_noise(&xt, &v, &ts).unwrap();
        let err = |a: &Tensor, b: &Tensor| (a - b).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
        assert!(err(&back, &x0) < 1e-5, "{}", err(&back, &x0));
        assert!(err(&noise, &eps) < 1e-5);
        // With the true v, one DDIM step from any t lands on the noised x₀ at prev.
        let (prev, _) = s
            .ddim_step(&xt.narrow(0, 1, 1).unwrap(), &v.narrow(0, 1, 1).unwrap(), 400, Some(100))
            .unwrap();
        let want = s
            .add_noise(&x0.narrow(0, 1, 1).unwrap(), &eps.narrow(0, 1, 1).unwrap(), &[100])
            .unwrap();
        assert!(err(&prev, &want) < 1e-5);
    }

    #[test]
    fn ddim_timesteps_run_from_noisiest_to_clean() {
        let s = NoiseSchedule::scaled_linear(1000, 0.00085, 0.012);
        assert_eq!(s.ddim_timesteps(4), vec![999, 749, 499, 249]);
        assert_eq!(s.ddim_timesteps(1), vec![999]);
        assert_eq!(s.ddim_timesteps(5000).len(), 1000);
    }
}
