"""
The thesis's TRPO column (``trpo_episodes``: sb3-contrib's TRPO on batches of n complete episodes) against the
original TRPO's stored logs, on the first iterations of the Cartpole (Table B.1).

``run`` trains :class:`~sb3_po2pe.episodic_trpo.EpisodicTRPO` with the settings of
``zoo_hyperparams/trpo_episodes.yml`` (``RllabCartPole-v0``: n = 100, Max KL 0.01, γ = λ = 1, fixed log-std −1,
linear actor) for a number of iterations, one seed at a time, on the native vector environment
(``sb3_po2pe.make_vec_env(task, n_envs=...)``: a batch is the first n episodes to begin, an unbiased sample, so the number of
environments changes the speed, not the law of a batch), and writes one row per iteration and seed: the batch's mean
return (what the thesis plots, and the original logs' ``EpRewMean``), its mean episode length, the steps of the
batch's episodes so far (the original's ``TimestepsSoFar``), the update's KL and the wall time.

``run --variant padded`` is a diagnostic of the original's batches, not a method of the package: the authors' TRPO
(``trpo_mpi`` with their parallel sampler) received every episode padded to the horizon, its last observation and
action repeated with advantage and value target 0 (their logs' ``DiscEpRewMean``, summed over the padded layout, shows
it), and ran the update on all ``n × H`` rows, padding included (the advantage standardisation, the surrogate, the KL
and the critic's regression). :class:`PaddedEpisodicTRPO` gives sb3-contrib's update the same rows.

``cost`` measures what one run of the comparisons costs at the thesis's budget: it trains ``--warm-up`` iterations on
the native vector env (to reach a policy whose episodes are long), then times ``--iterations`` iterations with one
environment (the comparisons' ``n_envs: 1``), and prints for each the batch's steps, the collection's and the update's
seconds, and their cost per 1000 steps, from which a 500-iteration run is extrapolated.

``run --variant original`` adds the observation normalisation of the stored code (:func:`original_trpo_class`).

``compare`` reads those rows and the original logs (``--original``: a tidy csv or a checkout of the authors'
repository, read by :mod:`benchmarks.compare.original_logs`), and prints, at chosen iterations, the mean over seeds
of the batch mean return with its 95 % percentile-bootstrap interval for both, and the difference of the means with
its interval (seeds resampled independently on both sides). ``--figure`` draws both curves.

Usage (from the repository's root, one run at a time)::

    OMP_NUM_THREADS=1 nice -n 10 python -m benchmarks.trpo_original_check run --seeds 0 3 11 16 19 \\
        --iterations 50 --out runs/trpo_check/ours.csv
    python -m benchmarks.trpo_original_check compare runs/trpo_check/ours.csv --original PATH \\
        --at 1 5 10 20 30 40 50 --figure docs/figures/trpo_original_check.png
    OMP_NUM_THREADS=1 nice -n 10 python -m benchmarks.trpo_original_check cost --warm-up 150 --iterations 5
"""

import argparse
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TextIO

import numpy as np
import pandas as pd
import yaml
from stable_baselines3.common.callbacks import BaseCallback

TASK = "RllabCartPole-v0"
COLUMNS = ["seed", "iteration", "episodes", "batch_timesteps", "batch_return_mean", "batch_len_mean", "kl", "wall_time"]


class BatchLog(BaseCallback):
    """One row per batch: its mean return and length, the batch steps so far, the previous update's KL."""

    def __init__(self, seed: int, max_iterations: int, stream: TextIO = sys.stdout):
        super().__init__()
        self.seed, self.max_iterations, self.stream = seed, max_iterations, stream
        self.rows: list[dict] = []
        self.steps = self.episodes = 0

    def _on_training_start(self) -> None:
        self.start = time.perf_counter()

    def _on_rollout_end(self) -> None:
        batch = self.locals["batch"]
        self.steps += batch.n_steps
        self.episodes += batch.n_episodes
        kl = self.model.logger.name_to_value.get("train/kl_divergence_loss", float("nan"))
        row = {
            "seed": self.seed,
            "iteration": len(self.rows) + 1,
            "episodes": self.episodes,
            "batch_timesteps": self.steps,
            "batch_return_mean": float(np.mean(batch.episode_rewards)),
            "batch_len_mean": float(np.mean(batch.lengths)),
            "kl": float(kl) if len(self.rows) else float("nan"),
            "wall_time": time.perf_counter() - self.start,
        }
        self.rows.append(row)
        print(
            f"seed {self.seed} iteration {row['iteration']}: return {row['batch_return_mean']:.1f}, "
            f"length {row['batch_len_mean']:.1f}, {row['wall_time']:.1f} s",
            file=self.stream,
            flush=True,
        )

    def _on_step(self) -> bool:
        return len(self.rows) < self.max_iterations


def padded_trpo_class() -> type:
    """:class:`PaddedEpisodicTRPO` (defined on first use: it needs sb3-contrib)."""
    from stable_baselines3.common.buffers import RolloutBuffer

    from sb3_po2pe.common.memory import Batch
    from sb3_po2pe.episodic_trpo import EpisodicTRPO

    class PaddedEpisodicTRPO(EpisodicTRPO):
        """
        Diagnostic: EpisodicTRPO whose update sees every episode padded to ``horizon`` rows as the original's did: the
        episode's steps, then its last observation, action and log-probability repeated, with reward, value,
        advantage and value target 0.
        """

        horizon = 500

        def _episodes_buffer(self, batch: Batch) -> RolloutBuffer:
            real = super()._episodes_buffer(batch)
            lengths = batch.lengths
            slot = np.arange(batch.n_episodes * self.horizon)
            episode, t = np.divmod(slot, self.horizon)
            starts = np.cumsum(lengths) - lengths
            source = starts[episode] + np.minimum(t, lengths[episode] - 1)
            kept = t < lengths[episode]
            padded = RolloutBuffer(
                len(slot), self.observation_space, self.action_space, device=self.device, gamma=self.gamma, n_envs=1
            )
            for name in ("observations", "actions", "log_probs"):
                getattr(padded, name)[:] = getattr(real, name)[source]
            for name in ("rewards", "values", "advantages", "returns"):
                getattr(padded, name)[:, 0] = np.where(kept, getattr(real, name)[source, 0], 0.0)
            padded.episode_starts[:, 0] = t == 0
            padded.pos, padded.full = len(slot), True
            return padded

    return PaddedEpisodicTRPO


def original_trpo_class() -> type:
    """:class:`OriginalLikeTRPO` (defined on first use: it needs sb3-contrib)."""
    import torch as th
    from stable_baselines3.common.buffers import RolloutBuffer
    from stable_baselines3.common.running_mean_std import RunningMeanStd
    from stable_baselines3.common.utils import obs_as_tensor

    from sb3_po2pe.common.memory import Batch

    class OriginalLikeTRPO(padded_trpo_class()):  # type: ignore[misc]
        """
        Diagnostic: the padded batches, plus the observation normalisation of the stored code of the authors' fork. The
        learner's policy sees ``clip((s - μ) / σ, ±5)``, with running statistics updated from every padded batch before
        its update; the sampler's workers got the actor's weights only, so the actions were drawn with the initial
        statistics, ``clip(s, ±5)``. (Run it with ``n_critic_updates=0``: the workers' critic, which gave the
        advantages' baseline, was never trained either.)
        """

        def _setup_model(self) -> None:
            super()._setup_model()
            assert self.observation_space.shape is not None
            self._obs_rms = RunningMeanStd(epsilon=1e-2, shape=self.observation_space.shape)

        def _normalised(self, observations: np.ndarray) -> np.ndarray:
            std = np.sqrt(np.maximum(self._obs_rms.var, 1e-2))
            return np.clip((observations - self._obs_rms.mean) / std, -5.0, 5.0)

        def _sample_actions(self, observations: np.ndarray, step: int) -> np.ndarray:
            with th.no_grad():
                distribution = self.policy.get_distribution(obs_as_tensor(np.clip(observations, -5.0, 5.0), self.device))
                actions = distribution.get_actions()
            return actions.cpu().numpy().reshape(len(observations), -1).astype(np.float64)

        def _episodes_buffer(self, batch: Batch) -> RolloutBuffer:
            lengths = batch.lengths
            last = np.cumsum(lengths) - 1
            padding = np.repeat(batch.observations[last], self.horizon - lengths, axis=0)
            self._obs_rms.update(np.concatenate([batch.observations, padding]))  # the padded rows, as theirs
            batch.observations = self._normalised(batch.observations).astype(batch.observations.dtype)
            return super()._episodes_buffer(batch)

    return OriginalLikeTRPO


def train(
    seed: int,
    iterations: int,
    n_envs: int,
    conf: str = "trpo_episodes.yml",
    variant: str = "episodes",
    params: dict | None = None,
) -> pd.DataFrame:
    """
    :param seed: the run's seed
    :param iterations: batches to collect (the last one's update is not needed)
    :param n_envs: environments of the native vector env
    :param conf: the zoo file
    :param variant: ``episodes`` (EpisodicTRPO), ``padded`` or ``original`` (the diagnostics :func:`padded_trpo_class`,
        :func:`original_trpo_class`)
    :param params: hyper-parameters replacing the zoo entry's (e.g. ``n_critic_updates=0``)
    :return: one row per iteration (:data:`COLUMNS`)
    """
    import torch

    from benchmarks.compare import zoo_settings
    from sb3_po2pe import make_vec_env
    from sb3_po2pe.episodic_trpo import EpisodicTRPO
    from sb3_po2pe.zoo import register

    torch.set_num_threads(1)
    register()
    policy, kwargs, env_kwargs = zoo_settings.thesis_settings(TASK, zoo_settings.zoo_file(conf), algo="trpo_episodes")
    env = make_vec_env(TASK, n_envs=n_envs, seed=seed, env_kwargs=env_kwargs or None)
    kwargs.update(params or {})
    model_class: type = EpisodicTRPO
    if variant == "padded":
        model_class = padded_trpo_class()
    elif variant == "original":
        model_class = original_trpo_class()
    model = model_class(policy, env, seed=seed, device="cpu", **kwargs)
    log = BatchLog(seed, iterations)
    model.learn(10**12, callback=log)
    return pd.DataFrame(log.rows, columns=COLUMNS)


class Timing(BaseCallback):
    """The wall time of every collection and of every update (from one collection's end to the next one's start)."""

    def __init__(self) -> None:
        super().__init__()
        self.rows: list[dict] = []
        self.end = 0.0

    def _on_rollout_start(self) -> None:
        self.start = time.perf_counter()
        if self.rows:
            self.rows[-1]["update_s"] = self.start - self.end

    def _on_rollout_end(self) -> None:
        self.end = time.perf_counter()
        batch = self.locals["batch"]
        self.rows.append(
            {"steps": batch.n_steps, "return": float(np.mean(batch.episode_rewards)), "collect_s": self.end - self.start}
        )

    def _on_step(self) -> bool:
        return True


def cost_command(args: argparse.Namespace) -> int:
    import torch

    from benchmarks.compare import zoo_settings
    from sb3_po2pe import make_vec_env
    from sb3_po2pe.episodic_trpo import EpisodicTRPO
    from sb3_po2pe.zoo import register

    torch.set_num_threads(1)
    register()
    policy, kwargs, _ = zoo_settings.thesis_settings(TASK, zoo_settings.zoo_file(args.conf), algo="trpo_episodes")
    model = EpisodicTRPO(policy, make_vec_env(TASK, n_envs=100, seed=args.seed), seed=args.seed, device="cpu", **kwargs)
    model.learn(10**12, callback=BatchLog(args.seed, args.warm_up, stream=sys.stderr))
    with tempfile.TemporaryDirectory() as folder:  # load() takes another number of environments, set_env() does not
        model.save(Path(folder) / "warm.zip")
        model = EpisodicTRPO.load(Path(folder) / "warm.zip", env=make_vec_env(TASK, n_envs=1, seed=args.seed), device="cpu")
    timing = Timing()
    model.learn(
        10**12, callback=[timing, BatchLog(args.seed, args.iterations + 1, stream=sys.stderr)], reset_num_timesteps=False
    )
    rows = pd.DataFrame(timing.rows[: args.iterations])
    rows["ms_per_1000_steps"] = 1000 * (rows["collect_s"] + rows["update_s"]) / rows["steps"]
    print(rows.to_string(index=False))
    per_step = float((rows["collect_s"] + rows["update_s"]).sum() / rows["steps"].sum())
    full = 500 * 100 * 500
    print(
        f"{per_step * 1e6:.0f} µs a step (collection and update); 500 iterations of 100 episodes of 500 steps "
        f"({full:,} steps): {per_step * full / 3600:.1f} h"
    )
    return 0


def run_command(args: argparse.Namespace) -> int:
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    done = pd.read_csv(out) if out.is_file() else pd.DataFrame(columns=COLUMNS)
    for seed in args.seeds:
        if seed in set(done["seed"].astype(int)):
            print(f"seed {seed}: already in {out}", flush=True)
            continue
        params = {key: yaml.safe_load(value) for key, value in (item.split("=", 1) for item in args.params)}
        rows = train(seed, args.iterations, args.n_envs, variant=args.variant, params=params)
        done = pd.concat([done, rows], ignore_index=True) if len(done) else rows
        staging = out.with_suffix(".tmp")
        done.to_csv(staging, index=False)
        staging.replace(out)  # a seed is in the file only once it is complete
    return 0


def _interval(values: np.ndarray) -> tuple[float, float, float]:
    from benchmarks.compare.statistics import bootstrap_mean_interval

    low, high = bootstrap_mean_interval(values)
    return float(np.mean(values)), float(low), float(high)


def _difference_interval(ours: np.ndarray, theirs: np.ndarray, n_resamples: int = 10_000) -> tuple[float, float, float]:
    """Mean difference (ours − theirs), 95 % percentile bootstrap with both sides resampled independently."""
    rng = np.random.default_rng(0)
    a = rng.choice(ours, size=(n_resamples, len(ours))).mean(axis=1)
    b = rng.choice(theirs, size=(n_resamples, len(theirs))).mean(axis=1)
    low, high = np.percentile(a - b, [2.5, 97.5])
    return float(ours.mean() - theirs.mean()), float(low), float(high)


def comparison_table(ours: pd.DataFrame, theirs: pd.DataFrame, at: Sequence[int]) -> pd.DataFrame:
    """
    :param ours: the rows of ``run``
    :param theirs: the original logs' rows (:func:`benchmarks.compare.original_logs.load`), TRPO on the task only
    :param at: the iterations to compare
    :return: one row per iteration: means and intervals of both, the difference and its interval, the seeds
    """
    rows = []
    for iteration in at:
        mine = ours.loc[ours["iteration"] == iteration, "batch_return_mean"].to_numpy(dtype=float)
        other = theirs.loc[theirs["iteration"] == iteration, "batch_return_mean"].to_numpy(dtype=float)
        if not len(mine) or not len(other):
            continue
        m, ml, mh = _interval(mine)
        o, ol, oh = _interval(other)
        d, dl, dh = _difference_interval(mine, other)
        rows.append(
            {
                "iteration": iteration,
                "ours": m,
                "ours_low": ml,
                "ours_high": mh,
                "ours_seeds": len(mine),
                "original": o,
                "original_low": ol,
                "original_high": oh,
                "original_seeds": len(other),
                "difference": d,
                "difference_low": dl,
                "difference_high": dh,
            }
        )
    return pd.DataFrame(rows)


def markdown(table: pd.DataFrame) -> str:
    lines = [
        "| iteration | this run: mean [95 % CI] | original: mean [95 % CI] | this run − original [95 % CI] |",
        "|---|---|---|---|",
    ]
    for row in table.itertuples():
        lines.append(
            f"| {row.iteration} | {row.ours:.0f} [{row.ours_low:.0f}, {row.ours_high:.0f}] ({row.ours_seeds} seeds) "
            f"| {row.original:.0f} [{row.original_low:.0f}, {row.original_high:.0f}] ({row.original_seeds} seeds) "
            f"| {row.difference:+.0f} [{row.difference_low:+.0f}, {row.difference_high:+.0f}] |"
        )
    return "\n".join(lines)


def figure(curves: dict[str, pd.DataFrame], path: Path) -> None:
    """
    :param curves: label -> rows (``seed``, ``iteration``, ``batch_return_mean``); the last one is drawn dashed with
        markers (the original logs, at their checkpoints)
    :param path: the PNG
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from benchmarks.compare.statistics import bootstrap_mean_interval

    fig, axes = plt.subplots(figsize=(7, 4.5))
    for index, (label, frame) in enumerate(curves.items()):
        pivot = frame.pivot_table(index="iteration", columns="seed", values="batch_return_mean").dropna()
        low, high = bootstrap_mean_interval(pivot.to_numpy(), axis=1)
        style = "--o" if index == len(curves) - 1 else "-"
        axes.plot(pivot.index, pivot.mean(axis=1), style, markersize=3, label=f"{label} ({pivot.shape[1]} seeds)")
        axes.fill_between(pivot.index, low, high, alpha=0.2)
    axes.set_xlabel("iteration (batches of 100 episodes)")
    axes.set_ylabel("batch mean return")
    axes.set_title("Cartpole (Table B.1): TRPO on batches of 100 episodes")
    axes.legend()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def compare_command(args: argparse.Namespace) -> int:
    from benchmarks.compare import original_logs

    runs = {"trpo_episodes (ours)": pd.read_csv(args.ours)}
    for item in args.variants:
        label, path = item.split("=", 1)
        runs[label] = pd.read_csv(path)
    logs = original_logs.load(Path(args.original))
    theirs = logs[(logs["task"] == TASK) & (logs["algorithm"] == "trpo") & (logs["setting"] == "")]
    if not len(theirs):
        raise ValueError(f"--original: no TRPO rows of {TASK} (Table B.1's Max KL) in {args.original}")
    for label, rows in runs.items():
        print(f"\n{label} against the original logs\n")
        print(markdown(comparison_table(rows, theirs, args.at)))
    if args.figure is not None:
        last = max(int(rows["iteration"].max()) for rows in runs.values())
        figure({**runs, "original TRPO logs": theirs[theirs["iteration"] <= last]}, Path(args.figure))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.trpo_original_check", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run", help="train trpo_episodes on the Cartpole, one seed at a time")
    run.add_argument("--seeds", type=int, nargs="+", required=True)
    run.add_argument("--iterations", type=int, default=50)
    run.add_argument("--n-envs", type=int, default=100)
    run.add_argument(
        "--variant", choices=("episodes", "padded", "original"), default="episodes", help="padded, original: diagnostics"
    )
    run.add_argument("--params", nargs="*", default=[], help="hyper-parameters to replace: name=value (YAML values)")
    run.add_argument("--out", type=Path, required=True, help="csv of the rows (seeds already in it are skipped)")
    compare = commands.add_parser("compare", help="ours against the original logs at chosen iterations")
    compare.add_argument("ours", type=Path)
    compare.add_argument("--original", type=Path, required=True, help="a tidy csv or a checkout of the authors' repository")
    compare.add_argument("--at", type=int, nargs="+", default=[1, 5, 10, 20, 30, 40, 50])
    compare.add_argument("--figure", type=Path, default=None)
    compare.add_argument("--variants", nargs="*", default=[], help="more runs of 'run' to compare: label=csv")
    cost = commands.add_parser("cost", help="time a few iterations with one environment after a warm-up")
    cost.add_argument("--seed", type=int, default=0)
    cost.add_argument("--warm-up", type=int, default=150, help="iterations on the native vector env first")
    cost.add_argument("--iterations", type=int, default=5)
    cost.add_argument("--conf", default="trpo_episodes.yml")
    args = parser.parse_args(argv)
    if args.command == "run":
        return run_command(args)
    if args.command == "cost":
        return cost_command(args)
    return compare_command(args)


if __name__ == "__main__":
    sys.exit(main())
