"""Estimate what the full default study would cost with scipy.

Running all 900 points (simulation II needs a root search of several
integrations each) with scipy would take hours, so this times scipy's
solve_ivp on a sample of simulation I points at the study's tolerance and
scales by the number of integrations the study needs (simulation I: one per
point; simulation II: counted from massmuscle's own runs of the sampled
points). Prints one JSON line; the result is an estimate, and says so.
"""

import json
import pathlib
import subprocess
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "reference"))
from scipy_model import Muscle, isotonic  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parent.parent
BIN = ROOT / "target" / "release" / "massmuscle"
SAMPLE = [("slow", 1, 0.2), ("fast", 5, 0.6), ("slow", 13, 1.0), ("fast", 20, 0.4), ("slow", 25, 0.8), ("fast", 9, 0.3)]


def main():
    best = None
    for method in ("LSODA", "BDF", "Radau"):
        start = time.perf_counter()
        for fibre, scale, q in SAMPLE:
            isotonic(Muscle(fibre=fibre, activation=q, scale=scale, masses=16), rtol=1e-8, atol=1e-10, method=method)
        per = (time.perf_counter() - start) / len(SAMPLE)
        if best is None or per < best[1]:
            best = (method, per)
    counts = []
    for fibre, scale, q in SAMPLE:
        out = subprocess.run([str(BIN), "simulate", "--json", "--protocol", "prestretch", "--fibre", fibre,
                              "--scale", str(scale), "--activation", str(q)], capture_output=True, text=True, check=True)
        counts.append(json.loads(out.stdout)["solver"]["integrations"])
    per_point_ii = sum(counts) / len(counts)
    integrations = 450 + 450 * per_point_ii
    print(json.dumps({
        "tool": "scipy-study-estimate", "method": f"scipy-{best[0]}", "seconds_per_integration": best[1],
        "integrations": integrations, "estimated_wall_one_core": best[1] * integrations,
        "estimated_wall_two_cores": best[1] * integrations / 2, "sample_points": len(SAMPLE),
    }))


if __name__ == "__main__":
    main()
