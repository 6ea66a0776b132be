//! `rigmo train-dit`, `rigmo generate` and `rigmo eval-dit`: the Motion-DiT from the
//! command line. Training and evaluation data are windows encoded once by the frozen
//! RigMo-VAE; generation reads any input the converter reads and writes the same skinned
//! glTF/USD outputs as `convert`.

use crate::commands::{check_outputs, conversion_destinations, load_network, progress_bar, write_output, InputArgs};
use crate::train::{append_log, last_logged_step, open_log, save_weights};
use clap::Args;
use glam::DVec3;
use rigmo::dit::generate::{generate_animation, generate_latents, prepare, world_tracks, GenerateOptions, Prepared};
use rigmo::dit::latents::{encode_windows, latent_scales, LatentWindow};
use rigmo::dit::train::{batch_losses, new_dit, DitTrainConfig, DitTrainer};
use rigmo::dit::{DitConfig, MotionDit, Variant};
use rigmo::math::Rigid;
use rigmo::metrics::{chamfer_frame, chamfer_normalisation};
use rigmo::network::data::{generate_sequence_at, prepare_window, Rng, Surface, Window, DEFAULT_MAX_PARTS};
use rigmo::network::infer::influences_from_bones;
use rigmo::network::RigMoVae;
use rigmo::skinning::Influences;
use rigmo::Rig;
use rigmo_converter::readers::{self, ReadOptions};
use rigmo_converter::writers::gltf::GltfOptions;
use rigmo_converter::writers::{self, cache};
use rigmo_converter::{exit_code, AnimatedMesh, ConvertError};
use std::path::{Path, PathBuf};
use std::time::Instant;

const DEFAULT_VAE: &str = "models/rigmo-cpu.safetensors";
const DEFAULT_DIT: &str = "models/rigmo-dit-cpu.safetensors";

fn bad(name: &'static str, reason: String) -> ConvertError {
    ConvertError::Rig {
        path: PathBuf::from("command line"),
        source: rigmo::RigError::InvalidOption { name, reason },
    }
}

fn candle(what: &'static str) -> impl Fn(candle_core::Error) -> ConvertError {
    move |e| bad(what, e.to_string())
}

/// Loads DiT weights and the config stored beside them (`DIT.json`), for `vae`.
pub(crate) fn load_dit(path: &Path, vae: &RigMoVae) -> Result<MotionDit, ConvertError> {
    let cfg_path = path.with_extension("json");
    let text = std::fs::read(&cfg_path).map_err(|e| ConvertError::io(&cfg_path, e))?;
    let cfg: DitConfig = serde_json::from_slice(&text).map_err(|e| ConvertError::Parse {
        path: cfg_path.clone(),
        line: e.line(),
        message: e.to_string(),
    })?;
    let (dit, mut varmap) = new_dit(&cfg, vae, 0, &candle_core::Device::Cpu).map_err(candle("dit"))?;
    varmap.load(path).map_err(|e| {
        bad(
            "dit",
            format!(
                "{}: {e} (weights for another configuration, or a DiT trained on another VAE?)",
                path.display()
            ),
        )
    })?;
    Ok(dit)
}

/// Generated windows of the VAE's size, at tempos log-uniform in [1/32, 1] (from slow,
/// capture-like motion to the generator's fastest); the same seed gives the same windows.
fn generated_windows(vae: &RigMoVae, count: usize, seed: u64) -> Vec<Window> {
    let cfg = &vae.cfg;
    let mut rng = Rng::new(seed);
    let mut tempo_rng = Rng::new(seed ^ 0x7e3d_0000);
    (0..count)
        .map(|_| {
            let tempo = (tempo_rng.uniform() * 32f64.ln()).exp() / 32.0;
            prepare_window(
                &generate_sequence_at(&mut rng, cfg.points, cfg.frames, tempo, DEFAULT_MAX_PARTS),
                cfg.points,
                Surface::Points,
                cfg,
            )
            .0
        })
        .collect()
}

// ---------------------------------------------------------------------------------------
// train-dit

#[derive(Args, Debug)]
pub struct TrainDitArgs {
    /// DiT size: cpu, tiny or paper.
    #[arg(long, default_value = "cpu")]
    pub config: String,
    /// Conditioning: full, latent-rig (rig tokens only) or no-frame-condition.
    #[arg(long, default_value = "full")]
    pub variant: String,
    /// The frozen RigMo-VAE whose latent space the DiT works in (its .json beside it).
    #[arg(long, value_name = "MODEL.safetensors", default_value = DEFAULT_VAE)]
    pub vae: PathBuf,
    /// Caches to take training windows from besides the generated figures, 16 windows
    /// each (inputs with at least the VAE's window of frames; meshes under its point count
    /// are subdivided).
    #[arg(long, value_name = "DIR")]
    pub data: Vec<PathBuf>,
    /// Output weights; DIT.json (config) and DIT.log.jsonl (losses) go beside it.
    #[arg(long, value_name = "DIT.safetensors")]
    pub out: PathBuf,
    #[arg(long, default_value_t = 2000)]
    pub steps: usize,
    #[arg(long, default_value_t = 16)]
    pub batch: usize,
    #[arg(long, default_value_t = 1e-4)]
    pub lr: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Generated training windows (encoded once by the VAE).
    #[arg(long, default_value_t = 2048)]
    pub windows: usize,
    /// Generated validation windows (another seed, never trained on).
    #[arg(long, default_value_t = 64)]
    pub validation: usize,
    #[arg(long, default_value_t = 250)]
    pub checkpoint_every: usize,
    /// Continue a run from the weights at --out and the last step in its log.
    #[arg(long)]
    pub resume: bool,
    #[arg(short, long)]
    pub quiet: bool,
}

/// The seed validation windows are drawn with, far from any training seed.
const VALIDATION_SEED: u64 = 0x7a11_da7e;

/// `per_cache` windows at random starts of every cache under `dirs`. Meshes under the
/// VAE's point count are subdivided; a point cloud that small would not batch with the
/// generated windows, so it is skipped.
fn read_cache_windows(dirs: &[PathBuf], vae: &RigMoVae, rng: &mut Rng, per_cache: usize) -> Result<Vec<Window>, ConvertError> {
    let cfg = &vae.cfg;
    let mut out = Vec::new();
    for mesh in crate::train::read_caches(dirs, cfg.frames)? {
        let n = mesh.vertices;
        for _ in 0..per_cache {
            let start = (rng.uniform() * (mesh.frame_count() - cfg.frames + 1) as f64) as usize;
            let w = prepare_window(
                &mesh.frames[start * n..(start + cfg.frames) * n],
                n,
                Surface::Mesh(&mesh.triangles),
                cfg,
            )
            .0;
            if w.points < cfg.points {
                tracing::warn!(
                    "{}: {n} vertices and no triangles to subdivide, fewer than {}; skipped",
                    mesh.source.path.display(),
                    cfg.points
                );
                break;
            }
            out.push(w);
        }
    }
    Ok(out)
}

/// Loss on fixed validation windows, with masks, steps and noise drawn from a fixed seed.
fn validation_loss(tr: &DitTrainer, vae: &RigMoVae, data: &[LatentWindow]) -> candle_core::Result<f64> {
    let mut rng = Rng::new(17);
    let mut total = 0.0;
    for chunk in data.chunks(16) {
        let refs: Vec<&LatentWindow> = chunk.iter().collect();
        let out = batch_losses(&tr.model, vae, &tr.schedule, tr.cfg.loss_weights, &refs, &mut rng)?;
        total += out.total.to_scalar::<f32>()? as f64 * chunk.len() as f64;
    }
    Ok(total / data.len().max(1) as f64)
}

pub fn run_train(args: TrainDitArgs) -> Result<i32, ConvertError> {
    let mut cfg = DitConfig::by_name(&args.config).ok_or_else(|| bad("config", format!("'{}': use cpu, tiny or paper", args.config)))?;
    cfg.variant = Variant::by_name(&args.variant)
        .ok_or_else(|| bad("variant", format!("'{}': use full, latent-rig or no-frame-condition", args.variant)))?;
    if args.steps == 0 || args.batch == 0 || args.windows == 0 {
        return Err(bad("steps", "steps, batch and windows must be at least 1".into()));
    }
    crate::destinations::check_writable(&args.out, crate::destinations::Shape::File)?;
    let vae = load_network(&args.vae)?;
    let dev = candle_core::Device::Cpu;
    let started = Instant::now();
    let mut windows = generated_windows(&vae, args.windows, args.seed);
    let mut rng = Rng::new(args.seed ^ 0xcace);
    windows.extend(read_cache_windows(&args.data, &vae, &mut rng, 16)?);
    let data = encode_windows(&vae, &windows, 16, &dev).map_err(candle("encode"))?;
    let validation =
        encode_windows(&vae, &generated_windows(&vae, args.validation, VALIDATION_SEED), 16, &dev).map_err(candle("encode"))?;
    let (ls, rs) = latent_scales(&data).map_err(candle("encode"))?;
    cfg.latent_scale_local = ls;
    cfg.latent_scale_root = rs;
    tracing::info!(
        "encoded {} training and {} validation windows in {:.1} s (latent RMS local {ls:.4}, root {rs:.4})",
        data.len(),
        validation.len(),
        started.elapsed().as_secs_f64()
    );
    let tcfg = DitTrainConfig {
        steps: args.steps,
        batch: args.batch,
        lr: args.lr,
        warmup: (args.steps / 40).max(1),
        seed: args.seed,
        ..DitTrainConfig::default()
    };
    let mut tr = DitTrainer::new(&cfg, tcfg, &vae, &dev).map_err(candle("training"))?;
    let log_path = args.out.with_extension("log.jsonl");
    let first_step = if args.resume {
        let done = last_logged_step(&log_path)?;
        tr.resume(&args.out, done)
            .map_err(|e| bad("resume", format!("{}: {e}", args.out.display())))?;
        done
    } else {
        0
    };
    let mut log = open_log(&log_path, args.resume)?;
    writers::write_atomic(&args.out.with_extension("json"), &serde_json::to_vec_pretty(&cfg).unwrap())?;
    let save = |tr: &DitTrainer| save_weights(&args.out, |tmp| tr.save(tmp).map_err(candle("save")));
    let bar = progress_bar(args.quiet, args.steps as u64);
    let mut pick = Rng::new(args.seed.wrapping_add(first_step as u64).wrapping_add(99));
    let t0 = Instant::now();
    for step in first_step..args.steps {
        let refs: Vec<&LatentWindow> = (0..args.batch)
            .map(|_| &data[(pick.uniform() * data.len() as f64) as usize % data.len()])
            .collect();
        let l = tr.step(&vae, &refs).map_err(candle("training"))?;
        let rate = (step + 1 - first_step) as f64 / t0.elapsed().as_secs_f64().max(1e-9);
        bar.set_position(step as u64 + 1);
        bar.set_message(format!("loss {:.3e}  {rate:.2} steps/s", l.loss));
        let mut entry = serde_json::json!({
            "step": l.step, "loss": l.loss, "latent": l.latent, "rotation": l.rotation,
            "translation": l.translation, "vertex": l.vertex, "lr": l.lr, "seconds": t0.elapsed().as_secs_f64()
        });
        if (step + 1) % args.checkpoint_every == 0 || step + 1 == args.steps {
            let v = validation_loss(&tr, &vae, &validation).map_err(candle("validation"))?;
            entry["val_loss"] = serde_json::json!(v);
            save(&tr)?;
            tracing::info!("step {}: loss {:.4e}, validation loss {v:.4e}, {rate:.2} steps/s", l.step, l.loss);
        }
        append_log(&mut log, &log_path, &entry)?;
    }
    bar.finish_and_clear();
    println!(
        "trained {} steps of the {} Motion-DiT ({}) in {:.0} s -> {}",
        args.steps - first_step,
        args.config,
        args.variant,
        t0.elapsed().as_secs_f64(),
        args.out.display()
    );
    Ok(exit_code::OK)
}

// ---------------------------------------------------------------------------------------
// generate

#[derive(Args, Debug)]
pub struct GenerateArgs {
    #[command(flatten)]
    pub input: InputArgs,
    /// Outputs, as for convert: .glb, .gltf, .usda/.usdc/.usd/.usdz, .pc2, or a folder
    /// ending in / for OBJ frames.
    #[arg(short, long = "output", value_name = "OUT", required = true)]
    pub outputs: Vec<PathBuf>,
    /// Frames of the input that are observed (comma-separated, must include 0, the rest
    /// pose the rig is built from). `0`: predict the frames after it; `0,9`: in-between.
    #[arg(long, value_delimiter = ',', default_value = "0")]
    pub observe: Vec<usize>,
    /// Length of the output animation in frames, observed ones included. Up to the VAE's
    /// window (10 for the shipped model) it is made in one window; a longer one window by
    /// window, each observing the last --context frames made so far.
    #[arg(long, default_value_t = 10)]
    pub frames: usize,
    /// Frames each window after the first observes from the animation made so far
    /// (1 to the window minus 1); the window's other frames are new.
    #[arg(long, default_value_t = DEFAULT_CONTEXT)]
    pub context: usize,
    /// DDIM sampling steps.
    #[arg(long, default_value_t = 20)]
    pub steps: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, value_name = "DIT.safetensors", default_value = DEFAULT_DIT)]
    pub dit: PathBuf,
    #[arg(long, value_name = "MODEL.safetensors", default_value = DEFAULT_VAE)]
    pub vae: PathBuf,
    #[arg(short, long)]
    pub quiet: bool,
}

/// Frames a later window observes from the one before, unless --context says otherwise.
pub const DEFAULT_CONTEXT: usize = 4;

/// Longest animation `generate` makes: at about 0.7 s a window of 6 new frames here,
/// 10,000 frames take about 20 minutes, and the tracks stay small.
pub const MAX_GENERATE_FRAMES: usize = 10_000;

/// Checks observed frames and the context against the window and the input; returns the
/// observed frames sorted.
fn check_observed(
    observe: &[usize],
    frames: usize,
    context: usize,
    window: usize,
    input_frames: usize,
) -> Result<Vec<usize>, ConvertError> {
    let mut obs = observe.to_vec();
    obs.sort_unstable();
    obs.dedup();
    if frames < 2 {
        return Err(bad("frames", format!("{frames}: generate at least 2 frames")));
    }
    if frames > MAX_GENERATE_FRAMES {
        return Err(bad("frames", format!("{frames}: generate at most {MAX_GENERATE_FRAMES} frames")));
    }
    if frames > window && (context == 0 || context >= window) {
        return Err(bad(
            "context",
            format!(
                "{context}: a window of {window} frames observes 1 to {} frames of the one before",
                window - 1
            ),
        ));
    }
    if obs.first() != Some(&0) {
        return Err(bad("observe", "frame 0 must be observed: the rig is built from it".into()));
    }
    if let Some(&last) = obs.last() {
        if last >= frames {
            return Err(bad("observe", format!("frame {last} is outside the {frames} output frames")));
        }
        if last >= input_frames {
            return Err(bad("observe", format!("frame {last}: the input has {input_frames} frames")));
        }
    }
    if obs.len() >= frames {
        return Err(bad("observe", "every frame is observed; nothing to generate".into()));
    }
    Ok(obs)
}

/// A rig over `frames` frames from world tracks of the whole window; `influences` are the
/// prepared bones' on the full mesh (`influences_from_bones`).
fn rig_from_tracks(prepared: &Prepared, influences: &[Influences], root: &[Rigid], world: &[Rigid], frames: usize) -> Rig {
    let k = prepared.bones.len();
    Rig::from_world_tracks(
        prepared.bones.clone(),
        influences.to_vec(),
        root[..frames].to_vec(),
        &world[..frames * k],
    )
}

pub fn run_generate(args: GenerateArgs) -> Result<i32, ConvertError> {
    let kinds = check_outputs(&args.outputs)?;
    let read_opts = args.input.read_options();
    let mut inputs = crate::destinations::read_paths(&args.input.input, &readers::dependencies(&args.input.input, &read_opts)?);
    inputs.extend([args.dit.clone(), args.vae.clone()]);
    crate::destinations::check(&inputs, &[], &conversion_destinations(&args.outputs, &kinds, None, None))?;
    let mesh = readers::read_input(&args.input.input, &read_opts)?;
    mesh.validate()?;
    let vae = load_network(&args.vae)?;
    let dit = load_dit(&args.dit, &vae)?;
    let observed = check_observed(&args.observe, args.frames, args.context, vae.cfg.frames, mesh.frame_count())?;
    let t0 = Instant::now();
    let n = mesh.vertices;
    let opts = GenerateOptions {
        frames: args.frames,
        context: args.context,
        steps: args.steps,
        seed: args.seed,
    };
    let bar = progress_bar(
        args.quiet,
        rigmo::dit::generate::window_starts(args.frames, vae.cfg.frames, args.context).len() as u64,
    );
    bar.set_message("windows");
    let generation = generate_animation(
        &vae,
        &dit,
        &mesh.frames,
        n,
        Surface::Mesh(&mesh.triangles),
        &observed,
        opts,
        &mut |done, _| bar.set_position(done as u64),
    )
    .map_err(candle("generate"))?;
    bar.finish_and_clear();
    let rig = generation.rig;
    let rest: Vec<DVec3> = mesh.rest().iter().map(rigmo_converter::driver::to_dvec).collect();
    let seconds = t0.elapsed().as_secs_f64();
    let out_frames: Vec<[f32; 3]> = cache::reconstruct(&rest, &rig);
    let out_mesh = AnimatedMesh {
        frames: out_frames,
        triangles: mesh.triangles.clone(),
        vertices: n,
        fps: mesh.fps,
        source: mesh.source.clone(),
    };
    let opts = GltfOptions {
        weights: rigmo_converter::settings::Settings::default().weights,
        generator: format!("rigmo {} generate", env!("CARGO_PKG_VERSION")),
        quantize: false,
    };
    for (path, kind) in args.outputs.iter().zip(&kinds) {
        write_output(path, *kind, &out_mesh, &rest, &rig, &opts)?;
    }
    let obs: Vec<String> = observed.iter().map(|o| o.to_string()).collect();
    let mut line = format!(
        "{}: {} frames (observed {}) with {} bones, {} DDIM steps, {seconds:.2} s",
        mesh.source.path.display(),
        args.frames,
        obs.join(","),
        rig.used_bones(),
        args.steps
    );
    if generation.starts.len() > 1 {
        let worst = generation.refit_errors.iter().copied().fold(0.0, f64::max);
        line.push_str(&format!(
            "; {} windows (context {}), worst refit {:.2e} of the diagonal",
            generation.starts.len(),
            args.context,
            worst
        ));
    }
    // When the input has the frames that were generated, say how close they came.
    if mesh.frame_count() >= args.frames {
        let scored: Vec<usize> = (0..args.frames).filter(|f| !observed.contains(f)).collect();
        let (l1, l2) = chamfer_against(&mesh, &rest, &rig, &scored);
        line.push_str(&format!("; against the input's frames: CD-L1 {:.3e}, CD-L2 {:.3e}", l1, l2));
    }
    println!("{line}");
    Ok(exit_code::OK)
}

/// Mean Chamfer (L1, L2) of the rig against `mesh` over `frames`, in the unit cube of
/// the first frame.
fn chamfer_against(mesh: &AnimatedMesh, rest: &[DVec3], rig: &Rig, frames: &[usize]) -> (f64, f64) {
    let (centre, inv) = chamfer_normalisation(rest);
    let (mut l1, mut l2) = (0.0, 0.0);
    for &f in frames {
        let truth: Vec<DVec3> = mesh
            .frame(f)
            .iter()
            .map(|p| (rigmo_converter::driver::to_dvec(p) - centre) * inv)
            .collect();
        let recon: Vec<DVec3> = rig.deform(rest, f).iter().map(|p| (*p - centre) * inv).collect();
        let (a, b) = chamfer_frame(&truth, &recon);
        l1 += a;
        l2 += b;
    }
    let c = frames.len().max(1) as f64;
    (l1 / c, l2 / c)
}

// ---------------------------------------------------------------------------------------
// eval-dit

#[derive(Args, Debug)]
pub struct EvalDitArgs {
    /// DiT weights to compare (one per variant); each row of the table is one.
    #[arg(long, value_name = "DIT.safetensors", required = true)]
    pub dit: Vec<PathBuf>,
    #[arg(long, value_name = "MODEL.safetensors", default_value = DEFAULT_VAE)]
    pub vae: PathBuf,
    /// Sequences to evaluate besides the generated sets (windows from frame 0, 40, 80, …).
    pub inputs: Vec<PathBuf>,
    /// Windows per sequence at most.
    #[arg(long, default_value_t = 4)]
    pub windows_per_input: usize,
    /// Generated windows: the first N of the training set (same seed as train-dit) and
    /// N validation windows.
    #[arg(long, default_value_t = 32)]
    pub generated: usize,
    /// The training seed the DiTs were trained with (for the train split).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, default_value_t = 20)]
    pub steps: usize,
}

/// (name, observed frames, scored frames) for a window of `t` frames.
fn tasks(t: usize) -> Vec<(String, Vec<usize>, Vec<usize>)> {
    let last = t - 1;
    vec![
        ("1→1".into(), vec![0], vec![1]),
        (format!("1→{last}"), vec![0], (1..t).collect()),
        (format!("2→{}", last - 1), vec![0, 1], (2..t).collect()),
        (format!("in-between 0,{last}"), vec![0, last], (1..last).collect()),
    ]
}

/// Slerp/lerp of two rigid motions at u (u > 1 extrapolates at constant velocity).
fn blend(a: &Rigid, b: &Rigid, u: f64) -> Rigid {
    let (qa, qb) = (a.quat(), b.quat());
    let mut rel = qb * qa.inverse();
    // The short way round: q and −q are one rotation.
    if rel.w < 0.0 {
        rel = -rel;
    }
    let (axis, angle) = rel.to_axis_angle();
    let q = glam::DQuat::from_axis_angle(axis, angle * u) * qa;
    Rigid::from_quat_trans(q, a.trans + (b.trans - a.trans) * u)
}

/// Baseline tracks from the observed frames' tracks only: hold the last observed pose
/// (`linear` false) or interpolate between observed frames and extrapolate after the last
/// two at constant velocity (`linear` true).
fn baseline_tracks(root: &[Rigid], world: &[Rigid], k: usize, observed: &[usize], linear: bool) -> (Vec<Rigid>, Vec<Rigid>) {
    let t = root.len();
    let mut r = Vec::with_capacity(t);
    let mut w = Vec::with_capacity(t * k);
    for f in 0..t {
        let before = *observed.iter().rev().find(|&&o| o <= f).unwrap();
        let after = observed.iter().find(|&&o| o >= f).copied();
        let (a, b, u) = match (linear, after) {
            (true, Some(a)) if a != before => (before, a, (f - before) as f64 / (a - before) as f64),
            (true, None) if observed.len() >= 2 => {
                let p = observed[observed.len() - 2];
                (p, before, (f - p) as f64 / (before - p) as f64)
            }
            _ => (before, before, 0.0),
        };
        r.push(blend(&root[a], &root[b], u));
        for j in 0..k {
            w.push(blend(&world[a * k + j], &world[b * k + j], u));
        }
    }
    (r, w)
}

struct Case {
    mesh: AnimatedMesh,
    split: &'static str,
}

fn generated_case(w: &Window, split: &'static str) -> Case {
    let n = w.points;
    Case {
        mesh: AnimatedMesh {
            frames: w.frames.clone(),
            triangles: Vec::new(),
            vertices: n,
            fps: 30.0,
            source: rigmo_converter::ir::SourceInfo {
                path: PathBuf::from("generated"),
                format: "generated".into(),
                name: None,
                up_axis: None,
                files: Vec::new(),
                warnings: Vec::new(),
            },
        },
        split,
    }
}

#[derive(Default)]
struct Stat {
    l1: Vec<f64>,
    l2: Vec<f64>,
}

impl Stat {
    fn cell(&self) -> String {
        let ms = |v: &[f64]| {
            let m = v.iter().sum::<f64>() / v.len().max(1) as f64;
            let s = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len().max(1) as f64).sqrt();
            (m * 100.0, s * 100.0)
        };
        let (a, sa) = ms(&self.l1);
        let (b, sb) = ms(&self.l2);
        format!("{a:.2}±{sa:.2} / {b:.2}±{sb:.2}")
    }
}

pub fn run_eval(args: EvalDitArgs) -> Result<i32, ConvertError> {
    let vae = load_network(&args.vae)?;
    let t = vae.cfg.frames;
    let dits: Vec<(String, MotionDit)> = args
        .dit
        .iter()
        .map(|p| {
            let d = load_dit(p, &vae)?;
            let name = format!(
                "DiT {} ({})",
                serde_json::to_value(d.cfg.variant).unwrap().as_str().unwrap_or("?"),
                p.file_stem().unwrap().to_string_lossy()
            );
            Ok((name, d))
        })
        .collect::<Result<_, ConvertError>>()?;
    let mut cases: Vec<Case> = Vec::new();
    for w in generated_windows(&vae, args.generated, args.seed) {
        cases.push(generated_case(&w, "train (generated)"));
    }
    for w in generated_windows(&vae, args.generated, VALIDATION_SEED) {
        cases.push(generated_case(&w, "val (generated)"));
    }
    for input in &args.inputs {
        let mesh = readers::read_input(input, &ReadOptions::default())?;
        let n = mesh.vertices;
        let starts: Vec<usize> = (0..args.windows_per_input)
            .map(|i| i * 40)
            .filter(|s| s + t <= mesh.frame_count())
            .collect();
        for s in starts {
            let mut m = mesh.clone();
            m.frames = mesh.frames[s * n..(s + t) * n].to_vec();
            cases.push(Case {
                mesh: m,
                split: "shared (held out)",
            });
        }
    }
    let task_list = tasks(t);
    let splits = ["train (generated)", "val (generated)", "shared (held out)"];
    let mut rows: Vec<String> = vec![
        "repeat observed pose".into(),
        "linear bone tracks".into(),
        "VAE reconstruction (all frames seen)".into(),
    ];
    rows.extend(dits.iter().map(|(n, _)| n.clone()));
    // stats[row][task][split]
    let mut stats: Vec<Vec<Vec<Stat>>> = (0..rows.len())
        .map(|_| {
            (0..task_list.len())
                .map(|_| (0..splits.len()).map(|_| Stat::default()).collect())
                .collect()
        })
        .collect();
    let mut sample_seconds = vec![0.0; dits.len()];
    let mut samples = 0usize;
    let bar = progress_bar(false, cases.len() as u64);
    for case in &cases {
        let si = splits.iter().position(|s| *s == case.split).unwrap();
        let n = case.mesh.vertices;
        let rest: Vec<DVec3> = case.mesh.rest().iter().map(rigmo_converter::driver::to_dvec).collect();
        // Upper bound: the VAE's own reconstruction with every frame seen.
        let all: Vec<usize> = (0..t).collect();
        let full = prepare(&vae, &case.mesh.frames, n, Surface::Mesh(&case.mesh.triangles), &all).map_err(candle("eval"))?;
        let (fr, fw) = world_tracks(&vae, &full, &full.latents).map_err(candle("eval"))?;
        let recon_rig = rig_from_tracks(&full, &influences_from_bones(&rest, &full.bones, 4), &fr, &fw, t);
        for (ti, (_, observed, scored)) in task_list.iter().enumerate() {
            let push = |stats: &mut Vec<Vec<Vec<Stat>>>, row: usize, rig: &Rig| {
                let (l1, l2) = chamfer_against(&case.mesh, &rest, rig, scored);
                stats[row][ti][si].l1.push(l1);
                stats[row][ti][si].l2.push(l2);
            };
            let prepared = prepare(&vae, &case.mesh.frames, n, Surface::Mesh(&case.mesh.triangles), observed).map_err(candle("eval"))?;
            let (root, world) = world_tracks(&vae, &prepared, &prepared.latents).map_err(candle("eval"))?;
            let k = prepared.bones.len();
            let influences = influences_from_bones(&rest, &prepared.bones, 4);
            for (row, linear) in [(0, false), (1, true)] {
                let (r, w) = baseline_tracks(&root, &world, k, observed, linear);
                push(&mut stats, row, &rig_from_tracks(&prepared, &influences, &r, &w, t));
            }
            push(&mut stats, 2, &recon_rig);
            for (di, (_, dit)) in dits.iter().enumerate() {
                let s0 = Instant::now();
                let lat = generate_latents(dit, &prepared, args.steps, 0).map_err(candle("eval"))?;
                sample_seconds[di] += s0.elapsed().as_secs_f64();
                let (r, w) = world_tracks(&vae, &prepared, &lat).map_err(candle("eval"))?;
                push(&mut stats, 3 + di, &rig_from_tracks(&prepared, &influences, &r, &w, t));
            }
            samples += 1;
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    println!(
        "Chamfer L1 / L2 (×1e-2, unit cube of each window's first frame), mean ± std over windows; {} DDIM steps.\n",
        args.steps
    );
    for (si, split) in splits.iter().enumerate() {
        let count = cases.iter().filter(|c| c.split == *split).count();
        if count == 0 {
            continue;
        }
        println!("### {split}: {count} windows of {t} frames\n");
        println!(
            "| method | {} |",
            task_list.iter().map(|t| t.0.clone()).collect::<Vec<_>>().join(" | ")
        );
        println!("|---|{}", "---|".repeat(task_list.len()));
        for (ri, row) in rows.iter().enumerate() {
            println!(
                "| {row} | {} |",
                (0..task_list.len())
                    .map(|ti| stats[ri][ti][si].cell())
                    .collect::<Vec<_>>()
                    .join(" | ")
            );
        }
        println!();
    }
    for (di, (name, _)) in dits.iter().enumerate() {
        println!(
            "{name}: {:.3} s per sample ({} samples)",
            sample_seconds[di] / samples.max(1) as f64,
            samples
        );
    }
    Ok(exit_code::OK)
}
