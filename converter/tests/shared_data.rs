//! Suites over the project's shared data set (`../shared/data`, beside the checkout in CI,
//! not on a user's machine). Opt-in: `cargo test --release -p rigmo-converter --test
//! shared_data -- --ignored` (`.ci/run` does so when the folder exists). Each test fails,
//! not skips, when the data is missing.

mod common;

use rigmo_converter::readers::{read_input, ReadOptions};
use std::path::PathBuf;

fn shared() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data")
}

/// Every Alembic file reads back equal to its baked sequence: same vertex order, largest
/// difference below 1e-6 of the first frame's bounding box diagonal.
#[test]
#[ignore = "needs ../shared/data; run with --ignored"]
fn alembic_files_equal_their_sequences() -> anyhow::Result<()> {
    let pairs = [
        ("Bone_Anim.abc", "dembones_bone"),
        ("riggedsimple.abc", "riggedsimple"),
        ("fox_run.abc", "fox_run"),
        ("sydney_md2.abc", "sydney_md2"),
    ];
    for (abc, seq) in pairs {
        let a = read_input(&shared().join("alembic").join(abc), &ReadOptions::default())?;
        let s = read_input(&shared().join("sequences").join(seq).join("anim.pc2"), &ReadOptions::default())?;
        assert_eq!((a.vertices, a.frame_count()), (s.vertices, s.frame_count()), "{abc}: N, T");
        let worst = common::max_relative_difference(&s.frames, &a.frames, s.vertices);
        println!(
            "{abc}: N={} T={} fps={} max difference {:.3e} of the diagonal",
            a.vertices,
            a.frame_count(),
            a.fps,
            worst
        );
        assert!(worst < 1e-6, "{abc}: differs from {seq} by {:.3e} of the diagonal", worst);
        let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(shared().join("sequences").join(seq).join("meta.json"))?)?;
        if let Some(fps) = meta["fps"].as_f64() {
            assert!((a.fps - fps).abs() < 1e-6, "{abc}: fps {} but the sequence says {fps}", a.fps);
        }
    }
    Ok(())
}
