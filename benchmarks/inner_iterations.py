"""
What PO²PE's inner iterations do (J > 1, docs/chapter5.md, claim 7): per inner iteration j of the first outer
iterations, the behavioural policy's distance from the target, the step taken, its direction against the first
inner step of the same outer iteration, and the bound's parts before the step.

A run trains ``PO2PE`` on ``RllabCartPole-v0`` (one environment) with Table B.7 / B.8's settings (δ = 0.75, log-std
−1, ε0 = 1, the reference step rule) and the given ``n``, ``J`` and ``C``, and prints one row per inner iteration:

- ``j``: the inner iteration (1 … J); ``dist``: ‖ν_j − θ_i‖ before the step (parameter space);
- ``step``: ‖ν_{j+1} − ν_j‖; ``cos_first``: the cosine between this step and the first inner step of the outer
  iteration (−1: straight back);
- ``log_moment``, ``log_penalty``, ``log_D``: log d̂, log of the confidence term and log D at ν_j, before the step
  (Theorem 4.4.1; ``train/*`` of the logger);
- ``progress``: for the last inner iteration, the projection of θ_{i+1} − θ_i on the first inner step, as a fraction
  of that step (1: the outer iteration kept the first step; 0: it came back to θ_i; < 0: it went behind θ_i);
- ``return``: mean return of the batch just collected.

Usage::

    python -m benchmarks.inner_iterations --n 11 --inner 2 --capacity 1 --outer 15 --seed 0
    python -m benchmarks.inner_iterations --n 11 --inner 2 --outer 15 --seed 0 --float32-start   # as the original
"""

import argparse
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

import sb3_po2pe.envs  # noqa: F401  (registers the Rllab* tasks)
from sb3_po2pe import PO2PE
from sb3_po2pe.common.importance_sampling import LOG_FLOAT32_MAX
from sb3_po2pe.zoo.callbacks import StopTrainingOnMaxIterations


class _Tracing(PO2PE):
    """PO2PE that keeps, per inner iteration, the parameters before and after its offline step and the bound's parts."""

    rows: list[dict[str, Any]]

    def _optimise(self) -> None:
        """The offline step of PO2PE, with the parameters before and after it and the bound's parts at the start."""
        assert self._target_parameters is not None and self._last_batch is not None
        before = self._behavioural_parameters()
        start, _ = self._bound_objective().evaluate(th.as_tensor(before, dtype=th.float64))
        super()._optimise()
        self.rows.append(
            dict(
                before=before,
                after=self._behavioural_parameters(),
                target=np.asarray(self._target_parameters).copy(),
                log_moment=float(start.log_moment),
                log_penalty=float(start.log_penalty),
                log_D=float(start.log_divergence),
                ret=float(np.mean(self._last_batch.returns)),
            )
        )


def trace(
    n: int, inner: int, capacity: int, outer: int, seed: int, max_start_log_divergence: float | None = None
) -> list[dict[str, Any]]:
    """
    Train and return one row per inner iteration (see the module docstring).

    :param n: episodes per batch
    :param inner: J, inner iterations per outer iteration
    :param capacity: C, batches in memory
    :param outer: outer iterations to run
    :param seed: the run's seed
    :param max_start_log_divergence: PO2PE's parameter (None: the equations; ``LOG_FLOAT32_MAX / 2``: the original)
    """
    th.set_num_threads(1)
    model = _Tracing(
        "LinearPolicy",
        gym.make("RllabCartPole-v0"),
        n_episodes=n,
        delta=0.75,
        capacity=capacity,
        inner_iterations=inner,
        step_size=1.0,
        policy_kwargs=dict(log_std_init=-1.0),
        max_start_log_divergence=max_start_log_divergence,
        seed=seed,
    )
    model.rows = []
    # the first C - 1 batches only fill the memory (no update) but count as inner iterations: start the trace at the
    # first outer iteration that begins after the memory is full
    fill = -(-(capacity - 1) // inner) * inner
    model.learn(10**10, callback=StopTrainingOnMaxIterations(fill + outer * inner))
    rows, first_step = [], None
    for k, raw in enumerate(model.rows):
        j = (k + capacity - 1) % inner + 1
        if k + capacity - 1 < fill:
            continue
        step = raw["after"] - raw["before"]
        if j == 1:
            first_step = step
        cos = float("nan")
        if first_step is not None and np.linalg.norm(step) > 0 and np.linalg.norm(first_step) > 0 and j > 1:
            cos = float(step @ first_step / (np.linalg.norm(step) * np.linalg.norm(first_step)))
        progress = float("nan")
        if j == inner and first_step is not None and np.linalg.norm(first_step) > 0:
            progress = float((raw["after"] - raw["target"]) @ first_step / (first_step @ first_step))
        rows.append(
            dict(
                j=j,
                dist=float(np.linalg.norm(raw["before"] - raw["target"])),
                step=float(np.linalg.norm(step)),
                cos_first=cos,
                log_moment=raw["log_moment"],
                log_penalty=raw["log_penalty"],
                log_D=raw["log_D"],
                progress=progress,
                ret=raw["ret"],
            )
        )
    return rows


def main(argv: list[str] | None = None) -> None:
    """
    Print the trace of one run.

    :param argv: command-line arguments (None: ``sys.argv``)
    """
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n", type=int, default=11, help="episodes per batch")
    parser.add_argument("--inner", type=int, default=2, help="J, inner iterations")
    parser.add_argument("--capacity", type=int, default=1, help="C, batches in memory")
    parser.add_argument("--outer", type=int, default=15, help="outer iterations")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--float32-start",
        action="store_true",
        help="max_start_log_divergence = LOG_FLOAT32_MAX / 2: no step from a start whose log D exceeds it, as the original",
    )
    args = parser.parse_args(argv)
    for name in ("n", "inner", "capacity", "outer"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be an integer >= 1, got {getattr(args, name)}")
    limit = LOG_FLOAT32_MAX / 2 if args.float32_start else None
    rows = trace(args.n, args.inner, args.capacity, args.outer, args.seed, limit)
    header = ("j", "dist", "step", "cos_first", "log_moment", "log_penalty", "log_D", "progress", "return")
    print(" ".join(f"{h:>11}" for h in header))
    for row in rows:
        values = [row["j"], row["dist"], row["step"], row["cos_first"], row["log_moment"], row["log_penalty"], row["log_D"]]
        values += [row["progress"], row["ret"]]
        print(" ".join(f"{v:>11}" if isinstance(v, int) else f"{v:>11.3f}" for v in values))
    print(summary(rows))


def summary(rows: list[dict[str, Any]]) -> str:
    """
    One line over the inner iterations j >= 2: steps taken, their median length and direction, and the outer progress.

    :param rows: the rows of :func:`trace`
    """
    later = [row for row in rows if row["j"] > 1]
    taken = [row for row in later if row["step"] > 0]
    cosines = np.array([row["cos_first"] for row in taken if np.isfinite(row["cos_first"])])
    progress = np.array([row["progress"] for row in rows if np.isfinite(row["progress"])])
    parts = [f"j >= 2: {len(taken)} of {len(later)} take a step"]
    if taken:
        parts.append(f"median length {np.median([row['step'] for row in taken]):.3f}")
    if cosines.size:
        parts.append(f"mean cosine with the first step {cosines.mean():.3f}")
    if progress.size:
        behind = int((progress < 0).sum())
        parts.append(f"outer progress mean {progress.mean():.3f} ({behind} of {progress.size} behind the target)")
    return "; ".join(parts)


if __name__ == "__main__":
    main()
