//! Wavefront OBJ: `v` positions and `f` faces (`a`, `a/b`, `a//c`, `a/b/c`, negative
//! indices). Polygons are fan-triangulated; everything else is ignored. A line ending in
//! `\` continues on the next, as the format allows (outside comments). Only `v` and `f`
//! lines are read, and they are ASCII, so a UTF-8 byte-order mark is skipped and names or
//! comments in another 8-bit encoding (an exporter's Latin-1 object names) are no reason
//! to refuse the file; UTF-16 text is refused by name.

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
    if bytes.starts_with(&[0xff, 0xfe]) || bytes.starts_with(&[0xfe, 0xff]) {
        return Err(ConvertError::Malformed {
            path: path.to_path_buf(),
            offset: 0,
            expected: "ASCII or UTF-8 text".into(),
            found: "a UTF-16 byte-order mark".into(),
        });
    }
    let text = String::from_utf8_lossy(super::without_utf8_bom(bytes));
    let mut positions = Vec::new();
    let mut faces: Vec<(usize, Vec<i64>)> = Vec::new();
    for (lineno, line) in logical_lines(&text) {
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

/// The file's lines with `\`-continued ones joined, each with the index of its first
/// physical line (so errors name the line an editor shows).
fn logical_lines(text: &str) -> Vec<(usize, std::borrow::Cow<'_, str>)> {
    let mut out = Vec::new();
    let mut pending: Option<(usize, String)> = None;
    for (lineno, line) in text.lines().enumerate() {
        // A `\` inside a comment (an exporter's Windows path) continues nothing: taking it
        // for a continuation would swallow the next line's vertex or face.
        let (body, continued) = match line.trim_end().strip_suffix('\\') {
            Some(body) if !line.contains('#') => (body, true),
            _ => (line, false),
        };
        let (first, logical) = match pending.take() {
            Some((first, mut joined)) => {
                joined.push(' ');
                joined.push_str(body);
                (first, std::borrow::Cow::Owned(joined))
            }
            None => (lineno, std::borrow::Cow::Borrowed(body)),
        };
        if continued {
            pending = Some((first, logical.into_owned()));
        } else {
            out.push((first, logical));
        }
    }
    if let Some((first, joined)) = pending {
        out.push((first, joined.into()));
    }
    out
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
        let e = parse_obj(&[0xff, 0xfe, b'v', 0], Path::new("w.obj")).unwrap_err().to_string();
        assert!(e.contains("w.obj") && e.contains("UTF-16"), "{e}");
    }

    #[test]
    fn reads_continued_lines_a_byte_order_mark_and_8_bit_names() {
        let plain = parse_obj(b"v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\n", Path::new("p.obj")).unwrap();
        let continued = parse_obj(b"v 0 0 \\\n 0\nv 1 0 0\nv 1 1 0\nf 1 \\\n2 \\\n3\n", Path::new("c.obj")).unwrap();
        assert_eq!(continued, plain);
        let bom = parse_obj(b"\xef\xbb\xbfv 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\n", Path::new("b.obj")).unwrap();
        assert_eq!(bom, plain);
        let latin1 = parse_obj(
            b"# cr\xe9\xe9\no K\xf6rper\nv 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\n",
            Path::new("l.obj"),
        )
        .unwrap();
        assert_eq!(latin1, plain);
        let windows_path = parse_obj(b"# from C:\\models\\\nv 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\n", Path::new("w.obj")).unwrap();
        assert_eq!(windows_path, plain);
        // An error on a continued line names its first physical line.
        let e = parse_obj(b"v 0 0 0\nv 0 \\\nx 0\n", Path::new("e.obj")).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("'x'"), "{e}");
    }
}
