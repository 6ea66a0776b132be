//! MDD point cache (big-endian): frame count, point count, one float32 time per frame, then
//! frames × points × 3 float32. Blender's exporter writes one extra block (the rest pose)
//! before the frames its header counts; that layout is recognised by the file size.

use super::bytes::ByteReader;
use super::pc2::decode_floats;
use crate::ConvertError;
use std::path::Path;

#[derive(Clone, Debug, PartialEq)]
pub struct MddCache {
    pub points: usize,
    /// [T] seconds.
    pub times: Vec<f32>,
    /// [T, N]
    pub frames: Vec<[f32; 3]>,
    /// The file held Blender's extra leading rest-pose block (dropped here).
    pub extra_rest_block: Option<Vec<[f32; 3]>>,
}

pub fn parse_mdd(bytes: &[u8], path: &Path) -> Result<MddCache, ConvertError> {
    let mut r = ByteReader::new(bytes, path);
    let frames = r.i32_be("frame count")?;
    let points = r.i32_be("point count")?;
    if frames <= 0 {
        return Err(r.malformed(0, "a positive frame count", frames.to_string()));
    }
    if points <= 0 {
        return Err(r.malformed(4, "a positive point count", points.to_string()));
    }
    let (f, p) = (frames as u64, points as u64);
    let plain = 8 + 4 * f + f * p * 12;
    let blender = plain + p * 12;
    let len = bytes.len() as u64;
    if len != plain && len != blender {
        return Err(r.malformed(
            8,
            format!("{plain} bytes for {frames} frames of {points} points (or {blender} as Blender writes it)"),
            format!("{len} bytes"),
        ));
    }
    let mut times = Vec::with_capacity(frames as usize);
    for _ in 0..frames {
        times.push(r.f32_be("frame time")?);
    }
    let data = &bytes[r.pos..];
    let mut all = decode_floats(data, true);
    if let Some(idx) = all.iter().position(|q| !q.iter().all(|c| c.is_finite())) {
        return Err(r.malformed(
            r.pos + idx * 12,
            "finite coordinates",
            format!(
                "non-finite position at block {}, point {}",
                idx / points as usize,
                idx % points as usize
            ),
        ));
    }
    let extra_rest_block = if len == blender {
        Some(all.drain(..points as usize).collect())
    } else {
        None
    };
    Ok(MddCache {
        points: points as usize,
        times,
        frames: all,
        extra_rest_block,
    })
}

/// Serialises in the plain layout (no extra block); `parse_mdd(write_mdd(c)) == c`.
pub fn write_mdd(cache: &MddCache) -> Vec<u8> {
    let frames = cache.times.len();
    let mut out = Vec::with_capacity(8 + 4 * frames + cache.frames.len() * 12);
    out.extend_from_slice(&(frames as i32).to_be_bytes());
    out.extend_from_slice(&(cache.points as i32).to_be_bytes());
    for t in &cache.times {
        out.extend_from_slice(&t.to_be_bytes());
    }
    if let Some(rest) = &cache.extra_rest_block {
        for p in rest {
            for c in p {
                out.extend_from_slice(&c.to_be_bytes());
            }
        }
    }
    for p in &cache.frames {
        for c in p {
            out.extend_from_slice(&c.to_be_bytes());
        }
    }
    out
}

/// Frames per second implied by the time column when it is uniform.
pub fn fps_from_times(times: &[f32]) -> Option<f64> {
    if times.len() < 2 {
        return None;
    }
    let dt = (times[times.len() - 1] as f64 - times[0] as f64) / (times.len() - 1) as f64;
    if !(dt > 0.0) {
        return None;
    }
    let uniform = times.windows(2).all(|w| ((w[1] - w[0]) as f64 - dt).abs() <= 1e-3 * dt);
    if uniform {
        Some(1.0 / dt)
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(extra: bool) -> MddCache {
        MddCache {
            points: 2,
            times: vec![0.0, 0.04],
            frames: vec![[0.0, 1.0, 2.0], [3.0, 4.0, 5.0], [6.0, 7.0, 8.0], [9.0, 10.0, 11.5]],
            extra_rest_block: if extra { Some(vec![[0.5; 3], [0.25; 3]]) } else { None },
        }
    }

    #[test]
    fn round_trips_both_layouts() {
        for extra in [false, true] {
            let bytes = write_mdd(&sample(extra));
            let back = parse_mdd(&bytes, Path::new("a.mdd")).unwrap();
            assert_eq!(back, sample(extra));
            assert_eq!(write_mdd(&back), bytes);
        }
        assert!((fps_from_times(&sample(false).times).unwrap() - 25.0).abs() < 1e-3);
    }

    #[test]
    fn rejects_malformed_headers() {
        let good = write_mdd(&sample(false));
        let p = Path::new("x.mdd");
        assert!(parse_mdd(&good[..6], p).unwrap_err().to_string().contains("end of file"));
        assert!(parse_mdd(&good[..good.len() - 1], p)
            .unwrap_err()
            .to_string()
            .contains("bytes for 2 frames"));
        let mut neg = good.clone();
        neg[0..4].copy_from_slice(&(-5i32).to_be_bytes());
        assert!(parse_mdd(&neg, p).unwrap_err().to_string().contains("positive frame count"));
        let mut huge = good;
        huge[4..8].copy_from_slice(&i32::MAX.to_be_bytes());
        assert!(parse_mdd(&huge, p).is_err());
    }
}
