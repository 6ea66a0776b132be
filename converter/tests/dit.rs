//! The Motion-DiT from the command line: train-dit (and resume), generate (outputs, frame 0
//! is the rest pose, seeds, animations longer than the window, refusals) and eval-dit, on
//! tiny models trained here.

mod common;

use common::{evaluate_glb, golden_dir, rigmo};
use std::path::{Path, PathBuf};
use std::process::Output;

fn input() -> PathBuf {
    golden_dir().join("riggedsimple/anim.pc2")
}

fn run(args: &[&str], paths: &[&Path]) -> Output {
    let mut c = rigmo();
    c.args(args);
    for p in paths {
        c.arg(p);
    }
    c.output().unwrap()
}

fn ok(o: &Output) -> String {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).to_string()
}

/// A tiny VAE with a 6-frame window and a tiny DiT trained on it.
fn tiny_models(d: &Path) -> (PathBuf, PathBuf) {
    let vae = d.join("vae.safetensors");
    ok(&run(
        &[
            "train",
            "--config",
            "tiny",
            "--frames",
            "6",
            "--steps",
            "2",
            "--batch",
            "2",
            "--validation",
            "2",
            "-q",
            "--out",
        ],
        &[&vae],
    ));
    let dit = d.join("dit.safetensors");
    let train = |steps: &str, extra: &[&str]| {
        let mut args = vec![
            "train-dit",
            "--config",
            "tiny",
            "--steps",
            steps,
            "--batch",
            "2",
            "--windows",
            "6",
            "--validation",
            "2",
            "--checkpoint-every",
            "2",
            "-q",
        ];
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--vae", vae.to_str().unwrap(), "--out", dit.to_str().unwrap()]);
        run(&args, &[])
    };
    let out = ok(&train("3", &[]));
    assert!(out.contains("Motion-DiT"), "{out}");
    let log = std::fs::read_to_string(d.join("dit.log.jsonl")).unwrap();
    assert_eq!(log.lines().count(), 3);
    assert!(log.lines().nth(1).unwrap().contains("val_loss"));
    let cfg: serde_json::Value = serde_json::from_slice(&std::fs::read(d.join("dit.json")).unwrap()).unwrap();
    assert_eq!(cfg["variant"], "full");
    assert!(cfg["latent_scale_local"].as_f64().unwrap() > 0.0);
    // --resume continues to --steps in total.
    ok(&train("4", &["--resume"]));
    let log = std::fs::read_to_string(d.join("dit.log.jsonl")).unwrap();
    let steps: Vec<u64> = log
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["step"].as_u64().unwrap())
        .collect();
    assert_eq!(steps, [1, 2, 3, 4]);
    (vae, dit)
}

#[test]
fn trains_generates_and_evaluates() {
    let d = common::tmp("dit", "all");
    let (vae, dit) = tiny_models(&d);
    let models = ["--vae", vae.to_str().unwrap(), "--dit", dit.to_str().unwrap()];
    let input = input();
    let generate = |name: &str, extra: &[&str]| -> (Output, PathBuf) {
        let out = d.join(name);
        let mut args = vec!["generate", input.to_str().unwrap(), "-q", "-o", out.to_str().unwrap()];
        args.extend_from_slice(&models);
        args.extend_from_slice(extra);
        (run(&args, &[]), out)
    };
    // In-betweening frames 1..4 between the observed 0 and 5.
    let (o, glb) = generate("a.glb", &["--observe", "0,5", "--frames", "6", "--seed", "1"]);
    let line = ok(&o);
    assert!(line.contains("6 frames (observed 0,5)"), "{line}");
    assert!(line.contains("CD-L1"), "{line}");
    let frames = evaluate_glb(&std::fs::read(&glb).unwrap()).unwrap();
    assert_eq!(frames.len(), 6);
    // Frame 0 is the input's rest pose.
    let rest = rigmo_converter::readers::read_input(&input, &Default::default()).unwrap();
    let n = rest.vertices;
    let diag = {
        let pts: Vec<glam::DVec3> = rest.rest().iter().map(rigmo_converter::driver::to_dvec).collect();
        let (lo, hi) = rigmo::metrics::bbox(&pts);
        (hi - lo).length()
    };
    for (i, p) in frames[0].iter().enumerate() {
        let q = rest.frames[i];
        let e = ((p[0] - q[0] as f64).powi(2) + (p[1] - q[1] as f64).powi(2) + (p[2] - q[2] as f64).powi(2)).sqrt();
        assert!(e < 1e-5 * diag, "vertex {i}: {e}");
    }
    assert_eq!(frames[0].len(), n);
    // The same seed gives the same bytes; another seed other motion.
    let (o, again) = generate("b.glb", &["--observe", "0,5", "--frames", "6", "--seed", "1"]);
    ok(&o);
    assert_eq!(std::fs::read(&glb).unwrap(), std::fs::read(&again).unwrap());
    let (o, other) = generate("c.glb", &["--observe", "0,5", "--frames", "6", "--seed", "2"]);
    ok(&o);
    assert_ne!(std::fs::read(&glb).unwrap(), std::fs::read(&other).unwrap());
    // A PC2 of prediction from the rest frame has the requested length (one window: the
    // context does not matter).
    let (o, pc2) = generate("p.pc2", &["--frames", "4", "--context", "9"]);
    ok(&o);
    assert_eq!(std::fs::read(&pc2).unwrap().len(), 32 + 4 * n * 12);

    // Longer than the 6-frame window: made window by window, each observing the last 4
    // frames made, and the first window is the one-window generation's, to the bit.
    let (o, short) = generate("w6.pc2", &["--frames", "6", "--seed", "3"]);
    ok(&o);
    let (o, long) = generate("w14.pc2", &["--frames", "14", "--seed", "3"]);
    let line = ok(&o);
    assert!(
        line.contains("14 frames (observed 0)") && line.contains("5 windows (context 4)"),
        "{line}"
    );
    let (short, long) = (std::fs::read(&short).unwrap(), std::fs::read(&long).unwrap());
    assert_eq!(long.len(), 32 + 14 * n * 12);
    assert_eq!(&long[32..32 + 6 * n * 12], &short[32..]);
    // An observed input frame inside a later window, and another context.
    let (o, keyed) = generate("k.glb", &["--frames", "14", "--observe", "0,12", "--context", "2"]);
    let line = ok(&o);
    assert!(line.contains("(observed 0,12)") && line.contains("3 windows (context 2)"), "{line}");
    assert_eq!(evaluate_glb(&std::fs::read(&keyed).unwrap()).unwrap().len(), 14);

    // A skinned .glb rigmo wrote is an input too (its skin is baked on read).
    let skinned = d.join("in.glb");
    ok(&run(&["convert", input.to_str().unwrap(), "--bones", "4", "-q", "-o"], &[&skinned]));
    let mut args = vec!["generate", skinned.to_str().unwrap(), "-q", "--frames", "3"];
    args.extend_from_slice(&models);
    let from_glb = d.join("from-glb.glb");
    args.extend_from_slice(&["-o", from_glb.to_str().unwrap()]);
    ok(&run(&args, &[]));
    assert_eq!(evaluate_glb(&std::fs::read(&from_glb).unwrap()).unwrap().len(), 3);

    // Refusals: frame 0 not observed, a context that is not inside the window, missing weights.
    for (extra, code) in [
        (vec!["--observe", "1"], 2),
        (vec!["--frames", "14", "--context", "6"], 2),
        (vec!["--frames", "14", "--context", "0"], 2),
        (vec!["--observe", "0,6", "--frames", "6"], 2),
        (vec!["--frames", "1"], 2),
        (vec!["--frames", "10001"], 2),
    ] {
        let (o, _) = generate("bad.glb", &extra);
        assert_eq!(o.status.code(), Some(code), "{extra:?}: {}", String::from_utf8_lossy(&o.stderr));
        assert!(!d.join("bad.glb").exists());
    }
    let missing = d.join("none.safetensors");
    let o = run(
        &[
            "generate",
            input.to_str().unwrap(),
            "-o",
            d.join("x.glb").to_str().unwrap(),
            "--vae",
            vae.to_str().unwrap(),
            "--dit",
        ],
        &[&missing],
    );
    assert_eq!(o.status.code(), Some(3));
    assert!(String::from_utf8_lossy(&o.stderr).contains("none.json"));

    // eval-dit prints one table per split with the baselines and the DiT.
    let table = ok(&run(
        &[
            "eval-dit",
            "--generated",
            "2",
            "--steps",
            "3",
            "--vae",
            vae.to_str().unwrap(),
            "--dit",
            dit.to_str().unwrap(),
            input.to_str().unwrap(),
        ],
        &[],
    ));
    for want in [
        "train (generated)",
        "val (generated)",
        "shared (held out)",
        "repeat observed pose",
        "linear bone tracks",
        "DiT full",
        "in-between 0,5",
        "1→5",
    ] {
        assert!(table.contains(want), "{want} missing:\n{table}");
    }
}

/// `rigmo generate` on the bundled fox walk with the weights shipped in models/; returns
/// the summary line and the frames of the written .glb.
fn generate_fox(out: &Path, extra: &[&str]) -> (String, usize) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let (vae, dit) = (
        root.join("models/rigmo-cpu.safetensors"),
        root.join("models/rigmo-dit-cpu.safetensors"),
    );
    let input = golden_dir().join("fox_walk/anim.pc2");
    let mut args = vec!["generate", input.to_str().unwrap(), "--fps", "30", "-o", out.to_str().unwrap()];
    args.extend_from_slice(&["--vae", vae.to_str().unwrap(), "--dit", dit.to_str().unwrap()]);
    args.extend_from_slice(extra);
    let line = ok(&run(&args, &[]));
    (line, evaluate_glb(&std::fs::read(out).unwrap()).unwrap().len())
}

/// The number after `key` in a summary line.
fn number_after(line: &str, key: &str) -> f64 {
    let rest = line.split(key).nth(1).unwrap_or_else(|| panic!("no {key:?} in {line}"));
    rest.split([',', ' ', ';']).next().unwrap().parse().unwrap()
}

/// The weights shipped in models/ load together and generate on a bundled example.
#[test]
fn shipped_models_generate_on_the_fox() {
    let d = common::tmp("dit", "shipped");
    let (line, frames) = generate_fox(&d.join("fox.glb"), &["--observe", "0,9"]);
    assert_eq!(frames, 10);
    // The in-between frames stay near the walk (CD-L1 in the unit cube of frame 0).
    assert!(number_after(&line, "CD-L1 ") < 0.1, "{line}");

    // The whole 22-frame walk, window by window, keyed every 9 frames: it stays as near,
    // and the one rig reproduces what each later window's own rig made to within 5% of
    // the diagonal (2.6% measured).
    let (line, frames) = generate_fox(&d.join("fox22.glb"), &["--observe", "0,9,18", "--frames", "22"]);
    assert_eq!(frames, 22);
    assert!(number_after(&line, "CD-L1 ") < 0.1, "{line}");
    assert!(number_after(&line, "worst refit ") < 0.05, "{line}");
}
