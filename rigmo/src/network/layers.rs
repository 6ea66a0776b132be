//! Building blocks, all differentiable: candle's fused layer norm and last-dim softmax
//! have no backward pass, so these are composed from plain tensor ops.

use super::Config;
use candle_core::{Module, Result, Tensor, D};
use candle_nn::{linear, Linear, VarBuilder};

/// Layer norm over the last dimension, composed so gradients flow.
pub struct LayerNorm {
    weight: Tensor,
    bias: Tensor,
}

impl LayerNorm {
    pub fn new(dim: usize, vb: VarBuilder) -> Result<Self> {
        Ok(LayerNorm {
            weight: vb.get_with_hints(dim, "weight", candle_nn::Init::Const(1.0))?,
            bias: vb.get_with_hints(dim, "bias", candle_nn::Init::Const(0.0))?,
        })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mean = x.mean_keepdim(D::Minus1)?;
        let centred = x.broadcast_sub(&mean)?;
        let var = centred.sqr()?.mean_keepdim(D::Minus1)?;
        let normed = centred.broadcast_div(&(var + 1e-5)?.sqrt()?)?;
        normed.broadcast_mul(&self.weight)?.broadcast_add(&self.bias)
    }
}

/// Two-layer GELU MLP (4x expansion).
pub struct Mlp {
    fc1: Linear,
    fc2: Linear,
}

impl Mlp {
    pub fn new(dim: usize, out: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Mlp {
            fc1: linear(dim, 4 * dim, vb.pp("fc1"))?,
            fc2: linear(4 * dim, out, vb.pp("fc2"))?,
        })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.fc2.forward(&self.fc1.forward(x)?.gelu()?)
    }
}

/// Splits [.., L, H] into heads [.., heads, L, H/heads] (leading dims flattened to one).
fn split_heads(x: &Tensor, heads: usize) -> Result<Tensor> {
    let (b, l, h) = x.dims3()?;
    x.reshape((b, l, heads, h / heads))?.transpose(1, 2)?.contiguous()
}

/// Multi-head attention from queries [B, Lq, H] to keys/values [B, Lk, H].
pub struct Attention {
    q: Linear,
    k: Linear,
    v: Linear,
    o: Linear,
    heads: usize,
}

impl Attention {
    pub fn new(cfg: &Config, vb: VarBuilder) -> Result<Self> {
        Attention::with_dims(cfg.hidden, cfg.heads, vb)
    }

    pub fn with_dims(h: usize, heads: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Attention {
            q: linear(h, h, vb.pp("q"))?,
            k: linear(h, h, vb.pp("k"))?,
            v: linear(h, h, vb.pp("v"))?,
            o: linear(h, h, vb.pp("o"))?,
            heads,
        })
    }

    /// [B, Lq, H] × [B, Lk, H] → [B, Lq, H]
    pub fn forward(&self, queries: &Tensor, keys: &Tensor) -> Result<Tensor> {
        self.forward_biased(queries, keys, None)
    }

    /// As `forward`, with an additive score bias [B, 1, Lq or 1, Lk] (a large negative
    /// value hides a key).
    pub fn forward_biased(&self, queries: &Tensor, keys: &Tensor, bias: Option<&Tensor>) -> Result<Tensor> {
        let (b, lq, h) = queries.dims3()?;
        let d = h / self.heads;
        let q = split_heads(&self.q.forward(queries)?, self.heads)?;
        let k = split_heads(&self.k.forward(keys)?, self.heads)?;
        let v = split_heads(&self.v.forward(keys)?, self.heads)?;
        let mut scores = (q.matmul(&k.t()?)? / (d as f64).sqrt())?;
        if let Some(bias) = bias {
            scores = scores.broadcast_add(bias)?;
        }
        let p = candle_nn::ops::softmax(&scores, D::Minus1)?;
        let out = p.matmul(&v)?.transpose(1, 2)?.reshape((b, lq, h))?;
        self.o.forward(&out)
    }
}

/// Pre-norm residual block: x + attn(LN(x), LN(ctx)), then x + MLP(LN(x)).
pub struct CrossBlock {
    norm_q: LayerNorm,
    norm_kv: LayerNorm,
    attn: Attention,
    norm_mlp: LayerNorm,
    mlp: Mlp,
}

impl CrossBlock {
    pub fn new(cfg: &Config, vb: VarBuilder) -> Result<Self> {
        CrossBlock::with_dims(cfg.hidden, cfg.heads, vb)
    }

    pub fn with_dims(h: usize, heads: usize, vb: VarBuilder) -> Result<Self> {
        Ok(CrossBlock {
            norm_q: LayerNorm::new(h, vb.pp("norm_q"))?,
            norm_kv: LayerNorm::new(h, vb.pp("norm_kv"))?,
            attn: Attention::with_dims(h, heads, vb.pp("attn"))?,
            norm_mlp: LayerNorm::new(h, vb.pp("norm_mlp"))?,
            mlp: Mlp::new(h, h, vb.pp("mlp"))?,
        })
    }

    /// Self-attention when `ctx` is `x`.
    pub fn forward(&self, x: &Tensor, ctx: &Tensor) -> Result<Tensor> {
        let x = (x + self.attn.forward(&self.norm_q.forward(x)?, &self.norm_kv.forward(ctx)?)?)?;
        &x + self.mlp.forward(&self.norm_mlp.forward(&x)?)?
    }
}

/// Topology-aware attention: each point attends over its neighbour slots only (softmax
/// over the j slots), pre-norm residual, then an MLP.
pub struct NeighborBlock {
    norm: LayerNorm,
    q: Linear,
    k: Linear,
    v: Linear,
    o: Linear,
    norm_mlp: LayerNorm,
    mlp: Mlp,
    heads: usize,
}

impl NeighborBlock {
    pub fn new(cfg: &Config, vb: VarBuilder) -> Result<Self> {
        let h = cfg.hidden;
        Ok(NeighborBlock {
            norm: LayerNorm::new(h, vb.pp("norm"))?,
            q: linear(h, h, vb.pp("q"))?,
            k: linear(h, h, vb.pp("k"))?,
            v: linear(h, h, vb.pp("v"))?,
            o: linear(h, h, vb.pp("o"))?,
            norm_mlp: LayerNorm::new(h, vb.pp("norm_mlp"))?,
            mlp: Mlp::new(h, h, vb.pp("mlp"))?,
            heads: cfg.heads,
        })
    }

    /// x [B, N, H]; neighbours: flat row indices [B·N·J] into x viewed as [B·N, H]
    /// (built by `data::batch`). Returns [B, N, H].
    pub fn forward(&self, x: &Tensor, neighbors: &Tensor, slots: usize) -> Result<Tensor> {
        let (b, n, h) = x.dims3()?;
        let d = h / self.heads;
        let y = self.norm.forward(x)?;
        let flat = y.reshape((b * n, h))?;
        let q = self.q.forward(&flat)?.reshape((b * n, 1, self.heads, d))?;
        // Project once per point, then gather: J times fewer matmul rows than projecting
        // the gathered neighbours.
        let k = self
            .k
            .forward(&flat)?
            .index_select(neighbors, 0)?
            .reshape((b * n, slots, self.heads, d))?;
        let v = self
            .v
            .forward(&flat)?
            .index_select(neighbors, 0)?
            .reshape((b * n, slots, self.heads, d))?;
        let scores = (q.broadcast_mul(&k)?.sum(D::Minus1)? / (d as f64).sqrt())?; // [B·N, J, heads]
        let p = candle_nn::ops::softmax(&scores, 1)?.unsqueeze(D::Minus1)?;
        let out = p.broadcast_mul(&v)?.sum(1)?.reshape((b * n, h))?;
        let x = (x + self.o.forward(&out)?.reshape((b, n, h))?)?;
        &x + self.mlp.forward(&self.norm_mlp.forward(&x)?)?
    }
}

/// Sinusoidal-free learned frame embedding table [frames, H].
pub fn frame_embedding(frames: usize, hidden: usize, vb: VarBuilder) -> Result<Tensor> {
    vb.get_with_hints(
        (frames, hidden),
        "frame_embedding",
        candle_nn::Init::Randn { mean: 0.0, stdev: 0.02 },
    )
}
