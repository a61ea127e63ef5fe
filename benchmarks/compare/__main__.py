"""
``python -m benchmarks.compare``: run the thesis's comparisons on Ray and report them.

::

    python -m benchmarks.compare list
    python -m benchmarks.compare run fig5.1 --budget short --out runs/fig5.1
    python -m benchmarks.compare run peers --budget short --out runs/peers --num-cpus 2
    python -m benchmarks.compare run grid --algos po2pe trpo_modern --tasks RllabCartPole-v0 --seeds 0 1 2 \\
        --budget short --out runs/grid
    python -m benchmarks.compare run fig5.1 --budget thesis --out runs/fig5.1-thesis --address ray://head:10001
    python -m benchmarks.compare report runs/fig5.1 [--publish]
    python -m benchmarks.compare restore benchmarks/studies/fig5.1 --out runs/fig5.1
    python -m benchmarks.compare cost runs/fig5.1 runs/fig5.6 --cores 1 16 64

See ``docs/compare.md``.
"""

import argparse
import json
import math
import os
import platform
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from benchmarks.compare import algorithms, studies
from sb3_po2pe.common.validation import check_integer

PROG = "python -m benchmarks.compare"


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)

    commands.add_parser("list", help="the studies, budgets and algorithms, and which algorithms can run here")

    run = commands.add_parser("run", help="run a study (or an explicit grid) on Ray; resumable")
    run.add_argument("study", help=f"one of {sorted(studies.STUDIES)} or 'grid'")
    run.add_argument(
        "--budget",
        default="short",
        help=f"one of {list(studies.BUDGETS)}, or 'reduced' for fig5.4 and fig5.7 (default: short)",
    )
    run.add_argument("--out", required=True, type=Path, help="the study folder (results, tables)")
    run.add_argument("--address", default=None, help="join this Ray cluster (default: a local Ray on every core)")
    run.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray (default: every core)")
    run.add_argument("--retries", type=int, default=2, help="attempts after the first of a failing run (default 2)")
    run.add_argument("--seeds", type=int, nargs="+", default=None, help="other seeds than the budget's")
    run.add_argument("--tasks", nargs="+", default=None, help="a subset of the tasks (grid: the tasks)")
    run.add_argument("--algos", nargs="+", default=None, help="a subset of the algorithms (grid: the algorithms)")
    run.add_argument(
        "--settings",
        nargs="+",
        default=None,
        help="a subset of the study's settings, by name as 'list' gives them (e.g. fig5.7: 'n=50, J=1'; default: all)",
    )
    run.add_argument("--equal-timesteps", type=int, default=None, help="grid only: every run gets this step budget")
    run.add_argument("--original-logs", type=Path, default=None, help="the authors' logs (see 'report')")
    run.add_argument("--poll", type=float, default=60.0, help="seconds between progress lines (default 60)")

    report = commands.add_parser("report", help="figures and tables of a study folder")
    report.add_argument("out", type=Path, help="the study folder")
    report.add_argument(
        "--original-logs",
        type=Path,
        default=None,
        help="the authors' logs: a tidy checkpoints.csv or a checkout of their repository "
        "(default: $SB3_PO2PE_ORIGINAL_LOGS, else /work/cache/original_logs/checkpoints.csv if it exists)",
    )
    report.add_argument("--machine", default=None, help="the machine's description in the summary (default: its CPU count)")
    report.add_argument("--into", type=Path, default=None, help="where the figures and tables go (default: OUT/report)")
    report.add_argument(
        "--publish",
        action="store_true",
        help="write into benchmarks/studies/<study>/ and regenerate the study's part of benchmarks/RESULTS.md",
    )
    report.add_argument(
        "--replace",
        action="store_true",
        help="with --publish: publish even if the published report holds runs this folder does not (they are dropped)",
    )
    restore = commands.add_parser(
        "restore",
        help="copy the runs of a published study (or any study folder) into a study folder, to resume or extend it",
    )
    restore.add_argument("source", type=Path, help="a published study (benchmarks/studies/<study>/) or a study folder")
    restore.add_argument("--out", required=True, type=Path, help="the study folder that receives the runs")
    cost = commands.add_parser("cost", help="what study folders cost: measured runs, missing runs, hours on K cores")
    cost.add_argument("outs", type=Path, nargs="+", help="study folders")
    cost.add_argument("--cores", type=int, nargs="+", default=[1, 16, 64], help="machine or cluster sizes (default 1 16 64)")
    return parser


def _study(args: argparse.Namespace) -> studies.Study:
    if args.study == "grid":
        if not (args.algos and args.tasks and args.seeds):
            raise ValueError("grid: --algos, --tasks and --seeds are required (e.g. --algos po2pe ars --tasks X --seeds 0 1)")
        return studies.grid_study(args.algos, args.tasks, args.seeds, args.equal_timesteps)
    if args.equal_timesteps is not None:
        raise ValueError("--equal-timesteps: only with 'grid' (a named study's budgets are fixed)")
    return studies.get(args.study)


def prepare_folder(
    out: Path, study: studies.Study, budget: str, specs: Sequence[studies.RunSpec], unavailable: Sequence[Any], command: str
) -> None:
    """
    Create (or check) a study folder: one folder holds one study at one budget. The record describes every command
    run into the folder: the tasks, algorithms, settings, seeds and runs of the earlier ones are kept beside this
    one's (``command`` is the last, ``commands`` all of them).

    :raises ValueError: when the folder holds another study or budget
    """
    from benchmarks.compare import results

    path = out / "study.json"
    previous: dict[str, Any] = {}
    if path.is_file():
        previous = results.read_record(out)
        if (previous.get("study"), previous.get("budget")) != (study.name, budget):
            raise ValueError(
                f"--out: {out} holds the study {previous.get('study')!r} at budget {previous.get('budget')!r}, "
                f"not {study.name!r} at {budget!r}; use another folder"
            )
    out.mkdir(parents=True, exist_ok=True)
    record = {
        "study": study.name,
        "title": study.title,
        "figure": study.figure,
        "budget": budget,
        "x_axis": study.x_axis,
        "command": command,
        "algorithms": list(dict.fromkeys(spec.algorithm for spec in specs)),
        "tasks": list(dict.fromkeys(spec.task for spec in specs)),
        "settings": list(dict.fromkeys(spec.setting for spec in specs)),
        "seeds": list(dict.fromkeys(spec.seed for spec in specs)),
        "equal_timesteps": specs[0].equal_timesteps if specs else None,
        "machine": f"{os.cpu_count()} CPU cores, {platform.machine()}",
        "runs": [spec.run_id for spec in specs],
        "fingerprints": {spec.run_id: spec.fingerprint() for spec in specs},
        "unavailable": [vars(cell) for cell in unavailable],
    }
    # the folder's earlier commands (other tasks, algorithms, seeds; restored runs) stay described; a first command
    # too gets its ``commands`` and the study's order
    record = results.merge_records(previous, record)
    results.write_atomically(path, json.dumps(record, indent=1))


def command_line(argv: Sequence[str]) -> str:
    return " ".join([PROG, *(shlex.quote(str(a)) for a in argv)])


def check_run_arguments(args: argparse.Namespace) -> None:
    """
    Check the options of ``run`` that the study's expansion does not (the seeds are checked there), before anything
    is written.

    :raises ValueError: naming the option and what it accepts
    """
    check_integer("--retries", args.retries, 0)
    if args.num_cpus is not None:
        check_integer("--num-cpus", args.num_cpus, 1)
    if not (math.isfinite(args.poll) and args.poll > 0):
        raise ValueError(f"--poll must be a number > 0 (seconds between progress lines), got {args.poll!r}")
    if args.equal_timesteps is not None:
        check_integer("--equal-timesteps", args.equal_timesteps, 1)


def run_command(args: argparse.Namespace, argv: Sequence[str]) -> int:
    from benchmarks.compare import execution, original_logs, results

    check_run_arguments(args)
    study = _study(args)
    tasks = args.tasks if args.study != "grid" else None
    algos = args.algos if args.study != "grid" else None
    seeds = args.seeds if args.study != "grid" else None
    specs, unavailable = studies.expand(study, args.budget, seeds=seeds, tasks=tasks, algos=algos, settings=args.settings)
    for cell in unavailable:
        print(
            f"[{study.name}] unavailable, not run: {cell.algorithm} on {cell.task} ({cell.setting}): {cell.reason}; "
            "re-run the same command once it exists to add these runs",
            file=sys.stderr,
        )
    if not specs:
        print(f"[{study.name}] nothing can run", file=sys.stderr)
        return 1
    with results.study_lock(args.out, command_line(argv)):
        prepare_folder(args.out, study, args.budget, specs, unavailable, command_line(argv))
        outcome = execution.run(
            specs,
            args.out,
            address=args.address,
            num_cpus=args.num_cpus,
            retries=args.retries,
            poll=args.poll,
            label=study.name,
        )
        original = original_logs.for_study(args.out, args.original_logs)
        paths = results.write_tables(args.out, original)
    print(
        f"[{study.name}] {len(outcome.finished)} runs trained, {len(outcome.skipped)} already there, "
        f"{len(outcome.failed)} failed; tables: {paths[0]}, {paths[1]}",
        file=sys.stderr,
    )
    for run_id, error in outcome.failed.items():
        print(
            f"[{study.name}] FAILED: {run_id}: {error.splitlines()[0][:300]} (all attempts: {args.out / 'failures.jsonl'})",
            file=sys.stderr,
        )
    return 1 if outcome.failed else 0


def restore_command(source: Path, out: Path) -> int:
    """``python -m benchmarks.compare restore``: the finished runs of ``source`` copied into ``out``."""
    from benchmarks.compare import results

    results.check_destination(source, out)  # before anything is written
    with results.study_lock(out, command_line(["restore", str(source), "--out", str(out)])):
        copied = results.copy_runs(source, out)
        results.write_tables(out)
    kept = len(set(results.scan_runs(source).finished) - set(copied))
    print(f"restored {len(copied)} runs from {source} into {out} ({kept} already there, kept)", file=sys.stderr)
    return 0


def list_command() -> int:
    print("studies:")
    for study in studies.STUDIES.values():
        budgets = ", ".join(study.budgets)
        print(f"  {study.name:8s} {study.title}; algorithms {', '.join(study.algorithms)}; budgets {budgets}")
        if len(study.settings) > 1:
            print(f"           settings (--settings): {', '.join(repr(setting.name) for setting in study.settings)}")
    print("  grid     an explicit grid: --algos ... --tasks ... --seeds ... [--equal-timesteps N]")
    print("algorithms:")
    for algorithm in algorithms.ALGORITHMS.values():
        reason = algorithms.unavailable_reason(algorithm.name)
        state = "available" if reason is None else f"UNAVAILABLE ({reason})"
        print(f"  {algorithm.name:12s} {algorithm.description} [{algorithm.conf_name}]: {state}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    arguments = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(arguments)
    try:
        if args.command == "list":
            return list_command()
        if args.command == "run":
            return run_command(args, arguments)
        if args.command == "cost":
            from benchmarks.compare import cost

            for cores in args.cores:
                check_integer("--cores", cores, 1)
            print(cost.cost_table(args.outs, args.cores))
            return 0
        if args.command == "restore":
            return restore_command(args.source, args.out)
        from benchmarks.compare import report

        return report.report_command(
            args.out,
            original_logs=args.original_logs,
            into=args.into,
            publish=args.publish,
            machine=args.machine,
            replace=args.replace,
        )
    except ValueError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
