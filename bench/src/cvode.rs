//! SUNDIALS CVODE (BDF, Newton, banded direct solver) driving the very
//! `Chain` of the library: same right-hand side, and either the same
//! analytic banded Jacobian (`CVodeSetJacFn`) or CVODE's own difference-
//! quotient band Jacobian. The velocity peak is found with CVODE's root
//! finding on the free end's acceleration.

use massmuscle::model::Chain;
use massmuscle::solve::{BandMatrix, OdeSystem};
use std::cell::RefCell;
use std::os::raw::{c_int, c_long, c_void};
use sundials_sys as sun;

/// What one CVODE integration produced.
pub struct CvodeRun {
    pub peak_velocity: f64,
    pub t_final: f64,
    pub y_end: Vec<f64>,
    pub steps: i64,
    pub rhs_evals: i64,
    pub jacobian_evals: i64,
    pub lu_decompositions: i64,
    pub newton_failures: i64,
    pub error_test_failures: i64,
}

/// Where an integration ends.
#[derive(Debug, Clone, Copy)]
pub enum Stop {
    /// At a fixed time (the peak is still located on the way).
    AtTime(f64),
    /// Like simulation I: at the first peak of the shortening velocity, or
    /// when a segment's strain reaches `strain_limit`, or at `time_limit`.
    FirstPeak { time_limit: f64, strain_limit: f64 },
}

struct UserData<'a> {
    chain: &'a Chain,
    n: usize,
    jac: RefCell<BandMatrix<f64>>,
    strain_limit: Option<f64>,
}

unsafe fn slice<'a>(v: sun::N_Vector, n: usize) -> &'a [f64] {
    std::slice::from_raw_parts(sun::N_VGetArrayPointer(v), n)
}

unsafe fn slice_mut<'a>(v: sun::N_Vector, n: usize) -> &'a mut [f64] {
    std::slice::from_raw_parts_mut(sun::N_VGetArrayPointer(v), n)
}

unsafe extern "C" fn rhs(t: f64, y: sun::N_Vector, ydot: sun::N_Vector, ud: *mut c_void) -> c_int {
    let ud = &*(ud as *const UserData);
    match ud.chain.rhs(t, slice(y, ud.n), slice_mut(ydot, ud.n)) {
        Ok(()) => 0,
        Err(_) => 1, // recoverable: CVODE cuts the step
    }
}

unsafe extern "C" fn root(_t: f64, y: sun::N_Vector, g: *mut f64, ud: *mut c_void) -> c_int {
    let ud = &*(ud as *const UserData);
    let y = slice(y, ud.n);
    *g = ud.chain.end_acceleration(y).unwrap_or(f64::NAN);
    if let Some(limit) = ud.strain_limit {
        *g.add(1) = ud.chain.min_strain(0.0, y).0 - limit;
    }
    0
}

unsafe extern "C" fn jacobian(
    t: f64,
    y: sun::N_Vector,
    _fy: sun::N_Vector,
    jmat: sun::SUNMatrix,
    ud: *mut c_void,
    _t1: sun::N_Vector,
    _t2: sun::N_Vector,
    _t3: sun::N_Vector,
) -> c_int {
    let ud = &*(ud as *const UserData);
    let mut jac = ud.jac.borrow_mut();
    jac.fill_zero();
    if ud.chain.jacobian(t, slice(y, ud.n), &mut jac).is_err() {
        return 1;
    }
    let (lower, upper) = jac.bandwidths();
    for j in 0..ud.n {
        let col = sun::SUNBandMatrix_Column(jmat, j as i64);
        for i in j.saturating_sub(upper)..=(j + lower).min(ud.n - 1) {
            *col.offset(i as isize - j as isize) = jac.get(i, j);
        }
    }
    0
}

fn check(flag: c_int, what: &str) -> Result<(), String> {
    if flag < 0 {
        Err(format!("CVODE: {what} failed with flag {flag}"))
    } else {
        Ok(())
    }
}

/// Newton iterations per step allowed to CVODE (its default is 3). The
/// segments leaving rest at the Fv kink slow Newton down for CVODE as for
/// Radau; with 10, CVODE (exact kink slopes, rtol 1e-8) needs 8.6 s instead
/// of 20.6 s at N = 4096 and 0.86 s instead of 1.48 s at N = 1024, and the
/// same time at N <= 256, so the baseline uses it.
const MAX_NONLINEAR_ITERATIONS: c_int = 10;

/// Integrates `chain` from `y0` until `stop`.
pub fn run(
    chain: &Chain,
    y0: &[f64],
    stop: Stop,
    rtol: f64,
    atol: &[f64],
    analytic_jacobian: bool,
) -> Result<CvodeRun, String> {
    let n = y0.len();
    let bw = chain.bandwidth();
    // With a strain limit, the first root of either function ends the run.
    let (t_end, strain_limit) = match stop {
        Stop::AtTime(t) => (t, None),
        Stop::FirstPeak {
            time_limit,
            strain_limit,
        } => (time_limit, Some(strain_limit)),
    };
    let first_root_ends = strain_limit.is_some();
    let ud = Box::new(UserData {
        chain,
        n,
        jac: RefCell::new(BandMatrix::zeros(n, bw.lower, bw.upper)),
        strain_limit,
    });
    unsafe {
        let mut ctx: sun::SUNContext = std::ptr::null_mut();
        check(
            sun::SUNContext_Create(sun::SUN_COMM_NULL, &mut ctx),
            "SUNContext_Create",
        )?;
        let y = sun::N_VNew_Serial(n as i64, ctx);
        slice_mut(y, n).copy_from_slice(y0);
        let abstol = sun::N_VNew_Serial(n as i64, ctx);
        slice_mut(abstol, n).copy_from_slice(atol);
        let mut mem = sun::CVodeCreate(sun::CV_BDF, ctx);
        let a = sun::SUNBandMatrix(n as i64, bw.upper as i64, bw.lower as i64, ctx);
        let ls = sun::SUNLinSol_Band(y, a, ctx);
        let result = (|| -> Result<CvodeRun, String> {
            check(sun::CVodeInit(mem, Some(rhs), 0.0, y), "CVodeInit")?;
            configure(
                mem,
                (rtol, abstol),
                &*ud as *const UserData as *mut c_void,
                (ls, a),
                analytic_jacobian.then_some(jacobian),
            )?;
            check(sun::CVodeSetStopTime(mem, t_end), "CVodeSetStopTime")?;
            let roots = if first_root_ends { 2 } else { 1 };
            check(sun::CVodeRootInit(mem, roots, Some(root)), "CVodeRootInit")?;
            // Minima of the end velocity only; the strain gap falling to 0.
            let mut directions: [c_int; 2] = [1, -1];
            check(
                sun::CVodeSetRootDirection(mem, directions.as_mut_ptr()),
                "CVodeSetRootDirection",
            )?;
            let mut peak = y0[n - 1];
            let mut t = 0.0;
            loop {
                let flag = sun::CVode(mem, t_end, y, &mut t, sun::CV_NORMAL);
                check(flag, "CVode")?;
                peak = peak.min(slice(y, n)[n - 1]);
                if flag != sun::CV_ROOT_RETURN || first_root_ends {
                    break;
                }
            }
            let get = |f: unsafe extern "C" fn(*mut c_void, *mut c_long) -> c_int| {
                let mut v: c_long = 0;
                f(mem, &mut v);
                v as i64
            };
            Ok(CvodeRun {
                peak_velocity: peak,
                t_final: t,
                y_end: slice(y, n).to_vec(),
                steps: get(sun::CVodeGetNumSteps),
                rhs_evals: get(sun::CVodeGetNumRhsEvals),
                jacobian_evals: get(sun::CVodeGetNumJacEvals),
                lu_decompositions: get(sun::CVodeGetNumLinSolvSetups),
                newton_failures: get(sun::CVodeGetNumNonlinSolvConvFails),
                error_test_failures: get(sun::CVodeGetNumErrTestFails),
            })
        })();
        sun::CVodeFree(&mut mem);
        sun::SUNLinSolFree(ls);
        sun::SUNMatDestroy(a);
        sun::N_VDestroy(y);
        sun::N_VDestroy(abstol);
        sun::SUNContext_Free(&mut ctx);
        result
    }
}

/// What a length-controlled run with CVODE(S) produced.
pub struct PiecewiseRun {
    /// Final state.
    pub y_end: Vec<f64>,
    /// The quadratures (work, metabolic energy) at each requested stop.
    pub quad_at_stops: Vec<Vec<f64>>,
    /// Largest end force at t = 0, at the located extrema and at the end.
    pub force_max: f64,
    /// First rising crossing of each level of the end force (levels mode).
    pub level_times: Vec<Option<f64>>,
    /// Counters summed over the pieces.
    pub stats: Counters,
}

/// CVODE's counters (summed over re-initialisations).
#[derive(Default, Clone, Copy)]
pub struct Counters {
    pub steps: i64,
    pub rhs_evals: i64,
    pub jacobian_evals: i64,
    pub lu_decompositions: i64,
    pub newton_failures: i64,
    pub error_test_failures: i64,
    pub restarts: i64,
}

unsafe fn counters(mem: *mut c_void) -> Counters {
    let get = |f: unsafe extern "C" fn(*mut c_void, *mut c_long) -> c_int| {
        let mut v: c_long = 0;
        f(mem, &mut v);
        v as i64
    };
    Counters {
        steps: get(sun::CVodeGetNumSteps),
        rhs_evals: get(sun::CVodeGetNumRhsEvals),
        jacobian_evals: get(sun::CVodeGetNumJacEvals),
        lu_decompositions: get(sun::CVodeGetNumLinSolvSetups),
        newton_failures: get(sun::CVodeGetNumNonlinSolvConvFails),
        error_test_failures: get(sun::CVodeGetNumErrTestFails),
        restarts: 0,
    }
}

/// The settings both harness runs share, after `CVodeInit`: tolerances,
/// user data, the banded linear solver, the analytic Jacobian (`None`:
/// CVODE's difference quotients), the step and Newton limits.
///
/// # Safety
/// `mem`, `ls`, `a` and `abstol` are live SUNDIALS objects of one context;
/// `user_data` outlives the integration.
unsafe fn configure(
    mem: *mut c_void,
    (rtol, abstol): (f64, sun::N_Vector),
    user_data: *mut c_void,
    (ls, a): (sun::SUNLinearSolver, sun::SUNMatrix),
    jacobian: sun::CVLsJacFn,
) -> Result<(), String> {
    check(
        sun::CVodeSVtolerances(mem, rtol, abstol),
        "CVodeSVtolerances",
    )?;
    check(sun::CVodeSetUserData(mem, user_data), "CVodeSetUserData")?;
    check(
        sun::CVodeSetLinearSolver(mem, ls, a),
        "CVodeSetLinearSolver",
    )?;
    if jacobian.is_some() {
        check(sun::CVodeSetJacFn(mem, jacobian), "CVodeSetJacFn")?;
    }
    check(
        sun::CVodeSetMaxNumSteps(mem, 50_000_000),
        "CVodeSetMaxNumSteps",
    )?;
    check(
        sun::CVodeSetMaxNonlinIters(mem, MAX_NONLINEAR_ITERATIONS),
        "CVodeSetMaxNonlinIters",
    )
}

impl Counters {
    /// Adds another run's counters.
    pub fn add(&mut self, o: Counters) {
        self.steps += o.steps;
        self.rhs_evals += o.rhs_evals;
        self.jacobian_evals += o.jacobian_evals;
        self.lu_decompositions += o.lu_decompositions;
        self.newton_failures += o.newton_failures;
        self.error_test_failures += o.error_test_failures;
    }
}

struct PieceData<'a> {
    chain: &'a Chain,
    n: usize,
    lead: usize,
    jac: RefCell<BandMatrix<f64>>,
    coupling: RefCell<Vec<f64>>,
    /// Levels of the end force to find (empty: the force's extrema).
    levels: Vec<f64>,
}

unsafe extern "C" fn piece_rhs(
    t: f64,
    y: sun::N_Vector,
    ydot: sun::N_Vector,
    ud: *mut c_void,
) -> c_int {
    let ud = &*(ud as *const PieceData);
    match ud.chain.rhs(t, slice(y, ud.n), slice_mut(ydot, ud.n)) {
        Ok(()) => 0,
        Err(_) => 1,
    }
}

unsafe extern "C" fn piece_quad(
    t: f64,
    y: sun::N_Vector,
    qdot: sun::N_Vector,
    ud: *mut c_void,
) -> c_int {
    let ud = &*(ud as *const PieceData);
    let nq = ud.chain.quadrature_dim();
    ud.chain.quadrature(t, slice(y, ud.n), slice_mut(qdot, nq));
    0
}

unsafe extern "C" fn piece_roots(t: f64, y: sun::N_Vector, g: *mut f64, ud: *mut c_void) -> c_int {
    let ud = &*(ud as *const PieceData);
    let y = slice(y, ud.n);
    if ud.levels.is_empty() {
        *g = ud.chain.end_force_rate(t, y).unwrap_or(f64::NAN);
    } else {
        let f = ud.chain.end_force(t, y);
        for (k, level) in ud.levels.iter().enumerate() {
            *g.add(k) = f - level;
        }
    }
    0
}

/// The banded Jacobian of the leading states (exact kink slopes unless the
/// chain says otherwise) and the activation's own derivative. The column
/// coupling the activation to every velocity lies outside the band and is
/// left out, as CVODE's own band difference quotients leave it out: the
/// system is block triangular, so Newton still converges in two iterations.
unsafe extern "C" fn piece_jacobian(
    t: f64,
    y: sun::N_Vector,
    _fy: sun::N_Vector,
    jmat: sun::SUNMatrix,
    ud: *mut c_void,
    _t1: sun::N_Vector,
    _t2: sun::N_Vector,
    _t3: sun::N_Vector,
) -> c_int {
    let ud = &*(ud as *const PieceData);
    let y = slice(y, ud.n);
    let mut jac = ud.jac.borrow_mut();
    jac.fill_zero();
    if ud.chain.jacobian(t, y, &mut jac).is_err() {
        return 1;
    }
    sun::SUNMatZero(jmat);
    let (lower, upper) = jac.bandwidths();
    for j in 0..ud.lead {
        let col = sun::SUNBandMatrix_Column(jmat, j as i64);
        for i in j.saturating_sub(upper)..=(j + lower).min(ud.lead - 1) {
            *col.offset(i as isize - j as isize) = jac.get(i, j);
        }
    }
    if ud.n > ud.lead {
        let mut coupling = ud.coupling.borrow_mut();
        coupling.iter_mut().for_each(|c| *c = 0.0);
        let mut block = [0.0];
        if ud
            .chain
            .driver_jacobian(t, y, &mut coupling, &mut block)
            .is_err()
        {
            return 1;
        }
        let col = sun::SUNBandMatrix_Column(jmat, ud.lead as i64);
        *col = block[0];
    }
    0
}

/// Integrates a length-controlled `chain` from `y0` over `[0, t_end]` piece
/// by piece between its breakpoints (entering each piece and re-
/// initialising CVODE there, as the integrator must at a discontinuity),
/// reading the quadratures at `stops` (smooth points, interpolated). With
/// `levels` empty, root finding locates the end force's extrema; otherwise
/// the first rising crossing of each level, stopping at the last. The
/// quadratures are under error control with `rtol` and `quad_atol`.
#[allow(clippy::too_many_arguments)]
pub fn run_piecewise(
    chain: &Chain,
    y0: &[f64],
    t_end: f64,
    stops: &[f64],
    levels: &[f64],
    rtol: f64,
    atol: &[f64],
    quad_atol: f64,
    analytic_jacobian: bool,
) -> Result<PiecewiseRun, String> {
    let n = y0.len();
    let lead = n - chain.driver_dim();
    let nq = chain.quadrature_dim();
    let bw = chain.bandwidth();
    let ud = Box::new(PieceData {
        chain,
        n,
        lead,
        jac: RefCell::new(BandMatrix::zeros(lead, bw.lower, bw.upper)),
        coupling: RefCell::new(vec![0.0; lead]),
        levels: levels.to_vec(),
    });
    chain.enter_piece(0.0);
    let mut force_max = chain.end_force(0.0, y0);
    let mut level_times: Vec<Option<f64>> = levels
        .iter()
        .map(|&l| (force_max >= l).then_some(0.0))
        .collect();
    unsafe {
        let mut ctx: sun::SUNContext = std::ptr::null_mut();
        check(
            sun::SUNContext_Create(sun::SUN_COMM_NULL, &mut ctx),
            "SUNContext_Create",
        )?;
        let y = sun::N_VNew_Serial(n as i64, ctx);
        slice_mut(y, n).copy_from_slice(y0);
        let abstol = sun::N_VNew_Serial(n as i64, ctx);
        slice_mut(abstol, n).copy_from_slice(atol);
        let q = sun::N_VNew_Serial(nq.max(1) as i64, ctx);
        slice_mut(q, nq.max(1)).iter_mut().for_each(|x| *x = 0.0);
        let mut mem = sun::CVodeCreate(sun::CV_BDF, ctx);
        let a = sun::SUNBandMatrix(n as i64, bw.upper as i64, bw.lower as i64, ctx);
        let ls = sun::SUNLinSol_Band(y, a, ctx);
        let result = (|| -> Result<PiecewiseRun, String> {
            check(sun::CVodeInit(mem, Some(piece_rhs), 0.0, y), "CVodeInit")?;
            if nq > 0 {
                check(
                    sun::CVodeQuadInit(mem, Some(piece_quad), q),
                    "CVodeQuadInit",
                )?;
                // The work under error control too: more accurate work per
                // cycle at the same cost (N = 16, rtol 1e-8: error 2.0e-7
                // without, 4.2e-8 with atol 1e-4 rtol J), CVODES's best.
                check(
                    sun::CVodeQuadSStolerances(mem, rtol, quad_atol),
                    "CVodeQuadSStolerances",
                )?;
                check(sun::CVodeSetQuadErrCon(mem, 1), "CVodeSetQuadErrCon")?;
            }
            configure(
                mem,
                (rtol, abstol),
                &*ud as *const PieceData as *mut c_void,
                (ls, a),
                analytic_jacobian.then_some(piece_jacobian),
            )?;
            let roots = levels.len().max(1);
            check(
                sun::CVodeRootInit(mem, roots as c_int, Some(piece_roots)),
                "CVodeRootInit",
            )?;
            if !levels.is_empty() {
                let mut up = vec![1 as c_int; roots];
                check(
                    sun::CVodeSetRootDirection(mem, up.as_mut_ptr()),
                    "CVodeSetRootDirection",
                )?;
            }
            let mut stats = Counters::default();
            let mut quad_at_stops = Vec::new();
            let mut rootsfound = vec![0 as c_int; roots];
            let mut next_stop = 0;
            let mut t = 0.0;
            'pieces: loop {
                let piece_end = chain.next_breakpoint(t).map_or(t_end, |b| b.min(t_end));
                check(sun::CVodeSetStopTime(mem, piece_end), "CVodeSetStopTime")?;
                loop {
                    while next_stop < stops.len() && stops[next_stop] <= t {
                        next_stop += 1;
                    }
                    let tout = stops
                        .get(next_stop)
                        .map_or(piece_end, |&s| s.min(piece_end));
                    let flag = sun::CVode(mem, tout, y, &mut t, sun::CV_NORMAL);
                    check(flag, "CVode")?;
                    let ys = slice(y, n);
                    if flag == sun::CV_ROOT_RETURN {
                        check(
                            sun::CVodeGetRootInfo(mem, rootsfound.as_mut_ptr()),
                            "CVodeGetRootInfo",
                        )?;
                        if levels.is_empty() {
                            force_max = force_max.max(chain.end_force(t, ys));
                        } else {
                            for (k, found) in level_times.iter_mut().enumerate() {
                                if rootsfound[k] != 0 && found.is_none() {
                                    *found = Some(t);
                                }
                            }
                            if level_times.iter().all(Option::is_some) {
                                break 'pieces;
                            }
                        }
                        continue;
                    }
                    if stops.get(next_stop) == Some(&tout) {
                        let mut tq = 0.0;
                        check(sun::CVodeGetQuad(mem, &mut tq, q), "CVodeGetQuad")?;
                        quad_at_stops.push(slice(q, nq).to_vec());
                        next_stop += 1;
                    }
                    if tout >= piece_end {
                        break;
                    }
                }
                if t >= t_end {
                    break;
                }
                // A breakpoint: the next piece, and CVODE restarted there.
                chain.enter_piece(t);
                stats.add(counters(mem));
                stats.restarts += 1;
                if nq > 0 {
                    let mut tq = 0.0;
                    check(sun::CVodeGetQuad(mem, &mut tq, q), "CVodeGetQuad")?;
                }
                check(sun::CVodeReInit(mem, t, y), "CVodeReInit")?;
                if nq > 0 {
                    check(sun::CVodeQuadReInit(mem, q), "CVodeQuadReInit")?;
                }
            }
            let ys = slice(y, n);
            if levels.is_empty() {
                force_max = force_max.max(chain.end_force(t, ys));
            }
            stats.add(counters(mem));
            Ok(PiecewiseRun {
                y_end: ys.to_vec(),
                quad_at_stops,
                force_max,
                level_times: level_times.clone(),
                stats,
            })
        })();
        sun::CVodeFree(&mut mem);
        sun::SUNLinSolFree(ls);
        sun::SUNMatDestroy(a);
        sun::N_VDestroy(y);
        sun::N_VDestroy(abstol);
        sun::N_VDestroy(q);
        sun::SUNContext_Free(&mut ctx);
        result
    }
}
