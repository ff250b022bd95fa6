//! The Newton matrices of an implicit Runge-Kutta step, `shift I - J` for
//! one real and one complex shift, factorised and solved. Three layouts:
//!
//! - **banded**: `J` with the system's bandwidth, factorised as is;
//! - **dense**: the full matrix (benchmarks, or a band that would be wrong);
//! - **second order**: for `x' = v, v' = a(t, x, v)` with interleaved
//!   state, the block structure `J = [[0, I], [A_x, A_v]]` gives, for a
//!   right-hand side `(r_x, r_v)`,
//!   `(s^2 I - s A_v - A_x) dx = r_v + s r_x - A_v r_x` and
//!   `dv = s dx - r_x`: a system of half the size whose band is that of
//!   `A_x`, `A_v` (tridiagonal for a chain). The same solution, with about
//!   a fifth of the work.
//!
//! Any of the three may carry a **border**: trailing driver states (see
//! [`OdeSystem::driver_dim`]) whose derivatives do not depend on the
//! leading ones. `J = [[A, C], [0, D]]` is block upper triangular, so
//! `(s I - J) x = r` is solved as `(s I - D) x_d = r_d`, then
//! `(s I - A) x_l = r_l + C x_d` in the leading layout: the band (and the
//! half-size second-order system) stays, at O(n m) extra work.

use super::banded::{BandLu, BandMatrix, Scalar, SingularMatrix};
use super::{DomainError, OdeSystem};
use num_complex::Complex64;

/// How the Newton systems are laid out (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinearAlgebra {
    /// The second-order reduction when the system declares it, else banded.
    Auto,
    /// The system's banded Jacobian, never reduced.
    Banded,
    /// A dense LU of the full matrix.
    Dense,
}

enum Layout {
    Full {
        jac: BandMatrix<f64>,
    },
    SecondOrder {
        ax: BandMatrix<f64>,
        av: BandMatrix<f64>,
    },
}

/// The driver block of a bordered Newton system (see the module docs).
struct Border {
    /// Number of driver states `m`.
    m: usize,
    /// `C`, `(n_lead x m)` column-major.
    coupling: Vec<f64>,
    /// `D`, `(m x m)` column-major.
    block: Vec<f64>,
    lu_real: BandLu<f64>,
    lu_complex: BandLu<Complex64>,
}

impl Border {
    fn new(n_lead: usize, m: usize) -> Self {
        let w = m.saturating_sub(1);
        Self {
            m,
            coupling: vec![0.0; n_lead * m],
            block: vec![0.0; m * m],
            lu_real: BandLu::new(m, w, w),
            lu_complex: BandLu::new(m, w, w),
        }
    }

    fn factor(&mut self, shift_real: f64, shift_complex: Complex64) -> Result<(), SingularMatrix> {
        let (m, w, d) = (self.m, self.m - 1, &self.block);
        // Entry (i, j) of `shift I - D`.
        let shifted = |shift: Complex64, i: usize, j: usize| {
            let diagonal = if i == j {
                shift
            } else {
                Complex64::new(0.0, 0.0)
            };
            diagonal - d[j * m + i]
        };
        let real = Complex64::new(shift_real, 0.0);
        self.lu_real
            .factor_with(w, w, |i, j| shifted(real, i, j).re)?;
        self.lu_complex
            .factor_with(w, w, |i, j| shifted(shift_complex, i, j))
    }

    /// Solves the driver rows of `b` in place and moves `C x_d` into the
    /// leading rows; returns the leading part, still to be solved.
    fn eliminate<'b, T: Scalar>(&self, lu: &BandLu<T>, b: &'b mut [T]) -> &'b mut [T] {
        let n_lead = b.len() - self.m;
        let (lead, tail) = b.split_at_mut(n_lead);
        lu.solve(tail);
        for (j, &xd) in tail.iter().enumerate() {
            let column = &self.coupling[j * n_lead..(j + 1) * n_lead];
            for (l, &c) in lead.iter_mut().zip(column) {
                *l = *l + T::from_real(c) * xd;
            }
        }
        lead
    }
}

/// Jacobian storage and the two factorisations.
pub(crate) struct NewtonMatrices {
    layout: Layout,
    border: Option<Border>,
    lu_real: BandLu<f64>,
    lu_complex: BandLu<Complex64>,
    shift_real: f64,
    shift_complex: Complex64,
    tmp_real: Vec<f64>,
    tmp_complex: Vec<Complex64>,
}

impl NewtonMatrices {
    pub fn new<S: OdeSystem + ?Sized>(sys: &S, choice: LinearAlgebra) -> Self {
        let m = sys.driver_dim();
        let n = sys.dim() - m;
        let bw = sys.bandwidth();
        let border = (m > 0).then(|| Border::new(n, m));
        let reduced = match choice {
            LinearAlgebra::Auto => sys.second_order_bandwidth().filter(|_| n.is_multiple_of(2)),
            _ => None,
        };
        match reduced {
            Some(b) => {
                let m = n / 2;
                Self {
                    border,
                    layout: Layout::SecondOrder {
                        ax: BandMatrix::zeros(m, b.lower, b.upper),
                        av: BandMatrix::zeros(m, b.lower, b.upper),
                    },
                    lu_real: BandLu::new(m, b.lower, b.upper),
                    lu_complex: BandLu::new(m, b.lower, b.upper),
                    shift_real: 0.0,
                    shift_complex: Complex64::new(0.0, 0.0),
                    tmp_real: vec![0.0; m],
                    tmp_complex: vec![Complex64::new(0.0, 0.0); m],
                }
            }
            None => {
                let (lower, upper) = if choice == LinearAlgebra::Dense {
                    (n.saturating_sub(1), n.saturating_sub(1))
                } else {
                    (bw.lower, bw.upper)
                };
                Self {
                    border,
                    layout: Layout::Full {
                        jac: BandMatrix::zeros(n, bw.lower, bw.upper),
                    },
                    lu_real: BandLu::new(n, lower, upper),
                    lu_complex: BandLu::new(n, lower, upper),
                    shift_real: 0.0,
                    shift_complex: Complex64::new(0.0, 0.0),
                    tmp_real: vec![],
                    tmp_complex: vec![],
                }
            }
        }
    }

    /// Evaluates the Jacobian (or its acceleration blocks) at `(t, y)`.
    pub fn evaluate<S: OdeSystem + ?Sized>(
        &mut self,
        sys: &S,
        t: f64,
        y: &[f64],
    ) -> Result<(), DomainError> {
        if let Some(b) = self.border.as_mut() {
            b.coupling.iter_mut().for_each(|x| *x = 0.0);
            b.block.iter_mut().for_each(|x| *x = 0.0);
            sys.driver_jacobian(t, y, &mut b.coupling, &mut b.block)?;
        }
        match &mut self.layout {
            Layout::Full { jac } => {
                jac.fill_zero();
                sys.jacobian(t, y, jac)
            }
            Layout::SecondOrder { ax, av } => {
                ax.fill_zero();
                av.fill_zero();
                sys.acceleration_jacobian(t, y, ax, av)
            }
        }
    }

    /// Factorises `shift_real I - J` and `shift_complex I - J`.
    pub fn factor(
        &mut self,
        shift_real: f64,
        shift_complex: Complex64,
    ) -> Result<(), SingularMatrix> {
        self.shift_real = shift_real;
        self.shift_complex = shift_complex;
        if let Some(b) = self.border.as_mut() {
            b.factor(shift_real, shift_complex)?;
        }
        match &self.layout {
            Layout::Full { jac } => {
                self.lu_real.factor_shifted(shift_real, jac)?;
                self.lu_complex.factor_shifted(shift_complex, jac)
            }
            Layout::SecondOrder { ax, av } if ax.bandwidths() == (1, 1) && ax.order() >= 3 => {
                // A chain: the rows of `s^2 I - s A_v - A_x` straight from
                // the band rows, with the general closure's arithmetic
                // (the same bits: the real shift's complex products have a
                // zero imaginary part).
                debug_assert_eq!(av.bandwidths(), (1, 1));
                let s = shift_real;
                self.lu_real.factor_tridiagonal_rows(|i| {
                    let (v, x) = (av.band_row(i), ax.band_row(i));
                    [
                        0.0 - s * v[0] - x[0],
                        s * s - s * v[1] - x[1],
                        0.0 - s * v[2] - x[2],
                    ]
                })?;
                let s = shift_complex;
                let zero = Complex64::new(0.0, 0.0);
                self.lu_complex.factor_tridiagonal_rows(|i| {
                    let (v, x) = (av.band_row(i), ax.band_row(i));
                    [
                        zero - s * v[0] - x[0],
                        s * s - s * v[1] - x[1],
                        zero - s * v[2] - x[2],
                    ]
                })
            }
            Layout::SecondOrder { ax, av } => {
                let (l, u) = ax.bandwidths();
                let schur = |s: Complex64| {
                    move |i: usize, j: usize| {
                        let d = if i == j {
                            s * s
                        } else {
                            Complex64::new(0.0, 0.0)
                        };
                        // (i, j) lies in the band: read the rows directly.
                        let k = j + l - i;
                        d - s * av.band_row(i)[k] - ax.band_row(i)[k]
                    }
                };
                let real = schur(Complex64::new(shift_real, 0.0));
                self.lu_real.factor_with(l, u, |i, j| real(i, j).re)?;
                self.lu_complex.factor_with(l, u, schur(shift_complex))
            }
        }
    }

    /// Solves `(shift_real I - J) x = b` in place.
    pub fn solve_real(&mut self, b: &mut [f64]) {
        let shift = self.shift_real;
        let b = match &self.border {
            Some(border) => border.eliminate(&border.lu_real, b),
            None => b,
        };
        match &self.layout {
            Layout::Full { .. } => self.lu_real.solve(b),
            Layout::SecondOrder { av, .. } => {
                reduced_solve(&self.lu_real, av, shift, b, &mut self.tmp_real)
            }
        }
    }

    /// Solves `(shift_complex I - J) x = b` in place.
    pub fn solve_complex(&mut self, b: &mut [Complex64]) {
        let shift = self.shift_complex;
        let b = match &self.border {
            Some(border) => border.eliminate(&border.lu_complex, b),
            None => b,
        };
        match &self.layout {
            Layout::Full { .. } => self.lu_complex.solve(b),
            Layout::SecondOrder { av, .. } => {
                reduced_solve(&self.lu_complex, av, shift, b, &mut self.tmp_complex)
            }
        }
    }
}

/// `b = (r_x0, r_v0, r_x1, r_v1, ...)` in, `(dx0, dv0, ...)` out.
fn reduced_solve<T: Scalar>(
    lu: &BandLu<T>,
    av: &BandMatrix<f64>,
    shift: T,
    b: &mut [T],
    tmp: &mut [T],
) {
    let m = tmp.len();
    let (l, u) = av.bandwidths();
    if (l, u) == (1, 1) {
        reduced_rhs_tridiagonal(av, shift, b, tmp);
    } else {
        for k in 0..m {
            let mut acc = b[2 * k + 1] + shift * b[2 * k];
            for j in k.saturating_sub(l)..=(k + u).min(m - 1) {
                acc = acc - T::from_real(av.get(k, j)) * b[2 * j];
            }
            tmp[k] = acc;
        }
    }
    lu.solve(tmp);
    for k in 0..m {
        let rx = b[2 * k];
        b[2 * k] = tmp[k];
        b[2 * k + 1] = shift * tmp[k] - rx;
    }
}

/// The reduced right-hand side `r_v + s r_x - A_v r_x` of
/// [`reduced_solve`] for a tridiagonal `A_v` (a chain): the general loop's
/// operations in its order (the same bits), read from the band rows.
fn reduced_rhs_tridiagonal<T: Scalar>(av: &BandMatrix<f64>, shift: T, b: &[T], tmp: &mut [T]) {
    let m = tmp.len();
    for (k, out) in tmp.iter_mut().enumerate() {
        // Row k holds columns k - 1, k, k + 1.
        let row = av.band_row(k);
        let mut acc = b[2 * k + 1] + shift * b[2 * k];
        if k > 0 {
            acc = acc - T::from_real(row[0]) * b[2 * k - 2];
        }
        acc = acc - T::from_real(row[1]) * b[2 * k];
        if k + 1 < m {
            acc = acc - T::from_real(row[2]) * b[2 * k + 2];
        }
        *out = acc;
    }
}
