use crate::destinations::{self, Destination, Shape};
use clap::{Args, Parser, Subcommand, ValueEnum};
use glam::DVec3;
use rigmo::Rig;
use rigmo::{Progress, SolverConfig};
use rigmo_converter::readers::{self, ReadOptions};
use rigmo_converter::writers::{
    self, cache,
    gltf::{GltfOptions, WeightEncoding},
};
use rigmo_converter::{exit_code, report, AnimatedMesh, ConvertError, NetworkStart, Settings};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

const AFTER_HELP: &str = "\
Exit codes:
  0  success
  1  internal error (a bug; please report it)
  2  bad arguments (also: a written path that is an input file, or named twice)
  3  unreadable input (missing file, permission, I/O error)
  4  invalid input (malformed header, bad counts, NaN positions, mismatched topology)
  5  an output could not be written (nothing half-written is left behind;
     a missing or read-only folder is found before any work)
  6  batch: at least one input failed (the others were converted)
  7  an output needs a component that is not installed (usd-core for USD)";

/// rigmo turns vertex-cached mesh animation (PC2, MDD, OBJ folders, glTF morph animation,
/// Alembic) into a skinned mesh: K rigid bones with Gaussian extents, per-frame SE(3)
/// tracks and top-4 skinning weights, written as a standard skinned glTF 2.0 or UsdSkel
/// asset.
#[derive(Parser, Debug)]
#[command(name = "rigmo", version, after_help = AFTER_HELP)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Convert one cache to a skinned asset, or every asset below a folder (batch mode).
    ///
    /// The rig is found by the per-sequence solver: a start (by default the best of
    /// motion-aware clustering into rigid parts and the RigMo network's partition; see
    /// --init), then alternating closed-form weight (simplex least squares, at most
    /// --max-influences per vertex) and transform (weighted Procrustes) steps. The weights
    /// are then rounded to the file's encoding (--weights) and the transforms refitted to
    /// them, so the reported error is the file's.
    #[command(after_help = AFTER_HELP)]
    Convert(ConvertArgs),
    /// Print what a reader sees in a cache: vertices, frames, fps, bounding box, topology.
    #[command(after_help = AFTER_HELP)]
    Inspect(InspectArgs),
    /// Convert sequence folders (mesh.obj + anim.pc2, fps from meta.json when present) as
    /// convert does with the same --bones and --init, and print a table: N, T, bones
    /// asked/used, E_RMS, max error, Chamfer L1/L2, seconds per stage, peak memory. Nothing
    /// is written.
    #[command(after_help = AFTER_HELP)]
    Bench(BenchArgs),
    /// Rewrite an input as a plain cache, exactly as the reader sees it (no rig): a sequence
    /// folder (mesh.obj + anim.pc2 + meta.json with the fps) or an OBJ folder
    /// (frame_NNN.obj). Turns Alembic or glTF morph animation into files any DCC reads,
    /// and gives the truth a skinned result can be scored against.
    #[command(after_help = AFTER_HELP)]
    Cache(CacheArgs),
    /// Show the effective conversion settings: `rigmo config --print [--config FILE] [flags]`.
    #[command(after_help = AFTER_HELP)]
    Config(ConfigArgs),
    /// Train the RigMo network (self-supervised, on generated articulated figures plus any
    /// caches given with --data) and write its weights for `convert --init network`.
    #[command(after_help = AFTER_HELP)]
    Train(crate::train::TrainArgs),
    /// Train the Motion-DiT in a trained RigMo network's latent space (windows encoded
    /// once by the frozen VAE, random frame masks) for `rigmo generate`.
    #[command(name = "train-dit", after_help = AFTER_HELP)]
    TrainDit(crate::dit::TrainDitArgs),
    /// Generate motion for an input with the Motion-DiT: predict the frames after the
    /// observed ones (`--observe 0 --frames 10`) or in-between keys (`--observe 0,9`), and
    /// write a skinned asset like convert's (Gaussian bones from the RigMo network).
    #[command(after_help = AFTER_HELP)]
    Generate(crate::dit::GenerateArgs),
    /// Compare Motion-DiT weights with baselines: Chamfer L1/L2 on 1→1, 1→(T−1),
    /// continuation and in-betweening, on generated train/validation windows and on the
    /// sequences given. Prints markdown tables; writes nothing.
    #[command(name = "eval-dit", after_help = AFTER_HELP)]
    EvalDit(crate::dit::EvalDitArgs),
}

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq)]
pub enum CacheFormat {
    /// mesh.obj + anim.pc2 + meta.json.
    Sequence,
    /// One OBJ file per frame.
    ObjFolder,
}

#[derive(Args, Debug)]
pub struct CacheArgs {
    #[command(flatten)]
    pub input: InputArgs,
    /// Output folder (created if missing).
    #[arg(short, long = "output", value_name = "DIR")]
    pub output: PathBuf,
    #[arg(long, value_enum, default_value_t = CacheFormat::Sequence)]
    pub format: CacheFormat,
}

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Sequence folders, each holding mesh.obj and anim.pc2.
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    #[arg(long, default_value_t = rigmo::solver::DEFAULT_BONES)]
    pub bones: usize,
    /// Frame rate for folders without meta.json.
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
    /// Chamfer frames per sequence (evenly spaced; 0 = all).
    #[arg(long, default_value_t = 20)]
    pub chamfer_frames: usize,
    /// Solver initialisation, as `convert --init`.
    #[arg(long, default_value = "auto", value_parser = ["auto", "cluster", "network", "network-weights"])]
    pub init: String,
    /// Trained RigMo network weights for the network initialisations, as `convert --model`.
    #[arg(long, value_name = "MODEL.safetensors")]
    pub model: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct InputArgs {
    /// Input: a folder of per-frame .obj files, a .pc2 or .mdd cache (topology from --mesh
    /// or mesh.obj beside it), a .gltf/.glb with morph-target or skinned animation, or an Alembic
    /// (.abc, Ogawa) file with an animated PolyMesh.
    pub input: PathBuf,
    /// Topology (OBJ) for PC2/MDD caches. Default: mesh.obj next to the cache.
    #[arg(long, value_name = "REST.obj")]
    pub mesh: Option<PathBuf>,
    /// Frame rate of the cache. Default: the file's own (MDD times), else 30.
    #[arg(long, value_name = "F")]
    pub fps: Option<f64>,
    /// glTF input: index of the animation (clip) to sample. Default: the first one that
    /// drives morph weights.
    #[arg(long, value_name = "N")]
    pub animation: Option<usize>,
    /// Alembic input: the PolyMesh to read, by object path (e.g. /body/bodyShape). Default:
    /// the first PolyMesh whose points are animated.
    #[arg(long, value_name = "/a/b")]
    pub abc_path: Option<String>,
}

impl InputArgs {
    /// How to read the input, with `--fps` as given (a conversion's fps may come from
    /// `--config` instead: [`read_options`]).
    pub(crate) fn read_options(&self) -> ReadOptions {
        ReadOptions {
            mesh: self.mesh.clone(),
            fps: self.fps,
            animation: self.animation,
            abc_path: self.abc_path.clone(),
        }
    }
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum WeightsArg {
    U8,
    U16,
}

/// Settings flags, shared by `convert` and `config --print`. Each one overrides the
/// `--config` file, which overrides the defaults.
#[derive(Args, Debug, Default)]
pub struct SettingsArgs {
    /// Pipeline preset (TOML or JSON; schemas/config.schema.json). Flags override it.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Bones requested (K, at most 4096). Fewer are used only when more cannot lower the error. The default is the paper's K. More bones fit closer and the file carries a track per bone: against 32, 48 gave 0.45× the E_RMS in geometric mean over 10 shared sequences for 1.4× the time and .glb files 18-45% larger, and 64 gave 0.25× for 1.4× the time and files 36-89% larger (README). [default: 48]
    #[arg(long)]
    pub bones: Option<usize>,
    /// Influences per vertex (1-4). [default: 4]
    #[arg(long)]
    pub max_influences: Option<usize>,
    /// Maximum solver iterations, or auto: as many as 3e8 vertex-frame-iterations allow, from 100 to 1000 (1000 for a 300,000-vertex-frame sequence, 100 from 3,000,000 up). An iteration costs about 50-170 ns per vertex-frame on 2 cores; a whole convert, with its starts, bind-pose and stretch rounds, took 3-183 s on the 10 non-exact shared sequences (v0.25.1), and with v0.26.0's longer stretch bound 330 s on a 10,000-vertex soft body that kept gaining and about 180-215 s on caches of 41,154 and 40,000 vertices at the default 48 bones on the 2-core development machine (the report's seconds.solve_stages says where a solve's time went; see README). A mesh searched on a subsample (see --coarse-vertices) has one bound for the search and one for the full mesh, which auto gives twice the work (6e8). A start's solve stops earlier where moving bones has stopped paying (see --tolerance); the rest of the bound then goes to the starts set aside (see --restarts). [default: auto]
    #[arg(long, value_name = "N|auto")]
    pub iterations: Option<rigmo::Iterations>,
    /// When the solve stops: at a stall, E_RMS improving by less than this fraction for --patience iterations. Before that, a stall at 10× this moves the least useful bone to the region that holds the most error and the solve goes on (with 8 or more iterations left); each move that does not beat the pace of the descent before it sends the solve back to its best rig, divides the stall level by √10 (a move that gains nothing at all sets it to this level instead, as does each such move after it, so a solve whose moves all gain nothing moves bones to its bound) and sends the next move to the next-worst region. When the level falls below this, the solve stops if these moves did not improve its best rig, and starts them again from 10× if they did. The bind-pose rounds stop at it too, but auto gives them the level of a bound of at least 1000 iterations (1e-4 unless --iterations is higher) whatever the alternation's bound: a round swaps no bone and only descends, so a slow gain is still worth its round. auto: 0.1 / the iteration bound (1e-3 at 100 iterations, 1e-4 at 1000; after a coarse search, the 3e8 bound, not the full mesh's 6e8 one), so a solve with more iterations lets each bone layout settle longer before moving a bone. [default: auto]
    #[arg(long, value_name = "F|auto")]
    pub tolerance: Option<rigmo::Tolerance>,
    /// Iterations below --tolerance that make a stall. [default: 3]
    #[arg(long)]
    pub patience: Option<usize>,
    /// Seed for the cluster-splitting choices; the same seed gives the same bytes. Every seed gives its own clustering starts, and their rigs differ: over seeds 0-3, a shared sequence's worst E_RMS was 1.01-1.15× its best (morphsphere 1.68×), so where one asset matters, try a few and keep the best. [default: 0]
    #[arg(long)]
    pub seed: Option<u64>,
    /// Independent clustering initialisations tried: each runs a short pilot, then the better half runs four times as long, until one is left. If that one's solve ends before --iterations' bound, the starts set aside go on in turn (the last one dropped first) with the rest of the bound, and the best rig is kept. [default: 3]
    #[arg(long)]
    pub restarts: Option<usize>,
    /// Meshes with more than twice this many vertices are searched on this many first (spread by farthest point sampling; at least 16 per requested bone), and the whole mesh is refined from that rig (on five meshes of 8,640-40,000 vertices: 8-15% lower E_RMS in geometric mean, for 1.19-1.34× the time). The progress bar counts the coarse search and the refinement separately. 0 searches at full resolution. [default: 3000]
    #[arg(long, value_name = "N")]
    pub coarse_vertices: Option<usize>,
    /// Coarse searches run on that subsample, each from its own seed (the first --seed, the others hashes of it); the one that ends at the lowest E_RMS on the subsample is refined on the whole mesh. Against 1, over 24 solves of nine meshes of 8,640-41,154 vertices: E_RMS 0.976× in geometric mean (as low as 0.80×, as high as 1.07×) for 1.3-1.4× the time. 1 gives v0.14.0's bytes. [default: 2]
    #[arg(long, value_name = "N")]
    pub coarse_tries: Option<usize>,
    /// Each solver iteration first carries the bone tracks up to this many times their last step further (each bone about its weighted rest centroid), then solves weights and tracks from there; an iteration that ends worse is undone and the factor halved (each one that does not doubles it back). Against 0: E_RMS 0.88× in geometric mean over 10 shared sequences, 0.83× over five 8,000-40,000-vertex caches. 0 turns it off. [default: 1]
    #[arg(long, value_name = "FACTOR")]
    pub extrapolation: Option<f64>,
    /// After the alternation, rounds of moving each vertex's bind position to where its skinned trajectory best follows the input, then a transform step, with a weight step in every second round (the first, the third, ...), until a round gains less than --tolerance (auto: 1e-4) --patience times. The file's mesh is then that bind pose, not the first frame (the report's solver.rest.moved says how far it moved). 0 keeps the first frame as the bind pose; auto allows twice as many rounds as the alternation's iteration bound (a round with a weight step costs about one iteration, one without less). [default: auto]
    #[arg(long, value_name = "N|auto")]
    pub rest_iterations: Option<rigmo::Iterations>,
    /// Each bind-pose round first carries the tracks up to this many times their last round's step further, as --extrapolation does for the alternation; a round that ends worse is undone. Lower error, but the bind pose moves further from the first frame: against 0 on 10 shared sequences, E_RMS 0.95× in geometric mean for 1.05× the time, with the bind positions moved up to 1.5% of the diagonal instead of 0.25% (README). 0 keeps the rounds plain. [default: 0]
    #[arg(long, value_name = "FACTOR")]
    pub rest_extrapolation: Option<f64>,
    /// After the bind-pose rounds, rounds in which each bone's motion per frame may be any affine map (a stretch and shear as well as a rotation and translation; its singular values kept within 0.5..2), fitted with the bind pose moved on as in the bind-pose rounds (unless --rest-iterations is 0), with a weight step in every second round, until a round gains less than the bind-pose rounds' level --patience times. A bulge, a squash or a swelling morph that rigid bones can only blend gets a stretch. The files write a stretched bone's joint under a node of its own that carries the stretch (its scale: each value the product of two float16 numbers, which USD holds as two joints' half3 scales). A bone keeps its stretch only where it takes at least its share of the rig's numbers off the squared error (7 per frame against about 7 per vertex and 7 per bone and frame); the others, and bones that need none, stay rigid with no extra node. Against v0.23.0's stretch along fixed axes, on the 10 non-exact shared sequences: E_RMS 0.44× in geometric mean, for 1.35× the .glb and 1.47× the time (README). 0 keeps every bone rigid (SE(3) tracks only, v0.20.0's rigs); auto allows four times as many rounds as the bind-pose rounds (they keep gaining where the bind-pose rounds stop; most sequences stall first). [default: auto]
    #[arg(long, value_name = "N|auto")]
    pub scale_iterations: Option<rigmo::Iterations>,
    /// Each stretch round first carries the bones' affine tracks up to this many times their last round's step further (each bone's map along a straight line, and its weighted rest centroid), as --extrapolation does for the alternation; a round that ends worse is undone and the factor halved. The bind-pose step of these rounds charges for moving the bind pose off the first frame (an RMS move of 1% of the diagonal must take 10% off the error), so it stays near it where a move buys little. 0 keeps the rounds plain (README). [default: 1]
    #[arg(long, value_name = "FACTOR")]
    pub scale_extrapolation: Option<f64>,
    /// Whole solves with seeds --seed, --seed + 1, ..., up to 64; the rig that ends at the lowest error is kept and the report's solver.seed names its seed. Each try costs a whole solve: over the 10 non-exact shared sequences, 4 tries lowered E_RMS to 0.93× of one in geometric mean for 4× the time. [default: 1]
    #[arg(long)]
    pub tries: Option<usize>,
    /// Skin weight encoding (normalised integers in glTF; USD gets the same values). [default: u16]
    #[arg(long, value_enum)]
    pub weights: Option<WeightsArg>,
    /// Batch mode: formats written for each asset, comma-separated (glb, gltf, usda, usdc,
    /// usdz, pc2). [default: glb]
    #[arg(long, value_delimiter = ',')]
    pub formats: Option<Vec<String>>,
    /// Batch mode: assets converted at once. Output does not depend on it. [default: cores]
    #[arg(long)]
    pub jobs: Option<usize>,
    /// glTF: KHR_mesh_quantization (16-bit positions, 8-bit normals) and 16-bit rotation
    /// keys; adds less than 0.02 to E_RMS (0.006 at most on the golden cases; Blender imports it as other clients do).
    #[arg(long)]
    pub quantize: bool,
    /// Solver initialisation: auto (the clustering restarts and the RigMo network's
    /// partition are chosen among as --restarts describes); cluster (motion-aware
    /// clustering only); network (the network's bones split the mesh into parts, which
    /// motion-aware clustering and then the solver refine); network-weights (the
    /// network's top-4 Gaussian weights start the solver; with --iterations 0, the
    /// feed-forward rig). [default: auto]
    #[arg(long, value_parser = ["auto", "cluster", "network", "network-weights"])]
    pub init: Option<String>,
    /// Trained RigMo network weights (from `rigmo train`; MODEL.json beside them) for the
    /// network initialisations. [default: the shipped models/rigmo-cpu.safetensors,
    /// compiled into rigmo]
    #[arg(long, value_name = "MODEL.safetensors")]
    pub model: Option<PathBuf>,
}

impl SettingsArgs {
    /// Defaults, then the config file, then the flags.
    pub fn resolve(&self, fps: Option<f64>) -> Result<Settings, ConvertError> {
        let mut s = match &self.config {
            Some(p) => Settings::load(p)?,
            None => Settings::default(),
        };
        macro_rules! take {
            ($field:ident, $target:expr) => {
                if let Some(v) = self.$field.clone() {
                    $target = v;
                }
            };
        }
        take!(bones, s.solver.bones);
        take!(max_influences, s.solver.max_influences);
        take!(iterations, s.solver.iterations);
        take!(tolerance, s.solver.tolerance);
        take!(patience, s.solver.patience);
        take!(seed, s.solver.seed);
        take!(restarts, s.solver.restarts);
        take!(coarse_vertices, s.solver.coarse_vertices);
        take!(coarse_tries, s.solver.coarse_tries);
        take!(extrapolation, s.solver.extrapolation);
        take!(rest_iterations, s.solver.rest_iterations);
        take!(rest_extrapolation, s.solver.rest_extrapolation);
        take!(scale_iterations, s.solver.scale_iterations);
        take!(scale_extrapolation, s.solver.scale_extrapolation);
        take!(tries, s.solver.tries);
        take!(formats, s.formats);
        if let Some(w) = self.weights {
            s.weights = match w {
                WeightsArg::U8 => WeightEncoding::U8,
                WeightsArg::U16 => WeightEncoding::U16,
            };
        }
        if self.jobs.is_some() {
            s.jobs = self.jobs;
        }
        if self.quantize {
            s.quantize = true;
        }
        if let Some(i) = &self.init {
            s.init = i.clone();
        }
        if self.model.is_some() {
            s.model = self.model.clone();
        }
        if fps.is_some() {
            s.fps = fps;
        }
        s.check(self.config.as_deref().unwrap_or(Path::new("command line")))?;
        Ok(s)
    }
}

#[derive(Args, Debug)]
pub struct ConvertArgs {
    #[command(flatten)]
    pub input: InputArgs,
    /// Output file(s); the format follows the extension: .glb, .gltf (+ .bin beside it),
    /// .usda/.usdc/.usd/.usdz (UsdSkel, needs usd-core), .pc2 (the skinned reconstruction
    /// as a point cache), or a path without extension for an OBJ folder of the
    /// reconstruction. May be repeated. Batch mode (INPUT is a folder of assets): one
    /// output folder, mirrored from INPUT.
    #[arg(short, long = "output", value_name = "OUTPUT", required_unless_present = "deps")]
    pub outputs: Vec<PathBuf>,
    #[command(flatten)]
    pub settings: SettingsArgs,
    /// Worker threads for the solver (default: all cores). Output does not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Write a JSON report (schemas/report.schema.json): input with content hash, settings,
    /// bones, error, sizes, timings, peak memory. For a batch: every input, failed ones
    /// with their reason.
    #[arg(long, value_name = "REPORT.json")]
    pub report: Option<PathBuf>,
    /// Print the files the outputs depend on (Makefile depfile syntax) and exit.
    #[arg(long)]
    pub deps: bool,
    /// Render a PNG: rest mesh by dominant bone, the Gaussian bones, the error heat map at
    /// the worst frame (needs Python with pyvista: python3 -m pip install -r
    /// tools/requirements.txt).
    #[arg(long, value_name = "FILE.png")]
    pub preview: Option<PathBuf>,
    /// Batch mode: a preview PNG per asset and an index.html with a row per asset.
    #[arg(long)]
    pub previews: bool,
    /// Batch mode: convert even assets whose outputs are up to date.
    #[arg(long)]
    pub force: bool,
    /// Only errors on stderr (no progress, no log lines).
    #[arg(short, long, conflicts_with = "verbose")]
    pub quiet: bool,
    /// More log lines (per-stage timings, solver iterations).
    #[arg(short, long)]
    pub verbose: bool,
}

#[derive(Args, Debug)]
pub struct ConfigArgs {
    /// Print the effective settings (defaults, then --config, then flags) as TOML.
    #[arg(long, required = true)]
    pub print: bool,
    #[command(flatten)]
    pub settings: SettingsArgs,
    #[arg(long, value_name = "F")]
    pub fps: Option<f64>,
}

#[derive(Args, Debug)]
pub struct InspectArgs {
    #[command(flatten)]
    pub input: InputArgs,
}

pub fn run(cli: Cli) -> Result<i32, ConvertError> {
    match cli.command {
        Command::Convert(args) => run_convert(args),
        Command::Inspect(args) => run_inspect(args),
        Command::Bench(args) => run_bench(args),
        Command::Cache(args) => run_cache(args),
        Command::Train(args) => {
            init_logging(args.quiet, false);
            crate::train::run(args)
        }
        Command::TrainDit(args) => {
            init_logging(args.quiet, false);
            crate::dit::run_train(args)
        }
        Command::Generate(args) => {
            init_logging(args.quiet, false);
            crate::dit::run_generate(args)
        }
        Command::EvalDit(args) => {
            init_logging(false, false);
            crate::dit::run_eval(args)
        }
        Command::Config(args) => {
            print!("{}", args.settings.resolve(args.fps)?.to_toml());
            Ok(exit_code::OK)
        }
    }
}

fn run_bench(args: BenchArgs) -> Result<i32, ConvertError> {
    println!("| sequence | N | T | K asked/used | E_RMS | max err | CD-L1 | CD-L2 | read s | solve s | metrics s | peak MiB |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    let mut failed = 0;
    for dir in &args.dirs {
        let fps = std::fs::read(dir.join("meta.json"))
            .ok()
            .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
            .and_then(|v| v["fps"].as_f64())
            .unwrap_or(args.fps);
        let t0 = Instant::now();
        let mesh = match readers::read_input(
            &dir.join("anim.pc2"),
            &ReadOptions {
                mesh: None,
                animation: None,
                abc_path: None,
                fps: Some(fps),
            },
        ) {
            Ok(m) => m,
            Err(e) => {
                eprintln!("rigmo: error: {e}");
                failed += 1;
                continue;
            }
        };
        let read_s = t0.elapsed().as_secs_f64();
        // The settings `convert` would use with these flags, so the table matches its output.
        let settings = Settings {
            solver: SolverConfig {
                bones: args.bones,
                ..SolverConfig::default()
            },
            chamfer_frames: args.chamfer_frames,
            init: args.init.clone(),
            model: args.model.clone(),
            ..Settings::default()
        };
        let network = network_for(&settings)?;
        let solved = rigmo_converter::driver::convert_with(
            &mesh,
            &settings.convert_options(),
            network.as_ref().map(|(m, start)| (m.as_ref(), *start)),
            &mut |_| {},
        );
        let c = match solved {
            Ok(c) => c,
            Err(e) => {
                eprintln!("rigmo: error: {e}");
                failed += 1;
                continue;
            }
        };
        let m = &c.metrics;
        let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        println!(
            "| {name} | {} | {} | {}/{} | {:.4} | {:.3} | {:.3e} | {:.3e} | {:.3} | {:.3} | {:.3} | {:.0} |",
            mesh.vertices,
            mesh.frame_count(),
            args.bones,
            c.solve.bones_used,
            m.e_rms,
            m.max_error,
            m.chamfer_l1,
            m.chamfer_l2,
            read_s,
            c.seconds_solve,
            c.seconds_metrics,
            report::peak_memory_mib().unwrap_or(f64::NAN)
        );
    }
    Ok(if failed > 0 { exit_code::INVALID_INPUT } else { exit_code::OK })
}

/// The names `rigmo cache --format sequence` writes.
fn is_sequence_file(name: &str) -> bool {
    matches!(name, "mesh.obj" | "anim.pc2" | "meta.json")
}

fn run_cache(args: CacheArgs) -> Result<i32, ConvertError> {
    let writes = match args.format {
        CacheFormat::Sequence => is_sequence_file,
        CacheFormat::ObjFolder => destinations::is_frame_file,
    };
    let deps = readers::dependencies(&args.input.input, &args.input.read_options())?;
    destinations::check(
        &destinations::read_paths(&args.input.input, &deps),
        &[],
        &[Destination {
            path: args.output.clone(),
            option: "output",
            shape: Shape::Folder { writes },
        }],
    )?;
    let mesh = read(&args.input)?;
    let out = &args.output;
    std::fs::create_dir_all(out).map_err(|e| ConvertError::Write {
        path: out.clone(),
        message: e.to_string(),
    })?;
    match args.format {
        CacheFormat::Sequence => {
            writers::write_atomic(&out.join("mesh.obj"), cache::obj_text(mesh.rest(), &mesh.triangles).as_bytes())?;
            writers::write_atomic(&out.join("anim.pc2"), &cache::pc2_bytes(mesh.vertices, mesh.frames.clone()))?;
            let meta =
                serde_json::json!({"fps": mesh.fps, "source": mesh.source.path, "format": mesh.source.format, "name": mesh.source.name});
            let mut text = serde_json::to_vec_pretty(&meta).unwrap();
            text.push(b'\n');
            writers::write_atomic(&out.join("meta.json"), &text)?;
        }
        CacheFormat::ObjFolder => {
            write_obj_folder(out, &mesh.frames, mesh.vertices, &mesh.triangles)?;
        }
    }
    println!(
        "{}: {} vertices, {} frames at {} fps -> {}",
        mesh.source.path.display(),
        mesh.vertices,
        mesh.frame_count(),
        mesh.fps,
        out.display()
    );
    Ok(exit_code::OK)
}

/// Writes `frame_NNN.obj` files (zero-padded so every tool sorts them in order).
fn write_obj_folder(dir: &Path, frames: &[[f32; 3]], n: usize, triangles: &[[u32; 3]]) -> Result<usize, ConvertError> {
    std::fs::create_dir_all(dir).map_err(|e| ConvertError::Write {
        path: dir.to_path_buf(),
        message: e.to_string(),
    })?;
    let t_count = frames.len() / n.max(1);
    let digits = (t_count.max(1) as f64).log10().floor() as usize + 1;
    let mut total = 0;
    for t in 0..t_count {
        let text = cache::obj_text(&frames[t * n..(t + 1) * n], triangles);
        writers::write_atomic(&dir.join(format!("frame_{t:0digits$}.obj")), text.as_bytes())?;
        total += text.len();
    }
    Ok(total)
}

fn read(args: &InputArgs) -> Result<AnimatedMesh, ConvertError> {
    if let Some(f) = args.fps {
        if !(f.is_finite() && f > 0.0) {
            return Err(ConvertError::Rig {
                path: args.input.clone(),
                source: rigmo::RigError::InvalidOption {
                    name: "fps",
                    reason: "must be a positive number".into(),
                },
            });
        }
    }
    readers::read_input(&args.input, &args.read_options())
}

fn run_inspect(args: InspectArgs) -> Result<i32, ConvertError> {
    let mesh = read(&args.input)?;
    let (lo, hi) = rigmo::metrics::bbox(&mesh.rest().iter().map(rigmo_converter::driver::to_dvec).collect::<Vec<_>>());
    let graph_nodes = {
        let rest: Vec<glam::DVec3> = mesh.rest().iter().map(rigmo_converter::driver::to_dvec).collect();
        rigmo::geodesic::SurfaceGraph::new(
            &rest,
            &mesh.triangles,
            rigmo::geodesic::WELD_TOLERANCE_FRACTION * (hi - lo).length(),
        )
        .node_count()
    };
    let degenerate = mesh
        .triangles
        .iter()
        .filter(|t| t[0] == t[1] || t[1] == t[2] || t[0] == t[2])
        .count();
    let mut used = vec![false; mesh.vertices];
    for t in &mesh.triangles {
        for &v in t {
            used[v as usize] = true;
        }
    }
    let info = serde_json::json!({
        "path": mesh.source.path,
        "format": mesh.source.format,
        "name": mesh.source.name,
        "vertices": mesh.vertices,
        "triangles": mesh.triangles.len(),
        "frames": mesh.frame_count(),
        "fps": mesh.fps,
        "duration_s": (mesh.frame_count().saturating_sub(1)) as f64 / mesh.fps,
        "bbox_first_frame": {"min": [lo.x, lo.y, lo.z], "max": [hi.x, hi.y, hi.z], "diagonal": (hi - lo).length()},
        "topology": {
            "welded_vertices": graph_nodes,
            "unreferenced_vertices": used.iter().filter(|u| !**u).count(),
            "degenerate_triangles": degenerate,
        },
        "files": mesh.source.files,
        "warnings": mesh.source.warnings,
    });
    println!("{}", serde_json::to_string_pretty(&info).unwrap());
    Ok(exit_code::OK)
}

#[derive(Clone, Copy, PartialEq, Debug)]
pub(crate) enum OutputKind {
    Glb,
    Gltf,
    Pc2,
    ObjFolder,
    Usd,
}

pub(crate) fn output_kind(path: &Path) -> Result<OutputKind, ConvertError> {
    let ext = path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase());
    match ext.as_deref() {
        Some("glb") => Ok(OutputKind::Glb),
        Some("gltf") => Ok(OutputKind::Gltf),
        Some("pc2") => Ok(OutputKind::Pc2),
        None => Ok(OutputKind::ObjFolder),
        Some("usda" | "usdc" | "usdz" | "usd") => Ok(OutputKind::Usd),
        Some(other) => Err(bad_arg(
            path,
            &format!("unknown output extension '.{other}': use .glb, .gltf, .usda, .usdc, .usdz, .pc2 or a folder path"),
        )),
    }
}

pub(crate) fn bad_arg(path: &Path, reason: &str) -> ConvertError {
    ConvertError::Rig {
        path: path.to_path_buf(),
        source: rigmo::RigError::InvalidOption {
            name: "output",
            reason: reason.to_string(),
        },
    }
}

/// The shipped RigMo network (`models/rigmo-cpu.safetensors` and its config), compiled
/// into the binary so the default initialisation needs no file at run time.
const SHIPPED_WEIGHTS: &[u8] = include_bytes!("../../models/rigmo-cpu.safetensors");
const SHIPPED_CONFIG: &[u8] = include_bytes!("../../models/rigmo-cpu.json");

/// The network and how it starts the solver, for the settings' `init` (none for cluster).
fn network_for(settings: &Settings) -> Result<Option<(std::sync::Arc<rigmo::network::RigMoVae>, NetworkStart)>, ConvertError> {
    match settings.network_start() {
        Some(start) => Ok(Some((cached_network(settings.model.as_deref())?, start))),
        None => Ok(None),
    }
}

/// [`network_or_shipped`], loaded once per process and model: a batch converts every
/// asset with the same weights, so it loads (and checks) them once. Failures are not
/// kept, so each asset that needs a broken model reports the error itself.
fn cached_network(path: Option<&Path>) -> Result<std::sync::Arc<rigmo::network::RigMoVae>, ConvertError> {
    type Cache = std::sync::Mutex<Vec<(Option<PathBuf>, std::sync::Arc<rigmo::network::RigMoVae>)>>;
    static LOADED: std::sync::OnceLock<Cache> = std::sync::OnceLock::new();
    let cache = LOADED.get_or_init(Default::default);
    let key = path.map(Path::to_path_buf);
    if let Some((_, model)) = cache.lock().unwrap_or_else(|e| e.into_inner()).iter().find(|(k, _)| *k == key) {
        return Ok(model.clone());
    }
    let model = std::sync::Arc::new(network_or_shipped(path)?);
    cache.lock().unwrap_or_else(|e| e.into_inner()).push((key, model.clone()));
    Ok(model)
}

/// `path`'s network, or the shipped one for `None`.
pub(crate) fn network_or_shipped(path: Option<&Path>) -> Result<rigmo::network::RigMoVae, ConvertError> {
    if let Some(p) = path {
        return load_network(p);
    }
    let shipped = Path::new("models/rigmo-cpu.safetensors (compiled in)");
    let cfg: rigmo::network::Config = serde_json::from_slice(SHIPPED_CONFIG).map_err(|e| ConvertError::Parse {
        path: shipped.to_path_buf(),
        line: e.line(),
        message: e.to_string(),
    })?;
    rigmo::network::infer::load_from_bytes(SHIPPED_WEIGHTS, &cfg).map_err(|source| ConvertError::Rig {
        path: shipped.to_path_buf(),
        source,
    })
}

/// Loads `rigmo train` weights and the config stored beside them (`MODEL.json`).
pub(crate) fn load_network(path: &Path) -> Result<rigmo::network::RigMoVae, ConvertError> {
    let cfg_path = path.with_extension("json");
    let text = std::fs::read(&cfg_path).map_err(|e| ConvertError::io(&cfg_path, e))?;
    let cfg: rigmo::network::Config = serde_json::from_slice(&text).map_err(|e| ConvertError::Parse {
        path: cfg_path.clone(),
        line: e.line(),
        message: e.to_string(),
    })?;
    rigmo::network::infer::load(path, &cfg).map_err(|source| ConvertError::Rig {
        path: path.to_path_buf(),
        source,
    })
}

/// Logs go to stderr through `tracing`; stdout carries only results.
fn init_logging(quiet: bool, verbose: bool) {
    let level = if quiet {
        tracing::Level::ERROR
    } else if verbose {
        tracing::Level::DEBUG
    } else {
        tracing::Level::INFO
    };
    let _ = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_max_level(level)
        .without_time()
        .with_target(false)
        .with_ansi(std::io::stderr().is_terminal())
        .try_init();
}

pub(crate) fn read_options(input: &InputArgs, settings: &Settings) -> ReadOptions {
    ReadOptions {
        mesh: input.mesh.clone(),
        fps: settings.fps,
        animation: input.animation,
        abc_path: input.abc_path.clone(),
    }
}

/// A folder is a batch when it is not itself one asset (an OBJ folder, or a folder with
/// one cache and its mesh).
pub(crate) fn is_batch(input: &Path) -> bool {
    input.is_dir()
        && !matches!(readers::cache_in_folder(input), Ok(Some(_)))
        && readers::objseq::frame_files(input).map(|f| f.is_empty()).unwrap_or(true)
}

/// Every file a conversion of `input` reads: the input's own files and, with
/// `--init network`, the model and its config. What `--deps` prints and the content hash
/// covers.
pub(crate) fn input_files(input: &Path, read_opts: &ReadOptions, settings: &Settings) -> Result<Vec<PathBuf>, ConvertError> {
    let mut files = readers::dependencies(input, read_opts)?;
    if let (Some(model), Some(_)) = (&settings.model, settings.network_start()) {
        files.push(model.clone());
        files.push(model.with_extension("json"));
    }
    Ok(files)
}

/// Makefile depfile syntax: `out1 out2: dep1 dep2` (spaces in names escaped).
pub(crate) fn depfile_line(outputs: &[PathBuf], deps: &[PathBuf]) -> String {
    let esc = |p: &PathBuf| p.display().to_string().replace(' ', "\\ ");
    format!(
        "{}: {}",
        outputs.iter().map(esc).collect::<Vec<_>>().join(" "),
        deps.iter().map(esc).collect::<Vec<_>>().join(" ")
    )
}

/// The output kinds, by extension; fails before any work where one cannot be written at
/// all (usd-core missing).
pub(crate) fn check_outputs(outputs: &[PathBuf]) -> Result<Vec<OutputKind>, ConvertError> {
    let kinds: Vec<OutputKind> = outputs.iter().map(|p| output_kind(p)).collect::<Result<_, _>>()?;
    if let Some(i) = kinds.iter().position(|k| *k == OutputKind::Usd) {
        writers::usd::check_available(&outputs[i])?;
    }
    Ok(kinds)
}

/// Every path a conversion writes: its outputs (a `.gltf` with the `.bin` beside it, an OBJ
/// folder as the frame files it holds), then `--report` and `--preview`.
pub(crate) fn conversion_destinations(
    outputs: &[PathBuf],
    kinds: &[OutputKind],
    report: Option<&Path>,
    preview: Option<&Path>,
) -> Vec<Destination> {
    let mut all: Vec<Destination> = Vec::new();
    for (path, kind) in outputs.iter().zip(kinds) {
        match kind {
            OutputKind::ObjFolder => all.push(Destination {
                path: path.clone(),
                option: "output",
                shape: Shape::Folder {
                    writes: destinations::is_frame_file,
                },
            }),
            OutputKind::Gltf => {
                all.push(Destination::file(path, "output"));
                all.push(Destination::file(&path.with_extension("bin"), "output"));
            }
            _ => all.push(Destination::file(path, "output")),
        }
    }
    all.extend(report.map(|p| Destination::file(p, "report")));
    all.extend(preview.map(|p| Destination::file(p, "preview")));
    all
}

/// Reads, solves, writes every output, and returns the report. `progress` sees the solver.
#[allow(clippy::too_many_arguments)] // One call site per mode (single, batch); a struct would only rename them.
pub(crate) fn convert_asset(
    input: &Path,
    read_opts: &ReadOptions,
    outputs: &[PathBuf],
    kinds: &[OutputKind],
    settings: &Settings,
    hash: &str,
    preview: Option<&Path>,
    progress: &mut dyn FnMut(Progress),
) -> Result<serde_json::Value, ConvertError> {
    let t0 = Instant::now();
    let mesh = readers::read_input(input, read_opts)?;
    let seconds_read = t0.elapsed().as_secs_f64();
    tracing::debug!(
        "{} ({}): {} vertices, {} frames at {} fps, read in {seconds_read:.3} s",
        mesh.source.path.display(),
        mesh.source.format,
        mesh.vertices,
        mesh.frame_count(),
        mesh.fps
    );
    for w in &mesh.source.warnings {
        tracing::warn!("{}: {w}", mesh.source.path.display());
    }
    let network = network_for(settings)?;
    let converted = rigmo_converter::driver::convert_with(
        &mesh,
        &settings.convert_options(),
        network.as_ref().map(|(model, start)| (model.as_ref(), *start)),
        progress,
    )?;
    let stages = &converted.solve.seconds;
    tracing::debug!(
        "solved in {:.3} s: search {:.3} s, bind-pose rounds {:.3} s, stretch rounds {:.3} s, weight quantization {:.3} s",
        converted.seconds_solve,
        stages.search,
        stages.bind_pose,
        stages.stretch,
        converted.seconds_quantize
    );
    let t1 = Instant::now();
    let gltf_opts = GltfOptions {
        weights: settings.weights,
        generator: format!("rigmo {}", env!("CARGO_PKG_VERSION")),
        quantize: settings.quantize,
    };
    let mut written = Vec::new();
    for (path, kind) in outputs.iter().zip(kinds) {
        let bytes = write_output(path, *kind, &mesh, &converted.rest, &converted.rig, &gltf_opts)?;
        let format = match kind {
            OutputKind::ObjFolder => "obj-folder".to_string(),
            _ => path
                .extension()
                .map(|e| e.to_string_lossy().to_ascii_lowercase())
                .unwrap_or_default(),
        };
        written.push(report::OutputInfo {
            path: path.clone(),
            format,
            bytes: bytes as u64,
        });
    }
    if let Some(png) = preview {
        let data = writers::preview::build(&mesh, &converted.rest, &converted.rig);
        render_preview(&data, png)?;
        written.push(report::OutputInfo {
            path: png.to_path_buf(),
            format: "png".into(),
            bytes: std::fs::metadata(png).map(|m| m.len()).unwrap_or(0),
        });
    }
    let timings = report::Timings {
        read: seconds_read,
        solve: converted.seconds_solve,
        metrics: converted.seconds_metrics,
        write: t1.elapsed().as_secs_f64(),
    };
    Ok(report::asset_report(
        &mesh,
        settings,
        &converted,
        &written,
        hash,
        &timings,
        report::peak_memory_mib(),
    ))
}

pub(crate) fn summary_line(r: &serde_json::Value) -> String {
    format!(
        "{}: {} bones ({} requested), E_RMS {:.4}, max {:.3}, {} iterations, {:.2} s",
        r["input"]["path"].as_str().unwrap_or("?"),
        r["bones"]["used"],
        r["bones"]["requested"],
        r["metrics"]["e_rms"].as_f64().unwrap_or(f64::NAN),
        r["metrics"]["max_error"].as_f64().unwrap_or(f64::NAN),
        r["solver"]["iterations"],
        r["seconds"]["solve"].as_f64().unwrap_or(f64::NAN)
    )
}

/// The Python that renders previews: `RIGMO_PYTHON`, else the active virtual
/// environment's, else `python3` on PATH.
fn preview_python() -> PathBuf {
    if let Some(p) = std::env::var_os("RIGMO_PYTHON") {
        return PathBuf::from(p);
    }
    if let Some(v) = std::env::var_os("VIRTUAL_ENV") {
        return Path::new(&v).join("bin/python");
    }
    PathBuf::from("python3")
}

pub(crate) fn check_preview_available(png: &Path) -> Result<(), ConvertError> {
    let py = preview_python();
    let ok = std::process::Command::new(&py)
        .args(["-c", "import pyvista, matplotlib, numpy"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if ok {
        Ok(())
    } else {
        Err(ConvertError::MissingDependency {
            path: png.to_path_buf(),
            message: format!(
                "previews need Python with pyvista ({} could not import it): run `{} -m pip install -r tools/requirements.txt` (or pip install pyvista), or set RIGMO_PYTHON",
                py.display(),
                py.display()
            ),
        })
    }
}

/// Writes the preview data to a temporary JSON file, runs the embedded script, and renames
/// the PNG into place.
pub(crate) fn render_preview(data: &serde_json::Value, png: &Path) -> Result<(), ConvertError> {
    use std::io::Write;
    let werr = |message: String| ConvertError::Write {
        path: png.to_path_buf(),
        message,
    };
    let dir = writers::parent_dir(png);
    let stem = png.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp_json = dir.join(format!(".{stem}.tmp-{}.json", std::process::id()));
    let tmp_png = dir.join(format!(".{stem}.tmp-{}.png", std::process::id()));
    writers::write_atomic(&tmp_json, &serde_json::to_vec(data).unwrap())?;
    let result = (|| {
        let mut child = std::process::Command::new(preview_python())
            .arg("-")
            .arg(&tmp_json)
            .arg(&tmp_png)
            .stdin(std::process::Stdio::piped())
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .map_err(|e| werr(format!("cannot run {}: {e}", preview_python().display())))?;
        child
            .stdin
            .take()
            .unwrap()
            .write_all(writers::preview::PREVIEW_PY.as_bytes())
            .map_err(|e| werr(e.to_string()))?;
        let out = child.wait_with_output().map_err(|e| werr(e.to_string()))?;
        if !out.status.success() || !tmp_png.is_file() {
            let err = String::from_utf8_lossy(&out.stderr);
            let last: Vec<&str> = err.lines().rev().take(3).collect();
            return Err(werr(format!(
                "the preview script failed: {}",
                last.into_iter().rev().collect::<Vec<_>>().join(" | ")
            )));
        }
        std::fs::rename(&tmp_png, png).map_err(|e| werr(e.to_string()))
    })();
    let _ = std::fs::remove_file(&tmp_json);
    let _ = std::fs::remove_file(&tmp_png);
    result
}

/// A progress bar on stderr when it is a terminal and not `--quiet`; hidden otherwise.
pub(crate) fn progress_bar(quiet: bool, len: u64) -> indicatif::ProgressBar {
    if quiet || !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{spinner} [{bar:30}] {pos}/{len} {msg}")
            .unwrap()
            .progress_chars("=> "),
    );
    bar
}

fn run_convert(args: ConvertArgs) -> Result<i32, ConvertError> {
    init_logging(args.quiet, args.verbose);
    let settings = args.settings.resolve(args.input.fps)?;
    if let Some(n) = args.threads {
        let _ = rayon::ThreadPoolBuilder::new().num_threads(n.max(1)).build_global();
    }
    if is_batch(&args.input.input) {
        return crate::batch::run(&args, &settings);
    }
    let read_opts = read_options(&args.input, &settings);
    let deps = input_files(&args.input.input, &read_opts, &settings)?;
    if args.deps {
        println!("{}", depfile_line(&args.outputs, &deps));
        return Ok(exit_code::OK);
    }
    let kinds = check_outputs(&args.outputs)?;
    destinations::check(
        &destinations::read_paths(&args.input.input, &deps),
        &[],
        &conversion_destinations(&args.outputs, &kinds, args.report.as_deref(), args.preview.as_deref()),
    )?;
    if let Some(png) = &args.preview {
        check_preview_available(png)?;
    }
    let hash = report::content_hash(&deps, &settings)?;
    // The bar's length is set again from the solver's own bound at its first iteration.
    let bar = progress_bar(
        args.quiet,
        match settings.solver.iterations {
            rigmo::Iterations::Fixed(n) => n,
            rigmo::Iterations::Auto => rigmo::solver::AUTO_ITERATIONS_MIN,
        } as u64,
    );
    // With --tries above 1, every message names the solve it belongs to, and with more
    // than one coarse search, a coarse iteration names its search.
    let mut try_label = String::new();
    let mut coarse_label = (String::new(), 0usize);
    let mut progress = |p: Progress| match p {
        Progress::Try { index, of, seed } => {
            try_label = format!("try {index}/{of} (seed {seed}): ");
            coarse_label = (String::new(), 0);
            bar.set_position(0);
            bar.set_message(format!("{try_label}starting"));
        }
        Progress::CoarseSearch { index, of, vertices } => {
            coarse_label = (format!("coarse search {index}/{of}: "), vertices);
            bar.set_position(0);
            bar.set_message(format!("{try_label}{}starting", coarse_label.0));
        }
        Progress::Clustering { clusters, target } => bar.set_message(format!("{try_label}clustering {clusters}/{target} parts")),
        Progress::Iteration {
            iteration,
            of,
            e_rms,
            vertices,
        } => {
            // A coarse search and the full-mesh refinement after it each count from 1.
            bar.set_length(of as u64);
            bar.set_position(iteration as u64);
            let coarse = if vertices == coarse_label.1 { coarse_label.0.as_str() } else { "" };
            bar.set_message(format!("{try_label}{coarse}solving on {vertices} vertices, E_RMS {e_rms:.4}"));
        }
        Progress::BindPose { round, of, e_rms } => {
            bar.set_length(of as u64);
            bar.set_position(round as u64);
            bar.set_message(format!("{try_label}bind pose, E_RMS {e_rms:.4}"));
        }
        Progress::Scale { round, of, e_rms } => {
            bar.set_length(of as u64);
            bar.set_position(round as u64);
            bar.set_message(format!("{try_label}bone scales, E_RMS {e_rms:.4}"));
        }
    };
    let result = convert_asset(
        &args.input.input,
        &read_opts,
        &args.outputs,
        &kinds,
        &settings,
        &hash,
        args.preview.as_deref(),
        &mut progress,
    );
    bar.finish_and_clear();
    let value = result?;
    println!("{}", summary_line(&value));
    if let Some(path) = &args.report {
        writers::write_atomic(path, &report::to_bytes(&value))?;
    }
    Ok(exit_code::OK)
}

pub(crate) fn write_output(
    path: &Path,
    kind: OutputKind,
    mesh: &AnimatedMesh,
    rest: &[DVec3],
    rig: &Rig,
    opts: &GltfOptions,
) -> Result<usize, ConvertError> {
    match kind {
        OutputKind::Glb => {
            let bytes = writers::gltf::write_glb(mesh, rest, rig, opts);
            writers::write_atomic(path, &bytes)?;
            Ok(bytes.len())
        }
        OutputKind::Gltf => {
            let bin_path = path.with_extension("bin");
            let bin_name = bin_path.file_name().unwrap().to_string_lossy().to_string();
            let (json, bin) = writers::gltf::write_gltf_separate(mesh, rest, rig, opts, &bin_name);
            writers::write_atomic(&bin_path, &bin)?;
            writers::write_atomic(path, &json)?;
            Ok(json.len() + bin.len())
        }
        OutputKind::Usd => {
            let scene = writers::usd::build(
                mesh,
                rest,
                rig,
                &writers::usd::UsdOptions {
                    weights: opts.weights,
                    generator: opts.generator.clone(),
                },
            );
            Ok(writers::usd::write_usd(path, &scene)? as usize)
        }
        OutputKind::Pc2 => {
            let bytes = cache::pc2_bytes(mesh.vertices, cache::reconstruct(rest, rig));
            writers::write_atomic(path, &bytes)?;
            Ok(bytes.len())
        }
        OutputKind::ObjFolder => write_obj_folder(path, &cache::reconstruct(rest, rig), mesh.vertices, &mesh.triangles),
    }
}

#[cfg(test)]
mod tests {
    use super::Cli;
    use clap::CommandFactory;

    /// Every subcommand's long flags are unique (clap's own checks, `debug_assert`, only
    /// run in debug builds; a flattened argument group can repeat a flag unnoticed).
    #[test]
    fn command_line_definition_is_consistent() {
        fn check(cmd: &clap::Command) {
            let mut seen = std::collections::HashSet::new();
            for a in cmd.get_arguments() {
                if let Some(long) = a.get_long() {
                    assert!(seen.insert(long), "{}: --{long} is defined twice", cmd.get_name());
                }
            }
            cmd.get_subcommands().for_each(check);
        }
        let cli = Cli::command();
        cli.clone().debug_assert();
        check(&cli);
    }
}
