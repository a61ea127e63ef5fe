"""The screening script of docs/beyond-the-thesis.md: its variants' settings, its native-env runs, the peers' target."""

import os

import numpy as np
import pandas as pd
import pytest
import yaml

from benchmarks import beyond_the_thesis
from benchmarks.beyond_the_thesis import target_verdict


def test_a_variants_policy_keywords_add_to_the_entrys() -> None:
    kwargs = beyond_the_thesis.settings("RllabHopper-v5", "n5_C5_learn_std")
    assert kwargs["policy_kwargs"] == {"log_std_init": -0.5, "learn_std": True}  # Table B.5's log-std kept
    assert (kwargs["n_episodes"], kwargs["capacity"]) == (5, 5)
    assert beyond_the_thesis.settings("RllabCartPole-v0", "n10_log_std-0.6")["policy_kwargs"] == {"log_std_init": -0.6}
    with pytest.raises(ValueError, match="variant"):
        beyond_the_thesis.settings("RllabCartPole-v0", "no_such_variant")


def test_a_zoo_file_variant_with_keywords_is_that_files_entry_with_them() -> None:
    with open(os.path.join(beyond_the_thesis.ZOO_DIR, "po2pe_fast.yml")) as file:
        fast_entries = yaml.safe_load(file)
    for task in ("RllabCartPole-v0", "RllabSwimmer-v5", "RllabHopper-v5"):
        fast = beyond_the_thesis.settings(task, "fast")
        assert fast["n_episodes"] == fast_entries[task]["n_episodes"]  # the po2pe_fast.yml entry, not po2pe.yml's
        assert beyond_the_thesis.settings(task, "fast_scaled") == {**fast, "direction": "scaled"}


def test_native_runs_keep_the_batches_episodes_at_the_steps_consumed(tmp_path) -> None:
    path = beyond_the_thesis.run_one(("RllabCartPole-v0", "n5_C5", 0, 4000, str(tmp_path), True))
    assert path == str(tmp_path / "RllabCartPole-v0" / "n5_C5@native" / "0.npz")
    data = np.load(path)
    assert len(data["returns"]) % 5 == 0 and len(data["returns"]) == len(data["lengths"]) == len(data["timesteps"])
    assert np.all(np.diff(data["timesteps"]) >= 0)
    # 5 native cart-poles for 5 episodes: the steps consumed are at least the batches' own, and at the end exactly
    # the model's count
    assert data["timesteps"][-1] == data["steps"] >= data["lengths"].sum()
    assert np.all(data["timesteps"] >= np.cumsum(data["lengths"]))
    # a second call finds the file and does not train again
    mtime = (tmp_path / "RllabCartPole-v0" / "n5_C5@native" / "0.npz").stat().st_mtime_ns
    assert beyond_the_thesis.run_one(("RllabCartPole-v0", "n5_C5", 0, 4000, str(tmp_path), True)) == path
    assert (tmp_path / "RllabCartPole-v0" / "n5_C5@native" / "0.npz").stat().st_mtime_ns == mtime
    metrics = beyond_the_thesis.seed_metrics(path, int(data["steps"]), [0.0])
    window = beyond_the_thesis.WINDOW
    if len(data["returns"]) >= window:
        assert metrics["final"] == pytest.approx(data["returns"][-window:].mean())
    else:
        assert np.isnan(metrics["final"])
    if len(data["returns"]) >= window:  # every return of the Cartpole is >= 0: reached at the first full window
        assert metrics["steps_to"][0] == data["timesteps"][window - 1]
    else:
        assert np.isnan(metrics["steps_to"][0])
    assert metrics["seconds_per_million"] == pytest.approx(float(data["wall"]) / float(data["steps"]) * 1e6)


def _frames(fast_steps, trpo_steps, fast_finals, trpo_finals, ppo=None):
    """Synthetic per-run tables of one task (threshold 10) for ``target_verdict``."""
    final, per_run = [], []
    runs = {"po2pe_fast": (fast_steps, fast_finals), "trpo_modern": (trpo_steps, trpo_finals)}
    if ppo is not None:
        runs["ppo"] = ppo
    for algorithm, (steps, finals) in runs.items():
        for seed, (step, value) in enumerate(zip(steps, finals, strict=True)):
            final.append((algorithm, "T", seed, value))
            per_run.append((algorithm, "T", seed, 10.0, step))
    return (
        pd.DataFrame(final, columns=["algorithm", "task", "seed", "final_return"]),
        pd.DataFrame(per_run, columns=["algorithm", "task", "seed", "threshold", "steps"]),
    )


def test_target_verdict_compares_po2pe_fast_with_trpo_and_ppo() -> None:
    nan = float("nan")
    verdict = lambda *args, **kwargs: target_verdict(*_frames(*args, **kwargs), "T", 10.0)  # noqa: E731
    # sooner on every seed, overlapping ends: met so far without PPO, met with a slower PPO
    assert verdict([1e5, 2e5, 3e5], [2e5, 3e5, 4e5], [10, 11, 12], [11, 12, 13]) == "met so far (PPO not run)"
    assert verdict([1e5, 2e5], [2e5, 3e5], [10, 11], [11, 12], ppo=([5e5, nan], [9, 9])) == "met"
    # a peer that misses the threshold on one seed counts as later
    assert verdict([4e5, 5e5], [1e5, nan], [10, 11], [10, 11]) == "met so far (PPO not run)"
    # later on average, or below the peer's interval at the end, or short of the threshold itself
    assert verdict([3e5, 4e5], [1e5, 2e5], [10, 11], [10, 11]).startswith("not met (TRPO sooner: 150k against 350k")
    assert verdict([1e5, 2e5], [2e5, 3e5], [1, 2], [50, 51]) == "not met (TRPO higher at the end)"
    assert verdict([1e5, nan], [2e5, 3e5], [10, 11], [10, 11]) == "not met (10 on 1/2 seeds)"
    assert target_verdict(*_frames([], [1e5], [], [10]), "T", 10.0) == "not measured"
