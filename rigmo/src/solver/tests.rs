use super::*;
use glam::{DQuat, DVec3};

use super::synthetic::bending_cylinder;

fn quiet(_: Progress) {}

/// E_RMS of `rig`'s own deformation against the sequence.
fn rig_e_rms(seq: &Sequence, rig: &Rig) -> f64 {
    let mut acc = crate::metrics::ErrorAccumulator::new(seq.rest);
    for t in 0..seq.frame_count {
        let truth: Vec<DVec3> = (0..seq.vertices).map(|i| seq.pos(t, i)).collect();
        acc.add_frame(&truth, &rig.deform(seq.rest, t));
    }
    acc.e_rms()
}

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
        // The rig's own deformation (from its bind pose) must match the solver's error
        // bookkeeping, and the bind-pose and scale rounds can only have lowered the
        // alternation's.
        let e_rig = rig_e_rms(&seq, &rig);
        let alternation = report.e_rms_history.iter().cloned().fold(f64::INFINITY, f64::min);
        assert!(
            (e_rig - report.scale_e_rms).abs() < 1e-6 * (1.0 + e_rig),
            "{e_rig} vs {}",
            report.scale_e_rms
        );
        assert!(report.rest_e_rms <= alternation, "{} after {alternation}", report.rest_e_rms);
        assert!(
            report.scale_e_rms <= report.rest_e_rms,
            "{} after {}",
            report.scale_e_rms,
            report.rest_e_rms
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

#[test]
fn a_poor_partition_is_refined_by_the_motion() {
    let (rest, frames) = bending_cylinder(3, 30);
    let seq = Sequence::new(&rest, &frames).unwrap();
    let cfg = SolverConfig {
        bones: 3,
        iterations: Iterations::Fixed(0),
        ..Default::default()
    };
    // Three parts cut across the cylinder's length at the wrong places (a third of the
    // way into the wrong segment), the way a network might misplace joints.
    let cut = |p: &DVec3| {
        if p.x < 0.6 {
            0
        } else if p.x < 2.4 {
            1
        } else {
            2
        }
    };
    let labels: Vec<u32> = rest.iter().map(cut).collect();
    let as_given = {
        let influences: Vec<Influences> = labels.iter().map(|&l| Influences::one_hot(l)).collect();
        solve_from_influences(&seq, &cfg, influences, 3, &mut quiet).unwrap().1
    };
    let (_, refined) = solve_from_labels(&seq, &cfg, labels.clone(), 3, &mut quiet).unwrap();
    let (e_given, e_refined) = (as_given.e_rms_history[0], refined.e_rms_history[0]);
    assert!(e_refined < 0.5 * e_given, "refined {e_refined} vs as given {e_given}");
    // A partition into fewer parts than requested is split up to the bone count.
    let halves: Vec<u32> = rest.iter().map(|p| (p.x > 1.5) as u32).collect();
    let (_, split) = solve_from_labels(
        &seq,
        &SolverConfig {
            bones: 3,
            iterations: Iterations::Fixed(0),
            ..Default::default()
        },
        halves,
        2,
        &mut quiet,
    )
    .unwrap();
    assert_eq!(split.bones_used, 3);
    // A finer partition than requested is merged down to the bone count.
    let sixths: Vec<u32> = rest.iter().map(|p| ((p.x * 2.0) as u32).min(5)).collect();
    let (_, merged) = solve_from_labels(&seq, &cfg, sixths, 6, &mut quiet).unwrap();
    assert!(merged.bones_used <= 3, "{} bones", merged.bones_used);
    assert!(merged.e_rms_history[0] < 0.5 * e_given, "{:?}", merged.e_rms_history);
    // Labels that do not fit the sequence are refused, not a panic.
    assert!(solve_from_labels(&seq, &cfg, vec![0; 3], 3, &mut quiet).is_err());
    assert!(solve_from_labels(&seq, &cfg, vec![5; rest.len()], 3, &mut quiet).is_err());
}

#[test]
fn a_proposal_competes_with_the_clustering_starts() {
    let (rest, frames) = bending_cylinder(3, 30);
    let seq = Sequence::new(&rest, &frames).unwrap();
    let cfg = SolverConfig {
        bones: 3,
        ..Default::default()
    };
    let final_error = |r: &SolveReport| r.e_rms_history.iter().cloned().fold(f64::INFINITY, f64::min);
    let (_, plain) = solve(&seq, &cfg, &mut quiet).unwrap();
    // A useless proposal (scattered labels) is outrun by clustering.
    let scattered: Vec<u32> = (0..rest.len() as u32).map(|i| i % 3).collect();
    let mut bad = || Ok((scattered.clone(), 3));
    let (_, with_bad) = solve_with_proposal(&seq, &cfg, Some(&mut bad), &mut quiet).unwrap();
    assert!(
        final_error(&with_bad) <= final_error(&plain) * (1.0 + 1e-9),
        "{} vs {}",
        final_error(&with_bad),
        final_error(&plain)
    );
    // The true segments are at least as good a start as clustering's.
    let segments: Vec<u32> = rest.iter().map(|p| (p.x.floor() as u32).min(2)).collect();
    let mut good = || Ok((segments.clone(), 3));
    let (_, with_good) = solve_with_proposal(&seq, &cfg, Some(&mut good), &mut quiet).unwrap();
    assert!(final_error(&with_good) <= final_error(&plain) * (1.0 + 1e-9));
    // Without a proposal it is `solve`.
    let (_, none) = solve_with_proposal(&seq, &cfg, None, &mut quiet).unwrap();
    assert_eq!(none.e_rms_history, plain.e_rms_history);
    // A proposal that does not fit is refused; a failing one passes its error on.
    let mut short = || Ok((vec![0; 2], 3));
    assert!(solve_with_proposal(&seq, &cfg, Some(&mut short), &mut quiet).is_err());
    let mut failing = || {
        Err(RigError::InvalidOption {
            name: "model",
            reason: "broken".into(),
        })
    };
    assert!(solve_with_proposal(&seq, &cfg, Some(&mut failing), &mut quiet).is_err());
}

#[test]
fn no_proposal_is_made_when_clustering_is_exact() {
    // One rigid motion: clustering's first start is exact, so the proposal is never asked for.
    let (rest, _) = bending_cylinder(2, 1);
    let mut frames = Vec::new();
    for t in 0..6 {
        let m = Rigid::from_quat_trans(DQuat::from_rotation_y(0.2 * t as f64), DVec3::new(t as f64, 0.0, 0.0));
        for p in &rest {
            let v = m.apply(*p);
            frames.push([v.x as f32, v.y as f32, v.z as f32]);
        }
    }
    let seq = Sequence::new(&rest, &frames).unwrap();
    let mut asked = 0;
    let mut propose = || {
        asked += 1;
        Ok((vec![0; rest.len()], 1))
    };
    let (_, report) = solve_with_proposal(&seq, &SolverConfig::default(), Some(&mut propose), &mut quiet).unwrap();
    assert!(report.e_rms_history.last().unwrap() < &1e-3);
    assert_eq!(asked, 0);
}

#[test]
fn quantize_rig_refits_the_transforms_to_the_rounded_weights() {
    let (rest, frames) = bending_cylinder(3, 30);
    let seq = Sequence::new(&rest, &frames).unwrap();
    let cfg = SolverConfig {
        bones: 4,
        iterations: Iterations::Fixed(5),
        ..Default::default()
    };
    let (rig, _) = solve(&seq, &cfg, &mut quiet).unwrap();
    let error = |r: &Rig| rig_e_rms(&seq, r);
    for scale in [255u32, 65535] {
        let rounded: Vec<Influences> = rig
            .influences
            .iter()
            .map(|inf| crate::skinning::quantize_influences(inf, scale))
            .collect();
        let naive = Rig {
            influences: rounded.clone(),
            ..rig.clone()
        };
        let refitted = quantize_rig(&seq, rig.clone(), scale, 2);
        assert_eq!(refitted.influences, rounded, "scale {scale}: weights are the rounded ones");
        let (e_naive, e_refit) = (error(&naive), error(&refitted));
        println!(
            "scale {scale}: rounded only {e_naive:.6}, refitted {e_refit:.6}, unrounded {:.6}",
            error(&rig)
        );
        assert!(e_refit <= e_naive + 1e-12, "scale {scale}: refit {e_refit} > rounded {e_naive}");
        if scale == 255 {
            // 1/255 steps move the blends enough that the refit must win something back.
            assert!(e_refit < 0.95 * e_naive, "8-bit: refit {e_refit} vs rounded {e_naive}");
        }
    }
}

#[test]
fn quantize_rig_drops_bones_whose_weights_all_round_to_zero() {
    let (rest, frames) = bending_cylinder(3, 30);
    let seq = Sequence::new(&rest, &frames).unwrap();
    let cfg = SolverConfig {
        bones: 3,
        iterations: Iterations::Fixed(5),
        ..Default::default()
    };
    let (rig, _) = solve(&seq, &cfg, &mut quiet).unwrap();
    let k = rig.bone_count();
    let base = rig_e_rms(&seq, &quantize_rig(&seq, rig.clone(), 65535, 2));
    // A fourth bone with a wild motion and a weight of 1e-7 on every vertex.
    let faint = k as u32;
    let mut bones = rig.bones.clone();
    bones.push(bones[0]);
    let mut world: Vec<Rigid> = Vec::new();
    for t in 0..seq.frame_count {
        world.extend(rig.bone_transforms(t));
        world.push(Rigid::translation(DVec3::splat(1e4 * (t as f64 + 1.0))));
    }
    let mut influences = rig.influences.clone();
    for inf in influences.iter_mut() {
        let slot = inf.count();
        if slot < MAX_INFLUENCES {
            inf.bones[slot] = faint;
            inf.weights[slot] = 1e-7;
        }
    }
    let with_faint = Rig {
        rest: rig.rest.clone(),
        ..Rig::from_world_tracks(bones, influences, rig.root.clone(), &world)
    };
    let quantized = quantize_rig(&seq, with_faint, 65535, 2);
    assert_eq!(quantized.bone_count(), k, "the faint bone is gone");
    assert_eq!(quantized.used_bones(), k);
    assert!(quantized.influences.iter().all(|inf| inf.iter().all(|(b, _)| (b as usize) < k)));
    let e = rig_e_rms(&seq, &quantized);
    assert!(
        (e - base).abs() <= 1e-6 * (1.0 + base),
        "error {e} against {base} without the faint bone"
    );
}

#[test]
fn weights_over_more_bones_than_requested_keep_the_heaviest() {
    let (rest, frames) = bending_cylinder(3, 30);
    let seq = Sequence::new(&rest, &frames).unwrap();
    // Eight bones along the length; the two end bones are light (they hold 10% of their
    // slice, the neighbour 90%), so three of the six heavy ones are kept.
    let slice = |x: f64| ((x / 3.0 * 8.0) as u32).min(7);
    let influences: Vec<Influences> = rest
        .iter()
        .map(|p| {
            let b = slice(p.x);
            let mut inf = Influences::one_hot(b);
            if b == 0 || b == 7 {
                inf.bones = [if b == 0 { 1 } else { 6 }, b, 0, 0];
                inf.weights = [0.9, 0.1, 0.0, 0.0];
            }
            inf
        })
        .collect();
    let cfg = SolverConfig {
        bones: 3,
        iterations: Iterations::Fixed(10),
        ..Default::default()
    };
    let (rig, report) = solve_from_influences(&seq, &cfg, influences.clone(), 8, &mut quiet).unwrap();
    assert!(rig.bone_count() <= 3 && report.bones_used <= 3, "{} bones", rig.bone_count());
    assert!(rig
        .influences
        .iter()
        .all(|inf| inf.iter().all(|(b, _)| (b as usize) < rig.bone_count())));
    let kept = keep_heaviest_bones(&rest, &influences, 8, 3);
    assert!(kept.iter().all(|inf| inf.count() >= 1 && inf.iter().all(|(b, _)| b < 3)));
    assert!(kept.iter().all(|inf| (inf.weights.iter().sum::<f64>() - 1.0).abs() < 1e-12));
    // Vertices whose bones were all dropped went to the nearest kept bone; ten iterations
    // from there fit the three-segment bend.
    let e = report.e_rms_history.last().copied().unwrap();
    assert!(e < 5.0, "E_RMS {e}");
}

#[test]
fn successive_halving_keeps_the_better_start_whatever_its_place() {
    let (rest, frames) = bending_cylinder(3, 30);
    let seq = Sequence::new(&rest, &frames).unwrap();
    let cfg = SolverConfig {
        bones: 3,
        ..Default::default()
    };
    let diag = seq.diagonal();
    let segments: Vec<u32> = rest.iter().map(|p| (p.x as u32).min(2)).collect();
    let one_part = vec![0u32; rest.len()];
    let piloted = |labels: &[u32]| {
        let mut s = State::from_labels(&seq, labels, diag);
        alternate(&seq, &cfg, &mut s, 1, false, diag, &mut quiet);
        s
    };
    for good_first in [true, false] {
        let starts = if good_first {
            vec![piloted(&segments), piloted(&one_part), piloted(&one_part)]
        } else {
            vec![piloted(&one_part), piloted(&one_part), piloted(&segments)]
        };
        let best_err = starts.iter().map(|s| s.err).fold(f64::INFINITY, f64::min);
        let (picked, set_aside) = successive_halving(&seq, &cfg, starts, diag, &mut quiet);
        // The last round's loser goes first: it ran longer than the first round's.
        assert_eq!(set_aside.len(), 2);
        assert!(set_aside[0].iterations_done > set_aside[1].iterations_done);
        assert!(picked.err <= best_err, "picked {} vs best start {best_err}", picked.err);
        let truth = State::from_labels(&seq, &segments, diag);
        assert!(
            picked.err < 0.5 * truth.err.max(1e-12) || picked.err < 1e-9,
            "picked {} from the segments' {}",
            picked.err,
            truth.err
        );
    }
    // A single start is returned as it is.
    let alone = piloted(&segments);
    let (err, iterations) = (alone.err, alone.iterations_done);
    let (picked, set_aside) = successive_halving(&seq, &cfg, vec![alone], diag, &mut quiet);
    assert_eq!((picked.err, picked.iterations_done), (err, iterations));
    assert!(set_aside.is_empty());
}

#[test]
fn a_solve_that_ends_early_hands_the_rest_of_its_bound_to_a_set_aside_start() {
    let (rest, frames) = bending_cylinder(3, 30);
    let seq = Sequence::new(&rest, &frames).unwrap();
    // The plain descent's own stalls are what this is about; extrapolation postpones them.
    let cfg = SolverConfig {
        bones: 3,
        iterations: Iterations::Fixed(60),
        extrapolation: 0.0,
        ..Default::default()
    };
    let diag = seq.diagonal();
    let segments: Vec<u32> = rest.iter().map(|p| (p.x as u32).min(2)).collect();
    let run = |labels: &[u32], iterations: usize, swaps: bool| {
        let mut s = State::from_labels(&seq, labels, diag);
        alternate(&seq, &cfg, &mut s, iterations, swaps, diag, &mut quiet);
        s
    };
    // One bone cannot swap, so its solve stops at its first stall, far short of 60.
    let stuck = run(&vec![0u32; rest.len()], 60, true);
    assert!(stuck.iterations_done < 20, "{} iterations", stuck.iterations_done);
    let set_aside = run(&segments, 1, false);
    let mut shown = Vec::new();
    let picked = continue_set_aside(&seq, &cfg, stuck, vec![set_aside], diag, &mut |p| {
        if let Progress::Iteration { iteration, .. } = p {
            shown.push(iteration);
        }
    });
    let stuck = run(&vec![0u32; rest.len()], 60, true);
    assert!(picked.err < 0.1 * stuck.err, "{} vs the stuck solve's {}", picked.err, stuck.err);
    assert_eq!((picked.k, picked.set_aside.0), (3, 1));
    // The progress bar goes on from where the first solve stopped.
    assert_eq!(shown.first().copied(), Some(stuck.iterations_done + 1));
    assert!(shown.windows(2).all(|w| w[1] == w[0] + 1));

    // An exact rig, or too little of the bound left, runs nothing more.
    let still: Vec<[f32; 3]> = (0..2).flat_map(|_| rest.iter().map(|p| p.as_vec3().to_array())).collect();
    let still = Sequence::new(&rest, &still).unwrap();
    let exact = State::from_labels(&still, &vec![0u32; rest.len()], diag);
    assert!(crate::metrics::e_rms_from_sum(exact.err, still.vertices, still.frame_count, diag) <= EXACT_E_RMS);
    let mut events = 0;
    let picked = continue_set_aside(
        &still,
        &cfg,
        exact,
        vec![State::from_labels(&still, &segments, diag)],
        diag,
        &mut |_| events += 1,
    );
    assert_eq!((picked.k, events), (1, 0));
    let short = SolverConfig {
        iterations: Iterations::Fixed(6),
        ..cfg.clone()
    };
    let stuck = run(&vec![0u32; rest.len()], 60, true);
    let picked = continue_set_aside(&seq, &short, stuck, vec![run(&segments, 2, false)], diag, &mut |_| events += 1);
    assert_eq!((picked.k, events), (1, 0), "2 iterations done need 8 more left");
}

/// A three-segment bending cylinder labelled with bones 0 and 1 alternating on its first
/// segment and bone 2 on the other two: a bone layout a swap can fix.
fn two_bones_on_the_first_of_three_segments() -> (Vec<DVec3>, Vec<[f32; 3]>, Vec<u32>) {
    let (rest, frames) = bending_cylinder(3, 30);
    let labels = rest
        .iter()
        .enumerate()
        .map(|(i, p)| if p.x < 1.0 { (i % 2) as u32 } else { 2 })
        .collect();
    (rest, frames, labels)
}

#[test]
fn a_stalled_solve_moves_its_least_useful_bone_to_the_worst_fit() {
    // Bones 0 and 1 share the first segment (each alone explains it, so either is free to
    // go); bone 2 has to explain the other two segments.
    let (rest, frames, labels) = two_bones_on_the_first_of_three_segments();
    let seq = Sequence::new(&rest, &frames).unwrap();
    let k = 3;
    let mut influences: Vec<Influences> = labels.iter().map(|&l| Influences::one_hot(l)).collect();
    let mut world = transforms::fit_hard(&seq, &labels, k);
    let before = transforms::total_error(&seq, &influences, &world, k);
    let vertex_err = transforms::vertex_errors(&seq, &influences, &world, k);
    assert!(
        (vertex_err.iter().sum::<f64>() - before).abs() < 1e-9 * before,
        "per-vertex errors add up to the total"
    );
    assert!(swap_weakest_bone(
        &seq,
        &mut influences,
        &mut world,
        k,
        &vertex_err,
        seq.diagonal(),
        0
    ));
    // The re-seeded region is the neighbourhood holding the most error, which may reach
    // back over the first joint; what matters is that one first-segment bone now serves
    // the rest.
    let moved: Vec<u32> = (0..2u32)
        .filter(|&b| rest.iter().zip(&influences).any(|(p, inf)| p.x > 1.0 && inf.bones[0] == b))
        .collect();
    assert_eq!(moved.len(), 1, "exactly one of the two first-segment bones moved");
    let after = transforms::update(&seq, &influences, &mut world, k);
    assert!(after < 0.7 * before, "error {before} -> {after}");
}

#[test]
fn solves_that_stall_early_are_no_worse_with_swaps() {
    // Three bones for a four-segment cylinder stall in a local minimum where no bone is
    // worth moving: the swaps do not pay, so the solve goes back to the best rig and the
    // plain stall, and ends no worse; the report counts them as re-seeded bones.
    let (rest, frames) = bending_cylinder(4, 30);
    let seq = Sequence::new(&rest, &frames).unwrap();
    let cfg = SolverConfig {
        bones: 3,
        restarts: 1,
        iterations: Iterations::Fixed(100),
        ..Default::default()
    };
    let iterations = cfg.iterations.limit(seq.vertices, seq.frame_count);
    let samples = sample_frames(seq.frame_count, cfg.sample_frames);
    let labels = init::cluster(&seq, &samples, cfg.bones, cfg.seed, &mut quiet);
    let run = |swaps: bool| {
        let mut state = State::from_labels(&seq, &labels, seq.diagonal());
        alternate(&seq, &cfg, &mut state, iterations, swaps, seq.diagonal(), &mut quiet);
        state
    };
    let (plain, swapped) = (run(false), run(true));
    assert!(swapped.err <= plain.err, "{} > {}", swapped.err, plain.err);
    assert!(plain.iterations_done < iterations, "the plain solve stalls early");
    assert!(swapped.iterations_done > plain.iterations_done, "swaps go on after the stall");
    assert!(swapped.reseeded > plain.reseeded, "swaps are counted");
}

#[test]
fn a_swap_that_does_not_pay_resumes_the_descent_from_the_best_rig() {
    // Two bones share the first segment of a three-segment cylinder, one has to explain the
    // other two. The plain descent moves the layout itself, 1-2% an iteration, so it does
    // not stall at this tolerance; the swapping solve stalls at the early level and swaps.
    // A swap that does not pay must send it back to the best rig, so that the next
    // iteration gives exactly what one iteration from that rig gives.
    let (rest, frames, labels) = two_bones_on_the_first_of_three_segments();
    let seq = Sequence::new(&rest, &frames).unwrap();
    // Without extrapolation, so that one iteration from the best rig is one plain step.
    let cfg = SolverConfig {
        bones: 3,
        tolerance: Tolerance::Fixed(0.002),
        iterations: Iterations::Fixed(100),
        extrapolation: 0.0,
        ..Default::default()
    };
    let limit = cfg.iterations.limit(seq.vertices, seq.frame_count);
    let diag = seq.diagonal();
    let run = |swaps: bool, iterations: usize| {
        let mut state = State::from_labels(&seq, &labels, diag);
        alternate(&seq, &cfg, &mut state, iterations, swaps, diag, &mut quiet);
        state
    };
    let (plain, swapped) = (run(false, limit), run(true, limit));
    assert_eq!(plain.iterations_done, limit, "the plain descent does not stall");
    let rises: Vec<usize> = swapped
        .history
        .windows(2)
        .enumerate()
        .filter(|(_, w)| w[1] > w[0])
        .map(|(at, _)| at)
        .collect();
    assert!(!rises.is_empty(), "a swap raises the error");
    // The same descent up to the first swap, made at a stall of the early level: the
    // last `patience` iterations before it each gained less than 10× the tolerance.
    let first = (0..plain.history.len())
        .find(|&t| swapped.history[t] != plain.history[t])
        .expect("the swapping solve leaves the plain descent");
    assert!(first > cfg.patience);
    for t in first - cfg.patience..first {
        let gain = (plain.history[t - 1] - plain.history[t]) / plain.history[t - 1];
        assert!(
            gain < 10.0 * cfg.tolerance.at(0),
            "iteration {t} gained {gain} before the first swap"
        );
    }
    assert!(swapped.reseeded > 0, "the swap is counted");
    // For each swap, the best rig when it was made (the same solve, stopped there), and the
    // error one plain iteration from it.
    let failed_and_resumed = rises.iter().any(|&at| {
        let mut before = run(true, at);
        let best = before.err;
        alternate(&seq, &cfg, &mut before, 1, false, diag, &mut quiet);
        let resumed = before.history[before.history.len() - 1];
        let after = &swapped.history[at + 1..];
        match after.iter().position(|&e| e == resumed) {
            // Unpaid: nothing between the swap and the resumption beat the rig before it.
            Some(back) => after[..back]
                .iter()
                .all(|&e| crate::metrics::e_rms_from_sum(best, seq.vertices, seq.frame_count, diag) <= e),
            None => false,
        }
    });
    assert!(
        failed_and_resumed,
        "a swap that did not pay resumed from the rig before it: {:?}",
        swapped.history
    );
    assert!(swapped.err < plain.err, "and the solve ends better than the plain descent");
}

#[test]
fn automatic_iterations_shrink_with_the_sequence_within_their_bounds() {
    let auto = Iterations::Auto;
    assert_eq!(auto.limit(100, 10), AUTO_ITERATIONS_MAX, "a tiny sequence gets the most");
    assert_eq!(auto.limit(40_000, 120), AUTO_ITERATIONS_MIN, "a large one the fewest");
    assert_eq!(auto.limit(0, 0), AUTO_ITERATIONS_MAX, "no division by zero");
    let mid = auto.limit(10_000, 80);
    assert_eq!(mid, (AUTO_ITERATION_WORK / 800_000.0) as usize);
    assert!(auto.limit(10_000, 160) < mid, "more frames, fewer iterations");
    assert_eq!(Iterations::Fixed(7).limit(40_000, 120), 7, "a number is a number");
    // After a coarse search the full mesh gets more work, within the same range.
    let full = auto.full_mesh_limit(41_154, 59);
    assert_eq!(
        full,
        (coarse::FULL_MESH_WORK_FACTOR * AUTO_ITERATION_WORK / (41_154.0 * 59.0)) as usize
    );
    assert!(full > auto.limit(41_154, 59));
    assert_eq!(auto.full_mesh_limit(100, 10), AUTO_ITERATIONS_MAX);
    assert_eq!(auto.full_mesh_limit(1_000_000, 1000), AUTO_ITERATIONS_MIN);
    assert_eq!(Iterations::Fixed(7).full_mesh_limit(40_000, 120), 7);
    assert_eq!("auto".parse::<Iterations>(), Ok(Iterations::Auto));
    assert_eq!("12".parse::<Iterations>(), Ok(Iterations::Fixed(12)));
    assert!("-1".parse::<Iterations>().is_err());
    assert_eq!(Iterations::Auto.to_string(), "auto");
}

#[test]
fn the_subsample_is_spread_and_knows_each_vertex_nearest_kept_one() {
    let (rest, frames) = bending_cylinder(4, 5);
    let seq = Sequence::new(&rest, &frames).unwrap();
    let sub = coarse::subsample(&seq, 60);
    assert_eq!(sub.picked.len(), 60);
    let mut distinct = sub.picked.clone();
    distinct.sort_unstable();
    distinct.dedup();
    assert_eq!(distinct.len(), 60, "a vertex was picked twice");
    let sub_seq = sub.sequence();
    assert_eq!((sub_seq.vertices, sub_seq.frame_count), (60, 5));
    for t in 0..5 {
        for (j, &i) in sub.picked.iter().enumerate() {
            assert_eq!(sub.frames[t * 60 + j], frames[t * rest.len() + i as usize]);
        }
    }
    // Each vertex's recorded kept vertex is a nearest one.
    for (i, p) in rest.iter().enumerate() {
        let best = sub.rest.iter().map(|q| p.distance_squared(*q)).fold(f64::INFINITY, f64::min);
        let own = p.distance_squared(sub.rest[sub.nearest[i] as usize]);
        assert!(own <= best * (1.0 + 1e-12), "vertex {i}: {own} against {best}");
    }
    // Spread: the farthest any vertex is from a kept one is well under the segment length
    // (1.0) that a clustered pick along x would leave uncovered.
    let cover = rest
        .iter()
        .zip(&sub.nearest)
        .map(|(p, &j)| p.distance(sub.rest[j as usize]))
        .fold(0.0, f64::max);
    assert!(cover < 0.35, "a vertex is {cover} from every kept one");
    // The same input gives the same subsample.
    assert_eq!(coarse::subsample(&seq, 60).picked, sub.picked);
    // Where vertices share positions (welded seams, degenerate caches), none is kept twice.
    let twice: Vec<DVec3> = rest.iter().chain(rest.iter()).copied().collect();
    let twice_frames: Vec<[f32; 3]> = twice.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect();
    let doubled = Sequence::new(&twice, &twice_frames).unwrap();
    let sub = coarse::subsample(&doubled, rest.len() + 10);
    let mut distinct = sub.picked.clone();
    distinct.sort_unstable();
    distinct.dedup();
    assert_eq!(distinct.len(), rest.len() + 10);
    for (j, &i) in sub.picked.iter().enumerate() {
        assert_eq!(sub.nearest[i as usize], j as u32, "kept vertex {i} is not its own nearest");
    }
}

#[test]
fn a_coarse_search_applies_only_to_meshes_over_twice_its_size() {
    assert_eq!(coarse::subsample_size(6000, 3000, 32), None);
    assert_eq!(coarse::subsample_size(6001, 3000, 32), Some(3000));
    assert_eq!(coarse::subsample_size(1_000_000, 0, 32), None);
    // At least 16 vertices per bone, however small the request.
    assert_eq!(coarse::subsample_size(1_000_000, 1, 32), Some(512));
    assert_eq!(coarse::subsample_size(1_000_000, 3000, 1000), Some(16_000));
    assert_eq!(coarse::subsample_size(20_000, 3000, 1000), None);
    assert_eq!(coarse::subsample_size(usize::MAX, 3000, usize::MAX), None);
}

#[test]
fn a_tiny_coarse_request_still_places_every_bone() {
    let (rest, frames) = bending_cylinder(4, 24);
    let seq = Sequence::new(&rest, &frames).unwrap();
    let cfg = SolverConfig {
        bones: 4,
        coarse_vertices: 2,
        ..Default::default()
    };
    let (_, report) = solve(&seq, &cfg, &mut quiet).unwrap();
    assert_eq!(report.coarse_vertices, 64);
    assert_eq!(report.bones_used, 4);
}

#[test]
fn a_coarse_search_then_the_full_mesh_fits_as_well_as_a_full_search() {
    let (rest, frames) = bending_cylinder(4, 24);
    let seq = Sequence::new(&rest, &frames).unwrap();
    let final_error = |r: &SolveReport| r.e_rms_history.iter().cloned().fold(f64::INFINITY, f64::min);
    let full_cfg = SolverConfig {
        bones: 4,
        coarse_vertices: 0,
        ..Default::default()
    };
    let coarse_cfg = SolverConfig {
        coarse_vertices: 120,
        ..full_cfg.clone()
    };
    let (_, full) = solve(&seq, &full_cfg, &mut quiet).unwrap();
    assert_eq!((full.coarse_vertices, full.coarse_iterations), (0, 0));
    let mut vertices_seen = Vec::new();
    let (rig, report) = solve(&seq, &coarse_cfg, &mut |p| {
        if let Progress::Iteration { vertices, .. } = p {
            vertices_seen.push(vertices);
        }
    })
    .unwrap();
    assert_eq!(report.coarse_vertices, 120);
    assert!(report.coarse_iterations > 0);
    let (n, t) = (seq.vertices, seq.frame_count);
    assert_eq!(report.iteration_limit, coarse_cfg.iterations.full_mesh_limit(n, t));
    assert_eq!(report.tolerance, coarse_cfg.tolerance.at(coarse_cfg.iterations.limit(n, t)));
    // The coarse search reports its iterations on the subsample, the refinement on all.
    assert_eq!(vertices_seen.first(), Some(&120));
    assert_eq!(vertices_seen.last(), Some(&rest.len()));
    // The history and the rig are the full mesh's.
    let e = final_error(&report);
    assert!((rig_e_rms(&seq, &rig) - e).abs() < 1e-6 * (1.0 + e));
    assert!(
        e <= 1.5 * final_error(&full) + 0.05,
        "coarse-to-fine {e} against full {}",
        final_error(&full)
    );
    // Deterministic whatever the thread count, as the full search is.
    let run = |threads| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| solve(&seq, &coarse_cfg, &mut quiet).unwrap().0)
    };
    let (a, b) = (run(1), run(2));
    assert_eq!(a.influences, b.influences);
    assert_eq!(a.local, b.local);
}

#[test]
fn a_coarse_search_takes_the_proposal_on_its_subsample() {
    let (rest, frames) = bending_cylinder(4, 24);
    let seq = Sequence::new(&rest, &frames).unwrap();
    let cfg = SolverConfig {
        bones: 4,
        coarse_vertices: 120,
        ..Default::default()
    };
    let segments: Vec<u32> = rest.iter().map(|p| (p.x.floor() as u32).min(3)).collect();
    let mut asked = 0;
    let mut good = || {
        asked += 1;
        Ok((segments.clone(), 4))
    };
    let (_, report) = solve_with_proposal(&seq, &cfg, Some(&mut good), &mut quiet).unwrap();
    assert_eq!(asked, 1);
    assert_eq!(report.coarse_vertices, 120);
    // Labels for the full mesh are checked against it, not against the subsample.
    let mut short = || Ok((vec![0; 120], 4));
    assert!(solve_with_proposal(&seq, &cfg, Some(&mut short), &mut quiet).is_err());
}

#[test]
fn coarse_tries_refine_the_search_that_ends_lowest() {
    let (rest, frames) = bending_cylinder(6, 12);
    let seq = Sequence::new(&rest, &frames).unwrap();
    let cfg = SolverConfig {
        bones: 3,
        iterations: Iterations::Fixed(60),
        coarse_vertices: 120,
        coarse_tries: 3,
        ..Default::default()
    };
    let mut searches = Vec::new();
    let (rig, report) = solve(&seq, &cfg, &mut |p| {
        if let Progress::CoarseSearch { index, of, vertices } = p {
            searches.push((index, of, vertices));
        }
    })
    .unwrap();
    assert_eq!(searches, vec![(1, 3, 120), (2, 3, 120), (3, 3, 120)]);
    assert_eq!(report.coarse_e_rms.len(), 3);
    let lowest = report.coarse_e_rms.iter().cloned().fold(f64::INFINITY, f64::min);
    assert_eq!(report.coarse_e_rms[report.coarse_picked], lowest);
    assert_eq!(report.coarse_e_rms.iter().position(|&e| e == lowest), Some(report.coarse_picked));
    // The searches have their own seeds, so they do not all end alike.
    assert!(
        report.coarse_e_rms.iter().any(|&e| e != report.coarse_e_rms[0]),
        "{:?}",
        report.coarse_e_rms
    );
    // The first search is the one a single coarse search runs.
    let single = SolverConfig {
        coarse_tries: 1,
        ..cfg.clone()
    };
    let mut events = 0;
    let (one_rig, one) = solve(&seq, &single, &mut |p| {
        events += matches!(p, Progress::CoarseSearch { .. }) as usize
    })
    .unwrap();
    assert_eq!(events, 0);
    assert_eq!(one.coarse_e_rms, vec![report.coarse_e_rms[0]]);
    assert_eq!(one.coarse_picked, 0);
    if report.coarse_picked == 0 {
        assert_eq!(one_rig.influences, rig.influences);
    }
    // The proposal is made once for all the searches.
    let mut asked = 0;
    let mut propose = || {
        asked += 1;
        Ok((rest.iter().map(|p| (p.x.floor() as u32).min(2)).collect(), 3))
    };
    solve_with_proposal(&seq, &cfg, Some(&mut propose), &mut quiet).unwrap();
    assert_eq!(asked, 1);
    for bad in [0, MAX_TRIES + 1] {
        let refused = SolverConfig {
            coarse_tries: bad,
            ..cfg.clone()
        };
        assert!(matches!(
            solve(&seq, &refused, &mut quiet),
            Err(RigError::InvalidOption { name: "coarse_tries", .. })
        ));
    }
}

#[test]
fn a_swapped_bone_goes_where_the_error_is_not_where_one_vertex_is_worst() {
    // 200 vertices on a line: one outlier (vertex 10) with the largest single error, and a
    // stretch (150..170) whose vertices are each 10 times less bad but hold twice as much.
    let rest: Vec<DVec3> = (0..200).map(|i| DVec3::new(i as f64 * 0.01, 0.0, 0.0)).collect();
    let frames: Vec<[f32; 3]> = rest.iter().map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect();
    let seq = Sequence::new(&rest, &frames).unwrap();
    let mut vertex_err = vec![0.01; 200];
    vertex_err[10] = 100.0;
    for e in &mut vertex_err[150..170] {
        *e = 10.0;
    }
    let taken = vec![false; 200];
    let around_worst = region_around(&seq, 10, &taken, 20);
    assert!(around_worst.contains(&10) && around_worst.len() == 20);
    let best = ranked_region(&seq, &vertex_err, &taken, 20, 0);
    assert_eq!(best.len(), 20);
    let inside = best.iter().filter(|&&i| (150..170).contains(&i)).count();
    assert_eq!(inside, 20, "the region with the most error is the stretch: {best:?}");
    // The next rank is another region, and ranks past the candidates cycle.
    let second = ranked_region(&seq, &vertex_err, &taken, 20, 1);
    assert_ne!(second, best);
    assert_eq!(ranked_region(&seq, &vertex_err, &taken, 20, SWAP_REGION_CANDIDATES), best);
    // Taken vertices are never handed out again.
    let mut taken = vec![false; 200];
    taken[150..160].iter_mut().for_each(|t| *t = true);
    assert!(ranked_region(&seq, &vertex_err, &taken, 20, 0).iter().all(|&i| !taken[i]));
}

/// A long inner dimension is summed in equal runs of at most MAX_INNER_RUN, added in
/// order: bit for bit the sum of the runs' own products, each short enough that gemm sums
/// it in one pass whatever the CPU's cache, and close to the plain sum.
#[test]
fn block_product_sums_long_inner_dimensions_in_fixed_runs() {
    let (rows, inner, cols) = (7, 1100, 9);
    let value = |i: usize| ((i as f64) * 0.618_033_988_749_895).fract() - 0.5;
    let lhs: Vec<f64> = (0..rows * inner).map(value).collect();
    let rhs: Vec<f64> = (0..inner * cols).map(|i| value(i + 17)).collect();
    let mut whole = Vec::new();
    block_product(&mut whole, &lhs, &rhs, rows, inner, cols, false);
    // 1100 = 3 runs of 367, 367 and 366.
    let mut by_runs = vec![0.0; rows * cols];
    let mut start = 0;
    for len in [367, 367, 366] {
        let lhs_run: Vec<f64> = (0..rows)
            .flat_map(|r| lhs[r * inner + start..r * inner + start + len].to_vec())
            .collect();
        let mut part = Vec::new();
        block_product(
            &mut part,
            &lhs_run,
            &rhs[start * cols..(start + len) * cols],
            rows,
            len,
            cols,
            false,
        );
        for (acc, p) in by_runs.iter_mut().zip(&part) {
            *acc += p;
        }
        start += len;
    }
    assert_eq!(whole, by_runs);
    // The transposed layout (another kernel path, so other last bits) gives the same
    // numbers to rounding.
    let rhs_t: Vec<f64> = (0..cols * inner).map(|i| rhs[(i % inner) * cols + i / inner]).collect();
    let mut transposed = Vec::new();
    block_product(&mut transposed, &lhs, &rhs_t, rows, inner, cols, true);
    for r in 0..rows {
        for c in 0..cols {
            let plain: f64 = (0..inner).map(|j| lhs[r * inner + j] * rhs[j * cols + c]).sum();
            for (name, got) in [("plain", whole[r * cols + c]), ("transposed", transposed[r * cols + c])] {
                assert!((got - plain).abs() < 1e-12, "{name} ({r}, {c}): {got} vs {plain}");
            }
        }
    }
}

/// Units do not matter: the same sequence scaled by a power of two (every number keeps
/// its mantissa) gives the same E_RMS history, to the last bit, through the clustering,
/// the halving, the swaps and the final rig.
#[test]
fn a_power_of_two_scale_gives_the_same_solve() {
    let (rest, frames) = bending_cylinder(4, 24);
    let cfg = SolverConfig {
        bones: 6,
        iterations: Iterations::Fixed(60),
        ..Default::default()
    };
    let solve_at = |scale: f64| {
        let rest: Vec<DVec3> = rest.iter().map(|p| *p * scale).collect();
        let frames: Vec<[f32; 3]> = frames.iter().map(|v| v.map(|c| c * scale as f32)).collect();
        let seq = Sequence::new(&rest, &frames).unwrap();
        solve(&seq, &cfg, &mut quiet).unwrap().1.e_rms_history
    };
    let unit = solve_at(1.0);
    assert!(unit.len() > 10 && unit.last().unwrap() < &unit[0], "{unit:?}");
    for scale in [1.0 / 1024.0, 1024.0, 1.0 / 1_048_576.0] {
        assert_eq!(solve_at(scale), unit, "scale {scale}");
    }
}

#[test]
fn extrapolation_speeds_up_the_descent() {
    // The plain alternation on a bending cylinder, swaps aside (they stop at a stall), with
    // the tolerance at 0 so that both run the same number of iterations.
    let (rest, frames) = bending_cylinder(5, 30);
    let seq = Sequence::new(&rest, &frames).unwrap();
    let run = |extrapolation: f64| {
        let cfg = SolverConfig {
            bones: 5,
            iterations: Iterations::Fixed(25),
            tolerance: Tolerance::Fixed(0.0),
            restarts: 1,
            extrapolation,
            ..Default::default()
        };
        solve(&seq, &cfg, &mut quiet).unwrap().1.e_rms_history
    };
    let (plain, extrapolated) = (run(0.0), run(1.0));
    assert_eq!(plain.len(), extrapolated.len());
    let best = |h: &[f64]| h.iter().cloned().fold(f64::INFINITY, f64::min);
    assert!(best(&extrapolated) < 0.9 * best(&plain), "{plain:?} vs {extrapolated:?}");
}

#[test]
fn an_extrapolation_outside_its_range_is_refused() {
    let (rest, frames) = bending_cylinder(2, 4);
    let seq = Sequence::new(&rest, &frames).unwrap();
    for bad in [-0.5, f64::NAN, MAX_EXTRAPOLATION + 1.0] {
        type Setter = (&'static str, fn(&mut SolverConfig, f64));
        let setters: [Setter; 3] = [
            ("extrapolation", |c, v| c.extrapolation = v),
            ("rest_extrapolation", |c, v| c.rest_extrapolation = v),
            ("scale_extrapolation", |c, v| c.scale_extrapolation = v),
        ];
        for (name, set) in setters {
            let mut cfg = SolverConfig::default();
            set(&mut cfg, bad);
            let refused = matches!(solve(&seq, &cfg, &mut quiet), Err(RigError::InvalidOption { name: n, .. }) if n == name);
            assert!(refused, "{name} = {bad}");
        }
    }
}

#[test]
fn best_of_tries_keeps_the_lowest_error_and_the_earlier_of_equal_ones() {
    let (rest, frames) = bending_cylinder(3, 8);
    let seq = Sequence::new(&rest, &frames).unwrap();
    let cfg = SolverConfig {
        bones: 3,
        iterations: Iterations::Fixed(2),
        seed: 10,
        tries: 4,
        ..Default::default()
    };
    let (rig, report) = solve(&seq, &cfg, &mut quiet).unwrap();
    // Errors by seed, with the lowest twice (seeds 11 and 12), so the earlier must win.
    let errors = [0.3, 0.1, 0.1, 0.2];
    let mut seeds_solved = Vec::new();
    let mut events = Vec::new();
    let (_, kept) = best_of_tries(
        &cfg,
        &mut |p| {
            if let Progress::Try { index, of, seed } = p {
                events.push((index, of, seed));
            }
        },
        |one, _| {
            seeds_solved.push(one.seed);
            let e = errors[(one.seed - cfg.seed) as usize];
            Ok((
                rig.clone(),
                SolveReport {
                    scale_e_rms: e,
                    seed: one.seed,
                    ..report.clone()
                },
            ))
        },
    )
    .unwrap();
    assert_eq!(seeds_solved, vec![10, 11, 12, 13]);
    assert_eq!(events, vec![(1, 4, 10), (2, 4, 11), (3, 4, 12), (4, 4, 13)]);
    assert_eq!((kept.seed, kept.scale_e_rms), (11, 0.1));

    // One try reports no Try event, and a failing try ends the run with its error.
    let mut events = 0;
    let single = SolverConfig { tries: 1, ..cfg.clone() };
    best_of_tries(
        &single,
        &mut |p| events += matches!(p, Progress::Try { .. }) as usize,
        |one, progress| solve(&seq, one, progress),
    )
    .unwrap();
    assert_eq!(events, 0);
    let failed = best_of_tries(&cfg, &mut quiet, |one, _| {
        if one.seed == 12 {
            Err(RigError::NoFrames)
        } else {
            Ok((rig.clone(), report.clone()))
        }
    });
    assert!(matches!(failed, Err(RigError::NoFrames)), "{:?}", failed.map(|(_, r)| r.seed));
}

#[test]
fn an_automatic_tolerance_shrinks_with_the_iteration_bound() {
    assert!((Tolerance::Auto.at(100) - 1e-3).abs() < 1e-15);
    assert!((Tolerance::Auto.at(1000) - 1e-4).abs() < 1e-15);
    assert!(Tolerance::Auto.at(0).is_finite());
    assert_eq!(Tolerance::Fixed(0.002).at(1000), 0.002);
    assert_eq!("auto".parse::<Tolerance>(), Ok(Tolerance::Auto));
    assert_eq!("1e-3".parse::<Tolerance>(), Ok(Tolerance::Fixed(1e-3)));
    for bad in ["-1e-3", "nan", "inf", "", "tight"] {
        assert!(bad.parse::<Tolerance>().is_err(), "{bad:?} was accepted");
    }
    let cfg = SolverConfig {
        tolerance: Tolerance::Fixed(f64::NAN),
        ..Default::default()
    };
    let (rest, frames) = bending_cylinder(2, 3);
    let seq = Sequence::new(&rest, &frames).unwrap();
    assert!(matches!(
        solve(&seq, &cfg, &mut quiet),
        Err(RigError::InvalidOption { name: "tolerance", .. })
    ));
}

/// A ball that breathes: every point at s_t = 1 + `amplitude`·sin(0.7 t) (a float16
/// value) times its rest offset from the centre, moving along a line, each coordinate of
/// each frame after the first off by up to ±`noise`. Without noise no rigid motion follows
/// it, and one bone with a scale track does, exactly.
fn breathing_ball(frames: usize, amplitude: f64, noise: f64) -> (Vec<DVec3>, Vec<[f32; 3]>, Vec<f64>) {
    let mut rest = Vec::new();
    for a in 0..12 {
        for b in 1..8 {
            let (theta, phi) = (a as f64 * std::f64::consts::TAU / 12.0, b as f64 * std::f64::consts::PI / 8.0);
            rest.push(DVec3::new(phi.sin() * theta.cos(), phi.cos(), phi.sin() * theta.sin()) * 2.0 + DVec3::new(1.0, 0.5, -0.25));
        }
    }
    let centre = DVec3::new(1.0, 0.5, -0.25);
    let scales: Vec<f64> = (0..frames)
        .map(|t| crate::math::round_to_f16(1.0 + amplitude * (t as f64 * 0.7).sin()))
        .collect();
    let mut out = Vec::new();
    for (t, s) in scales.iter().enumerate() {
        for (i, p) in rest.iter().enumerate() {
            // A fixed pseudo-random offset per (frame, vertex, axis), in [-1, 1].
            let jitter = |axis: usize| -> f64 {
                let h = (t * 7919 + i * 104_729 + axis * 15_485_863) as u64;
                let h = h.wrapping_mul(0x9e37_79b9_7f4a_7c15) >> 11;
                (h as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
            };
            let off = if t == 0 {
                DVec3::ZERO
            } else {
                DVec3::new(jitter(0), jitter(1), jitter(2)) * noise
            };
            let v = centre + (*p - centre) * *s + DVec3::new(0.1 * t as f64, 0.0, 0.0) + off;
            out.push([v.x as f32, v.y as f32, v.z as f32]);
        }
    }
    (rest, out, scales)
}

#[test]
fn the_scale_rounds_fit_a_breathing_ball_with_one_scaled_bone() {
    let (rest, frames, scales) = breathing_ball(12, 0.3, 0.0);
    let seq = Sequence::new(&rest, &frames).unwrap();
    let cfg = SolverConfig {
        bones: 1,
        ..Default::default()
    };
    let (rig, report) = solve(&seq, &cfg, &mut quiet).unwrap();
    // Rigid, the best is a compromise; scaled, the fit is exact up to the steps of the
    // stretches the files hold (products of two float16 values, 5e-7 of the radius).
    assert!(report.rest_e_rms > 10.0, "rigid E_RMS {}", report.rest_e_rms);
    assert!(report.scale_e_rms < 0.1, "scaled E_RMS {}", report.scale_e_rms);
    assert!(report.scale_iterations > 0);
    assert_eq!((rig.scaled_bones(), report.scaled_bones), (1, 1));
    // The bone's scale is the ball's along every axis, relative to the bind pose the rig
    // was fitted to.
    let ratio = rig.bone_scale(0, 0);
    for (t, s) in scales.iter().enumerate() {
        for axis in 0..3 {
            let want = crate::math::round_to_f16_pair(s / scales[0] * ratio[axis]);
            let got = rig.bone_scale(t, 0)[axis];
            assert!((got - want).abs() <= 2e-3 * want, "frame {t}, axis {axis}: {got} vs {want}");
        }
    }
    assert!((rig_e_rms(&seq, &rig) - report.scale_e_rms).abs() < 1e-6);
    // Without the rounds the bone stays rigid, and the solve is the same up to them.
    let rigid = SolverConfig {
        scale_iterations: Iterations::Fixed(0),
        ..cfg
    };
    let (rig0, report0) = solve(&seq, &rigid, &mut quiet).unwrap();
    assert_eq!((rig0.scaled_bones(), report0.scale_iterations), (0, 0));
    assert_eq!(report0.rest_e_rms, report.rest_e_rms);
    assert_eq!(report0.scale_e_rms, report0.rest_e_rms);
}

#[test]
fn a_scale_track_that_gains_less_than_its_share_is_dropped() {
    // Breathing by 0.1% under noise of ±2.5% of the radius: the scale takes off a sliver of
    // the squared error, less than the 1.8% of the rig's numbers its track would add
    // (12 frames over 7 × 84 vertices and 7 × 12 bone-frames), so the bone stays rigid.
    let (rest, frames, _) = breathing_ball(12, 0.001, 0.05);
    let seq = Sequence::new(&rest, &frames).unwrap();
    let cfg = SolverConfig {
        bones: 1,
        ..Default::default()
    };
    let (rig, report) = solve(&seq, &cfg, &mut quiet).unwrap();
    assert!(report.scale_iterations > 0);
    assert_eq!((rig.scaled_bones(), report.scaled_bones), (0, 0));
    assert!((rig_e_rms(&seq, &rig) - report.scale_e_rms).abs() < 1e-9 * (1.0 + report.scale_e_rms));
    // The same breathing without the noise is all of the error, and keeps its track.
    let (rest, frames, _) = breathing_ball(12, 0.01, 0.0);
    let seq = Sequence::new(&rest, &frames).unwrap();
    let (rig, report) = solve(&seq, &cfg, &mut quiet).unwrap();
    assert_eq!(rig.scaled_bones(), 1);
    assert!(
        report.scale_e_rms < 0.5 * report.rest_e_rms,
        "{} after {}",
        report.scale_e_rms,
        report.rest_e_rms
    );
}

/// Solves `seq`, a ball deformed beyond any rigid motion, with one bone and the first frame
/// as the bind pose, and checks that rigid bones leave E_RMS above 10 and the stretch rounds
/// bring it under 0.1 with the bone stretched.
fn one_stretched_bone(seq: &Sequence) -> (SolverConfig, Rig, SolveReport) {
    let cfg = SolverConfig {
        bones: 1,
        rest_iterations: Iterations::Fixed(0),
        ..Default::default()
    };
    let (rig, report) = solve(seq, &cfg, &mut quiet).unwrap();
    assert!(report.rest_e_rms > 10.0, "rigid E_RMS {}", report.rest_e_rms);
    assert!(report.scale_e_rms < 0.1, "stretched E_RMS {}", report.scale_e_rms);
    assert_eq!(rig.scaled_bones(), 1);
    (cfg, rig, report)
}

#[test]
fn the_stretch_rounds_follow_a_ball_that_stretches_along_a_tilted_axis() {
    // A ball stretched by s_t along d and squashed by 1/√s_t across it (its volume kept):
    // no rigid motion and no uniform scale follows it, a stretch along axes that hold d does.
    let d = DVec3::new(1.0, 2.0, 2.0) / 3.0;
    let centre = DVec3::new(1.0, 0.5, -0.25);
    let frames = 12;
    // The breathing ball's rest pose, a sphere of radius 2 about `centre`.
    let (rest, _, _) = breathing_ball(1, 0.0, 0.0);
    let stretch: Vec<f64> = (0..frames).map(|t| 1.0 + 0.3 * (t as f64 * 0.7).sin()).collect();
    let mut out = Vec::new();
    for &s in &stretch {
        for p in &rest {
            let x = *p - centre;
            let along = x.dot(d) * d;
            let v = centre + along * s + (x - along) / s.sqrt();
            out.push([v.x as f32, v.y as f32, v.z as f32]);
        }
    }
    let seq = Sequence::new(&rest, &out).unwrap();
    // First with the first frame as the bind pose, the ball itself.
    let (cfg, rig, report) = one_stretched_bone(&seq);
    // Without bind-pose rounds the stretch rounds keep the first frame as the bind pose.
    assert!(rig.rest.is_none() && report.rest_moved == 0.0);
    let (_, with_rest) = solve(
        &seq,
        &SolverConfig {
            rest_iterations: Iterations::Auto,
            ..cfg
        },
        &mut quiet,
    )
    .unwrap();
    // The rigid bind-pose rounds move the bind pose off an affine image of the ball; the
    // stretch rounds move it on and fit again (held there, the stretch ended at 0.70).
    assert!(with_rest.rest_iterations > 0 && with_rest.rest_e_rms > 10.0);
    assert!(with_rest.scale_e_rms < 0.1, "with bind-pose rounds: {}", with_rest.scale_e_rms);
    assert!((rig_e_rms(&seq, &rig) - report.scale_e_rms).abs() < 1e-6);
    // Relative to frame 0 (the bind pose the rounds before found is the ball at some
    // scale), the bone's map stretches d by s_t and every direction across it by 1/√s_t.
    let across = d.any_orthonormal_vector();
    let first = rig.bone_transforms(0)[0].rot.inverse();
    for (t, &s) in stretch.iter().enumerate() {
        let relative = rig.bone_transforms(t)[0].rot * first;
        let (got_along, got_across) = (relative * d, relative * across);
        let want_across = (stretch[0] / s).sqrt();
        assert!(
            (got_along - d * (s / stretch[0])).length() <= 3e-3 && (got_across - across * want_across).length() <= 3e-3,
            "frame {t}: d goes to {got_along:?}, {across:?} to {got_across:?}"
        );
    }
}

#[test]
fn the_stretch_rounds_follow_a_ball_whose_stretch_axis_turns() {
    // A ball stretched by 1.3 along a direction that turns about z from frame to frame:
    // a stretch along axes fixed per bone (v0.22.0-v0.23.0) cannot follow it, an affine
    // motion per frame can, exactly up to the stretches the files hold.
    let centre = DVec3::new(1.0, 0.5, -0.25);
    let frames = 12;
    let (rest, _, _) = breathing_ball(1, 0.0, 0.0);
    let mut out = Vec::new();
    let mut maps = Vec::new();
    for t in 0..frames {
        let angle = 0.25 * t as f64;
        let d = DVec3::new(angle.cos(), angle.sin(), 0.0);
        let s = if t == 0 { 1.0 } else { 1.3 };
        let map = glam::DMat3::IDENTITY + glam::DMat3::from_cols(d * d.x, d * d.y, d * d.z) * (s - 1.0);
        for p in &rest {
            let v = centre + map * (*p - centre);
            out.push([v.x as f32, v.y as f32, v.z as f32]);
        }
        maps.push(map);
    }
    let seq = Sequence::new(&rest, &out).unwrap();
    let (_, rig, report) = one_stretched_bone(&seq);
    assert!((rig_e_rms(&seq, &rig) - report.scale_e_rms).abs() < 1e-6);
    // Each frame's map is the ball's, and its stretches are what the files hold.
    for (t, want) in maps.iter().enumerate() {
        let got = rig.bone_transforms(t)[0].rot;
        assert!((got - *want).abs_diff_eq(glam::DMat3::ZERO, 1e-4), "frame {t}: {got:?} vs {want:?}");
        let s = rig.bone_scale(t, 0);
        for v in s.to_array() {
            assert_eq!(v, crate::math::round_to_f16_pair(v));
        }
    }
    // The keys the files write rebuild each map, U·diag(σ)·W, and halfway between two keys
    // a client's interpolation (slerp of U and W, lerp of σ) gives the turning stretch
    // halfway (from frame 2: frame 0 has none), so the decompositions follow each other.
    let keys = rig.bone_keys(0);
    let quat = |m: glam::DMat3| glam::DQuat::from_mat3(&m).normalize();
    for (t, key) in keys.iter().enumerate() {
        let map = key.rotation * glam::DMat3::from_diagonal(key.scale) * key.joint_rotation;
        assert!((map - rig.local[t].rot).abs_diff_eq(glam::DMat3::ZERO, 1e-9), "frame {t}");
        if t >= 2 {
            let last = keys[t - 1];
            let (mut u0, mut w0) = (quat(last.rotation), quat(last.joint_rotation));
            let (u1, w1) = (quat(key.rotation), quat(key.joint_rotation));
            // glTF keeps quaternion signs continuous, so interpolation takes the short way.
            if u0.dot(u1) < 0.0 {
                u0 = -u0;
            }
            if w0.dot(w1) < 0.0 {
                w0 = -w0;
            }
            let half = glam::DMat3::from_quat(u0.slerp(u1, 0.5))
                * glam::DMat3::from_diagonal((last.scale + key.scale) * 0.5)
                * glam::DMat3::from_quat(w0.slerp(w1, 0.5));
            let angle = 0.25 * (t as f64 - 0.5);
            let d = DVec3::new(angle.cos(), angle.sin(), 0.0);
            let want = glam::DMat3::IDENTITY + glam::DMat3::from_cols(d * d.x, d * d.y, d * d.z) * 0.3;
            // The bone's motion is the root's times its own, the root's interpolated too.
            let (mut r0, r1) = (quat(rig.root[t - 1].rot), quat(rig.root[t].rot));
            if r0.dot(r1) < 0.0 {
                r0 = -r0;
            }
            let full = glam::DMat3::from_quat(r0.slerp(r1, 0.5)) * half;
            assert!(
                (full - want).abs_diff_eq(glam::DMat3::ZERO, 1e-2),
                "between frames {} and {t}: {full:?} vs {want:?}",
                t - 1
            );
        }
    }
}

#[test]
fn extrapolated_stretch_rounds_fit_closer_than_plain_ones() {
    // A noisy breathing ball under three bones: the stretch rounds gain for many rounds.
    let (rest, frames, _) = breathing_ball(16, 0.2, 0.02);
    let seq = Sequence::new(&rest, &frames).unwrap();
    let carried = SolverConfig {
        bones: 3,
        iterations: Iterations::Fixed(10),
        rest_iterations: Iterations::Fixed(10),
        scale_iterations: Iterations::Fixed(60),
        ..Default::default()
    };
    assert!(carried.scale_extrapolation > 0.0, "the default carries the tracks");
    let plain = SolverConfig {
        scale_extrapolation: 0.0,
        ..carried.clone()
    };
    let run = |cfg: &SolverConfig| {
        let mut heard = 0;
        let (rig, report) = solve(&seq, cfg, &mut |p| {
            if let Progress::Scale { .. } = p {
                heard += 1;
            }
        })
        .unwrap();
        assert!(report.scale_iterations > 0);
        assert_eq!(heard, report.scale_iterations, "every round, undone or not, is reported");
        // The report's error is the written rig's.
        assert!((rig_e_rms(&seq, &rig) - report.scale_e_rms).abs() <= 1e-6 * report.scale_e_rms.max(1.0));
        report
    };
    let (a, b) = (run(&plain), run(&carried));
    // The same rig before the stretch rounds, so they are the whole difference.
    assert_eq!(a.rest_e_rms, b.rest_e_rms);
    // 1.39 against 1.61 when written.
    assert!(
        b.scale_e_rms < 0.95 * a.scale_e_rms,
        "extrapolated {} against plain {}",
        b.scale_e_rms,
        a.scale_e_rms
    );
}

#[test]
fn automatic_stretch_rounds_get_four_times_the_bind_pose_rounds_bound() {
    let cfg = SolverConfig::default();
    assert_eq!(cfg.rest_limit(7), 14);
    assert_eq!(cfg.scale_limit(7), 4 * cfg.rest_limit(7));
    // A bound the user sets is the bound.
    for n in [0, 20] {
        let fixed = SolverConfig {
            scale_iterations: Iterations::Fixed(n),
            ..SolverConfig::default()
        };
        assert_eq!(fixed.scale_limit(7), n);
    }
}

/// A galloping or walking capture travels: the body moves several of its own sizes and
/// turns while the limbs move. Carrying every frame of a bending cylinder along such a path
/// must leave the fit as good as in place: nothing in the solver may depend on where in the
/// world a frame is, only on the shapes. Measured (session 50): E_RMS 9.2e-5 in place,
/// 9.8e-5 travelling, the difference about what rounding the far frames to float32 costs.
#[test]
fn travelling_and_turning_fits_as_well_as_in_place() {
    let (rest, frames) = bending_cylinder(3, 30);
    let n = rest.len();
    let diag = crate::math::bbox_diagonal(rest.iter().copied());
    let last_frame = (frames.len() / n - 1) as f64;
    let travelled: Vec<[f32; 3]> = frames
        .chunks(n)
        .enumerate()
        .flat_map(|(t, frame)| {
            // Eight diagonals forward and one whole turn about the vertical over the sequence.
            let s = t as f64 / last_frame;
            let path = Rigid::from_quat_trans(
                DQuat::from_rotation_y(std::f64::consts::TAU * s),
                DVec3::new(0.0, 0.0, 8.0 * diag * s),
            );
            frame.iter().map(move |p| {
                let v = path.apply(DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64));
                [v.x as f32, v.y as f32, v.z as f32]
            })
        })
        .collect();
    let cfg = SolverConfig {
        bones: 4,
        ..Default::default()
    };
    let fit = |frames: &[[f32; 3]]| {
        let seq = Sequence::new(&rest, frames).unwrap();
        let (rig, report) = solve(&seq, &cfg, &mut quiet).unwrap();
        (rig_e_rms(&seq, &rig), report.bones_used)
    };
    let (in_place, used_in_place) = fit(&frames);
    let (moving, used_moving) = fit(&travelled);
    assert!(used_moving >= used_in_place.min(3), "{used_moving} bones against {used_in_place}");
    assert!(
        moving < 1.25 * in_place + 1e-4,
        "E_RMS {moving} travelling against {in_place} in place"
    );
}
