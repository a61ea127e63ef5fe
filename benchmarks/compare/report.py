"""
The report of a study folder: figures like the thesis's and the tables of the comparison.

- Figures (one PNG per task and panel): mean return across seeds against episodes (the thesis's figures: the
  batch's mean return at every iteration) or against environment steps (studies at equal steps: the rolling mean
  of the last 100 training episodes), with 95 % percentile-bootstrap bands; the original logs dashed where they
  exist.
- ``final_return``: per algorithm, task and setting, the final return (mean of the run's last 100 training
  episodes, within the equal-steps budget if any; for n = 100 that is the last batch's mean return) across seeds
  with its 95 % bootstrap interval, the interval's width and the width's ratio to the reference algorithm's
  (PO²PE): the thesis's "stability across seeds" claim.
- ``steps_to_threshold``: environment steps until the rolling-100 training mean reaches each of the task's
  thresholds, and the ratio of the reference's steps to each peer's (> 1: the reference needs more steps).
- ``aggregate``: IQM across tasks and seeds of the final return normalised per task (0: the mean return of the
  first 100 episodes of all runs on the task, the zero policy's; 1: the best final return of any run on the task)
  with a stratified-bootstrap interval.
- ``wall_time``: wall-clock seconds per million environment steps (noisy on a shared machine).

``--publish`` writes them into ``benchmarks/studies/<study>/`` (a named study only) and regenerates the study's part
of ``benchmarks/RESULTS.md`` (between ``<!-- compare:begin -->`` and ``<!-- compare:end -->``): the report is built in
a staging folder next to it and swapped in once complete, so a report that fails leaves what was published as it was.
Runs whose files do not match their ``info.json`` are left out and named; the text that comes from ``study.json``
or the run folders is escaped in the markdown.
"""

import os
import re
import shutil
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from benchmarks.compare import algorithms, original_logs, results, statistics, studies

BEGIN, END = "<!-- compare:begin -->", "<!-- compare:end -->"
REPOSITORY = Path(__file__).resolve().parents[2]
PUBLISHED = REPOSITORY / "benchmarks" / "studies"
RESULTS_MD = REPOSITORY / "benchmarks" / "RESULTS.md"
REFERENCE = "po2pe"
RESTORE = "python -m benchmarks.compare restore"
CURVE_POINTS = 200
CURVE_RESAMPLES = 2000


@dataclass
class StudyData:
    """A study folder's record and tables."""

    record: dict[str, Any]
    iterations: pd.DataFrame
    episodes: pd.DataFrame
    original: pd.DataFrame | None
    scan: results.Scan

    @property
    def equal_timesteps(self) -> int | None:
        value = self.record.get("equal_timesteps")
        return int(value) if value else None

    @property
    def reference(self) -> str:
        present = list(dict.fromkeys(self.episodes["algorithm"])) if len(self.episodes) else []
        return REFERENCE if REFERENCE in present else (present[0] if present else REFERENCE)

    @property
    def reference_setting(self) -> str | None:
        """The setting the reference's other settings are paired against (``Study.reference_setting``), if run."""
        study = studies.STUDIES.get(str(self.record.get("study")))
        setting = study.reference_setting if study is not None else None
        return setting if setting is not None and setting in self.record.get("settings", ()) else None


def load(out: Path, original_path: Path | None = None) -> StudyData:
    """
    :param out: the study folder
    :param original_path: the authors' logs (default: :func:`benchmarks.compare.original_logs.default_path`)
    :return: the study's data
    :raises ValueError: when the folder is not a study folder, or its ``study.json`` is not one ``run`` wrote
    """
    record = results.read_record(out)
    scan = results.scan_runs(out)
    iterations, episodes = results.load_runs(out, scan.finished)
    return StudyData(record, iterations, episodes, original_logs.for_study(out, original_path), scan)


def _within_budget(episodes: pd.DataFrame, equal_timesteps: int | None) -> pd.DataFrame:
    return episodes if equal_timesteps is None else episodes[episodes["timesteps"] <= equal_timesteps]


def final_returns(data: StudyData, window: int = results.ROLLING_WINDOW) -> pd.DataFrame:
    """:return: one row per run: its final return (mean of its last ``window`` episodes), steps and episodes"""
    rows = []
    for key, run in _within_budget(data.episodes, data.equal_timesteps).groupby(results.KEYS, sort=False):
        run = run.sort_values("episode")
        rows.append((*key, float(run["return"].tail(window).mean()), int(run["timesteps"].max()), len(run)))
    return pd.DataFrame(rows, columns=[*results.KEYS, "final_return", "timesteps", "episodes"])


def final_table(data: StudyData, final: pd.DataFrame) -> pd.DataFrame:
    """:return: per algorithm, task and setting: seeds, mean final return, 95 % interval, width, width ratio"""
    rows = []
    for (algorithm, task, setting), group in final.groupby(["algorithm", "task", "setting"], sort=False):
        values = group["final_return"].to_numpy()
        low, high = statistics.bootstrap_mean_interval(values)
        rows.append((algorithm, task, setting, len(values), values.mean(), float(low), float(high), float(high - low)))
    table = pd.DataFrame(rows, columns=["algorithm", "task", "setting", "seeds", "mean", "low", "high", "width"])
    reference = table[table["algorithm"] == data.reference].set_index(["task", "setting"])["width"]
    ratios = []
    for _, row in table.iterrows():
        width = reference.get((row["task"], row["setting"]))
        if width is None:  # the reference has no run of this setting: its runs of any setting on the task
            same_task = table[(table["algorithm"] == data.reference) & (table["task"] == row["task"])]["width"]
            width = same_task.iloc[0] if len(same_task) else np.nan
        ratios.append(row["width"] / width if width else np.nan)
    table["width_ratio"] = ratios
    return table


def run_steps_to_threshold(data: StudyData) -> pd.DataFrame:
    """:return: per run and threshold, the steps to reach it (NaN: not reached) and the steps the run had"""
    rows = []
    for key, run in _within_budget(data.episodes, data.equal_timesteps).groupby(results.KEYS, sort=False):
        run = run.sort_values("episode")
        rolling = statistics.rolling_mean(run["return"].to_numpy(), results.ROLLING_WINDOW)
        steps = run["timesteps"].to_numpy()
        for threshold in studies.THRESHOLDS.get(key[1], ()):
            rows.append((*key, threshold, statistics.steps_to_threshold(steps, rolling, threshold), int(steps.max())))
    return pd.DataFrame(rows, columns=[*results.KEYS, "threshold", "steps", "budget"])


def threshold_table(data: StudyData, per_run: pd.DataFrame) -> pd.DataFrame:
    """
    :return: per task, setting, threshold and peer: runs that reached the threshold, mean steps of the reference and
        of the peer (censored at the run's steps when not reached), and their ratio; ``bound`` says whether the ratio
        is exact (``=``), a lower (``>``) or an upper (``<``) bound, or unknown (``?``: neither reached it)
    """
    rows = []
    for (task, setting, threshold), group in per_run.groupby(["task", "setting", "threshold"], sort=False):
        summary = {}
        for algorithm, runs in group.groupby("algorithm", sort=False):
            reached = runs["steps"].notna()
            censored = runs["steps"].fillna(runs["budget"])
            summary[algorithm] = (int(reached.sum()), len(runs), float(censored.mean()), bool(reached.all()))
        reference = summary.get(data.reference)
        for algorithm, (hits, total, mean, complete) in summary.items():
            if reference is None or algorithm == data.reference:
                continue
            ref_hits, ref_total, ref_mean, ref_complete = reference
            bound = (
                "="
                if complete and ref_complete
                else ">" if complete and ref_hits < ref_total else "<" if ref_complete else "?"
            )
            rows.append(
                (
                    task,
                    setting,
                    threshold,
                    data.reference,
                    f"{ref_hits}/{ref_total}",
                    ref_mean,
                    algorithm,
                    f"{hits}/{total}",
                    mean,
                    ref_mean / mean,
                    bound,
                )
            )
    columns = ["task", "setting", "threshold", "reference", "reference_reached", "reference_steps"]
    columns += ["peer", "peer_reached", "peer_steps", "ratio", "bound"]
    return pd.DataFrame(rows, columns=columns)


def aggregate_table(data: StudyData, final: pd.DataFrame) -> pd.DataFrame:
    """:return: per algorithm and setting: IQM of the normalised final return across tasks, its interval, tasks, runs"""
    episodes = _within_budget(data.episodes, data.equal_timesteps)
    first = episodes[episodes["episode"] <= results.ROLLING_WINDOW].groupby("task")["return"].mean()
    best = final.groupby("task")["final_return"].max()
    scale = (best - first).replace(0, np.nan)
    normalised = final.assign(score=(final["final_return"] - final["task"].map(first)) / final["task"].map(scale))
    rows = []
    for (algorithm, setting), group in normalised.groupby(["algorithm", "setting"], sort=False):
        strata = {task: runs["score"].dropna().to_numpy() for task, runs in group.groupby("task")}
        point, low, high = statistics.stratified_bootstrap_iqm(strata)
        rows.append((algorithm, setting, point, low, high, len(strata), len(group)))
    return pd.DataFrame(rows, columns=["algorithm", "setting", "iqm", "low", "high", "tasks", "runs"])


#: the iterations of the checkpoint table (those a study has)
CHECKPOINTS = (1, 10, 50, 100, 200, 300, 400, 500, 1000, 2000, 5000)  # fig5.7 runs 1000 (reduced) or 5000 (thesis)
CHECKPOINT_COLUMNS = [
    "task",
    "setting",
    "algorithm",
    "iteration",
    "seeds",
    "mean",
    "low",
    "high",
    "width",
    "paired_with",
    "paired_setting",
    "paired_seeds",
    "paired_difference",
    "paired_low",
    "paired_high",
]


def checkpoint_table(data: StudyData, checkpoints: Sequence[int] = CHECKPOINTS) -> pd.DataFrame:
    """
    The mean batch return at some iterations of a study run by iterations (the figures' studies, not an equal-steps
    one): per task, setting, algorithm and checkpoint, the seeds there, the mean across them with its 95 % bootstrap
    interval and width, and the mean paired difference (over the seeds both have, paired by seed number) with its
    interval: an algorithm other than the reference minus the reference in the same setting; in a study with a
    reference setting (``Study.reference_setting``: fig5.8's β = 1, fig5.9's IS), the reference's other settings
    minus the reference in that setting. ``paired_with`` names the algorithm subtracted, ``paired_setting`` its
    setting when it is another (empty: the row's own).

    :param data: the study's data
    :param checkpoints: the iterations (those no run reached are left out)
    :return: one row per task, setting, algorithm and checkpoint (no row for an equal-steps study)
    """
    iterations = data.iterations
    if data.equal_timesteps is not None or not len(iterations):
        return pd.DataFrame(columns=CHECKPOINT_COLUMNS)
    at = {
        (task, setting, algorithm, k): runs[runs["iteration"] == k].set_index("seed")["batch_return_mean"]
        for (task, setting, algorithm), runs in iterations.groupby(["task", "setting", "algorithm"], sort=False)
        for k in checkpoints
    }
    reference_setting = data.reference_setting
    rows = []
    for (task, setting, algorithm, k), values in at.items():
        if not len(values):
            continue
        low, high = statistics.bootstrap_mean_interval(values.to_numpy())
        row: dict[str, Any] = dict(task=task, setting=setting, algorithm=algorithm, iteration=k, seeds=len(values))
        row.update(mean=float(values.mean()), low=float(low), high=float(high), width=float(high - low))
        paired_setting = None
        if algorithm != data.reference:
            against = at.get((task, setting, data.reference, k))
        elif reference_setting is not None and setting != reference_setting:
            against, paired_setting = at.get((task, reference_setting, algorithm, k)), reference_setting
        else:
            against = None
        if against is not None and len(against):
            shared = values.index.intersection(against.index)
            difference = (values[shared] - against[shared]).to_numpy()
            d_low, d_high = statistics.bootstrap_mean_interval(difference)
            row.update(paired_with=data.reference, paired_setting=paired_setting, paired_seeds=len(shared))
            row.update(paired_difference=float(difference.mean()) if len(shared) else np.nan)
            row.update(paired_low=float(d_low), paired_high=float(d_high))
        rows.append(row)
    table = pd.DataFrame(rows, columns=CHECKPOINT_COLUMNS)
    table["paired_seeds"] = table["paired_seeds"].astype("Int64")  # a count, empty where nothing is paired
    return table


def wall_table(out: Path, scan: results.Scan | None = None) -> pd.DataFrame:
    """:return: per algorithm and task: median wall-clock seconds of training per million steps, runs"""
    rows = []
    for run_id, info in (scan if scan is not None else results.scan_runs(out)).finished.items():
        spec = results.read_spec(out, run_id)
        if info.get("num_timesteps"):
            rows.append((spec["algorithm"], spec["task"], info["train_time"] / info["num_timesteps"] * 1e6))
    frame = pd.DataFrame(rows, columns=["algorithm", "task", "seconds_per_million_steps"])
    grouped = frame.groupby(["algorithm", "task"], sort=False)["seconds_per_million_steps"]
    return (
        grouped.agg(["median", "count"]).reset_index().rename(columns={"median": "seconds_per_million_steps", "count": "runs"})
    )


# ---------------------------------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------------------------------
def _curves(
    data: StudyData, frame: pd.DataFrame, x: str, y: str
) -> list[tuple[str, str, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]]:
    """Per (algorithm, setting): the grid, the mean across seeds and its band, and the number of seeds."""
    out = []
    for (algorithm, setting), group in frame.groupby(["algorithm", "setting"], sort=False):
        runs = [run.dropna(subset=[y]).sort_values(x) for _, run in group.groupby("seed")]
        runs = [run for run in runs if len(run)]
        if not runs:
            continue
        low_x = max(run[x].iloc[0] for run in runs)
        high_x = min(run[x].iloc[-1] for run in runs)
        if data.equal_timesteps is not None and x == "timesteps":
            high_x = min(high_x, data.equal_timesteps)
        grid = np.linspace(low_x, high_x, CURVE_POINTS) if high_x > low_x else np.array([low_x])
        values = np.array([np.interp(grid, run[x].to_numpy(dtype=float), run[y].to_numpy(dtype=float)) for run in runs])
        low, high = statistics.bootstrap_mean_interval(values, n_resamples=CURVE_RESAMPLES)
        out.append((algorithm, setting, grid, values.mean(axis=0), low, high, len(runs)))
    return out


def _panels(data: StudyData) -> dict[str, list[str]]:
    study = studies.STUDIES.get(data.record["study"])
    settings = study.settings if study is not None else (studies.DEFAULT_SETTING,)
    panels: dict[str, list[str]] = {}
    for setting in settings:
        if setting.name in data.record["settings"]:
            panels.setdefault(setting.panel, []).append(setting.name)
    return panels


def _label(algorithm: str, setting: str, many_settings: bool) -> str:
    name = algorithms.ALGORITHMS[algorithm].label if algorithm in algorithms.ALGORITHMS else algorithm
    return f"{name}, {setting}" if many_settings else name


def _views(data: StudyData) -> list[tuple[str, str, pd.DataFrame, str]]:
    """(x, y, table, file-name suffix) of every figure of a task: the thesis's view (batch mean return against
    episodes) and the same against environment steps; for studies at equal steps, the rolling-100 mean against steps."""
    if data.record.get("x_axis") != "timesteps":
        return [
            ("episodes", "batch_return_mean", data.iterations, ""),
            ("timesteps", "batch_return_mean", data.iterations, "steps"),
        ]
    rolling = data.episodes.copy()  # the rolling mean at every episode, not only at the iterations' ends
    rolling["rolling_return_mean"] = np.nan
    for _, index in rolling.groupby(results.KEYS, sort=False).groups.items():
        rolling.loc[index, "rolling_return_mean"] = statistics.rolling_mean(rolling.loc[index, "return"].to_numpy())
    return [("timesteps", "rolling_return_mean", rolling, "")]


def _draw(axes: Any, data: StudyData, mine: pd.DataFrame, theirs: pd.DataFrame | None, x: str, y: str, many: bool) -> None:
    order = list(algorithms.ALGORITHMS)
    curves = sorted(
        _curves(data, mine, x, y),
        key=lambda c: (order.index(c[0]) if c[0] in order else len(order), data.record["settings"].index(c[1])),
    )
    colours: dict[tuple[str, str], Any] = {}
    for index, (algorithm, setting, grid, mean, low, high, seeds) in enumerate(curves):
        colour = f"C{index % 10}" if many else f"C{order.index(algorithm) % 10 if algorithm in order else 9}"
        colours[(algorithm, setting)] = colour
        axes.plot(grid, mean, color=colour, label=f"{_label(algorithm, setting, many)} ({seeds} seeds)")
        axes.fill_between(grid, low, high, color=colour, alpha=0.25, linewidth=0)
    if theirs is None:
        return
    for algorithm, setting, grid, mean, low, high, seeds in _curves(data, theirs, x, y):
        colour = colours.get((algorithm, setting), "k")
        points = np.unique(theirs[(theirs["algorithm"] == algorithm) & (theirs["setting"] == setting)][x])
        label = f"{_label(algorithm, setting, many)}, original logs ({seeds} seeds)"
        axes.plot(grid, mean, color=colour, linestyle="--", linewidth=1, label=label)
        axes.fill_between(grid, low, high, color=colour, alpha=0.1, linewidth=0)
        if x == "episodes":  # the logged iterations (the same episode counts in every run)
            axes.plot(points, np.interp(points, grid, mean), color=colour, linestyle="none", marker="o", markersize=3)


def figures(data: StudyData, into: Path) -> list[Path]:
    """
    :return: the PNGs written (one per task, panel and view)
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = {"episodes": "episodes", "timesteps": "environment steps"}
    paths = []
    for task in data.record["tasks"]:
        for panel, settings in _panels(data).items():
            for x, y, ours, suffix in _views(data):
                mine = ours[(ours["task"] == task) & ours["setting"].isin(settings)]
                if not len(mine):
                    continue
                theirs = None
                if data.original is not None and y == "batch_return_mean":
                    theirs = data.original[(data.original["task"] == task) & data.original["setting"].isin(settings)]
                figure, axes = plt.subplots(figsize=(7, 4.5))
                _draw(axes, data, mine, theirs, x, y, many=len(settings) > 1)
                title = f"{data.record.get('figure') or data.record['study']}: {task}" + (f", {panel}" if panel else "")
                axes.set_title(title)
                axes.set_xlabel(labels[x])
                axes.set_ylabel(
                    "mean of the last 100 training episodes" if y == "rolling_return_mean" else "average return of the batch"
                )
                axes.grid(alpha=0.3)
                axes.legend(fontsize=8)
                note = "mean across seeds, 95 % bootstrap band"
                figure.text(0.99, 0.01, note, fontsize=7, ha="right", va="bottom", alpha=0.7)
                figure.tight_layout()
                parts = (_file_part(data.record["study"]), _file_part(task), re.sub(r"[^A-Za-z0-9.=]+", "", panel), suffix)
                path = into / ("_".join(part for part in parts if part) + ".png")
                figure.savefig(path, dpi=110)
                plt.close(figure)
                paths.append(path)
    return paths


def _file_part(name: str) -> str:
    """A name as part of a file name: no path separator, nothing but letters, digits and ``.=_-``."""
    return re.sub(r"[^A-Za-z0-9.=_-]+", "_", str(name)).strip("._")


# ---------------------------------------------------------------------------------------------------------------
# Tables and summary
# ---------------------------------------------------------------------------------------------------------------
def _text(value: Any) -> str:
    """
    Text of a study folder (``study.json``, run folders) as literal markdown: one line, the characters that make
    markdown (links, emphasis, code, headings, tables, images) backslash-escaped and HTML written as entities.
    """
    text = " ".join(str(value).split())
    text = text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    return re.sub(r"([\\`*_\[\]#|!~])", r"\\\1", text)


def _code(value: Any) -> str:
    """Text of a study folder as an inline code span (one line; delimited by more backticks than it holds)."""
    text = " ".join(str(value).split())
    fence = "`" * (max((len(run) for run in re.findall("`+", text)), default=0) + 1)
    padding = " " if text.startswith("`") or text.endswith("`") else ""
    return f"{fence}{padding}{text}{padding}{fence}"


def _code_block(text: str, language: str = "bash") -> list[str]:
    """Lines of a fenced code block holding ``text`` (its lines), fenced by more backticks than any run inside."""
    longest = max((len(run) for run in re.findall("`+", text)), default=0)
    fence = "`" * max(3, longest + 1)
    return [fence + language, *text.splitlines(), fence]


def _number(value: float) -> str:
    if value is None or not np.isfinite(value):
        return "–"
    magnitude = abs(value)
    return f"{value:,.0f}" if magnitude >= 100 else f"{value:.1f}" if magnitude >= 10 else f"{value:.2f}"


def _interval(mean: float, low: float, high: float) -> str:
    """``mean [low, high]`` in :func:`_number`'s format."""
    return f"{_number(mean)} [{_number(low)}, {_number(high)}]"


def _markdown(frame: pd.DataFrame, columns: dict[str, Any]) -> str:
    header = "| " + " | ".join(columns) + " |\n|" + "---|" * len(columns) + "\n"
    lines = ["| " + " | ".join(str(render(row)) for render in columns.values()) + " |" for _, row in frame.iterrows()]
    return header + "\n".join(lines) + "\n"


def _algo(name: str) -> str:
    """An algorithm's label, escaped (names come from the run folders)."""
    return _text(algorithms.ALGORITHMS[name].label if name in algorithms.ALGORITHMS else name)


def _reference_text(data: StudyData, checkpoints: pd.DataFrame) -> str:
    """What the checkpoint table's differences subtract, for the summary's sentence (from the rows it has)."""
    name, paired = _algo(data.reference), checkpoints["paired_setting"].dropna()
    if not len(paired):
        return name
    return f"{name} (and, for {name}'s other settings, to {name} in setting {_text(paired.iloc[0])})"


def _paired_with(row: pd.Series) -> str:
    if pd.isna(row["paired_with"]):
        return ""
    return _algo(row["paired_with"]) + ("" if pd.isna(row["paired_setting"]) else f", {_text(row['paired_setting'])}")


def _steps(value: float) -> str:
    return "–" if not np.isfinite(value) else f"{value / 1000:,.0f}k"


def _commands(record: dict[str, Any]) -> str:
    """The run commands (oldest first), one a line, with ``--out`` shown as ``runs/<study>`` (any folder does)."""
    lines = [
        re.sub(r"--out \S+", f"--out runs/{record['study']}", " ".join(command.split()))
        for command in results.record_commands(record)
    ]
    return "\n".join(dict.fromkeys(lines))


def _listed(run_ids: Sequence[str], at_most: int = 6) -> str:
    return ", ".join(_code(run_id) for run_id in run_ids[:at_most]) + (", ..." if len(run_ids) > at_most else "")


def summary(
    data: StudyData,
    out: Path,
    tables: dict[str, pd.DataFrame],
    pngs: Sequence[Path],
    link_prefix: str,
    machine: str,
    into: Path | None = None,
) -> str:
    """:return: the study's markdown section (its report command ``--into into`` when given, else ``--publish``)"""
    record = data.record
    stored = data.scan.finished
    missing = [run_id for run_id in record["runs"] if run_id not in stored]
    failures = results.read_failures(out)
    figure = f" ({_text(record['figure'])})" if record.get("figure") else ""
    lines = [f"### {_code(record['study'])}: {_text(record['title'])}{figure}", ""]
    lines += [
        f"Budget {_code(record['budget'])}"
        + (f", {record['equal_timesteps']:,} environment steps a run" if record.get("equal_timesteps") else "")
        + f"; seeds {', '.join(map(str, record['seeds']))}; machine: {_text(machine)}. Commands:",
        "",
        *_code_block(
            _commands(record)
            + f"\npython -m benchmarks.compare report runs/{record['study']} "
            + ("--publish" if into is None else f"--into {into}")
        ),
        "",
    ]
    runs_line = f"{len(stored)} runs finished"
    if data.scan.counts_only:
        runs_line += (
            f" ({len(data.scan.counts_only)} of them checked by their row counts only: written before info.json held "
            "hashes; the next `run` or `report` records them)"
        )
    if missing:
        runs_line += f"; **{len(missing)} not finished** ({_listed(missing)})"
    if failures:
        runs_line += f"; {len(failures)} failed attempts logged in failures.jsonl"
    lines.append(runs_line + ".")
    if data.scan.damaged:
        damaged = list(data.scan.damaged)
        lines.append(
            f"**{len(damaged)} damaged runs** (their files do not match their info.json; left out of the tables, redone by "
            f"the next `run`): "
            + "; ".join(f"{_code(run_id)}: {_code(data.scan.damaged[run_id])}" for run_id in damaged[:6])
            + ("; ..." if len(damaged) > 6 else "")
            + "."
        )
    fingerprints = record.get("fingerprints", {})
    stale = [
        run_id for run_id, info in stored.items() if run_id in fingerprints and info.get("fingerprint") != fingerprints[run_id]
    ]
    if stale:
        lines.append(
            f"**{len(stale)} runs were made with other settings** than the study's at its last `run` (zoo file or budget "
            f"changed since; they are included): {_listed(stale)}."
        )
    extra = [run_id for run_id in stored if run_id not in record["runs"]]
    if extra:
        lines.append(
            f"{len(extra)} runs of the folder are outside the grid of the last `run` (an earlier command's; included): "
            f"{_listed(extra)}."
        )
    for cell in record.get("unavailable", []):
        lines.append(
            f"Not run (unavailable when the study ran): {_text(cell['algorithm'])} on {_text(cell['task'])}"
            + (f" ({_text(cell['setting'])})" if cell.get("setting") else "")
            + f": {_text(cell['reason'])}."
        )
    if data.original is not None and len(data.original):
        counts = data.original.groupby("algorithm")["seed"].nunique()
        lines.append(
            "Original logs (the authors' stored runs, dashed): "
            + ", ".join(f"{_algo(a)} {n} seeds" for a, n in counts.items())
            + f", iterations {int(data.original['iteration'].min())}–{int(data.original['iteration'].max())}."
        )
    lines.append("")
    lines += [f"![{png.stem}]({link_prefix}{png.name})" for png in pngs]
    lines.append("")
    final = tables["final_return"]
    lines += [
        f"Final return (mean of the last 100 training episodes of each run), mean across seeds [95 % bootstrap "
        f"interval], the interval's width and its ratio to {_algo(data.reference)}'s:",
        "",
        _markdown(
            final,
            {
                "algorithm": lambda r: _algo(r["algorithm"]),
                "task": lambda r: _text(r["task"]),
                "setting": lambda r: _text(r["setting"]),
                "seeds": lambda r: r["seeds"],
                "final return [95 % c.i.]": lambda r: _interval(r["mean"], r["low"], r["high"]),
                "width": lambda r: _number(r["width"]),
                "width / reference": lambda r: _number(r["width_ratio"]),
            },
        ),
    ]
    thresholds = tables["steps_to_threshold"]
    if len(thresholds):
        lines += [
            f"Environment steps until the rolling mean of 100 training episodes reaches the threshold (mean over seeds; "
            f"a run that never reaches it counts with its total steps, and the ratio is then a bound); ratio = "
            f"{_algo(data.reference)}'s steps / the peer's (> 1: {_algo(data.reference)} needs more):",
            "",
            _markdown(
                thresholds,
                {
                    "task": lambda r: _text(r["task"]),
                    "setting": lambda r: _text(r["setting"]),
                    "threshold": lambda r: _number(r["threshold"]),
                    f"{_algo(data.reference)} reached": lambda r: r["reference_reached"],
                    f"{_algo(data.reference)} steps": lambda r: _steps(r["reference_steps"]),
                    "peer": lambda r: _algo(r["peer"]),
                    "peer reached": lambda r: r["peer_reached"],
                    "peer steps": lambda r: _steps(r["peer_steps"]),
                    "ratio": lambda r: (
                        "–" if r["bound"] == "?" else ("" if r["bound"] == "=" else r["bound"] + " ") + _number(r["ratio"])
                    ),
                },
            ),
        ]
    aggregate = tables["aggregate"]
    lines += [
        "Aggregate: IQM across tasks and seeds of the final return normalised per task (0: the first 100 episodes' "
        "mean return, 1: the best run's final return), 95 % stratified-bootstrap interval:",
        "",
        _markdown(
            aggregate,
            {
                "algorithm": lambda r: _algo(r["algorithm"]),
                "setting": lambda r: _text(r["setting"]),
                "tasks": lambda r: r["tasks"],
                "runs": lambda r: r["runs"],
                "IQM [95 % c.i.]": lambda r: f"{r['iqm']:.2f} [{r['low']:.2f}, {r['high']:.2f}]",
            },
        ),
    ]
    checkpoints = tables.get("checkpoints")
    if checkpoints is not None and len(checkpoints):
        lines += [
            "Mean batch return at some iterations, mean across seeds [95 % bootstrap interval], and the paired difference "
            f"to {_reference_text(data, checkpoints)} over the seeds both have (checkpoints.csv):",
            "",
            _markdown(
                checkpoints,
                {
                    "algorithm": lambda r: _algo(r["algorithm"]),
                    "task": lambda r: _text(r["task"]),
                    "setting": lambda r: _text(r["setting"]),
                    "iteration": lambda r: r["iteration"],
                    "seeds": lambda r: r["seeds"],
                    "mean [95 % c.i.]": lambda r: _interval(r["mean"], r["low"], r["high"]),
                    "width": lambda r: _number(r["width"]),
                    "paired with": _paired_with,
                    "difference, paired [95 % c.i.]": lambda r: (
                        ""
                        if pd.isna(r["paired_difference"])
                        else _interval(r["paired_difference"], r["paired_low"], r["paired_high"])
                    ),
                },
            ),
        ]
    wall = tables["wall_time"]
    lines += [
        "Wall-clock seconds of training per million environment steps (median over runs; one CPU a run, shared machine):",
        "",
        _markdown(
            wall,
            {
                "algorithm": lambda r: _algo(r["algorithm"]),
                "task": lambda r: _text(r["task"]),
                "runs": lambda r: r["runs"],
                "s per 1M steps": lambda r: _number(r["seconds_per_million_steps"]),
            },
        ),
    ]
    return "\n".join(lines)


def update_results_md(path: Path = RESULTS_MD, folder: Path = PUBLISHED) -> None:
    """
    Regenerate the comparisons' section of ``RESULTS.md`` (between :data:`BEGIN` and :data:`END`, appended at the end
    the first time) from every published study's ``summary.md``; the rest of the file is left as it is.
    """
    sections = []
    for summary_file in sorted(folder.glob("*/summary.md")):
        if summary_file.parent.name.startswith("."):  # a staging folder (of a publish under way, or one that crashed)
            continue
        text = summary_file.read_text()
        sections.append(re.sub(r"\]\((?!https?:|/)([^)]+\.png)\)", rf"](studies/{summary_file.parent.name}/\1)", text))
    body = "\n".join(
        [
            BEGIN,
            "## Comparisons (`python -m benchmarks.compare`)",
            "",
            "Generated by `python -m benchmarks.compare report <study folder> --publish` (do not edit by hand); "
            "figures and tables in `benchmarks/studies/<study>/`. See `docs/compare.md`.",
            "",
            *sections,
            END,
        ]
    )
    text = path.read_text() if path.is_file() else "# Benchmark results\n"
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        text = head + body + rest.split(END, 1)[1]
    else:
        text = text.rstrip("\n") + "\n\n" + body + "\n"
    results.write_atomically(path, text)


def _check_into(out: Path, into: Path) -> None:
    """
    :raises ValueError: when ``into`` lies in the study folder's runs, or holds the study folder
    """
    study, target = out.resolve(), into.resolve()
    if target.is_relative_to(study / results.RUNS):
        raise ValueError(f"--into: {into} is inside the runs of {out}; give a folder outside {out / results.RUNS}")
    if target != study and study.is_relative_to(target):
        raise ValueError(f"--into: {into} holds the study folder {out}; give a folder of its own")


def report(
    out: Path,
    *,
    original_path: Path | None = None,
    into: Path | None = None,
    machine: str | None = None,
    archive: bool = False,
    published: bool = False,
) -> Path:
    """
    Write a study's figures and tables.

    :param out: the study folder
    :param original_path: the authors' logs
    :param into: where to write (default: ``out/report``)
    :param machine: the machine's description for the summary (default: the CPU count recorded by ``run``)
    :param archive: also copy ``study.json`` and the finished runs the report is made of into ``into``
        (:func:`benchmarks.compare.results.copy_runs`): the folder written is then itself a study folder, which
        ``report`` can read again and ``restore`` can copy back into a study folder to resume or extend it; a run of
        ``into`` whose files differ from the study's run of that name is replaced, the old one set aside in
        ``into/superseded/``
    :param published: ``into`` is the study's published folder (its summary then shows ``report --publish``; an
        archive elsewhere shows ``report --into`` that folder)
    :return: the folder written
    """
    data = load(out, original_path)
    if not len(data.episodes):
        raise ValueError(f"out: {out} has no finished run yet")
    into = Path(into) if into is not None else Path(out) / "report"
    _check_into(Path(out), into)
    if archive:
        results.check_destination(out, into)  # before anything is written
    into.mkdir(parents=True, exist_ok=True)
    final = final_returns(data)
    tables = {
        "final_return": final_table(data, final),
        "steps_to_threshold": threshold_table(data, run_steps_to_threshold(data)),
        "aggregate": aggregate_table(data, final),
        "wall_time": wall_table(out, data.scan),
        "checkpoints": checkpoint_table(data),
    }
    for name, table in tables.items():
        table.to_csv(into / f"{name}.csv", index=False)
    final.to_csv(into / "final_return_per_run.csv", index=False)
    pngs = figures(data, into)
    machine = machine or data.record.get("machine") or f"{os.cpu_count()} CPU cores"
    shown = into if archive and not published else None
    (into / "summary.md").write_text(summary(data, out, tables, pngs, "", machine, into=shown) + "\n")
    if archive and Path(into).resolve() != Path(out).resolve():
        # the archive holds what the report is made of: a run of the same name with other files is replaced
        results.copy_runs(out, into, data.scan.finished, replace_differing=True)
    return into


def published_folder(record: dict[str, Any], out: Path) -> Path:
    """
    Where ``--publish`` puts a study: ``benchmarks/studies/<study>/``, for a named study only.

    :param record: the study folder's checked ``study.json`` (:func:`benchmarks.compare.results.read_record`)
    :param out: the study folder
    :raises ValueError: for any other name (a ``grid``, or a record that names another folder)
    """
    name = record["study"]
    if name not in studies.STUDIES:
        raise ValueError(
            f"{Path(out) / 'study.json'}: the study {name!r} cannot be published: the field study must be one of "
            f"{sorted(studies.STUDIES)} (a grid has no published folder; use 'report' without --publish)"
        )
    folder = PUBLISHED / name
    if folder.resolve().parent != PUBLISHED.resolve():  # pragma: no cover - the names of STUDIES are plain
        raise ValueError(f"{folder} is not a folder of {PUBLISHED}")
    return folder


def _nested_reports(folder: Path) -> list[Path]:
    """The folders of a published study's folder that are not its own (its ``runs/``, staging folders): other
    reports published inside it with ``--into`` (``benchmarks/studies/peers/six-tasks-2026-12-17``)."""
    if not folder.is_dir():
        return []
    return sorted(c for c in folder.iterdir() if c.is_dir() and c.name != results.RUNS and not c.name.startswith("."))


def _swap_in(staging: Path, destination: Path) -> None:
    """Put the complete folder ``staging`` in the place of ``destination``; the old one is removed only after."""
    previous = None
    if destination.exists():
        previous = Path(tempfile.mkdtemp(prefix=f".{destination.name}.previous.", dir=destination.parent))
        os.replace(destination, previous)
    os.replace(staging, destination)
    if previous is not None:
        shutil.rmtree(previous)


def dropped_runs(out: Path, destination: Path) -> list[str]:
    """
    The runs of a published report (its ``final_return_per_run.csv``) that a report of ``out`` would not hold.

    :param out: the study folder
    :param destination: the published folder
    :return: ``algorithm/task/setting/seed`` of each such run, sorted
    """
    published = destination / "final_return_per_run.csv"
    if not published.is_file():
        return []
    keys = ["algorithm", "task", "setting", "seed"]
    before = pd.read_csv(published, usecols=keys)
    now = set()
    for run_id in results.scan_runs(out).finished:
        spec = results.read_spec(out, run_id)
        now.add(tuple(str(spec[key]) for key in keys))
    return sorted("/".join(row) for row in before.astype(str).itertuples(index=False) if tuple(row) not in now)


def publish_study(out: Path, *, original_path: Path | None = None, machine: str | None = None, replace: bool = False) -> Path:
    """
    Write a named study's report into ``benchmarks/studies/<study>/`` and regenerate the comparisons' section of
    ``benchmarks/RESULTS.md``. The report is built in a staging folder of ``benchmarks/studies`` and swapped in once
    complete: a report that fails leaves the published files and ``RESULTS.md`` as they were. A report that would
    drop runs the published one holds (another folder with fewer tasks, algorithms or seeds), or replace a published
    study at another budget, is refused unless ``replace``. Reports published inside its folder (``--into``) are kept.

    :param out: the study folder
    :param original_path: the authors' logs
    :param machine: the machine's description for the summary
    :param replace: publish even when runs of the published report would be dropped
    :return: the published folder
    :raises ValueError: when runs would be dropped and not ``replace``, before anything is written
    """
    record = results.read_record(out)
    destination = published_folder(record, out)
    if not replace and (destination / "study.json").is_file():
        try:
            results.check_destination(out, destination)
        except ValueError as error:
            raise ValueError(f"--publish: {error} (pass --replace to replace it)") from None
    dropped = dropped_runs(out, destination)
    if dropped and not replace:
        listed = ", ".join(dropped[:8]) + (f" and {len(dropped) - 8} more" if len(dropped) > 8 else "")
        raise ValueError(
            f"--publish: {destination} holds {len(dropped)} runs that {out} does not ({listed}); publishing would drop "
            f"them. Copy them into this study folder first ({RESTORE} {destination} --out {out}), publish "
            "elsewhere (--into), or pass --replace"
        )
    PUBLISHED.mkdir(parents=True, exist_ok=True)
    with results.study_lock(PUBLISHED, f"report {out} --publish"):
        staging = Path(tempfile.mkdtemp(prefix=f".{destination.name}.", suffix=".partial", dir=PUBLISHED))
        try:
            report(out, original_path=original_path, into=staging, machine=machine, archive=True, published=True)
            for nested in _nested_reports(destination):  # other reports published inside this one's folder: kept
                shutil.copytree(nested, staging / nested.name)
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)  # only this report's own partial files
            raise
        _swap_in(staging, destination)
        update_results_md()
    return destination


def record_legacy_hashes(out: Path, stream: Any = None) -> None:
    """
    Record the hashes of the study folder's runs written before ``info.json`` held them, once their row counts match,
    if no ``run`` is writing into the folder (else they stay checked by their counts until the next time).
    """
    stream = stream if stream is not None else sys.stderr
    scan = results.scan_runs(out)
    if not scan.counts_only:
        return
    try:
        with results.study_lock(out, "report"):
            upgraded = results.upgrade_legacy_runs(out, results.scan_runs(out))
    except (ValueError, OSError) as error:  # a run holds the lock, or the folder cannot be written (read-only)
        print(f"{len(scan.counts_only)} runs checked by their row counts only; hashes not recorded: {error}", file=stream)
        return
    print(
        f"recorded the hashes of {len(upgraded)} runs in their info.json (written before info.json held them; their "
        "row counts match info.json)",
        file=stream,
    )


def report_command(
    out: Path,
    *,
    original_logs: Path | None,
    into: Path | None,
    publish: bool,
    machine: str | None = None,
    replace: bool = False,
) -> int:
    """``python -m benchmarks.compare report``."""
    if publish and into is not None:
        raise ValueError("--into and --publish: give one of them")
    if replace and not publish:
        raise ValueError("--replace: only with --publish")
    results.read_record(out)  # a study folder, before anything is written
    record_legacy_hashes(out)
    if publish:
        folder = publish_study(out, original_path=original_logs, machine=machine, replace=replace)
        print(f"published {folder} and regenerated the comparisons' section of {RESULTS_MD}", file=sys.stderr)
    else:
        if into is None:
            folder = report(out, original_path=original_logs, into=into, machine=machine)
        else:  # a folder of the user's, which gets the runs too: one writer at a time, as a study folder
            with results.study_lock(into, f"report {out} --into {into}"):
                folder = report(out, original_path=original_logs, into=into, machine=machine, archive=True)
        print(f"report written to {folder}", file=sys.stderr)
    for run_id, problem in results.scan_runs(out).damaged.items():
        print(f"warning: {run_id} is damaged, left out of the report: {problem}", file=sys.stderr)
    return 0
