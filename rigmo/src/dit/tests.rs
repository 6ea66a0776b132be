//! Shape, gradient and short-training tests of the Motion-DiT on the tiny configs.

use super::condition::weight_moments;
use super::ista::{BlockContext, IstaBlock};
use super::latents::{encode_windows, latent_scales, stack, LatentWindow};
use super::train::{losses, mask_tensor, new_dit, sample_mask, scale_latents, DitTrainConfig, DitTrainer};
use super::*;
use crate::network::data::{generate_sequence, prepare_window, Rng, Surface};
use crate::network::train::new_model;
use crate::network::{Config, RigMoVae};
use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};

fn vae() -> RigMoVae {
    new_model(&Config::tiny(), 3, &Device::Cpu).unwrap().0
}

/// The tiny VAE with random output heads: zero-initialised ones would make every motion
/// the identity.
fn moving_vae() -> RigMoVae {
    let dev = Device::Cpu;
    let (vae, varmap) = new_model(&Config::tiny(), 3, &dev).unwrap();
    for (name, var) in varmap.data().lock().unwrap().iter() {
        if name.contains("fc2") || name.contains("head2") {
            var.set(&Tensor::randn(0f32, 0.3, var.shape(), &dev).unwrap()).unwrap();
        }
    }
    vae
}

fn windows(vae: &RigMoVae, count: usize, seed: u64) -> Vec<LatentWindow> {
    let cfg = &vae.cfg;
    let mut rng = Rng::new(seed);
    let w: Vec<_> = (0..count)
        .map(|_| {
            prepare_window(
                &generate_sequence(&mut rng, cfg.points, cfg.frames),
                cfg.points,
                Surface::Points,
                cfg,
            )
            .0
        })
        .collect();
    encode_windows(vae, &w, 4, &Device::Cpu).unwrap()
}

/// The tiny DiT config with latent scales measured on `data`, as train-dit does.
fn scaled_tiny(data: &[LatentWindow]) -> DitConfig {
    let (ls, rs) = latent_scales(data).unwrap();
    DitConfig {
        latent_scale_local: ls,
        latent_scale_root: rs,
        ..DitConfig::tiny()
    }
}

#[test]
fn every_block_has_the_documented_shapes() {
    let dev = Device::Cpu;
    let vae = vae();
    let data = windows(&vae, 2, 1);
    let (cfg_v, k, l) = (&vae.cfg, vae.cfg.bones, vae.cfg.frames - 1);
    let refs: Vec<&LatentWindow> = data.iter().collect();
    let (cond, lat, frames) = stack(&refs).unwrap();
    assert_eq!(cond.tokens.dims(), &[2, k, cfg_v.hidden]);
    assert_eq!(cond.weights.dims(), &[2, cfg_v.points, k]);
    assert_eq!(lat.local.dims(), &[2, k, l, cfg_v.z_local]);
    assert_eq!(lat.root.dims(), &[2, l, cfg_v.z_root]);
    assert_eq!(frames.dims(), &[2, l, cfg_v.points, 3]);
    assert_eq!(weight_moments(&cond.weights, &cond.rest).unwrap().dims(), &[2, k, 4]);

    for variant in [Variant::Full, Variant::LatentRig, Variant::NoFrameCondition] {
        let cfg = DitConfig {
            variant,
            ..DitConfig::tiny()
        };
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
        let enc = condition::ConditionEncoder::new(&cfg, cfg_v.hidden, vb.pp("c")).unwrap();
        let (a, g) = enc.forward(&cond, variant).unwrap();
        assert_eq!(a.dims(), &[2, k, cfg.hidden]);
        assert_eq!(g.dims(), &[2, cfg.hidden]);
        let block = IstaBlock::new(&cfg, vb.pp("b")).unwrap();
        let x = Tensor::randn(0f32, 1.0, (2, k + 1, l, cfg.hidden), &dev).unwrap();
        let time = Tensor::zeros((2, cfg.hidden), DType::F32, &dev).unwrap();
        let condition = Tensor::cat(&[a, g.unsqueeze(1).unwrap()], 1).unwrap();
        let keys = Tensor::zeros((2 * (k + 1), l + 1, cfg.hidden), DType::F32, &dev).unwrap();
        let bias = Tensor::zeros((2 * (k + 1), 1, 1, l + 1), DType::F32, &dev).unwrap();
        let ctx = BlockContext {
            time: &time,
            condition: &condition,
            frames: variant.uses_frames().then_some((&keys, &bias)),
        };
        assert_eq!(block.forward(&x, &ctx).unwrap().dims(), x.dims());
        let (dit, _) = new_dit(&cfg, &vae, 0, &dev).unwrap();
        let mask = mask_tensor(&[vec![true; l], vec![false; l]], &dev).unwrap();
        let v = dit.forward(&lat, &[3, 900], &cond, &lat, &mask).unwrap();
        assert_eq!(v.local.dims(), lat.local.dims());
        assert_eq!(v.root.dims(), lat.root.dims());
    }
}

#[test]
fn masks_always_leave_a_frame_to_generate() {
    let mut rng = Rng::new(4);
    let mut kinds = std::collections::BTreeSet::new();
    for _ in 0..2000 {
        let m = sample_mask(&mut rng, 9);
        assert_eq!(m.len(), 9);
        assert!(m.iter().any(|o| !o));
        kinds.insert((m[0], m[8], m.iter().filter(|o| **o).count()));
    }
    // Prediction, continuation and in-betweening all occur.
    assert!(kinds.contains(&(false, false, 0)));
    assert!(kinds.iter().any(|&(first, last, _)| first && !last));
    assert!(kinds.iter().any(|&(_, last, _)| last));
}

#[test]
fn observed_frames_are_kept_and_sampling_is_seeded() {
    let dev = Device::Cpu;
    let vae = vae();
    let data = windows(&vae, 1, 2);
    let (cond, lat, _) = stack(&[&data[0]]).unwrap();
    let cfg = scaled_tiny(&data);
    let (dit, _) = new_dit(&cfg, &vae, 1, &dev).unwrap();
    let schedule = NoiseSchedule::scaled_linear(cfg.timesteps, cfg.beta_start, cfg.beta_end);
    let l = lat.root.dim(1).unwrap();
    let mut m = vec![false; l];
    m[0] = true;
    let mask = mask_tensor(&[m], &dev).unwrap();
    let x0 = scale_latents(&lat, &cfg).unwrap();
    let a = sample::sample(&dit, &schedule, &cond, &x0, &mask, 5, &mut Rng::new(7)).unwrap();
    let b = sample::sample(&dit, &schedule, &cond, &x0, &mask, 5, &mut Rng::new(7)).unwrap();
    let c = sample::sample(&dit, &schedule, &cond, &x0, &mask, 5, &mut Rng::new(8)).unwrap();
    let diff = |x: &Tensor, y: &Tensor| (x - y).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
    assert_eq!(diff(&a.local, &b.local), 0.0);
    assert!(diff(&a.local, &c.local) > 0.0);
    let kept = diff(&a.local.narrow(2, 0, 1).unwrap(), &x0.local.narrow(2, 0, 1).unwrap());
    assert_eq!(kept, 0.0);
}

#[test]
fn every_dit_variable_gets_a_gradient() {
    let dev = Device::Cpu;
    let vae = vae();
    let data = windows(&vae, 2, 5);
    let refs: Vec<&LatentWindow> = data.iter().collect();
    let (cond, lat, frames) = stack(&refs).unwrap();
    let cfg = DitConfig::tiny();
    let (dit, varmap) = new_dit(&cfg, &vae, 2, &dev).unwrap();
    let schedule = NoiseSchedule::scaled_linear(cfg.timesteps, cfg.beta_start, cfg.beta_end);
    let l = lat.root.dim(1).unwrap();
    // One sample with an observed frame, so the frame pathway is used.
    let mut m = vec![false; l];
    m[0] = true;
    let mask = mask_tensor(&[m, vec![false; l]], &dev).unwrap();
    let mut rng = Rng::new(3);
    let noise = MotionLatents {
        local: rng.normal_like(&lat.local).unwrap(),
        root: rng.normal_like(&lat.root).unwrap(),
    };
    // Zero-initialised output heads block every other gradient at the start; nudge them.
    let data_lock = varmap.data().lock().unwrap();
    for (name, var) in data_lock.iter() {
        if name.contains("_out.") {
            var.set(&Tensor::randn(0f32, 0.1, var.shape(), &dev).unwrap()).unwrap();
        }
    }
    drop(data_lock);
    let out = losses(
        &dit,
        &vae,
        &schedule,
        &cond,
        &lat,
        &frames,
        &noise,
        &[500, 200],
        &mask,
        [0.5, 1.0, 0.2, 0.1],
    )
    .unwrap();
    assert!(out.parts.iter().all(|p| p.is_finite()));
    let grads = out.total.backward().unwrap();
    for (name, var) in varmap.data().lock().unwrap().iter() {
        // A key bias shifts every score of a query equally; softmax ignores it, so its
        // gradient is zero by construction.
        if name.ends_with(".k.bias") {
            continue;
        }
        let g = grads.get(var.as_tensor()).unwrap_or_else(|| panic!("{name}: no gradient"));
        let norm = g.sqr().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap();
        assert!(norm > 0.0, "{name}: zero gradient");
    }
}

#[test]
fn short_training_run_lowers_the_loss() {
    let dev = Device::Cpu;
    let vae = vae();
    let data = windows(&vae, 8, 6);
    let cfg = scaled_tiny(&data);
    let tcfg = DitTrainConfig {
        steps: 60,
        batch: 8,
        lr: 3e-3,
        warmup: 5,
        ..DitTrainConfig::default()
    };
    let mut tr = DitTrainer::new(&cfg, tcfg, &vae, &dev).unwrap();
    let refs: Vec<&LatentWindow> = data.iter().collect();
    let mut first = 0.0;
    let mut last = 0.0;
    for step in 0..60 {
        let log = tr.step(&vae, &refs).unwrap();
        assert!(log.loss.is_finite());
        if step < 10 {
            first += log.loss / 10.0;
        }
        if step >= 50 {
            last += log.loss / 10.0;
        }
    }
    assert!(last < 0.8 * first, "loss {first} -> {last}");
}

#[test]
fn world_tracks_reproduce_the_vae_reconstruction_in_world_units() {
    use crate::network::data::batch;
    let dev = Device::Cpu;
    let vae = moving_vae();
    let cfg = &vae.cfg;
    let mut rng = Rng::new(21);
    let seq = generate_sequence(&mut rng, cfg.points, cfg.frames);
    // World units far from the unit cube.
    let world: Vec<[f32; 3]> = seq
        .iter()
        .map(|p| [p[0] * 40.0 + 7.0, p[1] * 40.0 - 3.0, p[2] * 40.0 + 100.0])
        .collect();
    let n = cfg.points;
    let all: Vec<usize> = (0..cfg.frames).collect();
    let prepared = generate::prepare(&vae, &world, n, Surface::Points, &all).unwrap();
    let (root, tracks) = generate::world_tracks(&vae, &prepared, &prepared.latents).unwrap();
    let k = prepared.bones.len();
    assert_eq!((root.len(), tracks.len()), (cfg.frames, cfg.frames * k));
    // The VAE's own reconstruction of the same window, in its normalised coordinates.
    let (w, norm, _) = prepare_window(&world, n, Surface::Points, cfg);
    let out = vae
        .forward(&batch(std::slice::from_ref(&w), cfg.neighbors, &dev).unwrap(), None, true)
        .unwrap();
    let recon: Vec<f32> = out.recon.flatten_all().unwrap().to_vec1().unwrap(); // [L, N, 3]
    let weights: Vec<f32> = prepared.cond.weights.flatten_all().unwrap().to_vec1().unwrap(); // [N, K]
    let rest: Vec<f32> = prepared.cond.rest.flatten_all().unwrap().to_vec1().unwrap(); // [N, 3]
    let c = glam::DVec3::from(norm.centre);
    let mut worst: f64 = 0.0;
    for f in 1..cfg.frames {
        for i in 0..n {
            let p = glam::DVec3::new(rest[3 * i] as f64, rest[3 * i + 1] as f64, rest[3 * i + 2] as f64) / norm.scale + c;
            let mut x = glam::DVec3::ZERO;
            for b in 0..k {
                x += weights[i * k + b] as f64 * tracks[f * k + b].apply(p);
            }
            let r = ((f - 1) * n + i) * 3;
            let want = glam::DVec3::new(recon[r] as f64, recon[r + 1] as f64, recon[r + 2] as f64) / norm.scale + c;
            worst = worst.max((x - want).length());
        }
    }
    assert!(worst < 1e-3, "largest difference {worst} (the figure is about 80 units across)");
    // And the motion is not the identity, so the comparison means something.
    let moved = tracks[k..].iter().map(|m| (m.apply(c) - c).length()).fold(0.0, f64::max);
    assert!(moved > 0.5, "{moved}");
}

#[test]
fn windows_overlap_by_the_context_and_cover_every_frame() {
    assert_eq!(generate::window_starts(10, 10, 4), vec![0]);
    // One window needs no context.
    assert_eq!(generate::window_starts(10, 10, 0), vec![0]);
    assert_eq!(generate::window_starts(7, 10, 12), vec![0]);
    assert_eq!(generate::window_starts(11, 10, 4), vec![0, 6]);
    assert_eq!(generate::window_starts(30, 10, 4), vec![0, 6, 12, 18, 24]);
    for frames in 2..40 {
        for context in 1..6 {
            let starts = generate::window_starts(frames, 6, context);
            assert_eq!(starts[0], 0);
            assert!(starts.last().unwrap() + 6 >= frames, "{frames} {context}: {starts:?}");
            assert!(starts.windows(2).all(|w| w[1] == w[0] + 6 - context), "{starts:?}");
            // No window is there for nothing: the one before the last ends short of the end.
            if starts.len() > 1 {
                assert!(starts[starts.len() - 2] + 6 < frames, "{frames} {context}: {starts:?}");
            }
        }
    }
}

#[test]
fn refitting_recovers_motions_the_weights_can_make() {
    use crate::math::Rigid;
    use crate::skinning::{skin_points_lbs, Influences};
    use glam::{DQuat, DVec3};
    // A bar of 40 points along x, blended between two bones in its middle third.
    let rest: Vec<DVec3> = (0..40)
        .map(|i| DVec3::new(i as f64 * 0.1, (i % 3) as f64 * 0.05, (i % 2) as f64 * 0.05))
        .collect();
    let influences: Vec<Influences> = (0..40)
        .map(|i| {
            let u = ((i as f64 - 13.0) / 13.0).clamp(0.0, 1.0);
            Influences {
                bones: [0, 1, 0, 0],
                weights: [1.0 - u, u, 0.0, 0.0],
            }
        })
        .collect();
    let mut truth = Vec::new();
    let mut targets = Vec::new();
    for t in 0..3 {
        let a = 0.3 * (t + 1) as f64;
        let frame = [
            Rigid::from_quat_trans(DQuat::from_rotation_z(0.2 * a), DVec3::new(0.1 * a, 0.0, 0.0)),
            Rigid::from_quat_trans(DQuat::from_rotation_y(-a), DVec3::new(0.0, 0.5 * a, 0.2)),
        ];
        targets.extend(
            skin_points_lbs(&rest, &influences, &frame)
                .iter()
                .map(|p| [p.x as f32, p.y as f32, p.z as f32]),
        );
        truth.extend(frame);
    }
    let (fitted, error) = generate::refit_tracks(&rest, &influences, &targets, &[Rigid::IDENTITY; 2]).unwrap();
    assert_eq!(fitted.len(), 6);
    // The start is the hard-label fit, off where the bar blends; the steps close the gap.
    assert!(error < 1e-8, "{error}");
    for (f, t) in fitted.iter().zip(&truth) {
        let p = DVec3::new(1.0, 2.0, 3.0);
        assert!((f.apply(p) - t.apply(p)).length() < 1e-3, "{f:?} {t:?}");
    }
}

#[test]
fn a_long_generation_keeps_its_first_window_and_one_rig() {
    let dev = Device::Cpu;
    let vae = moving_vae();
    let cfg = &vae.cfg;
    let (dit, _) = new_dit(&DitConfig::tiny(), &vae, 4, &dev).unwrap();
    let mut rng = Rng::new(5);
    let n = cfg.points;
    let input = generate_sequence(&mut rng, n, cfg.frames);
    let opts = |frames| generate::GenerateOptions {
        frames,
        context: 2,
        steps: 3,
        seed: 9,
    };
    let one = generate::generate_animation(&vae, &dit, &input, n, Surface::Points, &[0], opts(cfg.frames), &mut |_, _| {}).unwrap();
    let long_frames = 3 * cfg.frames + 1;
    let mut heard = Vec::new();
    let long = generate::generate_animation(&vae, &dit, &input, n, Surface::Points, &[0], opts(long_frames), &mut |done, of| {
        heard.push((done, of))
    })
    .unwrap();
    assert_eq!(one.starts, vec![0]);
    assert!(one.refit_errors.is_empty());
    let windows = generate::window_starts(long_frames, cfg.frames, 2);
    assert_eq!(long.starts, windows);
    let count = windows.len();
    assert_eq!(heard, (1..=count).map(|done| (done, count)).collect::<Vec<_>>());
    assert_eq!(long.refit_errors.len(), windows.len() - 1);
    assert!(long.refit_errors.iter().all(|e| e.is_finite()), "{:?}", long.refit_errors);
    let (a, b) = (&one.rig, &long.rig);
    assert_eq!(b.frame_count(), long_frames);
    assert_eq!(b.influences, a.influences);
    let k = a.bone_count();
    assert_eq!(b.bone_count(), k);
    // The first window is the one-window generation, to the bit.
    for t in 0..cfg.frames {
        assert_eq!(b.bone_transforms(t), a.bone_transforms(t), "frame {t}");
    }
    // Later frames move, and every bone motion stays rigid.
    let rest: Vec<glam::DVec3> = input[..n]
        .iter()
        .map(|p| glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))
        .collect();
    let last = b.deform(&rest, long_frames - 1);
    assert!(last.iter().all(|p| p.is_finite()));
    let moved = last.iter().zip(&rest).map(|(p, q)| (*p - *q).length()).fold(0.0, f64::max);
    assert!(moved > 1e-3, "{moved}");
    for t in cfg.frames..long_frames {
        for m in b.bone_transforms(t) {
            assert!(
                (m.rot.transpose() * m.rot).abs_diff_eq(glam::DMat3::IDENTITY, 1e-9),
                "frame {t}: {:?}",
                m.rot
            );
        }
    }
}
