"""The ``wipmj`` command line.  Exit codes: 0 success, 1 a check failed, 2 usage or input error."""

from __future__ import annotations

import argparse
import contextlib
import errno
import importlib
import json
import math
import os
import signal
import sys
import textwrap
import threading
from pathlib import Path

from wipmj import progress
from wipmj.assembly import episode_sinks
from wipmj.output import RerunError, atomic_path, check_replaceable, exclusive, write_json

EXIT_OK, EXIT_CHECK_FAILED, EXIT_USAGE = 0, 1, 2
PLOT_SAMPLES = 200_000  # --plot draws at most this many samples (every m-th step of a longer run)
LOOPBACK, FOXGLOVE_PORT = (
    "127.0.0.1",
    8765,
)  # Foxglove's default WebSocket port; nothing beyond this machine unless asked


class UsageError(Exception):
    """Bad command-line input; printed as one line, exit code 2."""


# Output directories this command holds (output.exclusive); main() releases them when the command ends.
_LOCKS = contextlib.ExitStack()


def _writable(path: str | None, what: str) -> Path | None:
    """Fail before any work if an output path cannot be written (nothing is created or truncated)."""
    if path is None:
        return None
    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    try:
        if p.is_dir():
            raise UsageError(f"{what} {path!r} is a directory; expected a file path")
        if not parent.is_dir():
            raise UsageError(f"{what} {path!r}: directory {str(parent)!r} does not exist")
        if not os.access(parent, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
            raise UsageError(f"{what} {path!r} is not writable")
        if not p.exists():
            _name_fits(parent, p.name)
    except OSError as exc:  # a name too long for the filesystem, a loop of links ...
        raise UsageError(f"{what} {str(path)[:80]!r}: {exc.strerror or exc}") from None
    check_replaceable(p, what)
    return p


def _name_fits(directory: Path, name: str) -> None:
    """OSError (ENAMETOOLONG) unless the filesystem of directory takes a file of this name."""
    limit = os.pathconf(directory, "PC_NAME_MAX")
    if len(os.fsencode(name)) + len(".tmp") + 10 > limit:  # with the temporary name output.atomic adds
        raise OSError(errno.ENAMETOOLONG, f"file name too long (over {limit} bytes with its temporary suffix)")


def _check_jobs(jobs: int) -> None:
    """UsageError below 1; one line of warning above the machine's cores (the pools never start more
    workers than there are tasks)."""
    if jobs < 1:
        raise UsageError(f"--jobs {jobs}: expected an integer >= 1")
    cores = os.cpu_count() or 1
    if jobs > cores:
        sys.stderr.write(f"wipmj: --jobs {jobs} is more than this machine's {cores} cores; the workers share them\n")


def _check_positive(value: float | None, flag: str, expected: str) -> None:
    """UsageError unless value is None or a finite number > 0."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise UsageError(f"{flag} {value}: expected {expected}")


def cmd_model_check(args) -> int:
    from wipmj.robot import model, modelcheck

    json_path = _writable(args.json, "--json")
    if args.states < 1:
        raise UsageError(f"--states {args.states}: expected an integer >= 1")
    result = modelcheck.run(model.load_model(args.model), n_states=args.states, seed=args.seed)
    print(modelcheck.format_table(result))
    failed = modelcheck.failures(result)
    print("model-check: " + ("passed (every figure within docs/model.md's bound)" if not failed else
                             "FAILED: " + "; ".join(failed)))  # fmt: skip
    if json_path:
        write_json(json_path, {**result, "passed": not failed, "failures": failed})
    return EXIT_CHECK_FAILED if failed else EXIT_OK


def _start_time_ns(text: str) -> int:
    """--start-time as nanoseconds since the Unix epoch (0: simulated time)."""
    import datetime
    import time

    if text == "0":
        return 0
    if text == "now":
        return time.time_ns()
    try:
        when = datetime.datetime.fromisoformat(text)
    except ValueError:
        when = None
    if when is None or when.tzinfo is None or when.timestamp() < 0:
        raise UsageError(f"--start-time {text!r}: expected 0, now, or an ISO 8601 time with its zone after 1970, "
                         "such as 2026-12-18T14:00:00+00:00")  # fmt: skip
    return int(when.timestamp()) * 1_000_000_000 + when.microsecond * 1000


def cmd_run(args) -> int:
    from wipmj import assembly, catalog, scenario
    from wipmj.loop import metrics, timeline
    from wipmj.robot import plants

    json_path = _writable(args.json, "--json")
    plot_path = _writable(args.plot, "--plot")
    if args.plant not in plants.PLANTS:
        raise UsageError(f"unknown plant {args.plant!r}; available: {', '.join(plants.PLANTS)}")
    if problem := catalog.name_problem(args.controller):
        raise UsageError(problem)
    sc = scenario.load(args.scenario)
    _check_positive(args.duration, "--duration", "a number of seconds > 0")
    if args.duration is not None:
        sc = scenario.replace_duration(sc, args.duration)
    mcap_path = _writable(args.mcap, "--mcap")
    rrd_path = _writable(args.rrd, "--rrd")
    if sum(bool(o) for o in (args.rrd, args.rerun, args.rerun_connect)) > 1:
        raise UsageError("choose one Rerun output: --rrd FILE, --rerun or --rerun-connect URL")
    _check_positive(args.log_rate, "--log-rate", "a rate in Hz > 0")
    start_ns = _start_time_ns(args.start_time)
    from wipmj.loop.runner import run_episode

    plant, ctrl = assembly.build(args.plant, args.model, args.controller, sc)
    timeline.check(sc, plant.dt, args.log_rate)
    live = (args.foxglove_host, args.foxglove_port) if args.foxglove else None
    if not args.foxglove and (args.foxglove_host != LOOPBACK or args.foxglove_port != FOXGLOVE_PORT):
        raise UsageError("--foxglove-host and --foxglove-port need --foxglove")
    if not 0 <= args.foxglove_port <= 65535:
        raise UsageError(f"--foxglove-port {args.foxglove_port}: expected a port number 0-65535 (0: any free port)")
    sinks = episode_sinks(
        args.model, plant, ctrl, sc, mcap_path, args.log_rate, rrd_path, args.rerun, args.rerun_connect, live, start_ns
    )
    if live:  # the address, even with --quiet: without it nobody can connect
        port = next(s.server.port for s in sinks if getattr(s, "server", None))
        host = f"[{args.foxglove_host}]" if ":" in args.foxglove_host else args.foxglove_host
        if args.foxglove_host in ("0.0.0.0", "::"):
            print(f"wipmj: the Foxglove server listens on every network interface ({args.foxglove_host}): "
                  "anyone who can reach this machine can watch the run", file=sys.stderr)  # fmt: skip
        print(f"Foxglove: ws://{host}:{port} (in Foxglove: Open connection, Foxglove WebSocket;"
              " paced to real time)", flush=True)  # fmt: skip
    ep = run_episode(
        plant, ctrl, sc, progress=progress.steps(f"{sc.name} on {args.plant}"), sinks=sinks, engine=args.engine,
        keep=PLOT_SAMPLES if plot_path else 0,  # the summary is taken in as the run goes: memory stays flat
    )  # fmt: skip
    summary = metrics.summarize(ep)
    for sink in sinks:
        sink.close(summary)
    if ep.error_traceback and args.traceback:
        sys.stderr.write(ep.error_traceback)
    print(metrics.format_summary(summary))
    interrupted = ep.status == "interrupted"
    if mcap_path:
        print(f"log: {mcap_path}" + (" (interrupted: file finished properly)" if interrupted else ""))
    if rrd_path:
        print(f"rerun recording: {rrd_path} (open with: rerun {rrd_path})")
    if json_path:
        write_json(json_path, summary)
    if plot_path:
        from wipmj.studies import plots

        title = f"{sc.name}: {args.controller} on {args.plant}"
        plots.plot_episodes([ep], [f"{args.plant}"], plot_path, title=title, **assembly.figure_context(plant, ctrl))
        print(f"figure: {plot_path}")
    if interrupted:
        from wipmj.loop import runner

        return 128 + (runner.interrupt_signal or signal.SIGINT)
    return EXIT_OK if summary["converged"] else EXIT_CHECK_FAILED


def cmd_replay(args) -> int:
    from wipmj.logs import rerun_view

    rrd_path = _writable(args.rrd, "--rrd")
    if sum(bool(o) for o in (args.rrd, args.rerun, args.rerun_connect)) > 1:
        raise UsageError("choose one Rerun output: --rrd FILE, --rerun or --rerun-connect URL")
    if not (rrd_path or args.rerun or args.rerun_connect):
        raise UsageError("replay needs an output: --rrd OUT.rrd, --rerun or --rerun-connect URL")
    with contextlib.ExitStack() as stack:  # an existing --rrd is replaced only by a whole replay
        rrd_tmp = stack.enter_context(atomic_path(rrd_path)) if rrd_path else None

        def open_recording(log):
            return rerun_view.open_stream(
                f"wipmj/{log.meta.get('scenario', 'replay')}", rrd=rrd_tmp, spawn=args.rerun, connect=args.rerun_connect
            )

        bar = None

        def report(samples, log):
            nonlocal bar
            bar = bar or progress.bar(log.expected_samples(), "replay", unit="sample")
            bar.update(samples - bar.n)

        log, rec, samples = rerun_view.replay(args.file, open_recording, progress=report)
        if bar is not None:
            bar.close()
        try:
            rec.flush()
            rec.disconnect()  # the file sink closed before the rename
        except RuntimeError as exc:  # rerun-sdk: nothing listening at --rerun-connect's address
            raise RerunError(
                f"{str(exc).splitlines()[0]} (is a viewer listening? rerun --serve-web, or --rrd FILE)"
            ) from None
    print(
        f"replayed {samples} samples ({log.duration_s():.2f} s) of {log.meta.get('scenario')} on "
        f"{log.meta.get('plant')} with {log.meta.get('controller')}" + (f" to {rrd_path}" if rrd_path else "")
    )
    if not log.complete:
        print(recovery_line(log))
    return EXIT_OK


def recovery_line(log) -> str:
    """One line saying how much of a truncated episode was recovered."""
    expected = log.expected_duration_s()
    got = log.duration_s()
    if expected:
        return (
            f"truncated file: recovered {got:.2f} s of {expected:.2f} s ({100 * got / expected:.0f} % of the episode)"
        )
    return f"truncated file: recovered {got:.2f} s"


def cmd_inspect(args) -> int:
    from wipmj.logs import mcaplog

    log = mcaplog.read_log(args.file, topics=set())  # counts, metadata and the /truth span: no message kept
    m = log.meta
    print(f"{args.file}: wipmj log, {'complete' if log.complete else 'TRUNCATED'}")
    print(
        f"  scenario {m.get('scenario')}, plant {m.get('plant')}, controller {m.get('controller')}, "
        f"seed {m.get('seed')}"
    )
    print(
        f"  wipmj {m.get('wipmj')}, mujoco {m.get('mujoco')}, git {m.get('git_commit') or 'unknown'}, "
        f"dt {m.get('dt_s')} s, logged every {m.get('log_every')} step(s), log format {log.format()}"
    )
    print(f"  duration {log.duration_s():.3f} s; attachments: {', '.join(sorted(log.attachments)) or 'none'}")
    print("  channels:")
    for topic, count in sorted(log.counts.items()):
        name, encoding = log.schemas.get(topic, ("?", "?"))
        print(f"    {topic:12s} {count:8d} messages  {name} ({encoding})")
    if log.summary:
        s = log.summary
        print(
            f"  result: {s.get('status')}, converged {s.get('converged')}, t_converge {s.get('t_converge_s')} s, "
            f"max |alpha| {s.get('max_abs_tilt_deg', float('nan')):.2f} deg, "
            f"peak torque {s.get('peak_wheel_torque_nm', float('nan')):.2f} N m, "
            f"saturation {100 * s.get('saturation_fraction', 0):.1f} %"
        )
    else:
        print("  result: no summary record (" + recovery_line(log) + ")")
    return EXIT_OK


def cmd_claims(args) -> int:
    """validate --suite claims: the paper's claims, each on every plant (docs/claims.md)."""
    from wipmj.studies import claims, study

    for case in args.case or []:
        if case not in claims.CLAIMS:
            raise UsageError(f"unknown claim {case!r} in suite 'claims'; available: {', '.join(claims.CLAIMS)}")
    _check_jobs(args.jobs)
    _check_positive(args.duration, "--duration", "a number of seconds > 0")
    controllers = args.controller or [claims.CONTROLLER]
    if len(controllers) > 1:
        raise UsageError(f"--suite claims takes one --controller, got {len(controllers)}: {', '.join(controllers)}")
    _check_controller(controllers[0])
    claims.check_model(args.model)
    claims.check_controller(controllers[0], args.model)
    out, json_path = _report_dir(args, "--force to overwrite, or choose another --out")
    long_s = 3 * args.duration if args.duration else None
    claims.under_scenario(args.under)  # a feature that cannot carry the claims: before any work
    report = study.claims(
        out, model_path=args.model, jobs=args.jobs, ids=args.case, duration_s=args.duration, long_s=long_s,
        engine=args.engine, controller=controllers[0], under=args.under, figures=args.figures or "all",
    )  # fmt: skip
    return _print_report(out, json_path, report, claims.table(report), "")


def _report_dir(args, remedy: str) -> tuple[Path, Path | None]:
    """--out checked and created (and the model loaded) before any work; (out, --json path)."""
    out = Path(args.out)
    if (out / "report.json").exists() and not (args.force or getattr(args, "resume", False)):
        raise UsageError(f"--out {str(out)!r} already holds a report; pass {remedy}")
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {str(out)!r} is not a directory")
    json_path = _writable(args.json, "--json")
    from wipmj.loop import timeline
    from wipmj.robot import model

    dt = model.load_model(args.model).opt.timestep  # fail on a bad model before any work
    if args.duration is not None and args.duration < dt:
        raise UsageError(f"--duration {args.duration:g}: shorter than one physics step; expected >= {dt:g} s")
    log_rate = getattr(args, "log_rate", None)
    if log_rate is not None and (problem := timeline.log_rate_problem(log_rate, dt)):
        raise UsageError(problem)
    out.mkdir(parents=True, exist_ok=True)
    if not os.access(out, os.W_OK):
        raise UsageError(f"--out {str(out)!r} is not writable")
    _LOCKS.enter_context(exclusive(out))
    return out, json_path


FAILED_SHOWN = 12  # failed checks listed on the terminal (all of them in report.md)


def _print_report(out: Path, json_path, report: dict, table: str, extra: str) -> int:
    """--json, the table on stdout (report.json and report.md are written by study); the exit code of the verdict."""
    if json_path:
        write_json(json_path, report)
    print(table)
    print(f"report: {out / 'report.md'}, {out / 'report.json'}; figures in {out / 'figures'}{extra}")
    return EXIT_OK if report["passed"] else EXIT_CHECK_FAILED


def cmd_validate(args) -> int:
    from wipmj.studies import study, validate

    if args.under is not None and args.suite != "claims":
        raise UsageError(f"--under {args.under!r}: only --suite claims runs under a feature scenario")
    if args.suite == "claims":
        return cmd_claims(args)
    if args.suite not in validate.SUITES:
        raise UsageError(f"unknown suite {args.suite!r}; available: {', '.join(validate.SUITES)}, claims")
    for spec in args.controller or []:
        _check_controller(spec)
    known = validate.case_names(args.suite, args.controller)
    for case in args.case or []:
        if case not in known:
            raise UsageError(f"unknown case {case!r} in suite {args.suite!r}; available: {', '.join(known)}")
    _check_jobs(args.jobs)
    _check_positive(args.log_rate, "--log-rate", "a rate in Hz > 0")
    _check_positive(args.duration, "--duration", "a number of seconds > 0")
    out, json_path = _report_dir(
        args, "--force to overwrite, --resume to reuse its finished cases, or choose another --out"
    )
    if args.force and not args.resume:
        study.forget_cases(out)
    try:
        report = study.validate(
            args.suite, out, model=args.model, jobs=args.jobs, cases=args.case, log_rate=args.log_rate,
            duration_s=args.duration, resume=args.resume, engine=args.engine, controllers=args.controller,
            figures=args.figures or "failed",
        )  # fmt: skip
    except KeyboardInterrupt as exc:
        kept = len(list((out / "cases").glob("*.json")))
        print(
            f"wipmj validate: {_interruption(exc)}; {kept} finished cases kept in {out / 'cases'} "
            "(rerun the same command with --resume to continue)",
            file=sys.stderr,
        )
        return _interrupted_exit(exc)
    table = validate.table(report)
    side_by_side = validate.by_controller(report)
    table += f"\n\n{side_by_side}" if side_by_side else ""
    if failed := validate.failed_checks(report):  # why, here: not only in report.md
        shown = [f"  {name} -- {what}" for name, what in failed[:FAILED_SHOWN]]
        more = f"\n  ... and {len(failed) - FAILED_SHOWN} more in report.md" if len(failed) > FAILED_SHOWN else ""
        table += "\n\nfailed checks:\n" + "\n".join(shown) + more
    return _print_report(out, json_path, report, table, f"; logs in {out / 'logs'}")


def cmd_bench(args) -> int:
    from wipmj.studies import bench

    if args.repeats < 1:
        raise UsageError(f"--repeats {args.repeats}: expected an integer >= 1")
    if not (math.isfinite(args.seconds) and args.seconds >= 0.1):
        raise UsageError(f"--seconds {args.seconds}: expected a number of simulated seconds >= 0.1")
    json_path = _writable(args.json, "--json")
    if args.studies:
        _check_jobs(args.jobs)
        result = bench.studies(repeats=args.repeats, jobs=args.jobs)
    else:
        result = bench.run(repeats=args.repeats, seconds=args.seconds)
    print(json.dumps(result, indent=2))
    if json_path:
        write_json(json_path, result)
    return EXIT_OK


MAX_SWEEP_EPISODES = 1_000_000  # the design is held in memory, one dict per episode


def cmd_sweep(args) -> int:
    from wipmj import scenario
    from wipmj.loop import batch
    from wipmj.studies import provenance, sweep

    sc = scenario.load(args.scenario)
    _check_controller(args.controller)
    _check_jobs(args.jobs)
    if args.chunk < 1 or args.worst < 0:
        raise UsageError(f"--chunk {args.chunk}, --worst {args.worst}: expected --chunk >= 1 and --worst >= 0")
    specs = dict(sweep.parse_spec(v) for v in args.vary or [])
    if args.seed < 0 or args.seed > 2**32 - 1:
        raise UsageError(f"--seed {args.seed}: expected an integer from 0 to {2**32 - 1}")
    if args.n is not None and not 1 <= args.n <= MAX_SWEEP_EPISODES:
        raise UsageError(f"--n {args.n}: expected 1 ... {MAX_SWEEP_EPISODES} episodes")
    params = sweep.design(specs, args.n, args.seed)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {str(out)!r} is not a directory")
    if (out / "episodes.csv").exists() and not (args.force or args.resume):
        raise UsageError(
            f"--out {str(out)!r} already holds a sweep; pass --resume to continue it or --force to start again"
        )
    if args.model:
        from wipmj.robot import model

        model.load_model(args.model)
    # Refuse what the batched runner cannot do before any work.
    batch.check_supported(sc, args.controller)
    out.mkdir(parents=True, exist_ok=True)
    _LOCKS.enter_context(exclusive(out))
    design = provenance.digest(json.dumps(params, sort_keys=True).encode())
    identity = provenance.run_identity(sc.source_text, args.model, args.controller, design=design)
    if args.resume and (out / "design.json").exists():
        try:
            previous = json.loads((out / "design.json").read_text())
        except (OSError, ValueError) as exc:
            raise UsageError(
                f"--resume: {out / 'design.json'} is unreadable ({exc}); pass --force to start again"
            ) from None
        differ = provenance.differences(previous.get("identity") if isinstance(previous, dict) else None, identity)
        if differ:
            raise UsageError(
                f"--resume: the sweep in --out was run with another {', '.join(differ)} than this command "
                "(same scenario file, model, controller, --vary, --n and --seed are needed); "
                "pass --force to start again"
            )
    sweep.write_summary(
        out / "design.json",
        {
            "scenario": sc.name,
            "controller": args.controller,
            "vary": args.vary or [],
            "n": args.n,
            "seed": args.seed,
            "model": args.model,
            "params": params,
            "identity": identity,
        },
    )
    try:
        result = sweep.run_sweep(
            sc.name, sc.source_text, args.controller, params, out, args.model, args.executor, args.jobs, args.chunk,
            args.resume,
        )  # fmt: skip
    except KeyboardInterrupt as exc:
        kept = len(sweep.read_done(out / "episodes.csv"))
        print(
            f"wipmj sweep: {_interruption(exc)}; {kept} finished episodes kept in {out / 'episodes.csv'} "
            "(rerun the same command with --resume to continue)",
            file=sys.stderr,
        )
        return _interrupted_exit(exc)
    varied = [k for k, s in specs.items() if s[0] != "fixed"]
    sweep.robustness_map(out / "episodes.csv", varied, out / "robustness.png")
    worst_dir = out / "worst"
    worst_dir.mkdir(exist_ok=True)
    traces, failed = [], None  # failed: the first worst episode that ended in an error, re-run alone
    for row in sweep.worst(out / "episodes.csv", args.worst):
        index = int(row["index"])
        path, ep = _trace_episode(
            sc, args.controller, args.model, params[index], worst_dir / f"episode_{index:05d}.mcap", index
        )
        traces.append(str(path))
        if ep.status == "error" and failed is None:
            failed = (index, ep)
    result.update(
        {
            "scenario": sc.name,
            "controller": args.controller,
            "vary": args.vary or [],
            "seed": args.seed,
            "worst_traces": traces,
        }
    )
    sweep.write_summary(out / "summary.json", result)
    lo, hi = result["success_rate_ci95"]
    print(
        f"{result['n_episodes']} episodes of {sc.name} with {args.controller}: success (converged by 5 s) "
        f"{100 * result['success_rate']:.1f} % [95 % CI {100 * lo:.1f}-{100 * hi:.1f} %], "
        f"statuses {result['status_counts']}, {result['elapsed_s']:.0f} s"
    )
    print(
        f"results: {out / 'episodes.csv'}, {out / 'summary.json'}, {out / 'robustness.png'}; "
        f"worst traces in {worst_dir}"
    )
    if failed is not None:  # the controller raised: say where, not only "error" in a CSV column
        index, ep = failed
        errors = result["status_counts"].get("error", 0)
        print(f"wipmj sweep: {errors} episodes ended in an error; episode {index}: {ep.error}"
              + ("" if args.traceback else " (--traceback shows where)"), file=sys.stderr)  # fmt: skip
        if args.traceback and ep.error_traceback:
            sys.stderr.write(ep.error_traceback)
    return EXIT_OK


def _check_controller(spec: str) -> None:
    """UsageError for an unknown built-in name; a plugin is built once, in a fresh process (spawned,
    not forked), so a broken one is one line before any work (PluginError) and what it imports
    (torch, say) is never set up in this process before the workers fork."""
    import multiprocessing

    from wipmj import catalog, plugins

    if plugins.is_plugin(spec):
        plugins.find(spec)  # a missing file or name: said at once, without a process
        with multiprocessing.get_context("spawn").Pool(1) as pool:
            problem = pool.apply(plugins.problem, (spec,))
        if problem:
            raise plugins.PluginError(problem)
    elif problem := catalog.name_problem(spec):
        raise UsageError(problem)


def _trace_episode(sc, controller, model_path, params, path, episode: int = 0):
    """Re-run one sweep episode alone, recorded to MCAP (the batched run keeps no traces)."""
    from wipmj.loop import batch
    from wipmj.loop.runner import run_episode
    from wipmj.robot import model

    base = model.load_model(model_path)
    plant, ctrl, vsc = batch.variant_episode(base, sc, controller, batch.Variant(**params), episode)
    sinks = episode_sinks(model_path, plant, ctrl, vsc, mcap_path=path, log_rate=100.0)
    ep = run_episode(plant, ctrl, vsc, sinks=sinks)
    from wipmj.loop import metrics

    for s in sinks:
        s.close(metrics.summarize(ep))
    return path, ep


def _engine_option(parser) -> None:
    parser.add_argument(
        "--engine",
        default="auto",
        choices=("auto", "compiled", "python"),
        help="compiled: the episode loop in numba (built-in controllers, ~5x faster); python: the readable "
        "reference loop; auto (default): compiled when the controller has a compiled form",
    )


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand."""
    parser = argparse.ArgumentParser(
        prog="wipmj",
        description="MuJoCo physics-validated testbench for wheeled inverted pendulum control.",
        epilog="Exit codes: 0 success, 1 a check failed, 2 usage or input error.\n"
        "example: wipmj validate --suite paper",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=version_string())
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    _add_model_check(sub)
    _add_run(sub)
    _add_validate(sub)
    _add_sweep(sub)
    _add_bench(sub)
    _add_identify(sub)
    _add_roa(sub)
    _add_benchmark(sub)
    _add_replay(sub)
    _add_inspect(sub)
    _add_list(sub)
    for command in sub.choices.values():
        command.add_argument("--quiet", "-q", action="store_true", help="no progress display")
        command.add_argument(
            "--traceback",
            action="store_true",
            help="on an error in your controller (or any error), show its traceback with file and line",
        )
    return parser


def version_string() -> str:
    """wipmj, MuJoCo and numba versions (numba from its metadata: no import)."""
    import importlib.metadata

    import mujoco

    import wipmj

    return f"wipmj {wipmj.__version__} (mujoco {mujoco.__version__}, numba {importlib.metadata.version('numba')})"


LISTS = ("scenarios", "controllers", "plants", "robots")


def cmd_list(args) -> int:
    """One line per built-in scenario, controller or plant, with its description."""
    from wipmj import catalog, scenario
    from wipmj.robot import plants

    if args.what not in LISTS:
        raise UsageError(f"unknown list {args.what!r}; available: {', '.join(LISTS)}")
    if args.what == "scenarios":
        rows = {name: scenario.load(name).description for name in scenario.builtin_names()}
    elif args.what == "controllers":
        rows = catalog.DESCRIPTIONS
    elif args.what == "robots":
        from wipmj.robot import robots

        rows = robots.catalogue()
    else:
        rows = plants.DESCRIPTIONS
    width = max(len(k) for k in rows)
    for name, description in rows.items():
        print(f"{name:{width}s}  {description}")
    return EXIT_OK


def _add_list(sub) -> None:
    ls = sub.add_parser(
        "list",
        help="list the built-in scenarios, controllers, plants or robots",
        description="One line per built-in scenario, controller, plant or published robot preset, with what it "
        "is (a robot with the source of its numbers).",
        epilog="example: wipmj list controllers",
    )
    ls.add_argument("what", metavar="scenarios|controllers|plants|robots")
    ls.set_defaults(func=cmd_list)


def _model_option(parser) -> None:
    """--model PATH or --robot NAME (a published robot's preset, wipmj list robots): one or the other."""
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--model", metavar="PATH", help="MJCF file (default: models/wip.xml)")
    which.add_argument("--robot", metavar="NAME", help="a published robot's preset instead (wipmj list robots)")


def _add_model_check(sub) -> None:
    mc = sub.add_parser(
        "model-check",
        help="compare the analytic model with MuJoCo (mass matrix, accelerations)",
        description="Agreement of the analytic reduced model with MuJoCo contact physics at random states "
        "(docs/model.md explains every figure).",
        epilog="example: wipmj model-check --states 500 --json model-check.json",
    )
    _model_option(mc)
    mc.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    mc.add_argument("--states", type=int, default=200, help="number of random states (default 200)")
    mc.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    mc.set_defaults(func=cmd_model_check)


def _add_run(sub) -> None:
    from wipmj import catalog, scenario
    from wipmj.robot import plants

    run = sub.add_parser(
        "run",
        help="run one closed-loop episode and print its summary",
        description="Run SCENARIO with one controller on one plant and print converged/not, time to "
        "converge, tilt and heading errors, wheel torques, saturation and final estimates.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="scenarios: " + ", ".join(scenario.builtin_names()) + " (or a path to a .toml file)\n"
        "controllers:\n" + "\n".join(f"  {k:24s} {v}" for k, v in catalog.DESCRIPTIONS.items()) + "\n"
        "example: wipmj run paper --plant full --controller backstepping-weighted --plot fig.png",
    )
    run.add_argument("scenario", metavar="SCENARIO", help="built-in scenario name or path to a TOML file")
    run.add_argument(
        "--plant",
        default="mujoco",
        metavar="NAME",
        help=f"plant: {', '.join(plants.PLANTS)} (default mujoco: contact physics)",
    )
    run.add_argument(
        "--controller",
        default="backstepping",
        metavar="NAME",
        help="controller (default backstepping, the paper's law as printed); list below, or your own: FILE.py:NAME",
    )
    _model_option(run)
    run.add_argument("--duration", type=float, metavar="S", help="override the scenario duration [s]")
    run.add_argument("--json", metavar="FILE", help="write the summary as JSON")
    run.add_argument("--plot", metavar="FILE.png", help="write the paper-style Figs. 2-3 as a PNG")
    run.add_argument("--mcap", metavar="FILE", help="record the episode to an MCAP file (see docs/logging.md)")
    run.add_argument("--log-rate", type=float, metavar="HZ", help="MCAP sample rate (default: every physics step)")
    run.add_argument(
        "--start-time",
        default="0",
        metavar="WHEN",
        help="the MCAP's and the live stream's time of the episode's start: 0 (default, simulated time), now, or "
        "an ISO 8601 time such as 2026-12-18T14:00:00+00:00 (the message fields t stay simulated seconds)",
    )
    run.add_argument("--rrd", metavar="FILE", help="save a Rerun recording (open with: rerun FILE)")
    run.add_argument("--rerun", action="store_true", help="spawn a Rerun viewer and stream the episode live")
    run.add_argument("--rerun-connect", metavar="URL", help="stream to a running Rerun viewer at URL")
    run.add_argument(
        "--foxglove",
        action="store_true",
        help="serve the episode live to Foxglove over WebSocket, paced to real time (the channels of --mcap)",
    )
    run.add_argument(
        "--foxglove-host",
        default=LOOPBACK,
        metavar="HOST",
        help=f"address to bind (default {LOOPBACK}: this machine only)",
    )
    run.add_argument(
        "--foxglove-port",
        type=int,
        default=FOXGLOVE_PORT,
        metavar="PORT",
        help=f"port (default {FOXGLOVE_PORT}; 0: any free one)",
    )
    _engine_option(run)
    run.set_defaults(func=cmd_run)


def _add_validate(sub) -> None:
    from wipmj.studies import FIGURES

    va = sub.add_parser(
        "validate",
        help="run a validation suite: analytic model against contact physics",
        description="Run each case (scenario x controller) on MuJoCo and on the full and paper analytic plants, "
        "check the closed-loop claims and the model-vs-physics gap against docs/validation.md, and write "
        "report.json, report.md, figures and the MCAP log of every episode to --out.",
        epilog="Exit codes: 0 all checks passed, 1 a check failed, 2 usage or input error.\n"
        "example: wipmj validate --suite claims --out claims-out --json claims.json\n"
        "example: wipmj validate --suite paper --controller backstepping --controller lqr "
        "--controller examples/pd_balancer.py:PDBalancer",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    va.add_argument(
        "--suite",
        default="default",
        metavar="NAME",
        help="suite: default, ci, paper, or claims (the paper's claims about its own law, docs/claims.md) "
        "(default: default)",
    )
    va.add_argument(
        "--case",
        action="append",
        metavar="SCENARIO/CONTROLLER",
        help="run only this case (repeatable); with --suite claims, a claim id such as theorem1-lyapunov",
    )
    va.add_argument(
        "--controller",
        action="append",
        metavar="NAME",
        help="run the suite's scenarios with this controller instead of the suite's (repeatable: the report "
        "compares them side by side); a built-in name or your own FILE.py:NAME / package.module:NAME; "
        "with --suite claims, one controller with the paper law's structure (default backstepping)",
    )
    _model_option(va)
    va.add_argument(
        "--under",
        metavar="SCENARIO",
        help="with --suite claims: every claim's episodes with this scenario's sensor timing, drivetrain, actuator "
        "delay and friction (e.g. sensor-latency, backlash): which claims survive the feature",
    )
    va.add_argument("--out", default="validate-out", metavar="DIR", help="report directory (default: validate-out)")
    va.add_argument("--force", action="store_true", help="overwrite an earlier report in --out")
    va.add_argument(
        "--resume",
        action="store_true",
        help="reuse the finished cases saved in --out (after an interruption) and run the rest",
    )
    va.add_argument("--json", metavar="FILE", help="also write report.json here")
    va.add_argument(
        "--figures",
        choices=FIGURES,
        help="which figures to draw: a case's (or a claim's) time series for none, the failed ones or all "
        "(default: failed for the scenario suites, as report.md shows them; all for --suite claims)",
    )
    va.add_argument(
        "--jobs",
        type=int,
        default=os.cpu_count() or 1,
        metavar="N",
        help="worker processes (default: number of CPUs)",
    )
    va.add_argument("--log-rate", type=float, default=100.0, metavar="HZ", help="MCAP sample rate (default 100 Hz)")
    va.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="override every scenario's duration [s] (claims: the long runs take 3 x S, else 1200 s)",
    )
    _engine_option(va)
    va.set_defaults(func=cmd_validate)


def _add_sweep(sub) -> None:
    sw = sub.add_parser(
        "sweep",
        help="Monte-Carlo or grid sweep of batched MuJoCo episodes",
        description="Run many episodes of SCENARIO with parameters drawn from --vary specs, in batches on a local "
        "process pool or a Dask cluster; write episodes.csv, summary.json (success rate with a 95 % interval), "
        "robustness.png and MCAP traces of the worst episodes.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="variables (KEY in --vary KEY=SPEC):\n"
        + "\n".join(f"  {k:20s} {v}" for k, v in importlib.import_module("wipmj.loop.batch").VARIABLES.items())
        + "\nSPEC: uniform:LO,HI | grid:LO,HI,K | choice:A,B,... | a number\n"
        "example: wipmj sweep paper --n 1000 --vary rider_mass_factor=uniform:0.5,1.5 --vary alpha0_deg=uniform:0,30",
    )
    sw.add_argument("scenario", metavar="SCENARIO", help="built-in scenario name or TOML path")
    sw.add_argument("--n", type=int, help="number of random episodes (uniform/choice specs)")
    sw.add_argument("--vary", action="append", metavar="KEY=SPEC", help="a swept variable (repeatable)")
    sw.add_argument(
        "--controller",
        default="backstepping",
        metavar="NAME",
        help="any controller of wipmj run --help (default backstepping, the paper's law)",
    )
    _model_option(sw)
    sw.add_argument("--jobs", type=int, default=os.cpu_count() or 1, metavar="J", help="local worker processes")
    sw.add_argument("--executor", default="local", metavar="local|dask://HOST:PORT", help="where chunks run")
    sw.add_argument("--chunk", type=int, default=64, metavar="K", help="episodes per batched task (default 64)")
    sw.add_argument("--seed", type=int, default=0, help="random seed of the design (default 0)")
    sw.add_argument("--out", default="sweep-out", metavar="DIR", help="output directory (default sweep-out)")
    sw.add_argument("--worst", type=int, default=3, metavar="K", help="MCAP traces of the K worst episodes")
    sw.add_argument("--resume", action="store_true", help="continue an interrupted sweep in --out")
    sw.add_argument("--force", action="store_true", help="start again over an earlier sweep in --out")
    sw.set_defaults(func=cmd_sweep)


def _add_bench(sub) -> None:
    be = sub.add_parser(
        "bench",
        help="throughput of the closed loop against raw MuJoCo stepping (JSON)",
        description="Raw mj_step, closed loop, logged, analytic and batched throughput, measured "
        "side by side in one run (scripts/bench.py is the same).",
        epilog="example: wipmj bench --repeats 5 --json bench.json",
    )
    be.add_argument("--repeats", type=int, default=3, help="interleaved repetitions; medians are reported")
    be.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per single episode (paper: 20)")
    be.add_argument(
        "--studies",
        action="store_true",
        help="instead: validate --suite default, validate --suite claims and a 200-episode sweep end to end, "
        "each against its episodes run bare (validate_vs_bare, claims_vs_bare, sweep_vs_bare; ~2 min a repeat)",
    )
    be.add_argument("--jobs", type=int, default=2, metavar="N", help="with --studies: worker processes (default 2)")
    be.add_argument("--json", metavar="FILE", help="also write the JSON here")
    be.set_defaults(func=cmd_bench)


def _comparison_options(parser, controllers: tuple[str, ...], rays: int, steps: int, out: str, report: str,
                        unit: str) -> None:  # fmt: skip
    """The options roa and benchmark share: which controllers on which plants of which robot, the
    region of attraction's rays, and where the report goes."""
    from wipmj.robot.plants import PLANTS

    parser.add_argument(
        "--controller", action="append", metavar="NAME",
        help=f"a controller (repeatable; default {', '.join(controllers)}): a built-in name or FILE.py:NAME",
    )  # fmt: skip
    parser.add_argument(
        "--plant", action="append", choices=PLANTS, metavar="PLANT",
        help=f"a plant (repeatable; default all: {', '.join(PLANTS)})",
    )  # fmt: skip
    _model_option(parser)
    parser.add_argument("--rays", type=int, default=rays, metavar="N",
                        help=f"region of attraction: rays per slice, a multiple of 4 (default {rays})")  # fmt: skip
    parser.add_argument("--steps", type=int, default=steps, metavar="K",
                        help=f"region of attraction: bisection steps per ray (default {steps})")  # fmt: skip
    parser.add_argument("--out", default=out, metavar="DIR", help=f"output directory (default {out})")
    parser.add_argument("--force", action="store_true", help=f"overwrite an earlier {report} in --out")
    parser.add_argument("--json", metavar="FILE", help=f"also write {report} here")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, metavar="N",
                        help=f"{unit} run in parallel (default: number of CPUs)")  # fmt: skip
    parser.set_defaults(duration=None, comparison_defaults=controllers, comparison_report=report)


def _comparison_args(args) -> tuple[list[str], list[str], Path, Path | None]:
    """(controllers, plants, out, --json path) of roa or benchmark, each checked before any work."""
    from wipmj.robot.plants import PLANTS

    controllers = list(dict.fromkeys(args.controller or args.comparison_defaults))
    plants = list(dict.fromkeys(args.plant or PLANTS))
    for spec in controllers:
        _check_controller(spec)
    _check_jobs(args.jobs)
    if args.rays < 4 or args.rays % 4:
        raise UsageError(f"--rays {args.rays}: expected a multiple of 4 (>= 4), so that both axes are rays")
    if args.steps < 1:
        raise UsageError(f"--steps {args.steps}: expected an integer >= 1")
    report = args.comparison_report
    if (Path(args.out) / report).exists() and not args.force:
        raise UsageError(f"--out {args.out!r} already holds {report}; pass --force to overwrite, or another --out")
    out, json_path = _report_dir(args, "--force to overwrite, or choose another --out")
    return controllers, plants, out, json_path


def _add_roa(sub) -> None:
    from wipmj.studies import roa

    box = roa.Box()
    ro = sub.add_parser(
        "roa",
        help="each controller's region of attraction on each plant (bisection along rays from upright)",
        description=textwrap.fill(
            "The initial states from which each controller recovers (converged by "
            f"{roa.DURATION_S - roa.HOLD_S:g} s of a {roa.DURATION_S:g} s episode and staying so, the motors "
            "clipped at their limit), in two slices through upright at rest: (alpha0, alpha_dot0) and (alpha0, "
            "v0), found by bisection along rays from upright in the search box. Writes roa.json, roa.md and a "
            "figure per controller with every plant overlaid (docs/benchmark.md).",
            width=100,
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Exit codes: 0 done (an empty region is a result, said in the table), 2 usage or input error.\n"
        "example: wipmj roa --controller backstepping --controller lqr --out roa-out",
    )
    _comparison_options(ro, ("backstepping", "lqr"), 16, 7, "roa-out", "roa.json", "rays")
    ro.add_argument("--tilt-max", type=float, default=box.tilt_deg, metavar="DEG",
                    help=f"search box |alpha0| [deg] (default {box.tilt_deg:g}; < {roa.FALL_LIMIT_DEG:g})")  # fmt: skip
    ro.add_argument("--rate-max", type=float, default=box.rate_rad_s, metavar="RAD_S",
                    help=f"search box |alpha_dot0| [rad/s] (default {box.rate_rad_s:g})")  # fmt: skip
    ro.add_argument("--speed-max", type=float, default=box.speed_m_s, metavar="M_S",
                    help=f"search box |v0| [m/s] (default {box.speed_m_s:g})")  # fmt: skip
    ro.set_defaults(func=cmd_roa)


def cmd_roa(args) -> int:
    from wipmj.studies import roa

    _check_positive(args.rate_max, "--rate-max", "a tilt rate in rad/s > 0")
    _check_positive(args.speed_max, "--speed-max", "a speed in m/s > 0")
    if not (math.isfinite(args.tilt_max) and 0 < args.tilt_max < roa.FALL_LIMIT_DEG):
        limit = roa.FALL_LIMIT_DEG
        raise UsageError(f"--tilt-max {args.tilt_max}: expected degrees > 0 and < {limit:g} (the fall limit)")
    controllers, plants, out, json_path = _comparison_args(args)
    box = roa.Box(args.tilt_max, args.rate_max, args.speed_max)
    report = roa.run(controllers, plants, out, box=box, rays=args.rays, steps=args.steps, model=args.model,
                     jobs=args.jobs, progress=not args.quiet)  # fmt: skip
    if json_path:
        write_json(json_path, report)
    print(roa.table(report))
    for r in report["regions"]:
        if r["error"]:
            print(f"wipmj roa: {r['controller']} cannot run on {r['plant']}: {r['error']}", file=sys.stderr)
        elif r["empty"]:
            print(f"wipmj roa: {r['controller']} on {r['plant']}: no recoverable start in the {r['slice']} slice",
                  file=sys.stderr)  # fmt: skip
    print(f"report: {out / 'roa.md'}; figures in {out / 'figures'} ({report['wall_s']:.0f} s)")
    return EXIT_OK


BENCHMARK_CONTROLLERS = ("backstepping", "backstepping-safe", "lqr", "sliding-mode", "pid-cascade", "mrac", "mpc")


def _add_benchmark(sub) -> None:
    bm = sub.add_parser(
        "benchmark",
        help="controllers side by side: performance, region of attraction, robustness, compute (per plant)",
        description=textwrap.fill(
            "One table per plant, a row per controller: t_converge, ISE of tilt and heading, control energy and "
            "peak torque on the paper scenario; the largest tilt recovered from rest and the region of attraction's "
            "share (wipmj roa); the share of seeded draws (mass and CoM height +-30 %, unknown to the controller, "
            "and pushes up to 100 N) recovered, with its 95 % interval; wall time per step. The same draws for "
            "every controller. Writes benchmark.json, benchmark.csv, benchmark.md and figures (docs/benchmark.md). "
            "Not `wipmj bench`, which measures the testbench's own speed.",
            width=100,
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Exit codes: 0 done (a controller that cannot run on a plant is said in its row), 2 usage or "
        "input error.\nexample: wipmj benchmark --out benchmark-out\n"
        "example: wipmj benchmark --controller lqr --controller examples/pd_compiled.py:PdCompiled --robot nxtway-gs",
    )
    _comparison_options(bm, BENCHMARK_CONTROLLERS, 16, 6, "benchmark-out", "benchmark.json", "tasks")
    bm.add_argument("--episodes", type=int, default=100, metavar="N", help="robustness draws per plant (default 100)")
    bm.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the robustness draws (default 0)")
    bm.set_defaults(func=cmd_benchmark)


def cmd_benchmark(args) -> int:
    from wipmj.studies import benchmark

    if args.episodes < 1:
        raise UsageError(f"--episodes {args.episodes}: expected an integer >= 1")
    if args.seed < 0:
        raise UsageError(f"--seed {args.seed}: expected an integer >= 0")
    controllers, plants, out, json_path = _comparison_args(args)
    report = benchmark.run(controllers, plants, out, model=args.model, episodes=args.episodes, seed=args.seed,
                           rays=args.rays, steps=args.steps, jobs=args.jobs, progress=not args.quiet)  # fmt: skip
    if json_path:
        write_json(json_path, report)
    for plant in plants:
        print(f"on {plant}:\n{benchmark.table(report, plant)}\n")
    for r in report["rows"]:
        if r["error"]:
            print(f"wipmj benchmark: {r['controller']} cannot run on {r['plant']}: {r['error']}", file=sys.stderr)
        elif r["roa_empty"]:
            print(f"wipmj benchmark: {r['controller']} on {r['plant']}: no recoverable start (empty region)",
                  file=sys.stderr)  # fmt: skip
    print(f"report: {out / 'benchmark.md'}; table {out / 'benchmark.csv'}; figures in {out / 'figures'} "
          f"({report['wall_s']:.0f} s)")  # fmt: skip
    return EXIT_OK


def _add_identify(sub) -> None:
    from wipmj.identify import fit, parameters

    ide = sub.add_parser(
        "identify",
        help="fit a robot's physical parameters to its logs and write the fitted MJCF",
        description=textwrap.fill(
            "Fit the base MJCF's physical parameters to the recorded sensors and wheel torques of one or "
            "more logs (multiple shooting through MuJoCo; docs/identify.md), with 95 % intervals and a verdict on "
            "what each log can identify. Writes DIR/robot.xml (a converged fit only), report.md, report.json and "
            "figures/. Exit 0 fitted, 1 the fit did not converge, 2 bad input.",
            width=100,
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="parameters:\n"
        + "\n".join(f"  {p.name:9s} [{p.unit}] {p.what}" for p in parameters.PHYSICAL.values())
        + "\nexample: wipmj run excite --mcap excite.mcap && wipmj identify excite.mcap --out fitted\n"
        "         wipmj validate --suite paper --model fitted/robot.xml",
    )
    ide.add_argument("logs", nargs="+", metavar="LOG.mcap", help="a wipmj log, or a foreign one with --mapping")
    ide.add_argument(
        "--fit", metavar="NAME,...", default=",".join(parameters.DEFAULT_FIT),
        help=f"the parameters to fit (default {','.join(parameters.DEFAULT_FIT)}; list below)",
    )  # fmt: skip
    _model_option(ide)
    ide.add_argument("--mapping", metavar="FILE.toml", help="which topic and field is each signal (foreign logs)")
    ide.add_argument(
        "--window", type=float, default=fit.WINDOW_S, metavar="S", help="window length [s] (default %(default)s)"
    )
    ide.add_argument(
        "--sensors", metavar="GROUP,...", default=",".join(fit.COMPARED),
        help=f"the sensor groups compared (default {','.join(fit.COMPARED)}; accel too is possible, docs/identify.md)",
    )  # fmt: skip
    ide.add_argument("--out", default="identify-out", metavar="DIR", help="output directory (default identify-out)")
    ide.add_argument("--force", action="store_true", help="overwrite a report already in --out")
    ide.add_argument("--json", metavar="FILE", help="also write the report's JSON here")
    ide.set_defaults(func=cmd_identify, duration=None)


def cmd_identify(args) -> int:
    from wipmj.identify import fit, mapping, parameters, recording, run

    names = [n.strip() for n in args.fit.split(",") if n.strip()]
    if not names:
        raise UsageError(f"--fit {args.fit!r}: expected parameter names, e.g. {','.join(parameters.DEFAULT_FIT)}")
    _check_positive(args.window, "--window", "a number of seconds > 0")
    for log in args.logs:
        if not Path(log).is_file():
            raise UsageError(f"log file not found: {log}")
    try:
        parameters.check_names(names)
        mine = Path(args.out) / run.ROBOT_FILE
        if mine.exists() and not (Path(args.out) / "report.json").exists():
            raise UsageError(
                f"--out {args.out!r} holds a {run.ROBOT_FILE} that no identify report goes with; choose another --out"
            )
        out, json_path = _report_dir(args, "--force to overwrite, or choose another --out")
        say = (lambda _m: None) if args.quiet else (lambda m: print(f"wipmj identify: {m}", file=sys.stderr))
        model_path = args.model or str(model_default())
        compared = tuple(g.strip() for g in args.sensors.split(",") if g.strip())
        report = run.identify(args.logs, names, model_path, out, args.mapping, args.window, say, compared)
    except (parameters.ParameterError, recording.RecordingError, mapping.MappingError) as exc:
        raise UsageError(str(exc)) from None
    except fit.FitError as exc:
        raise UsageError(str(exc)) from None
    if json_path:
        write_json(json_path, report)
    print(run.markdown(report))
    if not report["converged"]:
        print(f"wipmj identify: the fit did not converge ({report['message']}); best point in {out / 'report.md'}, "
              "no robot.xml written", file=sys.stderr)  # fmt: skip
        return EXIT_CHECK_FAILED
    print(f"fitted robot: {out / run.ROBOT_FILE}; report: {out / 'report.md'}; figures in {out / 'figures'}")
    return EXIT_OK


def model_default():
    from wipmj.robot import model

    return model.DEFAULT_MODEL


def _add_replay(sub) -> None:
    rp = sub.add_parser(
        "replay",
        help="rebuild the Rerun recording of an MCAP log",
        description="Rebuild the Rerun view (3D robot from the attached MJCF, paper-style plots) "
        "from an MCAP log alone. A truncated log replays what it holds.",
        epilog="example: wipmj replay run.mcap --rrd run.rrd",
    )
    rp.add_argument("file", metavar="FILE.mcap")
    rp.add_argument("--rrd", metavar="OUT.rrd", help="save the recording to a file")
    rp.add_argument("--rerun", action="store_true", help="spawn a viewer")
    rp.add_argument("--rerun-connect", metavar="URL", help="stream to a running viewer")
    rp.set_defaults(func=cmd_replay)


def _add_inspect(sub) -> None:
    ins = sub.add_parser(
        "inspect",
        help="summarise an MCAP log",
        description="Channels, message counts, duration, scenario, plant, controller and the run's headline metrics.",
        epilog="example: wipmj inspect validate-out/logs/paper__backstepping__mujoco.mcap",
    )
    ins.add_argument("file", metavar="FILE.mcap")
    ins.set_defaults(func=cmd_inspect)


def _terminate(signum, frame):
    """SIGTERM: like Ctrl-C. Waiting on a pool, the wait raises at its next poll (not here, inside the
    pool's locks); anywhere else, here."""
    from wipmj.studies import workers

    if not workers.request_termination():
        raise workers.Terminated()


def _interruption(exc: BaseException) -> str:
    from wipmj.studies.workers import Terminated

    return "terminated (SIGTERM)" if isinstance(exc, Terminated) else "interrupted"


def _interrupted_exit(exc: BaseException) -> int:
    from wipmj.studies.workers import Terminated

    return 128 + (signal.SIGTERM if isinstance(exc, Terminated) else signal.SIGINT)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script."""
    from wipmj.logs.live import LiveError
    from wipmj.logs.mcaplog import LogError
    from wipmj.loop.batch import BatchError
    from wipmj.loop.engine import EngineError
    from wipmj.output import OutputError, RerunError
    from wipmj.plugins import PluginError
    from wipmj.robot.model import ModelError
    from wipmj.scenario import ScenarioError
    from wipmj.studies.claims import ClaimsError
    from wipmj.studies.sweep import SweepError
    from wipmj.studies.validate import ValidateError

    parser = build_parser()
    args = parser.parse_args(argv)
    progress.QUIET = args.quiet
    if getattr(args, "robot", None) is not None:  # the preset's MJCF file from here on, as --model
        from wipmj.robot import robots

        try:
            args.model = str(robots.path(args.robot))
        except ModelError as exc:
            print(f"wipmj {args.command}: error: {exc}", file=sys.stderr)
            return EXIT_USAGE
    on_term = signal.getsignal(signal.SIGTERM)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminate)  # like Ctrl-C: finished work is kept, workers stopped
    try:
        with _LOCKS:  # output directories locked by the command, released when it ends
            return args.func(args)
    except (
        UsageError,
        ModelError,
        ScenarioError,
        LogError,
        LiveError,
        BatchError,
        SweepError,
        RerunError,
        ClaimsError,
        EngineError,
        OutputError,
        ValidateError,
        PluginError,
    ) as exc:
        if args.traceback:
            import traceback

            traceback.print_exception(getattr(exc, "cause", None) or exc, file=sys.stderr)
        print(f"wipmj {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt as exc:
        print(f"wipmj {args.command}: {_interruption(exc)}", file=sys.stderr)
        return _interrupted_exit(exc)
    except BrokenPipeError:  # the reader of stdout went away (wipmj inspect X | head -1): nothing to say
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    finally:
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, on_term)


def console() -> None:
    """The console script (and python -m wipmj): main(), then exit with its code. After an interruption
    the process ends at once: the pool's manager thread that the interpreter would join at exit may be
    waiting on a result pipe that a killed worker left half-written (everything finished is saved)."""
    code = main()
    if code in (128 + signal.SIGINT, 128 + signal.SIGTERM):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    console()
