"""
A study's results on disk, and its tidy tables.

Layout of a study folder (``--out DIR``)::

    DIR/study.json                   the study, budget, command, and the cells that could not run yet
    DIR/runs/<run_id>/spec.json      the run (RunSpec), its zoo file conf.yml, the zoo's log train.log,
                     episodes.csv.gz one row per episode, iterations.csv one row per iteration, info.json
    DIR/failures.jsonl               every failed attempt (run, attempt, error)
    DIR/iterations.csv               tidy: one row per run × iteration (and the original logs' rows)
    DIR/episodes.csv.gz              tidy: one row per run × episode

A run's folder appears at once (written aside, then renamed) when the run has finished: a run with a folder is
finished and is never redone.
"""

import json
import os
import shutil
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from benchmarks.compare.studies import RunSpec
from benchmarks.compare.training import RunResult

RUNS = "runs"
ROLLING_WINDOW = 100
KEYS = ["algorithm", "task", "setting", "seed"]
#: the columns that name a run in the tidy tables
RUN_COLUMNS = ["source", "study", *KEYS]
#: the columns of the tidy iteration table
ITERATION_COLUMNS = [
    *RUN_COLUMNS,
    "iteration",
    "episodes",
    "timesteps",
    "batch_return_mean",
    "rolling_return_mean",
    "wall_time",
]
#: the columns of the tidy episode table
EPISODE_COLUMNS = [*RUN_COLUMNS, "episode", "timesteps", "return", "length", "wall_time"]


def run_folder(out: Path, run_id: str) -> Path:
    return Path(out) / RUNS / run_id


def finished_runs(out: Path) -> dict[str, dict[str, Any]]:
    """
    :param out: the study folder
    :return: run id -> the run's ``info.json`` (with ``fingerprint``), for every finished run
    """
    runs: dict[str, dict[str, Any]] = {}
    folder = Path(out) / RUNS
    if not folder.is_dir():
        return runs
    for child in sorted(folder.iterdir()):
        info = child / "info.json"
        if child.is_dir() and not child.name.startswith(".") and info.is_file():
            runs[child.name] = json.loads(info.read_text())
    return runs


def iteration_rows(spec: RunSpec, episodes: pd.DataFrame, iterations: pd.DataFrame) -> pd.DataFrame:
    """
    The tidy iteration table of one run: per iteration, the episodes and steps so far, the mean return of the
    episodes that ended during the iteration (the batch), and the mean of the last 100 episodes (rolling-100).

    :param spec: the run
    :param episodes: its episodes (``timesteps`` at each episode's end, ``return``)
    :param iterations: its iterations (``timesteps`` and ``wall_time`` at the end of each collection)
    :return: one row per iteration, columns :data:`ITERATION_COLUMNS`
    """
    ends = iterations["timesteps"].to_numpy(dtype=np.int64)
    steps = episodes["timesteps"].to_numpy(dtype=np.int64)
    returns = episodes["return"].to_numpy(dtype=float)
    counts = np.searchsorted(steps, ends, side="right")  # episodes finished by the end of each iteration
    cumulative = np.concatenate([[0.0], np.cumsum(returns)])
    previous = np.concatenate([[0], counts[:-1]])
    in_batch = counts - previous
    with np.errstate(invalid="ignore", divide="ignore"):
        batch = np.where(in_batch > 0, (cumulative[counts] - cumulative[previous]) / np.maximum(in_batch, 1), np.nan)
        first = np.maximum(counts - ROLLING_WINDOW, 0)
        rolling = np.where(counts > 0, (cumulative[counts] - cumulative[first]) / np.maximum(counts - first, 1), np.nan)
    return pd.DataFrame(
        {
            "source": "ours",
            "study": spec.study,
            "algorithm": spec.algorithm,
            "task": spec.task,
            "setting": spec.setting,
            "seed": spec.seed,
            "iteration": iterations["iteration"].to_numpy(),
            "episodes": counts,
            "timesteps": ends,
            "batch_return_mean": batch,
            "rolling_return_mean": rolling,
            "wall_time": iterations["wall_time"].to_numpy(dtype=float),
        }
    )[ITERATION_COLUMNS]


def episode_rows(spec: RunSpec, episodes: pd.DataFrame) -> pd.DataFrame:
    """:return: the tidy episode table of one run, columns :data:`EPISODE_COLUMNS`"""
    frame = episodes.copy()
    for column, value in (("source", "ours"), ("study", spec.study), ("algorithm", spec.algorithm), ("task", spec.task)):
        frame[column] = value
    frame["setting"] = spec.setting
    frame["seed"] = spec.seed
    return frame[EPISODE_COLUMNS]


def write_run(out: Path, spec: RunSpec, result: RunResult, attempts: int) -> Path:
    """
    Store a finished run (aside, then renamed into place: a run folder is always complete).

    :param out: the study folder
    :param spec: the run
    :param result: what it produced
    :param attempts: how many attempts it took
    :return: the run's folder
    """
    final = run_folder(out, spec.run_id)
    staging = final.parent / f".{spec.run_id}.partial"
    if staging.exists():
        shutil.rmtree(staging)
    staging.mkdir(parents=True)
    (staging / "spec.json").write_text(json.dumps(spec.to_dict(), indent=1, default=str))
    (staging / "conf.yml").write_text(result.conf)
    (staging / "train.log").write_text(result.log)
    episode_rows(spec, result.episodes).to_csv(staging / "episodes.csv.gz", index=False)
    iteration_rows(spec, result.episodes, result.iterations).to_csv(staging / "iterations.csv", index=False)
    info = {**result.info, "attempts": attempts, "fingerprint": spec.fingerprint(), "run_id": spec.run_id}
    (staging / "info.json").write_text(json.dumps(info, indent=1))  # last: marks the run finished
    if final.exists():
        shutil.rmtree(final)
    os.replace(staging, final)
    return final


def load_runs(out: Path, run_ids: Iterable[str] | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """
    The tidy tables of a study's finished runs.

    :param out: the study folder
    :param run_ids: only these runs (default: every finished run)
    :return: ``(iterations, episodes)``
    """
    ids = list(run_ids) if run_ids is not None else list(finished_runs(out))
    iterations = [pd.read_csv(run_folder(out, run_id) / "iterations.csv") for run_id in ids]
    episodes = [pd.read_csv(run_folder(out, run_id) / "episodes.csv.gz") for run_id in ids]
    return (
        pd.concat(iterations, ignore_index=True) if iterations else pd.DataFrame(columns=ITERATION_COLUMNS),
        pd.concat(episodes, ignore_index=True) if episodes else pd.DataFrame(columns=EPISODE_COLUMNS),
    )


def write_tables(out: Path, original: pd.DataFrame | None = None) -> tuple[Path, Path]:
    """
    Write the study's tidy tables next to it: ``iterations.csv`` (with the original logs' rows, ``source`` =
    ``original``) and ``episodes.csv.gz``.

    :param out: the study folder
    :param original: the original logs' rows (columns of :data:`ITERATION_COLUMNS`), or None
    :return: the two paths
    """
    iterations, episodes = load_runs(out)
    if original is not None and len(original):
        iterations = pd.concat([iterations, original[ITERATION_COLUMNS]], ignore_index=True)
    paths = Path(out) / "iterations.csv", Path(out) / "episodes.csv.gz"
    iterations.to_csv(paths[0], index=False)
    episodes.to_csv(paths[1], index=False)
    return paths


def append_failure(out: Path, record: dict[str, Any]) -> None:
    """Append one failed attempt to ``failures.jsonl``."""
    with open(Path(out) / "failures.jsonl", "a") as file_handler:
        file_handler.write(json.dumps(record, default=str) + "\n")


def read_failures(out: Path) -> list[dict[str, Any]]:
    path = Path(out) / "failures.jsonl"
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
