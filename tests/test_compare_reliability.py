"""
The comparison runner never destroys or misreports results (issue 18, docs/reliability.md "The comparison
runner"): ``report --publish`` writes only into a known study's folder of ``benchmarks/studies``, built aside and
swapped in once complete; one ``run`` at a time writes into a study folder, each writer in its own staging folder;
a run counts as finished only when its files match its ``info.json`` (content hashes, or the row counts for run
folders written before ``info.json`` held hashes), anything else is named and redone with the damaged folder kept;
the text of ``study.json`` is escaped in the markdown; bad arguments are refused before anything is written.

Every test works in a temporary folder; ``benchmarks/studies`` and ``benchmarks/RESULTS.md`` are redirected there.
"""

import contextlib
import json
import os
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from benchmarks.compare import __main__ as cli
from benchmarks.compare import execution, original_logs, report, results, studies
from benchmarks.compare.training import RunResult

ROOT = Path(__file__).resolve().parents[1]


# -------------------------------------------------------------------------------------------------
# A study folder with known content
# -------------------------------------------------------------------------------------------------
def spec(algorithm: str = "po2pe", seed: int = 0) -> studies.RunSpec:
    return studies.RunSpec(
        study="fig5.1",
        budget="short",
        algorithm=algorithm,
        zoo_algo=algorithm,
        task="RllabCartPole-v0",
        setting="zoo",
        seed=seed,
        conf_name=f"{algorithm}.yml",
        entry={"n_timesteps": 15000},
        n_timesteps=15000,
        max_iterations=None,
    )


def run_result(algorithm: str, seed: int) -> RunResult:
    """300 episodes of 50 steps, returns ramping up at a known rate; 3 iterations."""
    slope = 10.0 if algorithm == "po2pe" else 5.0
    episode = np.arange(1, 301)
    episodes = pd.DataFrame(
        {"episode": episode, "timesteps": 50 * episode, "return": slope * episode + 100.0 * seed, "length": 50}
    ).assign(wall_time=episode * 0.01)
    iterations = pd.DataFrame({"iteration": [1, 2, 3], "timesteps": [5000, 10000, 15000], "wall_time": [1.0, 2.0, 3.0]})
    info = {"wall_time": 3.0, "train_time": 3.0, "num_timesteps": 15000, "iterations": 3, "episodes": 300}
    return RunResult(episodes, iterations, info, "log", f"RllabCartPole-v0:\n  algo: {algorithm}\n")


def write_record(out: Path, specs: list[studies.RunSpec], **changes: object) -> None:
    record = {
        "study": "fig5.1",
        "title": "Cartpole, n = 100 (Table B.1)",
        "figure": "Figure 5.1",
        "budget": "short",
        "x_axis": "episodes",
        "command": "python -m benchmarks.compare run fig5.1 --budget short --out /somewhere",
        "algorithms": list(dict.fromkeys(s.algorithm for s in specs)),
        "tasks": ["RllabCartPole-v0"],
        "settings": ["zoo"],
        "seeds": list(dict.fromkeys(s.seed for s in specs)),
        "equal_timesteps": None,
        "machine": "test machine",
        "runs": [s.run_id for s in specs],
        "fingerprints": {s.run_id: s.fingerprint() for s in specs},
        "unavailable": [],
    }
    record.update(changes)
    (out / "study.json").write_text(json.dumps(record))


SPECS = [spec(algorithm, seed) for algorithm in ("po2pe", "trpo") for seed in (0, 1)]


def study_folder(out: Path, legacy: bool = False) -> Path:
    """The four runs of :data:`SPECS`, written by today's writer (or, ``legacy``, as the writer of commit 13b3a61 did)."""
    out.mkdir(parents=True, exist_ok=True)
    for s in SPECS:
        (legacy_write_run if legacy else results.write_run)(out, s, run_result(s.algorithm, s.seed), 1)
    write_record(out, SPECS)
    return out


def legacy_write_run(out: Path, s: studies.RunSpec, result: RunResult, attempts: int) -> Path:
    """What ``results.write_run`` wrote up to commit 13b3a61 (the runner of the long studies): no hashes, no counts
    beyond ``info.json``'s ``episodes`` and ``iterations``."""
    final = results.run_folder(out, s.run_id)
    final.mkdir(parents=True)
    (final / "spec.json").write_text(json.dumps(s.to_dict(), indent=1, default=str))
    (final / "conf.yml").write_text(result.conf)
    (final / "train.log").write_text(result.log)
    results.episode_rows(s, result.episodes).to_csv(final / "episodes.csv.gz", index=False)
    results.iteration_rows(s, result.episodes, result.iterations).to_csv(final / "iterations.csv", index=False)
    info = {**result.info, "attempts": attempts, "fingerprint": s.fingerprint(), "run_id": s.run_id}
    (final / "info.json").write_text(json.dumps(info, indent=1))
    return final


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@contextlib.contextmanager
def lock_held_elsewhere(folder: Path) -> Iterator[subprocess.Popen]:
    """Another process holds ``folder``'s study lock (as a ``run fig5.1`` would) until the block ends; then it is
    killed."""
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import time\nfrom benchmarks.compare import results\n"
            f"with results.study_lock({str(folder)!r}, 'run fig5.1'):\n    print('held', flush=True)\n    time.sleep(60)\n",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        yield holder
    finally:
        holder.kill()
        holder.wait()


@pytest.fixture(autouse=True)
def no_original_logs(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(original_logs, "DEFAULT_PATHS", ())


@pytest.fixture
def repository(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A stand-in for the repository: ``report --publish`` writes into ``<tmp>/repo/benchmarks/...``."""
    repo = tmp_path / "repo"
    (repo / "benchmarks" / "studies").mkdir(parents=True)
    (repo / "benchmarks" / "RESULTS.md").write_text("# Benchmark results\n\nkeep me\n")
    monkeypatch.setattr(report, "PUBLISHED", repo / "benchmarks" / "studies")
    monkeypatch.setattr(report, "RESULTS_MD", repo / "benchmarks" / "RESULTS.md")
    monkeypatch.setattr(report, "REPOSITORY", repo)
    return repo


def publish(out: Path) -> int:
    return report.report_command(out, original_logs=None, into=None, publish=True)


# -------------------------------------------------------------------------------------------------
# 1. report --publish: only a known study's folder, built aside, swapped in on success
# -------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["../../victim", "ABSOLUTE", "", "grid", "fig5.1/../../../victim", "fig5.1/../../victim"])
def test_publish_writes_only_into_a_known_studys_folder(tmp_path: Path, repository: Path, name: str) -> None:
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "precious.txt").write_text("user data")
    (repository / "benchmarks" / "studies" / "peers").mkdir()
    (repository / "benchmarks" / "studies" / "peers" / "summary.md").write_text("### peers\n")
    before = snapshot(repository)
    out = study_folder(tmp_path / "study")
    write_record(out, SPECS, study=str(victim) if name == "ABSOLUTE" else name)
    with pytest.raises(ValueError, match=r"study\.json.*study.*one of"):
        publish(out)
    assert (victim / "precious.txt").read_text() == "user data"
    assert snapshot(repository) == before


def test_a_failed_publish_keeps_what_was_published(tmp_path: Path, repository: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = study_folder(tmp_path / "study")
    crashed = repository / "benchmarks" / "studies" / ".fig5.1.x1y2.partial"  # what a publish that crashed left
    crashed.mkdir()
    (crashed / "summary.md").write_text("### half-written\n")
    assert publish(out) == 0
    assert "half-written" not in (repository / "benchmarks" / "RESULTS.md").read_text()
    published = repository / "benchmarks" / "studies" / "fig5.1"
    before = snapshot(repository)
    assert "fig5.1_RllabCartPole-v0.png" in snapshot(published) and "summary.md" in snapshot(published)

    def broken(*args: object, **kwargs: object) -> None:
        raise RuntimeError("the figures failed")

    monkeypatch.setattr(report, "figures", broken)
    with pytest.raises(RuntimeError, match="the figures failed"):
        publish(out)
    assert snapshot(repository) == before  # every published file, RESULTS.md, and no staging folder left
    monkeypatch.undo()


def test_a_damaged_run_is_left_out_of_a_publish_and_named(tmp_path: Path, repository: Path) -> None:
    out = study_folder(tmp_path / "study")
    damaged = results.run_folder(out, SPECS[1].run_id) / "episodes.csv.gz"
    damaged.write_bytes(damaged.read_bytes()[:200])  # a truncated gzip stream
    assert publish(out) == 0
    published = repository / "benchmarks" / "studies" / "fig5.1"
    final = pd.read_csv(published / "final_return.csv").set_index("algorithm")
    assert final.loc["po2pe", "seeds"] == 1 and final.loc["trpo", "seeds"] == 2
    text = (published / "summary.md").read_text()
    assert "3 runs finished" in text and "1 damaged" in text and SPECS[1].run_id in text
    assert f"runs/{SPECS[1].run_id}/episodes.csv.gz" in text
    assert (repository / "benchmarks" / "RESULTS.md").read_text().startswith("# Benchmark results\n\nkeep me\n")


def test_a_publish_that_would_drop_published_runs_is_refused_unless_replace(tmp_path: Path, repository: Path) -> None:
    assert publish(study_folder(tmp_path / "study")) == 0  # 4 runs: po2pe and trpo, seeds 0 and 1
    published = repository / "benchmarks" / "studies" / "fig5.1"
    before = snapshot(repository)
    # another folder of the same study with the po2pe runs only (e.g. a new task run elsewhere): refused, untouched
    other = tmp_path / "other"
    other.mkdir()
    for s in SPECS[:2]:
        results.write_run(other, s, run_result(s.algorithm, s.seed), 1)
    write_record(other, SPECS[:2])
    dropped = r"2 runs that .* does not \(trpo/RllabCartPole-v0/zoo/0, trpo/RllabCartPole-v0/zoo/1\)"
    with pytest.raises(ValueError, match=dropped):
        publish(other)
    assert snapshot(repository) == before
    with pytest.raises(ValueError, match="--replace: only with --publish"):
        report.report_command(other, original_logs=None, into=tmp_path / "into", publish=False, replace=True)
    # with every published run (and one more), it publishes; with --replace, a subset does too
    for s in [*SPECS[2:], spec("po2pe", 2)]:
        results.write_run(other, s, run_result(s.algorithm, s.seed), 1)
    write_record(other, [*SPECS, spec("po2pe", 2)])
    assert report.dropped_runs(other, published) == []
    assert publish(other) == 0
    assert pd.read_csv(published / "final_return.csv").set_index("algorithm").loc["po2pe", "seeds"] == 3
    subset = tmp_path / "subset"
    subset.mkdir()
    results.write_run(subset, SPECS[0], run_result("po2pe", 0), 1)
    write_record(subset, SPECS[:1])
    assert report.report_command(subset, original_logs=None, into=None, publish=True, replace=True) == 0
    assert pd.read_csv(published / "final_return_per_run.csv")["seed"].tolist() == [0]


def test_a_published_study_holds_its_runs_and_restore_resumes_from_them(tmp_path: Path, repository: Path) -> None:
    out = study_folder(tmp_path / "study")
    (results.run_folder(out, SPECS[3].run_id) / "iterations.csv").write_text("damaged\n")  # left out, not archived
    assert publish(out) == 0
    published = repository / "benchmarks" / "studies" / "fig5.1"
    # the published folder is a study folder holding the three runs it reports, without their train.log
    scan = results.scan_runs(published)
    assert sorted(scan.finished) == sorted(s.run_id for s in SPECS[:3]) and not scan.damaged
    assert not list(published.rglob("train.log"))
    assert json.loads((published / "study.json").read_text()) == json.loads((out / "study.json").read_text())
    again = report.report(published, into=tmp_path / "again")
    pd.testing.assert_frame_equal(
        pd.read_csv(again / "final_return_per_run.csv"), pd.read_csv(published / "final_return_per_run.csv")
    )
    # the run folder is lost (a new machine): restore, and 'run' finds the three runs finished, only the fourth to do
    fresh = tmp_path / "fresh"
    assert cli.main(["restore", str(published), "--out", str(fresh)]) == 0
    outcome = execution.Outcome()
    assert [s.run_id for s in execution._unfinished(SPECS, fresh, outcome, "test", sys.stderr)] == [SPECS[3].run_id]
    assert sorted(outcome.skipped) == sorted(s.run_id for s in SPECS[:3]) and not outcome.stale
    assert (fresh / "iterations.csv").is_file() and (fresh / "episodes.csv.gz").is_file()
    # restoring again copies nothing and keeps what is there
    before = snapshot(fresh / "runs")
    assert results.copy_runs(published, fresh) == []
    assert snapshot(fresh / "runs") == before


def test_restore_refuses_another_study_before_writing(tmp_path: Path, repository: Path) -> None:
    out = study_folder(tmp_path / "study")
    other = tmp_path / "other"
    other.mkdir()
    write_record(other, SPECS, budget="thesis")
    before = snapshot(other)
    assert cli.main(["restore", str(out), "--out", str(other)]) == 2
    assert snapshot(other) == before
    with pytest.raises(ValueError, match="not a study folder"):
        results.copy_runs(tmp_path / "nothing", other)
    with pytest.raises(ValueError, match=r"holds the study 'fig5.1' at budget 'thesis'"):
        report.report(out, into=other, archive=True)
    assert snapshot(other) == before


def test_a_refused_publish_names_the_restore_that_makes_it_go_through(tmp_path: Path, repository: Path) -> None:
    assert publish(study_folder(tmp_path / "study")) == 0
    published = repository / "benchmarks" / "studies" / "fig5.1"
    other = tmp_path / "other"  # a new folder that ran one more seed, without the published runs
    other.mkdir()
    results.write_run(other, spec("po2pe", 2), run_result("po2pe", 2), 1)
    write_record(other, [spec("po2pe", 2)])
    with pytest.raises(ValueError) as refused:
        publish(other)
    restore = re.search(r"\((python -m benchmarks\.compare restore [^)]*)\)", str(refused.value))
    assert restore is not None
    argv = restore.group(1).split()[3:]
    assert argv == ["restore", str(published), "--out", str(other)]
    assert cli.main(argv) == 0
    assert publish(other) == 0
    assert sorted(pd.read_csv(published / "final_return_per_run.csv")["seed"]) == [0, 0, 1, 1, 2]


def test_the_runs_a_published_study_holds_are_not_git_ignored() -> None:
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout (the sdist)")
    run_file = "benchmarks/studies/fig5.1/runs/po2pe__RllabCartPole-v0__zoo__seed0/info.json"
    nested = "benchmarks/studies/peers/six-tasks/runs/x/episodes.csv.gz"
    for path in (run_file, nested):
        assert subprocess.run(["git", "check-ignore", "-q", path], cwd=ROOT).returncode == 1, path
    for path in ("benchmarks/studies/fig5.1/.lock", "benchmarks/studies/fig5.1/runs/.x.1a2b.partial/info.json", "runs/x"):
        assert subprocess.run(["git", "check-ignore", "-q", path], cwd=ROOT).returncode == 0, path


def test_a_publish_at_another_budget_is_refused_unless_replace(tmp_path: Path, repository: Path) -> None:
    assert publish(study_folder(tmp_path / "study")) == 0
    before = snapshot(repository)
    other = tmp_path / "other"
    other.mkdir()
    for s in SPECS:
        results.write_run(other, s, run_result(s.algorithm, s.seed), 1)
    write_record(other, SPECS, budget="thesis")
    with pytest.raises(ValueError, match=r"--publish: .* holds the study 'fig5.1' at budget 'short'.*--replace"):
        publish(other)
    assert snapshot(repository) == before
    assert report.report_command(other, original_logs=None, into=None, publish=True, replace=True) == 0
    assert json.loads((repository / "benchmarks" / "studies" / "fig5.1" / "study.json").read_text())["budget"] == "thesis"


def test_reports_published_inside_a_published_folder_are_kept(tmp_path: Path, repository: Path) -> None:
    out = study_folder(tmp_path / "study")
    assert publish(out) == 0
    published = repository / "benchmarks" / "studies" / "fig5.1"
    nested = published / "six-tasks"
    assert report.report_command(out, original_logs=None, into=nested, publish=False) == 0
    # each summary names the report command that made it: --publish for the published folder, --into for the other
    assert "compare report runs/fig5.1 --publish" in (published / "summary.md").read_text()
    nested_summary = (nested / "summary.md").read_text()
    assert f"compare report runs/fig5.1 --into {nested}" in nested_summary and "--publish" not in nested_summary
    kept = snapshot(nested)
    assert any(name.startswith("runs/") for name in kept)
    assert publish(out) == 0  # the parent again: its nested report, runs included, is still there, unchanged
    assert snapshot(nested) == kept


def test_report_into_refuses_the_runs_folder_and_a_folder_in_use(tmp_path: Path) -> None:
    out = study_folder(tmp_path / "study")
    before = snapshot(out)
    for into in (out / "runs", out / "runs" / "x", tmp_path):
        with pytest.raises(ValueError, match="--into"):
            report.report(out, into=into, archive=True)
    assert snapshot(out) == before
    into = tmp_path / "into"
    with lock_held_elsewhere(into):
        with pytest.raises(ValueError, match="in use"):
            report.report_command(out, original_logs=None, into=into, publish=False)
        assert sorted(p.name for p in into.iterdir()) == [".lock"]


def test_the_record_describes_every_command_and_restore_into_the_folder(tmp_path: Path) -> None:
    out = tmp_path / "study"
    study = studies.get("peers")
    first, _ = studies.expand(study, "smoke", seeds=[0], tasks=["RllabCartPole-v0"], algos=["po2pe"])
    second, _ = studies.expand(study, "smoke", seeds=[3], tasks=["RllabSwimmer-v5"], algos=["ars"])
    cli.prepare_folder(out, study, "smoke", first, [], "first")
    cli.prepare_folder(out, study, "smoke", second, [], "second")
    record = results.read_record(out)
    assert record["tasks"] == ["RllabCartPole-v0", "RllabSwimmer-v5"] and record["algorithms"] == ["po2pe", "ars"]
    assert record["seeds"] == [0, 3] and record["command"] == "second"
    assert record["runs"] == [s.run_id for s in [*first, *second]]
    assert record["fingerprints"] == {s.run_id: s.fingerprint() for s in [*first, *second]}
    # restoring a folder of other tasks into it: the record then describes both
    source = study_folder(tmp_path / "source")
    write_record(source, SPECS, study="peers", budget="smoke")
    (results.run_folder(source, SPECS[3].run_id) / "conf.yml").write_text("edited\n")  # damaged: not copied
    assert sorted(results.copy_runs(source, out)) == sorted(s.run_id for s in SPECS[:3])
    assert not results.run_folder(out, SPECS[3].run_id).exists()
    merged = results.read_record(out)
    assert merged["tasks"] == ["RllabCartPole-v0", "RllabSwimmer-v5"] and sorted(merged["seeds"]) == [0, 1, 3]
    assert set(merged["runs"]) == {s.run_id for s in [*first, *second, *SPECS]}


def test_a_restored_run_brings_its_own_fingerprint_and_a_kept_run_keeps_the_destinations(tmp_path: Path) -> None:
    # the destination holds SPECS[1] (finished, recorded "kept") and only records SPECS[0] ("moved": a run of that
    # name made with other settings was moved away); restoring the source's SPECS[0] records the source's fingerprint
    source = study_folder(tmp_path / "source")
    out = tmp_path / "out"
    out.mkdir()
    results.write_run(out, SPECS[1], run_result(SPECS[1].algorithm, SPECS[1].seed), 1)
    write_record(out, SPECS[:2], fingerprints={SPECS[0].run_id: "moved", SPECS[1].run_id: "kept"})
    copied = results.copy_runs(source, out)
    assert SPECS[0].run_id in copied and SPECS[1].run_id not in copied
    fingerprints = results.read_record(out)["fingerprints"]
    assert fingerprints[SPECS[0].run_id] == SPECS[0].fingerprint()
    assert fingerprints[SPECS[1].run_id] == "kept"
    assert all(fingerprints[s.run_id] == s.fingerprint() for s in SPECS[2:])


def test_a_reports_archive_replaces_a_run_of_the_same_name_with_other_files_and_keeps_the_old_one(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # a study reported into an archive; then one of its runs is made again with other results (an entry changed, the
    # old run moved away) and the study reported into the same archive: the archive must hold the new run, which its
    # tables report, and the old one set aside, not a stale run under the new tables
    out = study_folder(tmp_path / "study")
    archive = tmp_path / "archive"
    report.report(out, original_path=None, into=archive, archive=True)
    changed = SPECS[0]
    old_files = snapshot(results.run_folder(archive, changed.run_id))
    (out / "aside").mkdir()
    os.replace(results.run_folder(out, changed.run_id), out / "aside" / changed.run_id)
    results.write_run(out, changed, run_result(changed.algorithm, changed.seed + 7), 1)  # other returns, same name
    write_record(out, SPECS, fingerprints={**{s.run_id: s.fingerprint() for s in SPECS}, changed.run_id: "remade"})
    kept = snapshot(results.run_folder(archive, SPECS[1].run_id))
    capsys.readouterr()
    report.report(out, original_path=None, into=archive, archive=True)
    message = capsys.readouterr().err
    assert f"1 run(s) of {archive} replaced" in message and changed.run_id in message and "superseded" in message
    assert results.same_files(results.run_folder(archive, changed.run_id), results.run_folder(out, changed.run_id))
    assert results.read_record(archive)["fingerprints"][changed.run_id] == "remade"  # the arriving run's, not the old
    assert snapshot(results.run_folder(archive, SPECS[1].run_id)) == kept  # an identical run is left alone
    (superseded,) = (archive / results.SUPERSEDED).iterdir()
    assert superseded.name.startswith(changed.run_id) and snapshot(superseded) == old_files
    # the archive, read again, gives the tables it was written with
    again = report.report(archive, original_path=None, into=tmp_path / "again")
    pd.testing.assert_frame_equal(
        pd.read_csv(again / "final_return_per_run.csv"), pd.read_csv(archive / "final_return_per_run.csv")
    )
    # restore still keeps a destination's finished run, even when the source's differs
    fresh = study_folder(tmp_path / "fresh")
    before = snapshot(fresh / "runs")
    assert results.copy_runs(archive, fresh) == []
    assert snapshot(fresh / "runs") == before


# -------------------------------------------------------------------------------------------------
# 4. One writer per study folder; a staging folder per writer
# -------------------------------------------------------------------------------------------------
def test_a_second_run_into_a_folder_in_use_is_refused_before_writing(tmp_path: Path) -> None:
    out = tmp_path / "study"
    out.mkdir()
    with lock_held_elsewhere(out) as holder:
        argv = ["run", "fig5.1", "--budget", "smoke", "--algos", "po2pe", "--seeds", "0", "--out", str(out)]
        assert cli.main(argv) == 2
        assert not (out / "study.json").exists()
        with pytest.raises(ValueError, match=rf"{out}.*in use.*pid {holder.pid}.*run fig5.1"):
            with results.study_lock(out, "another"):
                pass
    with results.study_lock(out, "now free"):  # released when its holder ends, however it ends
        with results.study_lock(out, "the same process again"):  # re-entrant within one process
            pass


def test_each_writer_stages_in_its_own_folder(tmp_path: Path) -> None:
    out = tmp_path / "study"
    out.mkdir()
    s = SPECS[0]
    # the staging folder another writer is filling (today's name for it, and a unique one)
    others = [results.run_folder(out, f".{s.run_id}.partial"), results.run_folder(out, f".{s.run_id}.x1y2.partial")]
    for other in others:
        other.mkdir(parents=True)
        (other / "episodes.csv.gz").write_bytes(b"being written")
    results.write_run(out, s, run_result(s.algorithm, s.seed), 1)
    for other in others:
        assert (other / "episodes.csv.gz").read_bytes() == b"being written"
    assert list(results.scan_runs(out).finished) == [s.run_id]
    assert sorted(p.name for p in (out / "runs").iterdir()) == sorted([s.run_id, *(o.name for o in others)])


# -------------------------------------------------------------------------------------------------
# 5. A run is finished only when its files match info.json; a mismatch is named and redone
# -------------------------------------------------------------------------------------------------
def cut_half_the_episodes(folder: Path) -> None:
    frame = pd.read_csv(folder / "episodes.csv.gz")
    frame.iloc[: len(frame) // 2].to_csv(folder / "episodes.csv.gz", index=False)


def keep_only_the_header(folder: Path) -> None:
    pd.read_csv(folder / "episodes.csv.gz").iloc[:0].to_csv(folder / "episodes.csv.gz", index=False)


DAMAGES = {
    "half the episodes": (cut_half_the_episodes, r"episodes\.csv\.gz: 150 rows, info\.json records 300"),
    "only the header": (keep_only_the_header, r"episodes\.csv\.gz: 0 rows, info\.json records 300"),
    "episodes deleted": (lambda f: (f / "episodes.csv.gz").unlink(), r"episodes\.csv\.gz: missing"),
    "iterations edited": (
        lambda f: (f / "iterations.csv").write_text((f / "iterations.csv").read_text().replace("5000", "5001")),
        r"iterations\.csv: ",
    ),
    "truncated info.json": (
        lambda f: (f / "info.json").write_text((f / "info.json").read_text()[:40]),
        r"info\.json: not valid JSON",
    ),
    "spec.json deleted": (lambda f: (f / "spec.json").unlink(), r"spec\.json: missing"),
}


@pytest.mark.parametrize("legacy", [False, True], ids=["hashed", "legacy"])
@pytest.mark.parametrize("damage", list(DAMAGES))
def test_a_run_whose_files_do_not_match_info_json_is_unfinished_and_named(
    tmp_path: Path, damage: str, legacy: bool, capsys: pytest.CaptureFixture
) -> None:
    if legacy and damage == "iterations edited":
        pytest.skip("an edit that keeps the row count is what only a hash can see")
    out = study_folder(tmp_path / "study", legacy=legacy)
    victim = SPECS[2]
    folder = results.run_folder(out, victim.run_id)
    change, message = DAMAGES[damage]
    change(folder)
    before = snapshot(folder)

    scan = results.scan_runs(out)
    assert sorted(scan.finished) == sorted(s.run_id for s in SPECS if s is not victim)
    assert list(scan.damaged) == [victim.run_id]
    problem = scan.damaged[victim.run_id]
    assert f"runs/{victim.run_id}/" in problem and re.search(message, problem), problem

    # the report leaves it out and names it (and the file); nothing of the folder changes
    folder_out = report.report(out, original_path=None, into=tmp_path / "report")
    text = (folder_out / "summary.md").read_text()
    assert "3 runs finished" in text and "1 damaged" in text and victim.run_id in text
    assert pd.read_csv(folder_out / "final_return.csv").set_index("algorithm").loc["trpo", "seeds"] == 1
    assert snapshot(folder) == before

    # run redoes it (and only it), keeping the damaged folder aside
    outcome = execution.Outcome()
    todo = execution._unfinished(SPECS, out, outcome, "test", sys.stderr)
    assert [s.run_id for s in todo] == [victim.run_id]
    assert "damaged" in capsys.readouterr().err
    results.write_run(out, victim, run_result(victim.algorithm, victim.seed), 1)
    (kept,) = (out / "damaged").iterdir()
    assert kept.name.startswith(victim.run_id) and snapshot(kept) == before
    assert sorted(results.scan_runs(out).finished) == sorted(s.run_id for s in SPECS)


def test_write_tables_after_training_skips_a_damaged_run(tmp_path: Path) -> None:
    out = study_folder(tmp_path / "study")
    (results.run_folder(out, SPECS[0].run_id) / "episodes.csv.gz").unlink()
    iterations, episodes = results.write_tables(out)
    runs = pd.read_csv(iterations)[["algorithm", "seed"]].drop_duplicates()
    assert sorted(map(tuple, runs.to_numpy().tolist())) == [("po2pe", 1), ("trpo", 0), ("trpo", 1)]
    assert len(pd.read_csv(episodes)) == 3 * 300


# -------------------------------------------------------------------------------------------------
# Run folders written before info.json held hashes (the long studies of commit 13b3a61)
# -------------------------------------------------------------------------------------------------
def test_legacy_run_folders_count_as_finished_by_their_row_counts(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = study_folder(tmp_path / "study", legacy=True)
    before = snapshot(out)
    scan = results.scan_runs(out)
    assert sorted(scan.finished) == sorted(s.run_id for s in SPECS) and not scan.damaged
    assert sorted(scan.counts_only) == sorted(s.run_id for s in SPECS)

    # the report uses them, says how they were checked, and changes nothing while it cannot take the lock...
    text = (report.report(out, original_path=None, into=tmp_path / "r1") / "summary.md").read_text()
    assert "4 runs finished" in text and "4 of them checked by their row counts only" in text
    # ...and run never redoes them
    outcome = execution.Outcome()
    assert execution._unfinished(SPECS, out, outcome, "test", sys.stderr) == []
    assert sorted(outcome.skipped) == sorted(s.run_id for s in SPECS)
    assert "recorded the hashes of 4 runs" in capsys.readouterr().err

    # run recorded their hashes (under the study's lock): the old fields kept, nothing else changed
    after = snapshot(out)
    changed = {name for name in after if after[name] != before.get(name)}
    assert changed == {f"runs/{s.run_id}/info.json" for s in SPECS} | {results.LOCK}
    for s in SPECS:
        old = json.loads(before[f"runs/{s.run_id}/info.json"])
        new = json.loads(after[f"runs/{s.run_id}/info.json"])
        assert {k: new[k] for k in old} == old
        assert new["files"]["episodes.csv.gz"]["rows"] == 300 and len(new["files"]["episodes.csv.gz"]["sha256"]) == 64
        assert new["files_recorded"].startswith("upgraded")
    scan = results.scan_runs(out)
    assert sorted(scan.finished) == sorted(s.run_id for s in SPECS) and not scan.counts_only
    # from now on an edit that keeps the row count is seen too
    iterations = results.run_folder(out, SPECS[0].run_id) / "iterations.csv"
    iterations.write_text(iterations.read_text().replace("5000", "5001"))
    assert list(results.scan_runs(out).damaged) == [SPECS[0].run_id]


def test_report_records_the_hashes_of_legacy_runs_when_no_run_writes(tmp_path: Path) -> None:
    out = study_folder(tmp_path / "study", legacy=True)
    assert cli.main(["report", str(out)]) == 0
    assert not results.scan_runs(out).counts_only
    text = (out / "report" / "summary.md").read_text()
    assert "4 runs finished" in text and "row counts only" not in text


def test_a_legacy_run_with_other_counts_is_damaged_and_kept(tmp_path: Path) -> None:
    out = study_folder(tmp_path / "study", legacy=True)
    folder = results.run_folder(out, SPECS[3].run_id)
    info = json.loads((folder / "info.json").read_text())
    info["iterations"] = 4
    (folder / "info.json").write_text(json.dumps(info))
    scan = results.scan_runs(out)
    assert "iterations.csv: 3 rows, info.json records 4" in scan.damaged[SPECS[3].run_id]
    results.upgrade_legacy_runs(out, scan)
    assert "files" not in json.loads((folder / "info.json").read_text())  # never upgraded: not checked


# -------------------------------------------------------------------------------------------------
# 11. study.json's text is escaped in the markdown
# -------------------------------------------------------------------------------------------------
def test_study_json_text_cannot_inject_markdown(tmp_path: Path) -> None:
    out = study_folder(tmp_path / "study")
    title = "Cartpole](https://evil.example) <img src=x onerror=alert(1)>\n# Injected heading"
    command = "python -m benchmarks.compare run fig5.1 ```\n# Injected too\n<script>alert(1)</script> --out x"
    write_record(out, SPECS, title=title, command=command, machine="<b>bold</b> | col")
    text = (report.report(out, original_path=None, into=tmp_path / "r") / "summary.md").read_text()
    lines = text.splitlines()
    opening = next(i for i, line in enumerate(lines) if line.startswith("```") and line.strip("`") == "bash")
    fence = lines[opening][: -len("bash")]
    closing = lines.index(fence, opening + 1)
    assert len(fence) > 3  # longer than any run of backticks in the command: the command cannot close it
    one_line = "python -m benchmarks.compare run fig5.1 ``` # Injected too <script>alert(1)</script> --out runs/fig5.1"
    assert lines[opening + 1] == one_line
    prose = "\n".join(lines[:opening] + lines[closing + 1 :])
    assert lines[0].startswith("### `fig5.1`: Cartpole") and lines[0].endswith("\\# Injected heading (Figure 5.1)")
    assert not any(line.startswith("#") for line in lines[1:])  # the title stays in its heading
    assert not re.search(r"<[A-Za-z/!?]", prose) and "&lt;img src=x" in prose and "&lt;b&gt;bold&lt;/b&gt; \\| col" in prose
    assert not re.search(r"(?<!\\)\]\(https://evil", prose)  # the bracket escaped: no link


# -------------------------------------------------------------------------------------------------
# Bad arguments of run: refused before anything is written (minor cases of issue 18)
# -------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "extra, match",
    [
        (["--seeds", "-1"], r"seeds must be integers in \[0, 2\*\*32\), got -1"),
        (["--seeds", "0", "--retries", "-1"], r"--retries must be an integer >= 0, got -1"),
        (["--seeds", "0", "--num-cpus", "0"], r"--num-cpus must be an integer >= 1, got 0"),
        (["--seeds", "0", "--poll", "0"], r"--poll must be a number > 0"),
    ],
)
def test_bad_run_arguments_fail_before_anything_is_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture, extra: list, match: str
) -> None:
    def no_ray(*args: object, **kwargs: object) -> None:
        raise AssertionError("the runs were started")

    monkeypatch.setattr(execution, "run", no_ray)
    out = tmp_path / "study"
    assert cli.main(["run", "fig5.1", "--budget", "smoke", "--algos", "po2pe", "--out", str(out), *extra]) == 2
    assert re.search(match, capsys.readouterr().err)
    assert not out.exists()
    grid = ["run", "grid", "--algos", "po2pe", "--tasks", "RllabCartPole-v0", "--budget", "smoke", "--out", str(out)]
    if "-1" in extra and "--seeds" == extra[0]:
        assert cli.main([*grid, *extra]) == 2 and not out.exists()


def test_merged_records_list_a_named_studys_cells_in_its_own_order() -> None:
    older = {"study": "fig5.2", "algorithms": ["pois"], "tasks": ["RllabMountainCar-v0"], "settings": ["zoo"], "seeds": [66]}
    older |= {"runs": ["pois__RllabMountainCar-v0__zoo__seed66"], "fingerprints": {"a": "1"}, "unavailable": []}
    older |= {"command": "run fig5.2 --seeds 66"}
    newer = {"study": "fig5.2", "algorithms": ["trpo_episodes", "po2pe"], "tasks": ["RllabMountainCar-v0"]}
    newer |= {"settings": ["zoo"], "seeds": [87, 0, 3], "runs": ["r2"], "fingerprints": {"b": "2"}, "unavailable": []}
    newer |= {"command": "run fig5.2 --seeds 87 0 3"}
    merged = results.merge_records(older, newer)
    assert merged["seeds"] == [0, 3, 66, 87]  # Table B.3's order: 0, 3, 11, 16, 19, 42, 66, 72, 84, 87, ...
    assert merged["algorithms"] == ["po2pe", "pois", "trpo_episodes"]
    assert merged["commands"] == ["run fig5.2 --seeds 66", "run fig5.2 --seeds 87 0 3"]  # every part, the older first
    again = results.merge_records(merged, {**newer, "command": "run fig5.2 --seeds 66"})
    assert again["commands"] == ["run fig5.2 --seeds 87 0 3", "run fig5.2 --seeds 66"]  # run again: now the newest
    assert again["command"] == "run fig5.2 --seeds 66"
    # a record whose list lacks its own command (written by hand or by an older version) keeps it, last
    assert results.record_commands({"command": "c", "commands": ["a", "b"]}) == ["a", "b", "c"]
    parts = ["run fig5.2 --out /x/a --seeds 1", "run fig5.2 --out b --seeds 1"]
    shown = report._commands({"study": "fig5.2", "commands": parts})
    assert shown == "run fig5.2 --out runs/fig5.2 --seeds 1"  # the summary's commands: --out shown as runs/<study>, once
    assert merged["runs"] == ["pois__RllabMountainCar-v0__zoo__seed66", "r2"]
    assert merged["fingerprints"] == {"a": "1", "b": "2"}
    # a grid has no order of its own: the records' order, the older first
    grid = results.merge_records({**older, "study": "grid"}, {**newer, "study": "grid"})
    assert grid["seeds"] == [66, 87, 0, 3] and grid["algorithms"] == ["pois", "trpo_episodes", "po2pe"]


def test_merged_records_keep_a_setting_s_unavailable_cell_until_that_setting_runs() -> None:
    cell = {"algorithm": "trpo_episodes", "task": "RllabCartPole-v0", "setting": "n=11, J=1", "reason": "no zoo file"}
    base = {"study": "fig5.7", "tasks": ["RllabCartPole-v0"], "seeds": [0], "runs": [], "command": "c"}
    older = {**base, "algorithms": ["po2pe"], "settings": ["n=11, J=1"], "unavailable": [cell]}
    other_setting = {**base, "algorithms": ["trpo_episodes"], "settings": ["n=50, J=1"], "unavailable": []}
    assert results.merge_records(older, other_setting)["unavailable"] == [cell]  # n=11 still not run
    same_setting = {**base, "algorithms": ["trpo_episodes"], "settings": ["n=11, J=1"], "unavailable": []}
    assert results.merge_records(older, same_setting)["unavailable"] == []
    # an older record's cell without a setting is covered by the algorithm on the task in any setting
    legacy = {**older, "unavailable": [{k: v for k, v in cell.items() if k != "setting"}]}
    assert results.merge_records(legacy, other_setting)["unavailable"] == []


def test_a_first_run_records_its_command_and_the_study_order(tmp_path: Path) -> None:
    study = studies.get("fig5.2")
    specs, _ = studies.expand(study, "smoke", algos=["pois", "po2pe"], seeds=[87, 0])
    cli.prepare_folder(tmp_path, study, "smoke", specs, [], "run fig5.2 --seeds 87 0")
    record = results.read_record(tmp_path)
    assert record["seeds"] == [0, 87] and record["algorithms"] == ["po2pe", "pois"]
    assert record["commands"] == ["run fig5.2 --seeds 87 0"] == [record["command"]]
