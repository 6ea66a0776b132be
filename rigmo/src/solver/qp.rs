//! The weight step's small problem: `min ½ wᵀ G w − hᵀ w` subject to `w ≥ 0`, `Σ w = 1`,
//! solved exactly by a primal active-set method (m ≤ a dozen candidate bones).

/// Largest candidate set the fixed-size buffers hold.
pub const MAX_CANDIDATES: usize = 31;

/// Where the active-set method starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Start {
    /// At the best single bone.
    Vertex,
    /// At the feasible point already in `w` (non-negative, summing to one): the previous
    /// step's weights, which are usually near the answer, so fewer candidates enter and leave.
    Given,
}

/// Solves in place. `g`: [m, m] row-major (symmetric positive semi-definite), `h`: [m].
/// `w` receives the solution; with [`Start::Given`] it also holds the start.
///
/// G is positive definite in practice, so the minimiser is unique and the start changes
/// only how many active-set iterations reach it.
pub fn simplex_qp(g: &[f64], h: &[f64], m: usize, w: &mut [f64], start: Start) {
    assert!(m <= MAX_CANDIDATES, "at most {MAX_CANDIDATES} candidates");
    // The free set's buffers are sized for the problem: zeroing a 32×32 factor for every
    // 4-bone subset solve was 6% of the time of converting fox_walk. The arithmetic is the
    // same at any size.
    match m {
        0..=7 => simplex_qp_sized::<8>(g, h, m, w, start),
        8..=15 => simplex_qp_sized::<16>(g, h, m, w, start),
        _ => simplex_qp_sized::<32>(g, h, m, w, start),
    }
}

/// [`simplex_qp`] with buffers for up to `S - 1` candidates (one slot more for μ).
fn simplex_qp_sized<const S: usize>(g: &[f64], h: &[f64], m: usize, w: &mut [f64], start: Start) {
    debug_assert!(m > 0 && m < S && g.len() >= m * m && h.len() >= m && w.len() >= m);
    let trace: f64 = (0..m).map(|i| g[i * m + i]).sum::<f64>().max(0.0);
    let delta = 1e-12 * trace / m as f64 + 1e-300;
    let tol = 1e-13 * trace / m as f64;
    // The best single bone: f(e_k) = ½ G_kk − h_k.
    let mut best = 0;
    let mut best_f = f64::INFINITY;
    for k in 0..m {
        let f = 0.5 * g[k * m + k] - h[k];
        if f < best_f {
            best_f = f;
            best = k;
        }
    }
    let given_is_feasible = start == Start::Given && {
        let sum: f64 = w[..m].iter().sum();
        w[..m].iter().all(|v| *v >= 0.0) && (sum - 1.0).abs() < 1e-9
    };
    let mut factor = FreeSet::<S>::new(g, m, delta);
    if given_is_feasible {
        for k in 0..m {
            if w[k] > 0.0 {
                factor.insert(k);
            }
        }
    } else {
        w[..m].fill(0.0);
        w[best] = 1.0;
        factor.insert(best);
    }
    let mut z = [0.0f64; S];
    for _ in 0..(4 * m + 8) {
        let f = factor.len;
        if !factor.solve(h, &mut z) {
            break;
        }
        let all_positive = (0..f).all(|a| z[a] > 0.0);
        if all_positive {
            for a in 0..f {
                w[factor.members[a]] = z[a];
            }
            let mu = z[f];
            // Multipliers of the bound constraints of the fixed variables; w is zero
            // outside the free set, so (G w)_j sums over it alone.
            let mut worst = (0.0, usize::MAX);
            for j in 0..m {
                if factor.contains[j] {
                    continue;
                }
                let row = &g[j * m..(j + 1) * m];
                let gw: f64 = factor.members[..f].iter().map(|&k| row[k] * w[k]).sum();
                let lambda = gw - h[j] + mu;
                if lambda < worst.0 - tol {
                    worst = (lambda, j);
                }
            }
            if worst.1 == usize::MAX {
                return;
            }
            factor.insert(worst.1);
        } else {
            // Move from w towards z until the first free weight reaches zero, and fix it.
            let mut alpha = 1.0;
            for a in 0..f {
                let k = factor.members[a];
                if z[a] <= 0.0 {
                    let step = w[k] / (w[k] - z[a]);
                    if step < alpha {
                        alpha = step;
                    }
                }
            }
            let mut leaving = [0usize; S];
            let mut left = 0;
            for a in 0..f {
                let k = factor.members[a];
                w[k] += alpha * (z[a] - w[k]);
                if w[k] <= 1e-15 {
                    w[k] = 0.0;
                    leaving[left] = k;
                    left += 1;
                }
            }
            if left == f {
                w[..m].fill(0.0);
                w[best] = 1.0;
                return;
            }
            factor.remove(&leaving[..left]);
        }
    }
    // Iteration cap reached (only on degenerate input): keep w feasible.
    let sum: f64 = w[..m].iter().map(|v| v.max(0.0)).sum();
    if sum > 0.0 {
        for v in w[..m].iter_mut() {
            *v = v.max(0.0) / sum;
        }
    } else {
        w[..m].fill(0.0);
        w[best] = 1.0;
    }
}

/// The free set in order of entry, with the Cholesky factor of `G_FF + δI` kept up to date
/// as candidates enter (one row, O(f²)) and rebuilt when some leave. A candidate whose
/// column is nearly a combination of the others' leaves no usable factor; until the set
/// changes again the bordered KKT system is then solved directly.
struct FreeSet<'a, const S: usize> {
    g: &'a [f64],
    m: usize,
    delta: f64,
    members: [usize; S],
    contains: [bool; S],
    len: usize,
    /// [S, S], lower triangle: L with L Lᵀ = G_FF + δI, rows in `members` order.
    l: [[f64; S]; S],
    factored: bool,
}

impl<'a, const S: usize> FreeSet<'a, S> {
    fn new(g: &'a [f64], m: usize, delta: f64) -> Self {
        FreeSet {
            g,
            m,
            delta,
            members: [0; S],
            contains: [false; S],
            len: 0,
            l: [[0.0; S]; S],
            factored: true,
        }
    }

    fn insert(&mut self, k: usize) {
        let r = self.len;
        self.members[r] = k;
        self.contains[k] = true;
        self.len += 1;
        if self.factored {
            self.factored = self.factor_row(r);
        }
    }

    fn remove(&mut self, leaving: &[usize]) {
        let mut kept = 0;
        for a in 0..self.len {
            let k = self.members[a];
            if leaving.contains(&k) {
                self.contains[k] = false;
            } else {
                self.members[kept] = k;
                kept += 1;
            }
        }
        self.len = kept;
        self.factored = (0..kept).all(|r| self.factor_row(r));
    }

    /// Row `r` of L from rows 0..r. False when its pivot is too small to trust.
    fn factor_row(&mut self, r: usize) -> bool {
        let (m, kr) = (self.m, self.members[r]);
        let mut sq = 0.0;
        for c in 0..r {
            let kc = self.members[c];
            let mut v = self.g[kr * m + kc];
            for q in 0..c {
                v -= self.l[r][q] * self.l[c][q];
            }
            v /= self.l[c][c];
            self.l[r][c] = v;
            sq += v * v;
        }
        let diag = self.g[kr * m + kr] + self.delta;
        let pivot = diag - sq;
        // Below this the pivot is mostly rounding error of the sum it came from.
        if !(pivot > 1e-10 * diag) {
            return false;
        }
        self.l[r][r] = pivot.sqrt();
        true
    }

    /// The KKT system on the free set, `[G_FF + δI, 1; 1ᵀ, 0] [z; μ] = [h_F; 1]`: z into
    /// `out[..f]`, μ into `out[f]`. With the factor, z = a − μ b for a = (G+δI)⁻¹ h_F and
    /// b = (G+δI)⁻¹ 1, and μ makes Σ z = 1.
    fn solve(&self, h: &[f64], out: &mut [f64; S]) -> bool {
        let f = self.len;
        if !self.factored {
            return solve_equality(self.g, h, self.m, &self.members[..f], self.delta, out);
        }
        let mut a = [0.0f64; S];
        let mut b = [0.0f64; S];
        for r in 0..f {
            let (mut sa, mut sb) = (h[self.members[r]], 1.0);
            for c in 0..r {
                let l = self.l[r][c];
                sa -= l * a[c];
                sb -= l * b[c];
            }
            let d = self.l[r][r];
            a[r] = sa / d;
            b[r] = sb / d;
        }
        for r in (0..f).rev() {
            let (mut sa, mut sb) = (a[r], b[r]);
            for c in (r + 1)..f {
                let l = self.l[c][r];
                sa -= l * a[c];
                sb -= l * b[c];
            }
            let d = self.l[r][r];
            a[r] = sa / d;
            b[r] = sb / d;
        }
        let sum_a: f64 = a[..f].iter().sum();
        let sum_b: f64 = b[..f].iter().sum();
        if !(sum_b > 0.0) {
            return solve_equality(self.g, h, self.m, &self.members[..f], self.delta, out);
        }
        let mu = (sum_a - 1.0) / sum_b;
        for r in 0..f {
            out[r] = a[r] - mu * b[r];
            if !out[r].is_finite() {
                return false;
            }
        }
        out[f] = mu;
        true
    }
}

/// KKT system on the free set: `[G_FF + δI, 1; 1ᵀ, 0] [z; μ] = [h_F; 1]`, by Gaussian
/// elimination with partial pivoting. Writes z into `out[..f]` and μ into `out[f]`.
///
/// The constraint's row and column are scaled by σ, the mean of G_FF's diagonal, so that
/// every entry the pivoting compares is a squared length: with plain ones, the pivot
/// order (and so the rounding) depended on the sequence's units.
fn solve_equality(g: &[f64], h: &[f64], m: usize, idx: &[usize], delta: f64, out: &mut [f64]) -> bool {
    let f = idx.len();
    let n = f + 1;
    let mut buffer = [0.0f64; 33 * 34];
    let a = &mut buffer[..n * (n + 1)];
    let cols = n + 1;
    let sigma = idx.iter().map(|&k| g[k * m + k]).sum::<f64>() / f as f64;
    let sigma = if sigma > 0.0 && sigma.is_finite() { sigma } else { 1.0 };
    for (r, &kr) in idx.iter().enumerate() {
        for (c, &kc) in idx.iter().enumerate() {
            a[r * cols + c] = g[kr * m + kc] + if r == c { delta } else { 0.0 };
        }
        a[r * cols + f] = sigma;
        a[r * cols + n] = h[kr];
        a[f * cols + r] = sigma;
    }
    a[f * cols + f] = 0.0;
    a[f * cols + n] = sigma;
    for col in 0..n {
        let mut piv = col;
        for r in (col + 1)..n {
            if a[r * cols + col].abs() > a[piv * cols + col].abs() {
                piv = r;
            }
        }
        if a[piv * cols + col].abs() < 1e-300 {
            return false;
        }
        if piv != col {
            for c in 0..cols {
                a.swap(col * cols + c, piv * cols + c);
            }
        }
        let d = a[col * cols + col];
        for r in (col + 1)..n {
            let factor = a[r * cols + col] / d;
            if factor != 0.0 {
                for c in col..cols {
                    a[r * cols + c] -= factor * a[col * cols + c];
                }
            }
        }
    }
    for r in (0..n).rev() {
        let mut s = a[r * cols + n];
        for c in (r + 1)..n {
            s -= a[r * cols + c] * out[c];
        }
        out[r] = s / a[r * cols + r];
        if !out[r].is_finite() {
            return false;
        }
    }
    // The unknown solved for is μ/σ.
    out[f] *= sigma;
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    fn objective(g: &[f64], h: &[f64], w: &[f64]) -> f64 {
        let m = h.len();
        let mut f = 0.0;
        for i in 0..m {
            for j in 0..m {
                f += 0.5 * w[i] * g[i * m + j] * w[j];
            }
            f -= h[i] * w[i];
        }
        f
    }

    #[test]
    fn interior_solution_is_exact() {
        // Target = 0.3 a + 0.7 b with orthonormal a, b: G = I, h = (0.3, 0.7, 0).
        let g = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        let h = [0.3, 0.7, 0.0];
        let mut w = [0.0; 3];
        simplex_qp(&g, &h, 3, &mut w, Start::Vertex);
        assert!((w[0] - 0.3).abs() < 1e-9 && (w[1] - 0.7).abs() < 1e-9 && w[2].abs() < 1e-9, "{w:?}");
    }

    #[test]
    fn bound_constraints_hold_and_beat_a_grid() {
        let g = [2.0, 0.5, 0.1, 0.5, 1.0, 0.3, 0.1, 0.3, 3.0];
        let h = [-1.0, 2.0, 0.5];
        let mut w = [0.0; 3];
        simplex_qp(&g, &h, 3, &mut w, Start::Vertex);
        assert!(w.iter().all(|v| *v >= 0.0));
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        let fw = objective(&g, &h, &w);
        for a in 0..=50 {
            for b in 0..=(50 - a) {
                let c = 50 - a - b;
                let v = [a as f64 / 50.0, b as f64 / 50.0, c as f64 / 50.0];
                assert!(fw <= objective(&g, &h, &v) + 1e-12);
            }
        }
    }

    /// G = AᵀA for m columns of a random [rows, m] matrix, h = Aᵀv: a vertex's normal
    /// equations, as the weight step builds them.
    #[test]
    fn the_buffer_size_does_not_change_the_answer() {
        // simplex_qp picks 8, 16 or 32 slots by m; the largest must give the same bits,
        // from either start.
        for m in 1..=MAX_CANDIDATES {
            let (g, h) = random_problem(m, 500 + m as u64);
            for start in [Start::Vertex, Start::Given] {
                let (mut sized, mut full) = (vec![1.0 / m as f64; m], vec![1.0 / m as f64; m]);
                simplex_qp(&g, &h, m, &mut sized, start);
                simplex_qp_sized::<32>(&g, &h, m, &mut full, start);
                assert_eq!(sized, full, "m = {m}, {start:?}");
                assert!((sized.iter().sum::<f64>() - 1.0).abs() < 1e-9);
            }
        }
    }

    fn random_problem(m: usize, seed: u64) -> (Vec<f64>, Vec<f64>) {
        let mut rng = crate::network::data::Rng::new(seed);
        let mut next = move || rng.range(-0.5, 0.5);
        let rows = 3 * m;
        let a: Vec<f64> = (0..rows * m).map(|_| next()).collect();
        let v: Vec<f64> = (0..rows).map(|_| next()).collect();
        let mut g = vec![0.0; m * m];
        let mut h = vec![0.0; m];
        for r in 0..rows {
            for i in 0..m {
                h[i] += a[r * m + i] * v[r];
                for j in 0..m {
                    g[i * m + j] += a[r * m + i] * a[r * m + j];
                }
            }
        }
        (g, h)
    }

    #[test]
    fn a_given_start_reaches_the_same_minimiser() {
        for seed in 0..50 {
            let m = 4 + (seed as usize % 10);
            let (g, h) = random_problem(m, seed);
            let mut cold = vec![0.0; m];
            simplex_qp(&g, &h, m, &mut cold, Start::Vertex);
            // Starts: one bone, an even spread, and a point on an edge.
            for start in 0..3 {
                let mut warm = vec![0.0; m];
                match start {
                    0 => warm[m - 1] = 1.0,
                    1 => warm.fill(1.0 / m as f64),
                    _ => {
                        warm[0] = 0.25;
                        warm[m / 2] = 0.75;
                    }
                }
                simplex_qp(&g, &h, m, &mut warm, Start::Given);
                let (fc, fw) = (objective(&g, &h, &cold), objective(&g, &h, &warm));
                assert!(
                    (fc - fw).abs() <= 1e-12 * (1.0 + fc.abs()),
                    "seed {seed} start {start}: {fc} vs {fw}"
                );
                for (a, b) in cold.iter().zip(&warm) {
                    assert!((a - b).abs() < 1e-8, "seed {seed} start {start}: {cold:?} vs {warm:?}");
                }
            }
        }
    }

    #[test]
    fn an_infeasible_given_start_falls_back_to_the_best_bone() {
        let (g, h) = random_problem(6, 7);
        let mut cold = vec![0.0; 6];
        simplex_qp(&g, &h, 6, &mut cold, Start::Vertex);
        let mut bad = vec![0.5; 6];
        simplex_qp(&g, &h, 6, &mut bad, Start::Given);
        assert!((objective(&g, &h, &cold) - objective(&g, &h, &bad)).abs() < 1e-12);
    }

    #[test]
    fn elimination_does_not_depend_on_units() {
        // G and h are squared lengths: scaled by 4^-10 (lengths by 2^-10), the weights come
        // out the same to the last bit and the multiplier scaled by the same factor, with
        // Gram entries far from 1 on either side.
        for seed in 0..20 {
            let m = 6;
            let (g, h) = random_problem(m, 300 + seed);
            let idx = [0, 2, 3, 5];
            for units in [1e6, 1e-6] {
                let (g, h): (Vec<f64>, Vec<f64>) = (g.iter().map(|v| v * units).collect(), h.iter().map(|v| v * units).collect());
                let scale = 1.0 / 1_048_576.0;
                let (gs, hs): (Vec<f64>, Vec<f64>) = (g.iter().map(|v| v * scale).collect(), h.iter().map(|v| v * scale).collect());
                let (mut z, mut zs) = ([0.0; 32], [0.0; 32]);
                assert!(solve_equality(&g, &h, m, &idx, 1e-12 * units, &mut z));
                assert!(solve_equality(&gs, &hs, m, &idx, 1e-12 * units * scale, &mut zs));
                assert_eq!(z[..idx.len()], zs[..idx.len()], "seed {seed}, units {units}");
                assert_eq!(z[idx.len()] * scale, zs[idx.len()], "seed {seed}, units {units}");
            }
        }
    }

    #[test]
    fn the_factored_solve_agrees_with_elimination() {
        for seed in 0..20 {
            let m = 8;
            let (g, h) = random_problem(m, 100 + seed);
            let trace: f64 = (0..m).map(|i| g[i * m + i]).sum();
            let delta = 1e-12 * trace / m as f64;
            let mut set = FreeSet::new(&g, m, delta);
            for k in [3, 0, 6, 1, 7] {
                set.insert(k);
            }
            set.remove(&[0]);
            assert!(set.factored);
            let (mut z_factor, mut z_elim) = ([0.0; 32], [0.0; 32]);
            assert!(set.solve(&h, &mut z_factor));
            assert!(solve_equality(&g, &h, m, &set.members[..set.len], delta, &mut z_elim));
            for a in 0..=set.len {
                assert!(
                    (z_factor[a] - z_elim[a]).abs() < 1e-8 * (1.0 + z_elim[a].abs()),
                    "seed {seed}: {z_factor:?} vs {z_elim:?}"
                );
            }
        }
    }

    #[test]
    fn a_candidate_that_is_a_blend_of_two_others_is_handled() {
        // Column 2 is the midpoint of columns 0 and 1, so G is singular and the factor
        // cannot take all three; the target is beyond the midpoint towards column 1.
        let cols = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.5, 0.5, 0.0]];
        let v = [0.2, 0.9, 0.3];
        let mut g = [0.0; 9];
        let mut h = [0.0; 3];
        for i in 0..3 {
            h[i] = (0..3).map(|r| cols[i][r] * v[r]).sum();
            for j in 0..3 {
                g[i * 3 + j] = (0..3).map(|r| cols[i][r] * cols[j][r]).sum();
            }
        }
        for start in [Start::Vertex, Start::Given] {
            let mut w = [0.3, 0.3, 0.4];
            simplex_qp(&g, &h, 3, &mut w, start);
            assert!(w.iter().all(|x| *x >= 0.0) && (w.iter().sum::<f64>() - 1.0).abs() < 1e-12, "{w:?}");
            let fw = objective(&g, &h, &w);
            for a in 0..=50 {
                for b in 0..=(50 - a) {
                    let c = 50 - a - b;
                    let u = [a as f64 / 50.0, b as f64 / 50.0, c as f64 / 50.0];
                    assert!(fw <= objective(&g, &h, &u) + 1e-12, "{start:?}: {w:?}");
                }
            }
        }
    }

    #[test]
    fn singular_gram_is_handled() {
        // Two identical candidate columns.
        let g = [1.0, 1.0, 1.0, 1.0];
        let h = [1.0, 1.0];
        let mut w = [0.0; 2];
        simplex_qp(&g, &h, 2, &mut w, Start::Vertex);
        assert!((w[0] + w[1] - 1.0).abs() < 1e-12 && w.iter().all(|v| *v >= 0.0));
    }
}
