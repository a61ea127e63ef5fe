"""
Command line: the RL Zoo's own scripts with PO²PE registered.

``python -m sb3_po2pe.zoo <command> [zoo options]`` (or the ``sb3-po2pe-zoo`` console script) runs
``rl_zoo3``'s ``train``, ``enjoy``, ``record_video``, ``plot_train``, ``all_plots`` or
``plot_from_file`` unchanged, after :func:`~sb3_po2pe.zoo.registration.register` has added PO²PE and POIS to
the zoo's tables and :mod:`sb3_po2pe` has registered its Gymnasium tasks. Every zoo option passes
through; only two defaults differ, and only when the option is absent:

- ``train``: ``--conf-file`` defaults to the package's ``zoo_hyperparams/<algo>.yml`` when that file
  exists and either lists the ``--env`` or the zoo ships no file for ``--algo`` (so ``--algo po2pe``
  always uses ours, ``--algo trpo`` uses ours for the thesis's tasks and the zoo's elsewhere);
- ``enjoy`` and ``record_video``: ``--folder`` defaults to ``logs`` (where ``train`` writes) instead of
  ``rl-trained-agents`` (the zoo's pre-trained agents, downloaded from the Hugging Face hub, which has
  no PO²PE agents).

``record_video`` sets ``MUJOCO_GL=egl`` when no display is available and the variable is unset.
"""

import argparse
import os
import runpy
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Callable

import yaml

from sb3_po2pe.zoo.paths import conf_file
from sb3_po2pe.zoo.registration import register

PROG = "python -m sb3_po2pe.zoo"
COMMANDS = ("train", "enjoy", "record_video", "plot_train", "all_plots", "plot_from_file")
#: default of ``--folder`` for ``enjoy`` and ``record_video``: the default ``--log-folder`` of ``train``
DEFAULT_FOLDER = "logs"

USAGE = f"""usage: {PROG} {{{",".join(COMMANDS)}}} [options of the RL Zoo's script]

The RL Zoo's scripts with PO2PE and POIS registered (--algo po2pe, --algo pois). Examples:
  {PROG} train --algo po2pe --env RllabCartPole-v0
  {PROG} train --algo pois --env RllabCartPole-v0
  {PROG} train --algo po2pe --env RllabCartPole-v0 -conf po2pe_cartpole_n50.yml
  {PROG} enjoy --algo po2pe --env RllabCartPole-v0 --no-render
  {PROG} plot_train -a po2pe -e RllabCartPole-v0 -f logs -x episodes
`{PROG} <command> -h` lists the options of each command; see docs/zoo.md.
"""


def _zoo_ships_conf_file(algo: str) -> bool:
    import rl_zoo3

    package = Path(rl_zoo3.__file__).resolve().parent
    return any((folder / "hyperparams" / f"{algo}.yml").is_file() for folder in (package, package.parent))


def _lists_env(path: Path, env_id: str) -> bool:
    with open(path) as file_handler:
        content = yaml.safe_load(file_handler) or {}
    return env_id in content


def _parse_known(arguments: Sequence[str], *options: tuple[tuple[str, ...], str]) -> argparse.Namespace:
    """Read a few options of a zoo script without consuming anything (the zoo parses them again)."""
    parser = argparse.ArgumentParser(add_help=False)
    for flags, dest in options:
        parser.add_argument(*flags, dest=dest, type=str, default=None)
    namespace, _ = parser.parse_known_args(list(arguments))
    return namespace


def resolve_conf_file(arguments: Sequence[str]) -> str | None:
    """
    The ``--conf-file`` that ``train`` gets when the user gives none.

    :param arguments: the arguments of ``train``
    :return: the package's ``<algo>.yml`` when it exists and either lists ``--env`` or the zoo ships no
        file for ``--algo``; None (the zoo's default) otherwise or when ``--conf-file`` is given
    """
    namespace = _parse_known(arguments, (("--algo",), "algo"), (("--env",), "env"), (("-conf", "--conf-file"), "conf"))
    if namespace.conf is not None:
        return None
    algo = namespace.algo or "ppo"  # the zoo's defaults
    env_id = namespace.env or "CartPole-v1"
    ours = conf_file(algo)
    if ours is None:
        return None
    if not _zoo_ships_conf_file(algo) or _lists_env(ours, env_id):
        return str(ours)
    return None


def _package_file(value: str) -> str:
    """A bare yml file name that is not in the working directory names the package's file of that name."""
    if value.endswith((".yml", ".yaml")) and os.path.basename(value) == value and not os.path.exists(value):
        ours = conf_file(value)
        if ours is not None:
            print(f"sb3_po2pe.zoo: --conf-file {ours}", file=sys.stderr)
            return str(ours)
    return value


def _with_conf_file(arguments: list[str]) -> list[str]:
    resolved = []
    expect_value = False
    for token in arguments:
        if expect_value:
            token, expect_value = _package_file(token), False
        elif token in ("-conf", "--conf-file"):
            expect_value = True
        elif token.startswith(("-conf=", "--conf-file=")):
            flag, value = token.split("=", 1)
            token = f"{flag}={_package_file(value)}"
        resolved.append(token)
    path = resolve_conf_file(resolved)
    if path is None:
        return resolved
    print(f"sb3_po2pe.zoo: --conf-file {path}", file=sys.stderr)
    # first, so that a --conf-file the detection missed (an abbreviation) still wins
    return ["--conf-file", path, *resolved]


def _with_folder(arguments: list[str]) -> list[str]:
    namespace = _parse_known(arguments, (("-f", "--folder"), "folder"))
    if namespace.folder is None:
        return ["--folder", DEFAULT_FOLDER, *arguments]
    return arguments


def _run_record_video() -> None:
    if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
        os.environ["MUJOCO_GL"] = "egl"
    # a script (``if __name__ == "__main__":``), not a function
    runpy.run_module("rl_zoo3.record_video", run_name="__main__", alter_sys=True)


def _script(command: str) -> Callable[[], None]:
    if command == "train":
        from rl_zoo3.train import train

        return train
    if command == "enjoy":
        from rl_zoo3.enjoy import enjoy

        return enjoy
    if command == "record_video":
        return _run_record_video
    if command == "plot_train":
        from rl_zoo3.plots.plot_train import plot_train

        return plot_train
    if command == "all_plots":
        from rl_zoo3.plots.all_plots import all_plots

        return all_plots
    if command == "plot_from_file":
        from rl_zoo3.plots.plot_from_file import plot_from_file

        return plot_from_file
    raise ValueError(f"command must be one of {COMMANDS}, got {command!r}")


def main(argv: Sequence[str] | None = None) -> None:
    """
    Entry point of ``python -m sb3_po2pe.zoo`` and of the ``sb3-po2pe-zoo`` console script.

    :param argv: the command and its arguments (default: ``sys.argv[1:]``)
    """
    arguments = list(sys.argv[1:] if argv is None else argv)
    if not arguments or arguments[0] in ("-h", "--help"):
        print(USAGE)
        sys.exit(0 if arguments else 2)
    command, arguments = arguments[0], arguments[1:]
    if command not in COMMANDS:
        print(USAGE, file=sys.stderr)
        print(f"{PROG}: error: unknown command {command!r} (choose from {', '.join(COMMANDS)})", file=sys.stderr)
        sys.exit(2)

    register()
    if command == "train":
        arguments = _with_conf_file(arguments)
    elif command in ("enjoy", "record_video"):
        arguments = _with_folder(arguments)
    script = _script(command)
    # the zoo's scripts parse sys.argv
    sys.argv = [f"{PROG} {command}", *arguments]
    script()


if __name__ == "__main__":  # pragma: no cover
    main()
