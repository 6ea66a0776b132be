//! The `rigmo` binary end to end: outputs, exit codes, determinism, no half-written files.

mod common;

use common::{golden_dir, rigmo};
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> common::Scratch {
    common::tmp("cli", name)
}

fn fox() -> PathBuf {
    golden_dir().join("riggedsimple/anim.pc2")
}

#[test]
fn converts_to_every_output_kind_and_reports() {
    let d = tmp("kinds");
    let out = rigmo()
        .args(["convert", fox().to_str().unwrap(), "--bones", "4", "-q", "--report"])
        .arg(d.join("r.json"))
        .args([
            "-o",
            d.join("a.glb").to_str().unwrap(),
            "-o",
            d.join("b.gltf").to_str().unwrap(),
            "-o",
            d.join("c.pc2").to_str().unwrap(),
            "-o",
            d.join("frames").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for f in [
        "a.glb",
        "b.gltf",
        "b.bin",
        "c.pc2",
        "frames/frame_00.obj",
        "frames/frame_61.obj",
        "r.json",
    ] {
        assert!(d.join(f).is_file(), "{f} missing");
    }
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(d.join("r.json")).unwrap()).unwrap();
    assert_eq!(report["input"]["vertices"], 160);
    assert!(report["metrics"]["e_rms"].as_f64().unwrap() < 0.05);
    // 160 vertices × 62 frames is small: `--iterations auto` allows the most.
    assert_eq!(report["settings"]["solver"]["iterations"], "auto");
    assert_eq!(report["solver"]["iteration_limit"], rigmo::solver::AUTO_ITERATIONS_MAX);
    assert!(report["solver"]["iterations"].as_u64().unwrap() <= rigmo::solver::AUTO_ITERATIONS_MAX as u64);
    // 160 vertices are no more than twice the default subsample: no coarse search.
    assert_eq!(report["solver"]["coarse"]["vertices"], 0);
    assert_eq!(report["solver"]["coarse"]["iterations"], 0);
    // The reconstruction caches read back as what the rig produces.
    let back = rigmo().args(["inspect", d.join("frames").to_str().unwrap()]).output().unwrap();
    assert!(back.status.success());
    let info: serde_json::Value = serde_json::from_slice(&back.stdout).unwrap();
    assert_eq!(info["frames"], 62);
    // Nothing temporary is left behind.
    assert!(std::fs::read_dir(&d)
        .unwrap()
        .all(|e| !e.unwrap().file_name().to_string_lossy().contains(".tmp-")));
}

#[test]
fn a_coarse_search_is_asked_for_and_reported() {
    let d = tmp("coarse");
    let out = rigmo()
        .args([
            "convert",
            fox().to_str().unwrap(),
            "--bones",
            "4",
            "--coarse-vertices",
            "70",
            "--coarse-tries",
            "3",
            "-q",
            "--report",
        ])
        .arg(d.join("r.json"))
        .arg("-o")
        .arg(d.join("a.glb"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(d.join("r.json")).unwrap()).unwrap();
    assert_eq!(report["settings"]["solver"]["coarse_vertices"], 70);
    assert_eq!(report["solver"]["coarse"]["vertices"], 70);
    assert!(report["solver"]["coarse"]["iterations"].as_u64().unwrap() > 0);
    assert_eq!(report["settings"]["solver"]["coarse_tries"], 3);
    // The rig is exact on the subsample at the first of the three searches asked for, so
    // the others do not run.
    let searches = report["solver"]["coarse"]["e_rms"].as_array().unwrap();
    assert_eq!(searches.len(), 1);
    assert!(searches[0].as_f64().unwrap() <= 1e-4);
    assert_eq!(report["solver"]["coarse"]["picked"], 0);
    assert!(report["metrics"]["e_rms"].as_f64().unwrap() < 0.05);
}

#[test]
fn same_input_gives_identical_bytes_whatever_the_threads() {
    let d = tmp("det");
    for (name, threads) in [("one.glb", "1"), ("two.glb", "2")] {
        let st = rigmo()
            .args(["convert", fox().to_str().unwrap(), "-q", "--threads", threads, "-o"])
            .arg(d.join(name))
            .status()
            .unwrap();
        assert!(st.success());
    }
    assert_eq!(std::fs::read(d.join("one.glb")).unwrap(), std::fs::read(d.join("two.glb")).unwrap());
}

fn exit_code(args: &[&str]) -> i32 {
    rigmo().args(args).output().unwrap().status.code().unwrap()
}

#[test]
fn exit_codes_are_documented_ones() {
    let d = tmp("codes");
    let out = d.join("x.glb");
    let out = out.to_str().unwrap();
    // 2: bad arguments.
    assert_eq!(exit_code(&["convert"]), 2);
    assert_eq!(
        exit_code(&["convert", fox().to_str().unwrap(), "-o", d.join("x.abc").to_str().unwrap()]),
        2
    );
    assert_eq!(
        exit_code(&["convert", fox().to_str().unwrap(), "--max-influences", "9", "-o", out]),
        2
    );
    assert_eq!(exit_code(&["convert", fox().to_str().unwrap(), "--bones", "0", "-o", out]), 2);
    assert_eq!(exit_code(&["convert", fox().to_str().unwrap(), "--bones", "5000", "-o", out]), 2);
    // 3: unreadable input.
    assert_eq!(exit_code(&["convert", "/nonexistent/a.pc2", "-o", out]), 3);
    // 4: invalid input: truncated cache, wrong magic, missing topology.
    let bytes = std::fs::read(fox()).unwrap();
    let bad = d.join("cut/anim.pc2");
    std::fs::create_dir_all(bad.parent().unwrap()).unwrap();
    std::fs::copy(golden_dir().join("riggedsimple/mesh.obj"), d.join("cut/mesh.obj")).unwrap();
    std::fs::write(&bad, &bytes[..bytes.len() - 7]).unwrap();
    let o = rigmo().args(["convert", bad.to_str().unwrap(), "-o", out]).output().unwrap();
    assert_eq!(o.status.code(), Some(4));
    let msg = String::from_utf8_lossy(&o.stderr);
    assert!(msg.contains("cut/anim.pc2") && msg.contains("bytes"), "{msg}");
    let lonely = d.join("lonely.pc2");
    std::fs::write(&lonely, &bytes).unwrap();
    assert_eq!(exit_code(&["convert", lonely.to_str().unwrap(), "-o", out]), 4);
    // A failed run leaves no output.
    assert!(!Path::new(out).exists());
    // 5: output folder cannot be created.
    assert_eq!(
        exit_code(&["convert", fox().to_str().unwrap(), "-q", "-o", "/proc/rigmo-cannot/x.glb"]),
        5
    );
}

#[test]
fn refuses_to_overwrite_its_input() {
    let d = tmp("self");
    let p = d.join("anim.pc2");
    std::fs::copy(fox(), &p).unwrap();
    std::fs::copy(golden_dir().join("riggedsimple/mesh.obj"), d.join("mesh.obj")).unwrap();
    let before = std::fs::read(&p).unwrap();
    let mesh_before = std::fs::read(d.join("mesh.obj")).unwrap();
    let (input, mesh, glb) = (p.to_str().unwrap(), d.join("mesh.obj"), d.join("a.glb"));
    let (mesh, glb) = (mesh.to_str().unwrap(), glb.to_str().unwrap());
    // An output, a report or a preview on any file the conversion reads is refused, and so
    // is a cache folder whose mesh.obj or anim.pc2 would replace the input's.
    for args in [
        vec!["convert", input, "-o", input],
        vec!["convert", input, "-o", glb, "--report", input],
        vec!["convert", input, "-o", glb, "--report", mesh],
        vec!["convert", input, "-o", glb, "--preview", mesh],
        vec!["cache", input, "-o", d.to_str().unwrap()],
        // The folder holding the cache is itself the input: no OBJ frames are written into it.
        vec!["convert", d.to_str().unwrap(), "-o", d.to_str().unwrap()],
    ] {
        assert_eq!(exit_code(&args), 2, "{args:?}");
    }
    assert_eq!(std::fs::read(&p).unwrap(), before);
    assert_eq!(std::fs::read(d.join("mesh.obj")).unwrap(), mesh_before);
    assert!(!d.join("a.glb").exists());
}

#[test]
fn refuses_destinations_before_any_work() {
    let d = tmp("destinations");
    let (input, good, report) = (fox(), d.join("good.glb"), d.join("r.json"));
    let run = |extra: &[&str]| {
        let mut args = vec![
            "convert",
            input.to_str().unwrap(),
            "-q",
            "-o",
            good.to_str().unwrap(),
            "--report",
            report.to_str().unwrap(),
        ];
        args.extend(extra);
        let o = rigmo().args(&args).output().unwrap();
        (o.status.code(), String::from_utf8_lossy(&o.stderr).into_owned())
    };
    let missing = d.join("no-such-folder/b.glb");
    let (code, err) = run(&["-o", missing.to_str().unwrap()]);
    assert_eq!(code, Some(5), "{err}");
    assert!(err.contains("no-such-folder does not exist"), "{err}");
    // The same file named twice, here through `..`, is refused as well.
    let again = d.join("sub/../good.glb");
    std::fs::create_dir_all(d.join("sub")).unwrap();
    let (code, err) = run(&["-o", again.to_str().unwrap()]);
    assert_eq!(code, Some(2), "{err}");
    // Neither run wrote its first output or its report: both stopped before the solve.
    assert!(!good.exists() && !report.exists());
    let mut left: Vec<_> = std::fs::read_dir(&d).unwrap().map(|e| e.unwrap().file_name()).collect();
    left.sort();
    assert_eq!(left, ["sub"], "the checks leave no probe file behind");
}

#[test]
fn help_explains_exit_codes() {
    let o = rigmo().args(["convert", "--help"]).output().unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("Exit codes") && text.contains("--bones") && text.contains("invalid input"));
}

#[test]
fn a_folder_with_a_cache_is_that_cache_with_its_meta_fps() {
    let o = rigmo().args(["inspect"]).arg(golden_dir().join("flag_md2")).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let info: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(info["format"], "pc2");
    assert_eq!(info["frames"], 10);
    assert_eq!(info["fps"], 10.0);
    // --fps still wins over meta.json.
    let o = rigmo()
        .args(["inspect", "--fps", "24"])
        .arg(golden_dir().join("flag_md2"))
        .output()
        .unwrap();
    let info: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(info["fps"], 24.0);
}

#[test]
fn trains_on_caches_at_strides_and_generated_figures_at_tempos() {
    let d = tmp("network-data");
    let model = d.join("m.safetensors");
    let train = |extra: &[&str]| {
        rigmo()
            .args([
                "train",
                "--config",
                "tiny",
                "--frames",
                "4",
                "--steps",
                "4",
                "--batch",
                "2",
                "--validation",
                "1",
                "-q",
            ])
            .args(["--data", fox().to_str().unwrap()])
            .args(extra)
            .arg("--out")
            .arg(&model)
            .output()
            .unwrap()
    };
    let o = train(&["--tempo-min", "0.25", "--max-stride", "3", "--max-parts", "16"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let log = std::fs::read_to_string(d.join("m.log.jsonl")).unwrap();
    let losses: Vec<f64> = log
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["mse"].as_f64().unwrap())
        .collect();
    assert_eq!(losses.len(), 4);
    assert!(losses.iter().all(|l| l.is_finite() && *l > 0.0), "{losses:?}");
    for (flag, value) in [
        ("--tempo-min", "0"),
        ("--tempo-min", "1.5"),
        ("--max-stride", "0"),
        ("--max-parts", "1"),
        ("--max-parts", "65"),
    ] {
        let o = train(&[flag, value]);
        assert_eq!(o.status.code(), Some(2), "{flag} {value}");
        assert!(
            String::from_utf8_lossy(&o.stderr).contains(&flag[2..]),
            "{flag}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
}

#[test]
fn trains_a_network_and_converts_with_it() {
    let d = tmp("network");
    let model = d.join("m.safetensors");
    // A tiny training run to `steps` in total, plus `extra` flags.
    let train = |steps: &str, extra: &[&str]| {
        rigmo()
            .args([
                "train",
                "--config",
                "tiny",
                "--steps",
                steps,
                "--batch",
                "2",
                "--validation",
                "2",
                "--checkpoint-every",
                "2",
                "-q",
            ])
            .args(extra)
            .arg("--out")
            .arg(&model)
            .output()
            .unwrap()
    };
    let o = train("3", &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in ["m.safetensors", "m.json", "m.log.jsonl"] {
        assert!(d.join(f).is_file(), "{f} missing");
    }
    let log = std::fs::read_to_string(d.join("m.log.jsonl")).unwrap();
    assert_eq!(log.lines().count(), 3);
    assert!(log.lines().last().unwrap().contains("val_mse"));
    // --resume continues from the saved weights and the log's last step up to --steps.
    let o = train("5", &["--resume"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let log = std::fs::read_to_string(d.join("m.log.jsonl")).unwrap();
    let steps: Vec<u64> = log
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["step"].as_u64().unwrap())
        .collect();
    assert_eq!(steps, [1, 2, 3, 4, 5]);
    let out = d.join("n.glb");
    let convert = |init: &str, extra: &[&str]| -> serde_json::Value {
        let o = rigmo()
            .args(["convert", fox().to_str().unwrap(), "-q", "--init", init, "--model"])
            .arg(&model)
            .args(extra)
            .arg("-o")
            .arg(&out)
            .arg("--report")
            .arg(d.join("r.json"))
            .output()
            .unwrap();
        assert!(o.status.success(), "{init}: {}", String::from_utf8_lossy(&o.stderr));
        let r: serde_json::Value = serde_json::from_slice(&std::fs::read(d.join("r.json")).unwrap()).unwrap();
        assert_eq!(r["settings"]["init"], init);
        r
    };
    let r = convert("network", &[]);
    assert!(r["metrics"]["e_rms"].as_f64().unwrap() < 1.0, "{}", r["metrics"]);
    let r = convert("network-weights", &[]);
    assert!(r["metrics"]["e_rms"].as_f64().unwrap() < 1.0, "{}", r["metrics"]);
    // With no iterations the two starts differ: the partition has been refined by the
    // motion, the weights are the untrained network's as they are.
    let partition = convert("network", &["--iterations", "0"])["metrics"]["e_rms"].as_f64().unwrap();
    let weights = convert("network-weights", &["--iterations", "0"])["metrics"]["e_rms"]
        .as_f64()
        .unwrap();
    assert!(partition < weights, "partition {partition} vs weights {weights}");
    // Without --model the shipped weights (compiled in) are used; a file that is not
    // weights is refused clearly.
    for init in ["auto", "network", "network-weights"] {
        let o = rigmo()
            .args(["convert", fox().to_str().unwrap(), "-q", "--init", init, "--report"])
            .arg(d.join("s.json"))
            .arg("-o")
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{init}: {}", String::from_utf8_lossy(&o.stderr));
        let r: serde_json::Value = serde_json::from_slice(&std::fs::read(d.join("s.json")).unwrap()).unwrap();
        assert_eq!(r["settings"]["init"], init);
        assert!(r["settings"]["model"].is_null());
        assert!(r["metrics"]["e_rms"].as_f64().unwrap() < 5.0, "{init}: {}", r["metrics"]);
    }
    let bogus = d.join("bogus.safetensors");
    std::fs::write(&bogus, b"not weights").unwrap();
    std::fs::copy(d.join("m.json"), d.join("bogus.json")).unwrap();
    let o = rigmo()
        .args(["convert", fox().to_str().unwrap(), "--init", "network", "--model"])
        .arg(&bogus)
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("bogus.safetensors"));
}

#[test]
fn a_skinned_glb_rigmo_wrote_reads_back_as_its_reconstruction() {
    let d = tmp("skinned-in");
    let o = rigmo()
        .args(["convert", fox().to_str().unwrap(), "--bones", "6", "-q", "-o"])
        .arg(d.join("a.glb"))
        .arg("-o")
        .arg(d.join("a.pc2"))
        .arg("-o")
        .arg(d.join("q.glb"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The skinned file is an input like any cache: baked on read, it is the skinned
    // reconstruction the converter wrote as PC2.
    let o = rigmo()
        .arg("cache")
        .arg(d.join("a.glb"))
        .arg("-o")
        .arg(d.join("baked"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let pc2 = |p: &Path| rigmo_converter::readers::pc2::parse_pc2(&std::fs::read(p).unwrap(), p).unwrap();
    let (recon, baked) = (pc2(&d.join("a.pc2")), pc2(&d.join("baked/anim.pc2")));
    let n = recon.points;
    let (recon, baked) = (recon.frames, baked.frames);
    assert_eq!(recon.len(), baked.len());
    let diff = common::max_relative_difference(&recon, &baked, n);
    // 16-bit weights in the file against f64 weights in the reconstruction.
    assert!(diff < 1e-4, "{diff:e} of the diagonal");
    // A quantised file is refused with the reason, not misread.
    let o = rigmo()
        .args(["convert", fox().to_str().unwrap(), "--bones", "6", "-q", "--quantize", "-o"])
        .arg(d.join("q.glb"))
        .output()
        .unwrap();
    assert!(o.status.success());
    let o = rigmo().arg("inspect").arg(d.join("q.glb")).output().unwrap();
    assert_eq!(o.status.code(), Some(4));
    assert!(String::from_utf8_lossy(&o.stderr).contains("KHR_mesh_quantization"));
}

#[test]
fn bench_measures_what_convert_writes() {
    // fox_walk is where the default start (clustering and the network) and clustering
    // alone end apart, so a bench that skipped the network would print another E_RMS.
    let seq = golden_dir().join("fox_walk");
    let d = tmp("bench");
    let e_rms_of = |line: &str, column: usize| -> String { line.split('|').nth(column).unwrap().trim().to_string() };
    let convert = |init: &str| {
        let out = rigmo()
            .args(["convert", seq.join("anim.pc2").to_str().unwrap(), "--init", init, "-o"])
            .arg(d.join(format!("{init}.glb")))
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let line = String::from_utf8(out.stdout).unwrap();
        let at = line.find("E_RMS ").unwrap() + 6;
        line[at..].split(',').next().unwrap().to_string()
    };
    let bench = |init: &str| {
        let out = rigmo().args(["bench", seq.to_str().unwrap(), "--init", init]).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let table = String::from_utf8(out.stdout).unwrap();
        let row = table
            .lines()
            .find(|l| l.starts_with("| fox_walk"))
            .expect("a row for fox_walk")
            .to_string();
        e_rms_of(&row, 5)
    };
    let (auto, cluster) = (convert("auto"), convert("cluster"));
    assert_ne!(auto, cluster, "the two starts end apart on this sequence");
    assert_eq!(bench("auto"), auto);
    assert_eq!(bench("cluster"), cluster);
}
