//! Banded matrices and their LU factorisation with partial pivoting, generic
//! over real and complex entries (Radau IIA needs one real and one complex
//! system per step). Storage follows LAPACK's `gbtrf`: pivoting can widen
//! the upper band by the lower bandwidth, so that room is reserved.
//! A factorisation and a solve cost O(n kl (kl + ku)).

use num_complex::Complex64;
use std::ops::{Add, Div, Mul, Neg, Sub};

/// Entries a banded LU can work with.
pub trait Scalar:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + std::fmt::Debug
{
    /// The additive identity.
    fn zero() -> Self;
    /// Embeds a real number.
    fn from_real(x: f64) -> Self;
    /// A cheap magnitude for choosing pivots (`|re| + |im|`, as LAPACK's `cabs1`).
    fn magnitude(self) -> f64;
}

impl Scalar for f64 {
    #[inline]
    fn zero() -> Self {
        0.0
    }
    #[inline]
    fn from_real(x: f64) -> Self {
        x
    }
    #[inline]
    fn magnitude(self) -> f64 {
        self.abs()
    }
}

impl Scalar for Complex64 {
    #[inline]
    fn zero() -> Self {
        Complex64::new(0.0, 0.0)
    }
    #[inline]
    fn from_real(x: f64) -> Self {
        Complex64::new(x, 0.0)
    }
    #[inline]
    fn magnitude(self) -> f64 {
        self.re.abs() + self.im.abs()
    }
}

/// A square banded matrix stored by rows: row `i` holds columns
/// `i - lower ..= i + upper`.
#[derive(Debug, Clone)]
pub struct BandMatrix<T> {
    n: usize,
    lower: usize,
    upper: usize,
    data: Vec<T>,
}

impl<T: Scalar> BandMatrix<T> {
    /// A zero matrix of order `n` with the given bandwidths.
    pub fn zeros(n: usize, lower: usize, upper: usize) -> Self {
        let lower = lower.min(n.saturating_sub(1));
        let upper = upper.min(n.saturating_sub(1));
        Self {
            n,
            lower,
            upper,
            data: vec![T::zero(); n * (lower + upper + 1)],
        }
    }

    /// Order of the matrix.
    pub fn order(&self) -> usize {
        self.n
    }

    /// `(lower, upper)` bandwidths.
    pub fn bandwidths(&self) -> (usize, usize) {
        (self.lower, self.upper)
    }

    #[inline]
    fn index(&self, i: usize, j: usize) -> Option<usize> {
        if j + self.lower < i || j > i + self.upper || i >= self.n || j >= self.n {
            None
        } else {
            Some(i * (self.lower + self.upper + 1) + (j + self.lower - i))
        }
    }

    /// Entry `(i, j)`; zero outside the band.
    #[inline]
    pub fn get(&self, i: usize, j: usize) -> T {
        self.index(i, j).map_or(T::zero(), |k| self.data[k])
    }

    /// Sets entry `(i, j)`.
    ///
    /// # Panics
    /// If `(i, j)` lies outside the band: that is a bug in the caller's
    /// declared bandwidth, not a run-time condition.
    #[inline]
    pub fn set(&mut self, i: usize, j: usize, value: T) {
        let k = self
            .index(i, j)
            .unwrap_or_else(|| panic!("entry ({i}, {j}) outside the band"));
        self.data[k] = value;
    }

    /// Adds to entry `(i, j)` (same panics as [`BandMatrix::set`]). Kept
    /// small enough to inline: a Jacobian assembles itself from these.
    #[inline]
    pub fn add(&mut self, i: usize, j: usize, value: T) {
        let inside = i < self.n && j < self.n && j + self.lower >= i && j <= i + self.upper;
        assert!(inside, "entry ({i}, {j}) outside the band");
        let k = i * (self.lower + self.upper + 1) + (j + self.lower - i);
        self.data[k] = self.data[k] + value;
    }

    /// The stored band of row `i`: columns `i - lower ..= i + upper`
    /// (entries outside the matrix are zero).
    #[inline]
    pub fn band_row(&self, i: usize) -> &[T] {
        let w = self.lower + self.upper + 1;
        &self.data[i * w..(i + 1) * w]
    }

    /// The stored bands, row after row (row `i` at
    /// `i * (lower + upper + 1)`, see [`BandMatrix::band_row`]).
    #[inline]
    pub fn band_data_mut(&mut self) -> &mut [T] {
        &mut self.data
    }

    /// Sets every entry to zero.
    pub fn fill_zero(&mut self) {
        self.data.iter_mut().for_each(|x| *x = T::zero());
    }

    /// `y = A x`.
    pub fn mul_vec(&self, x: &[T], y: &mut [T]) {
        for (i, yi) in y.iter_mut().enumerate().take(self.n) {
            let lo = i.saturating_sub(self.lower);
            let hi = (i + self.upper).min(self.n - 1);
            let mut acc = T::zero();
            for (j, xj) in x.iter().enumerate().take(hi + 1).skip(lo) {
                acc = acc + self.get(i, j) * *xj;
            }
            *yi = acc;
        }
    }
}

/// The matrix was singular to working precision.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SingularMatrix {
    /// Elimination step at which a zero pivot appeared.
    pub column: usize,
}

/// LU factors of `shift I - J` for a banded `J`, with partial pivoting.
///
/// Row `i` of the working matrix is stored contiguously (columns
/// `i - lower ..= i + upper + lower`), so eliminations and the back
/// substitution run over slices; the inverted pivots are kept so that the
/// solve multiplies instead of dividing (a complex division costs several
/// multiplications).
#[derive(Debug, Clone)]
pub struct BandLu<T> {
    n: usize,
    lower: usize,
    /// Upper bandwidth of `U` after pivoting: `upper + lower`.
    upper_u: usize,
    width: usize,
    data: Vec<T>,
    inv_pivot: Vec<T>,
    pivots: Vec<usize>,
}

impl<T: Scalar> BandLu<T> {
    /// Workspace for matrices of order `n` with the given bandwidths.
    pub fn new(n: usize, lower: usize, upper: usize) -> Self {
        let lower = lower.min(n.saturating_sub(1));
        let upper = upper.min(n.saturating_sub(1));
        let upper_u = (upper + lower).min(n.saturating_sub(1));
        let width = lower + upper_u + 1;
        Self {
            n,
            lower,
            upper_u,
            width,
            data: vec![T::zero(); n * width],
            inv_pivot: vec![T::zero(); n],
            pivots: vec![0; n],
        }
    }

    /// Index of entry `(i, j)`, valid for `j` in `i - lower ..= i + upper_u`.
    #[inline]
    fn at(&self, i: usize, j: usize) -> usize {
        i * self.width + (j + self.lower - i)
    }

    /// Forms `shift I - jac` and factorises it in place.
    pub fn factor_shifted(
        &mut self,
        shift: T,
        jac: &BandMatrix<f64>,
    ) -> Result<(), SingularMatrix> {
        assert_eq!(jac.order(), self.n, "matrix order mismatch");
        let (jl, ju) = jac.bandwidths();
        self.factor_with(jl, ju, |i, j| {
            let a = T::from_real(-jac.get(i, j));
            if i == j {
                a + shift
            } else {
                a
            }
        })
    }

    /// Factorises the matrix whose entries within bandwidths
    /// `(lower, upper)` are `entry(i, j)` (zero outside).
    pub fn factor_with(
        &mut self,
        lower: usize,
        upper: usize,
        entry: impl Fn(usize, usize) -> T,
    ) -> Result<(), SingularMatrix> {
        assert!(
            lower <= self.lower && upper <= self.upper_u,
            "band wider than the workspace"
        );
        self.data.iter_mut().for_each(|x| *x = T::zero());
        for i in 0..self.n {
            let lo = i.saturating_sub(lower);
            let hi = (i + upper).min(self.n - 1);
            let row = i * self.width + self.lower - i;
            for j in lo..=hi {
                self.data[row + j] = entry(i, j);
            }
        }
        self.factor()
    }

    fn factor(&mut self) -> Result<(), SingularMatrix> {
        if (self.lower, self.upper_u) == (1, 2) {
            self.factor_tridiagonal()
        } else {
            self.factor_general()
        }
    }

    /// The general banded elimination (LAPACK's `gbtf2` order).
    fn factor_general(&mut self) -> Result<(), SingularMatrix> {
        let (n, kl, w) = (self.n, self.lower, self.width);
        let one = T::from_real(1.0);
        for k in 0..n {
            let last_row = (k + kl).min(n - 1);
            let len = (k + self.upper_u).min(n - 1) - k; // columns k+1 ..= k+len
                                                         // Pivot: largest magnitude in column k (stride w - 1 between rows).
            let mut p = k;
            let mut best = self.data[self.at(k, k)].magnitude();
            for r in k + 1..=last_row {
                let m = self.data[self.at(r, k)].magnitude();
                if m > best {
                    best = m;
                    p = r;
                }
            }
            self.pivots[k] = p;
            if best == 0.0 || !best.is_finite() {
                return Err(SingularMatrix { column: k });
            }
            if p != k {
                // Rows k and p over columns k ..= k + len (p > k: disjoint).
                let (a, b) = (self.at(k, k), self.at(p, k));
                let (head, tail) = self.data.split_at_mut(b);
                head[a..=a + len].swap_with_slice(&mut tail[..=len]);
            }
            let inv = one / self.data[self.at(k, k)];
            self.inv_pivot[k] = inv;
            let pivot_row = self.at(k, k);
            let (head, tail) = self.data.split_at_mut((k + 1) * w);
            let urow = &head[pivot_row + 1..=pivot_row + len];
            for r in k + 1..=last_row {
                // Entry (r, k) relative to the start of row k + 1.
                let off = (r - k - 1) * w + (k + kl - r);
                let l = tail[off] * inv;
                tail[off] = l;
                for (d, u) in tail[off + 1..=off + len].iter_mut().zip(urow) {
                    *d = *d - l * *u;
                }
            }
        }
        Ok(())
    }

    /// Solves `A x = b` in place, `A` being the last matrix factorised.
    pub fn solve(&self, b: &mut [T]) {
        assert_eq!(b.len(), self.n, "right-hand side has the wrong length");
        if (self.lower, self.upper_u) == (1, 2) {
            self.solve_tridiagonal(b)
        } else {
            self.solve_general(b)
        }
    }

    /// The general banded forward and back substitution.
    fn solve_general(&self, b: &mut [T]) {
        let (n, kl, w) = (self.n, self.lower, self.width);
        // Forward: the row interchanges and multipliers in elimination order.
        for k in 0..n {
            let p = self.pivots[k];
            if p != k {
                b.swap(k, p);
            }
            let bk = b[k];
            let last_row = (k + kl).min(n - 1);
            for r in k + 1..=last_row {
                b[r] = b[r] - self.data[r * w + k + kl - r] * bk;
            }
        }
        // Backward over contiguous rows of U.
        for k in (0..n).rev() {
            let len = (k + self.upper_u).min(n - 1) - k;
            let start = k * w + kl;
            let row = &self.data[start + 1..=start + len];
            let mut acc = b[k];
            for (u, x) in row.iter().zip(&b[k + 1..=k + len]) {
                acc = acc - *u * *x;
            }
            b[k] = acc * self.inv_pivot[k];
        }
    }

    /// Factorises the tridiagonal matrix whose row `i` is
    /// `row(i) = [A(i, i-1), A(i, i), A(i, i+1)]` (the entries outside the
    /// matrix, of the first and last rows, are ignored): the same factors
    /// as [`BandLu::factor_with`], without its general fill.
    ///
    /// # Panics
    /// If the workspace is not tridiagonal of order 3 or more.
    pub fn factor_tridiagonal_rows(
        &mut self,
        row: impl Fn(usize) -> [T; 3],
    ) -> Result<(), SingularMatrix> {
        assert!(
            (self.lower, self.upper_u) == (1, 2),
            "not a tridiagonal workspace"
        );
        let n = self.n;
        let zero = T::zero();
        for (i, slots) in self.data.chunks_exact_mut(4).enumerate() {
            let [sub, diagonal, sup] = row(i);
            slots[0] = if i > 0 { sub } else { zero };
            slots[1] = diagonal;
            slots[2] = if i + 1 < n { sup } else { zero };
            // Room for the fill-in of pivoting.
            slots[3] = zero;
        }
        self.factor_tridiagonal()
    }

    /// [`BandLu::factor`] for a tridiagonal matrix (rows 4 wide: the
    /// subdiagonal, the diagonal, two upper diagonals): the general loops'
    /// operations in their order, so the same factors, bit for bit.
    fn factor_tridiagonal(&mut self) -> Result<(), SingularMatrix> {
        let n = self.n;
        debug_assert!(n >= 3 && self.width == 4);
        let one = T::from_real(1.0);
        let d = &mut self.data[..4 * n];
        for k in 0..n {
            // Row k's diagonal is at 4k + 1; row k + 1's entry in column k
            // (its subdiagonal) at 4k + 4.
            let below = k + 1 < n;
            let mut best = d[4 * k + 1].magnitude();
            let mut p = k;
            if below && d[4 * k + 4].magnitude() > best {
                best = d[4 * k + 4].magnitude();
                p = k + 1;
            }
            self.pivots[k] = p;
            if best == 0.0 || !best.is_finite() {
                return Err(SingularMatrix { column: k });
            }
            // Columns k + 1 ..= k + len right of the diagonal.
            let len = (k + 2).min(n - 1) - k;
            if p != k {
                for j in 0..=len {
                    d.swap(4 * k + 1 + j, 4 * k + 4 + j);
                }
            }
            let inv = one / d[4 * k + 1];
            self.inv_pivot[k] = inv;
            if below {
                let l = d[4 * k + 4] * inv;
                d[4 * k + 4] = l;
                for j in 1..=len {
                    d[4 * k + 4 + j] = d[4 * k + 4 + j] - l * d[4 * k + 1 + j];
                }
            }
        }
        Ok(())
    }

    /// [`BandLu::solve`] for a tridiagonal matrix (`U` has two upper
    /// diagonals after pivoting, rows 4 wide): the second-order chain's
    /// Newton systems. The same operations in the same order as the
    /// general loops, so the same bits, but with fixed lengths and without
    /// bounds checks in the loops (callgrind: about half the instructions).
    fn solve_tridiagonal(&self, b: &mut [T]) {
        let n = self.n;
        debug_assert!(n >= 3 && self.width == 4);
        let rows = &self.data[..4 * n];
        let (pivots, inv) = (&self.pivots[..n], &self.inv_pivot[..n]);
        // A successful factorisation pivots each row on itself or the next.
        debug_assert!(pivots
            .iter()
            .enumerate()
            .all(|(k, &p)| p == k || p == k + 1));
        // Forward: the last row has nothing below it (and pivots on itself).
        for k in 0..n - 1 {
            if pivots[k] != k {
                b.swap(k, k + 1);
            }
            let bk = b[k];
            b[k + 1] = b[k + 1] - rows[4 * (k + 1)] * bk;
        }
        // Backward: rows n - 1 and n - 2 have fewer than two entries right
        // of the diagonal.
        b[n - 1] = b[n - 1] * inv[n - 1];
        b[n - 2] = (b[n - 2] - rows[4 * (n - 2) + 2] * b[n - 1]) * inv[n - 2];
        for k in (0..n - 2).rev() {
            let row = &rows[4 * k..4 * k + 4];
            let acc = b[k] - row[2] * b[k + 1];
            b[k] = (acc - row[3] * b[k + 2]) * inv[k];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic pseudo-random sequence (no dependency needed).
    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64) / ((1u64 << 53) as f64) - 0.5
    }

    fn check_solve<T: Scalar>(shift: T, n: usize, kl: usize, ku: usize, seed: &mut u64) -> f64 {
        let mut jac = BandMatrix::<f64>::zeros(n, kl, ku);
        for i in 0..n {
            for j in i.saturating_sub(kl)..=(i + ku).min(n - 1) {
                jac.set(i, j, lcg(seed));
            }
        }
        let x_true: Vec<T> = (0..n).map(|_| T::from_real(lcg(seed))).collect();
        // b = (shift I - J) x
        let mut b = vec![T::zero(); n];
        for i in 0..n {
            let mut acc = shift * x_true[i];
            for (j, xj) in x_true.iter().enumerate() {
                acc = acc - T::from_real(jac.get(i, j)) * *xj;
            }
            b[i] = acc;
        }
        let mut lu = BandLu::<T>::new(n, kl, ku);
        lu.factor_shifted(shift, &jac).unwrap();
        let mut x = b.clone();
        lu.solve(&mut x);
        // Backward error |A x - b| / (|A| |x|): what partial pivoting
        // guarantees, whatever the conditioning of the random matrix.
        let mut worst: f64 = 0.0;
        let mut norm_a: f64 = 0.0;
        for i in 0..n {
            let mut acc = shift * x[i];
            let mut row = shift.magnitude();
            for (j, xj) in x.iter().enumerate() {
                acc = acc - T::from_real(jac.get(i, j)) * *xj;
                row += jac.get(i, j).abs();
            }
            norm_a = norm_a.max(row);
            worst = worst.max((acc - b[i]).magnitude());
        }
        let norm_x = x.iter().map(|v| v.magnitude()).fold(0.0, f64::max);
        worst / (norm_a * norm_x)
    }

    #[test]
    fn real_and_complex_solves_recover_known_solution() {
        let mut seed = 42;
        for &(n, kl, ku) in &[
            (1, 0, 0),
            (3, 1, 1),
            (5, 1, 1),
            (64, 1, 1),
            (30, 3, 2),
            (64, 3, 2),
            (17, 16, 16),
            (40, 0, 3),
        ] {
            // A small shift forces pivoting in most columns.
            let err = check_solve(0.05f64, n, kl, ku, &mut seed);
            assert!(err < 1e-13, "real n={n} kl={kl} ku={ku}: {err}");
            let err = check_solve(Complex64::new(0.1, 2.0), n, kl, ku, &mut seed);
            assert!(err < 1e-13, "complex n={n} kl={kl} ku={ku}: {err}");
        }
    }

    /// The tridiagonal fast paths are the general loops unrolled: the same
    /// operations in the same order, hence the same bits (the seed study's
    /// checksum depends on it). Small shifts make pivoting frequent.
    fn tridiagonal_paths_match_general<T: Scalar + PartialEq>(shift: T, seed: &mut u64) {
        let mut interchanges = 0;
        for n in [3, 4, 17, 64] {
            let mut jac = BandMatrix::<f64>::zeros(n, 1, 1);
            for i in 0..n {
                for j in i.saturating_sub(1)..=(i + 1).min(n - 1) {
                    jac.set(i, j, lcg(seed));
                }
            }
            let entry = |i: usize, j: usize| {
                let a = T::from_real(-jac.get(i, j));
                if i == j {
                    a + shift
                } else {
                    a
                }
            };
            let mut fast = BandLu::<T>::new(n, 1, 1);
            fast.factor_tridiagonal_rows(|i| {
                [
                    entry(i, i.wrapping_sub(1).min(n - 1)),
                    entry(i, i),
                    entry(i, (i + 1).min(n - 1)),
                ]
            })
            .unwrap();
            let mut general = BandLu::<T>::new(n, 1, 1);
            general.data.iter_mut().for_each(|x| *x = T::zero());
            for i in 0..n {
                for j in i.saturating_sub(1)..=(i + 1).min(n - 1) {
                    let k = general.at(i, j);
                    general.data[k] = entry(i, j);
                }
            }
            general.factor_general().unwrap();
            assert_eq!(fast.pivots, general.pivots, "n = {n}");
            interchanges += fast
                .pivots
                .iter()
                .enumerate()
                .filter(|&(k, &p)| p != k)
                .count();
            assert_eq!(fast.data, general.data, "n = {n}");
            assert_eq!(fast.inv_pivot, general.inv_pivot, "n = {n}");
            let b: Vec<T> = (0..n).map(|_| T::from_real(lcg(seed))).collect();
            let (mut x_fast, mut x_general) = (b.clone(), b);
            fast.solve(&mut x_fast);
            general.solve_general(&mut x_general);
            assert_eq!(x_fast, x_general, "n = {n}");
        }
        assert!(interchanges > 5, "the test must exercise pivoting");
    }

    #[test]
    fn tridiagonal_fast_paths_give_the_general_bits() {
        let mut seed = 3;
        tridiagonal_paths_match_general(0.05f64, &mut seed);
        tridiagonal_paths_match_general(Complex64::new(0.1, 0.3), &mut seed);
    }

    #[test]
    fn singular_matrix_is_reported() {
        let jac = BandMatrix::<f64>::zeros(4, 1, 1);
        let mut lu = BandLu::<f64>::new(4, 1, 1);
        assert_eq!(
            lu.factor_shifted(0.0, &jac),
            Err(SingularMatrix { column: 0 })
        );
    }

    #[test]
    fn band_storage_rejects_nothing_inside_and_reads_zero_outside() {
        let mut m = BandMatrix::<f64>::zeros(6, 2, 1);
        m.set(5, 3, 2.0);
        m.add(5, 3, 1.0);
        assert_eq!(m.get(5, 3), 3.0);
        assert_eq!(m.get(0, 5), 0.0);
        let x = [1.0; 6];
        let mut y = [0.0; 6];
        m.mul_vec(&x, &mut y);
        assert_eq!(y[5], 3.0);
    }
}
