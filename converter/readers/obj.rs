//! Wavefront OBJ: `v` positions and `f` faces (`a`, `a/b`, `a//c`, `a/b/c`, negative
//! indices). Polygons are fan-triangulated; everything else is ignored.

use crate::ConvertError;
use std::path::Path;

/// Positions [N] and triangles [F] of one OBJ file.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjMesh {
    pub positions: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
}

pub fn read_obj(path: &Path) -> Result<ObjMesh, ConvertError> {
    let bytes = std::fs::read(path).map_err(|e| ConvertError::io(path, e))?;
    parse_obj(&bytes, path)
}

pub fn parse_obj(bytes: &[u8], path: &Path) -> Result<ObjMesh, ConvertError> {
    let text = std::str::from_utf8(bytes).map_err(|e| ConvertError::Malformed {
        path: path.to_path_buf(),
        offset: e.valid_up_to() as u64,
        expected: "UTF-8 text".into(),
        found: "invalid byte sequence".into(),
    })?;
    let mut positions = Vec::new();
    let mut faces: Vec<(usize, Vec<i64>)> = Vec::new();
    for (lineno, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        let mut parts = line.split_ascii_whitespace();
        match parts.next() {
            Some("v") => {
                let mut c = [0f32; 3];
                for slot in c.iter_mut() {
                    let tok = parts
                        .next()
                        .ok_or_else(|| parse_err(path, lineno, "vertex needs three coordinates"))?;
                    *slot = tok
                        .parse::<f32>()
                        .map_err(|_| parse_err(path, lineno, &format!("'{tok}' is not a number")))?;
                    if !slot.is_finite() {
                        return Err(parse_err(path, lineno, &format!("non-finite coordinate '{tok}'")));
                    }
                }
                positions.push(c);
            }
            Some("f") => {
                let mut idx = Vec::new();
                for tok in parts {
                    let first = tok.split('/').next().unwrap_or("");
                    let v: i64 = first
                        .parse()
                        .map_err(|_| parse_err(path, lineno, &format!("'{tok}' is not a face index")))?;
                    idx.push(v);
                }
                if idx.len() < 3 {
                    return Err(parse_err(path, lineno, "face needs at least three vertices"));
                }
                // Negative indices are relative to the vertices read so far.
                let count = positions.len() as i64;
                let resolved: Vec<i64> = idx.iter().map(|&v| if v < 0 { count + v + 1 } else { v }).collect();
                faces.push((lineno, resolved));
            }
            _ => {}
        }
    }
    let n = positions.len();
    let mut triangles = Vec::new();
    for (lineno, face) in faces {
        for &v in &face {
            if v < 1 || v as usize > n {
                return Err(parse_err(path, lineno, &format!("face index {v} is out of range 1..={n}")));
            }
        }
        for j in 1..face.len() - 1 {
            triangles.push([(face[0] - 1) as u32, (face[j] - 1) as u32, (face[j + 1] - 1) as u32]);
        }
    }
    Ok(ObjMesh { positions, triangles })
}

fn parse_err(path: &Path, lineno: usize, message: &str) -> ConvertError {
    ConvertError::Parse {
        path: path.to_path_buf(),
        line: lineno + 1,
        message: message.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_polygons_and_slash_forms() {
        let src = b"# quad\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1/1 3//1 -1\n";
        let m = parse_obj(src, Path::new("q.obj")).unwrap();
        assert_eq!(m.positions.len(), 4);
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3]]);
    }

    #[test]
    fn rejects_bad_input_with_line_numbers() {
        let e = parse_obj(b"v 0 0 0\nf 1 2 3\n", Path::new("bad.obj")).unwrap_err().to_string();
        assert!(e.contains("bad.obj") && e.contains("line 2") && e.contains("out of range"), "{e}");
        let e = parse_obj(b"v 0 nan 0\n", Path::new("n.obj")).unwrap_err().to_string();
        assert!(e.contains("non-finite"), "{e}");
        let e = parse_obj(b"v 0 0\n", Path::new("s.obj")).unwrap_err().to_string();
        assert!(e.contains("three coordinates"), "{e}");
        assert!(parse_obj(&[0xff, 0xfe], Path::new("b.obj")).is_err());
    }
}
