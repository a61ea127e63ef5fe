"""
Named studies (one per figure of the thesis's Chapter 5, and ``peers``), the budget presets, and the expansion of
a study into its runs (:class:`RunSpec`: one training of one algorithm on one task with one setting and one seed).

Budgets:

- ``thesis``: the zoo files' own budget (the tables' iteration counts), the thesis's seeds;
- ``short``: fits a 2-core machine in well under an hour (the first 10 % of the thesis's iterations, at most
  1M environment steps a run, 5 seeds; ``peers``: 1M environment steps, 5 seeds, the six tasks);
- ``smoke``: seconds a run (2 iterations of small batches), for the tests;
- ``reduced`` (``fig5.4``, ``fig5.7``): the thesis's settings for as many iterations as fit on a 2-core machine (the
  Swimmer: 100 of 500; the small batches: at most 1000, i.e. the whole of n = 50's and the first 1000 of n = 11's
  5000), 5 seeds.
"""

import hashlib
import json
import numbers
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

from benchmarks.compare import algorithms, zoo_settings
from sb3_po2pe.common.importance_sampling import LOG_FLOAT32_MAX
from sb3_po2pe.common.validation import check_choice

#: seeds of Tables B.1-B.4 (the first 10 are those of Tables B.5-B.8 and B.10)
THESIS_SEEDS = (0, 3, 11, 16, 19, 42, 66, 72, 84, 87, 90, 123, 222, 343, 404, 452, 542, 875, 943, 999)
#: seeds of Table B.9
POWER_SEEDS = (0, 19, 42, 66, 72)
RLLAB_TASKS = (
    "RllabCartPole-v0",
    "RllabMountainCar-v0",
    "RllabInvertedDoublePendulum-v5",
    "RllabSwimmer-v5",
    "RllabHopper-v5",
    "RllabHalfCheetah-v5",
)
#: thresholds on the rolling-100 training mean for the steps-to-threshold tables (ours, not the thesis's)
THRESHOLDS: dict[str, tuple[float, ...]] = {
    "RllabCartPole-v0": (2500.0, 4500.0),
    "RllabMountainCar-v0": (-100.0, -70.0),
    # 4500: near what the best peer reaches at 1M steps (PPO 4638 on seed 0, 500 steps of about 9.3; beyond-the-thesis.md)
    "RllabInvertedDoublePendulum-v5": (500.0, 1000.0, 4500.0),
    # 90: issue 16's Swimmer target, near modern TRPO's 94 at 1M steps
    "RllabSwimmer-v5": (30.0, 40.0, 90.0),
    # 350: near modern TRPO's final returns at 1M steps (370, 364, 364 on seeds 0, 3, 11; 2026-12-17; nothing reached 500)
    "RllabHopper-v5": (100.0, 250.0, 350.0),
    # 1500: near modern TRPO's final returns at 1M steps (1423, 1939, 1846 on seeds 0, 3, 11; 2026-12-17)
    "RllabHalfCheetah-v5": (0.0, 500.0, 1500.0),
}
BUDGETS = ("smoke", "short", "thesis")


@dataclass(frozen=True)
class Budget:
    """
    How much of a study to run.

    :param name: ``smoke``, ``short`` or ``thesis``
    :param iteration_fraction: fraction of each zoo entry's iterations (``StopTrainingOnMaxIterations``) and
        ``n_timesteps`` to run
    :param max_iterations: at most this many iterations a run (None: no cap)
    :param max_timesteps: at most this many environment steps a run (None: no cap)
    :param equal_timesteps: every run gets exactly this step budget and no iteration limit (studies at equal
        environment steps); the other limits are then ignored
    :param n_seeds: the first this many of the study's seeds (None: all)
    :param tasks: a subset of the study's tasks (None: all)
    :param smoke: apply the algorithms' ``smoke_overrides`` (small batches)
    """

    name: str
    iteration_fraction: float = 1.0
    max_iterations: int | None = None
    max_timesteps: int | None = None
    equal_timesteps: int | None = None
    n_seeds: int | None = None
    tasks: tuple[str, ...] | None = None
    smoke: bool = False

    def apply(self, entry: dict[str, Any]) -> tuple[dict[str, Any], int, int | None]:
        """
        :param entry: a raw zoo entry
        :return: the entry with this budget, its ``n_timesteps`` and its iteration limit
        """
        if self.equal_timesteps is not None:
            steps, iterations = int(self.equal_timesteps), None
        else:
            steps = round(float(entry["n_timesteps"]) * self.iteration_fraction)
            iterations = zoo_settings.stop_iterations(entry)
            if iterations is not None:
                iterations = max(1, round(iterations * self.iteration_fraction))
            if self.max_iterations is not None:
                iterations = self.max_iterations if iterations is None else min(iterations, self.max_iterations)
            if self.max_timesteps is not None:
                steps = min(steps, int(self.max_timesteps))
        return zoo_settings.with_budget(entry, n_timesteps=steps, max_iterations=iterations), steps, iterations


ITERATION_BUDGETS = {
    "smoke": Budget("smoke", max_iterations=2, max_timesteps=2000, n_seeds=2, smoke=True),
    "short": Budget("short", iteration_fraction=0.1, max_timesteps=1_000_000, n_seeds=5),
    "thesis": Budget("thesis"),
}


@dataclass(frozen=True)
class Setting:
    """
    A variant of the algorithms' zoo entries within a study (e.g. the batch size of Figure 5.7).

    :param name: the name in tables and figures
    :param conf: algorithm -> another zoo file than its own
    :param overrides: algorithm -> entry values to change (``"*"``: every algorithm)
    :param algorithms: the algorithms this setting applies to (None: all of the study's)
    :param original: the setting of the authors' logs to overlay (see :mod:`benchmarks.compare.original_logs`;
        ``""`` their reference runs, None: no overlay)
    :param panel: the figure it is drawn in (settings of one panel share a figure)
    """

    name: str
    conf: Mapping[str, str] = field(default_factory=dict)
    overrides: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    algorithms: tuple[str, ...] | None = None
    original: str | None = ""
    panel: str = ""

    def entry_overrides(self, algorithm: str) -> dict[str, Any]:
        return {**self.overrides.get("*", {}), **self.overrides.get(algorithm, {})}


DEFAULT_SETTING = Setting("zoo")


@dataclass(frozen=True)
class Study:
    """
    A grid of algorithm × task × setting × seed.

    :param name: the name on the command line
    :param title: one line for figures and tables
    :param algorithms: the algorithms (see :mod:`benchmarks.compare.algorithms`)
    :param tasks: the tasks
    :param seeds: the seeds (a budget may take the first few)
    :param settings: the settings
    :param x_axis: ``episodes`` (the thesis's figures) or ``timesteps`` (equal environment steps)
    :param budgets: budget name -> budget
    :param figure: the thesis's figure it reproduces
    :param reference_setting: the setting the reference algorithm's other settings are paired against in the
        report (a study of one algorithm's variants: IS for PDIS, β = 1 for the other powers); None: none
    """

    name: str
    title: str
    algorithms: tuple[str, ...]
    tasks: tuple[str, ...]
    seeds: tuple[int, ...]
    settings: tuple[Setting, ...] = (DEFAULT_SETTING,)
    x_axis: str = "episodes"
    budgets: Mapping[str, Budget] = field(default_factory=lambda: dict(ITERATION_BUDGETS))
    figure: str | None = None
    reference_setting: str | None = None


def _figure(name: str, figure: str, title: str, algos: tuple[str, ...], task: str, seeds: Sequence[int], **kw: Any) -> Study:
    return Study(name, title, algos, (task,), tuple(seeds), figure=figure, **kw)


def _batch_setting(n: int, inner: int, float32_start: bool = False) -> Setting:
    """
    Figure 5.7's cell of batch size ``n`` and ``inner`` inner iterations; with ``float32_start`` PO²PE also takes no
    step from a start whose log D exceeds ``LOG_FLOAT32_MAX / 2``, as the original's float32 code did (its NaN
    gradient; ``max_start_log_divergence``, docs/chapter5.md claim 7).
    """
    confs = {algo: f"{algo}_cartpole_n{n}.yml" for algo in ("po2pe", "pois", "trpo", "trpo_episodes")}
    overrides: dict[str, Any] = {"inner_iterations": inner}
    if float32_start:
        overrides["max_start_log_divergence"] = LOG_FLOAT32_MAX / 2
    return Setting(
        f"n={n}, J={inner}" + (", float32 start" if float32_start else ""),
        conf=confs,
        overrides={"po2pe": overrides},
        algorithms=None if inner == 1 else ("po2pe",),
        original=f"n={n},J={inner}",
        panel=f"n={n}",
    )


#: the algorithms of the thesis's figures; its TRPO column is ``trpo_episodes`` (n complete episodes an update, as the
#: thesis ran it); the fixed-step ``trpo`` can be added with ``--algos`` (docs/compare.md)
THESIS = ("po2pe", "pois", "trpo_episodes")
STUDIES: dict[str, Study] = {
    study.name: study
    for study in (
        _figure("fig5.1", "Figure 5.1", "Cartpole, n = 100 (Table B.1)", THESIS, "RllabCartPole-v0", THESIS_SEEDS),
        _figure("fig5.2", "Figure 5.2", "Mountain Car (Table B.3)", THESIS, "RllabMountainCar-v0", THESIS_SEEDS),
        _figure(
            "fig5.3",
            "Figure 5.3",
            "Inverted Double Pendulum (Table B.2)",
            THESIS,
            "RllabInvertedDoublePendulum-v5",
            THESIS_SEEDS,
        ),
        _figure(
            "fig5.4",
            "Figure 5.4",
            "Swimmer (Table B.4)",
            THESIS,
            "RllabSwimmer-v5",
            THESIS_SEEDS,
            budgets={**ITERATION_BUDGETS, "reduced": Budget("reduced", max_iterations=100, n_seeds=5)},
        ),
        _figure("fig5.5", "Figure 5.5", "Hopper (Table B.5)", ("po2pe", "pois"), "RllabHopper-v5", THESIS_SEEDS[:10]),
        _figure(
            "fig5.6", "Figure 5.6", "Half-Cheetah (Table B.6)", ("po2pe", "pois"), "RllabHalfCheetah-v5", THESIS_SEEDS[:10]
        ),
        _figure(
            "fig5.7",
            "Figure 5.7",
            "Cartpole, small batches n = 50 and n = 11, J = 1, 2, 10 (Tables B.7, B.8)",
            THESIS,
            "RllabCartPole-v0",
            THESIS_SEEDS[:10],
            settings=tuple(
                setting
                for n in (50, 11)
                for inner in (1, 2, 10)
                for setting in (
                    (_batch_setting(n, inner),) if inner == 1 else (_batch_setting(n, inner), _batch_setting(n, inner, True))
                )
            ),
            budgets={**ITERATION_BUDGETS, "reduced": Budget("reduced", max_iterations=1000, n_seeds=5)},
        ),
        _figure(
            "fig5.8",
            "Figure 5.8",
            "Inverted Double Pendulum, h = (.)^beta (Table B.9)",
            ("po2pe",),
            "RllabInvertedDoublePendulum-v5",
            POWER_SEEDS,
            settings=tuple(
                Setting(
                    f"beta={beta:g}",
                    conf={"po2pe": "po2pe_idp_power.yml"},
                    overrides={"po2pe": {"power": beta}},
                    original="" if beta == 1 else None,
                )
                for beta in (0.1, 0.5, 1.0, 2.0, 4.0)
            ),
            reference_setting="beta=1",
        ),
        _figure(
            "fig5.9",
            "Figure 5.9",
            "Inverted Double Pendulum, PDIS against IS (Table B.10)",
            ("po2pe",),
            "RllabInvertedDoublePendulum-v5",
            THESIS_SEEDS[:10],
            settings=(Setting("IS"), Setting("PDIS", conf={"po2pe": "po2pe_idp_pdis.yml"}, original=None)),
            reference_setting="IS",
        ),
        Study(
            "peers",
            "PO²PE against the modern peers at equal environment steps",
            ("po2pe", "po2pe_fast", "ars", "trpo_modern", "ppo"),
            RLLAB_TASKS,
            THESIS_SEEDS[:10],
            x_axis="timesteps",
            budgets={
                "smoke": Budget("smoke", equal_timesteps=2000, n_seeds=2, tasks=("RllabCartPole-v0",), smoke=True),
                "short": Budget("short", equal_timesteps=1_000_000, n_seeds=5),
                "thesis": Budget("thesis", equal_timesteps=5_000_000),
            },
        ),
    )
}


def grid_study(algos: Sequence[str], tasks: Sequence[str], seeds: Sequence[int], equal_timesteps: int | None = None) -> Study:
    """
    An explicit grid (``run grid --algos ... --tasks ... --seeds ...``) with every algorithm's own zoo entry.

    :param algos: the algorithms
    :param tasks: the tasks
    :param seeds: the seeds
    :param equal_timesteps: give every run this step budget (x axis: steps); None: the zoo files' iterations
    :return: the study
    """
    for name in algos:
        algorithms.get(name)
    check_seeds(seeds)
    budgets: dict[str, Budget] = {name: replace(budget, n_seeds=None) for name, budget in ITERATION_BUDGETS.items()}
    if equal_timesteps is not None:
        budgets = {name: replace(budget, equal_timesteps=int(equal_timesteps)) for name, budget in budgets.items()}
        budgets["smoke"] = replace(budgets["smoke"], equal_timesteps=min(int(equal_timesteps), 2000))
    return Study(
        "grid",
        "grid: " + ", ".join(algos) + " on " + ", ".join(tasks),
        tuple(algos),
        tuple(tasks),
        tuple(int(seed) for seed in seeds),
        x_axis="timesteps" if equal_timesteps is not None else "episodes",
        budgets=budgets,
    )


def check_seeds(seeds: Iterable[Any]) -> None:
    """
    :raises ValueError: unless every seed is an integer in ``[0, 2**32)`` (what numpy, hence the zoo, accepts)
    """
    for seed in seeds:
        if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or not 0 <= int(seed) < 2**32:
            raise ValueError(f"seeds must be integers in [0, 2**32), got {seed!r}")


def get(name: str) -> Study:
    """
    :param name: a study's name
    :return: the study
    :raises ValueError: for an unknown name
    """
    check_choice("study", name, sorted(STUDIES))
    return STUDIES[name]


@dataclass(frozen=True)
class RunSpec:
    """
    One training: everything the run needs, so that it can run on any Ray node.

    :param study: the study's name
    :param budget: the budget's name
    :param algorithm: the algorithm's name
    :param zoo_algo: the zoo's ``--algo``
    :param task: the task
    :param setting: the setting's name
    :param seed: the seed
    :param conf_name: the zoo file the entry comes from
    :param entry: the zoo entry, budget and setting applied (written to the run's own zoo file)
    :param n_timesteps: the zoo's ``-n``
    :param max_iterations: the iteration limit of the entry's stop callback (None: none)
    :param equal_timesteps: the step budget common to all runs, if the study compares at equal steps
    """

    study: str
    budget: str
    algorithm: str
    zoo_algo: str
    task: str
    setting: str
    seed: int
    conf_name: str
    entry: dict[str, Any]
    n_timesteps: int
    max_iterations: int | None
    equal_timesteps: int | None = None

    @property
    def run_id(self) -> str:
        """A file-system name unique within a study."""
        setting = re.sub(r"[^A-Za-z0-9.=-]+", "_", self.setting).strip("_")
        return f"{self.algorithm}__{self.task}__{setting}__seed{self.seed}"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> "RunSpec":
        return cls(**dict(values))

    def fingerprint(self) -> str:
        """A hash of what decides the run's result (to tell a finished run made with other settings)."""
        text = json.dumps({k: v for k, v in self.to_dict().items() if k != "study"}, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Unavailable:
    """A cell of a study that cannot run yet, and why."""

    algorithm: str
    task: str
    setting: str
    reason: str


def _chosen_settings(study: Study, settings: Iterable[str] | None, algos: Iterable[str] | None) -> tuple[str, ...]:
    """
    :return: the names of the settings to run (default: all the study's)
    :raises ValueError: for an unknown name, or a setting named that runs none of the algorithms named
    """
    names = [setting.name for setting in study.settings]
    chosen = tuple(settings) if settings else tuple(names)
    for name in chosen:
        check_choice(f"settings of {study.name}", name, names)
    if settings and algos:  # a setting named on purpose with only algorithms it does not run: say so
        algos = list(algos)
        for setting in study.settings:
            if setting.name in chosen and setting.algorithms is not None and not set(setting.algorithms) & set(algos):
                raise ValueError(
                    f"settings: {setting.name!r} of {study.name} runs only {list(setting.algorithms)}, "
                    f"not the algorithms given ({algos})"
                )
    return chosen


def expand(
    study: Study,
    budget_name: str,
    *,
    seeds: Iterable[int] | None = None,
    tasks: Iterable[str] | None = None,
    algos: Iterable[str] | None = None,
    settings: Iterable[str] | None = None,
) -> tuple[list[RunSpec], list[Unavailable]]:
    """
    The runs of a study at a budget.

    :param study: the study
    :param budget_name: ``smoke``, ``short`` or ``thesis``
    :param seeds: other seeds than the budget's
    :param tasks: a subset of the tasks (default: the budget's)
    :param algos: a subset of the algorithms
    :param settings: a subset of the study's settings, by name (default: all; e.g. fig5.7's ``"n=50, J=1"``)
    :return: the runs, and the cells that cannot run yet
    :raises ValueError: for an unknown budget, task, algorithm or setting, before any work is done
    """
    check_choice("budget", budget_name, list(study.budgets))
    chosen_settings = _chosen_settings(study, settings, algos)
    budget = study.budgets[budget_name]
    chosen_tasks = tuple(tasks) if tasks else (budget.tasks or study.tasks)
    chosen_algos = tuple(algos) if algos else study.algorithms
    for name in chosen_algos:
        algorithms.get(name)
    import gymnasium as gym

    import sb3_po2pe  # noqa: F401  (registers the package's tasks)

    unknown = [task for task in chosen_tasks if task not in gym.envs.registry]
    if unknown:
        raise ValueError(f"tasks: {unknown} are not registered Gymnasium ids; the study's tasks: {list(study.tasks)}")
    chosen_seeds = tuple(seeds) if seeds else study.seeds[: budget.n_seeds]
    check_seeds(chosen_seeds)
    chosen_seeds = tuple(int(seed) for seed in chosen_seeds)
    specs, unavailable = [], []
    for task in chosen_tasks:
        for setting in (setting for setting in study.settings if setting.name in chosen_settings):
            for name in chosen_algos:
                if setting.algorithms is not None and name not in setting.algorithms:
                    continue
                algorithm = algorithms.get(name)
                conf_name = setting.conf.get(name, algorithm.conf_name)
                reason = algorithms.unavailable_reason(name, task, conf_name)
                if reason is not None:
                    unavailable.append(Unavailable(name, task, setting.name, reason))
                    continue
                entry = zoo_settings.read_entry(algorithm.zoo_algo, task, algorithms.conf_path(name, conf_name))
                overrides = setting.entry_overrides(name)
                entry.update(overrides)
                if budget.smoke:
                    entry.update(algorithm.smoke_overrides)
                if "n_envs" not in overrides:  # an equal-steps study keeps the episodic algorithms on one env
                    entry = zoo_settings.on_native_envs(entry, task, episodic=budget.equal_timesteps is None)
                entry, n_timesteps, max_iterations = budget.apply(entry)
                for seed in chosen_seeds:
                    specs.append(
                        RunSpec(
                            study=study.name,
                            budget=budget.name,
                            algorithm=name,
                            zoo_algo=algorithm.zoo_algo,
                            task=task,
                            setting=setting.name,
                            seed=seed,
                            conf_name=conf_name,
                            entry=entry,
                            n_timesteps=n_timesteps,
                            max_iterations=max_iterations,
                            equal_timesteps=budget.equal_timesteps,
                        )
                    )
    return specs, unavailable
