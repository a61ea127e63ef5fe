"""
Optuna samplers and converters of PO²PE, POIS and EpisodicTRPO hyper-parameters for the RL Zoo's ``-optimize``.

The zoo calls a sampler with the trial only; the entry of the zoo file it optimises (the hyper-parameters it keeps
fixed) reaches the samplers through :func:`sampling_entry`, which :func:`install` makes the zoo's
``ExperimentManager.objective`` set for every trial. The PO²PE sampler draws only what the entry allows (no power
or direction with ``estimator: pdis``, no bisection with ``step_rule: bound``, no natural gradient without a
``LinearPolicy``), and prunes a trial whose hyper-parameters together with the entry's would be refused at
construction, instead of letting the error end the whole search.
"""

import contextlib
import contextvars
import functools
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # optuna is imported by the zoo itself; keep this module importable without it
    import optuna

#: Search space of :func:`sample_po2pe_params` (bounds of the continuous ones, choices of the others).
ONE_MINUS_DELTA_RANGE = (1e-3, 0.6)  # δ in [0.4, 0.999], log-uniform in 1 - δ (thesis tables: 0.4 ... 0.99)
STEP_SIZE_RANGE = (0.1, 4.0)  # ε0, log-uniform (thesis: 1.0 and 2.0)
LOG_STD_INIT_RANGE = (-2.0, 0.0)  # fixed log-std of the LinearPolicy (thesis: -1 ... -0.03)
N_EPISODES_CHOICES = (5, 10, 20, 50, 100)  # n (thesis: 11, 50, 100)
POWER_CHOICES = (0.1, 0.5, 1.0, 2.0, 4.0)  # β of h = R^β (thesis §5.3, Table B.9)
CAPACITY_CHOICES = (1, 2, 3, 5)  # C, batches in the memory (thesis: 1)
# beyond the thesis (docs/beyond-the-thesis.md)
MAX_LOG_DIVERGENCE_RANGE = (10.0, 400.0)  # the trust region on log D, log-uniform (reference: 88.72)
STEP_SEARCH_CHOICES = ("halving", "bisection")
DIRECTION_CHOICES = ("gradient", "natural")

#: Search space of :func:`sample_pois_params` (with LOG_STD_INIT_RANGE and N_EPISODES_CHOICES).
POIS_ONE_MINUS_DELTA_RANGE = (1e-2, 0.95)  # δ in [0.05, 0.99] (POIS column of the thesis tables: 0.1 ... 0.99)
POIS_MAX_OFFLINE_ITERATIONS_CHOICES = (5, 10, 20)  # thesis: 10

#: Search space of :func:`sample_trpo_episodes_params` (with LOG_STD_INIT_RANGE and N_EPISODES_CHOICES).
TARGET_KL_RANGE = (1e-3, 0.1)  # log-uniform (thesis "Max KL": 0.001 and 0.01)
GAE_LAMBDA_CHOICES = (0.9, 0.95, 0.98, 1.0)  # thesis: 1


#: the zoo entry (preprocessed hyper-parameters) of the trial being sampled; None outside of an objective
_ENTRY: contextvars.ContextVar[dict[str, Any] | None] = contextvars.ContextVar("sb3_po2pe_zoo_entry", default=None)


@contextlib.contextmanager
def sampling_entry(entry: dict[str, Any] | None) -> Iterator[None]:
    """
    Make ``entry`` (the hyper-parameters of the zoo file's entry being optimised) what the samplers see.

    :param entry: the entry (keyword arguments of the algorithm, ``policy`` included), or None
    """
    token = _ENTRY.set(dict(entry) if entry is not None else None)
    try:
        yield
    finally:
        _ENTRY.reset(token)


def _with_entry(objective: Callable[..., float]) -> Callable[..., float]:
    @functools.wraps(objective)
    def wrapped(self: Any, trial: Any) -> float:
        with sampling_entry(self._hyperparams):
            return objective(self, trial)

    wrapped.__wrapped_by_sb3_po2pe__ = True  # type: ignore[attr-defined]
    return wrapped


def install() -> None:
    """Make the zoo's ``ExperimentManager.objective`` give every trial's entry to the samplers (idempotent)."""
    import rl_zoo3.exp_manager

    manager = rl_zoo3.exp_manager.ExperimentManager
    if not getattr(manager.objective, "__wrapped_by_sb3_po2pe__", False):
        manager.objective = _with_entry(manager.objective)  # type: ignore[method-assign]


def is_installed() -> bool:
    """:return: whether :func:`install` is in effect"""
    import rl_zoo3.exp_manager

    return bool(getattr(rl_zoo3.exp_manager.ExperimentManager.objective, "__wrapped_by_sb3_po2pe__", False))


def _prune_if_invalid(cls: type, check: Callable[..., None], entry: dict[str, Any], sampled: dict[str, Any]) -> None:
    """
    Raise ``optuna.TrialPruned`` (with the reason) when the sampled values together with the entry's would be refused
    by ``cls``'s construction-time checks (those of the base class and ``check``), so that one invalid combination
    prunes its trial instead of ending the search.
    """
    import optuna

    from sb3_po2pe.common.episodic_algorithm import check_construction_arguments

    try:
        check_construction_arguments(cls, check, **{**entry, **sampled})
    except ValueError as error:
        raise optuna.TrialPruned(f"invalid hyper-parameters with the zoo entry's: {error}") from error


def convert_params(sampled_params: dict[str, Any]) -> dict[str, Any]:
    """
    Turn the values an Optuna trial sampled (``trial.params``) into keyword arguments of the algorithm (PO2PE, POIS or
    EpisodicTRPO: :func:`convert_po2pe_params`, :func:`convert_pois_params` and :func:`convert_trpo_episodes_params`
    are this function).

    Used by the samplers and by the zoo when it loads a trial (``--storage``, ``--study-name``, ``--trial-id``).
    ``one_minus_delta`` becomes ``delta``; ``log_std_init`` goes into ``policy_kwargs``; every other key is passed
    through.

    :param sampled_params: the sampled values, keyed by their Optuna names
    :return: the algorithm's hyper-parameters
    """
    hyperparams = dict(sampled_params)
    if "one_minus_delta" in hyperparams:
        hyperparams["delta"] = 1.0 - hyperparams.pop("one_minus_delta")
    if "log_std_init" in hyperparams:
        hyperparams["policy_kwargs"] = dict(log_std_init=hyperparams.pop("log_std_init"))
    return hyperparams


convert_po2pe_params = convert_params
convert_pois_params = convert_params
convert_trpo_episodes_params = convert_params


def sample_po2pe_params(trial: "optuna.Trial", n_actions: int, n_envs: int, additional_args: dict[str, Any]) -> dict[str, Any]:
    """
    Sample PO²PE hyper-parameters: δ (through ``1 - δ``, log-uniform), the step size ε0, the number of
    episodes per batch n, the log-std of the (fixed-std) policy, the power β and the capacity C; and, beyond the
    thesis, the threshold ``max_log_divergence`` (log-uniform), the step search (halving or bisection) and the
    direction (gradient or natural gradient). Only what the zoo entry allows is sampled (:func:`sampling_entry`): no
    power and no direction with ``estimator: pdis``, no bisection with ``step_rule: bound``, no natural gradient for
    another policy than ``LinearPolicy``; a trial whose values the construction would refuse with the entry's is
    pruned (``optuna.TrialPruned``).

    The sampled ``policy_kwargs`` (``dict(log_std_init=…)``) *replace* the ones of the yml file during
    the search: the ``LinearPolicy`` defaults (linear, no bias, zero init, fixed std) hold for every
    other policy option.

    :param trial: the Optuna trial
    :param n_actions: dimension of the action space (unused)
    :param n_envs: number of environments (unused)
    :param additional_args: extra information from the zoo (unused)
    :return: PO2PE keyword arguments
    """
    from sb3_po2pe import PO2PE
    from sb3_po2pe.po2pe.po2pe import check_hyperparameters

    entry = _ENTRY.get() or {}
    pdis = entry.get("estimator", "is") == "pdis"
    sampled: dict[str, Any] = {
        "one_minus_delta": trial.suggest_float("one_minus_delta", *ONE_MINUS_DELTA_RANGE, log=True),
        "step_size": trial.suggest_float("step_size", *STEP_SIZE_RANGE, log=True),
        "n_episodes": trial.suggest_categorical("n_episodes", list(N_EPISODES_CHOICES)),
        "log_std_init": trial.suggest_float("log_std_init", *LOG_STD_INIT_RANGE),
    }
    if not pdis:  # the per-decision objective needs h = Id
        sampled["power"] = trial.suggest_categorical("power", list(POWER_CHOICES))
    sampled["capacity"] = trial.suggest_categorical("capacity", list(CAPACITY_CHOICES))
    sampled["max_log_divergence"] = trial.suggest_float("max_log_divergence", *MAX_LOG_DIVERGENCE_RANGE, log=True)
    if entry.get("step_rule", "divergence") != "bound":  # bisection needs a divergence threshold
        sampled["step_search"] = trial.suggest_categorical("step_search", list(STEP_SEARCH_CHOICES))
    if not pdis and entry.get("policy", "LinearPolicy") == "LinearPolicy":  # natural: a mean linear in its parameters
        sampled["direction"] = trial.suggest_categorical("direction", list(DIRECTION_CHOICES))
    # display the true value of δ in the study
    trial.set_user_attr("delta", 1.0 - sampled["one_minus_delta"])
    params = convert_po2pe_params(sampled)
    _prune_if_invalid(PO2PE, check_hyperparameters, entry, params)
    return params


def sample_pois_params(trial: "optuna.Trial", n_actions: int, n_envs: int, additional_args: dict[str, Any]) -> dict[str, Any]:
    """
    Sample POIS hyper-parameters: δ (through ``1 - δ``, log-uniform), the number of episodes per batch n, the log-std
    of the (fixed-std) policy and the number of offline iterations. As for PO²PE, the sampled ``policy_kwargs``
    replace the ones of the yml file during the search.

    :param trial: the Optuna trial
    :param n_actions: dimension of the action space (unused)
    :param n_envs: number of environments (unused)
    :param additional_args: extra information from the zoo (unused)
    :return: POIS keyword arguments
    """
    from sb3_po2pe import POIS
    from sb3_po2pe.pois.pois import check_hyperparameters

    one_minus_delta = trial.suggest_float("one_minus_delta", *POIS_ONE_MINUS_DELTA_RANGE, log=True)
    n_episodes = trial.suggest_categorical("n_episodes", list(N_EPISODES_CHOICES))
    log_std_init = trial.suggest_float("log_std_init", *LOG_STD_INIT_RANGE)
    max_offline_iterations = trial.suggest_categorical("max_offline_iterations", list(POIS_MAX_OFFLINE_ITERATIONS_CHOICES))
    trial.set_user_attr("delta", 1.0 - one_minus_delta)
    params = convert_pois_params(
        {
            "one_minus_delta": one_minus_delta,
            "n_episodes": n_episodes,
            "log_std_init": log_std_init,
            "max_offline_iterations": max_offline_iterations,
        }
    )
    _prune_if_invalid(POIS, check_hyperparameters, _ENTRY.get() or {}, params)
    return params


def sample_trpo_episodes_params(
    trial: "optuna.Trial", n_actions: int, n_envs: int, additional_args: dict[str, Any]
) -> dict[str, Any]:
    """
    Sample EpisodicTRPO hyper-parameters: the trust region ``target_kl`` (log-uniform), the number of episodes per
    batch n, GAE's λ and the log-std of the (fixed-std) policy. The sampled ``policy_kwargs`` replace the ones of the
    yml file during the search (``LinearActorCriticPolicy``'s defaults, linear actor and MLP critic [64, 64], hold).

    :param trial: the Optuna trial
    :param n_actions: dimension of the action space (unused)
    :param n_envs: number of environments (unused)
    :param additional_args: extra information from the zoo (unused)
    :return: EpisodicTRPO keyword arguments
    """
    target_kl = trial.suggest_float("target_kl", *TARGET_KL_RANGE, log=True)
    n_episodes = trial.suggest_categorical("n_episodes", list(N_EPISODES_CHOICES))
    gae_lambda = trial.suggest_categorical("gae_lambda", list(GAE_LAMBDA_CHOICES))
    log_std_init = trial.suggest_float("log_std_init", *LOG_STD_INIT_RANGE)
    return convert_trpo_episodes_params(
        {"target_kl": target_kl, "n_episodes": n_episodes, "gae_lambda": gae_lambda, "log_std_init": log_std_init}
    )
