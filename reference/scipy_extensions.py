"""An independent numpy/scipy implementation of docs/model.md sections 8-10.

Every constant settable (8), parallel damping (8), excitation with Zajac
activation dynamics and breakpoints (9), heterogeneous muscles (10). Written
from the spec alone, in the style of scipy_model.py: state
[x_2..x_N, v_2..v_N] (+ the activation a when the excitation is not
constant), scipy's Radau with a sparsity pattern, scipy's event location for
the peak. With every extension at its default it is the model of
scipy_model.py.

A configuration is a dict with the CLI's TOML keys (kebab-case; snake_case
is accepted too). SI units; shortening is a negative strain rate.
"""

from __future__ import annotations

import csv

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq
from scipy.sparse import lil_matrix

from scipy_model import BASE, C1, C2, FIBRES, R, S, W

DEFAULTS = {
    "scale": 1.0, "mass": None, "optimal-length": BASE["L0"], "area": BASE["A"],
    "density": BASE["rho"], "max-stress": BASE["sigma0"],
    "masses": 16, "load": 0.01, "activation": 1.0,
    "fibre": "fast", "epsdot0": None, "curvature": None,
    "skewness": W, "roundness": R, "width": S, "passive-c1": C1, "passive-c2": C2,
    "eccentric-plateau": 1.5, "eccentric-gain": 0.5, "eccentric-slope": 7.56,
    "damping": 0.0,
    "excitation": "constant", "excitation-max": None, "excitation-on": 0.0,
    "excitation-off": None, "burst-frequency": None, "duty": None, "excitation-file": None,
    "activation-time": 0.02, "activation-beta": 0.8, "initial-activation": 0.0,
    "activation-weights": 1.0, "fast-fraction": None, "area-profile": 1.0,
    "mass-profile": 1.0, "added-mass": 0.0,
    "t-end": None, "time-limit": None, "strain-limit": -0.5,
}


def profile(value, n, name):
    """Section 10: a scalar, a list of length n, or {from = X, to = Y}."""
    if isinstance(value, dict):
        x, y = float(value["from"]), float(value["to"])
        arr = x + (y - x) * np.arange(n) / max(n - 1, 1)
        arr[-1] = y if n > 1 else x  # "the last exactly Y": x + (y - x) can round off
        return arr
    arr = np.atleast_1d(np.asarray(value, dtype=float))
    if arr.size == 1:
        return np.full(n, arr[0])
    if arr.size != n:
        raise ValueError(f"{name}: {arr.size} values, the chain needs {n}")
    return arr


def fv(rate, e0, k, plateau, gain, slope):
    x = rate / e0
    # np.where evaluates both branches; each has a pole on the other side of 0.
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(rate < 0.0, (1.0 - x) / (1.0 + x / k),
                        plateau - gain * (1.0 + x) / (1.0 - slope * x / k))


class Chain:
    def __init__(self, cfg):
        c = dict(DEFAULTS)
        for key, value in cfg.items():
            key = key.replace("_", "-")
            if key not in DEFAULTS:
                raise KeyError(f"unknown key {key!r}")
            c[key] = value
        self.c = c
        # Section 8: a base muscle, scaled by lambda (or by a target mass).
        L0b, Ab, rho = c["optimal-length"], c["area"], c["density"]
        lam = c["scale"] if c["mass"] is None else (c["mass"] / (rho * Ab * L0b)) ** (1 / 3)
        self.L0, A = L0b * lam, Ab * lam**2
        self.M, self.F0 = rho * A * self.L0, c["max-stress"] * A
        self.N = N = int(c["masses"])
        self.K = K = N - 1
        self.l0 = self.L0 / K
        self.Fe = c["load"] * self.F0            # F0 of the whole muscle, not alpha-weighted
        self.q = c["activation"]
        ecc = (c["eccentric-plateau"], c["eccentric-gain"], c["eccentric-slope"])
        if c["fast-fraction"] is None:           # homogeneous fibre, preset or custom
            e0, k = FIBRES[c["fibre"]]
            e0 = e0 if c["epsdot0"] is None else c["epsdot0"]
            k = k if c["curvature"] is None else c["curvature"]
            self.fv = lambda rate: fv(rate, e0, k, *ecc)
            self.e0n = np.full(K, float(e0))
        else:                                    # two elements in parallel, preset constants
            phi = profile(c["fast-fraction"], K, "fast-fraction")
            (ef, kf), (es, ks) = FIBRES["fast"], FIBRES["slow"]
            self.fv = lambda rate: phi * fv(rate, ef, kf, *ecc) + (1 - phi) * fv(rate, es, ks, *ecc)
            self.e0n = phi * ef + (1 - phi) * es
        self.F0n = self.F0 * profile(c["area-profile"], K, "area-profile")
        self.w = profile(c["activation-weights"], K, "activation-weights")
        mu = profile(c["mass-profile"], N, "mass-profile")
        self.m = self.M * (1 + c["added-mass"]) * mu / mu.sum()
        self.d = c["damping"]
        # Section 9.
        self.kind = c["excitation"]
        self.dynamic = self.kind != "constant"
        self.umax = self.q if c["excitation-max"] is None else c["excitation-max"]
        self.T, self.beta = c["activation-time"], c["activation-beta"]
        if self.kind == "table":
            with open(c["excitation-file"], newline="") as fh:
                rows = list(csv.reader(fh))[1:]  # skip the header line
            rows = [r for r in rows if r and r[0].strip()]
            self.tab_t = np.array([float(r[0]) for r in rows])
            self.tab_u = np.array([float(r[1]) for r in rows])
        elif self.kind not in ("constant", "step", "bursts"):
            raise ValueError(f"unknown excitation {self.kind!r}")

    def fa(self, eps):
        c = self.c
        return np.exp(-np.abs(((eps + 1.0) ** c["skewness"] - 1.0) / c["width"]) ** c["roundness"])

    def fp(self, eps):
        return np.exp(self.c["passive-c1"] + self.c["passive-c2"] * (eps + 1.0))

    def seg_force(self, eps, rate, a):
        active = self.w * a * self.fa(eps) * self.fv(rate)
        return self.F0n * (active + self.fp(eps)) + self.F0n * self.d * rate / np.abs(self.e0n)

    def u(self, t):
        """The excitation at t (exact definition; the integrator only asks for it
        strictly inside a piece between breakpoints)."""
        c = self.c
        if self.kind == "constant":
            return self.q
        if self.kind == "table":
            return float(np.interp(t, self.tab_t, self.tab_u))  # holds the end rows outside
        off = c["excitation-off"]
        if t < c["excitation-on"] or (off is not None and t >= off):
            return 0.0
        if self.kind == "step":
            return self.umax
        phase = ((t - c["excitation-on"]) * c["burst-frequency"]) % 1.0
        return self.umax if phase < c["duty"] else 0.0

    def breakpoints(self, t_bound):
        """Every discontinuity of u (or of its slope, for a table) in (0, t_bound)."""
        c = self.c
        if self.kind == "constant":
            pts = []
        elif self.kind == "table":
            pts = list(self.tab_t)
        else:
            t_on, off = c["excitation-on"], c["excitation-off"]
            pts = [t_on] + ([off] if off is not None else [])
            if self.kind == "bursts":
                f, D = c["burst-frequency"], c["duty"]
                stop = t_bound if off is None else min(off, t_bound)
                j = 0
                while t_on + j / f < stop:
                    pts += [t_on + j / f, t_on + (j + D) / f]
                    j += 1
        return sorted({p for p in pts if 0.0 < p < t_bound})

    def rhs(self, u):
        K = self.K
        mm = self.m[1:]

        def f(t, y):
            x = np.concatenate(([0.0], y[:K]))
            v = np.concatenate(([0.0], y[K:2 * K]))
            a = y[2 * K] if self.dynamic else self.q
            F = self.seg_force(np.diff(x) / self.l0 - 1.0, np.diff(v) / self.l0, a)
            acc = (np.append(F[1:], self.Fe) - F) / mm
            if not self.dynamic:
                return np.concatenate((y[K:], acc))
            uu = u(t)
            da = (uu - a * (self.beta + (1.0 - self.beta) * uu)) / self.T
            return np.concatenate((y[K:2 * K], acc, [da]))
        return f

    def sparsity(self):
        K, n = self.K, 2 * self.K + self.dynamic
        pat = lil_matrix((n, n))
        for j in range(K):
            pat[j, K + j] = 1
            for i in range(max(0, j - 1), min(K, j + 2)):
                pat[K + j, i] = pat[K + j, K + i] = 1
            if self.dynamic:
                pat[K + j, 2 * K] = 1   # every force depends on a
        if self.dynamic:
            pat[2 * K, 2 * K] = 1
        return pat.tocsr()

    def massless_strain_rate(self):
        """Each segment of a massless chain carries Fe at strain 0: solve for its
        rate (shortening branch when the load allows it), then average."""
        if not self.dynamic:
            a = self.q
        else:
            a = self.umax / (self.beta + (1.0 - self.beta) * self.umax)
        rates, zero = [], np.zeros(self.K)
        for n in range(self.K):
            def g(r):
                return self.seg_force(zero, zero + r, a)[n] - self.Fe
            lo, hi = self.e0n[n], -self.e0n[n]      # g increases with r
            for _ in range(60):
                if g(lo) < 0 < g(hi):
                    break
                lo, hi = 2 * lo, 2 * hi
            else:
                return float("nan")                 # e.g. an unexcited segment without damping
            rates.append(brentq(g, lo, hi, xtol=1e-15, rtol=1e-15, maxiter=500))
        return float(np.mean(rates))


def simulate(cfg, rtol=1e-11, atol=1e-13):
    """Simulation I with the extensions. Without t-end: stop at the first
    interior local minimum of v_N with v_N < 0, or at the strain limit, or at
    the time limit. With t-end: the most negative v_N / L0 over [0, t_end]."""
    ch = Chain(cfg)
    K, c = ch.K, ch.c
    y = np.concatenate((ch.l0 * np.arange(1, K + 1), np.zeros(K)))
    if ch.dynamic:
        y = np.append(y, c["initial-activation"])
    e0ref = np.max(np.abs(ch.e0n))
    atol_v = [np.full(K, atol * ch.L0), np.full(K, atol * ch.L0 * e0ref)]
    atol_v = np.concatenate(atol_v + ([[atol]] if ch.dynamic else []))
    t_end = c["t-end"]
    t_bound = t_end if t_end is not None else (c["time-limit"] or 100.0 / np.min(np.abs(ch.e0n)))
    jac = ch.sparsity()

    def strain(t, yy):
        x = np.concatenate(([0.0], yy[:K]))
        return np.min(np.diff(x) / ch.l0 - 1.0) - c["strain-limit"]
    strain.terminal, strain.direction = True, -1.0

    def result(t, yy, interior):
        return dict(max_strain_rate=yy[2 * K - 1] / ch.L0, t_peak=t, length_at_peak=yy[K - 1] / ch.L0,
                    interior=interior, massless_strain_rate=ch.massless_strain_rate(),
                    y_end=yy, t_end=t)

    t, best = 0.0, (0.0, y)         # best = (t, state) of the most negative v_N so far (t-end mode)
    rising = True                   # which crossing of the end acceleration we wait for
    edges = ch.breakpoints(t_bound) + [t_bound]
    for b in edges:
        # Excitation on this piece: u is continuous inside, so ask at the piece's
        # midpoint for the piecewise-constant kinds (never at an edge).
        u = ch.u if ch.kind == "table" else (lambda _t, _u=ch.u(0.5 * (t + b)): _u)
        f = ch.rhs(u)
        while t < b:
            def peak(tt, yy):
                return f(tt, yy)[2 * K - 1]
            peak.direction = 1.0 if (rising or t_end is not None) else -1.0
            peak.terminal = t_end is None
            events = [peak] if t_end is not None else [peak, strain]
            sol = solve_ivp(f, (t, b), y, method="Radau", rtol=rtol, atol=atol_v,
                            events=events, jac_sparsity=jac)
            if t_end is not None:
                for te, ye in zip(sol.t_events[0], sol.y_events[0]):
                    if ye[2 * K - 1] < best[1][2 * K - 1]:
                        best = (te, ye)
                t, y = b, sol.y[:, -1]
                continue
            if sol.t_events[1].size:
                return result(sol.t_events[1][0], sol.y_events[1][0], False)
            if sol.t_events[0].size:
                te, ye = sol.t_events[0][0], sol.y_events[0][0]
                if rising and ye[2 * K - 1] < 0:
                    return result(te, ye, True)
                # A minimum with v_N >= 0 (or a maximum): restart from it, now
                # waiting for the opposite crossing so it is not found again.
                rising = not rising
                t, y = te, ye
                continue
            t, y = b, sol.y[:, -1]
    if t_end is None:
        return result(t, y, False)
    if y[2 * K - 1] < best[1][2 * K - 1]:
        best = (t, y)
    out = result(best[0], best[1], bool(0.0 < best[0] < t_end))
    out["y_end"], out["t_end"] = y, t
    return out
