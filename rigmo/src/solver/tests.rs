use super::*;
use glam::{DQuat, DVec3};

/// A bending cylinder along x driven by `bones` segments with smooth two-bone weights,
/// animated by angles that differ per segment: the case where Dem Bones collapsed to 1 bone.
pub(crate) fn bending_cylinder(bones: usize, frames: usize) -> (Vec<DVec3>, Vec<[f32; 3]>) {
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

fn quiet(_: Progress) {}

#[test]
fn three_bone_cylinder_is_recovered_for_every_k() {
    let (rest, frames) = bending_cylinder(3, 30);
    let seq = Sequence::new(&rest, &frames).unwrap();
    for k in [2usize, 3, 8] {
        let cfg = SolverConfig {
            bones: k,
            ..Default::default()
        };
        let (rig, report) = solve(&seq, &cfg, &mut quiet).unwrap();
        let e = report.e_rms_history.last().copied().unwrap();
        assert!(report.bones_used >= k.min(3), "K={k}: only {} bones used", report.bones_used);
        assert_eq!(rig.bone_count(), report.bones_used);
        if k >= 3 {
            assert!(e < 0.5, "K={k}: E_RMS {e}");
        }
        // The rig's own deformation must match the solver's error bookkeeping.
        let mut acc = crate::metrics::ErrorAccumulator::new(&rest);
        for t in 0..seq.frame_count {
            let truth: Vec<DVec3> = (0..rest.len()).map(|i| seq.pos(t, i)).collect();
            acc.add_frame(&truth, &rig.deform(&rest, t));
        }
        assert!(
            (acc.e_rms() - report.e_rms_history.iter().cloned().fold(f64::INFINITY, f64::min)).abs() < 1e-6 * (1.0 + acc.e_rms()),
            "{} vs {:?}",
            acc.e_rms(),
            report.e_rms_history
        );
    }
}

#[test]
fn rigid_motion_needs_one_bone_and_is_exact() {
    let (rest, _) = bending_cylinder(2, 1);
    let mut frames = Vec::new();
    for t in 0..10 {
        let m = Rigid::from_quat_trans(DQuat::from_rotation_y(0.1 * t as f64), DVec3::new(t as f64, 0.0, 0.0));
        for p in &rest {
            let v = m.apply(*p);
            frames.push([v.x as f32, v.y as f32, v.z as f32]);
        }
    }
    let seq = Sequence::new(&rest, &frames).unwrap();
    let (rig, report) = solve(
        &seq,
        &SolverConfig {
            bones: 8,
            ..Default::default()
        },
        &mut quiet,
    )
    .unwrap();
    assert!(report.e_rms_history.last().unwrap() < &1e-3);
    assert!(rig.used_bones() >= 1);
}

#[test]
fn same_input_same_rig_whatever_the_thread_count() {
    let (rest, frames) = bending_cylinder(3, 12);
    let seq = Sequence::new(&rest, &frames).unwrap();
    let cfg = SolverConfig {
        bones: 6,
        ..Default::default()
    };
    let run = |threads| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| solve(&seq, &cfg, &mut quiet).unwrap().0)
    };
    let (a, b) = (run(1), run(2));
    assert_eq!(a.influences, b.influences);
    assert_eq!(a.local, b.local);
    assert_eq!(a.root, b.root);
}

#[test]
fn bad_sequences_are_refused() {
    let rest = vec![DVec3::ZERO; 2];
    assert!(matches!(Sequence::new(&rest, &[]), Err(RigError::NoFrames)));
    assert!(matches!(
        Sequence::new(&rest, &[[0.0; 3]; 3]),
        Err(RigError::FrameSizeMismatch { .. })
    ));
    assert!(matches!(
        Sequence::new(&rest, &[[0.0, f32::NAN, 0.0], [0.0; 3]]),
        Err(RigError::NonFinite { frame: 0, vertex: 0 })
    ));
    assert!(matches!(Sequence::new(&[], &[]), Err(RigError::NoVertices)));
}

#[test]
fn sample_frames_cover_both_ends() {
    assert_eq!(sample_frames(1, 24), vec![0]);
    assert_eq!(sample_frames(5, 24), vec![0, 1, 2, 3, 4]);
    let s = sample_frames(100, 5);
    assert_eq!(s.first(), Some(&0));
    assert_eq!(s.last(), Some(&99));
}
