//! The plain intermediate representation between readers, the solver and writers.
//! Index letters: i = vertex, t = frame.

use std::path::PathBuf;

/// What a reader saw, kept for reports and `rigmo inspect`.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct SourceInfo {
    pub path: PathBuf,
    /// Reader name: "pc2", "mdd", "obj-folder", "gltf", "alembic".
    pub format: String,
    /// Mesh or node name where the format has one.
    pub name: Option<String>,
    /// Up axis as the source states it ("Y", "Z"), when it does.
    pub up_axis: Option<String>,
    /// Files the sequence was read from (cache + topology), for `--deps`.
    pub files: Vec<PathBuf>,
    /// Things the reader accepted but a user should know about.
    pub warnings: Vec<String>,
}

/// A vertex animation: a rest mesh and its positions per frame.
#[derive(Clone, Debug)]
pub struct AnimatedMesh {
    /// [T, N] frame-major positions; frame 0 is the rest pose.
    pub frames: Vec<[f32; 3]>,
    /// [F] triangles into 0..N, counter-clockwise.
    pub triangles: Vec<[u32; 3]>,
    pub vertices: usize,
    pub fps: f64,
    pub source: SourceInfo,
}

impl AnimatedMesh {
    pub fn frame_count(&self) -> usize {
        self.frames.len().checked_div(self.vertices).unwrap_or(0)
    }

    /// [N] positions of frame `t`.
    pub fn frame(&self, t: usize) -> &[[f32; 3]] {
        &self.frames[t * self.vertices..(t + 1) * self.vertices]
    }

    pub fn rest(&self) -> &[[f32; 3]] {
        self.frame(0)
    }

    /// Checks the invariants every writer and the solver rely on.
    pub fn validate(&self) -> Result<(), crate::ConvertError> {
        let path = &self.source.path;
        if self.vertices == 0 {
            return Err(crate::ConvertError::invalid(path, "the mesh has no vertices"));
        }
        if self.frames.is_empty() || !self.frames.len().is_multiple_of(self.vertices) {
            return Err(crate::ConvertError::invalid(
                path,
                format!(
                    "{} positions is not a whole number of frames of {} vertices",
                    self.frames.len(),
                    self.vertices
                ),
            ));
        }
        if let Some(idx) = self.frames.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(crate::ConvertError::invalid(
                path,
                format!(
                    "non-finite position at frame {}, vertex {}",
                    idx / self.vertices,
                    idx % self.vertices
                ),
            ));
        }
        for (f, tri) in self.triangles.iter().enumerate() {
            if let Some(&bad) = tri.iter().find(|&&v| v as usize >= self.vertices) {
                return Err(crate::ConvertError::invalid(
                    path,
                    format!("triangle {f} references vertex {bad}, but the mesh has {} vertices", self.vertices),
                ));
            }
        }
        if !(self.fps.is_finite() && self.fps > 0.0) {
            return Err(crate::ConvertError::invalid(
                path,
                format!("frame rate {} is not a positive number", self.fps),
            ));
        }
        Ok(())
    }
}
