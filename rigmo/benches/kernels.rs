//! Kernel benchmarks: LBS, the transform step, the weight step and the rotation solve on a
//! synthetic bending cylinder (8 bones, 96 rings × 10 = 960 vertices, 60 frames). Run `cargo bench -p rigmo`.
//! The cylinder is exactly a skinned mesh, so the steps are also timed on a copy with a
//! per-vertex wobble that no rig reproduces, as on real caches (the transform step takes
//! another path where the fit is within rounding).

use criterion::{criterion_group, criterion_main, Criterion};
use rigmo::skinning::skin_points_lbs;
use rigmo::solver::{synthetic::bending_cylinder, transforms, weights, Progress, Sequence, SolverConfig};

fn kernels(c: &mut Criterion) {
    let (rest, frames) = bending_cylinder(8, 60);
    let seq = Sequence::new(&rest, &frames).unwrap();
    let cfg = SolverConfig {
        bones: 16,
        iterations: rigmo::Iterations::Fixed(2),
        restarts: 1,
        ..Default::default()
    };
    let (rig, _) = rigmo::solve(&seq, &cfg, &mut |_: Progress| {}).unwrap();
    let k = rig.bone_count();
    let world: Vec<rigmo::Rigid> = (0..seq.frame_count).flat_map(|t| rig.bone_transforms(t)).collect();
    let mut group = c.benchmark_group(format!("N={} T={} K={k}", rest.len(), seq.frame_count));
    group.sample_size(10);
    group.bench_function("skin_points_lbs (one frame)", |b| {
        b.iter(|| skin_points_lbs(&rest, &rig.influences, &world[..k]))
    });
    // A wobble of up to 0.01 (the cylinder's radius is 0.2), different per vertex and frame.
    let wobbly: Vec<[f32; 3]> = frames
        .iter()
        .enumerate()
        .map(|(j, v)| {
            let phase = j as f32 * 0.37;
            [v[0], v[1] + 0.01 * phase.sin(), v[2] + 0.01 * (1.3 * phase).cos()]
        })
        .collect();
    let seq_wobbly = Sequence::new(&rest, &wobbly).unwrap();
    for (suffix, seq) in [("", &seq), (", wobble", &seq_wobbly)] {
        group.bench_function(format!("transform step (all frames{suffix})"), |b| {
            b.iter(|| {
                let mut w = world.clone();
                transforms::update(seq, &rig.influences, &mut w, k)
            })
        });
        group.bench_function(format!("weight step (all vertices{suffix})"), |b| {
            b.iter(|| {
                let mut inf = rig.influences.clone();
                weights::update(seq, &world, k, &cfg, &mut inf)
            })
        });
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

criterion_group!(benches, kernels);
criterion_main!(benches);
