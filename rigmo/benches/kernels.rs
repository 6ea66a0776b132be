//! Kernel benchmarks: LBS, the transform step (rigid, and affine as in the stretch rounds),
//! the weight step and the rotation solve on a synthetic bending cylinder (8 bones, 96
//! rings × 10 = 960 vertices, 60 frames), and the three steps again at 10,080 vertices, 80
//! frames and 48 bones. Run `cargo bench -p rigmo`.
//! The cylinder is exactly a skinned mesh, so the steps are also timed on a copy with a
//! per-vertex wobble that no rig reproduces, as on real caches (the transform step takes
//! another path where the fit is within rounding).

use criterion::measurement::WallTime;
use criterion::{criterion_group, criterion_main, BenchmarkGroup, Criterion};
use rigmo::skinning::skin_points_lbs;
use rigmo::solver::{synthetic::bending_cylinder, transforms, weights, Progress, Sequence, SolverConfig};
use rigmo::{Rig, Rigid};

/// A wobble of up to 0.01 (the cylinder's radius is 0.2), different per vertex and frame.
fn wobble(frames: &[[f32; 3]]) -> Vec<[f32; 3]> {
    frames
        .iter()
        .enumerate()
        .map(|(j, v)| {
            let phase = j as f32 * 0.37;
            [v[0], v[1] + 0.01 * phase.sin(), v[2] + 0.01 * (1.3 * phase).cos()]
        })
        .collect()
}

/// A rig of `bones` bones for `seq` from a short solve, its bone motions [T, K] and the
/// settings the weight step runs with.
fn rig_for(seq: &Sequence, bones: usize, iterations: usize) -> (Rig, Vec<Rigid>, SolverConfig) {
    let cfg = SolverConfig {
        bones,
        iterations: rigmo::Iterations::Fixed(iterations),
        restarts: 1,
        ..Default::default()
    };
    let (rig, _) = rigmo::solve(seq, &cfg, &mut |_: Progress| {}).unwrap();
    let world = (0..seq.frame_count).flat_map(|t| rig.bone_transforms(t)).collect();
    (rig, world, cfg)
}

/// One transform step and one weight step from `rig` and `world`, on `seq`.
fn bench_steps(group: &mut BenchmarkGroup<WallTime>, suffix: &str, seq: &Sequence, rig: &Rig, world: &[Rigid], cfg: &SolverConfig) {
    let k = rig.bone_count();
    group.bench_function(format!("transform step (all frames{suffix})"), |b| {
        b.iter(|| {
            let mut w = world.to_vec();
            transforms::update(seq, &rig.influences, &mut w, k)
        })
    });
    // The stretch rounds' transform step: every bone fitted as an affine map.
    let every_bone = vec![true; k];
    group.bench_function(format!("affine transform step (all frames{suffix})"), |b| {
        b.iter(|| {
            let mut w = world.to_vec();
            transforms::update_scaled(seq, &rig.influences, &mut w, k, &every_bone, None)
        })
    });
    group.bench_function(format!("weight step (all vertices{suffix})"), |b| {
        b.iter(|| {
            let mut inf = rig.influences.clone();
            weights::update(seq, world, k, cfg, &mut inf)
        })
    });
}

fn kernels(c: &mut Criterion) {
    let (rest, frames) = bending_cylinder(8, 60);
    let seq = Sequence::new(&rest, &frames).unwrap();
    let (rig, world, cfg) = rig_for(&seq, 16, 2);
    let k = rig.bone_count();
    let mut group = c.benchmark_group(format!("N={} T={} K={k}", rest.len(), seq.frame_count));
    group.sample_size(10);
    group.bench_function("skin_points_lbs (one frame)", |b| {
        b.iter(|| skin_points_lbs(&rest, &rig.influences, &world[..k]))
    });
    let wobbly = wobble(&frames);
    let seq_wobbly = Sequence::new(&rest, &wobbly).unwrap();
    for (suffix, seq) in [("", &seq), (", wobble", &seq_wobbly)] {
        bench_steps(&mut group, suffix, seq, &rig, &world, &cfg);
    }
    // The rotation solve inside every Procrustes fit: the characteristic-polynomial path
    // against the Jacobi decomposition it falls back to, on cross-covariances of the
    // cylinder's rings.
    let covariances: Vec<[[f64; 3]; 3]> = (0..256)
        .map(|j| {
            let m = world[j % world.len()];
            let mut s = [[0.0; 3]; 3];
            for p in rest.iter().skip(j % 10).step_by(10).take(40) {
                let y = m.apply(*p);
                for a in 0..3 {
                    for c in 0..3 {
                        s[a][c] += p[a] * y[c];
                    }
                }
            }
            s
        })
        .collect();
    group.bench_function("horn_rotation (256 solves)", |b| {
        b.iter(|| covariances.iter().map(|s| rigmo::math::horn_rotation(s).w).sum::<f64>())
    });
    group.bench_function("horn_rotation_by_jacobi (256 solves)", |b| {
        b.iter(|| covariances.iter().map(|s| rigmo::math::horn_rotation_by_jacobi(s).w).sum::<f64>())
    });
    group.finish();
}

/// The transform and weight steps at a large cache's size (84 segments: 10,080 vertices,
/// 80 frames, 48 bones, with the wobble), where a frame of the input and the steps'
/// per-bone sums no longer sit in the small caches; the 960-vertex case above does.
fn large_steps(c: &mut Criterion) {
    let (rest, frames) = bending_cylinder(84, 80);
    let wobbly = wobble(&frames);
    let seq = Sequence::new(&rest, &wobbly).unwrap();
    let (rig, world, cfg) = rig_for(&seq, 48, 1);
    let mut group = c.benchmark_group(format!("N={} T={} K={}", rest.len(), seq.frame_count, rig.bone_count()));
    group.sample_size(10);
    bench_steps(&mut group, ", wobble", &seq, &rig, &world, &cfg);
    group.finish();
}

criterion_group!(benches, kernels, large_steps);
criterion_main!(benches);
