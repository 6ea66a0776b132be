//! Readers: one file per input kind, each producing an [`AnimatedMesh`]. Readers never call
//! writers. [`read_input`] picks the reader from the path (folder, extension, magic bytes).

pub mod alembic;
pub mod bytes;
pub mod gltf_morph;
pub mod gltf_skin;
pub mod mdd;
pub mod obj;
pub mod objseq;
pub mod pc2;

use crate::ir::{AnimatedMesh, SourceInfo};
use crate::ConvertError;
use std::path::{Path, PathBuf};

/// Frame rate assumed when neither the file nor the user gives one.
pub const DEFAULT_FPS: f64 = 30.0;

#[derive(Clone, Debug, Default)]
pub struct ReadOptions {
    /// Topology for PC2/MDD (default: `mesh.obj` beside the cache).
    pub mesh: Option<PathBuf>,
    /// Overrides the file's frame rate (and sets it where the format has none).
    pub fps: Option<f64>,
    /// glTF: which animation (clip) to sample.
    pub animation: Option<usize>,
    /// Alembic: the PolyMesh to read, by object path (`/a/b`).
    pub abc_path: Option<String>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum InputKind {
    ObjFolder,
    Pc2,
    Mdd,
    Gltf,
    Alembic,
}

/// Decides the reader: a folder of OBJs, else by magic bytes, else by extension.
/// `bytes` without a leading UTF-8 byte-order mark: the text formats read here (OBJ, glTF
/// JSON) are ASCII where it matters, and some Windows editors and tools add one on save.
pub fn without_utf8_bom(bytes: &[u8]) -> &[u8] {
    bytes.strip_prefix(b"\xef\xbb\xbf").unwrap_or(bytes)
}

pub fn detect(path: &Path) -> Result<InputKind, ConvertError> {
    let meta = std::fs::metadata(path).map_err(|e| ConvertError::io(path, e))?;
    if meta.is_dir() {
        return Ok(match cache_in_folder(path)? {
            Some((_, kind)) => kind,
            None => InputKind::ObjFolder,
        });
    }
    let mut head = [0u8; 16];
    let got = {
        use std::io::Read;
        let mut f = std::fs::File::open(path).map_err(|e| ConvertError::io(path, e))?;
        f.read(&mut head).map_err(|e| ConvertError::io(path, e))?
    };
    let head = &head[..got];
    if head.starts_with(pc2::MAGIC) {
        return Ok(InputKind::Pc2);
    }
    if head.starts_with(b"glTF") {
        return Ok(InputKind::Gltf);
    }
    if head.starts_with(b"Ogawa") {
        return Ok(InputKind::Alembic);
    }
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    match ext.as_str() {
        "pc2" => Ok(InputKind::Pc2),
        "mdd" => Ok(InputKind::Mdd),
        "gltf" | "glb" => Ok(InputKind::Gltf),
        "abc" => Ok(InputKind::Alembic),
        _ => Err(ConvertError::Unsupported {
            path: path.to_path_buf(),
            message: "unknown input kind: expected a folder of .obj frames, .pc2, .mdd, .gltf/.glb or .abc".into(),
        }),
    }
}

/// A folder holding one `.pc2` or `.mdd` cache is that cache (with the folder's
/// `mesh.obj` as topology), not an OBJ sequence of its one mesh file.
pub fn cache_in_folder(dir: &Path) -> Result<Option<(PathBuf, InputKind)>, ConvertError> {
    let mut found = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| ConvertError::io(dir, e))? {
        let p = entry.map_err(|e| ConvertError::io(dir, e))?.path();
        let ext = p.extension().map(|e| e.to_string_lossy().to_ascii_lowercase());
        match ext.as_deref() {
            Some("pc2") if p.is_file() => found.push((p, InputKind::Pc2)),
            Some("mdd") if p.is_file() => found.push((p, InputKind::Mdd)),
            _ => {}
        }
    }
    found.sort_by(|a, b| a.0.cmp(&b.0));
    match found.len() {
        0 => Ok(None),
        1 => Ok(found.pop()),
        _ => Err(ConvertError::invalid(
            dir,
            format!(
                "holds {} caches ({}); name the one to convert",
                found.len(),
                found.iter().map(|f| f.0.display().to_string()).collect::<Vec<_>>().join(", ")
            ),
        )),
    }
}

/// Frame rate from a `meta.json` beside a cache (`{"fps": 30, ...}`, the layout of the
/// project's sequence folders), since PC2 stores none.
fn fps_from_meta(cache: &Path) -> Option<f64> {
    let bytes = std::fs::read(cache.with_file_name("meta.json")).ok()?;
    let v: serde_json::Value = serde_json::from_slice(&bytes).ok()?;
    v["fps"].as_f64().filter(|f| f.is_finite() && *f > 0.0)
}

/// Reads any supported input.
pub fn read_input(path: &Path, opts: &ReadOptions) -> Result<AnimatedMesh, ConvertError> {
    if path.is_dir() {
        if let Some((cache, _)) = cache_in_folder(path)? {
            return read_input(&cache, opts);
        }
    }
    let mesh = match detect(path)? {
        InputKind::ObjFolder => objseq::read_obj_folder(path, opts.fps.unwrap_or(DEFAULT_FPS))?,
        InputKind::Pc2 => read_pc2_with_mesh(path, opts)?,
        InputKind::Mdd => read_mdd_with_mesh(path, opts)?,
        InputKind::Gltf => gltf_morph::read_gltf_morph(path, opts.fps, opts.animation)?,
        InputKind::Alembic => alembic::read_alembic(path, opts.fps, opts.abc_path.as_deref())?,
    };
    mesh.validate()?;
    Ok(mesh)
}

/// The topology file for a cache: `--mesh`, else `mesh.obj` beside it.
pub fn topology_path(cache: &Path, opts: &ReadOptions) -> PathBuf {
    opts.mesh.clone().unwrap_or_else(|| cache.with_file_name("mesh.obj"))
}

fn read_topology(cache: &Path, opts: &ReadOptions, points: usize) -> Result<(PathBuf, obj::ObjMesh), ConvertError> {
    let mesh_path = topology_path(cache, opts);
    if !mesh_path.exists() {
        return Err(ConvertError::invalid(
            cache,
            format!("needs its topology: no {} (give --mesh FILE.obj)", mesh_path.display()),
        ));
    }
    let mesh = obj::read_obj(&mesh_path)?;
    if mesh.positions.len() != points {
        return Err(ConvertError::invalid(
            cache,
            format!(
                "holds {points} points, but its mesh {} has {} vertices",
                mesh_path.display(),
                mesh.positions.len()
            ),
        ));
    }
    Ok((mesh_path, mesh))
}

fn read_pc2_with_mesh(path: &Path, opts: &ReadOptions) -> Result<AnimatedMesh, ConvertError> {
    let bytes = std::fs::read(path).map_err(|e| ConvertError::io(path, e))?;
    let cache = pc2::parse_pc2(&bytes, path)?;
    let (mesh_path, mesh) = read_topology(path, opts, cache.points)?;
    // PC2 stores samples per frame, not a rate in seconds; the real fps must come from the
    // user (or the default).
    Ok(AnimatedMesh {
        frames: cache.frames,
        triangles: mesh.triangles,
        vertices: cache.points,
        fps: opts.fps.or_else(|| fps_from_meta(path)).unwrap_or(DEFAULT_FPS),
        source: SourceInfo {
            path: path.to_path_buf(),
            format: "pc2".into(),
            files: vec![path.to_path_buf(), mesh_path],
            ..Default::default()
        },
    })
}

fn read_mdd_with_mesh(path: &Path, opts: &ReadOptions) -> Result<AnimatedMesh, ConvertError> {
    let bytes = std::fs::read(path).map_err(|e| ConvertError::io(path, e))?;
    let cache = mdd::parse_mdd(&bytes, path)?;
    let (mesh_path, mesh) = read_topology(path, opts, cache.points)?;
    let mut warnings = Vec::new();
    if cache.extra_rest_block.is_some() {
        warnings.push(
            "file holds one more frame block than its header counts (Blender's MDD layout); the leading rest-pose block was skipped".into(),
        );
    }
    let fps = opts
        .fps
        .or_else(|| mdd::fps_from_times(&cache.times))
        .or_else(|| fps_from_meta(path))
        .unwrap_or(DEFAULT_FPS);
    Ok(AnimatedMesh {
        frames: cache.frames,
        triangles: mesh.triangles,
        vertices: cache.points,
        fps,
        source: SourceInfo {
            path: path.to_path_buf(),
            format: "mdd".into(),
            files: vec![path.to_path_buf(), mesh_path],
            warnings,
            ..Default::default()
        },
    })
}

/// The files a conversion of `path` reads, in a fixed order: what `rigmo convert --deps`
/// prints for build systems, and what the content hash covers. Found without decoding the
/// animation, so an up-to-date check stays cheap.
pub fn dependencies(path: &Path, opts: &ReadOptions) -> Result<Vec<PathBuf>, ConvertError> {
    if path.is_dir() {
        if let Some((cache, _)) = cache_in_folder(path)? {
            return dependencies(&cache, opts);
        }
        return objseq::frame_files(path);
    }
    Ok(match detect(path)? {
        InputKind::ObjFolder => objseq::frame_files(path)?,
        InputKind::Pc2 | InputKind::Mdd => vec![path.to_path_buf(), topology_path(path, opts)],
        InputKind::Gltf => {
            let mut files = vec![path.to_path_buf()];
            let bytes = std::fs::read(path).map_err(|e| ConvertError::io(path, e))?;
            if !bytes.starts_with(b"glTF") {
                let doc: serde_json::Value = serde_json::from_slice(without_utf8_bom(&bytes)).map_err(|e| ConvertError::Parse {
                    path: path.to_path_buf(),
                    line: e.line(),
                    message: e.to_string(),
                })?;
                // Buffers are read; images are not (the converter ignores materials).
                for b in doc["buffers"].as_array().into_iter().flatten() {
                    if let Some(uri) = b["uri"].as_str().filter(|u| !u.starts_with("data:")) {
                        files.push(path.with_file_name(uri));
                    }
                }
            }
            files
        }
        InputKind::Alembic => vec![path.to_path_buf()],
    })
}

/// One convertible asset found below a batch folder.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Asset {
    /// What `read_input` takes: a cache file, an OBJ folder, a glTF or Alembic file.
    pub input: PathBuf,
    /// The path below the batch root the outputs mirror, without extension.
    pub relative_stem: PathBuf,
}

/// Every supported asset below `root`, sorted by path: each `.pc2`/`.mdd` cache (with the
/// `mesh.obj` beside it), each folder of `.obj` frames that holds no cache, each
/// `.gltf`/`.glb` and `.abc` file. `exclude` (the batch output folder) is not entered.
pub fn discover_assets(root: &Path, exclude: Option<&Path>) -> Result<Vec<Asset>, ConvertError> {
    let exclude = exclude.and_then(|e| e.canonicalize().ok());
    let mut assets = Vec::new();
    let walker = walkdir::WalkDir::new(root)
        .sort_by_file_name()
        .into_iter()
        .filter_entry(|e| !(e.file_type().is_dir() && exclude.as_ref().is_some_and(|x| e.path().canonicalize().ok().as_ref() == Some(x))));
    for entry in walker {
        let entry = entry.map_err(|e| ConvertError::Io {
            path: e.path().unwrap_or(root).to_path_buf(),
            source: e.into_io_error().unwrap_or_else(|| std::io::Error::other("walk failed")),
        })?;
        if !entry.file_type().is_dir() {
            continue;
        }
        let dir = entry.path();
        let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(|e| ConvertError::io(dir, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_file())
            .collect();
        files.sort();
        let ext = |p: &Path| p.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
        let rel = |p: &Path| p.strip_prefix(root).unwrap_or(p).to_path_buf();
        let caches: Vec<&PathBuf> = files.iter().filter(|p| matches!(ext(p).as_str(), "pc2" | "mdd")).collect();
        if caches.is_empty() && files.iter().any(|p| ext(p) == "obj") && dir != root {
            assets.push(Asset {
                input: dir.to_path_buf(),
                relative_stem: rel(dir),
            });
        }
        for f in &files {
            if matches!(ext(f).as_str(), "pc2" | "mdd" | "gltf" | "glb" | "abc") {
                assets.push(Asset {
                    input: f.clone(),
                    relative_stem: rel(&f.with_extension("")),
                });
            }
        }
    }
    // Two inputs with one stem (a.gltf beside a.abc) keep their own extension in the name.
    let mut counts = std::collections::HashMap::new();
    for a in &assets {
        *counts.entry(a.relative_stem.clone()).or_insert(0) += 1;
    }
    for a in &mut assets {
        if counts[&a.relative_stem] > 1 {
            if let Some(e) = a.input.extension() {
                let mut s = a.relative_stem.clone().into_os_string();
                s.push(format!("_{}", e.to_string_lossy()));
                a.relative_stem = PathBuf::from(s);
            }
        }
    }
    assets.sort_by(|a, b| a.input.cmp(&b.input));
    Ok(assets)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_gltf_with_a_byte_order_mark_names_its_buffer_as_a_dependency() {
        let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/golden/morphcube");
        let dir = std::env::temp_dir().join(format!("rigmo-deps-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let json = std::fs::read(golden.join("AnimatedMorphCube.gltf")).unwrap();
        let marked = dir.join("AnimatedMorphCube.gltf");
        std::fs::write(&marked, [&b"\xef\xbb\xbf"[..], &json].concat()).unwrap();
        let deps = dependencies(&marked, &ReadOptions::default()).unwrap();
        assert_eq!(deps, vec![marked.clone(), dir.join("AnimatedMorphCube.bin")]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
