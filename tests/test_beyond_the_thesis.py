"""The screening script of docs/beyond-the-thesis.md: its variants' settings and its native-env runs."""

import numpy as np
import pytest

from benchmarks import beyond_the_thesis


def test_a_variants_policy_keywords_add_to_the_entrys() -> None:
    kwargs = beyond_the_thesis.settings("RllabHopper-v5", "n5_C5_learn_std")
    assert kwargs["policy_kwargs"] == {"log_std_init": -0.5, "learn_std": True}  # Table B.5's log-std kept
    assert (kwargs["n_episodes"], kwargs["capacity"]) == (5, 5)
    assert beyond_the_thesis.settings("RllabCartPole-v0", "n10_log_std-0.6")["policy_kwargs"] == {"log_std_init": -0.6}
    with pytest.raises(ValueError, match="variant"):
        beyond_the_thesis.settings("RllabCartPole-v0", "no_such_variant")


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
