//! The rig a solve produces and writers consume: Gaussian bones, sparse influences, a root
//! SE(3) track and per-bone SE(3) tracks, each bone's optionally with a float16 stretch
//! along its own axes ([`crate::solver::scale`]). Index letters: i = vertex, k = bone,
//! t = frame.

use crate::gaussian::GaussianBone;
use crate::math::Rigid;
use crate::skinning::{skin_points_lbs, Influences};
use glam::{DMat3, DVec3};

#[derive(Clone, Debug)]
pub struct Rig {
    /// [K] Gaussian bones in the rest pose; each bone's joint sits at its centre.
    pub bones: Vec<GaussianBone>,
    /// [N] top-4 influences; bone indices are into `bones`.
    pub influences: Vec<Influences>,
    /// [T] root motion T_root(t).
    pub root: Vec<Rigid>,
    /// [T, K] local motion T_k,local(t), so the bone's full motion is T_root · T_k,local,
    /// mapping rest-pose points to frame t. Its `rot` is R·U·S·Uᵀ: a rotation R after a
    /// stretch S along the bone's axes U ([`Rig::axes`], [`Rig::bone_scale`]; S = I unless
    /// the stretch rounds gave the bone one).
    pub local: Vec<Rigid>,
    /// [K] each bone's stretch axes (orthonormal columns, determinant +1), its joint's bind
    /// orientation in the files: a joint's scale acts along its own axes. The identity for
    /// a bone without a stretch, so a rigid rig's joints are bound by translation alone.
    pub axes: Vec<DMat3>,
    /// [N] bind positions the weights and tracks were fitted to, where the solver moved
    /// them off the sequence's first frame ([`crate::solver::rest`]); `None`: the first
    /// frame is the bind pose.
    pub rest: Option<Vec<DVec3>>,
}

impl Rig {
    pub fn bone_count(&self) -> usize {
        self.bones.len()
    }

    pub fn frame_count(&self) -> usize {
        self.root.len()
    }

    /// The stretch of bone `j` at frame `t` along each of its axes
    /// ([`crate::solver::scale`]), rounded to float16 as the solver keeps it: exactly 1 for
    /// a rigid motion. Its joint's scale key.
    pub fn bone_scale(&self, t: usize, j: usize) -> DVec3 {
        let s = self.local[t * self.bones.len() + j].axis_scales(&self.axes[j]);
        DVec3::from_array(s.to_array().map(crate::math::round_to_f16))
    }

    /// Whether bone `j`'s track has a scale other than 1 in some frame (the writers give
    /// only those bones a scale track).
    pub fn is_scaled(&self, j: usize) -> bool {
        (0..self.frame_count()).any(|t| self.bone_scale(t, j) != DVec3::ONE)
    }

    /// Bone `j`'s joint in the bind pose: at its Gaussian centre, oriented along its axes.
    pub fn bind_joint(&self, j: usize) -> Rigid {
        Rigid::new(self.axes[j], self.bones[j].center)
    }

    /// Gives each bone the stretch axes `axes` [K] where it is scaled ([`Rig::is_scaled`]
    /// under them) and the identity where it is not.
    pub fn set_axes(&mut self, axes: Vec<DMat3>) {
        self.axes = axes;
        for j in 0..self.bones.len() {
            if !self.is_scaled(j) {
                self.axes[j] = DMat3::IDENTITY;
            }
        }
    }

    /// How many bones [`Rig::is_scaled`].
    pub fn scaled_bones(&self) -> usize {
        (0..self.bones.len()).filter(|&j| self.is_scaled(j)).count()
    }

    /// T_k(t) = T_root(t) · T_k,local(t), [K] for one frame.
    pub fn bone_transforms(&self, t: usize) -> Vec<Rigid> {
        let k = self.bones.len();
        self.local[t * k..(t + 1) * k].iter().map(|l| self.root[t].compose(l)).collect()
    }

    /// Builds the local tracks from full bone motions `world` [T, K] and a root track [T];
    /// every bone's axes are the identity ([`Rig::set_axes`] sets a stretched rig's).
    pub fn from_world_tracks(bones: Vec<GaussianBone>, influences: Vec<Influences>, root: Vec<Rigid>, world: &[Rigid]) -> Rig {
        let k = bones.len();
        let local = world
            .iter()
            .enumerate()
            .map(|(idx, m)| root[idx / k.max(1)].inverse().compose(m))
            .collect();
        Rig {
            bones,
            influences,
            root,
            local,
            axes: vec![DMat3::IDENTITY; k],
            rest: None,
        }
    }

    /// Skinned positions of frame `t`: [N]. `first` [N] is the sequence's first frame, the
    /// bind pose unless the rig carries its own ([`Rig::rest`]).
    pub fn deform(&self, first: &[DVec3], t: usize) -> Vec<DVec3> {
        skin_points_lbs(self.bind_pose(first), &self.influences, &self.bone_transforms(t))
    }

    /// [N] the bind positions: the rig's own where the solver moved them, else `first`.
    pub fn bind_pose<'a>(&'a self, first: &'a [DVec3]) -> &'a [DVec3] {
        self.rest.as_deref().unwrap_or(first)
    }

    /// Bones that carry weight on at least one vertex.
    pub fn used_bones(&self) -> usize {
        let mut used = vec![false; self.bones.len()];
        for inf in &self.influences {
            for (k, _) in inf.iter() {
                used[k as usize] = true;
            }
        }
        used.iter().filter(|u| **u).count()
    }

    pub fn max_influences_used(&self) -> usize {
        self.influences.iter().map(|i| i.count()).max().unwrap_or(0)
    }
}
