//! A folder of per-frame OBJ files, ordered by the frame number in the file name (natural
//! sort: `f2` before `f10`). Every frame must share the first frame's topology.

use super::obj::read_obj;
use crate::ir::{AnimatedMesh, SourceInfo};
use crate::ConvertError;
use std::cmp::Ordering;
use std::path::{Path, PathBuf};

/// The `.obj` files directly inside `dir`, in frame order.
pub fn frame_files(dir: &Path) -> Result<Vec<PathBuf>, ConvertError> {
    let mut files = Vec::new();
    for entry in walkdir::WalkDir::new(dir).min_depth(1).max_depth(1) {
        let entry = entry.map_err(|e| ConvertError::Io {
            path: dir.to_path_buf(),
            source: e.into(),
        })?;
        let p = entry.path();
        if entry.file_type().is_file() && p.extension().is_some_and(|e| e.eq_ignore_ascii_case("obj")) {
            files.push(p.to_path_buf());
        }
    }
    files.sort_by(|a, b| natural_cmp(&a.file_name().unwrap().to_string_lossy(), &b.file_name().unwrap().to_string_lossy()));
    Ok(files)
}

pub fn read_obj_folder(dir: &Path, fps: f64) -> Result<AnimatedMesh, ConvertError> {
    let files = frame_files(dir)?;
    if files.is_empty() {
        return Err(ConvertError::invalid(dir, "folder holds no .obj frames"));
    }
    let first = read_obj(&files[0])?;
    if first.positions.is_empty() {
        return Err(ConvertError::invalid(&files[0], "first frame has no vertices"));
    }
    let n = first.positions.len();
    let mut frames = Vec::with_capacity(n * files.len());
    frames.extend_from_slice(&first.positions);
    for f in &files[1..] {
        let m = read_obj(f)?;
        if m.positions.len() != n {
            return Err(ConvertError::invalid(
                f,
                format!(
                    "has {} vertices, but the first frame {} has {n}",
                    m.positions.len(),
                    files[0].display()
                ),
            ));
        }
        if m.triangles != first.triangles {
            let at = m
                .triangles
                .iter()
                .zip(&first.triangles)
                .position(|(a, b)| a != b)
                .unwrap_or(m.triangles.len().min(first.triangles.len()));
            return Err(ConvertError::invalid(
                f,
                format!(
                    "face list differs from the first frame {} at triangle {at} ({} vs {} triangles)",
                    files[0].display(),
                    m.triangles.len(),
                    first.triangles.len()
                ),
            ));
        }
        frames.extend_from_slice(&m.positions);
    }
    Ok(AnimatedMesh {
        frames,
        triangles: first.triangles,
        vertices: n,
        fps,
        source: SourceInfo {
            path: dir.to_path_buf(),
            format: "obj-folder".into(),
            files,
            ..Default::default()
        },
    })
}

/// Compares names piecewise: digit runs by value, other runs by text.
pub fn natural_cmp(a: &str, b: &str) -> Ordering {
    let (mut x, mut y) = (a.as_bytes(), b.as_bytes());
    loop {
        match (x.first(), y.first()) {
            (None, None) => return a.cmp(b),
            (None, _) => return Ordering::Less,
            (_, None) => return Ordering::Greater,
            (Some(c), Some(d)) if c.is_ascii_digit() && d.is_ascii_digit() => {
                let lx = x.iter().take_while(|c| c.is_ascii_digit()).count();
                let ly = y.iter().take_while(|c| c.is_ascii_digit()).count();
                let (nx, ny) = (trim_zeros(&x[..lx]), trim_zeros(&y[..ly]));
                let ord = nx.len().cmp(&ny.len()).then(nx.cmp(ny));
                if ord != Ordering::Equal {
                    return ord;
                }
                x = &x[lx..];
                y = &y[ly..];
            }
            (Some(c), Some(d)) => {
                if c != d {
                    return c.cmp(d);
                }
                x = &x[1..];
                y = &y[1..];
            }
        }
    }
}

fn trim_zeros(d: &[u8]) -> &[u8] {
    let z = d.iter().take_while(|c| **c == b'0').count();
    &d[z.min(d.len().saturating_sub(1))..]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn natural_order() {
        let mut v = vec!["f10.obj", "f2.obj", "f1.obj", "f002b.obj", "g.obj"];
        v.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(v, vec!["f1.obj", "f2.obj", "f002b.obj", "f10.obj", "g.obj"]);
    }
}
