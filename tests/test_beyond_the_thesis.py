"""The screening script of docs/beyond-the-thesis.md: its variants' settings, its native-env runs, the peers' target."""

import os

import numpy as np
import pandas as pd
import pytest
import yaml

from benchmarks import beyond_the_thesis
from benchmarks.beyond_the_thesis import target_verdict
from benchmarks.compare.studies import RLLAB_TASKS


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
        assert beyond_the_thesis.settings(task, "fast_scaled") == {
            **fast,
            "direction": "scaled",
            "control_variate": False,
            "per_step_credit": "moment",
            "credit_discount": 1.0,
        }
        assert beyond_the_thesis.settings(task, "fast_cv") == {**fast, "control_variate": True}
    # the Cartpole's entry has the control variate; its screens from before are the variants without it
    assert beyond_the_thesis.settings("RllabCartPole-v0", "fast")["control_variate"] is True
    # the Swimmer's is PDIS with its per-step control variate; its entry from before is fast_no_pdis_cv
    assert beyond_the_thesis.settings("RllabSwimmer-v5", "fast")["estimator"] == "pdis"
    assert beyond_the_thesis.settings("RllabSwimmer-v5", "fast")["control_variate"] is True
    before = beyond_the_thesis.settings("RllabSwimmer-v5", "fast_no_pdis_cv")
    assert (before["estimator"], before["power"], before["control_variate"]) == ("is", 2.0, False)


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


def test_the_fast_variants_pass_po2pes_checks_on_every_task_but_the_refused_pairs() -> None:
    refused = {}
    for task in RLLAB_TASKS:
        for variant in (
            "fast", "fast_no_cv", "fast_cv", "fast_pdis", "fast_pdis_shift", "fast_pdis_cv", "fast_is_power2", "fast_scaled"
        ):  # fmt: skip
            try:
                beyond_the_thesis.check_settings(task, variant)
            except ValueError as error:
                refused[(task, variant)] = str(error)
    # the double pendulum's, the Swimmer's and the Hopper's entries are PDIS, which does not take the scaled step (it
    # takes the control variate, per step); the variants that leave PDIS or its control variate leave the Hopper's
    # advantage credit too
    assert set(refused) == {
        ("RllabInvertedDoublePendulum-v5", "fast_scaled"),
        ("RllabSwimmer-v5", "fast_scaled"),
        ("RllabHopper-v5", "fast_scaled"),
    }
    assert "variant 'fast_scaled'" in refused[("RllabInvertedDoublePendulum-v5", "fast_scaled")]
    assert "direction" in refused[("RllabInvertedDoublePendulum-v5", "fast_scaled")]
    assert beyond_the_thesis.check_settings("RllabCartPole-v0", "fast_pdis")["control_variate"] is False
    assert beyond_the_thesis.check_settings("RllabInvertedDoublePendulum-v5", "fast_cv")["estimator"] == "pdis"


def test_report_keeps_only_the_seeds_asked_for(tmp_path) -> None:
    folder = tmp_path / "T" / "v"
    folder.mkdir(parents=True)
    window = beyond_the_thesis.WINDOW
    for seed, level in ((0, 1.0), (1, 3.0), (2, 100.0)):
        returns = np.full(2 * window, level)
        np.savez(folder / f"{seed}.npz", returns=returns, lengths=np.ones(2 * window), wall=1.0, steps=2 * window)
    cell = lambda text: text.splitlines()[-1].split(" | ")  # noqa: E731
    everything = cell(beyond_the_thesis.report("T", ["v"], str(tmp_path), 10**6, []))
    assert everything[1] == "3" and everything[2].startswith("35 ")  # (1 + 3 + 100) / 3
    chosen = cell(beyond_the_thesis.report("T", ["v"], str(tmp_path), 10**6, [], seeds=[0, 1]))
    assert chosen[1] == "2" and chosen[2].startswith("2 [")  # seed 2's 100 left out
    partial = cell(beyond_the_thesis.report("T", ["v"], str(tmp_path), 10**6, [], seeds=[1, 7]))
    assert partial[1] == "1 of 2" and partial[2].startswith("3 [")
    # per-seed lists in seed order, 2 before 10 (not the files' names' order): seed 2 reaches 0.5, seed 10 never
    for seed, level in ((2, 1.0), (10, 0.0)):
        returns = np.full(2 * window, level)
        np.savez(folder / f"{seed}.npz", returns=returns, lengths=np.full(2 * window, 1000), wall=1.0, steps=2000 * window)
    (folder / "10.npz.tmp.npz").write_bytes(b"")  # a run's half-written file (run_one's temporary) is not a run
    for asked in ([10, 2], None):
        table = beyond_the_thesis.report("T", ["v"], str(tmp_path), 10**9, [0.5], seeds=asked and [*asked, 0, 1])
        assert cell(table)[2] == f"3/4 seeds (0k, 0k, {window:.0f}k, –)"  # seeds 0, 1, 2, 10 in that order
    missing = cell(beyond_the_thesis.report("T", ["v"], str(tmp_path), 10**6, [], seeds=[5, 6]))
    assert missing[:3] == ["| v", "0 of 2", "–"]  # asked for, not there: said, not dropped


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
