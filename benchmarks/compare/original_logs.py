"""
The per-iteration returns of the original implementation's stored experiment logs (the authors' repository
``SamueleMeta/baselines``, folder ``baselines/optimalMis/experiments/``), to overlay on our curves.

Two sources (``--original-logs PATH``):

- a tidy csv (``checkpoints.csv``: ``task, algorithm, seed, iteration, episodes, timesteps, batch_return_mean,
  source_path``, optionally ``setting``), e.g. checkpoints transcribed from those logs;
- a local checkout of the authors' repository (or any folder below it): every ``*.csv`` whose name is one of the
  authors' run names is read (columns ``Iteration``, ``EpisodesSoFar``, ``TimestepsSoFar``, ``EpRewMean``).

Run names, mapped to our algorithm, task and setting::

    [optimalis,-1,pen]RLLAB.CARTPOLE_delta=0.75_seed=0_<time>.csv    po2pe, RllabCartPole-v0, ""
    [alpha^1,pen,0.75]RLLAB.CARTPOLE_delta=0.75_seed=0_<time>.csv    po2pe (h = (.)^1), ""
    [optimalis,50,2]RLLAB.CARTPOLE_delta=0.75_seed=0_<time>.csv      po2pe, "n=50,J=2"
    [pois,-1]RLLAB.CARTPOLE_delta=0.4_seed=0_<time>.csv              pois (fixed std), ""
    [pois,learnable]...                                              pois, "learnable_std"
    [pois,11]RLLAB.CARTPOLE_delta=0.4_seed=0_<time>.csv              pois, "n=11,J=1"
    trpo/RLLAB.CARTPOLE_maxkl=0.01_seed=0_<time>.csv                 trpo, ""

The setting is ``""`` for the runs of the thesis's tables (Appendix B); a δ (or Max KL) other than the table's is
added to it (``"delta=0.9"``), so such runs are never overlaid as the table's. The original TRPO is overlaid on both of
our TRPO columns (:data:`OVERLAID_ON`): ``trpo_episodes`` (n complete episodes a batch, as the original) and the
fixed-step ``trpo``. The log-std in the names is not part
of the setting (the Swimmer runs used −0.6 where Table B.4 says −1; see ``docs/reproduction.md``).
Rows are tagged ``source = original``; nothing from the authors' repository is stored in ours.
"""

import os
import re
import sys
from pathlib import Path

import numpy as np
import pandas as pd

#: where ``--original-logs`` points by default (if the file exists)
DEFAULT_PATHS = (os.environ.get("SB3_PO2PE_ORIGINAL_LOGS", ""), "/work/cache/original_logs/checkpoints.csv")
COLUMNS = ["task", "algorithm", "setting", "seed", "iteration", "episodes", "timesteps", "batch_return_mean", "source_path"]
TASKS = {
    "CARTPOLE": "RllabCartPole-v0",
    "MOUNTAINCAR": "RllabMountainCar-v0",
    "INVERTEDDOUBLEPENDULUM": "RllabInvertedDoublePendulum-v5",
    "SWIMMER": "RllabSwimmer-v5",
    "HOPPER": "RllabHopper-v5",
    "HALFCHEETAH": "RllabHalfCheetah-v5",
}
#: δ (PO²PE, POIS) and Max KL (TRPO) of Tables B.1-B.8, by (task, algorithm, batch size n)
TABLE_STEP: dict[tuple[str, str, int], float] = {
    **{("RllabCartPole-v0", "po2pe", n): 0.75 for n in (100, 50, 11)},
    **{("RllabCartPole-v0", "pois", n): 0.4 for n in (100, 50, 11)},
    ("RllabCartPole-v0", "trpo", 100): 0.01,
    ("RllabCartPole-v0", "trpo", 50): 0.001,
    ("RllabCartPole-v0", "trpo", 11): 0.001,
    ("RllabMountainCar-v0", "po2pe", 100): 0.9,
    ("RllabMountainCar-v0", "pois", 100): 0.9,
    ("RllabMountainCar-v0", "trpo", 100): 0.01,
    ("RllabInvertedDoublePendulum-v5", "po2pe", 100): 0.99,
    ("RllabInvertedDoublePendulum-v5", "pois", 100): 0.1,
    ("RllabInvertedDoublePendulum-v5", "trpo", 100): 0.001,
    ("RllabSwimmer-v5", "po2pe", 100): 0.99,
    ("RllabSwimmer-v5", "pois", 100): 0.8,
    ("RllabSwimmer-v5", "trpo", 100): 0.01,
    ("RllabHopper-v5", "po2pe", 100): 0.99,
    ("RllabHopper-v5", "pois", 100): 0.99,
    ("RllabHalfCheetah-v5", "po2pe", 100): 0.7,
    ("RllabHalfCheetah-v5", "pois", 100): 0.99,
}
#: original algorithm -> the algorithms of ours its logs are overlaid on (the others: the same name)
OVERLAID_ON: dict[str, tuple[str, ...]] = {"trpo": ("trpo", "trpo_episodes")}
_NAME = re.compile(
    r"^(?:\[(?P<tags>[^\]]*)\])?RLLAB\.(?P<env>[A-Z_\-]+)_(?P<params>(?:[a-z_]+=[^_]+_)*)seed=(?P<seed>\d+)_[\d.]+\.csv$"
)


def _integer(text: str) -> int | None:
    return int(text) if re.fullmatch(r"\d+", text) else None


def parse_name(name: str) -> dict[str, object] | None:
    """
    :param name: a csv file name of the authors' experiment folders
    :return: ``task``, ``algorithm``, ``setting``, ``seed``; None for a name that is not a run of ours to compare
    """
    match = _NAME.match(name)
    if match is None:
        return None
    task = TASKS.get(re.sub(r"[^A-Z]", "", match["env"]))
    tags = [tag.strip() for tag in (match["tags"] or "").split(",") if tag.strip()]
    params = dict(part.split("=", 1) for part in match["params"].strip("_").split("_") if "=" in part)
    if task is None:
        return None
    parts: list[str] = []
    n, inner = 100, 1
    if tags and (tags[0] == "optimalis" or tags[0].startswith("alpha^")):
        algorithm = "po2pe"
        if len(tags) > 1 and _integer(tags[1]):
            n = int(tags[1])
            inner = (_integer(tags[2]) or 1) if len(tags) > 2 else 1
        if tags[0].startswith("alpha^") and float(tags[0].split("^", 1)[1]) != 1.0:
            parts.append(f"power={float(tags[0].split('^', 1)[1]):g}")
    elif tags and tags[0] == "pois":
        algorithm = "pois"
        if len(tags) > 1 and tags[1] == "learnable":
            parts.append("learnable_std")
        elif len(tags) > 1 and _integer(tags[1]):
            n = int(tags[1])
    elif not tags and "maxkl" in params:
        algorithm = "trpo"
    else:
        return None
    if n != 100:
        parts.insert(0, f"n={n},J={inner}")
    key = "maxkl" if algorithm == "trpo" else "delta"
    expected = TABLE_STEP.get((task, algorithm, n))
    if key in params and expected is not None and not np.isclose(float(params[key]), expected):
        parts.append(f"{key}={float(params[key]):g}")
    return {"task": task, "algorithm": algorithm, "setting": ",".join(parts), "seed": int(match["seed"])}


def _read_run(path: Path, root: Path) -> pd.DataFrame | None:
    meta = parse_name(path.name)
    if meta is None:
        return None
    frame = pd.read_csv(path)
    if "Iteration" not in frame.columns and "EpisodesSoFar" in frame.columns:
        # the authors' TRPO logs (baselines' logger) have no Iteration column: one row is one iteration
        frame["Iteration"] = np.arange(1, len(frame) + 1)
    needed = {
        "Iteration": "iteration",
        "EpisodesSoFar": "episodes",
        "TimestepsSoFar": "timesteps",
        "EpRewMean": "batch_return_mean",
    }
    if not set(needed) <= set(frame.columns):
        print(f"original logs: {path} lacks some of {sorted(needed)}: skipped", file=sys.stderr)
        return None
    frame = frame[list(needed)].rename(columns=needed)
    if frame["iteration"].min() == 0:  # the authors' logs count from 0; ours from 1
        frame["iteration"] += 1
    for key, value in meta.items():
        frame[key] = value
    frame["source_path"] = str(path.relative_to(root))
    return frame[COLUMNS]


def load(path: Path) -> pd.DataFrame:
    """
    The original logs' rows.

    :param path: a tidy csv or a folder of the authors' repository
    :return: columns :data:`COLUMNS`
    :raises ValueError: when the path does not exist
    """
    path = Path(path)
    if path.is_file():
        frame = pd.read_csv(path)
        missing = set(COLUMNS) - {"setting"} - set(frame.columns)
        if missing:
            raise ValueError(f"original logs: {path} lacks the columns {sorted(missing)}; expected {COLUMNS}")
        if "setting" not in frame.columns:
            frame["setting"] = ""  # the transcribed checkpoints are the runs of the tables
        frame["setting"] = frame["setting"].fillna("")
        return frame[COLUMNS]
    if path.is_dir():
        frames = [run for csv in sorted(path.rglob("*.csv")) if (run := _read_run(csv, path)) is not None]
        return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=COLUMNS)
    raise ValueError(f"original logs: {path} is neither a csv file nor a folder")


def as_our_algorithms(logs: pd.DataFrame, algorithms: list[str] | tuple[str, ...]) -> pd.DataFrame:
    """
    The original logs' rows under the names of our algorithms they are compared with (:data:`OVERLAID_ON`): the
    original TRPO's rows once for every TRPO column of ours among ``algorithms``.

    :param logs: rows of :func:`load`
    :param algorithms: our algorithms (a study's)
    :return: the rows of the original algorithms that match one of ``algorithms``, renamed
    """
    frames = []
    for original, rows in logs.groupby("algorithm", sort=False):
        for ours in OVERLAID_ON.get(str(original), (str(original),)):
            if ours in algorithms:
                frames.append(rows.assign(algorithm=ours))
    return pd.concat(frames, ignore_index=True) if frames else logs.iloc[:0]


def default_path() -> Path | None:
    """:return: the first of :data:`DEFAULT_PATHS` that exists, None if none does"""
    for candidate in DEFAULT_PATHS:
        if candidate and Path(candidate).exists():
            return Path(candidate)
    return None


def for_study(out: Path, path: Path | None = None) -> pd.DataFrame | None:
    """
    The original logs' rows that match a study's cells, as rows of the tidy iteration table (``source`` =
    ``original``, the study's setting names; no rolling mean or wall time).

    :param out: the study folder (its ``study.json``)
    :param path: the logs (default: :func:`default_path`)
    :return: the rows, or None when there are no logs
    """
    from benchmarks.compare import studies
    from benchmarks.compare.results import ITERATION_COLUMNS, read_record

    path = path if path is not None else default_path()
    if path is None:
        return None
    record = read_record(out)
    if record.get("x_axis") == "timesteps":  # the logs hold batch means per iteration: the thesis's figures only
        return None
    logs = as_our_algorithms(load(path), record["algorithms"])
    study = studies.STUDIES.get(record["study"])
    settings = study.settings if study is not None else (studies.DEFAULT_SETTING,)
    frames = []
    for setting in settings:
        if setting.original is None or setting.name not in record["settings"]:
            continue
        chosen = logs[
            logs["task"].isin(record["tasks"])
            & logs["algorithm"].isin(record["algorithms"])
            & (logs["setting"] == setting.original)
        ].copy()
        if setting.algorithms is not None:
            chosen = chosen[chosen["algorithm"].isin(setting.algorithms)]
        chosen["setting"] = setting.name
        frames.append(chosen)
    if not frames:
        return None
    rows = pd.concat(frames, ignore_index=True)
    rows["source"] = "original"
    rows["study"] = record["study"]
    rows["rolling_return_mean"] = np.nan
    rows["wall_time"] = np.nan
    return rows[ITERATION_COLUMNS]
