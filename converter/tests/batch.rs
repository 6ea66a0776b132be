//! Batch mode, reports and their schema, config files, --deps, up-to-date skipping, and
//! byte-identical output whatever --jobs is.

mod common;

use common::{golden_dir, rigmo};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Output;

fn tmp(name: &str) -> common::Scratch {
    common::tmp("batch", name)
}

fn schema_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../schemas")
}

fn load(p: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))).unwrap()
}

/// Validates against schemas/report.schema.json (with the config schema it refers to).
fn assert_valid_report(v: &Value) {
    let report = load(&schema_root().join("report.schema.json"));
    let config = load(&schema_root().join("config.schema.json"));
    let compiled = jsonschema::JSONSchema::options()
        .with_document("https://rigmo.dev/schemas/config.schema.json".into(), config)
        .compile(&report)
        .expect("the report schema compiles");
    let msgs: Vec<String> = match compiled.validate(v) {
        Ok(()) => return,
        Err(errors) => errors.map(|e| format!("{} at {}", e, e.instance_path)).collect(),
    };
    panic!("report does not match schemas/report.schema.json:\n{}", msgs.join("\n"));
}

fn report_is_valid(v: &Value) -> bool {
    let report = load(&schema_root().join("report.schema.json"));
    let config = load(&schema_root().join("config.schema.json"));
    jsonschema::JSONSchema::options()
        .with_document("https://rigmo.dev/schemas/config.schema.json".into(), config)
        .compile(&report)
        .unwrap()
        .is_valid(v)
}

fn assert_valid_config(v: &Value) {
    let config = load(&schema_root().join("config.schema.json"));
    let compiled = jsonschema::JSONSchema::compile(&config).expect("the config schema compiles");
    assert!(compiled.is_valid(v), "config does not match schemas/config.schema.json: {v}");
}

/// A small tree: two good assets (a PC2 sequence folder, an Alembic file) and a broken
/// cache.
fn asset_tree(d: &Path) -> PathBuf {
    let root = d.join("in");
    std::fs::create_dir_all(root.join("seq")).unwrap();
    std::fs::create_dir_all(root.join("deep/er")).unwrap();
    std::fs::create_dir_all(root.join("broken")).unwrap();
    for f in ["anim.pc2", "mesh.obj", "meta.json"] {
        std::fs::copy(golden_dir().join("riggedsimple").join(f), root.join("seq").join(f)).unwrap();
    }
    std::fs::copy(
        golden_dir().join("riggedsimple_abc/riggedsimple.abc"),
        root.join("deep/er/simple.abc"),
    )
    .unwrap();
    std::fs::write(root.join("broken/anim.pc2"), b"POINTCACHE2\0 not really").unwrap();
    std::fs::copy(golden_dir().join("riggedsimple/mesh.obj"), root.join("broken/mesh.obj")).unwrap();
    root
}

fn run(cwd: &Path, args: &[&str]) -> Output {
    rigmo().current_dir(cwd).args(args).output().unwrap()
}

#[test]
fn batch_converts_mirrors_carries_on_and_reports() {
    let d = tmp("main");
    let root = asset_tree(&d);
    let root_s = root.to_str().unwrap();
    // Every run of this test: the same tree, output folder, formats and bones, plus `extra`.
    let run_batch = |bones: &str, extra: &[&str]| {
        let mut args = vec!["convert", root_s, "-o", "out", "--formats", "glb,pc2", "--bones", bones, "-q"];
        args.extend_from_slice(extra);
        run(&d, &args)
    };
    let o = run_batch("6", &["--report", "batch.json"]);
    assert_eq!(
        o.status.code(),
        Some(6),
        "one input is broken: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    for f in [
        "out/seq/anim.glb",
        "out/seq/anim.pc2",
        "out/seq/anim.report.json",
        "out/deep/er/simple.glb",
    ] {
        assert!(d.join(f).is_file(), "{f} missing");
    }
    assert!(!d.join("out/broken/anim.glb").exists(), "a failed asset leaves no output");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("2 converted, 0 up to date, 1 failed"), "{stdout}");
    let batch = load(&d.join("batch.json"));
    assert_valid_report(&batch);
    let failed: Vec<&Value> = batch["assets"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|a| a["status"] == "failed")
        .collect();
    assert_eq!(failed.len(), 1);
    let why = failed[0]["error"].as_str().unwrap();
    assert!(why.contains("broken/anim.pc2"), "the reason names the file: {why}");
    for a in batch["assets"].as_array().unwrap().iter().filter(|a| a["status"] == "converted") {
        assert_valid_report(&a["report"]);
        assert_valid_report(&load(&d.join(a["report_file"].as_str().unwrap())));
        // The solve's stages are parts of its time.
        let seconds = &a["report"]["seconds"];
        let stages: f64 = ["search", "bind_pose", "stretch", "quantize"]
            .iter()
            .map(|s| seconds["solve_stages"][s].as_f64().expect("a stage's seconds"))
            .sum();
        let solve = seconds["solve"].as_f64().unwrap();
        assert!(stages > 0.0 && stages <= solve, "{seconds}");
    }

    // A second run skips what is up to date; --force and changed options redo it.
    let o = run_batch("6", &[]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("0 converted, 2 up to date, 1 failed"));
    let o = run_batch("6", &["--force"]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("2 converted, 0 up to date, 1 failed"));
    let o = run_batch("5", &[]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("2 converted, 0 up to date, 1 failed"));

    // --deps: Makefile depfile lines, one per asset, naming the cache and its mesh.
    let o = run(&d, &["convert", root_s, "-o", "out", "--formats", "glb", "--deps"]);
    assert!(o.status.success());
    let deps = String::from_utf8_lossy(&o.stdout);
    assert!(
        deps.lines()
            .any(|l| l.starts_with("out/seq/anim.glb:") && l.contains("seq/anim.pc2") && l.contains("seq/mesh.obj")),
        "{deps}"
    );
    assert_eq!(deps.lines().count(), 3);
}

fn strip_timings(mut v: Value) -> Value {
    fn walk(v: &mut Value) {
        match v {
            Value::Object(m) => {
                m.remove("seconds");
                m.remove("peak_memory_mib");
                m.values_mut().for_each(walk);
            }
            Value::Array(a) => a.iter_mut().for_each(walk),
            _ => {}
        }
    }
    walk(&mut v);
    v
}

#[test]
fn batch_output_and_reports_do_not_depend_on_jobs() {
    let d = tmp("det");
    let root = asset_tree(&d);
    std::fs::remove_dir_all(root.join("broken")).unwrap();
    let mut runs = Vec::new();
    for jobs in ["1", "3"] {
        let cwd = d.join(format!("jobs{jobs}"));
        std::fs::create_dir_all(&cwd).unwrap();
        let o = run(
            &cwd,
            &[
                "convert",
                root.to_str().unwrap(),
                "-o",
                "out",
                "--formats",
                "glb,usda",
                "--bones",
                "6",
                "--jobs",
                jobs,
                "-q",
                "--report",
                "b.json",
            ],
        );
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        runs.push(cwd);
    }
    for f in [
        "out/seq/anim.glb",
        "out/seq/anim.usda",
        "out/deep/er/simple.glb",
        "out/deep/er/simple.usda",
    ] {
        assert!(
            std::fs::read(runs[0].join(f)).unwrap() == std::fs::read(runs[1].join(f)).unwrap(),
            "{f} differs with --jobs"
        );
    }
    let a = strip_timings(load(&runs[0].join("b.json")));
    let b = strip_timings(load(&runs[1].join("b.json")));
    assert_eq!(a, b, "batch reports differ beyond timings");
}

#[test]
fn single_report_matches_the_schema_and_hash_tracks_inputs() {
    let d = tmp("single");
    let input = golden_dir().join("flag_md2/anim.pc2");
    let report = |name: &str, extra: &[&str]| -> Value {
        let mut args = vec!["convert", input.to_str().unwrap(), "-q", "-o", "x.glb", "--report", name];
        args.extend_from_slice(extra);
        let o = run(&d, &args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        load(&d.join(name))
    };
    let a = report("a.json", &[]);
    assert_valid_report(&a);
    // The README's example report stays valid too.
    assert_valid_report(&load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/example-report.json")));
    // The schema has teeth: a report missing its metrics, or with a bad hash, is refused.
    let mut broken = a.clone();
    broken.as_object_mut().unwrap().remove("metrics");
    assert!(!report_is_valid(&broken));
    let mut broken = a.clone();
    broken["input"]["content_hash"] = "xyz".into();
    assert!(!report_is_valid(&broken));
    let mut broken = a.clone();
    broken["settings"]["solver"]["bonez"] = 3.into();
    assert!(!report_is_valid(&broken));
    assert_eq!(a["input"]["vertices"], 106);
    let b = report("b.json", &[]);
    assert_eq!(
        a["input"]["content_hash"], b["input"]["content_hash"],
        "same input and options, same hash"
    );
    let c = report("c.json", &["--bones", "7"]);
    assert_ne!(
        a["input"]["content_hash"], c["input"]["content_hash"],
        "options are part of the hash"
    );
    let j = report("j.json", &["--jobs", "1"]);
    assert_eq!(
        a["input"]["content_hash"], j["input"]["content_hash"],
        "--jobs never changes the output"
    );
}

#[test]
fn config_files_set_defaults_flags_override_and_print_shows_them() {
    let d = tmp("config");
    std::fs::write(
        d.join("preset.toml"),
        "formats = [\"glb\", \"usda\"]\nweights = \"u8\"\n[solver]\nbones = 12\nrestarts = 2\n",
    )
    .unwrap();
    let o = run(
        &d,
        &[
            "config",
            "--print",
            "--config",
            "preset.toml",
            "--bones",
            "9",
            "--rest-extrapolation",
            "0.5",
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let printed: toml::Value = toml::from_str(&String::from_utf8_lossy(&o.stdout)).unwrap();
    let json = serde_json::to_value(&printed).unwrap();
    assert_valid_config(&json);
    assert_eq!(json["solver"]["bones"], 9, "the flag wins over the file");
    assert_eq!(json["solver"]["restarts"], 2, "the file wins over the default");
    assert_eq!(
        json["solver"]["rest_extrapolation"], 0.5,
        "a flag the default leaves at 0 reaches the solver's settings"
    );
    assert_eq!(json["weights"], "u8");
    // The schema itself accepts a JSON preset and rejects a typo.
    assert_valid_config(&serde_json::json!({"solver": {"bones": 4}, "formats": ["usdz"]}));
    let config = load(&schema_root().join("config.schema.json"));
    assert!(!jsonschema::JSONSchema::compile(&config)
        .unwrap()
        .is_valid(&serde_json::json!({"bonez": 4})));
    // A bad preset is a bad argument (exit 2) naming the key.
    std::fs::write(d.join("bad.toml"), "[solver]\nbonez = 3\n").unwrap();
    let o = run(
        &d,
        &[
            "convert",
            golden_dir().join("flag_md2").to_str().unwrap(),
            "-o",
            "y.glb",
            "--config",
            "bad.toml",
        ],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("bonez") && err.contains("bad.toml"), "{err}");
    assert_ne!(o.status.code(), Some(0));
}

#[test]
fn batch_report_may_not_land_on_an_input_or_an_asset_output() {
    let d = tmp("report-target");
    asset_tree(&d);
    let cache_before = std::fs::read(d.join("in/seq/anim.pc2")).unwrap();
    for (report, code) in [("in/seq/anim.pc2", 2), ("out/seq/anim.report.json", 2), ("missing/batch.json", 5)] {
        let o = run(&d, &["convert", "in", "-o", "out", "-q", "--report", report]);
        assert_eq!(o.status.code(), Some(code), "{report}: {}", String::from_utf8_lossy(&o.stderr));
        assert!(String::from_utf8_lossy(&o.stderr).contains(report));
    }
    assert_eq!(std::fs::read(d.join("in/seq/anim.pc2")).unwrap(), cache_before);
    assert!(!d.join("out").exists(), "refused before converting anything");
    // An output folder that is a file fails the batch with exit 5, not every asset (exit 6).
    std::fs::write(d.join("taken"), b"").unwrap();
    let o = run(&d, &["convert", "in", "-o", "taken", "-q"]);
    assert_eq!(o.status.code(), Some(5), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("taken: cannot write"));
}
