//! A deterministic synthetic sequence for tests and benchmarks.

use crate::math::Rigid;
use glam::{DQuat, DVec3};

/// Rigid motions [T, K] unrelated to any mesh's: rotations of up to 0.6 rad about random
/// axes and translations of 0.3, the same for the same seed.
#[cfg(test)]
pub(crate) fn random_motions(frames: usize, k: usize, seed: u64) -> Vec<Rigid> {
    let mut rng = crate::network::data::Rng::new(seed);
    (0..frames * k)
        .map(|_| {
            Rigid::from_quat_trans(
                DQuat::from_axis_angle(rng.unit_vector(), rng.range(0.0, 0.6)),
                0.3 * rng.unit_vector(),
            )
        })
        .collect()
}

/// A bending cylinder along x driven by `bones` segments with smooth two-bone weights,
/// animated by angles that differ per segment: the case where Dem Bones collapsed to 1 bone.
pub fn bending_cylinder(bones: usize, frames: usize) -> (Vec<DVec3>, Vec<[f32; 3]>) {
    let rings = 12 * bones;
    let around = 10;
    let length = bones as f64;
    let mut rest = Vec::new();
    for r in 0..rings {
        let x = length * r as f64 / (rings - 1) as f64;
        for a in 0..around {
            let phi = std::f64::consts::TAU * a as f64 / around as f64;
            rest.push(DVec3::new(x, 0.2 * phi.cos(), 0.2 * phi.sin()));
        }
    }
    let mut frames_out = Vec::new();
    for t in 0..frames {
        // Chain of joints at x = 0, 1, 2, ...; joint j rotates about z.
        let mut chain = vec![Rigid::IDENTITY; bones];
        let mut acc = Rigid::IDENTITY;
        for (j, c) in chain.iter_mut().enumerate() {
            let angle = 0.6 * ((t as f64) * 0.3 + j as f64).sin();
            let pivot = DVec3::new(j as f64, 0.0, 0.0);
            let local = Rigid::translation(pivot)
                .compose(&Rigid::from_quat_trans(DQuat::from_rotation_z(angle), DVec3::ZERO))
                .compose(&Rigid::translation(-pivot));
            acc = acc.compose(&local);
            *c = acc;
        }
        for p in &rest {
            let u = p.x.clamp(0.0, length - 1e-9);
            let seg = u.floor() as usize;
            let f = u - seg as f64;
            // Blend with the previous segment near each joint.
            let (a, b, wb) = if f < 0.25 && seg > 0 {
                (seg - 1, seg, 0.5 + 2.0 * f)
            } else {
                (seg, seg, 1.0)
            };
            let v = (1.0 - wb) * chain[a].apply(*p) + wb * chain[b].apply(*p);
            frames_out.push([v.x as f32, v.y as f32, v.z as f32]);
        }
    }
    (rest, frames_out)
}
