//! `rigmo train`: trains the RigMo network on generated articulated figures, optionally
//! mixed with caches from disk, and writes EMA weights (safetensors) plus their config
//! (`.json`) and a loss log (JSON lines).

use crate::commands::progress_bar;
use clap::Args;
use rigmo::network::data::{
    generate_sequence, generate_sequence_at, prepare_window, Rng, Surface, Window, DEFAULT_MAX_PARTS, MAX_PARTS_LIMIT,
};
use rigmo::network::train::{evaluate, TrainConfig, Trainer};
use rigmo::network::Config;
use rigmo_converter::readers::{self, ReadOptions};
use rigmo_converter::{exit_code, writers, AnimatedMesh, ConvertError};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Network size: cpu, tiny or paper.
    #[arg(long, default_value = "cpu")]
    pub config: String,
    /// Window length T in frames, instead of the config's (the motion branch's frame
    /// embedding has T-1 rows; tools/extend_window.py lengthens saved weights to resume).
    #[arg(long, value_name = "T")]
    pub frames: Option<usize>,
    /// Caches to train on besides the generated figures (any input rigmo reads, or
    /// folders of them); windows of the config's frame count at random starts.
    #[arg(long, value_name = "DIR")]
    pub data: Vec<PathBuf>,
    /// Output weights; MODEL.json (config) and MODEL.log.jsonl (losses) go beside it.
    #[arg(long, value_name = "MODEL.safetensors")]
    pub out: PathBuf,
    #[arg(long, default_value_t = 2000)]
    pub steps: usize,
    #[arg(long, default_value_t = 4)]
    pub batch: usize,
    #[arg(long, default_value_t = 3e-4)]
    pub lr: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write the EMA weights every this many steps (a run killed midway keeps them).
    #[arg(long, default_value_t = 250)]
    pub checkpoint_every: usize,
    /// Continue a run: start from the weights at --out and the last step in its log, and
    /// append to the log (--steps is the total, not the number of new steps).
    #[arg(long)]
    pub resume: bool,
    /// Slowest generated motion, as a fraction of the generator's own clock (at 1 each
    /// joint makes 0.5-3 cycles per window; 30 fps captures move far less). Each generated
    /// figure's tempo is drawn log-uniformly in [TEMPO_MIN, 1].
    #[arg(long, default_value_t = 1.0, value_name = "TEMPO_MIN")]
    pub tempo_min: f64,
    /// Frames of a --data window are every s-th frame of the cache, s drawn uniformly in
    /// 1..=MAX_STRIDE (as far as the cache is long enough), so slow captures also show the
    /// network larger motion.
    #[arg(long, default_value_t = 1, value_name = "MAX_STRIDE")]
    pub max_stride: usize,
    /// Most capsules of a generated training figure (each has 2..=MAX_PARTS, uniformly);
    /// the validation figures keep the default, so logs stay comparable.
    #[arg(long, default_value_t = DEFAULT_MAX_PARTS, value_name = "MAX_PARTS")]
    pub max_parts: usize,
    /// Generated validation windows (a fixed seed, never trained on).
    #[arg(long, default_value_t = 16)]
    pub validation: usize,
    #[arg(short, long)]
    pub quiet: bool,
}

fn bad(name: &'static str, reason: String) -> ConvertError {
    ConvertError::Rig {
        path: PathBuf::from("command line"),
        source: rigmo::RigError::InvalidOption { name, reason },
    }
}

/// Every input under `dirs` (assets of folders, or the paths themselves) with at least
/// `frames` frames; shorter ones are skipped with a warning.
pub(crate) fn read_caches(dirs: &[PathBuf], frames: usize) -> Result<Vec<AnimatedMesh>, ConvertError> {
    let mut out = Vec::new();
    for d in dirs {
        let assets = if crate::commands::is_batch(d) {
            readers::discover_assets(d, None)?.into_iter().map(|a| a.input).collect()
        } else {
            vec![d.clone()]
        };
        for a in assets {
            let m = readers::read_input(&a, &ReadOptions::default())?;
            if m.frame_count() >= frames {
                out.push(m);
            } else {
                tracing::warn!(
                    "{}: {} frames, fewer than the window of {frames}; skipped",
                    a.display(),
                    m.frame_count()
                );
            }
        }
    }
    Ok(out)
}

/// The highest step in a training log (JSON lines with a "step"), 0 for none.
pub(crate) fn last_logged_step(log_path: &Path) -> Result<usize, ConvertError> {
    Ok(std::fs::read_to_string(log_path)
        .map_err(|e| ConvertError::io(log_path, e))?
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter_map(|v| v["step"].as_u64())
        .max()
        .unwrap_or(0) as usize)
}

/// The loss log, appended to when resuming, else started afresh.
pub(crate) fn open_log(log_path: &Path, resume: bool) -> Result<std::fs::File, ConvertError> {
    std::fs::OpenOptions::new()
        .create(true)
        .append(resume)
        .write(true)
        .truncate(!resume)
        .open(log_path)
        .map_err(|e| ConvertError::Write {
            path: log_path.to_path_buf(),
            message: e.to_string(),
        })
}

pub(crate) fn append_log(log: &mut std::fs::File, log_path: &Path, entry: &serde_json::Value) -> Result<(), ConvertError> {
    writeln!(log, "{entry}").map_err(|e| ConvertError::Write {
        path: log_path.to_path_buf(),
        message: e.to_string(),
    })
}

/// Writes weights through `write` to a temporary name beside `out`, then renames, so a
/// run killed mid-save leaves the last checkpoint whole.
pub(crate) fn save_weights(out: &Path, write: impl FnOnce(&Path) -> Result<(), ConvertError>) -> Result<(), ConvertError> {
    let tmp = out.with_extension("tmp.safetensors");
    write(&tmp)?;
    std::fs::rename(&tmp, out).map_err(|e| ConvertError::Write {
        path: out.to_path_buf(),
        message: e.to_string(),
    })
}

pub fn run(args: TrainArgs) -> Result<i32, ConvertError> {
    let mut cfg = Config::by_name(&args.config).ok_or_else(|| bad("config", format!("'{}': use cpu, tiny or paper", args.config)))?;
    if let Some(t) = args.frames {
        if t < 2 {
            return Err(bad("frames", format!("{t}: a window needs at least 2 frames")));
        }
        cfg.frames = t;
    }
    if args.steps == 0 || args.batch == 0 {
        return Err(bad("steps", "steps and batch must be at least 1".into()));
    }
    if !(args.tempo_min > 0.0 && args.tempo_min <= 1.0) {
        return Err(bad("tempo-min", format!("{}: must be in (0, 1]", args.tempo_min)));
    }
    if args.max_stride == 0 {
        return Err(bad("max-stride", "must be at least 1".into()));
    }
    if !(2..=MAX_PARTS_LIMIT).contains(&args.max_parts) {
        return Err(bad("max-parts", format!("{}: must be in 2..={MAX_PARTS_LIMIT}", args.max_parts)));
    }
    // Hours of training should not end at the first checkpoint over a missing folder.
    crate::destinations::check_writable(&args.out, crate::destinations::Shape::File)?;
    let caches = read_caches(&args.data, cfg.frames)?;
    let tcfg = TrainConfig {
        steps: args.steps,
        batch: args.batch,
        lr: args.lr,
        warmup: (args.steps / 20).max(1),
        seed: args.seed,
        ..TrainConfig::default()
    };
    let dev = candle_core::Device::Cpu;
    let ce = |e: candle_core::Error| bad("training", e.to_string());
    let mut trainer = Trainer::new(&cfg, tcfg.clone(), &dev).map_err(ce)?;
    let log_path = args.out.with_extension("log.jsonl");
    let first_step = if args.resume {
        let done = last_logged_step(&log_path)?;
        trainer
            .resume(&args.out, done)
            .map_err(|e| bad("resume", format!("{}: {e}", args.out.display())))?;
        done
    } else {
        0
    };
    // A resumed run draws different windows from a fresh one of the same seed.
    let mut rng = Rng::new(args.seed.wrapping_add(first_step as u64));
    let mut val_rng = Rng::new(args.seed.wrapping_add(1_000_003));
    let validation: Vec<Window> = (0..args.validation)
        .map(|_| {
            prepare_window(
                &generate_sequence(&mut val_rng, cfg.points, cfg.frames),
                cfg.points,
                Surface::Points,
                &cfg,
            )
            .0
        })
        .collect();
    let generated = |rng: &mut Rng| -> Window {
        // Log-uniform, so slow and fast motion are equally represented; at 1 nothing is
        // drawn, so runs from before the option reproduce.
        let tempo = if args.tempo_min < 1.0 {
            args.tempo_min.powf(rng.uniform())
        } else {
            1.0
        };
        prepare_window(
            &generate_sequence_at(rng, cfg.points, cfg.frames, tempo, args.max_parts),
            cfg.points,
            Surface::Points,
            &cfg,
        )
        .0
    };
    let sample = |rng: &mut Rng| -> Window {
        if caches.is_empty() || rng.uniform() >= 0.5 {
            return generated(rng);
        }
        let m = &caches[(rng.uniform() * caches.len() as f64) as usize % caches.len()];
        let n = m.vertices;
        let longest = ((m.frame_count() - 1) / (cfg.frames - 1)).max(1);
        let stride = 1 + (rng.uniform() * args.max_stride.min(longest) as f64) as usize;
        let span = (cfg.frames - 1) * stride + 1;
        let start = (rng.uniform() * (m.frame_count() - span + 1) as f64) as usize;
        let frames: Vec<[f32; 3]> = (0..cfg.frames)
            .flat_map(|f| {
                let t = start + f * stride;
                m.frames[t * n..(t + 1) * n].iter().copied()
            })
            .collect();
        let (w, _, _) = prepare_window(&frames, n, Surface::Mesh(&m.triangles), &cfg);
        if w.points < cfg.points {
            // A point cloud under the encoder size (meshes are subdivided) would not batch
            // with the other windows, so a generated figure takes its place.
            return generated(rng);
        }
        w
    };
    let mut log = open_log(&log_path, args.resume)?;
    let cfg_json = serde_json::to_vec_pretty(&cfg).unwrap();
    writers::write_atomic(&args.out.with_extension("json"), &cfg_json)?;
    let bar = progress_bar(args.quiet, args.steps as u64);
    let started = Instant::now();
    let save = |trainer: &Trainer| save_weights(&args.out, |tmp| trainer.save_ema(tmp).map_err(ce));
    for step in first_step..args.steps {
        let windows: Vec<Window> = (0..args.batch).map(|_| sample(&mut rng)).collect();
        let l = trainer.step(&windows).map_err(ce)?;
        let rate = (step + 1 - first_step) as f64 / started.elapsed().as_secs_f64().max(1e-9);
        bar.set_position(step as u64 + 1);
        bar.set_message(format!("loss {:.3e}  {rate:.2} steps/s", l.loss));
        let mut entry = serde_json::json!({"step": l.step, "loss": l.loss, "mse": l.mse, "kl": l.kl, "lr": l.lr, "seconds": started.elapsed().as_secs_f64()});
        let last = step + 1 == args.steps;
        if (step + 1) % args.checkpoint_every == 0 || last {
            let v = evaluate(&trainer.model, &validation, &dev).map_err(ce)?;
            entry["val_mse"] = serde_json::json!(v);
            save(&trainer)?;
            tracing::info!("step {}: loss {:.4e}, validation MSE {v:.4e}, {rate:.2} steps/s", l.step, l.loss);
        }
        append_log(&mut log, &log_path, &entry)?;
    }
    bar.finish_and_clear();
    println!(
        "trained {} steps of the {} network in {:.0} s -> {} (config {}, log {})",
        args.steps,
        args.config,
        started.elapsed().as_secs_f64(),
        args.out.display(),
        args.out.with_extension("json").display(),
        log_path.display()
    );
    Ok(exit_code::OK)
}
