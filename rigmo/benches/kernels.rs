//! Kernel benchmarks: LBS, the transform step and the weight step on a synthetic bending
//! cylinder (8 bones, 96 rings × 10 = 960 vertices, 60 frames). Run `cargo bench -p rigmo`.

use criterion::{criterion_group, criterion_main, Criterion};
use rigmo::skinning::skin_points_lbs;
use rigmo::solver::{synthetic::bending_cylinder, transforms, weights, Progress, Sequence, SolverConfig};

fn kernels(c: &mut Criterion) {
    let (rest, frames) = bending_cylinder(8, 60);
    let seq = Sequence::new(&rest, &frames).unwrap();
    let cfg = SolverConfig {
        bones: 16,
        iterations: 2,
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
    group.bench_function("transform step (all frames)", |b| {
        b.iter(|| {
            let mut w = world.clone();
            transforms::update(&seq, &rig.influences, &mut w, k)
        })
    });
    group.bench_function("weight step (all vertices)", |b| {
        b.iter(|| {
            let mut inf = rig.influences.clone();
            weights::update(&seq, &world, k, &cfg, &mut inf)
        })
    });
    group.finish();
}

criterion_group!(benches, kernels);
criterion_main!(benches);
