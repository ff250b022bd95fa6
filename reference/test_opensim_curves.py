"""massmuscle's OpenSim muscle curves (crates/massmuscle/src/model/opensim)
against OpenSim 4.6 itself (`pip install opensim`, CPython 3.11 only).

Every curve of every family is evaluated at 1,201 points over its whole
domain (and, for the Bezier curves, 10 % beyond each end, where OpenSim
extrapolates linearly) by OpenSim and by the Rust code, through the example
binary `opensim_curves` (target/release/examples/opensim_curves, or
$MASSMUSCLE_OPENSIM_CURVES; `cargo build --release -p massmuscle --example
opensim_curves`). Values and slopes are compared with

    err = |ours - opensim| / max(|ours|, |opensim|, FLOOR)

and the worst `err` of each curve is printed (pytest -s) and bounded:
1e-10 for the closed-form curves (DeGroote-Fregly 2016, Thelen 2003); for
the Millard 2012 Bezier curves OpenSim stops its Newton solve for the Bezier
parameter at a residual of 100 eps in x, which alone moves y by up to
|dy/dx| 100 eps; the bound used is 1e-10 plus that, and OpenSim's own
integral (numerical, then splined) is bounded by its measured accuracy.
FLOOR = 1e-6 keeps points where both values are ~0 (a passive curve below
slack) from dividing by zero; it is 1e-6 of the curves' unit scale.
"""

import json
import math
import os
import pathlib
import subprocess

import pytest

from opensim_setup import osim  # noqa: E402  (skips the module where OpenSim cannot run)
import numpy as np  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parent.parent
BIN = os.environ.get(
    "MASSMUSCLE_OPENSIM_CURVES", str(ROOT / "target" / "release" / "examples" / "opensim_curves")
)
N = 1201
FLOOR = 1e-6
TOL = 1e-10
# OpenSim's stopping tolerance on the Bezier parameter solve (UTOL in
# SmoothSegmentedFunction.cpp: 100 machine epsilons, as a residual in x).
UTOL = 100 * np.finfo(float).eps
WORST = {}
OPENSIM_INTEGRAL_ERROR = {}


def rust(requests):
    if not os.access(BIN, os.X_OK):
        pytest.fail(f"no {BIN}: build it with `cargo build --release -p massmuscle --example opensim_curves`")
    out = subprocess.run([BIN], input=json.dumps(requests), capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def ours(law, curve, xs, params=None):
    [r] = rust([{"law": law, "curve": curve, "params": params or {}, "x": list(map(float, xs))}])
    return r


def err(a, b, floor=FLOOR):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.abs(a - b) / np.maximum(np.maximum(np.abs(a), np.abs(b)), floor)


def record(name, what, e, bound):
    worst = float(np.max(e))
    WORST[f"{name} {what}"] = worst
    print(f"{name:48s} {what:9s} worst {worst:.2e} (bound {np.max(bound):.1e})")
    assert np.all(e <= bound), f"{name} {what}: worst {worst:.3e} at index {int(np.argmax(e - bound))}"


def grid(lo, hi, pad=0.0):
    w = hi - lo
    return np.linspace(lo - pad * w, hi + pad * w, N)


# ---------------------------------------------------------------- DeGroote


@pytest.mark.parametrize("scale", [1.0, 1.5])
def test_degroote_active_force_length(scale):
    m = osim.DeGrooteFregly2016Muscle()
    m.set_active_force_width_scale(scale)
    r = ours("degroote2016", "active-force-length", [0.0], {"active_force_width_scale": scale})
    assert r["domain"] == [m.getMinNormalizedFiberLength(), m.getMaxNormalizedFiberLength()]
    xs = grid(*r["domain"])
    r = ours("degroote2016", "active-force-length", xs, {"active_force_width_scale": scale})
    record(f"degroote2016 active (scale {scale})", "value",
           err(r["value"], [m.calcActiveForceLengthMultiplier(x) for x in xs]), TOL)
    record(f"degroote2016 active (scale {scale})", "slope",
           err(r["slope"], [m.calcActiveForceLengthMultiplierDerivative(x) for x in xs]), TOL)


def test_degroote_force_velocity_and_inverse():
    m = osim.DeGrooteFregly2016Muscle
    xs = grid(-1.0, 1.0)
    r = ours("degroote2016", "force-velocity", xs)
    assert r["domain"] == [-1.0, 1.0]
    record("degroote2016 force-velocity", "value", err(r["value"], [m.calcForceVelocityMultiplier(v) for v in xs]), TOL)
    # OpenSim has no slope of this curve: its fourth-order central
    # difference (h = 5e-4: truncation ~h^4, rounding ~eps/h) against ours.
    f, h = m.calcForceVelocityMultiplier, 5e-4
    fd = [(f(v - 2 * h) - 8 * f(v - h) + 8 * f(v + h) - f(v + 2 * h)) / (12 * h) for v in xs]
    record("degroote2016 force-velocity", "slope (fd)", err(r["slope"], fd), 1e-9)
    lo, hi = m.calcForceVelocityMultiplier(-1.0), m.calcForceVelocityMultiplier(1.0)
    fs = grid(lo, hi)
    r = ours("degroote2016", "force-velocity-inverse", fs)
    # ours uses asinh, OpenSim the logarithm form: equal to rounding.
    assert np.allclose(r["domain"], [lo, hi], rtol=1e-13, atol=1e-15)
    record("degroote2016 force-velocity inverse", "value", err(r["value"], [m.calcForceVelocityInverseCurve(f) for f in fs]), TOL)


@pytest.mark.parametrize("e0", [0.6, 0.35])
def test_degroote_passive(e0):
    m = osim.DeGrooteFregly2016Muscle()
    m.set_passive_fiber_strain_at_one_norm_force(e0)
    xs = grid(0.2, 1.8)
    p = {"passive_fiber_strain_at_one_norm_force": e0}
    r = ours("degroote2016", "passive-force-length", xs, p)
    name = f"degroote2016 passive (e0 {e0})"
    record(name, "value", err(r["value"], [m.calcPassiveForceMultiplier(x) for x in xs]), TOL)
    record(name, "slope", err(r["slope"], [m.calcPassiveForceMultiplierDerivative(x) for x in xs]), TOL)
    record(name, "integral", err(r["integral"], [m.calcPassiveForceMultiplierIntegral(x) for x in xs]), TOL)


@pytest.mark.parametrize("strain", [0.049, 0.1])
def test_degroote_tendon(strain):
    m = osim.DeGrooteFregly2016Muscle()
    m.set_tendon_strain_at_one_norm_force(strain)
    p = {"tendon_strain_at_one_norm_force": strain}
    r = ours("degroote2016", "tendon-force-length", [1.0], p)
    lo, hi = r["domain"]
    assert math.isclose(lo, m.calcTendonForceLengthInverseCurve(0.0), rel_tol=1e-14)
    assert math.isclose(hi, m.calcTendonForceLengthInverseCurve(5.0), rel_tol=1e-14)
    xs = grid(lo, hi)
    r = ours("degroote2016", "tendon-force-length", xs, p)
    name = f"degroote2016 tendon (strain {strain})"
    record(name, "value", err(r["value"], [m.calcTendonForceMultiplier(x) for x in xs]), TOL)
    record(name, "slope", err(r["slope"], [m.calcTendonForceMultiplierDerivative(x) for x in xs]), TOL)
    record(name, "integral", err(r["integral"], [m.calcTendonForceMultiplierIntegral(x) for x in xs]), TOL)


# ------------------------------------------------------------------ Thelen


class ThelenRig:
    """A Thelen2003Muscle from ground to a body on a slider: the muscle
    length is the slider's coordinate, so every fibre length, tendon length
    and activation can be set in a state and OpenSim's own computed
    multipliers, velocity, stiffnesses and energies read back. Optimal fibre
    length and tendon slack length are 1 m, pennation 0 (so lengths are
    normalised lengths)."""

    F0 = 1000.0

    def __init__(self, **props):
        model = osim.Model()
        body = osim.Body("b", 1.0, osim.Vec3(0), osim.Inertia(1))
        joint = osim.SliderJoint("slider", model.getGround(), body)
        model.addBody(body)
        model.addJoint(joint)
        m = osim.Thelen2003Muscle("m", self.F0, 1.0, 1.0, 0.0)
        for k, v in props.items():
            getattr(m, "set_" + k)(v)
        m.addNewPathPoint("origin", model.getGround(), osim.Vec3(0))
        m.addNewPathPoint("insertion", body, osim.Vec3(0))
        model.addForce(m)
        self.state = model.initSystem()
        self.model, self.coord = model, joint.updCoordinate()
        self.muscle = osim.Thelen2003Muscle.safeDownCast(model.getMuscles().get(0))

    def at(self, fibre, tendon, activation=1.0):
        s = self.state
        self.coord.setValue(s, fibre + tendon, False)
        self.muscle.setActivation(s, activation)
        self.muscle.setFiberLength(s, fibre)
        self.model.realizeDynamics(s)
        return self.muscle, s


def test_thelen_active_and_passive_and_fibre_stiffness():
    props = {"KshapeActive": 0.5, "KshapePassive": 4.0, "FmaxMuscleStrain": 0.5}
    for name, p in [("defaults", {}), ("custom", props)]:
        rig = ThelenRig(**p)
        lmin = rig.muscle.getMinimumFiberLength()
        ls = grid(max(lmin * 1.001, 0.0), 2.0)
        fal, fpe, fv, stiff, pe, a = [], [], [], [], [], 0.7
        for l in ls:
            m, s = rig.at(l, 1.02, a)
            fal.append(m.getActiveForceLengthMultiplier(s))
            fpe.append(m.getPassiveForceMultiplier(s))
            fv.append(m.getForceVelocityMultiplier(s))
            stiff.append(m.getFiberStiffness(s) / rig.F0)
            pe.append(m.getFiberPotentialEnergy(s) / rig.F0)
        act = {k: v for k, v in p.items() if k == "KshapeActive"}
        pas = {k: v for k, v in p.items() if k != "KshapeActive"}
        ra = ours("thelen2003", "active-force-length", ls, act)
        rp = ours("thelen2003", "passive-force-length", ls, pas)
        record(f"thelen2003 active ({name})", "value", err(ra["value"], fal), TOL)
        record(f"thelen2003 passive ({name})", "value", err(rp["value"], fpe), TOL)
        record(f"thelen2003 passive ({name})", "integral", err(rp["integral"], pe), TOL)
        # OpenSim's fibre stiffness is F0 / L_opt (a fv dfal/dl + dfpe/dl)
        # at its own fv: both slopes, scaled by the sum of the magnitudes.
        fv = np.array(fv)
        terms = a * fv * np.array(ra["slope"]), np.array(rp["slope"])
        scale = np.maximum(np.abs(terms[0]) + np.abs(terms[1]), FLOOR)
        record(f"thelen2003 fal, fpe ({name})", "slopes", np.abs(terms[0] + terms[1] - np.array(stiff)) / scale, TOL)


def test_thelen_tendon():
    for name, p in [("defaults", {}), ("custom", {"FmaxTendonStrain": 0.08})]:
        rig = ThelenRig(**p)
        r = ours("thelen2003", "tendon-force-length", [1.0], p)
        ts = grid(*r["domain"])
        fse, k, pe = [], [], []
        for t in ts:
            m, s = rig.at(1.0, t)
            fse.append(m.getTendonForce(s) / rig.F0)
            k.append(m.getTendonStiffness(s) / rig.F0)
            pe.append(m.getTendonPotentialEnergy(s) / rig.F0)
        r = ours("thelen2003", "tendon-force-length", ts, p)
        record(f"thelen2003 tendon ({name})", "value", err(r["value"], fse), TOL)
        record(f"thelen2003 tendon ({name})", "slope", err(r["slope"], k), TOL)
        record(f"thelen2003 tendon ({name})", "integral", err(r["integral"], pe), TOL)


@pytest.mark.parametrize("activation", [0.01, 0.2, 0.5, 1.0])
def test_thelen_force_velocity(activation):
    """OpenSim's normalised fibre velocity from the force (its direction)
    against ours at OpenSim's own fv, from fv < 0 (concentric
    extrapolation) through the eccentric extrapolation: fibre at 1.5 L_opt
    (passive force ~0.43) and tendon lengths spanning those forces."""
    p = {"Af": 0.3, "Flen": 1.6, "fv_linear_extrap_threshold": 0.9}
    for name, props in [("defaults", {}), ("custom", p)]:
        rig = ThelenRig(**props)
        fal = rig.at(1.5, 1.0)[0].getActiveForceLengthMultiplier(rig.state)
        fpe = rig.at(1.5, 1.0)[0].getPassiveForceMultiplier(rig.state)
        flen = props.get("Flen", 1.4)
        # Tendon forces giving fv from -0.3 to 1.15 Flen, through the
        # Thelen curve's own tendon inverse (the toe is stiff enough that a
        # linear map in force is fine-grained enough).
        targets = np.linspace(-0.3, 1.15 * flen, N)
        fse_needed = activation * fal * targets + fpe
        tendon = [tendon_length_for(rig, f) for f in fse_needed]
        fv, v = [], []
        for t in tendon:
            m, s = rig.at(1.5, t, activation)
            fv.append(m.getForceVelocityMultiplier(s))
            v.append(m.getNormalizedFiberVelocity(s))
        rq = {"activation": activation, **props}
        r = ours("thelen2003", "force-velocity-inverse", fv, rq)
        record(f"thelen2003 v(fv) a={activation} ({name})", "value", err(r["value"], v), TOL)
        # And the forward curve fv(v) at OpenSim's velocities.
        r = ours("thelen2003", "force-velocity", v, rq)
        record(f"thelen2003 fv(v) a={activation} ({name})", "value", err(r["value"], fv), TOL)
        # Slope: OpenSim does not expose dv/dfv. Its difference quotient
        # between two states 2e-7 a apart in tendon length (fv steps ~1e-5,
        # truncation ~1e-10, rounding ~1e-10) against ours at the midpoint,
        # away from the pieces' joints (fv = 0, 1, threshold Flen).
        thr = props.get("fv_linear_extrap_threshold", 0.95) * flen
        pairs = []
        for t in tendon[::4]:
            lo_hi = []
            for dt in (-1e-7 * activation, 1e-7 * activation):
                m, s = rig.at(1.5, t + dt, activation)
                lo_hi.append((m.getForceVelocityMultiplier(s), m.getNormalizedFiberVelocity(s)))
            (f0, v0), (f1, v1) = lo_hi
            if not any(min(f0, f1) <= k <= max(f0, f1) for k in (0.0, 1.0, thr)):
                pairs.append((0.5 * (f0 + f1), (v1 - v0) / (f1 - f0)))
        mids, dq = np.array(pairs).T
        slope = ours("thelen2003", "force-velocity-inverse", mids, rq)["slope"]
        record(f"thelen2003 v(fv) a={activation} ({name})", "slope (dq)", err(slope, dq), 1e-6)


def tendon_length_for(rig, fse):
    """The normalised tendon length at which Thelen's tendon force is fse
    (bisection on OpenSim's own tendon force)."""
    lo, hi = 1.0, 2.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        m, s = rig.at(1.5, mid)
        if m.getTendonForce(s) / rig.F0 < fse:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


# ----------------------------------------------------------------- Millard


EPS = np.finfo(float).eps


def bezier_check(name, what, ours_, theirs, slope, ymax, floor=FLOOR):
    """|ours - opensim| <= 1e-10 max(|ours|, |opensim|, floor) + 4 UTOL |slope|
    + 16 eps ymax: OpenSim's u-solve residual (UTOL in x) moves y by
    |dy/dx| UTOL, and its power-basis sums round at eps times the curve's
    scale."""
    ours_, theirs = np.asarray(ours_, float), np.asarray(theirs, float)
    allowance = 4 * UTOL * np.abs(slope) + 16 * EPS * ymax
    scale = np.maximum(np.maximum(np.abs(ours_), np.abs(theirs)), floor)
    bound = TOL + allowance / scale
    record(name, what, np.abs(ours_ - theirs) / scale, bound)


def cumulative_quadrature(f, xs):
    """The integral of f from xs[0] to each xs[k]: 8-point Gauss-Legendre on
    every interval of the (fine) grid."""
    t, w = np.polynomial.legendre.leggauss(8)
    out = [0.0]
    for a, b in zip(xs[:-1], xs[1:]):
        mid, half = 0.5 * (a + b), 0.5 * (b - a)
        out.append(out[-1] + half * sum(wk * f(mid + half * tk) for tk, wk in zip(t, w)))
    return np.array(out)


MILLARD = [
    ("active-force-length", "default", {}, lambda: osim.ActiveForceLengthCurve()),
    (
        "active-force-length",
        "custom",
        dict(min_norm_active_fiber_length=0.5, transition_norm_fiber_length=0.8,
             max_norm_active_fiber_length=1.6, shallow_ascending_slope=0.5, minimum_value=0.05),
        lambda: osim.ActiveForceLengthCurve(0.5, 0.8, 1.6, 0.5, 0.05),
    ),
    ("force-velocity", "default", {}, lambda: osim.ForceVelocityCurve()),
    (
        "force-velocity",
        "custom",
        dict(concentric_slope_at_vmax=0.1, concentric_slope_near_vmax=0.3, isometric_slope=4.0,
             eccentric_slope_at_vmax=0.05, eccentric_slope_near_vmax=0.2,
             max_eccentric_velocity_force_multiplier=1.6, concentric_curviness=0.3, eccentric_curviness=0.7),
        lambda: osim.ForceVelocityCurve(0.1, 0.3, 4.0, 0.05, 0.2, 1.6, 0.3, 0.7),
    ),
    ("passive-force-length", "default", {}, lambda: osim.FiberForceLengthCurve()),
    (
        "passive-force-length",
        "custom",
        dict(strain_at_zero_force=-0.1, strain_at_one_norm_force=0.5, stiffness_at_low_force=0.5,
             stiffness_at_one_norm_force=5.0, curviness=0.3),
        lambda: osim.FiberForceLengthCurve(-0.1, 0.5, 0.5, 5.0, 0.3),
    ),
    ("tendon-force-length", "default", {}, lambda: osim.TendonForceLengthCurve()),
    ("tendon-force-length", "fitted e0 0.06", dict(strain_at_one_norm_force=0.06), lambda: osim.TendonForceLengthCurve(0.06)),
    (
        "tendon-force-length",
        "custom",
        dict(strain_at_one_norm_force=0.06, stiffness_at_one_norm_force=30.0, norm_force_at_toe_end=0.5, curviness=0.8),
        lambda: osim.TendonForceLengthCurve(0.06, 30.0, 0.5, 0.8),
    ),
]


@pytest.mark.parametrize("curve,label,params,make", MILLARD, ids=[f"{c}-{l}" for c, l, _, _ in MILLARD])
def test_millard_curves(curve, label, params, make):
    c = make()
    d = c.getCurveDomain()
    r = ours("millard2012", curve, [1.0], params)
    assert r["domain"] == [d.get(0), d.get(1)], (r["domain"], d)
    xs = grid(d.get(0), d.get(1), pad=0.1)
    r = ours("millard2012", curve, xs, params)
    name = f"millard2012 {curve} ({label})"
    value, slope = np.array(r["value"]), np.array(r["slope"])
    ymax, kmax = np.max(np.abs(value)), np.max(np.abs(slope))
    bezier_check(name, "value", value, [c.calcValue(x) for x in xs], slope, ymax)
    # The slope moves with u by |d2y/dx2| UTOL (the curvature from our own
    # slopes' differences). OpenSim's power-basis dy/du sums terms ~100
    # times the control points' size that cancel where the slope is ~0
    # (absolute errors ~1e-13 measured), so the slope's floor is 1e-3 of
    # the curve's largest slope.
    curvature = np.abs(np.gradient(slope, xs))
    bezier_check(name, "slope", slope, [c.calcDerivative(x, 1) for x in xs], curvature, kmax, 1e-3 * kmax)
    if curve in ("passive-force-length", "tendon-force-length"):
        ours_int = np.array(r["integral"])
        theirs = np.array([c.calcIntegral(x) for x in xs])
        # Ours against a quadrature of OpenSim's own values, to 1e-10 of the
        # integral's scale (quadrature error ~1e-14 on grid intervals of
        # 1e-3 across C2 joints).
        quad = cumulative_quadrature(c.calcValue, xs)
        imax = np.max(np.abs(quad))
        e = np.abs(ours_int - ours_int[0] - quad) / np.maximum(np.abs(quad), 1e-3 * imax)
        record(name, "integral vs quadrature of OpenSim's values", e, TOL)
        # OpenSim's calcIntegral itself (an integration splined through 100
        # points per segment) is coarser: its own error against the same
        # quadrature, measured, bounds our difference to it.
        own = np.abs(theirs - theirs[0] - quad) / np.maximum(np.abs(quad), 1e-3 * imax)
        OPENSIM_INTEGRAL_ERROR[name] = float(np.max(own))
        print(f"{name:48s} OpenSim's own calcIntegral error {np.max(own):.2e}")
        e = np.abs(ours_int - theirs) / np.maximum(np.abs(quad), 1e-3 * imax)
        record(name, "integral vs calcIntegral", e, np.max(own) * 1.01 + TOL)
        assert np.max(own) < 2e-4
