"""Reproduce the source's Figure S1 with massmuscle and matplotlib.

N = 16 point masses, fast fibres, 1.05 g (scale 1), activation 0.2, load
0.01 F0, first 20 ms: displacement, velocity and acceleration of every mass
against time, the last (free-end) mass dashed.

    python examples/python/figure_s1.py [output.png]
"""

import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import massmuscle  # noqa: E402


def main(path: str = "figure_s1_python.png") -> None:
    r = massmuscle.simulate(fibre="fast", scale=1, activation=0.2, masses=16, load=0.01, t_end=0.02)
    t_ms = r.t * 1e3
    moving = range(1, r.x.shape[1])  # mass 1 is fixed
    colours = plt.cm.viridis(np.linspace(0, 1, len(moving)))
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(7, 9))
    panels = [
        ((r.x - r.x[0]) * 1e3, "displacement (mm)"),
        (r.v, "velocity (m/s)"),
        (r.a, "acceleration (m/s$^2$)"),
    ]
    for ax, (data, label) in zip(axes, panels):
        for colour, n in zip(colours, moving):
            last = n == r.x.shape[1] - 1
            ax.plot(t_ms, data[:, n], color=colour, ls="--" if last else "-", lw=2 if last else 1,
                    label=f"mass {n + 1}" if n in (1, r.x.shape[1] - 1) else None)
        ax.set_ylabel(label)
    late = r.t > 0.02 * r.t[-1]
    axes[2].set_ylim(r.a[late].min() * 1.1, r.a[late].max() * 1.1 + 1e-9)
    axes[2].set_xlabel("time (ms)")
    axes[0].legend(loc="lower left")
    fig.suptitle(f"Figure S1: peak strain rate {r.max_strain_rate:.4f} 1/s "
                 f"({r.max_strain_rate_ratio:.4f} epsdot0) at {r.t_peak * 1e3:.3f} ms")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")


if __name__ == "__main__":
    main(*sys.argv[1:])
