"""
What studies cost: the measured wall time of their finished runs, the runs their last command still misses (priced at
the median of the finished runs of the same algorithm, task and setting), and the wall time on a machine or cluster
of K cores (each run is one single-core Ray task)::

    python -m benchmarks.compare cost runs/fig5.1 runs/fig5.6 --cores 1 16 64

On K cores a study cannot finish sooner than its longest run, nor sooner than its core-seconds over K; the table
gives the larger of the two, a lower bound that a greedy schedule of runs, longest first, stays within 4/3 of.
"""

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from benchmarks.compare import results, studies

#: the columns of :func:`run_costs`
COST_COLUMNS = ["study", "budget", "algorithm", "task", "setting", "runs", "missing", "median_s", "max_s", "core_hours"]


def run_costs(out: Path) -> pd.DataFrame:
    """
    The cost of one study folder, per algorithm, task and setting.

    :param out: the study folder
    :return: one row per cell (:data:`COST_COLUMNS`): finished runs, runs of the last command not finished yet, the
        median and longest wall time of a finished run (s), and the core-hours of all the cell's runs, the missing
        ones at the median (NaN when no run of the cell finished)
    :raises ValueError: when the folder is not a study folder
    """
    record = results.read_record(out)
    finished = results.scan_runs(out).finished
    walls: dict[tuple[str, str, str], list[float]] = {}
    for run_id, info in finished.items():
        spec = results.read_spec(out, run_id)
        walls.setdefault((spec["algorithm"], spec["task"], spec["setting"]), []).append(float(info["wall_time"]))
    missing: dict[tuple[str, str, str], int] = {}
    for run_id in record["runs"]:
        if run_id not in finished:
            algorithm, task, setting, _ = run_id.split("__")
            missing[(algorithm, task, setting)] = missing.get((algorithm, task, setting), 0) + 1
    rows = []
    for key in sorted(set(walls) | set(missing)):
        seconds = np.asarray(walls.get(key, []), dtype=float)
        median = float(np.median(seconds)) if len(seconds) else float("nan")
        longest = float(seconds.max()) if len(seconds) else float("nan")
        count = missing.get(key, 0)
        total = float(seconds.sum()) + count * median
        rows.append((record["study"], record["budget"], *key, len(seconds), count, median, longest, total / 3600))
    return pd.DataFrame(rows, columns=COST_COLUMNS)


def hours_on(costs: pd.DataFrame, cores: int) -> float:
    """
    :param costs: rows of :func:`run_costs` (one study or several)
    :param cores: cores of the machine or cluster (one run each)
    :return: the lower bound of the wall time in hours: max(core-hours / cores, the longest run)
    """
    if cores < 1:
        raise ValueError(f"cores: {cores} must be a positive integer")
    return max(float(costs["core_hours"].sum()) / cores, float(costs["max_s"].max()) / 3600)


def cost_table(folders: Sequence[Path], cores: Sequence[int] = (1, 16, 64)) -> str:
    """
    A markdown table of the cost of studies: one row per study cell, one total row per study and one for all.

    :param folders: study folders
    :param cores: the machine or cluster sizes of the last columns
    :return: the table
    """
    frames = [run_costs(Path(folder)) for folder in folders]
    header = ["study", "algorithm (setting)", "task", "finished", "missing", "median run", "longest", "core-hours"]
    header += [f"on {k} cores" for k in cores]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]

    def hours(value: float) -> str:
        return "–" if not np.isfinite(value) else f"{value:.2f} h"

    for frame in frames:
        for row in frame.itertuples(index=False):
            default = row.setting == studies.DEFAULT_SETTING.name
            algorithm = str(row.algorithm) if default else f"{row.algorithm}, {row.setting}"
            cells = [f"{row.study} ({row.budget})", algorithm, str(row.task), str(row.runs), str(row.missing)]
            cells += [f"{row.median_s:.0f} s", f"{row.max_s:.0f} s", hours(row.core_hours)]
            lines.append("| " + " | ".join(cells + [""] * len(cores)) + " |")
        if len(frame):
            total = [f"**{frame['study'].iloc[0]}, all**", "", "", str(frame["runs"].sum()), str(frame["missing"].sum())]
            total += ["", "", hours(float(frame["core_hours"].sum()))]
            total += [hours(hours_on(frame, k)) for k in cores]
            lines.append("| " + " | ".join(total) + " |")
    everything = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=COST_COLUMNS)
    if len(frames) > 1 and len(everything):
        total = ["**all studies**", "", "", str(everything["runs"].sum()), str(everything["missing"].sum()), "", ""]
        total += [hours(float(everything["core_hours"].sum()))] + [hours(hours_on(everything, k)) for k in cores]
        lines.append("| " + " | ".join(total) + " |")
    return "\n".join(lines)
