//! Batch mode: `rigmo convert DIR -o OUTDIR` converts every asset below DIR into a mirror
//! of its layout, in parallel, skipping assets whose outputs are up to date, and carrying
//! on past a bad file.

use crate::commands::{
    check_outputs, convert_asset, depfile_line, input_files, output_kind, progress_bar, read_options, summary_line, ConvertArgs,
};
use crate::destinations::{self, Destination};
use rayon::prelude::*;
use rigmo_converter::readers::{self, Asset};
use rigmo_converter::{exit_code, report, ConvertError, Settings};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

enum Outcome {
    Converted(Value),
    UpToDate,
    Failed(String),
}

struct Planned {
    asset: Asset,
    outputs: Vec<PathBuf>,
    report_path: PathBuf,
    preview: Option<PathBuf>,
}

fn plan(asset: Asset, out_dir: &Path, settings: &Settings, previews: bool) -> Planned {
    let base = out_dir.join(&asset.relative_stem);
    let with_ext = |ext: &str| {
        let mut s = base.clone().into_os_string();
        s.push(format!(".{ext}"));
        PathBuf::from(s)
    };
    Planned {
        outputs: settings.formats.iter().map(|f| with_ext(f)).collect(),
        report_path: with_ext("report.json"),
        preview: previews.then(|| with_ext("png")),
        asset,
    }
}

fn convert_planned(p: &Planned, args: &ConvertArgs, settings: &Settings) -> Result<Outcome, ConvertError> {
    let read_opts = read_options(&args.input, settings);
    let deps = input_files(&p.asset.input, &read_opts, settings)?;
    let hash = report::content_hash(&deps, settings)?;
    let fresh =
        !args.force && p.outputs.iter().all(|o| o.exists()) && report::recorded_hash(&p.report_path).as_deref() == Some(hash.as_str());
    if fresh {
        return Ok(Outcome::UpToDate);
    }
    let kinds = p.outputs.iter().map(|o| output_kind(o)).collect::<Result<Vec<_>, _>>()?;
    if let Some(dir) = p.report_path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| ConvertError::Write {
            path: dir.to_path_buf(),
            message: e.to_string(),
        })?;
    }
    let value = convert_asset(
        &p.asset.input,
        &read_opts,
        &p.outputs,
        &kinds,
        settings,
        &hash,
        p.preview.as_deref(),
        &mut |_| {},
    )?;
    // The per-asset report is what the next run's up-to-date check reads.
    rigmo_converter::writers::write_atomic(&p.report_path, &report::to_bytes(&value))?;
    Ok(Outcome::Converted(value))
}

pub fn run(args: &ConvertArgs, settings: &Settings) -> Result<i32, ConvertError> {
    let root = &args.input.input;
    let out_dir = match args.outputs.as_slice() {
        [one] => one.clone(),
        [] if args.deps => PathBuf::from("."),
        _ => {
            return Err(crate::commands::bad_arg(
                root,
                "batch mode (INPUT is a folder of assets) takes one -o: the output folder",
            ))
        }
    };
    if out_dir
        .extension()
        .is_some_and(|e| rigmo_converter::settings::FORMATS.iter().any(|f| e.eq_ignore_ascii_case(f)))
    {
        return Err(crate::commands::bad_arg(
            &out_dir,
            "batch mode writes into a folder; give a folder path, and --formats for the file types",
        ));
    }
    let assets = readers::discover_assets(root, Some(&out_dir))?;
    if assets.is_empty() {
        return Err(ConvertError::invalid(
            root,
            "holds no convertible asset (.pc2/.mdd + mesh.obj, OBJ folders, .gltf/.glb, .abc)",
        ));
    }
    let planned: Vec<Planned> = assets.into_iter().map(|a| plan(a, &out_dir, settings, args.previews)).collect();
    if args.deps {
        let read_opts = read_options(&args.input, settings);
        for p in &planned {
            let deps = input_files(&p.asset.input, &read_opts, settings)?;
            println!("{}", depfile_line(&p.outputs, &deps));
        }
        return Ok(exit_code::OK);
    }
    // Fail before any work when an output kind cannot be written at all (usd-core missing),
    // or the batch report would land on an input or on an asset's output.
    if let Some(first) = planned.first() {
        check_outputs(&first.outputs)?;
        if let Some(path) = &args.report {
            let read_opts = read_options(&args.input, settings);
            let (mut inputs, mut written) = (Vec::new(), Vec::new());
            for p in &planned {
                inputs.extend(input_files(&p.asset.input, &read_opts, settings)?);
                written.extend(p.outputs.iter().chain([&p.report_path]).chain(&p.preview).cloned());
            }
            destinations::check(&inputs, &written, &[Destination::file(path, "report")])?;
        }
        if let Some(png) = &first.preview {
            crate::commands::check_preview_available(png)?;
        }
    }
    // An output folder that cannot be made or written fails the batch before any asset, with
    // exit 5, rather than failing every asset (exit 6).
    destinations::check_writable(&out_dir, destinations::Shape::Folder { writes: |_| true })?;
    std::fs::create_dir_all(&out_dir).map_err(|e| ConvertError::Write {
        path: out_dir.clone(),
        message: e.to_string(),
    })?;
    destinations::probe_folder(&out_dir, "rigmo-batch", &out_dir)?;
    let jobs = settings
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1));
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .build()
        .map_err(|e| ConvertError::Write {
            path: out_dir.clone(),
            message: format!("cannot start {jobs} workers: {e}"),
        })?;
    let bar = progress_bar(args.quiet, planned.len() as u64);
    let outcomes: Vec<Outcome> = pool.install(|| {
        planned
            .par_iter()
            .map(|p| {
                let o = convert_planned(p, args, settings).unwrap_or_else(|e| Outcome::Failed(e.to_string()));
                match &o {
                    Outcome::Converted(v) => tracing::info!("{}", summary_line(v)),
                    Outcome::UpToDate => tracing::info!("{}: up to date", p.asset.input.display()),
                    Outcome::Failed(why) => tracing::error!("{why}"),
                }
                bar.inc(1);
                o
            })
            .collect()
    });
    bar.finish_and_clear();

    let mut entries = Vec::new();
    let (mut converted, mut fresh, mut failed) = (0, 0, 0);
    for (p, o) in planned.iter().zip(&outcomes) {
        let (status, error, asset_report) = match o {
            Outcome::Converted(v) => {
                converted += 1;
                ("converted", Value::Null, v.clone())
            }
            Outcome::UpToDate => {
                fresh += 1;
                ("up-to-date", Value::Null, Value::Null)
            }
            Outcome::Failed(why) => {
                failed += 1;
                ("failed", json!(why), Value::Null)
            }
        };
        println!("{status:10} {}", p.asset.input.display());
        entries.push(json!({
            "input": p.asset.input, "status": status, "outputs": p.outputs,
            "report_file": p.report_path, "error": error, "report": asset_report,
        }));
    }
    println!(
        "{converted} converted, {fresh} up to date, {failed} failed ({} assets)",
        planned.len()
    );
    if args.previews {
        let page = index_html(&planned, &outcomes, &out_dir);
        rigmo_converter::writers::write_atomic(&out_dir.join("index.html"), page.as_bytes())?;
    }
    if let Some(path) = &args.report {
        let value = json!({
            "$schema": report::REPORT_SCHEMA_ID,
            "kind": "batch",
            "tool": {"name": "rigmo", "version": env!("CARGO_PKG_VERSION")},
            "input_dir": root, "output_dir": out_dir, "settings": report::reported_settings(settings),
            "summary": {"assets": planned.len(), "converted": converted, "up_to_date": fresh, "failed": failed},
            "assets": entries,
        });
        rigmo_converter::writers::write_atomic(path, &report::to_bytes(&value))?;
    }
    Ok(if failed > 0 { exit_code::SOME_FAILED } else { exit_code::OK })
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// One static page, a row per asset: its preview and its numbers (up-to-date assets read
/// theirs from the report on disk).
fn index_html(planned: &[Planned], outcomes: &[Outcome], out_dir: &Path) -> String {
    let mut rows = String::new();
    for (p, o) in planned.iter().zip(outcomes) {
        let report = match o {
            Outcome::Converted(v) => Some(v.clone()),
            Outcome::UpToDate => std::fs::read(&p.report_path)
                .ok()
                .and_then(|b| serde_json::from_slice::<Value>(&b).ok()),
            Outcome::Failed(_) => None,
        };
        let name = escape(&p.asset.relative_stem.display().to_string());
        let cells = match (&report, o) {
            (Some(r), _) => {
                let first = &r["sizes"]["outputs"][0];
                format!(
                    "<td>{}</td><td>{}</td><td>{}/{}</td><td>{:.4}</td><td>{:.3}</td><td>{:.3e}</td><td>{} B ({:.1}x)</td>",
                    r["input"]["vertices"],
                    r["input"]["frames"],
                    r["bones"]["used"],
                    r["bones"]["requested"],
                    r["metrics"]["e_rms"].as_f64().unwrap_or(f64::NAN),
                    r["metrics"]["max_error"].as_f64().unwrap_or(f64::NAN),
                    r["metrics"]["chamfer_l1"].as_f64().unwrap_or(f64::NAN),
                    first["bytes"],
                    first["compression_ratio"].as_f64().unwrap_or(f64::NAN),
                )
            }
            (None, Outcome::Failed(why)) => format!("<td colspan=7 class=failed>failed: {}</td>", escape(why)),
            _ => "<td colspan=7>no report</td>".to_string(),
        };
        let img = p
            .preview
            .as_ref()
            .and_then(|png| png.strip_prefix(out_dir).ok())
            .filter(|_| report.is_some())
            .map(|rel| format!("<img src=\"{}\" width=600>", escape(&rel.display().to_string())))
            .unwrap_or_default();
        rows.push_str(&format!("<tr><td>{name}</td>{cells}<td>{img}</td></tr>\n"));
    }
    format!(
        "<!doctype html>\n<html><head><meta charset=utf-8><title>rigmo batch</title>\n<style>body{{font-family:sans-serif}} td,th{{padding:4px 8px;border-bottom:1px solid #ddd;vertical-align:middle}} .failed{{color:#b00}}</style></head>\n<body><h1>rigmo batch: {} assets</h1>\n<p>E_RMS and max error: 1000 &times; distance / first-frame bounding-box diagonal; CD-L1 in the unit cube. Size: the first output format, ratio against raw float32 positions.</p>\n<table><tr><th>asset</th><th>N</th><th>T</th><th>bones</th><th>E_RMS</th><th>max</th><th>CD-L1</th><th>size</th><th>preview</th></tr>\n{rows}</table></body></html>\n",
        planned.len()
    )
}
