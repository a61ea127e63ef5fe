"""
``python -m benchmarks.compare``: the statistics against direct computations, the tidy tables, the budgets and
zoo files, the original logs' names, the report from a fixed results folder, and the smoke study end to end through
a local Ray (started and stopped here), with resuming and failed / killed runs.
"""

import json
import os
import shutil
import signal
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from stable_baselines3.common.callbacks import BaseCallback

import sb3_po2pe
from benchmarks.compare import __main__ as cli
from benchmarks.compare import algorithms, execution, original_logs, report, results, statistics, studies, zoo_settings

ROOT = Path(__file__).resolve().parents[1]
ZOO_DIR = ROOT / "zoo_hyperparams"


# -------------------------------------------------------------------------------------------------
# Statistics
# -------------------------------------------------------------------------------------------------
def test_interval_agrees_with_a_direct_percentile_bootstrap() -> None:
    sample = np.random.default_rng(1).normal(10.0, 3.0, size=12)
    rng = np.random.default_rng(2)
    means = sample[rng.integers(0, len(sample), size=(40_000, len(sample)))].mean(axis=1)
    direct = np.percentile(means, [2.5, 97.5])
    low, high = statistics.bootstrap_mean_interval(sample, n_resamples=40_000, seed=3)
    # Monte-Carlo error of a 2.5 % quantile of 40 000 means here is about 0.02 (standard error of the mean 0.87)
    assert abs(low - direct[0]) < 0.06 and abs(high - direct[1]) < 0.06
    assert low < sample.mean() < high
    # several columns at once: each its own interval
    both_low, both_high = statistics.bootstrap_mean_interval(
        np.stack([sample, sample + 5], axis=1), n_resamples=40_000, seed=3
    )
    assert np.allclose([both_low[0], both_high[0]], [low, high])
    assert np.allclose([both_low[1], both_high[1]], [low + 5, high + 5], atol=1e-9)


def test_interval_of_degenerate_samples() -> None:
    low, high = statistics.bootstrap_mean_interval([4.0, 4.0, 4.0])
    assert low == high == 4.0
    low, high = statistics.bootstrap_mean_interval([7.0])
    assert low == high == 7.0
    low, high = statistics.bootstrap_mean_interval(np.empty(0))
    assert np.isnan(low) and np.isnan(high)


def test_iqm_on_known_samples() -> None:
    assert statistics.iqm(np.arange(1, 9)) == pytest.approx(4.5)  # mean of 3, 4, 5, 6
    assert statistics.iqm([0, 0, 1, 1, 1, 1, 100, 100]) == pytest.approx(1.0)
    assert statistics.iqm(np.arange(1, 5), axis=None) == pytest.approx(2.5)  # 1 and 4 trimmed


def test_stratified_bootstrap_keeps_every_task_in_every_resample() -> None:
    # task a: 4 zeros, task b: 4 ones. A stratified resample always holds 4 of each: IQM 0.5 exactly; a plain
    # bootstrap of the 8 values would not.
    point, low, high = statistics.stratified_bootstrap_iqm({"a": [0.0] * 4, "b": [1.0] * 4}, n_resamples=2000)
    assert point == low == high == pytest.approx(0.5)
    # one stratum: the percentile interval of the IQM over resamples, computed directly
    values = np.random.default_rng(0).normal(size=16)
    point, low, high = statistics.stratified_bootstrap_iqm({"a": values}, n_resamples=20_000, seed=5)
    rng = np.random.default_rng(6)
    draws = values[rng.integers(0, 16, size=(20_000, 16))]
    direct = np.percentile(statistics.iqm(draws, axis=1), [2.5, 97.5])
    assert point == pytest.approx(statistics.iqm(values))
    assert abs(low - direct[0]) < 0.05 and abs(high - direct[1]) < 0.05


def test_rolling_mean_and_steps_to_threshold() -> None:
    returns = np.arange(10, dtype=float)
    rolling = statistics.rolling_mean(returns, window=4)
    assert np.all(np.isnan(rolling[:3]))
    assert np.allclose(rolling[3:], [1.5, 2.5, 3.5, 4.5, 5.5, 6.5, 7.5])
    steps = np.arange(1, 11) * 100
    assert statistics.steps_to_threshold(steps, rolling, 4.0) == 700  # rolling 4.5 at episode 7 (returns 3..6)
    assert np.isnan(statistics.steps_to_threshold(steps, rolling, 100.0))


# -------------------------------------------------------------------------------------------------
# Tidy tables
# -------------------------------------------------------------------------------------------------
def _spec(**changes: object) -> studies.RunSpec:
    values = dict(
        study="test",
        budget="smoke",
        algorithm="po2pe",
        zoo_algo="po2pe",
        task="RllabCartPole-v0",
        setting="zoo",
        seed=0,
        conf_name="po2pe.yml",
        entry={"n_timesteps": 10},
        n_timesteps=10,
        max_iterations=None,
    )
    values.update(changes)
    return studies.RunSpec(**values)  # type: ignore[arg-type]


def test_iteration_rows_assign_each_episode_to_the_iteration_it_ends_in() -> None:
    episodes = pd.DataFrame({"timesteps": [3, 5, 9, 12, 20], "return": [1.0, 2.0, 3.0, 4.0, 5.0]})
    iterations = pd.DataFrame({"iteration": [1, 2, 3, 4], "timesteps": [5, 10, 15, 20], "wall_time": [0.1, 0.2, 0.3, 0.4]})
    rows = results.iteration_rows(_spec(), episodes, iterations)
    assert rows["episodes"].tolist() == [2, 3, 4, 5]
    assert rows["batch_return_mean"].tolist() == [1.5, 3.0, 4.0, 5.0]
    assert rows["rolling_return_mean"].tolist() == pytest.approx([1.5, 2.0, 2.5, 3.0])
    assert list(rows.columns) == results.ITERATION_COLUMNS
    # an iteration in which no episode ended has no batch mean
    iterations = pd.DataFrame({"iteration": [1, 2], "timesteps": [2, 20], "wall_time": [0.1, 0.2]})
    rows = results.iteration_rows(_spec(), episodes, iterations)
    assert np.isnan(rows["batch_return_mean"].iloc[0]) and rows["batch_return_mean"].iloc[1] == 3.0


def test_rolling_window_is_100_episodes() -> None:
    episodes = pd.DataFrame({"timesteps": np.arange(1, 201), "return": np.r_[np.zeros(100), np.ones(100)]})
    iterations = pd.DataFrame({"iteration": [1, 2, 3], "timesteps": [100, 150, 200], "wall_time": [1.0, 2.0, 3.0]})
    rows = results.iteration_rows(_spec(), episodes, iterations)
    assert rows["rolling_return_mean"].tolist() == pytest.approx([0.0, 0.5, 1.0])


# -------------------------------------------------------------------------------------------------
# Studies, budgets, zoo files
# -------------------------------------------------------------------------------------------------
def test_zoo_settings_read_entries_the_zoos_way() -> None:
    entry = zoo_settings.read_entry("po2pe", "RllabCartPole-v0", ZOO_DIR / "po2pe.yml")
    assert entry["delta"] == 0.75 and entry["policy_kwargs"] == "dict(log_std_init=-1.0)"
    assert zoo_settings.stop_iterations(entry) == 500
    assert zoo_settings.read_entry("po2pe", "Pendulum-v1", ZOO_DIR / "po2pe.yml")["shift_return"] is False  # default:
    policy, kwargs, env_kwargs = zoo_settings.thesis_settings("Swimmer-v5")
    assert policy == "LinearPolicy" and kwargs["policy_kwargs"] == {"log_std_init": -1.0}
    assert env_kwargs == {"max_episode_steps": 500}
    assert not {"n_timesteps", "n_envs", "callback", "env_kwargs"} & set(kwargs)
    with pytest.raises(ValueError, match="zoo file"):
        zoo_settings.zoo_file("no_such_file.yml")


def test_budgets_change_only_the_budget() -> None:
    fig, peers = studies.get("fig5.1"), studies.get("peers")
    specs, _ = studies.expand(fig, "short", algos=["po2pe", "trpo"])
    by_algo = {spec.algorithm: spec for spec in specs}
    assert {spec.seed for spec in specs} == {0, 3, 11, 16, 19}
    po2pe, trpo = by_algo["po2pe"], by_algo["trpo"]
    assert (po2pe.max_iterations, po2pe.n_timesteps) == (50, 1_000_000)  # 10 % of 500 iterations, at most 1M steps
    assert zoo_settings.stop_iterations(po2pe.entry) == 50 and po2pe.entry["delta"] == 0.75
    assert (trpo.max_iterations, trpo.n_timesteps) == (None, 1_000_000)
    # 50,000 steps a rollout, as 10 native environments of 5,000 (zoo_settings.fixed_rollout_envs)
    assert trpo.entry["n_steps"] * trpo.entry["n_envs"] == 50_000 and "callback" not in trpo.entry
    thesis, _ = studies.expand(fig, "thesis", algos=["po2pe"])
    assert len(thesis) == 20 and thesis[0].max_iterations == 500 and thesis[0].n_timesteps == 25_000_000
    equal, _ = studies.expand(peers, "short", algos=["po2pe", "ars"])
    assert {spec.task for spec in equal} == set(studies.RLLAB_TASKS)  # the six tasks
    assert all(spec.n_timesteps == spec.equal_timesteps == 1_000_000 and spec.max_iterations is None for spec in equal)
    assert all("callback" not in spec.entry for spec in equal)
    smoke, _ = studies.expand(fig, "smoke", algos=["po2pe"])
    assert smoke[0].entry["n_episodes"] == 5 and smoke[0].max_iterations == 2


def test_study_settings_reach_the_entries() -> None:
    specs, _ = studies.expand(studies.get("fig5.7"), "short", algos=["po2pe"], seeds=[0])
    entries = {spec.setting: spec.entry for spec in specs}
    assert entries["n=50, J=2"]["n_episodes"] == 50 and entries["n=50, J=2"]["inner_iterations"] == 2
    assert entries["n=11, J=10"]["n_episodes"] == 11 and entries["n=11, J=10"]["inner_iterations"] == 10
    assert len({spec.run_id for spec in specs}) == len(specs) == 10
    # the J > 1 cells twice: the equations, and the original's float32 limit on the start of a step
    limited = entries["n=11, J=2, float32 start"]
    assert limited["inner_iterations"] == 2 and limited["max_start_log_divergence"] == pytest.approx(44.3614195)
    assert "max_start_log_divergence" not in entries["n=11, J=2"] and "max_start_log_divergence" not in entries["n=11, J=1"]
    power, _ = studies.expand(studies.get("fig5.8"), "smoke", seeds=[0])
    assert sorted(spec.entry["power"] for spec in power) == [0.1, 0.5, 1.0, 2.0, 4.0]


def test_a_study_runs_in_parts_by_setting(tmp_path: Path) -> None:
    fig = studies.get("fig5.7")
    first = ["n=50, J=1", "n=11, J=1"]
    specs, _ = studies.expand(fig, "reduced", algos=["po2pe", "pois"], seeds=[0, 3], settings=first)
    assert sorted({spec.setting for spec in specs}) == sorted(first) and len(specs) == 2 * 2 * 2
    assert {spec.max_iterations for spec in specs} == {1000}
    rest, _ = studies.expand(fig, "reduced", algos=["po2pe", "pois"], seeds=[0, 3])
    assert {spec.run_id for spec in specs} < {spec.run_id for spec in rest}  # the same runs as the whole study's
    with pytest.raises(ValueError, match=r"settings of fig5.7 must be one of .*'n=50, J=1'.*got 'n=50'"):
        studies.expand(fig, "reduced", settings=["n=50"])
    with pytest.raises(ValueError, match=r"settings: 'n=50, J=2' of fig5.7 runs only \['po2pe'\]"):
        studies.expand(fig, "reduced", algos=["pois"], settings=["n=50, J=2"])
    out = tmp_path / "fig5.7"
    assert cli.main(["run", "fig5.7", "--budget", "smoke", "--settings", "J=1", "--out", str(out)]) == 2
    assert not out.exists()  # refused before any folder is made


def test_bad_input_is_refused_before_any_work(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="budget"):
        studies.expand(studies.get("fig5.1"), "huge")
    with pytest.raises(ValueError, match="tasks"):
        studies.expand(studies.get("fig5.1"), "smoke", tasks=["NoSuchTask-v0"])
    with pytest.raises(ValueError, match="algorithm"):
        studies.expand(studies.get("fig5.1"), "smoke", algos=["no_such_algorithm"])
    with pytest.raises(ValueError, match="study"):
        studies.get("fig9.9")
    assert cli.main(["run", "grid", "--algos", "po2pe", "--budget", "smoke", "--out", str(tmp_path)]) == 2
    assert cli.main(["report", str(tmp_path / "nothing")]) == 2
    with pytest.raises(ValueError, match="retries"):
        execution.run([], tmp_path, retries=-1)


def test_unavailable_algorithms_are_listed_not_run() -> None:
    specs, unavailable = studies.expand(studies.get("fig5.1"), "smoke")
    has_pois = hasattr(sb3_po2pe, "POIS") and (ZOO_DIR / "pois.yml").is_file()
    assert ("pois" in {spec.algorithm for spec in specs}) is has_pois
    assert any(cell.algorithm == "pois" for cell in unavailable) is not has_pois
    if not has_pois:
        assert "POIS" in algorithms.unavailable_reason("pois") or "pois.yml" in algorithms.unavailable_reason("pois")
    assert algorithms.unavailable_reason("po2pe", "RllabCartPole-v0") is None


def test_pois_runs_the_moment_its_class_and_file_exist(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from rl_zoo3.utils import ALGOS

    from benchmarks.compare import training

    zoo = tmp_path / "zoo_hyperparams"
    shutil.copytree(ZOO_DIR, zoo)
    if not (zoo / "pois.yml").is_file():  # a stand-in until POIS's file lands: PO²PE's tables
        shutil.copy(zoo / "po2pe.yml", zoo / "pois.yml")
    monkeypatch.setenv("SB3_PO2PE_ZOO_HYPERPARAMS", str(zoo))
    if not hasattr(sb3_po2pe, "POIS"):  # a stand-in until the class lands
        monkeypatch.setattr(sb3_po2pe, "POIS", sb3_po2pe.PO2PE, raising=False)
    registered = "pois" in ALGOS
    try:
        specs, unavailable = studies.expand(studies.get("fig5.1"), "smoke", algos=["pois"], seeds=[0])
        assert not unavailable and [spec.conf_name for spec in specs] == ["pois.yml"]
        result = training.train(specs[0])
        assert ALGOS["pois"] is sb3_po2pe.POIS
        assert result.info["iterations"] == 2 and len(result.episodes) == 10  # 2 batches of 5 episodes (smoke)
    finally:
        if not registered:
            ALGOS.pop("pois", None)


def _po2pe_tasks() -> list[str]:
    with open(ZOO_DIR / "po2pe.yml") as file_handler:
        return [key for key in yaml.safe_load(file_handler) if key != "default"]


def test_the_thesis_figures_use_the_episodic_trpo() -> None:
    for name in ("fig5.1", "fig5.2", "fig5.3", "fig5.4", "fig5.7"):
        assert studies.get(name).algorithms == ("po2pe", "pois", "trpo_episodes")
    specs, unavailable = studies.expand(studies.get("fig5.1"), "short", algos=["trpo_episodes", "trpo"])
    assert not unavailable
    episodic = [spec for spec in specs if spec.algorithm == "trpo_episodes"]
    assert len(episodic) == 5 and all(spec.zoo_algo == "trpo_episodes" for spec in episodic)
    entry = episodic[0].entry
    assert (episodic[0].max_iterations, entry["n_episodes"], entry["target_kl"]) == (50, 100, 0.01)  # 10 % of Table B.1
    # the Cartpole's native vector env of 100 (the batches the same in law as with one env: the first n to begin)
    assert (entry["gamma"], entry["gae_lambda"], entry["n_envs"]) == (1.0, 1.0, 100)
    fixed = [spec for spec in specs if spec.algorithm == "trpo"]  # the fixed-step variant stays available
    # its rollout of 50,000 steps as 10 fragments of 5,000 on the native env: the same samples an update
    assert fixed and (fixed[0].entry["n_envs"], fixed[0].entry["n_steps"]) == (10, 5_000)
    small, _ = studies.expand(studies.get("fig5.7"), "short", algos=["trpo_episodes"], seeds=[0])
    by_setting = {spec.setting: spec for spec in small}
    assert sorted(by_setting) == ["n=11, J=1", "n=50, J=1"]  # J = 2, 10 are PO²PE's only
    assert by_setting["n=50, J=1"].conf_name == "trpo_episodes_cartpole_n50.yml"
    assert (by_setting["n=50, J=1"].entry["n_episodes"], by_setting["n=50, J=1"].max_iterations) == (50, 100)
    assert (by_setting["n=11, J=1"].entry["n_episodes"], by_setting["n=11, J=1"].entry["target_kl"]) == (11, 0.001)
    assert by_setting["n=11, J=1"].max_iterations == 500
    smoke, _ = studies.expand(studies.get("fig5.1"), "smoke", algos=["trpo_episodes"])
    assert smoke[0].entry["n_episodes"] == 5 and smoke[0].max_iterations == 2


def _zoo_ppo_entries() -> dict:
    import rl_zoo3

    with open(Path(rl_zoo3.__file__).parent / "hyperparams" / "ppo.yml") as file_handler:
        return yaml.safe_load(file_handler)


def test_ppo_file_is_the_zoos_tuned_entries_with_the_stated_departures() -> None:
    zoo = _zoo_ppo_entries()
    text = (ZOO_DIR / "ppo.yml").read_text()
    with open(ZOO_DIR / "ppo.yml") as file_handler:
        entries = yaml.safe_load(file_handler)
    checked = ("gamma", "learning_rate", "ent_coef", "clip_range", "n_epochs", "gae_lambda", "max_grad_norm", "vf_coef")
    for task, entry in entries.items():
        comment = " ".join(line for line in text.split(f"\n{task}:")[0].splitlines()[-4:] if line.startswith("#"))
        source = comment.split("zoo: ")[1].split(" ")[0]  # the zoo's key named in the comment
        original = zoo[source]
        assert {k: entry[k] for k in checked if k in original} == {k: original[k] for k in checked if k in original}
        assert not set(checked) - set(original) & set(entry), f"{task}: a value the zoo's {source} does not set"
        zoo_envs = int(original.get("n_envs", 1))
        assert entry["n_steps"] == original["n_steps"] * zoo_envs and entry["n_envs"] == 1
        assert entry["batch_size"] == min(original["batch_size"], entry["n_steps"])
        assert "use_sde" not in entry and "normalize" not in entry


@pytest.mark.parametrize("filename", ["trpo_modern.yml", "ars.yml", "ppo.yml"])
def test_modern_peers_files_hold_the_issue_settings(filename: str) -> None:
    with open(ZOO_DIR / filename) as file_handler:
        entries = yaml.safe_load(file_handler)
    with open(ZOO_DIR / "po2pe.yml") as file_handler:
        po2pe = yaml.safe_load(file_handler)
    assert sorted(entries) == sorted(_po2pe_tasks())  # one entry per task of the package
    for task, entry in entries.items():
        assert entry.get("env_kwargs") == po2pe[task].get("env_kwargs")
        assert entry["n_envs"] == 1 and "normalize" not in entry
        if filename == "ppo.yml":
            assert entry["policy"] == "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
            kwargs = eval(entry["policy_kwargs"])
            assert kwargs["log_std_init"] == eval(po2pe[task]["policy_kwargs"])["log_std_init"]
            assert kwargs["net_arch"] == {"pi": [], "vf": [64, 64]}
            assert entry["batch_size"] <= entry["n_steps"]
        elif filename == "trpo_modern.yml":
            assert entry["policy"] == "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
            kwargs = eval(entry["policy_kwargs"])
            assert kwargs["log_std_init"] == eval(po2pe[task]["policy_kwargs"])["log_std_init"]
            assert kwargs["net_arch"] == {"pi": [], "vf": [64, 64]}
            assert (entry["n_steps"], entry["gamma"], entry["gae_lambda"], entry["target_kl"]) == (5000, 0.99, 0.95, 0.01)
            assert entry["n_steps"] % entry["batch_size"] == 0
        else:
            assert entry["policy"] == "LinearPolicy" and eval(entry["policy_kwargs"]) == {"with_bias": False}
            assert entry["n_delta"] == (1 if "Swimmer" in task else 2)
            assert (entry["delta_std"], entry["learning_rate"]) == (0.02, 0.02)


# -------------------------------------------------------------------------------------------------
# Original logs
# -------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "name, expected",
    [
        ("[optimalis,-1,pen]RLLAB.CARTPOLE_delta=0.75_seed=0_1620283297.84.csv", ("po2pe", "RllabCartPole-v0", "", 0)),
        ("[alpha^1,pen,0.75]RLLAB.CARTPOLE_delta=0.75_seed=11_1620325225.06.csv", ("po2pe", "RllabCartPole-v0", "", 11)),
        ("[optimalis,50,2]RLLAB.CARTPOLE_delta=0.75_seed=3_1621696047.0.csv", ("po2pe", "RllabCartPole-v0", "n=50,J=2", 3)),
        ("[pois,-1]RLLAB.CARTPOLE_delta=0.4_seed=42_1621583490.48.csv", ("pois", "RllabCartPole-v0", "", 42)),
        ("[pois,learnable]RLLAB.CARTPOLE_delta=0.4_seed=0_1621512862.8.csv", ("pois", "RllabCartPole-v0", "learnable_std", 0)),
        ("[pois,11]RLLAB.CARTPOLE_delta=0.4_seed=0_1621849499.0.csv", ("pois", "RllabCartPole-v0", "n=11,J=1", 0)),
        ("RLLAB.CARTPOLE_maxkl=0.01_seed=87_1621787127.66.csv", ("trpo", "RllabCartPole-v0", "", 87)),
        ("[optimalis,-0.6,pen]RLLAB.SWIMMER_delta=0.99_seed=0_1622017395.7.csv", ("po2pe", "RllabSwimmer-v5", "", 0)),
        ("[optimalis,-1,pen]RLLAB.CARTPOLE_delta=0.9_seed=0_1620283297.8.csv", ("po2pe", "RllabCartPole-v0", "delta=0.9", 0)),
    ],
)
def test_original_run_names(name: str, expected: tuple) -> None:
    meta = original_logs.parse_name(name)
    assert meta is not None
    assert (meta["algorithm"], meta["task"], meta["setting"], meta["seed"]) == expected


def test_original_trpo_logs_are_overlaid_on_either_trpo(tmp_path: Path) -> None:
    logs = tmp_path / "checkpoints.csv"
    rows = [("trpo", 0, 1, 73.9), ("trpo", 3, 1, 77.8), ("po2pe", 0, 1, 80.0)]
    pd.DataFrame(
        {
            "task": "RllabCartPole-v0",
            "algorithm": [r[0] for r in rows],
            "seed": [r[1] for r in rows],
            "iteration": [r[2] for r in rows],
            "episodes": 100,
            "timesteps": 900,
            "batch_return_mean": [r[3] for r in rows],
            "source_path": "x.csv",
        }
    ).to_csv(logs, index=False)
    for algorithms_of_study in (["po2pe", "trpo_episodes"], ["po2pe", "trpo", "trpo_episodes"], ["pois"]):
        out = tmp_path / "_".join(algorithms_of_study)
        out.mkdir()
        record = {
            "study": "fig5.1",
            "title": "Cartpole",
            "budget": "short",
            "command": "run",
            "algorithms": algorithms_of_study,
            "tasks": ["RllabCartPole-v0"],
            "settings": ["zoo"],
            "seeds": [0, 3],
            "runs": [],
        }
        (out / "study.json").write_text(json.dumps(record))
        overlay = original_logs.for_study(out, logs)
        if algorithms_of_study == ["pois"]:
            assert overlay is None or not len(overlay)
            continue
        assert overlay is not None
        trpo_columns = [name for name in algorithms_of_study if name.startswith("trpo")]
        for name in trpo_columns:  # the original TRPO's two seeds under each TRPO column of the study
            assert sorted(overlay.loc[overlay["algorithm"] == name, "seed"]) == [0, 3]
        assert overlay.loc[overlay["algorithm"] == "po2pe", "batch_return_mean"].tolist() == [80.0]
        assert set(overlay["algorithm"]) == {"po2pe", *trpo_columns} and set(overlay["source"]) == {"original"}


def test_original_logs_from_a_checkout(tmp_path: Path) -> None:
    folder = tmp_path / "baselines" / "optimalMis" / "experiments" / "cartpole" / "trpo"
    folder.mkdir(parents=True)
    frame = pd.DataFrame(
        {"EpRewMean": [10.0, 20.0], "TimestepsSoFar": [500, 1000], "Iteration": [0, 1], "EpisodesSoFar": [50, 90]}
    )
    frame.to_csv(folder / "RLLAB.CARTPOLE_maxkl=0.01_seed=3_1.5.csv", index=False)
    (folder / "notes.csv").write_text("a,b\n1,2\n")  # not a run: ignored
    rows = original_logs.load(tmp_path)
    assert rows["iteration"].tolist() == [1, 2]  # counted from 1 like ours
    assert rows["batch_return_mean"].tolist() == [10.0, 20.0] and rows["episodes"].tolist() == [50, 90]
    assert set(rows["algorithm"]) == {"trpo"} and set(rows["seed"]) == {3}
    assert rows["source_path"].iloc[0].endswith("trpo/RLLAB.CARTPOLE_maxkl=0.01_seed=3_1.5.csv")
    with pytest.raises(ValueError, match="original logs"):
        original_logs.load(tmp_path / "missing")


def test_original_trpo_logs_without_an_iteration_column_count_their_rows_from_1(tmp_path: Path) -> None:
    # the authors' TRPO csvs (baselines' logger) have these columns and no Iteration: one row per iteration
    folder = tmp_path / "cartpole" / "trpo"
    folder.mkdir(parents=True)
    header = "EpLenMean,Step_size,meankl,EpThisIter,TimeElapsed,DiscEpRewMean,EpisodesSoFar,EpRewMean,TimestepsSoFar"
    lines = [header, "8.4,1.0,0.0095,100,8.3,2.0,100,73.9,839", "9.9,1.0,0.0092,100,14.7,1.9,200,89.1,1831"]
    (folder / "RLLAB.CARTPOLE_maxkl=0.01_seed=0_1621769460.44.csv").write_text("\n".join(lines) + "\n")
    rows = original_logs.load(tmp_path)
    assert rows["iteration"].tolist() == [1, 2]
    assert rows["episodes"].tolist() == [100, 200] and rows["timesteps"].tolist() == [839, 1831]
    assert rows["batch_return_mean"].tolist() == [73.9, 89.1]
    assert set(rows["algorithm"]) == {"trpo"} and set(rows["seed"]) == {0}


# -------------------------------------------------------------------------------------------------
# Report from a fixed results folder
# -------------------------------------------------------------------------------------------------
def _fixed_study(out: Path) -> None:
    """Two algorithms, two seeds, 300 episodes of 50 steps each: returns ramp up at known rates."""
    runs = []
    for algorithm, slope in (("po2pe", 10.0), ("trpo", 5.0)):
        for seed in (0, 1):
            spec = _spec(study="fig5.1", budget="short", algorithm=algorithm, zoo_algo=algorithm, seed=seed)
            episode = np.arange(1, 301)
            returns = slope * episode + 100.0 * seed
            episodes = pd.DataFrame(
                {"episode": episode, "timesteps": 50 * episode, "return": returns, "length": 50, "wall_time": episode * 0.01}
            )
            iterations = pd.DataFrame(
                {"iteration": [1, 2, 3], "timesteps": [5000, 10000, 15000], "wall_time": [1.0, 2.0, 3.0]}
            )
            info = {"wall_time": 3.0, "train_time": 3.0, "num_timesteps": 15000, "iterations": 3, "episodes": 300}
            results.write_run(out, spec, execution_result(episodes, iterations, info), attempts=1)
            runs.append(spec.run_id)
    record = {
        "study": "fig5.1",
        "title": "fixed",
        "figure": "Figure 5.1",
        "budget": "short",
        "x_axis": "episodes",
        "command": "python -m benchmarks.compare run fig5.1 --budget short --out /somewhere",
        "algorithms": ["po2pe", "trpo"],
        "tasks": ["RllabCartPole-v0"],
        "settings": ["zoo"],
        "seeds": [0, 1],
        "equal_timesteps": None,
        "machine": "test machine",
        "runs": [*runs, "trpo__RllabCartPole-v0__zoo__seed2"],  # one never finished: reported
        "unavailable": [],
    }
    (out / "study.json").write_text(json.dumps(record))


def execution_result(episodes: pd.DataFrame, iterations: pd.DataFrame, info: dict) -> "object":
    from benchmarks.compare.training import RunResult

    return RunResult(episodes, iterations, info, "log", "conf")


def test_report_from_a_fixed_results_folder(tmp_path: Path) -> None:
    out = tmp_path / "study"
    out.mkdir()
    _fixed_study(out)
    logs = tmp_path / "checkpoints.csv"
    pd.DataFrame(
        {
            "task": "RllabCartPole-v0",
            "algorithm": "po2pe",
            "seed": [0, 0, 1, 1],
            "iteration": [1, 3, 1, 3],
            "episodes": [100, 300, 100, 300],
            "timesteps": [5000, 15000, 5000, 15000],
            "batch_return_mean": [400.0, 2500.0, 500.0, 2600.0],
            "source_path": "x.csv",
        }
    ).to_csv(logs, index=False)
    folder = report.report(out, original_path=logs, into=tmp_path / "report")
    pngs = sorted(path.name for path in folder.glob("*.png"))
    assert pngs == ["fig5.1_RllabCartPole-v0.png", "fig5.1_RllabCartPole-v0_steps.png"]
    assert (folder / pngs[0]).stat().st_size > 10_000

    final = pd.read_csv(folder / "final_return.csv").set_index("algorithm")
    # final return of a run: mean of its last 100 episodes (201..300): slope * 250.5 + 100 * seed
    assert final.loc["po2pe", "mean"] == pytest.approx(10 * 250.5 + 50)
    assert final.loc["trpo", "mean"] == pytest.approx(5 * 250.5 + 50)
    # two seeds 100 apart: the percentile bootstrap of their mean spans [mean - 50, mean + 50]
    assert final.loc["po2pe", "low"] == pytest.approx(final.loc["po2pe", "mean"] - 50)
    assert final.loc["po2pe", "width"] == pytest.approx(100) and final.loc["trpo", "width_ratio"] == pytest.approx(1.0)

    steps = pd.read_csv(folder / "steps_to_threshold.csv")
    row = steps[steps["threshold"] == 2500].iloc[0]
    # rolling-100 mean at episode e (e >= 100): slope * (e - 49.5) + 100 * seed; po2pe reaches 2500 at e = 300 (seed 0)
    # and e = 290 (seed 1); trpo never does (counted at its 15 000 steps): the ratio is an upper bound
    assert row["reference_steps"] == pytest.approx(50 * (300 + 290) / 2)
    assert (row["peer"], row["peer_reached"], row["bound"]) == ("trpo", "0/2", "<")
    assert row["ratio"] == pytest.approx(row["reference_steps"] / 15000)

    aggregate = pd.read_csv(folder / "aggregate.csv").set_index("algorithm")
    first = np.mean([10 * 50.5, 10 * 50.5 + 100, 5 * 50.5, 5 * 50.5 + 100])  # mean of the first 100 episodes
    best = 10 * 250.5 + 100
    assert aggregate.loc["po2pe", "iqm"] == pytest.approx((10 * 250.5 + 50 - first) / (best - first))

    text = (folder / "summary.md").read_text()
    assert "--out runs/fig5.1" in text and "1 not finished" in text and "test machine" in text
    assert "Original logs" in text and "PO²PE 2 seeds" in text
    assert "(fig5.1_RllabCartPole-v0.png)" in text


def test_results_md_section_is_regenerated_between_its_markers(tmp_path: Path) -> None:
    published = tmp_path / "studies" / "fig5.1"
    published.mkdir(parents=True)
    (published / "summary.md").write_text("### fig5.1\n\n![a](fig5.1_RllabCartPole-v0.png)\n")
    results_md = tmp_path / "RESULTS.md"
    results_md.write_text("# Benchmark results\n\n## Throughput\n\nkeep me\n")
    report.update_results_md(results_md, tmp_path / "studies")
    once = results_md.read_text()
    assert once.startswith("# Benchmark results\n\n## Throughput\n\nkeep me\n")
    assert "(studies/fig5.1/fig5.1_RllabCartPole-v0.png)" in once
    results_md.write_text(once + "\n## Later section\n")
    report.update_results_md(results_md, tmp_path / "studies")
    assert results_md.read_text() == once + "\n## Later section\n"
    assert results_md.read_text().count(report.BEGIN) == 1


# -------------------------------------------------------------------------------------------------
# Ray: the smoke study end to end, resuming, failed and killed runs
# -------------------------------------------------------------------------------------------------
class KillWorkerOnce(BaseCallback):
    """Kills its own process (as the OOM killer or a lost node would) the first time a run starts."""

    def __init__(self, marker: str):
        super().__init__()
        self.marker = marker

    def _on_training_start(self) -> None:
        if not os.path.exists(self.marker):
            Path(self.marker).write_text("killed once")
            os.kill(os.getpid(), signal.SIGKILL)

    def _on_step(self) -> bool:
        return True


@pytest.fixture(scope="module")
def local_ray() -> object:
    ray = pytest.importorskip("ray")
    path = os.pathsep.join([str(Path(__file__).parent), str(ROOT), os.environ.get("PYTHONPATH", "")])
    environment = {"env_vars": {"PYTHONPATH": path}}
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False, runtime_env=environment)
    yield ray
    ray.shutdown()


def test_smoke_study_end_to_end_through_ray(local_ray: object, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "peers"
    assert cli.main(["run", "peers", "--budget", "smoke", "--out", str(out), "--poll", "5"]) == 0
    finished = results.finished_runs(out)
    assert sorted(finished) == sorted(
        f"{a}__RllabCartPole-v0__zoo__seed{s}" for a in ("po2pe", "po2pe_fast", "trpo_modern", "ars", "ppo") for s in (0, 3)
    )
    iterations = pd.read_csv(out / "iterations.csv")
    assert list(iterations.columns) == results.ITERATION_COLUMNS
    for _, run in iterations.groupby(["algorithm", "seed"]):
        assert run["timesteps"].is_monotonic_increasing and run["timesteps"].iloc[-1] >= 2000
        assert run["iteration"].tolist() == list(range(1, len(run) + 1))
    episodes = pd.read_csv(out / "episodes.csv.gz")
    runs = episodes.groupby(["algorithm", "seed"])
    lengths, ends = runs["length"].sum(), runs["timesteps"].max()
    last_iteration = iterations.groupby(["algorithm", "seed"])["timesteps"].max()
    episodic = lengths.index.get_level_values("algorithm").isin(["po2pe", "po2pe_fast"])
    # one environment (the Monitor's episodes): every step is in an episode; PO²PE on the Cartpole's native vector
    # env: the batches' episodes, the last one at the steps the run consumed (discarded episodes included)
    assert (lengths[~episodic] == ends[~episodic]).all()
    assert (lengths[episodic] <= ends[episodic]).all() and (ends[episodic] == last_iteration[episodic]).all()
    assert episodes["return"].notna().all() and (episodes["length"] <= 500).all()
    record = json.loads((out / "study.json").read_text())
    assert record["unavailable"] == []
    progress = capsys.readouterr().err
    assert "10/10 done" in progress and "ETA" in progress

    # resuming: nothing is redone
    stamps = {run_id: (results.run_folder(out, run_id) / "info.json").stat().st_mtime_ns for run_id in finished}
    assert cli.main(["run", "peers", "--budget", "smoke", "--out", str(out)]) == 0
    assert "10 runs already finished" in capsys.readouterr().err
    assert stamps == {run_id: (results.run_folder(out, run_id) / "info.json").stat().st_mtime_ns for run_id in finished}
    # an interrupted study (a run missing) restarts where it stopped
    lost = "ars__RllabCartPole-v0__zoo__seed3"
    os.replace(results.run_folder(out, lost), tmp_path / "lost")
    assert cli.main(["run", "peers", "--budget", "smoke", "--out", str(out)]) == 0
    assert "9 runs already finished" in capsys.readouterr().err
    assert sorted(results.finished_runs(out)) == sorted(finished)
    # another budget into the same folder is refused
    assert cli.main(["run", "peers", "--budget", "short", "--out", str(out)]) == 2

    assert cli.main(["report", str(out)]) == 0
    assert (out / "report" / "peers_RllabCartPole-v0.png").is_file()
    assert len(pd.read_csv(out / "report" / "final_return.csv")) == 5
    text = (out / "report" / "summary.md").read_text()
    assert "other settings" not in text and "outside the grid" not in text
    # a run whose settings changed since, and one outside the last command's grid, are said to be in the tables
    record = json.loads((out / "study.json").read_text())
    record["fingerprints"][lost] = "0" * 16
    record["runs"].remove("po2pe__RllabCartPole-v0__zoo__seed0")
    (out / "study.json").write_text(json.dumps(record))
    assert cli.main(["report", str(out)]) == 0
    text = (out / "report" / "summary.md").read_text()
    assert "1 runs were made with other settings** than the study's at its last `run` (zoo file or budget" in text
    assert lost in text and "1 runs of the folder are outside the grid" in text


def test_new_algorithms_run_on_every_task_at_the_smoke_budget(local_ray: object, tmp_path: Path) -> None:
    """ppo on the six tasks of peers, trpo_episodes on the six tasks (a grid of its own entries) and fig5.7's settings."""
    six = list(studies.RLLAB_TASKS)
    commands = {
        "peers": ["run", "peers", "--budget", "smoke", "--algos", "ppo", "--tasks", *six, "--seeds", "0"],
        "grid": ["run", "grid", "--budget", "smoke", "--algos", "trpo_episodes", "--tasks", *six, "--seeds", "0"],
        "fig5.7": ["run", "fig5.7", "--budget", "smoke", "--algos", "trpo_episodes", "--seeds", "0"],
    }
    for name, arguments in commands.items():
        out = tmp_path / name
        assert cli.main([*arguments, "--out", str(out), "--poll", "30"]) == 0, name
        iterations = pd.read_csv(out / "iterations.csv")
        episodes = pd.read_csv(out / "episodes.csv.gz")
        record = json.loads((out / "study.json").read_text())
        assert record["unavailable"] == []
        if name == "fig5.7":
            assert sorted(results.finished_runs(out)) == sorted(
                f"trpo_episodes__RllabCartPole-v0__n={n}_J=1__seed0" for n in (11, 50)
            )
            # two batches of 5 complete episodes each (the smoke batches), no episode beyond them
            assert (episodes.groupby("setting").size() == 10).all() and (iterations.groupby("setting").size() == 2).all()
            continue
        algorithm = "ppo" if name == "peers" else "trpo_episodes"
        assert sorted(results.finished_runs(out)) == sorted(f"{algorithm}__{task}__zoo__seed0" for task in six)
        assert set(iterations["task"]) == set(six) and episodes["return"].notna().all()
        assert (episodes["length"] <= 500).all()
        if algorithm == "trpo_episodes":  # every iteration is a batch of exactly 5 complete episodes
            per_run = episodes.groupby("task").size() / iterations.groupby("task").size()
            assert (per_run == 5).all(), per_run


def test_failed_and_killed_runs_are_reported_and_retried(local_ray: object, tmp_path: Path) -> None:
    (spec,) = studies.expand(studies.get("fig5.1"), "smoke", algos=["po2pe"], seeds=[0])[0]
    marker = tmp_path / "killed"
    callback = [{f"{Path(__file__).stem}.KillWorkerOnce": {"marker": str(marker)}}, *spec.entry["callback"]]
    killed = replace(spec, seed=1, entry={**spec.entry, "callback": callback})
    failing = replace(spec, seed=2, entry={**spec.entry, "n_episodes": 0})  # PO2PE refuses it: every attempt fails
    out = tmp_path / "study"
    out.mkdir()
    outcome = execution.run([killed, failing], out, retries=1, poll=5, stream=sys.stderr)
    assert marker.is_file()
    assert outcome.finished == [killed.run_id] and outcome.attempts == {killed.run_id: 2}
    assert list(outcome.failed) == [failing.run_id] and "n_episodes" in outcome.failed[failing.run_id]
    failures = results.read_failures(out)
    assert [(f["run_id"], f["attempt"]) for f in failures if f["run_id"] == failing.run_id] == [
        (failing.run_id, 1),
        (failing.run_id, 2),
    ]
    (crash,) = [f for f in failures if f["run_id"] == killed.run_id]
    assert crash["attempt"] == 1 and "Worker" in crash["error"]  # the worker died: Ray's WorkerCrashedError
    assert json.loads((results.run_folder(out, killed.run_id) / "info.json").read_text())["attempts"] == 2
    assert failing.run_id not in results.finished_runs(out)  # never stored as finished: the next run retries it


# ------------------------------------------------------------------------------------ episodes of the batches
@pytest.mark.parametrize("n_envs", [1, 4])
def test_episodic_runs_record_the_batches_episodes_and_the_steps_they_consumed(tmp_path, n_envs):
    import gymnasium as gym
    from stable_baselines3.common.monitor import Monitor

    from benchmarks.compare import training
    from sb3_po2pe import PO2PE, make_vec_env

    if n_envs == 1:
        env = Monitor(gym.make("RllabCartPole-v0"), str(tmp_path / "0"))
    else:  # the native vector env, its Monitor file in tmp_path
        env = make_vec_env("RllabCartPole-v0", n_envs=n_envs, seed=0, monitor_dir=str(tmp_path))
    model = PO2PE("LinearPolicy", env, n_episodes=6, seed=0)
    recorder = training.IterationRecorder()
    model.learn(3000, callback=recorder)
    env.close()
    batches = recorder.batch_episodes()
    monitor = training.read_monitor(tmp_path, recorder.start_wall)
    assert len(batches) == 6 * len(recorder.rows) and batches["timesteps"].is_monotonic_increasing
    assert batches["timesteps"].iloc[-1] == model.num_timesteps == recorder.rows[-1][1]
    assert np.array_equal(batches["length"], np.concatenate([lengths for _, lengths in recorder.batches]))
    if n_envs == 1:  # one environment discards nothing: the batches' episodes are the Monitor's
        for column in ("episode", "timesteps", "length"):
            np.testing.assert_array_equal(batches[column], monitor[column])
        np.testing.assert_allclose(batches["return"], monitor["return"], atol=1e-6)
    else:  # the Monitor also holds the episodes begun after each batch's sixth, which the batches discard
        assert len(monitor) > len(batches) and monitor["length"].sum() <= model.num_timesteps


@pytest.mark.parametrize(
    "n_steps, expected", [(5000, 10), (50_000, 10), (4096, 8), (512, 4), (1000, 5), (128, 1), (32, 1), (8, 1), (257, 1)]
)
def test_fixed_rollout_envs_divide_the_rollout_into_fragments_of_at_least_the_minimum(n_steps: int, expected: int) -> None:
    n_envs = zoo_settings.fixed_rollout_envs(n_steps)
    assert n_envs == expected
    assert n_steps % n_envs == 0 and (n_envs == 1 or n_steps // n_envs >= zoo_settings.FIXED_ROLLOUT_MIN_STEPS)
    # no larger admissible number of environments was left out
    assert not [
        k
        for k in range(n_envs + 1, zoo_settings.FIXED_ROLLOUT_MAX_ENVS + 1)
        if n_steps % k == 0 and n_steps // k >= zoo_settings.FIXED_ROLLOUT_MIN_STEPS
    ]


def test_fixed_rollout_envs_refuses_a_non_positive_rollout() -> None:
    with pytest.raises(ValueError, match="n_steps"):
        zoo_settings.fixed_rollout_envs(0)


def test_peers_give_trpo_and_ppo_the_native_env_with_the_same_samples_an_update() -> None:
    specs, _ = studies.expand(studies.get("peers"), "short", seeds=[0])
    by_key = {(spec.algorithm, spec.task): spec for spec in specs}
    for (name, task), spec in by_key.items():
        original = zoo_settings.read_entry(
            algorithms.get(name).zoo_algo, task, algorithms.conf_path(name, algorithms.get(name).conf_name)
        )
        if name in ("trpo_modern", "ppo"):
            native = task != "RllabMountainCar-v0"  # the one task without a native vector env
            n_envs = zoo_settings.fixed_rollout_envs(original["n_steps"]) if native else 1
            assert (spec.entry["n_envs"], spec.entry["n_steps"] * spec.entry["n_envs"]) == (n_envs, original["n_steps"])
            assert spec.entry["batch_size"] == original["batch_size"] and spec.entry["gamma"] == original["gamma"]
        elif name in ("po2pe", "po2pe_fast"):  # at equal steps: one environment (no discarded episodes' steps)
            assert spec.entry.get("n_envs", 1) == 1 == original.get("n_envs", 1)
        elif name == "ars":  # one sub-environment per candidate's episode, where the task has a native vector env
            native = task != "RllabMountainCar-v0"
            assert spec.entry["n_envs"] == (2 * original["n_delta"] * original["n_eval_episodes"] if native else 1)
    assert by_key[("trpo_modern", "RllabHopper-v5")].entry["n_envs"] == 10
    assert by_key[("ppo", "RllabHopper-v5")].entry["n_envs"] == 4  # 512 steps: 4 fragments of 128
    assert by_key[("ppo", "RllabInvertedDoublePendulum-v5")].entry["n_envs"] == 1  # 128 steps: not cut
