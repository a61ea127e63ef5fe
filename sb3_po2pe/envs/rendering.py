"""The render modes of the package's own tasks (the cart-pole and the mountain car), which do not draw themselves."""

from typing import NoReturn

#: accepted at construction: ``"rgb_array"`` is what SB3 passes when an algorithm is given an env id
#: (``stable_baselines3.common.base_class.maybe_make_env``); ``render()`` then raises
ACCEPTED_RENDER_MODES = (None, "rgb_array")


def check_render_mode(task: str, render_mode: str | None) -> None:
    """
    :param task: the task's name, for the message
    :param render_mode: the constructor's ``render_mode``
    :raises ValueError: unless it is one of :data:`ACCEPTED_RENDER_MODES`
    """
    if render_mode not in ACCEPTED_RENDER_MODES:
        raise ValueError(
            f"render_mode: {task} does not render; accepted: {ACCEPTED_RENDER_MODES} (with 'rgb_array', render() "
            f"raises), got {render_mode!r}"
        )


def render_unavailable(task: str, render_mode: str | None) -> NoReturn:
    """What ``render()`` of the package's own tasks does: raise, naming the task."""
    raise NotImplementedError(
        f"{task} does not render (render_mode={render_mode!r}): it has no drawing; train and evaluate it without "
        "rendering (e.g. the zoo's enjoy with --no-render)"
    )
