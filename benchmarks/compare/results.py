"""
A study's results on disk, and its tidy tables.

Layout of a study folder (``--out DIR``)::

    DIR/study.json                   the study, budget, command, and the cells that could not run yet
    DIR/runs/<run_id>/spec.json      the run (RunSpec), its zoo file conf.yml, the zoo's log train.log,
                     episodes.csv.gz one row per episode, iterations.csv one row per iteration, info.json
    DIR/failures.jsonl               every failed attempt (run, attempt, error)
    DIR/damaged/<run_id>.<time>/     a run folder that did not match its info.json, set aside when it was redone
    DIR/superseded/<run_id>.<time>/  a report archive's run replaced by the study's run of that name with other files
    DIR/iterations.csv               tidy: one row per run × iteration (and the original logs' rows)
    DIR/episodes.csv.gz              tidy: one row per run × episode
    DIR/.lock                        held by the ``run`` writing into the folder (:func:`study_lock`)

A run's folder appears at once (written in a staging folder of its own, then renamed) when the run has finished.
Its ``info.json`` records the SHA-256 and the row count of every file the results are read from
(:data:`CHECKED_FILES`); a run counts as finished only when its files match (:func:`check_run`). Run folders
written before ``info.json`` held hashes count as finished when their row counts match ``info.json``'s
``episodes`` and ``iterations`` and their files are readable, and get their hashes recorded by
:func:`upgrade_legacy_runs`. Nothing here deletes a run's data: a folder that is replaced is moved to ``damaged/``
or ``superseded/``.
"""

import contextlib
import fcntl
import hashlib
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import pandas as pd

from benchmarks.compare.studies import STUDIES, RunSpec
from benchmarks.compare.training import RunResult

RUNS = "runs"
DAMAGED = "damaged"
#: where a report's archive sets aside a run replaced by a different run of the same name (never deleted)
SUPERSEDED = "superseded"
LOCK = ".lock"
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
#: the files of a run folder whose content ``info.json`` records: file -> (info.json's row count, the columns) for
#: the tables, (None, None) for the others
CHECKED_FILES: dict[str, tuple[str | None, list[str] | None]] = {
    "spec.json": (None, None),
    "conf.yml": (None, None),
    "episodes.csv.gz": ("episodes", EPISODE_COLUMNS),
    "iterations.csv": ("iterations", ITERATION_COLUMNS),
}


def run_folder(out: Path, run_id: str) -> Path:
    return Path(out) / RUNS / run_id


#: the fields of ``study.json`` and what they hold (the optional ones may be absent)
_RECORD_FIELDS: dict[str, tuple[str, bool]] = {
    "study": ("str", True),
    "title": ("str", True),
    "figure": ("str?", False),
    "budget": ("str", True),
    "x_axis": ("axis", False),
    "command": ("str", True),
    "commands": ("strs", False),
    "algorithms": ("strs", True),
    "tasks": ("strs", True),
    "settings": ("strs", True),
    "seeds": ("ints", True),
    "equal_timesteps": ("int?", False),
    "machine": ("str", False),
    "runs": ("strs", True),
    "fingerprints": ("dict", False),
    "unavailable": ("cells", False),
}


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_cell(value: Any) -> bool:
    return isinstance(value, dict) and all(isinstance(value.get(key), str) for key in ("algorithm", "task", "reason"))


#: what each kind of :data:`_RECORD_FIELDS` accepts
_KINDS: dict[str, Any] = {
    "str": lambda v: isinstance(v, str),
    "str?": lambda v: v is None or isinstance(v, str),
    "int?": lambda v: v is None or _is_int(v),
    "axis": lambda v: v in ("episodes", "timesteps"),
    "strs": lambda v: isinstance(v, list) and all(isinstance(item, str) for item in v),
    "ints": lambda v: isinstance(v, list) and all(_is_int(item) for item in v),
    "dict": lambda v: isinstance(v, dict) and all(isinstance(item, str) for item in v.values()),
    "cells": lambda v: isinstance(v, list) and all(_is_cell(item) for item in v),
}


def read_record(out: Path) -> dict[str, Any]:
    """
    A study folder's ``study.json``, checked: every field of the expected type and the study one that ``run``
    writes (a named study or ``grid``), so that nothing in it can name another folder or break a report.

    :param out: the study folder
    :return: the record
    :raises ValueError: naming the file and the field
    """
    path = Path(out) / "study.json"
    if not path.is_file():
        raise ValueError(f"out: {out} is not a study folder (no study.json); make one with 'run'")
    try:
        record = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as error:
        raise ValueError(f"{path}: not valid JSON ({error})") from error
    if not isinstance(record, dict):
        raise ValueError(f"{path}: a {type(record).__name__}, not a JSON object")
    for name, (kind, required) in _RECORD_FIELDS.items():
        if name not in record:
            if required:
                raise ValueError(f"{path}: the field {name!r} is missing")
            continue
        if not _KINDS[kind](record[name]):
            raise ValueError(f"{path}: the field {name!r} does not hold a {kind} value, got {record[name]!r:.200}")
    names = [*sorted(STUDIES), "grid"]
    if record["study"] not in names:
        raise ValueError(f"{path}: the field study must be one of {names}, got {record['study']!r}")
    return record


def finished_runs(out: Path) -> dict[str, dict[str, Any]]:
    """
    :param out: the study folder
    :return: run id -> the run's ``info.json`` (with ``fingerprint``), for every finished run (:func:`scan_runs`)
    """
    return scan_runs(out).finished


def read_spec(out: Path, run_id: str) -> dict[str, Any]:
    """
    :param out: the study folder
    :param run_id: a run of it (a finished one: its ``spec.json`` was checked by :func:`scan_runs`)
    :return: the run's ``spec.json`` (the :class:`~benchmarks.compare.studies.RunSpec` as a dict)
    """
    return json.loads((run_folder(out, run_id) / "spec.json").read_text())


# ---------------------------------------------------------------------------------------------------------------
# Checking a run folder against its info.json
# ---------------------------------------------------------------------------------------------------------------
@dataclass
class RunCheck:
    """
    What :func:`check_run` found in a run folder.

    :param info: its ``info.json`` (None when unreadable)
    :param problems: what does not match, each naming its file (empty: the run is finished)
    :param counts_only: ``info.json`` records no hashes (written before they existed): checked by the row counts
    :param files: the hashes and row counts of the files, as :func:`file_records` gives them (when computed)
    """

    info: dict[str, Any] | None
    problems: list[str] = field(default_factory=list)
    counts_only: bool = False
    files: dict[str, dict[str, Any]] | None = None

    @property
    def finished(self) -> bool:
        return not self.problems


@dataclass
class Scan:
    """
    Every run folder of a study folder, checked.

    :param finished: run id -> ``info.json``, runs whose files match it
    :param damaged: run id -> what does not match (naming the files), runs that are not finished
    :param counts_only: the finished runs checked by their row counts only (no hashes in their ``info.json``)
    :param checks: run id -> its :class:`RunCheck`
    """

    finished: dict[str, dict[str, Any]] = field(default_factory=dict)
    damaged: dict[str, str] = field(default_factory=dict)
    counts_only: list[str] = field(default_factory=list)
    checks: dict[str, RunCheck] = field(default_factory=dict)


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as file_handler:
        for chunk in iter(lambda: file_handler.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def _read_table(path: Path, columns: list[str]) -> pd.DataFrame:
    """A run's table, checked for its columns; any read error is a ``ValueError`` naming the file."""
    try:
        frame = pd.read_csv(path)
    except Exception as error:  # EOFError, zlib / gzip errors, parser errors, an empty file...
        raise ValueError(f"unreadable ({type(error).__name__}: {error})") from error
    missing = [column for column in columns if column not in frame.columns]
    if missing:
        raise ValueError(f"columns {missing} missing")
    return frame


def file_records(folder: Path) -> dict[str, dict[str, Any]]:
    """
    :param folder: a run folder
    :return: file -> ``{"sha256": ..., "bytes": ..., "rows": ...}`` (rows for the tables only) for every file of
        :data:`CHECKED_FILES`
    :raises ValueError: naming the file that is missing or unreadable
    """
    records = {}
    for name, (_, columns) in CHECKED_FILES.items():
        path = folder / name
        if not path.is_file():
            raise ValueError(f"{name}: missing")
        record: dict[str, Any] = {"sha256": _sha256(path), "bytes": path.stat().st_size}
        if columns is not None:
            try:
                record["rows"] = len(_read_table(path, columns))
            except ValueError as error:
                raise ValueError(f"{name}: {error}") from error
        records[name] = record
    return records


def _difference(path: Path, expected: dict[str, Any], columns: list[str] | None) -> str:
    """What differs in a file whose hash is not the recorded one."""
    size = f"{path.stat().st_size} bytes, recorded {expected.get('bytes', '?')}"
    if columns is not None and "rows" in expected:
        try:
            rows = len(_read_table(path, columns))
        except ValueError as error:
            return f"{error}; info.json records {expected['rows']} rows ({size})"
        if rows != expected["rows"]:
            return f"{rows} rows, info.json records {expected['rows']} ({size})"
    return f"its content differs from what info.json records (SHA-256; {size})"


def check_run(folder: Path) -> RunCheck:
    """
    Check a run folder against its ``info.json``: the SHA-256 of every file of :data:`CHECKED_FILES` when
    ``info.json`` records them; else (a folder written before hashes existed) that every file is there and
    readable, the tables have their columns and as many rows as ``info.json``'s ``episodes`` and ``iterations``.

    :param folder: the run folder
    :return: what was found; every problem names its file as ``runs/<run_id>/<file>``
    """
    where = f"{RUNS}/{folder.name}/"
    path = folder / "info.json"
    if not path.is_file():
        return RunCheck(None, [f"{where}info.json: missing (the run did not finish)"])
    try:
        info = json.loads(path.read_text())
        if not isinstance(info, dict):
            raise ValueError(f"a {type(info).__name__}, not an object")
    except (ValueError, UnicodeDecodeError) as error:
        return RunCheck(None, [f"{where}info.json: not valid JSON ({error})"])
    recorded = info.get("files")
    if isinstance(recorded, dict):
        problems = []
        for name in CHECKED_FILES:
            expected = recorded.get(name)
            file_path = folder / name
            if not isinstance(expected, dict) or "sha256" not in expected:
                problems.append(f"{where}info.json: no hash of {name}")
            elif not file_path.is_file():
                problems.append(f"{where}{name}: missing")
            elif _sha256(file_path) != expected["sha256"]:
                problems.append(f"{where}{name}: {_difference(file_path, expected, CHECKED_FILES[name][1])}")
        return RunCheck(info, problems, files=recorded)
    try:
        files = file_records(folder)
    except ValueError as error:
        return RunCheck(info, [f"{where}{error}"], counts_only=True)
    problems = []
    for name, (count, _) in CHECKED_FILES.items():
        if count is None:
            continue
        if count in info and files[name]["rows"] != info[count]:
            problems.append(f"{where}{name}: {files[name]['rows']} rows, info.json records {info[count]} {count}")
    try:
        json.loads((folder / "spec.json").read_text())
    except (ValueError, UnicodeDecodeError) as error:
        problems.append(f"{where}spec.json: not valid JSON ({error})")
    return RunCheck(info, problems, counts_only=True, files=files)


def scan_runs(out: Path) -> Scan:
    """
    Check every run folder of a study folder (:func:`check_run`); staging folders (names starting with a dot) are
    not runs.

    :param out: the study folder
    :return: the finished runs, the damaged ones (with what is wrong) and those checked by their row counts only
    """
    scan = Scan()
    folder = Path(out) / RUNS
    if not folder.is_dir():
        return scan
    for child in sorted(folder.iterdir()):
        if not child.is_dir() or child.name.startswith("."):
            continue
        check = check_run(child)
        scan.checks[child.name] = check
        if check.finished:
            assert check.info is not None
            scan.finished[child.name] = check.info
            if check.counts_only:
                scan.counts_only.append(child.name)
        else:
            scan.damaged[child.name] = "; ".join(check.problems)
    return scan


def upgrade_legacy_runs(out: Path, scan: Scan | None = None) -> list[str]:
    """
    Record the hashes and row counts of the finished runs that were checked by their row counts only (run folders
    written before ``info.json`` held hashes) into their ``info.json``, keeping every field it had. Call it only
    while holding the study's lock (:func:`study_lock`). A run whose counts do not match is not touched.

    :param out: the study folder
    :param scan: its :func:`scan_runs` (default: scanned now)
    :return: the runs upgraded
    """
    scan = scan if scan is not None else scan_runs(out)
    upgraded = []
    for run_id in scan.counts_only:
        check = scan.checks[run_id]
        assert check.info is not None and check.files is not None and check.finished
        info = {
            **check.info,
            "files": check.files,
            "files_recorded": f"upgraded {time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())}, after the row counts "
            "matched info.json",
        }
        write_atomically(run_folder(out, run_id) / "info.json", json.dumps(info, indent=1))
        scan.finished[run_id] = info
        check.info, check.counts_only = info, False
        upgraded.append(run_id)
    scan.counts_only = [run_id for run_id in scan.counts_only if run_id not in upgraded]
    return upgraded


def write_atomically(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder renamed into place."""
    path = Path(path)
    descriptor, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(descriptor, "w") as file_handler:
            file_handler.write(text)
            file_handler.flush()
            os.fsync(file_handler.fileno())
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)
        raise


# ---------------------------------------------------------------------------------------------------------------
# One writer per study folder
# ---------------------------------------------------------------------------------------------------------------
_HELD: dict[str, tuple[TextIO, int]] = {}


@contextlib.contextmanager
def study_lock(out: Path | str, command: str = "") -> Iterator[None]:
    """
    Hold the lock of a study folder (``DIR/.lock``, an advisory ``flock``) while writing into it: a second writer
    (another ``run`` on this machine, or on a machine sharing the folder through a file system that supports
    ``flock``) is refused at once. The lock is released when the holder ends, however it ends. Re-entrant within a
    process.

    :param out: the study folder (created if needed)
    :param command: what holds it (shown to the writer that is refused)
    :raises ValueError: when another process holds it, naming that process
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    key = str(out.resolve())
    if key in _HELD:
        handle, count = _HELD[key]
        _HELD[key] = (handle, count + 1)
        try:
            yield
        finally:
            handle, count = _HELD[key]
            _HELD[key] = (handle, count - 1)
        return
    handle = open(out / LOCK, "a+")
    try:
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.seek(0)
        holder = handle.read().strip() or "another process"
        handle.close()
        raise ValueError(
            f"--out: {out} is in use by {holder}; wait until it ends or use another folder (one run at a time "
            "writes into a study folder)"
        ) from None
    handle.seek(0)
    handle.truncate()
    handle.write(f"pid {os.getpid()} on {platform.node()} since {time.strftime('%Y-%m-%d %H:%M:%S')}: {command}\n")
    handle.flush()
    _HELD[key] = (handle, 1)
    try:
        yield
    finally:
        _, count = _HELD[key]
        if count == 1:
            del _HELD[key]
            handle.seek(0)
            handle.truncate()
            fcntl.flock(handle.fileno(), fcntl.LOCK_UN)
            handle.close()
        else:
            _HELD[key] = (handle, count - 1)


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
    Store a finished run: written in a staging folder of its own, with the hashes and row counts of its files in
    ``info.json``, then renamed into place (a run folder is always complete). A folder already there (a damaged
    run being redone) is moved to ``DIR/damaged/<run_id>.<time>/``, never deleted.

    :param out: the study folder
    :param spec: the run
    :param result: what it produced
    :param attempts: how many attempts it took
    :return: the run's folder
    """
    final = run_folder(out, spec.run_id)
    final.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{spec.run_id}.", suffix=".partial", dir=final.parent))
    try:
        (staging / "spec.json").write_text(json.dumps(spec.to_dict(), indent=1, default=str))
        (staging / "conf.yml").write_text(result.conf)
        (staging / "train.log").write_text(result.log)
        episode_rows(spec, result.episodes).to_csv(staging / "episodes.csv.gz", index=False)
        iteration_rows(spec, result.episodes, result.iterations).to_csv(staging / "iterations.csv", index=False)
        info = {
            **result.info,
            "attempts": attempts,
            "fingerprint": spec.fingerprint(),
            "run_id": spec.run_id,
            "files": file_records(staging),
            "files_recorded": "when the run was written",
        }
        write_atomically(staging / "info.json", json.dumps(info, indent=1))  # last: marks the run finished
        if final.exists():
            _set_aside(out, spec.run_id)
        os.replace(staging, final)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)  # this writer's own partial files, nobody else's
        raise
    return final


#: what a copy of a run holds: the files ``info.json`` records, and ``info.json`` (not ``train.log``, which can be
#: large and is not needed for a report)
COPIED_FILES = (*CHECKED_FILES, "info.json")


def record_commands(record: dict[str, Any]) -> list[str]:
    """:return: the ``run`` commands that wrote a study folder's runs, oldest first (``commands``, else ``command``)"""
    commands = list(record.get("commands") or [])
    if record.get("command") and record["command"] not in commands:
        commands.append(record["command"])
    return commands


def _last_use(values: list[Any]) -> list[Any]:
    """``values`` without repeats, each where it comes last (a command run again moves to the end)."""
    return list(reversed(dict.fromkeys(reversed(values))))


def merge_records(older: dict[str, Any], newer: dict[str, Any]) -> dict[str, Any]:
    """
    The record of a study folder that holds the runs of two records of one study and budget: ``newer``'s fields,
    with the algorithms, tasks, settings, seeds, runs and fingerprints of both, and ``older``'s unavailable cells
    (algorithm, task and setting) that ``newer`` neither ran nor found unavailable; ``commands`` lists the ``run``
    commands of both, each at its last use (the newest last). Algorithms, tasks, settings and seeds come in the named
    study's own order (its tables' seed order, so that a study run in parts lists them as one run would), any
    others after them in the order the records give (``older``'s first).
    """
    merged = dict(newer)
    merged["commands"] = _last_use([*record_commands(older), *record_commands(newer)])
    study = STUDIES.get(str(newer.get("study")))
    canonical: dict[str, list[Any]] = {}
    if study is not None:
        canonical = dict(
            algorithms=list(study.algorithms),
            tasks=list(study.tasks),
            settings=[setting.name for setting in study.settings],
            seeds=list(study.seeds),
        )
    for key in ("algorithms", "tasks", "settings", "seeds", "runs"):
        given = {value: position for position, value in enumerate(dict.fromkeys([*older.get(key, []), *newer.get(key, [])]))}
        order = {value: position for position, value in enumerate(canonical.get(key, []))}
        merged[key] = sorted(given, key=lambda value: (0, order[value]) if value in order else (1, given[value]))
    merged["fingerprints"] = {**older.get("fingerprints", {}), **newer.get("fingerprints", {})}
    # a cell is an algorithm on a task in a setting (each setting may have its own zoo file); cells recorded without
    # their setting (older records) count as covered by any setting
    covered = {
        (a, t, s) for a in newer.get("algorithms", []) for t in newer.get("tasks", []) for s in newer.get("settings", [])
    }
    covered |= {(c["algorithm"], c["task"], c.get("setting")) for c in newer.get("unavailable", [])}
    covered_any_setting = {(a, t) for a, t, _ in covered}

    def still_open(cell: dict[str, Any]) -> bool:
        if cell.get("setting") is None:
            return (cell["algorithm"], cell["task"]) not in covered_any_setting
        return (cell["algorithm"], cell["task"], cell["setting"]) not in covered

    kept = [c for c in older.get("unavailable", []) if still_open(c)]
    merged["unavailable"] = [*kept, *newer.get("unavailable", [])]
    return merged


def check_destination(source: Path, destination: Path) -> dict[str, Any]:
    """
    :param source: a study folder
    :param destination: a folder to copy its runs into
    :return: the source's record
    :raises ValueError: when the source is not a study folder, or the destination holds another study or budget
    """
    record = read_record(source)
    if (Path(destination) / "study.json").is_file():
        other = read_record(destination)
        if (other["study"], other["budget"]) != (record["study"], record["budget"]):
            raise ValueError(
                f"{destination} holds the study {other['study']!r} at budget {other['budget']!r}, not "
                f"{record['study']!r} at {record['budget']!r} as {source}; use another folder"
            )
    return record


def _same_hashes(first: RunCheck, second: RunCheck) -> bool:
    """Whether two finished runs' checks found the same SHA-256 for every file of :data:`CHECKED_FILES`."""
    return all(
        first.files is not None and second.files is not None and first.files[name]["sha256"] == second.files[name]["sha256"]
        for name in CHECKED_FILES
    )


def same_files(first: Path, second: Path) -> bool:
    """Whether two finished run folders hold the same files (the SHA-256 of every file of :data:`CHECKED_FILES`;
    ``info.json`` is not compared: a run made again differs in its episodes' wall times, which ``episodes.csv.gz``
    holds)."""
    checks = check_run(first), check_run(second)
    return checks[0].finished and checks[1].finished and _same_hashes(*checks)


def copy_runs(
    source: Path,
    destination: Path,
    run_ids: Iterable[str] | None = None,
    *,
    replace_differing: bool = False,
    stream: TextIO | None = None,
) -> list[str]:
    """
    Copy finished runs from one study folder into another, with its ``study.json`` (merged with the destination's,
    :func:`merge_records`, if it has one): each run
    through a staging folder renamed into place, so that a copy that fails leaves nothing half-written. Runs already
    finished in the destination are kept as they are (``restore``), unless ``replace_differing`` and their files
    differ from the source's run of the same name (a report's archive, which must hold what the report is made of):
    such a run is then set aside in ``DIR/superseded/<run_id>.<time>.<random>/``, never deleted, and replaced.
    Damaged runs of the source are not copied.

    :param source: the study folder holding the runs
    :param destination: the study folder receiving them (created if needed)
    :param run_ids: only these runs (default: every finished run of the source)
    :param replace_differing: replace the destination's finished runs whose files differ from the source's
    :param stream: where the replaced runs are named (default ``sys.stderr``)
    :return: the runs copied (replacements included), sorted
    :raises ValueError: when the source is not a study folder, or its ``study.json`` holds another study or budget
        than the destination's
    """
    record = check_destination(source, destination)
    destination = Path(destination)
    scan = scan_runs(source)
    wanted = sorted(scan.finished if run_ids is None else set(run_ids) & set(scan.finished))
    existing = {run_id: check_run(run_folder(destination, run_id)) for run_id in wanted}  # each checked once
    kept = {run_id for run_id, check in existing.items() if check.finished}
    replaced = {run_id for run_id in kept if replace_differing and not _same_hashes(scan.checks[run_id], existing[run_id])}
    copied = []
    _mkdir(destination / RUNS)
    if (destination / "study.json").is_file():  # both folders' runs described (the destination's fields first)
        source_fingerprints = record.get("fingerprints", {})
        record = merge_records(record, read_record(destination))
        # ... but a run that arrives carries its own settings' fingerprint (the destination may still record that of
        # a run of the same name made with other settings and moved away), so the report does not call it stale
        arriving = set(wanted) - (kept - replaced)
        record["fingerprints"] = {
            **record.get("fingerprints", {}),
            **{run_id: source_fingerprints[run_id] for run_id in arriving if run_id in source_fingerprints},
        }
    write_atomically(destination / "study.json", json.dumps(record, indent=1))
    for run_id in wanted:
        final = run_folder(destination, run_id)
        aside: str | None = None  # where the destination's folder of that name goes once the copy is complete
        if final.exists():
            if run_id in replaced:  # another run of the same name: set aside, never deleted
                aside = SUPERSEDED
            elif run_id in kept:  # the destination's own finished run: kept
                continue
            else:
                aside = DAMAGED  # a damaged folder of the destination: set aside, never deleted
        staging = Path(tempfile.mkdtemp(prefix=f".{run_id}.", suffix=".partial", dir=final.parent))
        try:
            for name in COPIED_FILES:
                shutil.copy2(run_folder(source, run_id) / name, staging / name)
            if not check_run(staging).finished:  # pragma: no cover - the source was checked just before
                raise ValueError(f"{run_folder(source, run_id)}: changed while it was copied")
            if aside is not None:  # only now: a copy that fails leaves the destination's folder where it was
                _set_aside(destination, run_id, aside)
            os.replace(staging, final)
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            raise
        copied.append(run_id)
    if replaced:
        print(
            f"{len(replaced)} run(s) of {destination} replaced by {source}'s runs of the same name, whose files differ "
            f"({', '.join(sorted(replaced))}); the old ones are in {destination / SUPERSEDED}/",
            file=stream if stream is not None else sys.stderr,
        )
    return copied


def _set_aside(out: Path, run_id: str, where: str | None = None) -> None:
    """Move a study folder's run folder to ``DIR/<where>/<run_id>.<time>.<random>/`` (default ``damaged``; never
    deleted)."""
    aside = Path(out) / (where or DAMAGED) / f"{run_id}.{time.strftime('%Y%m%dT%H%M%S', time.gmtime())}"
    os.replace(run_folder(out, run_id), Path(tempfile.mkdtemp(prefix=aside.name + ".", dir=_mkdir(aside.parent))))


def _mkdir(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def load_runs(out: Path, run_ids: Iterable[str] | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """
    The tidy tables of a study's finished runs.

    :param out: the study folder
    :param run_ids: only these runs (default: every finished run, :func:`scan_runs`)
    :return: ``(iterations, episodes)``
    """
    ids = list(run_ids) if run_ids is not None else list(scan_runs(out).finished)
    iterations = [pd.read_csv(run_folder(out, run_id) / "iterations.csv") for run_id in ids]
    episodes = [pd.read_csv(run_folder(out, run_id) / "episodes.csv.gz") for run_id in ids]
    return (
        pd.concat(iterations, ignore_index=True) if iterations else pd.DataFrame(columns=ITERATION_COLUMNS),
        pd.concat(episodes, ignore_index=True) if episodes else pd.DataFrame(columns=EPISODE_COLUMNS),
    )


def write_tables(out: Path, original: pd.DataFrame | None = None, scan: Scan | None = None) -> tuple[Path, Path]:
    """
    Write the study's tidy tables next to it: ``iterations.csv`` (with the original logs' rows, ``source`` =
    ``original``) and ``episodes.csv.gz``, from the finished runs (damaged ones left out).

    :param out: the study folder
    :param original: the original logs' rows (columns of :data:`ITERATION_COLUMNS`), or None
    :param scan: the folder's :func:`scan_runs` (default: scanned now)
    :return: the two paths
    """
    scan = scan if scan is not None else scan_runs(out)
    iterations, episodes = load_runs(out, scan.finished)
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
