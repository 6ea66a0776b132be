//! Motion-DiT sizes and the conditioning variant. `paper` follows section 4 of the paper
//! (L = 12 ISTA blocks, H = 512); `cpu` trains on a 2-core machine; `tiny` is for tests.

/// Which conditioning the model gets (the three rows of the paper's ablation table).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// Latent rig feature + decoded skinning weights + Gaussian bone centres + frame mask.
    Full,
    /// Only the rig branch's latent bone tokens, with the frame mask.
    LatentRig,
    /// Full rig conditioning, but no frame-mask pathway: observed frames are not shown.
    NoFrameCondition,
}

impl Variant {
    pub fn by_name(name: &str) -> Option<Variant> {
        match name {
            "full" => Some(Variant::Full),
            "latent-rig" => Some(Variant::LatentRig),
            "no-frame-condition" => Some(Variant::NoFrameCondition),
            _ => None,
        }
    }

    pub fn uses_frames(self) -> bool {
        self != Variant::NoFrameCondition
    }

    pub fn uses_decoded_rig(self) -> bool {
        self != Variant::LatentRig
    }
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DitConfig {
    /// Token width H.
    pub hidden: usize,
    pub heads: usize,
    /// ISTA blocks L.
    pub layers: usize,
    /// Diffusion steps of the DDPM schedule.
    pub timesteps: usize,
    /// Scaled-linear schedule: β_t = (lerp(√β_start, √β_end, t/(T−1)))².
    pub beta_start: f64,
    pub beta_end: f64,
    pub variant: Variant,
    /// Latents are divided by these before diffusion so they have unit spread (measured
    /// over the training latents by `train-dit`, stored with the weights).
    pub latent_scale_local: f64,
    pub latent_scale_root: f64,
}

impl DitConfig {
    fn with(hidden: usize, heads: usize, layers: usize) -> DitConfig {
        DitConfig {
            hidden,
            heads,
            layers,
            timesteps: 1000,
            // The paper gives the schedule's shape but not its ends; these are the
            // Stable Diffusion / diffusers defaults for "scaled_linear".
            beta_start: 0.00085,
            beta_end: 0.012,
            variant: Variant::Full,
            latent_scale_local: 1.0,
            latent_scale_root: 1.0,
        }
    }

    pub fn paper() -> DitConfig {
        DitConfig::with(512, 8, 12)
    }

    pub fn cpu() -> DitConfig {
        DitConfig::with(64, 4, 3)
    }

    pub fn tiny() -> DitConfig {
        DitConfig::with(16, 2, 1)
    }

    pub fn by_name(name: &str) -> Option<DitConfig> {
        match name {
            "paper" => Some(DitConfig::paper()),
            "cpu" => Some(DitConfig::cpu()),
            "tiny" => Some(DitConfig::tiny()),
            _ => None,
        }
    }
}
