"""
The RL Zoo integration (sb3_po2pe.zoo and zoo_hyperparams/): every entry of every zoo file trains
through the command line, and enjoy, record_video, the plotting scripts, continued training and
``-optimize`` run on logs produced here.

The command-line runs are subprocesses (``python -m sb3_po2pe.zoo``); the per-entry ones are started
together, two at a time, by the session fixture ``entry_runs``.
"""

import os
import subprocess
import sys
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
import yaml

pytest.importorskip("rl_zoo3")
pytest.importorskip("optuna")

import sb3_po2pe  # noqa: F401  (registers the package's tasks)
from sb3_po2pe import PO2PE, POIS
from sb3_po2pe.episodic_trpo import EpisodicTRPO
from sb3_po2pe.zoo import cli, conf_file, hyperparams_dir, is_registered, register
from sb3_po2pe.zoo.callbacks import StopTrainingOnMaxIterations
from sb3_po2pe.zoo.hyperparams_opt import (
    convert_po2pe_params,
    convert_pois_params,
    convert_trpo_episodes_params,
    sample_po2pe_params,
    sample_pois_params,
    sample_trpo_episodes_params,
)
from sb3_po2pe.zoo.paths import ENV_VAR
from sb3_po2pe.zoo.policies import LinearActorCriticPolicy

ZOO_DIR = Path(__file__).resolve().parents[1] / "zoo_hyperparams"
ZOO_FILES = sorted(ZOO_DIR.glob("*.yml"))
#: the task that trains the ``default:`` entry of a file
DEFAULT_ENV = "Pendulum-v1"
#: a task of Gymnasium's (always registered) for the enjoy / plot / optimize runs
PLAIN_ENV = "InvertedDoublePendulum-v5"
TIMEOUT = 300
#: the package's algorithms, whose batches are complete episodes
EPISODIC = ("po2pe", "pois", "trpo_episodes")


def _entries() -> list[tuple[str, str]]:
    entries = []
    for path in ZOO_FILES:
        with open(path) as file_handler:
            for key in yaml.safe_load(file_handler):
                entries.append((path.name, key))
    return entries


ENTRIES = _entries()


def _entry_id(entry: tuple[str, str]) -> str:
    return f"{entry[0]}:{entry[1]}"


def _load(filename: str) -> dict[str, Any]:
    with open(ZOO_DIR / filename) as file_handler:
        return yaml.safe_load(file_handler)


def _algo(filename: str) -> str:
    if filename.startswith("trpo_episodes"):
        return "trpo_episodes"
    return filename.split("_")[0].removesuffix(".yml")


def _env_id(key: str) -> str:
    return DEFAULT_ENV if key == "default" else key


def _registered(env_id: str) -> bool:
    return env_id in gym.envs.registry


def _skip_unless_registered(env_id: str) -> None:
    if not _registered(env_id):
        pytest.skip(f"{env_id} is not registered yet (sb3_po2pe.envs, written by the environments' developer)")


def _subprocess_env() -> dict[str, str]:
    env = dict(os.environ)
    env.update(MPLBACKEND="Agg", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", MUJOCO_GL=env.get("MUJOCO_GL", "egl"))
    # the checkout under test, whatever the installed (editable) package points at
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(Path(__file__).resolve().parents[1]), env.get("PYTHONPATH")) if p)
    return env


def run_zoo(*arguments: str, cwd: Path, module: str = "sb3_po2pe.zoo") -> subprocess.CompletedProcess:
    """Run ``python -m <module> <arguments>`` and return the finished process (stdout and stderr as text)."""
    return subprocess.run(
        [sys.executable, "-m", module, *arguments],
        cwd=cwd,
        env=_subprocess_env(),
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
    )


def assert_ok(process: subprocess.CompletedProcess) -> None:
    assert (
        process.returncode == 0
    ), f"{' '.join(process.args)}\n--- stdout\n{process.stdout[-4000:]}\n--- stderr\n{process.stderr[-4000:]}"


def _latest_run(log_folder: Path, algo: str, env_id: str) -> Path:
    runs = sorted((log_folder / algo).glob(f"{env_id}_[0-9]*"), key=lambda path: int(path.name.rsplit("_", 1)[1]))
    assert runs, f"no run of {algo} on {env_id} in {log_folder}"
    return runs[-1]


def _monitor(run_folder: Path) -> pd.DataFrame:
    files = sorted(run_folder.glob("*.monitor.csv"))
    assert files, f"no monitor file in {run_folder}"
    return pd.concat([pd.read_csv(path, skiprows=1) for path in files])


# -------------------------------------------------------------------------------------------------
# Every entry of every zoo file: one iteration through the command line
# -------------------------------------------------------------------------------------------------
def _entry_arguments(filename: str, key: str, log_folder: Path) -> list[str]:
    algo, env_id = _algo(filename), _env_id(key)
    arguments = ["train", "--algo", algo, "--env", env_id, "-conf", str(ZOO_DIR / filename), "-f", str(log_folder)]
    arguments += ["--seed", "0", "--eval-freq", "-1", "--num-threads", "1"]
    if algo in EPISODIC:
        # one batch of 2 episodes (a batch is never cut short: -n 1 stops after the first one)
        arguments += ["-n", "1", "-params", "n_episodes:2"]
        if algo == "po2pe" and key == "default":
            arguments.append("shift_return:True")  # Pendulum-v1's returns are negative (test_default_entry_...)
    elif algo == "ars":
        arguments += ["-n", "1"]  # one update: 2 × n_delta episodes
    else:
        n_envs = int(_load(filename)[key].get("n_envs", 1))
        arguments += ["-n", str(16 * n_envs), "-params", "n_steps:16", "batch_size:16"]
    return arguments


@pytest.fixture(scope="session")
def entry_runs(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, str], Any]:
    """Start the training runs of the selected entries, two at a time; each test waits for its own."""
    selected = {
        item.callspec.params["entry"]
        for item in request.session.items
        if hasattr(item, "callspec") and "entry" in item.callspec.params
    }
    root = tmp_path_factory.mktemp("entries")
    pool = ThreadPoolExecutor(max_workers=2)
    runs: dict[tuple[str, str], tuple[Path, Future | None]] = {}
    for entry in ENTRIES:
        filename, key = entry
        log_folder = root / f"{Path(filename).stem}__{key}"
        log_folder.mkdir()
        if entry in selected and _registered(_env_id(key)):
            runs[entry] = (log_folder, pool.submit(run_zoo, *_entry_arguments(filename, key, log_folder), cwd=log_folder))
        else:
            runs[entry] = (log_folder, None)
    yield runs
    pool.shutdown(wait=True, cancel_futures=True)


@pytest.mark.parametrize("entry", ENTRIES, ids=_entry_id)
def test_entry_trains_one_iteration(entry: tuple[str, str], entry_runs: dict) -> None:
    filename, key = entry
    env_id, algo = _env_id(key), _algo(filename)
    _skip_unless_registered(env_id)
    log_folder, future = entry_runs[entry]
    assert future is not None
    assert_ok(future.result(timeout=TIMEOUT))
    run_folder = log_folder / algo / f"{env_id}_1"
    assert (run_folder / f"{env_id}.zip").is_file()
    assert (run_folder / env_id / "config.yml").is_file()
    if algo in EPISODIC:
        episodes = _monitor(run_folder)
        assert len(episodes) == 2  # one batch of n_episodes = 2
        assert episodes["l"].max() <= 500
        if any(name in env_id for name in ("Swimmer", "HalfCheetah")):  # no termination: the horizon is reached
            assert (episodes["l"] == 500).all(), f"{env_id}: horizon {episodes['l'].tolist()}, expected 500"


def test_default_entry_refuses_negative_returns_at_the_first_episode(tmp_path: Path) -> None:
    # the default: entry keeps the class's shift_return=False; on a task with negative returns the run stops when
    # the first episode ends (Pendulum-v1: 200 steps), naming the zoo's way to pass shift_return
    arguments = ["train", "--algo", "po2pe", "--env", DEFAULT_ENV, "-f", str(tmp_path), "--seed", "0", "--eval-freq", "-1"]
    process = run_zoo(*arguments, "--num-threads", "1", cwd=tmp_path)
    assert process.returncode != 0
    assert "-params shift_return:True" in process.stderr
    assert _load("po2pe.yml")["default"]["shift_return"] is False


# -------------------------------------------------------------------------------------------------
# The files hold the thesis's tables
# -------------------------------------------------------------------------------------------------
def _log_std(entry: dict[str, Any]) -> float:
    from torch import nn  # noqa: F401  (the zoo evaluates policy_kwargs with nn in scope)

    return float(eval(entry["policy_kwargs"])["log_std_init"])


def _max_iterations(entry: dict[str, Any]) -> int | None:
    for callback in entry.get("callback", []):
        if isinstance(callback, dict) and "sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations" in callback:
            return int(callback["sb3_po2pe.zoo.callbacks.StopTrainingOnMaxIterations"]["max_iterations"])
    return None


# (file, key): (table, iterations, n, δ, shift_return, log-std, ε0)
PO2PE_TABLES = {
    ("po2pe.yml", "RllabCartPole-v0"): ("B.1", 500, 100, 0.75, False, -1.0, 1.0),
    ("po2pe.yml", "RllabInvertedDoublePendulum-v5"): ("B.2", 500, 100, 0.99, False, -1.0, 2.0),
    ("po2pe.yml", "InvertedDoublePendulum-v5"): ("B.2", 500, 100, 0.99, False, -1.0, 2.0),
    ("po2pe.yml", "RllabMountainCar-v0"): ("B.3", 500, 100, 0.9, True, -1.0, 2.0),
    ("po2pe.yml", "RllabSwimmer-v5"): ("B.4", 500, 100, 0.99, True, -1.0, 1.0),
    ("po2pe.yml", "Swimmer-v5"): ("B.4", 500, 100, 0.99, True, -1.0, 1.0),
    ("po2pe.yml", "RllabHopper-v5"): ("B.5", 500, 100, 0.99, False, -0.5, 1.0),
    ("po2pe.yml", "Hopper-v5"): ("B.5", 500, 100, 0.99, False, -0.5, 1.0),
    ("po2pe.yml", "RllabHalfCheetah-v5"): ("B.6", 500, 100, 0.7, True, -0.03, 1.0),
    ("po2pe.yml", "HalfCheetah-v5"): ("B.6", 500, 100, 0.7, True, -0.03, 1.0),
    ("po2pe_cartpole_n50.yml", "RllabCartPole-v0"): ("B.7", 1000, 50, 0.75, False, -1.0, 1.0),
    ("po2pe_cartpole_n11.yml", "RllabCartPole-v0"): ("B.8", 5000, 11, 0.75, False, -1.0, 1.0),
    ("po2pe_idp_power.yml", "RllabInvertedDoublePendulum-v5"): ("B.9", 500, 100, 0.99, False, -1.0, 2.0),
    ("po2pe_idp_power.yml", "InvertedDoublePendulum-v5"): ("B.9", 500, 100, 0.99, False, -1.0, 2.0),
    ("po2pe_idp_pdis.yml", "RllabInvertedDoublePendulum-v5"): ("B.10", 500, 100, 0.99, False, -1.0, 2.0),
    ("po2pe_idp_pdis.yml", "InvertedDoublePendulum-v5"): ("B.10", 500, 100, 0.99, True, -1.0, 2.0),  # v5: r_t < 0
}
# (file, key): (table, iterations, n, max KL, log-std)
TRPO_TABLES = {
    ("trpo.yml", "RllabCartPole-v0"): ("B.1", 500, 100, 0.01, -1.0),
    ("trpo.yml", "RllabInvertedDoublePendulum-v5"): ("B.2", 500, 100, 0.001, -1.0),
    ("trpo.yml", "InvertedDoublePendulum-v5"): ("B.2", 500, 100, 0.001, -1.0),
    ("trpo.yml", "RllabMountainCar-v0"): ("B.3", 500, 100, 0.01, -1.0),
    ("trpo.yml", "RllabSwimmer-v5"): ("B.4", 500, 100, 0.01, -1.0),
    ("trpo.yml", "Swimmer-v5"): ("B.4", 500, 100, 0.01, -1.0),
    ("trpo.yml", "RllabHopper-v5"): ("not in the thesis", 500, 100, 0.01, -0.5),
    ("trpo.yml", "Hopper-v5"): ("not in the thesis", 500, 100, 0.01, -0.5),
    ("trpo.yml", "RllabHalfCheetah-v5"): ("not in the thesis", 500, 100, 0.01, -0.03),
    ("trpo.yml", "HalfCheetah-v5"): ("not in the thesis", 500, 100, 0.01, -0.03),
    ("trpo_cartpole_n50.yml", "RllabCartPole-v0"): ("B.7", 1000, 50, 0.001, -1.0),
    ("trpo_cartpole_n11.yml", "RllabCartPole-v0"): ("B.8", 5000, 11, 0.001, -1.0),
}
# (file, key): (table, iterations, n, Max KL, log-std) of the episodic TRPO (sb3_po2pe.episodic_trpo.EpisodicTRPO)
TRPO_EPISODES_TABLES = {
    ("trpo_episodes.yml", "RllabCartPole-v0"): ("B.1", 500, 100, 0.01, -1.0),
    ("trpo_episodes.yml", "RllabInvertedDoublePendulum-v5"): ("B.2", 500, 100, 0.001, -1.0),
    ("trpo_episodes.yml", "InvertedDoublePendulum-v5"): ("B.2", 500, 100, 0.001, -1.0),
    ("trpo_episodes.yml", "RllabMountainCar-v0"): ("B.3", 500, 100, 0.01, -1.0),
    ("trpo_episodes.yml", "RllabSwimmer-v5"): ("B.4", 500, 100, 0.01, -1.0),
    ("trpo_episodes.yml", "Swimmer-v5"): ("B.4", 500, 100, 0.01, -1.0),
    ("trpo_episodes.yml", "RllabHopper-v5"): ("not in the thesis", 500, 100, 0.01, -0.5),
    ("trpo_episodes.yml", "Hopper-v5"): ("not in the thesis", 500, 100, 0.01, -0.5),
    ("trpo_episodes.yml", "RllabHalfCheetah-v5"): ("not in the thesis", 500, 100, 0.01, -0.03),
    ("trpo_episodes.yml", "HalfCheetah-v5"): ("not in the thesis", 500, 100, 0.01, -0.03),
    ("trpo_episodes_cartpole_n50.yml", "RllabCartPole-v0"): ("B.7", 1000, 50, 0.001, -1.0),
    ("trpo_episodes_cartpole_n11.yml", "RllabCartPole-v0"): ("B.8", 5000, 11, 0.001, -1.0),
}
# (file, key): (table, iterations, n, δ, log-std)
POIS_TABLES = {
    ("pois.yml", "RllabCartPole-v0"): ("B.1", 500, 100, 0.4, -1.0),
    ("pois.yml", "RllabInvertedDoublePendulum-v5"): ("B.2", 500, 100, 0.1, -1.0),
    ("pois.yml", "InvertedDoublePendulum-v5"): ("B.2", 500, 100, 0.1, -1.0),
    ("pois.yml", "RllabMountainCar-v0"): ("B.3", 500, 100, 0.9, -1.0),
    ("pois.yml", "RllabSwimmer-v5"): ("B.4", 500, 100, 0.8, -1.0),
    ("pois.yml", "Swimmer-v5"): ("B.4", 500, 100, 0.8, -1.0),
    ("pois.yml", "RllabHopper-v5"): ("B.5", 500, 100, 0.99, -0.5),
    ("pois.yml", "Hopper-v5"): ("B.5", 500, 100, 0.99, -0.5),
    ("pois.yml", "RllabHalfCheetah-v5"): ("B.6", 500, 100, 0.99, -0.03),
    ("pois.yml", "HalfCheetah-v5"): ("B.6", 500, 100, 0.99, -0.03),
    ("pois_cartpole_n50.yml", "RllabCartPole-v0"): ("B.7", 1000, 50, 0.4, -1.0),
    ("pois_cartpole_n11.yml", "RllabCartPole-v0"): ("B.8", 5000, 11, 0.4, -1.0),
}
HORIZON = 500


def _comment_above(filename: str, key: str) -> str:
    """The comment lines right above an entry."""
    lines = (ZOO_DIR / filename).read_text().split(f"\n{key}:")[0].splitlines()
    comment: list[str] = []
    for line in reversed(lines):
        if not line.startswith("#"):
            break
        comment.insert(0, line)
    return " ".join(comment)


def test_every_thesis_entry_is_checked() -> None:
    tables = set(PO2PE_TABLES) | set(POIS_TABLES) | set(TRPO_TABLES) | set(TRPO_EPISODES_TABLES)
    checked_files = {name for name, _ in tables}
    # the modern peers (tests/test_compare.py) and the beyond-the-thesis configuration (tests/test_step_rules.py)
    not_thesis = {"trpo_zoo_mlp.yml", "trpo_modern.yml", "ars.yml", "ppo.yml", "po2pe_fast.yml"}
    assert checked_files == {path.name for path in ZOO_FILES} - not_thesis
    thesis_entries = {entry for entry in ENTRIES if entry[0] in checked_files and entry[1] != "default"}
    assert thesis_entries == tables
    assert sorted(name for name, key in ENTRIES if key == "default") == ["po2pe.yml", "pois.yml"]
    # POIS runs the thesis's tasks under the same ids as PO²PE
    pois_ids = {key for name, key in POIS_TABLES if name == "pois.yml"}
    assert pois_ids == {key for name, key in PO2PE_TABLES if name == "po2pe.yml"}


@pytest.mark.parametrize("entry", sorted(PO2PE_TABLES), ids=_entry_id)
def test_po2pe_entry_holds_its_table(entry: tuple[str, str]) -> None:
    filename, key = entry
    table, iterations, n_episodes, delta, shift_return, log_std, step_size = PO2PE_TABLES[entry]
    values = _load(filename)[key]
    assert values["policy"] == "LinearPolicy"
    assert values["n_envs"] == 1
    assert values["n_episodes"] == n_episodes
    assert values["delta"] == delta
    assert values["shift_return"] is shift_return
    assert _log_std(values) == log_std
    assert values["step_size"] == step_size
    assert (values["capacity"], values["inner_iterations"], values["max_offline_iterations"]) == (1, 1, 10)
    assert values["penalization"] is True
    assert (values["alpha"], values["gamma"], values["power"]) == (2.0, 1.0, 1.0)
    assert values.get("estimator", "is") == ("pdis" if table == "B.10" else "is")  # B.10: IS method "pdis"
    assert float(values["n_timesteps"]) == iterations * n_episodes * HORIZON
    assert _max_iterations(values) == iterations
    if not key.startswith("Rllab"):
        assert values["env_kwargs"] == {"max_episode_steps": HORIZON}
    assert f"Table {table}" in _comment_above(filename, key)


@pytest.mark.parametrize("entry", sorted(POIS_TABLES), ids=_entry_id)
def test_pois_entry_holds_its_table(entry: tuple[str, str]) -> None:
    filename, key = entry
    table, iterations, n_episodes, delta, log_std = POIS_TABLES[entry]
    values = _load(filename)[key]
    assert values["policy"] == "LinearPolicy"
    assert values["n_envs"] == 1
    assert values["n_episodes"] == n_episodes
    assert values["delta"] == delta
    assert _log_std(values) == log_std
    assert values["max_offline_iterations"] == 10
    assert (values["bound"], values["line_search"]) == ("max-d2", "parabola")
    assert values["shift_return"] is False and values["gamma"] == 1.0
    assert float(values["n_timesteps"]) == iterations * n_episodes * HORIZON
    assert _max_iterations(values) == iterations
    if not key.startswith("Rllab"):
        assert values["env_kwargs"] == {"max_episode_steps": HORIZON}
    assert f"Table {table}" in _comment_above(filename, key)
    POIS(values["policy"], "Pendulum-v1", **{k: v for k, v in values.items() if k in POIS_KEYS})  # valid arguments


POIS_KEYS = ("n_episodes", "delta", "max_offline_iterations", "bound", "line_search", "shift_return", "gamma")


@pytest.mark.parametrize("entry", sorted(TRPO_TABLES), ids=_entry_id)
def test_trpo_entry_holds_its_table(entry: tuple[str, str]) -> None:
    filename, key = entry
    table, iterations, n_episodes, max_kl, log_std = TRPO_TABLES[entry]
    values = _load(filename)[key]
    assert values["policy"] == "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
    assert values["n_envs"] == 1
    assert values["n_steps"] == n_episodes * HORIZON
    assert values["n_steps"] % values["batch_size"] == 0
    assert values["target_kl"] == max_kl
    assert _log_std(values) == log_std
    assert float(values["n_timesteps"]) == iterations * n_episodes * HORIZON
    if not key.startswith("Rllab"):
        assert values["env_kwargs"] == {"max_episode_steps": HORIZON}
    assert (f"Table {table}" if table.startswith("B.") else "NOT from the thesis") in _comment_above(filename, key)


@pytest.mark.parametrize("entry", sorted(TRPO_EPISODES_TABLES), ids=_entry_id)
def test_trpo_episodes_entry_holds_its_table(entry: tuple[str, str]) -> None:
    filename, key = entry
    table, iterations, n_episodes, max_kl, log_std = TRPO_EPISODES_TABLES[entry]
    values = _load(filename)[key]
    assert values["policy"] == "sb3_po2pe.zoo.policies.LinearActorCriticPolicy"
    assert eval(values["policy_kwargs"]) == {"log_std_init": log_std, "net_arch": {"pi": [], "vf": [64, 64]}}
    assert (values["n_episodes"], values["target_kl"], values["n_envs"]) == (n_episodes, max_kl, 1)
    assert (values["gamma"], values["gae_lambda"], values["cg_max_steps"]) == (1.0, 1.0, 10)
    assert _max_iterations(values) == iterations
    assert float(values["n_timesteps"]) == iterations * n_episodes * HORIZON
    # the fixed-step column of the same table (trpo.yml, trpo_cartpole_n*.yml): the same TRPO but for the batches
    fixed_step = _load(filename.replace("trpo_episodes", "trpo"))[key]
    same = ("policy", "policy_kwargs", "target_kl", "gamma", "gae_lambda", "cg_max_steps", "batch_size", "env_kwargs")
    assert {k: values.get(k) for k in same} == {k: fixed_step.get(k) for k in same}
    assert fixed_step["n_steps"] == n_episodes * HORIZON
    assert (f"Table {table}" if table.startswith("B.") else "NOT from the thesis") in _comment_above(filename, key)


def test_zoo_mlp_entries_are_the_zoos_v4_settings() -> None:
    import rl_zoo3

    with open(Path(rl_zoo3.__file__).parent / "hyperparams" / "trpo.yml") as file_handler:
        zoo = yaml.safe_load(file_handler)
    ours = _load("trpo_zoo_mlp.yml")
    assert ours
    for key, values in ours.items():
        assert key.endswith("-v5")
        assert values == zoo[key.replace("-v5", "-v4")]


# -------------------------------------------------------------------------------------------------
# Plug-in
# -------------------------------------------------------------------------------------------------
def test_register_mutates_the_zoo_tables_in_place() -> None:
    import rl_zoo3
    import rl_zoo3.enjoy
    import rl_zoo3.exp_manager
    import rl_zoo3.hyperparams_opt
    import rl_zoo3.train

    register()
    register()  # idempotent
    assert is_registered()
    assert rl_zoo3.ALGOS is rl_zoo3.train.ALGOS is rl_zoo3.exp_manager.ALGOS is rl_zoo3.enjoy.ALGOS
    assert rl_zoo3.train.ALGOS["po2pe"] is PO2PE
    assert rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER["po2pe"] is sample_po2pe_params
    assert rl_zoo3.exp_manager.HYPERPARAMS_CONVERTER["po2pe"] is convert_po2pe_params
    assert rl_zoo3.enjoy.ALGOS["pois"] is POIS
    assert rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER["pois"] is sample_pois_params
    assert rl_zoo3.exp_manager.HYPERPARAMS_CONVERTER["pois"] is convert_pois_params
    assert is_registered(("pois",)) and not is_registered(("nonsense",))
    assert rl_zoo3.train.ALGOS["trpo_episodes"] is EpisodicTRPO
    assert rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER["trpo_episodes"] is sample_trpo_episodes_params
    assert "trpo" in rl_zoo3.ALGOS  # the zoo's own algorithms stay


def test_hyperparams_dir(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv(ENV_VAR, raising=False)
    assert hyperparams_dir() == ZOO_DIR
    assert conf_file("po2pe") == ZOO_DIR / "po2pe.yml"
    assert conf_file("po2pe_cartpole_n50.yml") == ZOO_DIR / "po2pe_cartpole_n50.yml"
    assert conf_file("ppo") == ZOO_DIR / "ppo.yml"
    assert conf_file("no_such_file") is None
    (tmp_path / "po2pe.yml").write_text("default: {}\n")
    monkeypatch.setenv(ENV_VAR, str(tmp_path))
    assert hyperparams_dir() == tmp_path


@pytest.mark.parametrize(
    "arguments, expected",
    [
        (["--algo", "po2pe", "--env", "Pendulum-v1"], "po2pe.yml"),  # the zoo ships no po2pe.yml
        (["--algo", "pois", "--env", "Pendulum-v1"], "pois.yml"),  # nor pois.yml
        (["--algo", "trpo", "--env", "InvertedDoublePendulum-v5"], "trpo.yml"),  # a task of ours
        (["--algo", "trpo", "--env", "CartPole-v1"], None),  # the zoo's tuned entry
        (["--algo", "ppo", "--env", "CartPole-v1"], None),  # no file of ours
        (["--algo", "po2pe", "-conf", "other.yml"], None),  # the user's choice
        (["--algo", "po2pe", "--conf-file=other.yml"], None),
    ],
)
def test_default_conf_file(arguments: list[str], expected: str | None) -> None:
    resolved = cli.resolve_conf_file(arguments)
    assert resolved == (None if expected is None else str(ZOO_DIR / expected))


def test_conf_file_bare_name_and_prepended_default(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.chdir(tmp_path)
    resolved = cli._with_conf_file(["--algo", "po2pe", "-conf", "po2pe_cartpole_n50.yml"])
    assert resolved == ["--algo", "po2pe", "-conf", str(ZOO_DIR / "po2pe_cartpole_n50.yml")]
    assert cli._with_conf_file(["--conf-file=po2pe_idp_power.yml"]) == [f"--conf-file={ZOO_DIR / 'po2pe_idp_power.yml'}"]
    (tmp_path / "mine.yml").write_text("default: {}\n")
    assert cli._with_conf_file(["-conf", "mine.yml"]) == ["-conf", "mine.yml"]  # a local file wins
    # the default comes first, so that anything the user wrote (even abbreviated) overrides it
    assert cli._with_conf_file(["--algo", "po2pe"]) == ["--conf-file", str(ZOO_DIR / "po2pe.yml"), "--algo", "po2pe"]
    assert cli._with_folder(["--algo", "po2pe"]) == ["--folder", "logs", "--algo", "po2pe"]
    assert cli._with_folder(["-f", "elsewhere"]) == ["-f", "elsewhere"]


def test_cli_usage(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture) -> None:
    monkeypatch.setattr(sys, "argv", list(sys.argv))  # main() sets sys.argv for the zoo's parser
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["--help"])
    assert exit_info.value.code == 0 and "train" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["nonsense"])
    assert exit_info.value.code == 2 and "unknown command" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["train", "--help"])
    assert exit_info.value.code == 0
    usage = capsys.readouterr().out
    assert "po2pe" in usage and "pois" in usage  # --algo choices


def test_sampler_and_converter() -> None:
    import optuna

    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    env = gym.make("Pendulum-v1")
    for _ in range(5):
        trial = study.ask()
        params = sample_po2pe_params(trial, n_actions=1, n_envs=1, additional_args={})
        assert set(params) == {"delta", "step_size", "n_episodes", "policy_kwargs", "power", "capacity"} | {
            "max_log_divergence",
            "step_search",
            "direction",
        }
        assert 0.4 <= params["delta"] < 1.0
        assert params == convert_po2pe_params(trial.params)  # what --trial-id loads
        assert trial.user_attrs["delta"] == params["delta"]
        PO2PE("LinearPolicy", env, shift_return=True, **params)  # valid hyper-parameters
        study.tell(trial, 0.0)
    for _ in range(5):
        trial = study.ask()
        params = sample_pois_params(trial, n_actions=1, n_envs=1, additional_args={})
        assert set(params) == {"delta", "n_episodes", "policy_kwargs", "max_offline_iterations"}
        assert 0.05 <= params["delta"] < 1.0
        assert params == convert_pois_params(trial.params)
        POIS("LinearPolicy", env, **params)
        study.tell(trial, 0.0)
    for _ in range(5):
        trial = study.ask()
        params = sample_trpo_episodes_params(trial, n_actions=1, n_envs=1, additional_args={})
        assert set(params) == {"target_kl", "n_episodes", "gae_lambda", "policy_kwargs"}
        assert 1e-3 <= params["target_kl"] <= 0.1
        assert params == convert_trpo_episodes_params(trial.params)
        EpisodicTRPO("LinearActorCriticPolicy", env, **params)
        study.tell(trial, 0.0)


# -------------------------------------------------------------------------------------------------
# Callback and TRPO policy of the zoo files
# -------------------------------------------------------------------------------------------------
def test_stop_training_on_max_iterations() -> None:
    from sb3_contrib import TRPO

    env = gym.make("Pendulum-v1")  # 200-step episodes
    model = PO2PE("LinearPolicy", env, n_episodes=1, shift_return=True, seed=0)
    model.learn(10**6, callback=StopTrainingOnMaxIterations(max_iterations=2))
    assert model._n_updates == 2
    assert model.num_timesteps == 2 * 200 + 1  # the first step of the third batch is counted, then dropped
    trpo = TRPO("MlpPolicy", env, n_steps=32, batch_size=32, seed=0)
    trpo.learn(10**6, callback=StopTrainingOnMaxIterations(max_iterations=3))
    assert trpo.num_timesteps == 3 * 32 + 1
    with pytest.raises(ValueError, match="max_iterations"):
        StopTrainingOnMaxIterations(max_iterations=0)


def test_linear_actor_critic_policy_keeps_its_std_fixed(tmp_path: Path) -> None:
    import torch as th
    from sb3_contrib import TRPO

    env = gym.make("Pendulum-v1")
    model = TRPO(LinearActorCriticPolicy, env, n_steps=64, batch_size=64, policy_kwargs=dict(log_std_init=-1.0), seed=0)
    policy = model.policy
    assert "log_std" not in dict(policy.named_parameters())
    assert policy.action_net.bias is None
    assert th.all(policy.action_net.weight == 0)
    model.learn(128)
    assert th.all(model.policy.log_std == -1.0)
    assert th.any(model.policy.action_net.weight != 0)  # the mean did move
    model.save(tmp_path / "trpo")
    loaded = TRPO.load(tmp_path / "trpo", env=env)
    assert "log_std" in dict(loaded.policy.named_buffers())
    assert th.equal(loaded.policy.action_net.weight, model.policy.action_net.weight)
    loaded.learn(64)
    learnable = TRPO(LinearActorCriticPolicy, env, n_steps=64, batch_size=64, policy_kwargs=dict(learn_std=True))
    assert "log_std" in dict(learnable.policy.named_parameters())
    with pytest.raises(ValueError, match="Box"):
        TRPO(LinearActorCriticPolicy, "CartPole-v1")


# -------------------------------------------------------------------------------------------------
# enjoy, record_video, plots, continued training, -optimize on runs made here
# -------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def trained_runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two seeds of PO²PE on InvertedDoublePendulum-v5 (default --conf-file), with evaluations."""
    log_folder = tmp_path_factory.mktemp("runs")
    common = ["train", "--algo", "po2pe", "--env", PLAIN_ENV, "-f", str(log_folder), "-n", "300", "--num-threads", "1"]
    common += ["--eval-freq", "100", "--eval-episodes", "2", "-params", "n_episodes:5"]
    # one after the other, so that the run ids (_1, _2) follow the seeds
    for seed in ("0", "1"):
        process = run_zoo(*common, "--seed", seed, cwd=log_folder)
        assert_ok(process)
        assert f"--conf-file {ZOO_DIR / 'po2pe.yml'}" in process.stderr
    return log_folder


def test_runs_land_where_the_zoo_puts_them(trained_runs: Path) -> None:
    for run_id in (1, 2):
        run_folder = trained_runs / "po2pe" / f"{PLAIN_ENV}_{run_id}"
        for name in (f"{PLAIN_ENV}.zip", "evaluations.npz", "0.monitor.csv", "best_model.zip"):
            assert (run_folder / name).is_file(), name
        for name in ("config.yml", "args.yml", "command.txt"):
            assert (run_folder / PLAIN_ENV / name).is_file(), name
        with open(run_folder / PLAIN_ENV / "config.yml") as file_handler:
            config = yaml.load(file_handler, Loader=yaml.UnsafeLoader)
        assert config["env_kwargs"] == {"max_episode_steps": 500}
        assert config["n_episodes"] == 5
        evaluations = np.load(run_folder / "evaluations.npz")
        assert evaluations["results"].shape[1] == 2
    assert PO2PE.load(trained_runs / "po2pe" / f"{PLAIN_ENV}_1" / f"{PLAIN_ENV}.zip").n_episodes == 5


@pytest.mark.parametrize("mode", ["--deterministic", "--stochastic"])
def test_enjoy(trained_runs: Path, mode: str) -> None:
    arguments = ["enjoy", "--algo", "po2pe", "--env", PLAIN_ENV, "-f", str(trained_runs), "--no-render", "-n", "200", mode]
    process = run_zoo(*arguments, cwd=trained_runs)
    assert_ok(process)
    assert "Mean reward" in process.stdout


def test_enjoy_default_folder_is_logs(trained_runs: Path) -> None:
    # without -f, enjoy reads ./logs (where train writes by default), not rl-trained-agents
    process = run_zoo("enjoy", "--algo", "po2pe", "--env", PLAIN_ENV, "--no-render", "-n", "50", cwd=trained_runs.parent)
    assert process.returncode != 0
    assert "logs/po2pe" in process.stderr and "huggingface" not in process.stdout.lower()


def test_record_video(trained_runs: Path, tmp_path: Path) -> None:
    pytest.importorskip("moviepy")
    check = "import gymnasium as gym; env = gym.make({!r}, render_mode='rgb_array'); env.reset(); env.render()"
    render = subprocess.run(
        [sys.executable, "-c", check.format(PLAIN_ENV)], env=_subprocess_env(), capture_output=True, text=True, timeout=TIMEOUT
    )
    if render.returncode != 0:  # pragma: no cover - machines without an OpenGL backend
        pytest.skip(f"MuJoCo cannot render here (MUJOCO_GL={_subprocess_env()['MUJOCO_GL']}): {render.stderr[-500:]}")
    arguments = ["record_video", "--algo", "po2pe", "--env", PLAIN_ENV, "-f", str(trained_runs), "-n", "20", "--exp-id", "1"]
    assert_ok(run_zoo(*arguments, "-o", str(tmp_path), cwd=trained_runs))
    assert list(tmp_path.glob("*.mp4"))


def test_record_video_on_the_thesis_cartpole(tmp_path: Path) -> None:
    # the package's own cart-pole draws rgb_array frames (sb3_po2pe/envs/rendering.py): the zoo records it
    pytest.importorskip("moviepy")
    train = ["train", "--algo", "po2pe", "--env", "RllabCartPole-v0", "-f", str(tmp_path), "-n", "1", "--seed", "0"]
    assert_ok(run_zoo(*train, "--eval-freq", "-1", "--num-threads", "1", "-params", "n_episodes:2", cwd=tmp_path))
    record = ["record_video", "--algo", "po2pe", "--env", "RllabCartPole-v0", "-f", str(tmp_path), "-n", "30"]
    assert_ok(run_zoo(*record, "--exp-id", "1", "-o", str(tmp_path / "videos"), cwd=tmp_path))
    videos = list((tmp_path / "videos").glob("*RllabCartPole-v0*.mp4"))
    assert videos and videos[0].stat().st_size > 1000


@pytest.mark.parametrize("module", ["sb3_po2pe.zoo", "rl_zoo3.cli"])
def test_plots(trained_runs: Path, tmp_path: Path, module: str) -> None:
    # through our command line and through the zoo's own (rl_zoo3.cli): they read our logs unchanged
    selection = ["-a", "po2pe", "-e", PLAIN_ENV, "-f", str(trained_runs)]
    x_axis = ["-x", "episodes"] if module == "sb3_po2pe.zoo" else []
    assert_ok(run_zoo("plot_train", *selection, "-w", "1", *x_axis, cwd=tmp_path, module=module))
    process = run_zoo("all_plots", *selection, "-o", str(tmp_path / "results"), "--no-display", cwd=tmp_path, module=module)
    assert_ok(process)
    assert "PO2PE" in process.stdout and (tmp_path / "results.pkl").is_file()
    if module == "sb3_po2pe.zoo":  # it reads the pickle of all_plots, not our logs
        arguments = ["plot_from_file", "-i", str(tmp_path / "results.pkl"), "-o", str(tmp_path / "figure"), "--format", "png"]
        assert_ok(run_zoo(*arguments, cwd=tmp_path, module=module))
        assert (tmp_path / "figure").is_file()


def test_continue_training(trained_runs: Path, tmp_path: Path) -> None:
    model_path = trained_runs / "po2pe" / f"{PLAIN_ENV}_1" / f"{PLAIN_ENV}.zip"
    arguments = ["train", "--algo", "po2pe", "--env", PLAIN_ENV, "-i", str(model_path), "-f", str(tmp_path)]
    process = run_zoo(*arguments, *"-n 50 --eval-freq -1 --seed 3 -params n_episodes:3".split(), cwd=tmp_path)
    assert_ok(process)
    assert "Loading pretrained agent" in process.stdout
    continued = PO2PE.load(tmp_path / "po2pe" / f"{PLAIN_ENV}_1" / f"{PLAIN_ENV}.zip")
    original = PO2PE.load(model_path)
    assert continued.n_episodes == 3
    assert continued._n_episodes_seen > original._n_episodes_seen  # the counters carried on


@pytest.mark.parametrize("storage_kind", ["sqlite", "journal"])
def test_optimize(tmp_path: Path, storage_kind: str) -> None:
    import optuna

    # the sqlite storage also runs the trials in 2 threads (--n-jobs)
    if storage_kind == "sqlite":
        storage, n_jobs = f"sqlite:///{tmp_path / 'study.db'}", "2"
        optuna_storage: Any = storage
    else:
        storage, n_jobs = str(tmp_path / "study.log"), "1"
        optuna_storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(storage))
    arguments = ["train", "--algo", "po2pe", "--env", PLAIN_ENV, "-optimize", "--n-trials", "2", "--n-jobs", n_jobs]
    arguments += ["--storage", storage, "--study-name", "po2pe-test", "--no-optim-plots", "-f", str(tmp_path)]
    process = run_zoo(*arguments, *"-n 200 --eval-episodes 2 --seed 0 --num-threads 1".split(), cwd=tmp_path)
    assert_ok(process)
    study = optuna.load_study(study_name="po2pe-test", storage=optuna_storage)
    assert len(study.trials) == 2
    assert {"one_minus_delta", "step_size", "n_episodes", "log_std_init", "power", "capacity"} <= set(study.trials[0].params)
    assert list((tmp_path / "po2pe").glob("report_*.csv"))
    if storage_kind == "sqlite":
        # train with the hyper-parameters of a trial (HYPERPARAMS_CONVERTER)
        arguments = ["train", "--algo", "po2pe", "--env", PLAIN_ENV, "--storage", storage, "--study-name", "po2pe-test"]
        process = run_zoo(*arguments, "--trial-id", "1", "-f", str(tmp_path), "-n", "50", "--eval-freq", "-1", cwd=tmp_path)
        assert_ok(process)
        model = PO2PE.load(_latest_run(tmp_path, "po2pe", PLAIN_ENV) / f"{PLAIN_ENV}.zip")
        expected = convert_po2pe_params(study.trials[1].params)
        assert model.delta == pytest.approx(expected["delta"])
        assert model.n_episodes == expected["n_episodes"]
        assert model.policy_kwargs["log_std_init"] == pytest.approx(expected["policy_kwargs"]["log_std_init"])


# -------------------------------------------------------------------------------------------------
# -optimize with a zoo file whose entry constrains the search (the PDIS file): every trial valid
# -------------------------------------------------------------------------------------------------
def test_the_sampler_respects_the_entrys_estimator_and_step_rule() -> None:
    import optuna

    from sb3_po2pe.zoo.hyperparams_opt import sampling_entry

    env = gym.make("Pendulum-v1")
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    entries = [
        dict(estimator="pdis", shift_return=True),  # PDIS: alpha 2, power 1, gradient direction only
        dict(step_rule="bound", shift_return=True),  # no bisection without a divergence threshold
        dict(policy="MlpPolicy", shift_return=True),  # no natural gradient for a non-linear mean
    ]
    for entry in entries:
        for _ in range(12):
            trial = study.ask()
            with sampling_entry(entry):
                params = sample_po2pe_params(trial, n_actions=1, n_envs=1, additional_args={})
            kwargs = {key: value for key, value in entry.items() if key != "policy"}
            PO2PE(entry.get("policy", "LinearPolicy"), env, **{**kwargs, **params})  # valid: no ValueError
            study.tell(trial, 0.0)
        if entry.get("estimator") == "pdis":
            assert "power" not in params and "direction" not in params
    with sampling_entry(dict(estimator="pdis", alpha=3.0)):  # an entry that no sample can make valid: pruned
        with pytest.raises(optuna.TrialPruned, match="alpha must be 2 with estimator='pdis'"):
            sample_po2pe_params(study.ask(), n_actions=1, n_envs=1, additional_args={})


def test_optimize_with_the_pdis_file_runs_every_trial(tmp_path: Path) -> None:
    import optuna

    storage = f"sqlite:///{tmp_path / 'study.db'}"
    arguments = ["train", "--algo", "po2pe", "--env", PLAIN_ENV, "-conf", "po2pe_idp_pdis.yml", "-optimize"]
    arguments += ["--n-trials", "4", "--storage", storage, "--study-name", "pdis", "--no-optim-plots", "-f", str(tmp_path)]
    process = run_zoo(*arguments, *"-n 200 --eval-episodes 2 --seed 0 --num-threads 1 --sampler random".split(), cwd=tmp_path)
    assert_ok(process)
    study = optuna.load_study(study_name="pdis", storage=storage)
    assert len(study.trials) == 4
    assert all(trial.state == optuna.trial.TrialState.COMPLETE for trial in study.trials), [t.state for t in study.trials]
    assert all("power" not in trial.params and "direction" not in trial.params for trial in study.trials)
