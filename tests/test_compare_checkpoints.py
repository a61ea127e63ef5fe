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
    assert at10["paired_with"] == "po2pe" and at10["paired_seeds"] == 3 and np.isclose(at10["paired_difference"], expected)
    assert at10["paired_low"] < expected < at10["paired_high"] and at10["paired_high"] - at10["paired_low"] < 4.0
    assert at10["low"] < at10["mean"] < at10["high"]
    reference = table.loc[("po2pe", 10)]
    assert np.isclose(reference["mean"], np.mean(list(po2pe.values()))) and pd.isna(reference["paired_difference"])
    assert table.loc[("po2pe", 1)]["width"] == 0.0  # identical values: a zero-width interval


def test_an_equal_steps_study_has_no_checkpoints() -> None:
    table = report.checkpoint_table(_data([("po2pe", 0, 10, 1.0)], equal_timesteps=1_000_000))
    assert list(table.columns) == report.CHECKPOINT_COLUMNS and table.empty


def _settings_data(rows: list[tuple[str, int, float]], study: str, algorithm: str = "po2pe") -> report.StudyData:
    iterations = pd.DataFrame(rows, columns=["setting", "seed", "batch_return_mean"])
    iterations["task"], iterations["algorithm"], iterations["iteration"] = "T", algorithm, 500
    episodes = pd.DataFrame({"algorithm": ["po2pe"]})
    record = {"equal_timesteps": None, "study": study, "settings": ["IS", "PDIS"]}
    return report.StudyData(record, iterations, episodes, None, None)  # type: ignore[arg-type]


def test_a_study_of_one_algorithms_variants_pairs_each_setting_with_its_reference_setting() -> None:
    rng = np.random.default_rng(1)
    is_returns = {seed: rng.normal(1000.0, 300.0) for seed in (0, 3, 11, 16, 19)}
    pdis_returns = {seed: is_returns[seed] + 200.0 + rng.normal(0.0, 5.0) for seed in (0, 3, 11, 16)}
    rows = [("IS", s, v) for s, v in is_returns.items()] + [("PDIS", s, v) for s, v in pdis_returns.items()]
    table = report.checkpoint_table(_settings_data(rows, "fig5.9")).set_index("setting")
    pdis = table.loc["PDIS"]
    expected = np.mean([pdis_returns[s] - is_returns[s] for s in pdis_returns])
    assert pdis["paired_with"] == "po2pe" and pdis["paired_setting"] == "IS" and pdis["paired_seeds"] == 4
    assert np.isclose(pdis["paired_difference"], expected) and pdis["paired_low"] < 200.0 < pdis["paired_high"]
    # unpaired, the spread of the seeds (σ = 300) would hide the difference; paired it is decided
    assert pdis["paired_low"] > 150.0 and pd.isna(table.loc["IS"]["paired_difference"])
    # a study without a reference setting (a grid) pairs nothing across settings
    grid = report.checkpoint_table(_settings_data(rows, "grid"))
    assert grid["paired_difference"].isna().all()
    # another algorithm in a setting is paired with the reference in that same setting, not in the reference setting
    both = _settings_data(rows, "fig5.9")
    pois = _settings_data([("PDIS", s, v + 50.0) for s, v in pdis_returns.items()], "fig5.9", "pois").iterations
    both.iterations = pd.concat([both.iterations, pois], ignore_index=True)
    mixed = report.checkpoint_table(both).set_index(["algorithm", "setting"])
    assert np.isclose(mixed.loc[("pois", "PDIS")]["paired_difference"], 50.0)
    assert mixed.loc[("pois", "PDIS")]["paired_with"] == "po2pe" and pd.isna(mixed.loc[("pois", "PDIS")]["paired_setting"])
    # the reference setting recorded but none of its runs finished: nothing is paired across settings, nor said to be
    alone = report.checkpoint_table(_settings_data([r for r in rows if r[0] == "PDIS"], "fig5.9"))
    assert alone["paired_difference"].isna().all() and report._reference_text(both, alone) == "PO²PE"
    assert "in setting IS" in report._reference_text(both, table.reset_index())
    assert report._paired_with(table.loc["PDIS"]) == "PO²PE, IS" and report._paired_with(table.loc["IS"]) == ""


def test_the_power_and_pdis_studies_name_a_reference_setting_they_run() -> None:
    from benchmarks.compare import studies

    for name in ("fig5.8", "fig5.9"):
        study = studies.get(name)
        assert study.reference_setting in [setting.name for setting in study.settings]
    assert studies.get("fig5.1").reference_setting is None
