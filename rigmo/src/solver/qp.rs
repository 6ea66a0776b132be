//! The weight step's small problem: `min ½ wᵀ G w − hᵀ w` subject to `w ≥ 0`, `Σ w = 1`,
//! solved exactly by a primal active-set method (m ≤ a dozen candidate bones).

/// Largest candidate set the fixed-size buffers hold.
pub const MAX_CANDIDATES: usize = 31;

/// Solves in place. `g`: [m, m] row-major (symmetric positive semi-definite), `h`: [m].
/// `w` receives the solution. `scratch` must hold at least `(m+1)²+ (m+1)` values and is
/// reused so the per-vertex solve allocates nothing.
pub fn simplex_qp(g: &[f64], h: &[f64], m: usize, w: &mut [f64], scratch: &mut Vec<f64>) {
    assert!(m <= MAX_CANDIDATES, "at most {MAX_CANDIDATES} candidates");
    debug_assert!(m > 0 && g.len() >= m * m && h.len() >= m && w.len() >= m);
    let trace: f64 = (0..m).map(|i| g[i * m + i]).sum::<f64>().max(0.0);
    let delta = 1e-12 * trace / m as f64 + 1e-300;
    let tol = 1e-13 * trace / m as f64;
    let mut free = [false; 32];
    // Start at the best single bone: f(e_k) = ½ G_kk − h_k.
    let mut best = 0;
    let mut best_f = f64::INFINITY;
    for k in 0..m {
        let f = 0.5 * g[k * m + k] - h[k];
        if f < best_f {
            best_f = f;
            best = k;
        }
    }
    w[..m].fill(0.0);
    w[best] = 1.0;
    free[best] = true;
    let mut z = [0.0f64; 32];
    for _ in 0..(4 * m + 8) {
        let mut idx_buf = [0usize; 32];
        let mut f = 0;
        for k in 0..m {
            if free[k] {
                idx_buf[f] = k;
                f += 1;
            }
        }
        let idx = &idx_buf[..f];
        if !solve_equality(g, h, m, idx, delta, &mut z, scratch) {
            break;
        }
        let all_positive = (0..f).all(|a| z[a] > 0.0);
        if all_positive {
            for (a, &k) in idx.iter().enumerate() {
                w[k] = z[a];
            }
            let mu = z[f];
            // Multipliers of the bound constraints of the fixed variables.
            let mut worst = (0.0, usize::MAX);
            for j in 0..m {
                if free[j] {
                    continue;
                }
                let mut gw = 0.0;
                for (k, wk) in w.iter().enumerate().take(m) {
                    gw += g[j * m + k] * wk;
                }
                let lambda = gw - h[j] + mu;
                if lambda < worst.0 - tol {
                    worst = (lambda, j);
                }
            }
            if worst.1 == usize::MAX {
                return;
            }
            free[worst.1] = true;
        } else {
            // Move from w towards z until the first free weight reaches zero, and fix it.
            let mut alpha = 1.0;
            for (a, &k) in idx.iter().enumerate() {
                if z[a] <= 0.0 {
                    let step = w[k] / (w[k] - z[a]);
                    if step < alpha {
                        alpha = step;
                    }
                }
            }
            for (a, &k) in idx.iter().enumerate() {
                w[k] += alpha * (z[a] - w[k]);
                if w[k] <= 1e-15 {
                    w[k] = 0.0;
                    free[k] = false;
                }
            }
            if !free.iter().take(m).any(|f| *f) {
                w[best] = 1.0;
                return;
            }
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

/// KKT system on the free set: `[G_FF + δI, 1; 1ᵀ, 0] [z; μ] = [h_F; 1]`, by Gaussian
/// elimination with partial pivoting. Writes z into `out[..f]` and μ into `out[f]`.
fn solve_equality(g: &[f64], h: &[f64], m: usize, idx: &[usize], delta: f64, out: &mut [f64; 32], scratch: &mut Vec<f64>) -> bool {
    let f = idx.len();
    let n = f + 1;
    scratch.clear();
    scratch.resize(n * (n + 1), 0.0);
    let a = scratch.as_mut_slice();
    let cols = n + 1;
    for (r, &kr) in idx.iter().enumerate() {
        for (c, &kc) in idx.iter().enumerate() {
            a[r * cols + c] = g[kr * m + kc] + if r == c { delta } else { 0.0 };
        }
        a[r * cols + f] = 1.0;
        a[r * cols + n] = h[kr];
        a[f * cols + r] = 1.0;
    }
    a[f * cols + f] = 0.0;
    a[f * cols + n] = 1.0;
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
        simplex_qp(&g, &h, 3, &mut w, &mut Vec::new());
        assert!((w[0] - 0.3).abs() < 1e-9 && (w[1] - 0.7).abs() < 1e-9 && w[2].abs() < 1e-9, "{w:?}");
    }

    #[test]
    fn bound_constraints_hold_and_beat_a_grid() {
        let g = [2.0, 0.5, 0.1, 0.5, 1.0, 0.3, 0.1, 0.3, 3.0];
        let h = [-1.0, 2.0, 0.5];
        let mut w = [0.0; 3];
        simplex_qp(&g, &h, 3, &mut w, &mut Vec::new());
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

    #[test]
    fn singular_gram_is_handled() {
        // Two identical candidate columns.
        let g = [1.0, 1.0, 1.0, 1.0];
        let h = [1.0, 1.0];
        let mut w = [0.0; 2];
        simplex_qp(&g, &h, 2, &mut w, &mut Vec::new());
        assert!((w[0] + w[1] - 1.0).abs() < 1e-12 && w.iter().all(|v| *v >= 0.0));
    }
}
