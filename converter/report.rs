//! The conversion report (`--report`, `schemas/report.schema.json`) and the content hash
//! that build systems can use as a cache key.

use crate::driver::Converted;
use crate::ir::AnimatedMesh;
use crate::settings::Settings;
use crate::ConvertError;
use serde_json::{json, Value};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

pub const REPORT_SCHEMA_ID: &str = "https://rigmo.dev/schemas/report.schema.json";

/// SHA-256 over the tool version, the settings that change the output (not `jobs` or the
/// list of formats) and every input file's name and bytes, in order. Moving a tree keeps
/// the hash; editing any input or option changes it.
pub fn content_hash(files: &[PathBuf], settings: &Settings) -> Result<String, ConvertError> {
    let mut h = Sha256::new();
    h.update(format!("rigmo {}\n", env!("CARGO_PKG_VERSION")));
    let mut s = settings.clone();
    s.jobs = None;
    s.formats.clear();
    h.update(serde_json::to_vec(&s).expect("settings serialise"));
    for f in files {
        // A missing file is left to the reader, whose error says what is needed.
        if !f.exists() {
            h.update(b"missing\0");
            continue;
        }
        let bytes = std::fs::read(f).map_err(|e| ConvertError::io(f, e))?;
        h.update(f.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default());
        h.update([0u8]);
        h.update((bytes.len() as u64).to_le_bytes());
        h.update(&bytes);
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct OutputInfo {
    pub path: PathBuf,
    pub format: String,
    pub bytes: u64,
}

pub struct Timings {
    pub read: f64,
    pub solve: f64,
    pub metrics: f64,
    pub write: f64,
}

/// The report of one conversion. Everything but `seconds` and `peak_memory_mib` is the
/// same for the same input and settings.
pub fn asset_report(
    mesh: &AnimatedMesh,
    settings: &Settings,
    c: &Converted,
    outputs: &[OutputInfo],
    hash: &str,
    seconds: &Timings,
    peak_memory_mib: Option<f64>,
) -> Value {
    let n = mesh.vertices;
    let t = mesh.frame_count();
    // What a float32 point cache of the same animation takes (PC2 adds a 32-byte header).
    let raw = (n * t * 12) as u64;
    let outputs_json: Vec<Value> = outputs
        .iter()
        .map(|o| {
            json!({
                "path": o.path, "format": o.format, "bytes": o.bytes,
                "compression_ratio": if o.bytes > 0 { raw as f64 / o.bytes as f64 } else { 0.0 },
                "bytes_per_vertex_per_frame": o.bytes as f64 / (n.max(1) * t.max(1)) as f64,
            })
        })
        .collect();
    json!({
        "$schema": REPORT_SCHEMA_ID,
        "kind": "asset",
        "tool": {"name": "rigmo", "version": env!("CARGO_PKG_VERSION")},
        "input": {
            "path": mesh.source.path, "format": mesh.source.format, "name": mesh.source.name,
            "vertices": n, "triangles": mesh.triangles.len(), "frames": t, "fps": mesh.fps,
            "files": mesh.source.files, "content_hash": hash,
        },
        "settings": reported_settings(settings),
        "bones": {"requested": c.solve.bones_requested, "used": c.solve.bones_used, "pruned": c.solve.bones_pruned, "reseeded": c.solve.bones_reseeded},
        "influences": {"max": c.rig.max_influences_used()},
        "solver": {
            "seed": c.solve.seed,
            "iterations": c.solve.iterations, "iteration_limit": c.solve.iteration_limit, "tolerance": c.solve.tolerance,
            "coarse": {
                "vertices": c.solve.coarse_vertices, "iterations": c.solve.coarse_iterations,
                "e_rms": c.solve.coarse_e_rms, "picked": c.solve.coarse_picked,
            },
            "set_aside": {"starts": c.solve.set_aside_starts, "iterations": c.solve.set_aside_iterations},
            "rest": {"iterations": c.solve.rest_iterations, "limit": c.solve.rest_limit, "e_rms": c.solve.rest_e_rms, "moved": c.solve.rest_moved},
            "scale": {"iterations": c.solve.scale_iterations, "limit": c.solve.scale_limit, "e_rms": c.solve.scale_e_rms, "scaled_bones": c.solve.scaled_bones},
            "e_rms_history": c.solve.e_rms_history,
        },
        "metrics": c.metrics,
        "sizes": {"raw_cache_bytes": raw, "outputs": outputs_json},
        "seconds": {
            "read": seconds.read, "solve": seconds.solve, "metrics": seconds.metrics, "write": seconds.write,
            "solve_stages": {
                "search": c.solve.seconds.search, "bind_pose": c.solve.seconds.bind_pose,
                "stretch": c.solve.seconds.stretch, "quantize": c.seconds_quantize,
            },
        },
        "peak_memory_mib": peak_memory_mib,
        "warnings": mesh.source.warnings,
    })
}

/// Settings as reports show them: without `jobs`, which never changes the output, so a
/// report is the same whatever the parallelism.
pub fn reported_settings(settings: &Settings) -> Settings {
    Settings {
        jobs: None,
        ..settings.clone()
    }
}

/// Peak resident memory of this process in MiB (Linux; `None` elsewhere).
pub fn peak_memory_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// Pretty JSON with a trailing newline.
pub fn to_bytes(v: &Value) -> Vec<u8> {
    let mut text = serde_json::to_vec_pretty(v).expect("report serialises");
    text.push(b'\n');
    text
}

/// The content hash recorded in an earlier report, if it can be read.
pub fn recorded_hash(report: &Path) -> Option<String> {
    let v: Value = serde_json::from_slice(&std::fs::read(report).ok()?).ok()?;
    v["input"]["content_hash"].as_str().map(str::to_string)
}
