"""The ``cosim`` command: parse, call one library function, print.

Errors the user can fix print one line (``cosim: error: …``) and exit with code 2.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from pathlib import Path

from cosim.errors import ConfigError, CosimError


def _run(args: argparse.Namespace) -> int:
    from cosim.output.report import missing_lines
    from cosim.scenario import budget
    from cosim.scenario.loading import check_network, load_experiment
    from cosim.run import run_experiment

    overrides = list(args.set or [])
    if args.seed is not None:
        overrides.append(f"seed={args.seed}")
    if args.duration is not None:
        overrides.append(f"duration={args.duration}")
    # schema, names and the resource budget, then the geometry: all before anything is loaded or written
    experiment, _ = load_experiment(args.experiment, overrides, force=args.force)
    text = Path(args.experiment).read_text(encoding="utf-8")
    check_network(experiment, args.experiment, text, overrides)
    notice = budget.long_run_notice(budget.estimate(experiment))
    if notice:  # before the first step, even with -q: the user can still stop and shorten it
        print(f"cosim: {notice}", file=sys.stderr, flush=True)
    out = Path(args.out) if args.out else Path("runs") / experiment.name
    live = None
    if args.live:
        from cosim.output.live import LivePublisher

        live = LivePublisher(port=args.port)
        print(f"cosim: live view on {live.url} (Foxglove / Lichtblick: open a WebSocket connection)", file=sys.stderr)
    start = time.perf_counter()
    try:
        report = run_experiment(experiment, out, source_text=text, progress=not args.quiet, network_from=args.network_from,
                                live=live, plots=not args.no_plots)
    except KeyboardInterrupt:
        print(f"cosim: interrupted; partial trace and report in {out}/", file=sys.stderr)
        return 130
    finally:
        if live is not None:
            live.close()
    wall = time.perf_counter() - start
    if not args.quiet:
        print(f"{experiment.name}: {experiment.duration:g} s simulated in {wall:.2f} s wall -> {out}/")
        print(f"{'loop':<12} {'track err':>10} {'T [s]':>9} {'delay [s]':>10} {'loss':>7}")
        for lp in report["loops"]:
            f = lambda x, s: "n/a".rjust(int(s.split(".")[0])) if x is None else format(x, s)
            print(f"{lp['name']:<12} {f(lp['tracking_error'], '10.4g')} {f(lp['sampling_time'], '9.4g')} "
                  f"{f(lp['delay'], '10.4g')} {f(lp['loss'], '7.2%')}")
        for line in missing_lines(report):  # n/a: why
            print(line)
        u = report["network"]["utilization"]
        print(f"channel utilization {u:.1%}" if u is not None else "")
        adaptation = report.get("adaptation")
        if adaptation:  # where the online algorithm settled, against the model's optimum of W
            model = adaptation.get("model") or {}
            optimum = (model.get("W") or {}).get("T", {})
            print(f"{'adaptation':<12} {'T [s]':>9} {'D [s]':>9} {'within ±5 %':>11} {'model W T':>10}")
            for name, lp in adaptation["loops"].items():
                f = lambda x, s: "-" if x is None else format(x, s)
                settle = "never" if lp["settle_time"] is None else f"from {lp['settle_time']:.1f} s"
                print(f"{name:<12} {f(lp['sampling_time'], '9.4g')} {f(lp['delay_requirement'], '9.4g')} {settle:>11} "
                      f"{f(optimum.get(name), '10.4g')}")
        print(f"report: {out / 'report.md'}")
    return 0


def _network(args: argparse.Namespace) -> int:
    import json

    from cosim.scenario.loading import check_network, load_experiment
    from cosim.federates.packet_network import network_study

    overrides = list(args.set or [])
    experiment, _ = load_experiment(args.experiment, overrides, force=args.force)
    check_network(experiment, args.experiment, Path(args.experiment).read_text(encoding="utf-8"), overrides)
    try:
        periods = [float(x) for x in args.periods.split(",")] if args.periods else [lp.sampling.period for lp in experiment.loops[:1]]
    except ValueError:
        raise CosimError(f"--periods {args.periods!r}: expected comma-separated sampling times in seconds, e.g. 0.02,0.0125,0.01") from None
    if any(T <= 0 for T in periods):
        raise CosimError(f"--periods {args.periods!r}: sampling times must be > 0")
    backends = ("packet", "ns3") if args.backend == "both" else (args.backend,)
    results = {}
    for backend in backends:
        if backend == "ns3":
            from cosim.federates.ns3_network import ns3_network_study

            results[backend] = ns3_network_study(experiment, periods, args.duration)
        else:
            results[backend] = network_study(experiment, periods, args.duration)
    if args.json:
        print(json.dumps(results if len(backends) > 1 else results[backends[0]], indent=2))
        return 0
    print(f"{experiment.name}: network alone, {len(experiment.loops)} loops x 2 periodic flows, "
          f"{args.duration or experiment.duration:g} s, MAC {experiment.network.mac}, backend {' | '.join(backends)}")
    f = lambda x, spec: "-" if x is None else format(x, spec)
    cells = ("airtime", "delay [s]", "p95 [s]", "loss", "queued")
    print(f"{'T [s]':>8} {'load':>7} " + " | ".join(" ".join(f"{c:>9}" for c in cells) for _ in backends))
    for i, T in enumerate(periods):
        rows = [results[b][i] for b in backends]
        print(f"{T:8.4g} {rows[0]['utilization']:7.1%} " + " | ".join(
            f"{f(r['airtime'], '9.1%')} {f(r['delay_mean'], '9.4g')} {f(r['delay_p95'], '9.4g')} {f(r['loss'], '9.2%')} "
            f"{r['in_network']:9d}" for r in rows))
    return 0
    print(f"{experiment.name}: network alone, {len(experiment.loops)} loops x 2 periodic flows, "
          f"{args.duration or experiment.duration:g} s, MAC {experiment.network.mac}")
    print(f"{'T [s]':>8} {'load':>7} {'airtime':>8} {'delay [s]':>10} {'p95 [s]':>9} {'max [s]':>9} {'loss':>7} {'queued':>7}")
    for r in rows:
        f = lambda x, spec: "-" if x is None else format(x, spec)
        print(f"{r['period']:8.4g} {r['utilization']:7.1%} {f(r['airtime'], '8.1%')} {f(r['delay_mean'], '10.4g')} "
              f"{f(r['delay_p95'], '9.4g')} {f(r['delay_max'], '9.4g')} {f(r['loss'], '7.2%')} {r['in_network']:7d}")
    return 0


def _utility(args: argparse.Namespace) -> int:
    import json

    from cosim.scenario.loading import load_experiment
    from cosim.control.utility import concavity
    from cosim.analysis.utilities import plot_utility, utilities, utility_table

    experiment, _ = load_experiment(args.experiment, list(args.set or []))
    periods = None
    if args.periods:
        try:
            periods = [float(x) for x in args.periods.split(",")]
        except ValueError:
            raise CosimError(f"--periods {args.periods!r}: expected comma-separated sampling times in seconds") from None
        if any(T <= 0 for T in periods):
            raise CosimError(f"--periods {args.periods!r}: sampling times must be > 0")
    periods = periods or [0.002, 0.0087, 0.0125, 0.02, 0.05, 0.1]
    table = utility_table(experiment, periods)
    # the network model's optimum for both capacity choices (packet networks only): printed
    # unless --no-model; in --json only with --model, so the JSON's keys stay the loops
    model = getattr(args, "model", None)
    if model and experiment.network.kind != "packet":
        raise CosimError(f"--model: the network model needs network.kind: packet, got {experiment.network.kind!r}")
    model = experiment.network.kind == "packet" and (model if model is not None else not args.json)
    us = utilities(experiment)
    summaries = {}
    if model:
        from cosim.adaptation.delay_tuning import model_summary
        from cosim.adaptation.optimization import network_model

        for kind in ("nominal", "calibrated"):
            if sys.stderr.isatty():  # Table I on a multi-hop model takes tens of W1 solves: say what is running
                print(f"cosim: solving W^l, W and Table I on the model, {kind} capacities ...", file=sys.stderr, flush=True)
            summaries[kind] = model_summary(network_model(experiment, capacity=kind), us)
    if args.json:
        if summaries:
            table["network_model"] = {"default": experiment.adaptation.capacity, **summaries}
        print(json.dumps(table, indent=2))
        return 0
    from cosim.analysis.closed_loop import margins

    for i, u in enumerate(us):
        c = concavity(u)
        rows = table[u.name]
        print(f"{u.name}: U = RMS_continuous / RMS_discrete(T); concave in the rate for T in [{c.T_lo:.4g}, {c.T_hi:.4g}] s"
              + (" (its whole domain)" if c.everywhere else ""))
        if experiment.loops[i].utility is None:
            from cosim.fmu.models import resolve_loop

            design = resolve_loop(experiment.loops[i], f"loops.{i}")[1].design
            if design is not None:
                print(f"  gains: auto: Kp {design.kp:.4g}, Ki {design.ki:.4g}"
                      + (", the plant's input negated" if design.sign < 0 else "")
                      + f"; with {design.delay * 1e3:.3g} ms of delay: phase margin {design.phase_margin_deg:.3g} deg, "
                      f"gain margin {design.gain_margin_db:.3g} dB, crossover {design.crossover:.4g} rad/s")
            m = margins(experiment, i)
            gm = "inf" if not math.isfinite(m["gain_margin_db"]) else f"{m['gain_margin_db']:.3g} dB at {m['phase_crossover']:.4g} rad/s"
            print(f"  continuous loop: gain margin {gm}, phase margin {m['phase_margin_deg']:.3g} deg at "
                  f"{m['gain_crossover']:.4g} rad/s")
        print(f"  {'T [s]':>8} {'rate [bit/s]':>13} {'U':>9} {'dU/dz':>11}")
        for r in rows:
            print(f"  {r['period']:8.4g} {r['rate']:13.6g} {r['utility']:9.6f} {r['derivative']:11.4e}")
    if summaries:
        first = summaries["nominal"]
        print(f"network model: MAC {first['mac']}, {first['interference']} conflict graph, {len(first['links'])} links, "
              f"{first['packet_bits']:g}-bit payload (adaptation.capacity: {experiment.adaptation.capacity})")
        ms = lambda x: "-" if x is None else f"{1e3 * x:.3f}"
        for kind, s in summaries.items():
            groups: dict = {}  # links by (c_l, n_l): one line per distinct capacity
            for l, cl in s["links"].items():
                groups.setdefault((cl, s.get("contenders", {}).get(l)), []).append(l)
            print(f"  {kind} capacity, c_l [Mbit/s]:")
            for (cl, n), ls in groups.items():
                who = "every link" if len(groups) == 1 else ", ".join(ls)
                print(f"    {cl / 1e6:.4f}" + (f" (n = {n} stations)" if n is not None else "") + f": {who}")
            print(f"    {'loop':<12} {'W^l T [ms]':>10} {'W T [ms]':>9} {'W delay [ms]':>12} {'Table I D [ms]':>14} {'T(D) [ms]':>9}")
            t1 = s.get("table_I", {"D": {}, "T": {}})
            for h in s["loops"]:
                print(f"    {h:<12} {ms(s['Wl']['T'][h]):>10} {ms(s['W']['T'][h]):>9} {ms(s['W']['delay'][h]):>12} "
                      f"{ms(t1['D'].get(h)):>14} {ms(t1['T'].get(h)):>9}")
            w = s["W"]
            print(f"    W: payload utilisation {w['utilisation']:.1%} of {s['phy_rate'] / 1e6:g} Mbit/s, "
                  f"{w['utilisation_of_capacity']:.1%} of the largest c_l"
                  + ("" if t1.get("converged", True) else "; Table I did not converge"))
    if args.plot:
        plot_utility(experiment, Path(args.plot), periods)
        print(f"plot: {args.plot}")
    return 0


def _replay(args: argparse.Namespace) -> int:
    from cosim.output.replay import default_out, replay

    if args.play:
        from cosim.output.live import LivePublisher, play

        try:
            rate = float(args.rate)
        except ValueError:
            raise ConfigError(f"--rate {args.rate!r}: expected a positive number (1 = real time, inf = at once)") from None
        with LivePublisher(port=args.port) as live:
            print(f"cosim: playing {args.trace} at {rate:g}x on {live.url}", file=sys.stderr)
            try:
                n = play(args.trace, live, rate=rate)
            except KeyboardInterrupt:
                return 130
        print(f"cosim: {n} messages published")
        return 0

    out = Path(args.out) if args.out else default_out(Path(args.trace))
    report = replay(args.trace, out)
    print(f"{report['experiment']} ({report['status']}): report recomputed from {args.trace} -> {out}/")
    return 0


def _report(args: argparse.Namespace) -> int:
    from cosim.output.compare import paper_report

    result = paper_report(args.run_dirs, Path(args.out))
    print(result.markdown)
    print("files written:")
    for path in result.files:
        print(f"  {path}")
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from cosim.sweep import run_sweep

    start = time.perf_counter()
    result = run_sweep(args.sweep, out=args.out, workers=args.workers, scheduler=args.scheduler, progress=not args.quiet,
                       force=args.force, plots=not args.no_plots)
    done = sum(not r.get("skipped") and r["status"] == "completed" for r in result.records)
    skipped = sum(bool(r.get("skipped")) for r in result.records)
    again = [r for r in result.records if r.get("again")]
    if not args.quiet:
        rerun = f", {len(again)} run again as changed since completed" if again else ""
        print(f"{result.sweep.name}: {len(result.records)} variants, {done} run, {skipped} skipped, "
              f"{len(result.failed)} failed{rerun} in {time.perf_counter() - start:.1f} s wall -> {result.out}/")
        for r in again:
            print(f"  {r['name']}: run again: {r['again']}")
        for r in result.failed:
            print(f"  {r['name']}: {r['status']}: {r['error']}")
        for path in result.files:
            print(f"  {path}")
        if result.no_plot:
            print(f"  no sweep.png: {result.no_plot}")
    if result.interrupted:
        print(f"cosim: interrupted; finished variants stay in {result.out}/ (run again to resume)", file=sys.stderr)
        return 130
    return 1 if result.failed else 0


def _schema(args: argparse.Namespace) -> int:
    from cosim.scenario.schema import experiment_schema, schema_text
    from cosim.sweep.spec import sweep_schema

    sys.stdout.write(schema_text(sweep_schema() if args.sweep else experiment_schema()))
    return 0


def _inspect(args: argparse.Namespace) -> int:
    import json

    from cosim.fmu.inspect_fmu import describe, format_text

    info = describe(args.fmu)
    print(json.dumps(info, indent=2, default=str) if args.json else format_text(info))
    return 0


def _fmu_build(args: argparse.Namespace) -> int:
    from fmus import FMUBuildError, export_fmu

    try:
        path = export_fmu(Path(args.out), args.fmi)
    except FMUBuildError as e:
        raise CosimError(str(e)) from None
    print(path)
    return 0


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="cosim", description="Co-simulation of wireless networked control systems")
    sub = p.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run an experiment YAML")
    run.add_argument("experiment", help="experiment file (YAML)")
    run.add_argument("--out", help="output directory (default runs/<name>)")
    run.add_argument("--seed", type=int, help="override the experiment's seed")
    run.add_argument("--duration", type=float, help="override the simulated duration [s]")
    run.add_argument("--set", action="append", metavar="PATH=VALUE",
                     help="override any field by its dotted path, e.g. loops.0.sampling.period=0.01; * for every "
                          "element, e.g. loops.*.sampling.period=0.02 (repeatable)")
    run.add_argument("-q", "--quiet", action="store_true", help="no progress bar, no summary")
    run.add_argument("--force", action="store_true", help="run even if the estimated wall time, memory or trace size "
                     "exceeds the limits (24 h, 16 GB, 100 GB; cosim.scenario.budget)")
    run.add_argument("--network-from", metavar="TRACE", help="replace the network by the per-packet delays and losses "
                     "recorded in TRACE (trace.level=packets), matched by flow and sequence number")
    run.add_argument("--no-plots", action="store_true", help="no figures (trace, report.json and report.md only): "
                     "for scripts and sweeps, a second or more less per run")
    run.add_argument("--live", action="store_true", help="publish the trace while simulating on a Foxglove WebSocket (127.0.0.1)")
    run.add_argument("--port", type=int, default=8765, help="with --live: WebSocket port on 127.0.0.1 (default 8765)")
    run.set_defaults(func=_run)

    rpl = sub.add_parser("replay", help="recompute report.json, report.md and the plots from a trace alone")
    rpl.add_argument("trace", help="trace.mcap written by cosim run")
    rpl.add_argument("--out", help="output directory (default <run dir>-replay beside the trace's directory)")
    rpl.add_argument("--play", action="store_true", help="re-publish the trace in simulated time on a Foxglove WebSocket (127.0.0.1)")
    rpl.add_argument("--rate", default="1", help="with --play: simulated seconds per wall second (default 1; inf: at once)")
    rpl.add_argument("--port", type=int, default=8765, help="with --play: WebSocket port on 127.0.0.1 (default 8765)")
    rpl.set_defaults(func=_replay)

    net = sub.add_parser("network", help="the experiment's network alone, with periodic flows at each sampling time")
    net.add_argument("experiment", help="experiment file with network.kind: packet")
    net.add_argument("--periods", help="comma-separated sampling times [s] (default: the first loop's)")
    net.add_argument("--duration", type=float, help="simulated seconds per sampling time (default: the experiment's)")
    net.add_argument("--set", action="append", metavar="PATH=VALUE", help="override a field (repeatable)")
    net.add_argument("--json", action="store_true", help="print the rows as JSON")
    net.add_argument("--backend", choices=("packet", "ns3", "both"), default="packet",
                     help="the Python packet network, ns-3 (pip install -e '.[ns3]'), or both side by side (default packet)")
    net.add_argument("--force", action="store_true", help="skip the resource estimate's limits (as cosim run --force)")
    net.set_defaults(func=_network)

    util = sub.add_parser("utility", help="the loops' utility functions U(z) (paper eq. 13)")
    util.add_argument("experiment", help="experiment file")
    util.add_argument("--periods", help="comma-separated sampling times [s] (default: the paper's six)")
    util.add_argument("--set", action="append", metavar="PATH=VALUE", help="override a field (repeatable)")
    util.add_argument("--json", action="store_true", help="print per loop the list of {period, rate, utility, derivative}")
    util.add_argument("--plot", metavar="PNG", default="utility.png", help="write the plot of U like the paper's Fig. 4 (default utility.png)")
    util.add_argument("--model", action=argparse.BooleanOptionalAction, default=None,
                      help="packet networks: the network model's optimum (W^l, W, Table I) for nominal and calibrated "
                           "capacities (default: printed; in --json, under the key network_model, only with --model)")
    util.set_defaults(func=_utility)

    rep = sub.add_parser("report", help="finished runs side by side: the paper's tables and figures")
    rep.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", help="a directory written by cosim run (several to compare)")
    rep.add_argument("--out", default="paper_report", help="output directory (default ./paper_report)")
    rep.set_defaults(func=_report)

    swp = sub.add_parser("sweep", help="an experiment over a grid of overrides and seeds, in parallel; one table, one plot")
    swp.add_argument("sweep", help="sweep file (YAML): base, grid/variants, seeds, plot")
    swp.add_argument("--workers", type=int, help="local worker processes (default: the number of CPUs)")
    swp.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask distributed scheduler instead, e.g. tcp://127.0.0.1:8786")
    swp.add_argument("--out", help="output directory (default sweeps/<name>); a rerun skips the variants done")
    swp.add_argument("-q", "--quiet", action="store_true", help="no progress, no summary")
    swp.add_argument("--force", action="store_true", help="run variants even if their resource estimate is over the limits")
    swp.add_argument("--no-plots", action="store_true", help="no figures per variant (the sweep's table and sweep.png still)")
    swp.set_defaults(func=_sweep)

    sch = sub.add_parser("schema", help="the experiment file's JSON Schema (as schema/experiment.json), for editors and validators")
    sch.add_argument("--sweep", action="store_true", help="the sweep file's instead (as schema/sweep.json)")
    sch.set_defaults(func=_schema)

    ins = sub.add_parser("inspect", help="a third-party FMU's interfaces and variables, and a YAML endpoint for it")
    ins.add_argument("fmu", help="path to an .fmu (FMI 2 or 3)")
    ins.add_argument("--json", action="store_true", help="print the facts as JSON")
    ins.set_defaults(func=_inspect)

    fmu = sub.add_parser("fmu", help="the project's own FMUs")
    fmu_sub = fmu.add_subparsers(dest="fmu_command", required=True)
    build = fmu_sub.add_parser("build", help="build the generic LTI FMU and copy it to a directory")
    build.add_argument("--out", required=True, help="directory to write the .fmu into")
    build.add_argument("--fmi", type=int, choices=(2, 3), default=2, help="FMI version (default 2)")
    build.set_defaults(func=_fmu_build)
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:  # SIGTERM (kill, a batch system, a container's stop) is Ctrl-C: the same clean stop, exit 130
        previous = signal.signal(signal.SIGTERM, signal.default_int_handler)
    except ValueError:  # not the main thread: leave signals alone
        previous = None
    try:
        return args.func(args)
    except CosimError as e:
        print(f"cosim: error: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:  # before or after a run's own handling (loading, writing plots)
        print("cosim: interrupted", file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
