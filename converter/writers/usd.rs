//! USD with UsdSkel (`.usda`, `.usdc`, `.usd`, `.usdz`), authored by OpenUSD's own Python
//! bindings (PyPI `usd-core`) through pyo3.
//!
//! Scene layout (the same rig as the glTF writer, joint for joint):
//! - `/<Name>`: `SkelRoot`, the default prim. Stage: upAxis Y, metersPerUnit 1 (caches
//!   carry no units; glTF's metres are assumed), time codes 0..T-1 at the sequence fps.
//! - `/<Name>/Skeleton`: joints `root`, then per bone `root/bone_000`, or for a stretched
//!   bone `root/bone_000_stretch`, `.../bone_000_fine` and `.../bone_000_fine/bone_000`
//!   (parents before children, as UsdSkel orders them; the glTF file lists the stretch
//!   nodes last and has no fine ones); bind transforms (world) are identity for the root
//!   and a translation to the Gaussian centre for a bone and its stretch and fine joints;
//!   rest transforms are the same, joint-local.
//! - `/<Name>/Skeleton/Animation`: `SkelAnimation` with one translation and rotation
//!   sample per joint per frame (the glTF file's keys: root = T_root(t), bone =
//!   T_k,local(t) · T(c_k), split over the two joints where it stretches), and a scale
//!   sample per joint per frame where some bone stretches (a stretch's singular values,
//!   each the product of two float16 values, which half3 holds exactly: the stretch joint
//!   scales by one and the fine joint, which otherwise stays at its parent, by the other;
//!   1 elsewhere), else unit scales authored once.
//! - `/<Name>/Mesh`: the rest mesh (triangles, vertex normals, extent) with
//!   `SkelBindingAPI`: jointIndices/jointWeights primvars (vertex interpolation,
//!   elementSize 4, the glTF file's quantised weights) and an identity geomBindTransform.

use super::gltf::{joint_tracks, skin_slots, vec_f32, vertex_normals, WeightEncoding};
use crate::ir::AnimatedMesh;
use crate::ConvertError;
use glam::DVec3;
use rigmo::{Rig, Rigid};
use std::path::{Path, PathBuf};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UsdFormat {
    /// Text layer.
    Usda,
    /// Binary crate layer (`.usdc`, and `.usd`, whose default is crate).
    Usdc,
    /// A zip package holding one `.usdc` layer.
    Usdz,
}

impl UsdFormat {
    pub fn from_path(path: &Path) -> Option<UsdFormat> {
        match path.extension()?.to_string_lossy().to_ascii_lowercase().as_str() {
            "usda" => Some(UsdFormat::Usda),
            "usdc" | "usd" => Some(UsdFormat::Usdc),
            "usdz" => Some(UsdFormat::Usdz),
            _ => None,
        }
    }
}

#[derive(Clone, Debug, Default)]
pub struct UsdOptions {
    /// The quantisation of the glTF weights, reused so both files skin identically.
    pub weights: WeightEncoding,
    pub generator: String,
}

/// Everything the Python side needs, as plain numbers (little-endian f32/i32 bytes for the
/// big arrays, so no per-element Python objects are made on the way in).
pub struct UsdScene {
    pub root_name: String,
    pub joints: Vec<String>,
    /// [J·16] row-major world bind matrices (USD's row-vector convention).
    pub bind: Vec<f64>,
    /// [J·16] row-major joint-local rest matrices.
    pub rest: Vec<f64>,
    /// [T, J, 3] joint-local translations.
    pub translations: Vec<f32>,
    /// [T, J, 4] joint-local rotations (x, y, z, w).
    pub rotations: Vec<f32>,
    /// [T, J, 3] joint-local scales, float16 values (USD stores half3: a stretch joint's and
    /// its fine joint's multiply to the bone's stretch), where some bone stretches ([`rigmo::Rig::is_scaled`]); `None`: unit scales, authored
    /// once rather than per frame.
    pub scales: Option<Vec<f32>>,
    /// [N, 3]
    pub points: Vec<f32>,
    /// [N, 3]
    pub normals: Vec<f32>,
    /// [F·3] triangle corners, counter-clockwise (USD's default rightHanded orientation).
    pub indices: Vec<i32>,
    /// [N, 4]
    pub joint_indices: Vec<i32>,
    /// [N, 4]
    pub joint_weights: Vec<f32>,
    pub frames: usize,
    pub fps: f64,
    pub generator: String,
}

/// A valid USD prim name from a source name: letters, digits and `_`, not starting with a digit.
pub fn prim_name(name: Option<&str>) -> String {
    let mut out: String = name
        .unwrap_or("")
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    if out.is_empty() {
        out = "rigmo".into();
    }
    if out.starts_with(|c: char| c.is_ascii_digit()) {
        out.insert(0, '_');
    }
    out
}

fn row_major(m: &Rigid) -> Vec<f64> {
    // glam's column-major array of a column-vector matrix is exactly the row-major array of
    // the transposed (row-vector) matrix USD stores.
    m.to_cols_array_4x4().to_vec()
}

/// Builds the scene data; no Python involved, so it is tested on its own.
pub fn build(mesh: &AnimatedMesh, rest: &[DVec3], rig: &Rig, opts: &UsdOptions) -> UsdScene {
    let k = rig.bone_count();
    let t_count = rig.frame_count();
    let (tracks, stretched) = joint_tracks(rig);
    // `order[u]`: what USD joint u plays, a glTF joint or the fine half of one's scale.
    // Joint j + 1 is bone j; the stretch node of the s-th stretched bone is joint k + 1 + s,
    // put just before its bone here, with a fine joint between them.
    enum Source {
        Joint(usize),
        Fine(usize),
    }
    let mut order = vec![Source::Joint(0)];
    let mut joints = vec!["root".to_string()];
    let mut bind = row_major(&Rigid::IDENTITY);
    let mut rest_local = row_major(&Rigid::IDENTITY);
    let identity = row_major(&Rigid::IDENTITY);
    for j in 0..k {
        let at = row_major(&rig.bind_joint(j));
        match stretched.iter().position(|&b| b == j) {
            Some(s) => {
                order.extend([Source::Joint(k + 1 + s), Source::Fine(k + 1 + s), Source::Joint(j + 1)]);
                let stretch = format!("root/bone_{j:03}_stretch");
                joints.push(stretch.clone());
                joints.push(format!("{stretch}/bone_{j:03}_fine"));
                joints.push(format!("{stretch}/bone_{j:03}_fine/bone_{j:03}"));
                for _ in 0..3 {
                    bind.extend(&at);
                }
                rest_local.extend(at.iter().chain(&identity).chain(&identity));
            }
            None => {
                order.push(Source::Joint(j + 1));
                joints.push(format!("root/bone_{j:03}"));
                bind.extend(&at);
                rest_local.extend(&at);
            }
        }
    }
    let mut usd_index = vec![0; tracks.len()];
    for (u, source) in order.iter().enumerate() {
        if let Source::Joint(g) = source {
            usd_index[*g] = u;
        }
    }
    let mut translations = Vec::with_capacity(t_count * order.len() * 3);
    let mut rotations = Vec::with_capacity(t_count * order.len() * 4);
    for t in 0..t_count {
        for source in &order {
            match source {
                Source::Joint(g) => {
                    translations.extend_from_slice(&tracks[*g].translation[3 * t..3 * t + 3]);
                    rotations.extend_from_slice(&tracks[*g].rotation[4 * t..4 * t + 4]);
                }
                Source::Fine(_) => {
                    translations.extend_from_slice(&[0.0; 3]);
                    rotations.extend_from_slice(&[0.0, 0.0, 0.0, 1.0]);
                }
            }
        }
    }
    // A stretch is a product of two float16 values ([`rigmo::math::split_to_f16_pair`]):
    // the stretch joint scales by the first, its fine joint by the second.
    let scales = (!stretched.is_empty()).then(|| {
        let half = |g: usize, t: usize, fine: bool| -> [f32; 3] {
            match &tracks[g].scale {
                Some(s) => [0, 1, 2].map(|c| {
                    let (a, b) = rigmo::math::split_to_f16_pair(s[3 * t + c] as f64);
                    (if fine { b } else { a }) as f32
                }),
                None => [1.0; 3],
            }
        };
        let mut scales = Vec::with_capacity(t_count * order.len() * 3);
        for t in 0..t_count {
            for source in &order {
                scales.extend_from_slice(&match source {
                    Source::Joint(g) => half(*g, t, false),
                    Source::Fine(g) => half(*g, t, true),
                });
            }
        }
        scales
    });

    let scale = opts.weights.scale();
    let mut joint_indices = Vec::with_capacity(rest.len() * 4);
    let mut joint_weights = Vec::with_capacity(rest.len() * 4);
    for inf in &rig.influences {
        let (j, q) = skin_slots(inf, scale);
        joint_indices.extend(j.iter().map(|&v| usd_index[v as usize] as i32));
        joint_weights.extend(q.iter().map(|&v| (v as f64 / scale as f64) as f32));
    }

    UsdScene {
        root_name: prim_name(mesh.source.name.as_deref()),
        joints,
        bind,
        rest: rest_local,
        translations,
        rotations,
        scales,
        points: rest.iter().flat_map(|p| vec_f32(*p)).collect(),
        normals: vertex_normals(rest, &mesh.triangles).into_iter().flatten().collect(),
        indices: mesh.triangles.iter().flatten().map(|&i| i as i32).collect(),
        joint_indices,
        joint_weights,
        frames: t_count,
        fps: mesh.fps,
        generator: opts.generator.clone(),
    }
}

/// Temporary names beside `path` that keep its extension (OpenUSD picks the file format
/// from it): `.name.tmp-<pid>.ext`.
fn temp_path(path: &Path, ext: &str) -> PathBuf {
    let dir = super::parent_dir(path);
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    dir.join(format!(".{stem}.tmp-{}.{ext}", std::process::id()))
}

/// Writes the asset to `path` through a temporary file and a rename; returns its size.
pub fn write_usd(path: &Path, scene: &UsdScene) -> Result<u64, ConvertError> {
    let format = UsdFormat::from_path(path).ok_or_else(|| ConvertError::Write {
        path: path.to_path_buf(),
        message: "not a .usda, .usdc, .usd or .usdz path".into(),
    })?;
    let werr = |message: String| ConvertError::Write {
        path: path.to_path_buf(),
        message,
    };
    let ext = path.extension().unwrap().to_string_lossy().into_owned();
    let tmp = temp_path(path, &ext);
    let result = match format {
        UsdFormat::Usda | UsdFormat::Usdc => bridge::author(&tmp, scene).map_err(werr),
        UsdFormat::Usdz => {
            // The package's inner layer is named after the output, not after a temp file,
            // so the archive is the same whatever the process id.
            let dir = temp_path(path, "d");
            let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
            let layer = dir.join(format!("{stem}.usdc"));
            let r = std::fs::create_dir_all(&dir)
                .map_err(|e| werr(e.to_string()))
                .and_then(|_| bridge::author(&layer, scene).map_err(werr))
                .and_then(|_| bridge::package_usdz(&layer, &tmp).map_err(werr))
                .and_then(|_| {
                    let mut bytes = std::fs::read(&tmp).map_err(|e| werr(e.to_string()))?;
                    fix_zip_timestamps(&mut bytes).map_err(|m| werr(format!("the .usdz OpenUSD wrote: {m}")))?;
                    std::fs::write(&tmp, &bytes).map_err(|e| werr(e.to_string()))
                });
            let _ = std::fs::remove_dir_all(&dir);
            r
        }
    };
    let result = result.and_then(|_| std::fs::rename(&tmp, path).map_err(|e| werr(e.to_string())));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result?;
    std::fs::metadata(path).map(|m| m.len()).map_err(|e| werr(e.to_string()))
}

/// Sets every entry's modification time in a zip archive to the DOS epoch (1980-01-01
/// 00:00), in the local headers and the central directory, so a `.usdz` is the same bytes
/// on every run. Nothing else changes: the CRCs do not cover these fields.
pub fn fix_zip_timestamps(zip: &mut [u8]) -> Result<(), String> {
    const DOS_DATE_1980_01_01: u16 = (1 << 5) | 1;
    let u16_at = |b: &[u8], o: usize| -> Result<u16, String> {
        b.get(o..o + 2)
            .map(|s| u16::from_le_bytes([s[0], s[1]]))
            .ok_or_else(|| format!("truncated at byte {o}"))
    };
    let u32_at = |b: &[u8], o: usize| -> Result<u32, String> {
        b.get(o..o + 4)
            .map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
            .ok_or_else(|| format!("truncated at byte {o}"))
    };
    // The end-of-central-directory record is the last 22 bytes (OpenUSD writes no comment).
    let eocd = zip.len().checked_sub(22).ok_or("shorter than an end-of-central-directory record")?;
    if u32_at(zip, eocd)? != 0x0605_4b50 {
        return Err("no end-of-central-directory record".into());
    }
    let entries = u16_at(zip, eocd + 10)? as usize;
    let mut at = u32_at(zip, eocd + 16)? as usize;
    for _ in 0..entries {
        if u32_at(zip, at)? != 0x0201_4b50 {
            return Err(format!("no central directory entry at byte {at}"));
        }
        let local = u32_at(zip, at + 42)? as usize;
        if u32_at(zip, local)? != 0x0403_4b50 {
            return Err(format!("no local file header at byte {local}"));
        }
        zip[at + 12..at + 14].copy_from_slice(&0u16.to_le_bytes());
        zip[at + 14..at + 16].copy_from_slice(&DOS_DATE_1980_01_01.to_le_bytes());
        zip[local + 10..local + 12].copy_from_slice(&0u16.to_le_bytes());
        zip[local + 12..local + 14].copy_from_slice(&DOS_DATE_1980_01_01.to_le_bytes());
        let (name, extra, comment) = (u16_at(zip, at + 28)?, u16_at(zip, at + 30)?, u16_at(zip, at + 32)?);
        at += 46 + name as usize + extra as usize + comment as usize;
    }
    Ok(())
}

/// Checks that USD can be written here (usd-core importable), so a batch fails before it
/// spends time solving. The error says what to install.
pub fn check_available(path: &Path) -> Result<(), ConvertError> {
    bridge::check().map_err(|message| ConvertError::MissingDependency {
        path: path.to_path_buf(),
        message,
    })
}

#[cfg(feature = "usd")]
mod bridge {
    use super::UsdScene;
    use pyo3::prelude::*;
    use pyo3::types::{PyBytes, PyDict, PyModule};
    use std::path::Path;

    const AUTHOR_PY: &std::ffi::CStr = pyo3::ffi::c_str!(include_str!("usd_author.py"));

    /// Runs `f` with the interpreter, one thread at a time. OpenUSD builds its singletons
    /// (plugin registry, asset resolver) on first use and drops the GIL while doing so; two
    /// batch jobs authoring their first stages at once then deadlocked (one waiting for the
    /// GIL inside the registry's construction, the other holding the GIL and waiting for
    /// that construction). The lock is always taken before the GIL, never while holding it.
    fn with_python<R>(f: impl for<'py> FnOnce(Python<'py>) -> R) -> R {
        static USD: std::sync::Mutex<()> = std::sync::Mutex::new(());
        let _one_at_a_time = USD.lock().unwrap_or_else(|e| e.into_inner());
        Python::attach(f)
    }

    fn install_hint() -> String {
        format!(
            "USD output needs OpenUSD's Python bindings (PyPI usd-core) in the Python rigmo was built with ({}): \
             run `{} -m pip install usd-core`, or set VIRTUAL_ENV/PYTHONPATH to where usd-core is installed",
            env!("RIGMO_BUILD_PYTHON"),
            env!("RIGMO_BUILD_PYTHON")
        )
    }

    /// Adds an active virtual environment's site-packages to `sys.path`: an embedded
    /// interpreter does not look at VIRTUAL_ENV by itself.
    fn prepare(py: Python<'_>) -> PyResult<()> {
        let code = pyo3::ffi::c_str!(
            "import glob, os, sys\n\
             venv = os.environ.get('VIRTUAL_ENV')\n\
             if venv:\n\
             \x20   for p in glob.glob(os.path.join(venv, 'lib', 'python%d.%d' % sys.version_info[:2], 'site-packages')):\n\
             \x20       if p not in sys.path:\n\
             \x20           sys.path.insert(0, p)\n"
        );
        py.run(code, None, None)
    }

    fn load(py: Python<'_>) -> Result<Bound<'_, PyModule>, String> {
        prepare(py).map_err(|e| e.to_string())?;
        if let Err(e) = py.import("pxr.UsdSkel") {
            return Err(format!("{} (import failed: {e})", install_hint()));
        }
        PyModule::from_code(py, AUTHOR_PY, c"usd_author.py", c"rigmo_usd_author").map_err(|e| format!("USD authoring module: {e}"))
    }

    pub fn check() -> Result<(), String> {
        with_python(|py| load(py).map(|_| ()))
    }

    fn describe(py: Python<'_>, e: PyErr) -> String {
        let tb = e
            .traceback(py)
            .and_then(|t| t.format().ok())
            .map(|t| format!("\n{t}"))
            .unwrap_or_default();
        format!("OpenUSD: {e}{tb}")
    }

    fn f32_bytes<'py>(py: Python<'py>, v: &[f32]) -> Bound<'py, PyBytes> {
        let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        PyBytes::new(py, &bytes)
    }

    fn i32_bytes<'py>(py: Python<'py>, v: &[i32]) -> Bound<'py, PyBytes> {
        let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        PyBytes::new(py, &bytes)
    }

    pub fn author(path: &Path, s: &UsdScene) -> Result<(), String> {
        with_python(|py| {
            let module = load(py)?;
            let run = || -> PyResult<()> {
                let d = PyDict::new(py);
                d.set_item("root_name", &s.root_name)?;
                d.set_item("mesh_name", "Mesh")?;
                d.set_item("up_axis", "Y")?;
                d.set_item("meters_per_unit", 1.0)?;
                d.set_item("joints", &s.joints)?;
                d.set_item("bind", &s.bind)?;
                d.set_item("rest", &s.rest)?;
                d.set_item("translations", f32_bytes(py, &s.translations))?;
                d.set_item("rotations", f32_bytes(py, &s.rotations))?;
                if let Some(scales) = &s.scales {
                    d.set_item("scales", f32_bytes(py, scales))?;
                }
                d.set_item("points", f32_bytes(py, &s.points))?;
                d.set_item("normals", f32_bytes(py, &s.normals))?;
                d.set_item("indices", i32_bytes(py, &s.indices))?;
                d.set_item("joint_indices", i32_bytes(py, &s.joint_indices))?;
                d.set_item("joint_weights", f32_bytes(py, &s.joint_weights))?;
                d.set_item("influences", 4)?;
                d.set_item("frames", s.frames)?;
                d.set_item("fps", s.fps)?;
                d.set_item("generator", &s.generator)?;
                module.getattr("author")?.call1((path.to_string_lossy().into_owned(), d))?;
                Ok(())
            };
            run().map_err(|e| describe(py, e))
        })
    }

    pub fn package_usdz(layer: &Path, usdz: &Path) -> Result<(), String> {
        with_python(|py| {
            let module = load(py)?;
            module
                .getattr("package_usdz")
                .and_then(|f| f.call1((layer.to_string_lossy().into_owned(), usdz.to_string_lossy().into_owned())))
                .map(|_| ())
                .map_err(|e| describe(py, e))
        })
    }
}

#[cfg(not(feature = "usd"))]
mod bridge {
    use super::UsdScene;
    use std::path::Path;

    const NOT_BUILT: &str = "this rigmo was built without the `usd` feature; rebuild with default features \
                             (needs a Python 3 with its shared library) and `python3 -m pip install usd-core`";

    pub fn check() -> Result<(), String> {
        Err(NOT_BUILT.into())
    }

    pub fn author(_: &Path, _: &UsdScene) -> Result<(), String> {
        Err(NOT_BUILT.into())
    }

    pub fn package_usdz(_: &Path, _: &Path) -> Result<(), String> {
        Err(NOT_BUILT.into())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prim_names_are_valid_identifiers() {
        assert_eq!(prim_name(Some("fox walk-2")), "fox_walk_2");
        assert_eq!(prim_name(Some("2fox")), "_2fox");
        assert_eq!(prim_name(None), "rigmo");
    }

    #[test]
    fn formats_follow_the_extension() {
        assert_eq!(UsdFormat::from_path(Path::new("a.USDA")), Some(UsdFormat::Usda));
        assert_eq!(UsdFormat::from_path(Path::new("a.usd")), Some(UsdFormat::Usdc));
        assert_eq!(UsdFormat::from_path(Path::new("a.usdz")), Some(UsdFormat::Usdz));
        assert_eq!(UsdFormat::from_path(Path::new("a.glb")), None);
    }
}
