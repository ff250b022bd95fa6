"""docs/model.md sections 8-10: the Rust CLI against scipy_extensions.py.

The first tests check the reference on its own (against scipy_model.py, a
closed form and symmetries of the spec); they need no binary. The rest write
a TOML configuration to tmp_path, run `massmuscle simulate --config F --json`
($MASSMUSCLE_BIN, or target/release/massmuscle) and compare. `pytest -s`
prints every comparison.
"""

import json
import math
import os
import pathlib
import subprocess

import numpy as np
import pytest

from scipy_extensions import C1, C2, Chain, simulate
from scipy_model import Muscle, isotonic

ROOT = pathlib.Path(__file__).resolve().parent.parent
BIN = os.environ.get("MASSMUSCLE_BIN", str(ROOT / "target" / "release" / "massmuscle"))


def rel(a, b):
    return abs(a / b - 1.0)


# ---------------------------------------------------------------- the reference alone

@pytest.mark.parametrize("fibre,scale,activation", [("fast", 10, 0.6), ("slow", 25, 0.2), ("fast", 1, 1.0)])
def test_defaults_are_the_study_model(fibre, scale, activation):
    ours = simulate(dict(fibre=fibre, scale=scale, activation=activation))
    ref = isotonic(Muscle(fibre=fibre, scale=scale, activation=activation), rtol=1e-11, atol=1e-13)
    print(f"{fibre} s={scale} q={activation}: {ours['max_strain_rate']:.12f} vs {ref['max_strain_rate']:.12f}")
    for key in ("max_strain_rate", "t_peak", "length_at_peak"):
        assert rel(ours[key], ref[key]) < 1e-9


def test_activation_dynamics_closed_form(tmp_path):
    # Two masses, a heavy load: the mechanics barely matter, a(t) is the last state.
    T, beta, u, a0 = 0.02, 0.8, 0.7, 0.2
    rate = (beta + (1 - beta) * u) / T
    a_ss = u / (beta + (1 - beta) * u)
    closed = lambda t: a_ss + (a0 - a_ss) * math.exp(-rate * t)
    table = tmp_path / "u.csv"
    table.write_text(f"time_s,excitation\n0.0,{u}\n0.004,{u}\n0.011,{u}\n")
    base = {"masses": 2, "load": 0.3, "initial-activation": a0}
    for t_end in (0.005, 0.02, 0.04):
        for exc in ({"excitation": "step", "excitation-max": u},
                    {"excitation": "table", "excitation-file": str(table)}):
            a = simulate({**base, **exc, "t-end": t_end})["y_end"][-1]
            print(f"{exc['excitation']} t={t_end}: a = {a:.15f}, closed form {closed(t_end):.15f} "
                  f"(rel {rel(a, closed(t_end)):.1e})")
            assert rel(a, closed(t_end)) < 1e-9
    # Across a step's off edge (a breakpoint): pure decay with time constant T/beta.
    t_off, t_end = 0.01, 0.03
    a = simulate({**base, "excitation": "step", "excitation-max": u, "excitation-off": t_off, "t-end": t_end})
    expect = closed(t_off) * math.exp(-beta * (t_end - t_off) / T)
    print(f"after the off edge: rel {rel(a['y_end'][-1], expect):.1e}")
    assert rel(a["y_end"][-1], expect) < 1e-9


def same(a, b, tol=1e-9):
    for key in ("max_strain_rate", "t_peak", "length_at_peak", "massless_strain_rate"):
        assert rel(a[key], b[key]) < tol, key


def test_uniform_profiles_are_the_homogeneous_muscle():
    base = dict(fibre="fast", scale=10, activation=0.6)
    ref = simulate(base)
    same(simulate({**base, "activation-weights": [1.0] * 15, "area-profile": [1.0] * 15,
                   "mass-profile": [2.0] * 16}), ref)
    same(simulate({**base, "activation-weights": {"from": 1.0, "to": 1.0}}), ref)
    same(simulate({**base, "fast-fraction": 1.0}), ref)
    same(simulate({**base, "fibre": "fast", "fast-fraction": 0.0}), simulate({**base, "fibre": "slow"}))
    same(simulate({**base, "activation": 0.8, "activation-weights": [0.75] * 15}), ref)
    # Added mass is extra density (M grows, F0 does not); a uniform area profile
    # is a wider, lighter muscle under the same absolute load Fe = load F0.
    same(simulate({**base, "added-mass": 0.85}), simulate({**base, "density": 1060 * 1.85}))
    same(simulate({**base, "area-profile": 2.0}),
         simulate({**base, "area": 58e-6, "density": 530.0, "load": 0.005}))


def test_profiles_of_the_wrong_length_are_refused():
    with pytest.raises(ValueError):
        Chain({"masses": 8, "area-profile": [1.0] * 8})
    with pytest.raises(ValueError):
        Chain({"masses": 8, "mass-profile": [1.0] * 7})


def test_massless_rate_is_epsdot0_when_the_load_is_the_passive_force():
    # Section 7: Fe = Fp(0) F0 leaves no active force, so Fv = 0 at every activation.
    for q, c1, c2 in ((0.3, C1, C2), (0.9, -12.0, 8.0)):
        chain = Chain({"activation": q, "epsdot0": -8.0, "passive-c1": c1, "passive-c2": c2,
                       "load": math.exp(c1 + c2)})
        assert rel(chain.massless_strain_rate(), -8.0) < 1e-12


def test_gradient_takes_both_end_values():
    chain = Chain({"masses": 5, "activation-weights": {"from": 0.2, "to": 0.8}})
    assert np.allclose(chain.w, [0.2, 0.4, 0.6, 0.8], rtol=1e-15)
    assert chain.w[0] == 0.2 and chain.w[-1] == 0.8  # exactly, as section 10 says


# ---------------------------------------------------------------- the CLI against it

def toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return repr(float(v))  # floats everywhere: "scale = 10.0", never an integer for a real


def cli(cfg, tmp_path):
    path = tmp_path / "config.toml"
    path.write_text("".join(f"{k} = {v if k == 'masses' else toml_value(v)}\n" for k, v in cfg.items()))
    out = subprocess.run([BIN, "simulate", "--config", str(path), "--json"],
                         capture_output=True, text=True)
    assert out.returncode == 0, f"{path.read_text()}\n{out.stderr}"
    return json.loads(out.stdout)


TABLE = "time_s,excitation\n0.0,0.0\n0.004,1.0\n0.015,0.7\n0.03,0.7\n0.05,0.2\n"

CLI_CASES = {
    "0-study-point": {"fibre": "fast", "scale": 10, "activation": 0.6, "masses": 16},
    "1-step": {"fibre": "fast", "scale": 10, "masses": 16, "excitation": "step",
               "excitation-max": 0.5, "excitation-on": 0.0},
    "2-weights": {"fibre": "fast", "scale": 10, "masses": 16, "activation": 0.6,
                  "activation-weights": {"from": 1.0, "to": 0.5}},
    "3-custom-muscle": {"optimal-length": 0.05, "area": 4e-5, "density": 1000, "max-stress": 300e3,
                        "epsdot0": -8, "curvature": 0.25, "skewness": 0.7, "roundness": 2.0,
                        "width": 0.35, "passive-c1": -12.0, "passive-c2": 8.0, "activation": 0.5,
                        "scale": 3, "damping": 0.05},
    "4-step-on-off": {"fibre": "slow", "scale": 5, "excitation": "step",
                      "excitation-on": 0.005, "excitation-off": 0.02},
    "5-bursts": {"fibre": "fast", "scale": 2, "excitation": "bursts", "burst-frequency": 20,
                 "duty": 0.5, "excitation-on": 0.001, "excitation-max": 0.8, "t-end": 0.2},
    "6-table-mixed": {"scale": 4, "masses": 8, "excitation": "table",
                      "excitation-file": "TABLE", "fast-fraction": {"from": 0.0, "to": 1.0},
                      "area-profile": [1.0, 1.1, 1.2, 1.3, 1.2, 1.0, 0.8],
                      "mass-profile": {"from": 1.5, "to": 0.5}, "added-mass": 0.85},
}


@pytest.mark.parametrize("name", list(CLI_CASES))
def test_cli_agrees(name, tmp_path):
    if not pathlib.Path(BIN).exists():
        pytest.skip(f"no binary at {BIN}")
    cfg = dict(CLI_CASES[name])
    if cfg.get("excitation-file") == "TABLE":
        table = tmp_path / "excitation.csv"
        table.write_text(TABLE)
        cfg["excitation-file"] = str(table)
    ref = simulate(cfg, rtol=1e-11, atol=1e-13)
    ours = cli(cfg, tmp_path)
    checks = [("max_strain_rate", True, 1e-6), ("t_peak", True, 1e-4),
              ("length_at_peak", False, 1e-5), ("massless_strain_rate", True, 1e-8)]
    failed = []
    for key, relative, tol in checks:
        diff = rel(ours[key], ref[key]) if relative else abs(ours[key] - ref[key])
        print(f"{name} {key}: {ours[key]:.12g} vs reference {ref[key]:.12g} "
              f"({'rel' if relative else 'abs'} {diff:.1e})")
        if not diff < tol:
            failed.append(key)
    assert not failed, failed
    if "t-end" not in cfg:
        assert ours["status"] == ("ok" if ref["interior"] else "peak_not_interior")
