"""
Two sets of learning curves written by ``benchmarks/thesis_curves.py`` (one csv per seed), side by side: the mean
batch return of each at a few iterations with 95 % percentile-bootstrap intervals across seeds, and the paired
difference (B − A, seed by seed) with its interval, and whether the two intervals overlap. Runs with fewer iterations
than the others (still under way, or stopped) are left out, so that every row has the same seeds.

Usage::

    python benchmarks/thesis_curves.py --env RllabInvertedDoublePendulum-v5 --seeds 0 3 11 --output runs/is
    python benchmarks/thesis_curves.py --env RllabInvertedDoublePendulum-v5 --seeds 0 3 11 --output runs/pdis \\
        -params estimator=pdis
    python benchmarks/compare_curves.py runs/is runs/pdis --names IS PDIS
    python benchmarks/compare_curves.py runs/single runs/vector --names "single env" "native vector env"
"""

import argparse
import glob
import os

import numpy as np
import pandas as pd
from thesis_curves import bootstrap_ci

RETURN = "rollout/batch_return_mean"


def curves(folder: str) -> dict[int, np.ndarray]:
    """Seed -> mean batch return at every iteration, from ``seed_<s>.csv`` files."""
    found = {}
    for path in glob.glob(os.path.join(folder, "seed_*.csv")):
        seed = int(os.path.basename(path)[len("seed_") : -len(".csv")])
        found[seed] = pd.read_csv(path)[RETURN].to_numpy()
    if not found:
        raise ValueError(f"folder: no seed_<s>.csv in {folder!r}")
    return found


def interval(values: np.ndarray, rng: np.random.Generator) -> tuple[str, float, float]:
    """``"mean [low, high]"`` and the 95 % percentile-bootstrap interval of the mean of ``values``."""
    low, high = bootstrap_ci(values, rng)
    return f"{values.mean():.0f} [{low:.0f}, {high:.0f}]", low, high


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("a", help="folder of the first set of curves")
    parser.add_argument("b", help="folder of the second set")
    parser.add_argument("--names", nargs=2, default=["A", "B"])
    parser.add_argument("--checkpoints", type=int, nargs="+", default=[1, 5, 10, 20, 30, 40, 50])
    parser.add_argument("--window", type=int, default=10, help="also the mean over the last WINDOW iterations")
    args = parser.parse_args()
    a, b = curves(args.a), curves(args.b)
    full = max(max(len(c) for c in a.values()), max(len(c) for c in b.values()))
    seeds = sorted(s for s in set(a) & set(b) if len(a[s]) == len(b[s]) == full)
    left_out = sorted((set(a) | set(b)) - set(seeds))
    if left_out:
        print(f"left out (not in both sets, or fewer than {full} iterations): seeds {left_out}")
    if len(seeds) < 2:
        raise ValueError(f"a, b: fewer than 2 seeds with {full} iterations in both sets")
    length = full
    table_a = np.array([a[s][:length] for s in seeds])
    table_b = np.array([b[s][:length] for s in seeds])
    rng = np.random.default_rng(0)
    name_a, name_b = args.names
    print(f"{len(seeds)} seeds {seeds}, {length} iterations; mean [95% bootstrap c.i.] across seeds")
    print(f"| iteration | {name_a} | {name_b} | {name_b} − {name_a}, paired | intervals overlap |\n|---|---|---|---|---|")
    rows = [(str(c), table_a[:, c - 1], table_b[:, c - 1]) for c in args.checkpoints if c <= length]
    last = f"mean of {length - args.window + 1}–{length}"
    rows.append((last, table_a[:, -args.window :].mean(axis=1), table_b[:, -args.window :].mean(axis=1)))
    rows.append((f"mean of 1–{length}", table_a.mean(axis=1), table_b.mean(axis=1)))
    for label, col_a, col_b in rows:
        (cell_a, low_a, high_a), (cell_b, low_b, high_b) = interval(col_a, rng), interval(col_b, rng)
        overlap = "yes" if low_a <= high_b and low_b <= high_a else "no"
        print(f"| {label} | {cell_a} | {cell_b} | {interval(col_b - col_a, rng)[0]} | {overlap} |")


if __name__ == "__main__":
    main()
