"""Cross-check of the converged study table against the independent scipy
implementation (reference/scipy_model.py) at scipy's tightest tolerances.

For a fixed sample of the study's points (both fibres, activations 0.2, 0.6
and 1.0, scale factors 1, 13 and 25, simulations I and II) it runs scipy's
Radau at rtol 1e-13, atol 1e-15 (scaled like massmuscle's: x L0 for
positions, x L0 |epsdot0| for velocities). Simulation II is run at the
table's prestretch (scipy_model has no prestretch search), so its peak must
also land at L = L0 when the table says `ok`.

    target/test-venv/bin/python reference/converged/crosscheck.py \
        [--table reference/converged/study.csv] [--out reference/converged/crosscheck.csv] [--jobs 2]

Prints one line per point and the worst relative difference per column.
"""

from __future__ import annotations

import argparse
import csv
import multiprocessing
import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from scipy_model import Muscle, isotonic  # noqa: E402

RTOL, ATOL = 1e-13, 1e-15
SAMPLE = [(f, a, s) for f in ("slow", "fast") for a in ("0.2", "0.6", "1.0") for s in ("1", "13", "25")]
COLUMNS = ("max_strain_rate", "max_strain_rate_ratio", "t_peak", "length_at_peak")


def rows(path):
    with open(path) as fh:
        return list(csv.DictReader(line for line in fh if not line.startswith("#")))


def run(row):
    prestretch = float(row["prestretch_used"]) if row["prestretch_used"] else 0.0
    mu = Muscle(fibre=row["fibre"], activation=float(row["activation"]), scale=float(row["scale"]), masses=16)
    ref = isotonic(mu, prestretch=prestretch, rtol=RTOL, atol=ATOL)
    return row, ref


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--table", default=str(HERE / "study.csv"))
    ap.add_argument("--out", default=str(HERE / "crosscheck.csv"))
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    table = rows(args.table)
    picked = [r for r in table if (r["fibre"], r["activation"], r["scale"]) in SAMPLE]
    assert len(picked) == 2 * len(SAMPLE), len(picked)
    with multiprocessing.Pool(args.jobs) as pool:
        results = pool.map(run, picked)
    worst = {c: (0.0, "") for c in COLUMNS}
    out = []
    for row, ref in results:
        name = f"{row['fibre']} q={row['activation']} scale={row['scale']} sim {row['simulation']}"
        line = {"fibre": row["fibre"], "activation": row["activation"], "scale": row["scale"],
                "simulation": row["simulation"], "status": row["status"], "scipy_interior": ref["interior"]}
        for c in COLUMNS:
            ours, theirs = float(row[c]), float(ref[c])
            rel = abs(ours - theirs) / abs(theirs)
            line[c] = ours
            line["scipy_" + c] = theirs
            line["rel_" + c] = rel
            if rel > worst[c][0]:
                worst[c] = (rel, name)
        # Simulation I: an interior peak is `ok`; simulation II's status also
        # depends on the search, so only an `ok` row must have an interior peak.
        if row["simulation"] == "I":
            agree = ref["interior"] == (row["status"] == "ok")
        else:
            agree = ref["interior"] or row["status"] != "ok"
        line["status_agrees"] = agree
        out.append(line)
        print(f"{name:34} {row['status']:18} rate rel {line['rel_max_strain_rate']:.1e} "
              f"t_peak rel {line['rel_t_peak']:.1e} L rel {line['rel_length_at_peak']:.1e}"
              f"{'' if agree else '  STATUS DIFFERS'}")
    with open(args.out, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(out[0].keys()))
        w.writeheader()
        w.writerows(out)
    print(f"{len(out)} points, scipy Radau rtol {RTOL:g} atol {ATOL:g}; worst relative difference:")
    for c, (rel, name) in worst.items():
        print(f"  {c:24} {rel:.2e}  at {name}")
    bad = [line for line in out if not line["status_agrees"]]
    print(f"statuses agree on {len(out) - len(bad)} of {len(out)}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
