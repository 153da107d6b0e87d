"""Landing time against the consensus gain K1 (eq. 16): a small sweep with rvz's Python API.

usage: python experiments/api_gain_sweep.py [EXPERIMENT.toml] [--k1 0.01,0.02] [--out FIG.png] [--jobs N]
"""

import argparse

import matplotlib

matplotlib.use("Agg")  # write files, no display needed
import matplotlib.pyplot as plt

import rvzcli


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("experiment", nargs="?", default="experiments/scenario1.toml")
    parser.add_argument("--k1", default="0.01,0.02,0.03,0.04,0.05", help="K1 values [1/s]")
    parser.add_argument("--out", default="landing_vs_k1.png", help="the figure")
    parser.add_argument("--jobs", type=int, default=None, help="worker processes (default: one per core)")
    args = parser.parse_args()

    k1_values = [float(v) for v in args.k1.split(",")]
    table = rvzcli.sweep(args.experiment, {"consensus.k1": k1_values}, controllers="consensus", jobs=args.jobs)
    for k1, outcome, landing_s in zip(table["consensus.k1"], table["termination"], table["landing_time_s"],
                                      strict=True):
        print(f"K1 = {k1:g} 1/s: {outcome}, landing time {landing_s:.2f} s")

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(table["consensus.k1"], table["landing_time_s"], "o-")
    ax.set(xlabel="K1 [1/s]", ylabel="landing time [s]", title=f"{args.experiment}: consensus controllers")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out)
    print(f"figure written to {args.out}")


if __name__ == "__main__":  # the sweep's worker processes import this file: run only when executed
    main()
