//! PC2 point cache (little-endian): magic `POINTCACHE2\0`, version 1, point count, start
//! frame, sample rate, sample count, then samples × points × 3 float32.

use super::bytes::ByteReader;
use crate::ConvertError;
use std::path::Path;

pub const MAGIC: &[u8; 12] = b"POINTCACHE2\0";
pub const HEADER_BYTES: usize = 32;

#[derive(Clone, Debug, PartialEq)]
pub struct PointCache {
    pub points: usize,
    /// [T, N]
    pub frames: Vec<[f32; 3]>,
    pub start_frame: f32,
    pub sample_rate: f32,
}

pub fn parse_pc2(bytes: &[u8], path: &Path) -> Result<PointCache, ConvertError> {
    let mut r = ByteReader::new(bytes, path);
    let magic = r.take(12, "PC2 magic")?;
    if magic != MAGIC {
        return Err(r.malformed(0, "magic 'POINTCACHE2\\0'", format!("{:?}", String::from_utf8_lossy(magic))));
    }
    let version = r.i32_le("version")?;
    if version != 1 {
        return Err(r.malformed(12, "version 1", version.to_string()));
    }
    let points = r.i32_le("point count")?;
    let start_frame = r.f32_le("start frame")?;
    let sample_rate = r.f32_le("sample rate")?;
    let samples = r.i32_le("sample count")?;
    if points <= 0 {
        return Err(r.malformed(16, "a positive point count", points.to_string()));
    }
    if samples <= 0 {
        return Err(r.malformed(28, "a positive sample count", samples.to_string()));
    }
    // Never trust header counts for allocation: they must match the file size exactly.
    let expected = (points as u64) * (samples as u64) * 12 + HEADER_BYTES as u64;
    if expected != bytes.len() as u64 {
        return Err(r.malformed(
            HEADER_BYTES,
            format!("{expected} bytes for {samples} samples of {points} points"),
            format!("{} bytes", bytes.len()),
        ));
    }
    let frames = decode_floats(&bytes[HEADER_BYTES..], false);
    if let Some(idx) = frames.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(r.malformed(
            HEADER_BYTES + idx * 12,
            "finite coordinates",
            format!(
                "non-finite position at sample {}, point {}",
                idx / points as usize,
                idx % points as usize
            ),
        ));
    }
    Ok(PointCache {
        points: points as usize,
        frames,
        start_frame,
        sample_rate,
    })
}

/// Serialises a cache; `parse_pc2(write_pc2(c)) == c` byte for byte.
pub fn write_pc2(cache: &PointCache) -> Vec<u8> {
    let samples = cache.frames.len() / cache.points.max(1);
    let mut out = Vec::with_capacity(HEADER_BYTES + cache.frames.len() * 12);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&1i32.to_le_bytes());
    out.extend_from_slice(&(cache.points as i32).to_le_bytes());
    out.extend_from_slice(&cache.start_frame.to_le_bytes());
    out.extend_from_slice(&cache.sample_rate.to_le_bytes());
    out.extend_from_slice(&(samples as i32).to_le_bytes());
    for p in &cache.frames {
        for c in p {
            out.extend_from_slice(&c.to_le_bytes());
        }
    }
    out
}

pub(crate) fn decode_floats(bytes: &[u8], big_endian: bool) -> Vec<[f32; 3]> {
    bytes
        .chunks_exact(12)
        .map(|c| {
            let f = |o: usize| {
                let b: [u8; 4] = c[o..o + 4].try_into().unwrap();
                if big_endian {
                    f32::from_be_bytes(b)
                } else {
                    f32::from_le_bytes(b)
                }
            };
            [f(0), f(4), f(8)]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> PointCache {
        PointCache {
            points: 2,
            frames: vec![[0.0, 1.0, 2.0], [3.0, 4.0, 5.0], [6.0, 7.0, 8.0], [9.0, 10.0, 11.5]],
            start_frame: 0.0,
            sample_rate: 1.0,
        }
    }

    #[test]
    fn round_trip_is_byte_exact() {
        let bytes = write_pc2(&sample());
        let back = parse_pc2(&bytes, Path::new("a.pc2")).unwrap();
        assert_eq!(back, sample());
        assert_eq!(write_pc2(&back), bytes);
    }

    #[test]
    fn rejects_malformed_headers() {
        let good = write_pc2(&sample());
        let p = Path::new("x.pc2");
        let mut bad_magic = good.clone();
        bad_magic[0] = b'X';
        assert!(parse_pc2(&bad_magic, p).unwrap_err().to_string().contains("magic"));
        assert!(parse_pc2(&good[..20], p).unwrap_err().to_string().contains("end of file"));
        assert!(parse_pc2(&good[..good.len() - 4], p)
            .unwrap_err()
            .to_string()
            .contains("bytes for 2 samples"));
        let mut huge = good.clone();
        huge[16..20].copy_from_slice(&i32::MAX.to_le_bytes());
        assert!(parse_pc2(&huge, p).is_err());
        let mut neg = good.clone();
        neg[28..32].copy_from_slice(&(-1i32).to_le_bytes());
        assert!(parse_pc2(&neg, p).unwrap_err().to_string().contains("positive sample count"));
        let mut nan = good.clone();
        nan[32..36].copy_from_slice(&f32::NAN.to_le_bytes());
        assert!(parse_pc2(&nan, p).unwrap_err().to_string().contains("non-finite"));
        let mut ver = good;
        ver[12] = 2;
        assert!(parse_pc2(&ver, p).unwrap_err().to_string().contains("version"));
    }
}
