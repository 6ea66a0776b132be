//! Network sizes. `paper` follows section 4 of the paper; `cpu` is sized so a useful model
//! trains on a 2-core machine; `tiny` is for tests.

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Config {
    /// Model width H.
    pub hidden: usize,
    pub heads: usize,
    /// Neighbour-attention blocks over the canonical frame (rigging branch).
    pub rig_layers: usize,
    /// Neighbour-attention blocks over per-frame displacements (motion branch).
    pub motion_layers: usize,
    /// Cross-attention layers from bone tokens to point features (rig head, posteriors).
    pub cross_layers: usize,
    /// Bone tokens K.
    pub bones: usize,
    /// Window length T (frames 1..T-1 are predicted from frame 0).
    pub frames: usize,
    /// Points the encoder sees at most (farthest point sampling above that).
    pub points: usize,
    /// Neighbour slots per point.
    pub neighbors: usize,
    /// Latent width per bone per frame.
    pub z_local: usize,
    /// Root latent width per frame.
    pub z_root: usize,
}

impl Config {
    pub fn paper() -> Config {
        Config {
            hidden: 256,
            heads: 8,
            rig_layers: 6,
            motion_layers: 6,
            cross_layers: 4,
            bones: 48,
            frames: 20,
            points: 5000,
            neighbors: 5,
            z_local: 128,
            z_root: 64,
        }
    }

    /// Sized by measurement on the 2-core development machine (`probe_step_time`): about
    /// 1 s per training step at batch 4.
    pub fn cpu() -> Config {
        Config {
            hidden: 64,
            heads: 4,
            rig_layers: 2,
            motion_layers: 1,
            cross_layers: 1,
            bones: 32,
            frames: 8,
            points: 256,
            neighbors: 8,
            z_local: 16,
            z_root: 8,
        }
    }

    pub fn tiny() -> Config {
        Config {
            hidden: 16,
            heads: 2,
            rig_layers: 1,
            motion_layers: 1,
            cross_layers: 1,
            bones: 4,
            frames: 4,
            points: 64,
            neighbors: 4,
            z_local: 4,
            z_root: 2,
        }
    }

    pub fn by_name(name: &str) -> Option<Config> {
        match name {
            "paper" => Some(Config::paper()),
            "cpu" => Some(Config::cpu()),
            "tiny" => Some(Config::tiny()),
            _ => None,
        }
    }
}
