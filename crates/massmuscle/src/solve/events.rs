//! Root location on a dense output: a safeguarded bracketing solver
//! (Brent's method) for a scalar function known to change sign on an
//! interval. Used to place velocity peaks and stop events inside a step
//! rather than at the nearest stored sample.

/// Finds `t` in `[a, b]` with `g(t) = 0`, given `g(a)` and `g(b)` of
/// opposite signs (or one of them zero). Stops when the bracket is shorter
/// than `tol` (absolute, in the units of `t`). Brent (1973): inverse
/// quadratic interpolation, secant, and bisection as the safeguard, so it
/// never does worse than bisection.
pub fn brent_root(
    mut g: impl FnMut(f64) -> f64,
    a: f64,
    b: f64,
    ga: f64,
    gb: f64,
    tol: f64,
    max_iter: usize,
) -> f64 {
    let (mut a, mut b, mut fa, mut fb) = (a, b, ga, gb);
    if fa == 0.0 {
        return a;
    }
    if fb == 0.0 {
        return b;
    }
    debug_assert!(fa.signum() != fb.signum(), "root not bracketed");
    let (mut c, mut fc) = (a, fa);
    let mut d = b - a;
    let mut e = d;
    for _ in 0..max_iter {
        if fb.signum() == fc.signum() {
            c = a;
            fc = fa;
            d = b - a;
            e = d;
        }
        if fc.abs() < fb.abs() {
            a = b;
            b = c;
            c = a;
            fa = fb;
            fb = fc;
            fc = fa;
        }
        let tol1 = 2.0 * f64::EPSILON * b.abs() + 0.5 * tol;
        let xm = 0.5 * (c - b);
        if xm.abs() <= tol1 || fb == 0.0 {
            return b;
        }
        if e.abs() >= tol1 && fa.abs() > fb.abs() {
            let s = fb / fa;
            let (mut p, mut q);
            if a == c {
                p = 2.0 * xm * s;
                q = 1.0 - s;
            } else {
                let qq = fa / fc;
                let r = fb / fc;
                p = s * (2.0 * xm * qq * (qq - r) - (b - a) * (r - 1.0));
                q = (qq - 1.0) * (r - 1.0) * (s - 1.0);
            }
            if p > 0.0 {
                q = -q;
            }
            p = p.abs();
            let min1 = 3.0 * xm * q - (tol1 * q).abs();
            let min2 = (e * q).abs();
            if 2.0 * p < min1.min(min2) {
                e = d;
                d = p / q;
            } else {
                d = xm;
                e = d;
            }
        } else {
            d = xm;
            e = d;
        }
        a = b;
        fa = fb;
        b += if d.abs() > tol1 { d } else { tol1.copysign(xm) };
        fb = g(b);
    }
    b
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_roots_of_smooth_and_kinked_functions() {
        let root = brent_root(
            |t| t.cos() - t,
            0.0,
            1.0,
            1.0,
            1.0f64.cos() - 1.0,
            1e-14,
            100,
        );
        assert!((root - 0.7390851332151607).abs() < 1e-13);
        // A kinked function still converges (bisection safeguard).
        let g = |t: f64| if t < 0.3 { 3.0 * (t - 0.3) } else { t - 0.3 };
        let root = brent_root(g, 0.0, 1.0, g(0.0), g(1.0), 1e-14, 200);
        assert!((root - 0.3).abs() < 1e-13);
        let mut calls = 0;
        let _ = brent_root(
            |t| {
                calls += 1;
                t * t * t - 0.001
            },
            0.0,
            1.0,
            -0.001,
            0.999,
            1e-12,
            200,
        );
        assert!(calls < 60, "took {calls} evaluations");
    }
}
