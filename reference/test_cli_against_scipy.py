"""The Rust CLI against the independent scipy implementation of docs/model.md.

Run by .ci/run in its own virtual environment. The binary is
$MASSMUSCLE_BIN, or target/release/massmuscle.
"""

import json
import os
import pathlib
import subprocess

import pytest

from scipy_model import Muscle, isotonic

ROOT = pathlib.Path(__file__).resolve().parent.parent
BIN = os.environ.get("MASSMUSCLE_BIN", str(ROOT / "target" / "release" / "massmuscle"))


def cli(**kw):
    args = [BIN, "simulate", "--json"]
    for k, v in kw.items():
        args += ["--" + k.replace("_", "-"), str(v)]
    out = subprocess.run(args, check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


CASES = [
    # (fibre, scale, activation, masses): the closing-note grid, then
    # intermediate points and the extremes of N.
    ("fast", 1, 0.2, 16), ("fast", 1, 1.0, 16), ("fast", 25, 0.2, 16), ("fast", 25, 1.0, 16),
    ("slow", 1, 0.2, 16), ("slow", 1, 1.0, 16), ("slow", 25, 0.2, 16), ("slow", 25, 1.0, 16),
    ("fast", 7, 0.45, 16), ("slow", 13, 0.8, 16), ("fast", 3, 0.3, 2), ("slow", 25, 0.2, 2),
    ("fast", 10, 0.6, 64),
]


@pytest.mark.parametrize("fibre,scale,activation,masses", CASES)
def test_peak_strain_rate_agrees(fibre, scale, activation, masses):
    ours = cli(fibre=fibre, scale=scale, activation=activation, masses=masses)
    ref = isotonic(Muscle(fibre=fibre, activation=activation, scale=scale, masses=masses), rtol=1e-11, atol=1e-13)
    rel = abs(ours["max_strain_rate"] / ref["max_strain_rate"] - 1.0)
    print(f"{fibre} s={scale} q={activation} N={masses}: {ours['max_strain_rate']:.12f} vs "
          f"{ref['max_strain_rate']:.12f} (rel {rel:.1e})")
    assert rel < 1e-7
    assert ours["status"] == ("ok" if ref["interior"] else "peak_not_interior")
    assert abs(ours["length_at_peak"] - ref["length_at_peak"]) < 1e-5
    assert abs(ours["t_peak"] / ref["t_peak"] - 1.0) < 1e-4


def test_many_masses_agree():
    ours = cli(fibre="slow", scale=25, activation=0.2, masses=256)
    ref = isotonic(Muscle(fibre="slow", activation=0.2, scale=25, masses=256), rtol=1e-9, atol=1e-11)
    rel = abs(ours["max_strain_rate"] / ref["max_strain_rate"] - 1.0)
    print(f"N=256: rel {rel:.1e}")
    assert rel < 1e-6


def test_fixed_prestretch_agrees():
    ours = cli(fibre="fast", scale=5, activation=0.5, protocol="prestretch", prestretch=0.1)
    ref = isotonic(Muscle(fibre="fast", activation=0.5, scale=5), prestretch=0.1, rtol=1e-11, atol=1e-13)
    assert abs(ours["max_strain_rate"] / ref["max_strain_rate"] - 1.0) < 1e-7
    assert abs(ours["length_at_peak"] - ref["length_at_peak"]) < 1e-5
