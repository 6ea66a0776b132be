//! The rig a solve produces and writers consume: Gaussian bones, sparse influences, a root
//! SE(3) track and per-bone tracks, each bone's a rigid motion or, where the stretch rounds
//! gave it one, an affine map whose singular values are products of two float16 values
//! ([`crate::solver::scale`]).
//! Index letters: i = vertex, k = bone, t = frame.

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
    /// mapping rest-pose points to frame t. Its `rot` is a rotation, or for a stretched bone
    /// ([`Rig::is_scaled`]) a linear map U·diag(σ)·Vᵀ of positive determinant whose
    /// singular values σ are products of two float16 values ([`Rig::bone_scale`],
    /// [`Rig::bone_keys`], [`crate::math::split_to_f16_pair`]).
    pub local: Vec<Rigid>,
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

    /// The stretch of bone `j` at frame `t`: its map's singular values, largest first, as
    /// the files hold them ([`Rigid::stretch`]); exactly 1 for a rigid motion.
    pub fn bone_scale(&self, t: usize, j: usize) -> DVec3 {
        self.local[t * self.bones.len() + j].stretch()
    }

    /// Whether bone `j`'s track stretches in some frame (the writers give only those bones
    /// a stretch node and a scale track).
    pub fn is_scaled(&self, j: usize) -> bool {
        (0..self.frame_count()).any(|t| self.bone_scale(t, j) != DVec3::ONE)
    }

    /// Bone `j`'s joint in the bind pose: at its Gaussian centre, with the root's axes.
    pub fn bind_joint(&self, j: usize) -> Rigid {
        Rigid::translation(self.bones[j].center)
    }

    /// [T] bone `j`'s motion relative to the root as the files write it ([`BoneKey`]). A
    /// rigid bone's key is its rotation and the image of its centre. A stretched bone's map
    /// is split by its singular value decomposition, whose axes may be reordered and
    /// turned by half-turns without changing the map: each frame takes the choice nearest
    /// the frame before, so the tracks move smoothly and interpolate sensibly between keys.
    pub fn bone_keys(&self, j: usize) -> Vec<BoneKey> {
        let k = self.bones.len();
        let center = self.bones[j].center;
        let scaled = self.is_scaled(j);
        let mut last: Option<(DMat3, DMat3)> = None;
        (0..self.frame_count())
            .map(|t| {
                let m = self.local[t * k + j];
                let translation = m.apply(center);
                if !scaled {
                    return BoneKey {
                        translation,
                        rotation: m.rot,
                        scale: DVec3::ONE,
                        joint_rotation: DMat3::IDENTITY,
                    };
                }
                let (u, sigma, v) = crate::math::singular_parts(&m.rot);
                let (u, sigma, v) = match last {
                    None => (u, sigma, v),
                    Some((lu, lv)) => nearest_arrangement(u, sigma, v, lu, lv),
                };
                last = Some((u, v));
                BoneKey {
                    translation,
                    rotation: u,
                    scale: DVec3::from_array(sigma.to_array().map(crate::math::round_to_f16_pair)),
                    joint_rotation: v.transpose(),
                }
            })
            .collect()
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

    /// Builds the local tracks from full bone motions `world` [T, K] and a root track [T].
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

/// One frame of a bone's motion relative to the root as the files write it
/// ([`Rig::bone_keys`]): a node at `translation` turned by `rotation` (U) and scaled by
/// `scale` (σ, each a product of two float16 values) along its own axes, and the bone's joint under it turned by
/// `joint_rotation` (W = Vᵀ), bound at the bone's centre with the root's axes. The joint's
/// matrix is T(translation)·U·diag(σ)·W·T(−centre), the bone's map. A rigid bone has σ = 1
/// and W = I, so one node holds it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoneKey {
    pub translation: DVec3,
    pub rotation: DMat3,
    pub scale: DVec3,
    pub joint_rotation: DMat3,
}

/// The arrangement of U·diag(σ)·Vᵀ nearest `last_u` and `last_v`: the same permutation and
/// the same sign changes applied to the columns of U and of V (and the permutation to σ),
/// which leave the map as it is, among those that keep U and V rotations.
fn nearest_arrangement(u: DMat3, sigma: DVec3, v: DMat3, last_u: DMat3, last_v: DMat3) -> (DMat3, DVec3, DMat3) {
    const ORDERS: [[usize; 3]; 6] = [[0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]];
    let (uc, vc, s) = ([u.x_axis, u.y_axis, u.z_axis], [v.x_axis, v.y_axis, v.z_axis], sigma.to_array());
    let mut best = (f64::INFINITY, u, sigma, v);
    for order in ORDERS {
        for signs in 0..8u32 {
            let sign = |c: usize| if signs >> c & 1 == 1 { -1.0 } else { 1.0 };
            let nu = DMat3::from_cols(uc[order[0]] * sign(0), uc[order[1]] * sign(1), uc[order[2]] * sign(2));
            if nu.determinant() < 0.0 {
                continue;
            }
            let nv = DMat3::from_cols(vc[order[0]] * sign(0), vc[order[1]] * sign(1), vc[order[2]] * sign(2));
            let gap = [nu - last_u, nv - last_v]
                .iter()
                .map(|d| d.to_cols_array().iter().map(|x| x * x).sum::<f64>())
                .sum::<f64>();
            if gap < best.0 {
                best = (gap, nu, DVec3::new(s[order[0]], s[order[1]], s[order[2]]), nv);
            }
        }
    }
    (best.1, best.2, best.3)
}
