//! Few-step DDIM sampling of motion latents, with observed frames held at their clean
//! values at every step.

use super::condition::RigCondition;
use super::model::{MotionDit, MotionLatents};
use super::schedule::NoiseSchedule;
use crate::network::data::Rng;
use candle_core::{Result, Tensor};

/// Scaled latents for every frame: `observed` (scaled; read where `mask` [B, L] is 1) kept,
/// the rest drawn from noise by `steps` DDIM steps. `shape_like` gives the shapes.
pub fn sample(
    dit: &MotionDit,
    schedule: &NoiseSchedule,
    cond: &RigCondition,
    observed: &MotionLatents,
    mask: &Tensor,
    steps: usize,
    rng: &mut Rng,
) -> Result<MotionLatents> {
    let uses_frames = dit.cfg.variant.uses_frames();
    let model_mask = if uses_frames { mask.clone() } else { mask.zeros_like()? };
    let mut x = MotionLatents {
        local: rng.normal_like(&observed.local)?,
        root: rng.normal_like(&observed.root)?,
    };
    let ts = schedule.ddim_timesteps(steps);
    let b = mask.dim(0)?;
    for (i, &t) in ts.iter().enumerate() {
        if uses_frames {
            x = x.keep_observed(observed, mask)?;
        }
        let v = dit.forward(&x, &vec![t; b], cond, observed, &model_mask)?;
        let prev = ts.get(i + 1).copied();
        let local = schedule.ddim_step(&x.local, &v.local, t, prev)?.0;
        let root = schedule.ddim_step(&x.root, &v.root, t, prev)?.0;
        x = MotionLatents { local, root };
    }
    // Observed frames are the observations, whatever the variant generated there.
    x.keep_observed(observed, mask)
}
