"""The report's checkpoint table: means across seeds at some iterations, and paired differences to the reference."""

import numpy as np
import pandas as pd

from benchmarks.compare import report


def _data(rows: list[tuple[str, int, int, float]], equal_timesteps: int | None = None) -> report.StudyData:
    iterations = pd.DataFrame(rows, columns=["algorithm", "seed", "iteration", "batch_return_mean"])
    iterations["task"], iterations["setting"] = "T", "zoo"
    episodes = pd.DataFrame({"algorithm": ["po2pe", "pois"]})
    record = {"equal_timesteps": equal_timesteps}
    return report.StudyData(record, iterations, episodes, None, None)  # type: ignore[arg-type]


def test_checkpoints_give_the_mean_across_seeds_and_the_paired_difference_over_shared_seeds() -> None:
    rng = np.random.default_rng(0)
    po2pe = {seed: rng.normal(100.0, 10.0) for seed in (0, 3, 11, 16)}
    pois = {seed: po2pe[seed] + 5.0 + rng.normal(0.0, 1.0) for seed in (0, 3, 11)}  # seed 16 missing, seed 19 extra
    pois[19] = 500.0
    rows = [("po2pe", s, 10, v) for s, v in po2pe.items()] + [("pois", s, 10, v) for s, v in pois.items()]
    rows += [("po2pe", s, 1, 0.0) for s in po2pe] + [("po2pe", 0, 7, 1.0)]  # iteration 7 is no checkpoint
    table = report.checkpoint_table(_data(rows)).set_index(["algorithm", "iteration"])
    assert sorted(table.index) == [("po2pe", 1), ("po2pe", 10), ("pois", 10)]
    at10 = table.loc[("pois", 10)]
    assert at10["seeds"] == 4 and np.isclose(at10["mean"], np.mean(list(pois.values())))
    shared = (0, 3, 11)
    expected = np.mean([pois[s] - po2pe[s] for s in shared])
    assert at10["paired_seeds"] == 3 and np.isclose(at10["paired_difference"], expected)
    assert at10["paired_low"] < expected < at10["paired_high"] and at10["paired_high"] - at10["paired_low"] < 4.0
    assert at10["low"] < at10["mean"] < at10["high"]
    reference = table.loc[("po2pe", 10)]
    assert np.isclose(reference["mean"], np.mean(list(po2pe.values()))) and pd.isna(reference["paired_difference"])
    assert table.loc[("po2pe", 1)]["width"] == 0.0  # identical values: a zero-width interval


def test_an_equal_steps_study_has_no_checkpoints() -> None:
    table = report.checkpoint_table(_data([("po2pe", 0, 10, 1.0)], equal_timesteps=1_000_000))
    assert list(table.columns) == report.CHECKPOINT_COLUMNS and table.empty
