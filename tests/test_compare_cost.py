"""The cost of study folders (``python -m benchmarks.compare cost``): measured runs, missing runs, hours on K cores."""

from pathlib import Path

import numpy as np
import pytest

from benchmarks.compare import __main__ as cli
from benchmarks.compare import cost, results
from tests.test_compare_reliability import run_result, spec, write_record

#: the wall times written into the runs: po2pe seeds 0, 1, 2; trpo seed 0 (seeds 1 and 2 of trpo not run)
WALLS = {("po2pe", 0): 100.0, ("po2pe", 1): 300.0, ("po2pe", 2): 200.0, ("trpo", 0): 1000.0}


def costed_folder(out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    specs = [spec(algorithm, seed) for algorithm in ("po2pe", "trpo") for seed in (0, 1, 2)]
    for s in specs:
        if (s.algorithm, s.seed) in WALLS:
            result = run_result(s.algorithm, s.seed)
            result.info["wall_time"] = WALLS[(s.algorithm, s.seed)]
            results.write_run(out, s, result, 1)
    write_record(out, specs)
    return out


def test_run_costs_price_the_missing_runs_at_the_median_of_the_finished_ones(tmp_path: Path) -> None:
    frame = cost.run_costs(costed_folder(tmp_path / "study")).set_index("algorithm")
    assert list(frame["runs"]) == [3, 1] and list(frame["missing"]) == [0, 2]
    assert frame.loc["po2pe", "median_s"] == 200.0 and frame.loc["po2pe", "max_s"] == 300.0
    assert frame.loc["po2pe", "core_hours"] == pytest.approx(600.0 / 3600)
    assert frame.loc["trpo", "core_hours"] == pytest.approx(3 * 1000.0 / 3600)  # 1 measured + 2 at its median


def test_hours_on_k_cores_is_bounded_below_by_the_longest_run(tmp_path: Path) -> None:
    frame = cost.run_costs(costed_folder(tmp_path / "study"))
    total = (600.0 + 3000.0) / 3600
    assert cost.hours_on(frame, 1) == pytest.approx(total)
    assert cost.hours_on(frame, 2) == pytest.approx(total / 2)
    assert cost.hours_on(frame, 64) == pytest.approx(1000.0 / 3600)  # the longest run, not 3600 s / 64
    with pytest.raises(ValueError, match="cores"):
        cost.hours_on(frame, 0)


def test_cost_command_prints_a_row_per_cell_and_the_totals(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = costed_folder(tmp_path / "study")
    assert cli.main(["cost", str(folder), str(folder), "--cores", "1", "4"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].endswith("| on 1 cores | on 4 cores |")
    po2pe = next(line for line in lines if "| po2pe |" in line)
    assert "| 3 | 0 | 200 s | 300 s | 0.17 h |" in po2pe
    everything = lines[-1]
    assert everything.startswith("| **all studies** |")
    assert f"| {2 * 3600 / 3600:.2f} h | {2 * 3600 / 3600 / 4:.2f} h |" in everything  # two copies of 1 h of runs
    assert cli.main(["cost", str(folder), "--cores", "0"]) == 2
    assert "--cores" in capsys.readouterr().err
    assert cli.main(["cost", str(tmp_path / "nothing")]) == 2  # not a study folder: a clear error, no table


def test_cost_of_a_cell_without_a_finished_run_is_unknown(tmp_path: Path) -> None:
    out = tmp_path / "study"
    out.mkdir()
    write_record(out, [spec("po2pe", 0)])
    frame = cost.run_costs(out)
    assert list(frame["missing"]) == [1] and np.isnan(frame["core_hours"].iloc[0])
    assert "| – |" in cost.cost_table([out], [1])
