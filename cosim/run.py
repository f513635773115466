"""``cosim run``: build the scenario of an experiment, advance it under the RTI, report.

Everything that can be wrong with the input — the file, an FMU, a variable name — is found
while building, before the output directory is touched. The run then writes into a fresh
directory beside the target and moves it into place when it ends (normally, on a failure
or on Ctrl-C, each with the trace closed and ``report.json`` saying how it ended), so the
target always holds one whole run.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import sys
import tempfile
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from network import FixedChannel, IdealChannel
from network.clock import to_ns

from cosim.errors import CosimError, SimulationError
from cosim.scenario.experiment import PACKET_LEVEL, Experiment
from cosim.fmu.instance import FMUModel
from cosim.adaptation.cross_layer import AdaptiveSampling, CrossLayerFederate, LoopState
from cosim.federates.loop import ControllerNode, LoopRecord, PlantNode, WaveControllerNode, WavePlantNode, _ObserverPort, _Port, _ProbePort
from cosim.fmu.models import ResolvedEndpoint, open_endpoint
from cosim.federates.monitor import WINDOWS_SCHEMA, WINDOWS_TOPIC, NetworkMonitor, window_length
from cosim.federates.network_federate import ChannelFederate, NetworkFederate, PacketFederate
from cosim.federates.packet_network import add_loop_flows, build_network, event_instants, network_faults
from cosim.output.plots import PLOTS, Timelines, first_burst
from cosim.output.report import build_report, report_header, write_report
from cosim.federates.rti import RTI
from cosim.federates.sampling import FixedSampling, SamplingClock, loop_phase
from cosim.federates.streams import STREAM_DISTURBANCE, STREAM_NETWORK, rng
from cosim.federates.signals import WhiteNoise, loop_reference
from cosim.control.wave import ControllerSide, PlantSide
from cosim.output.trace import (EVENTS_SCHEMA, EVENTS_TOPIC, LOOP_FORMAT, LOOP_SCHEMA, LOOP_TOPIC, PACKET_FORMAT, PACKET_SCHEMA,
                    PACKET_TOPIC, STATS_SCHEMA, STATS_TOPIC, STATUS_SCHEMA, STATUS_TOPIC, TraceWriter, package_versions)



@dataclass
class Scenario:
    """An assembled co-simulation, ready to run."""

    experiment: Experiment
    rti: RTI
    network: NetworkFederate
    records: list[LoopRecord]
    models: list[FMUModel] = field(default_factory=list)
    trace: TraceWriter | None = None
    cross_layer: CrossLayerFederate | None = None
    monitor: NetworkMonitor | None = None

    def close(self) -> None:
        if self.trace is not None:
            self.trace.close()
        for m in self.models:
            m.close()


def load_models(experiment: Experiment, stack: ExitStack) -> list[tuple[tuple[FMUModel, ResolvedEndpoint], ...]]:
    """Build or load every FMU and check its variables; raises CosimError on bad input.

    With wave variables the outputs also include the states x[1..n]: the b blocks need the
    IPESH response C_d x(k) of each side (:class:`cosim.federates.loop._Port`).
    """
    from cosim.analysis.closed_loop import check_stable

    pairs = []
    for i, loop in enumerate(experiment.loops):
        models = []
        for role in ("plant", "controller"):
            model, ep = open_endpoint(loop, role, f"loops.{i}.{role}", experiment.duration)
            stack.callback(model.close)
            models.append((model, ep))
        check_stable(models[0][1], models[1][1], f"loops.{i}")
        pairs.append(tuple(models))
    return pairs


def linear_models(experiment: Experiment, pairs, notes: dict | None = None) -> dict | None:
    """Per loop, for ``report.json``: each third-party endpoint's FMU and the interface it ran
    through, the plant's linear model and operating point when the run used one (wave
    variables, utility, ``gains: auto``), the designed controller, and ``notes`` (:func:`cosim.fmu.models.fit_sampling`: an interface
    chosen, a period rounded); None when every endpoint is built in."""
    from cosim.fmu.models import linear_model

    out = {}
    for loop, ends in zip(experiment.loops, pairs):
        entry = {}
        design = ends[1][1].design
        for role, (_, ep) in zip(("plant", "controller"), ends):
            if not ep.third_party:
                continue
            entry[role] = {"fmu": ep.path.name, "interface": ep.interface}
            if role == "plant" and (ep.lti is not None or loop.sampling.policy == "adaptive" or design is not None):
                lin = linear_model(ep)  # cached: the one the run used
                lti = lin.lti
                entry[role].update({"method": lin.method, "about": lin.about, "states": list(lin.states),
                                    "response": ep.response if loop.wave.enabled else None,
                                    "operating_point": lin.operating_point,
                                    "A": lti.A.tolist(), "B": lti.B.tolist(), "C": lti.C.tolist(), "D": lti.D.tolist(),
                                    "Bw": lti.Bw.tolist()})
                if lin.note:
                    entry[role]["note"] = lin.note
        if design is not None:
            entry["controller"] = {"gains": "auto", **design.as_dict()}
        if (notes or {}).get(loop.name):
            entry["notes"] = list(notes[loop.name])
        if entry:
            out[loop.name] = entry
    return out or None


def build(experiment: Experiment, pairs: list[tuple[FMUModel, FMUModel]], trace: TraceWriter | None,
          check_only: bool = False, network_from=None) -> Scenario:
    """Assemble the federates; ``check_only`` stops before the cross-layer algorithm (whose
    utilities and model solves cost a fraction of a second; an input error there still
    leaves ``out`` untouched, see :func:`run_experiment`). ``network_from`` (a
    :class:`cosim.output.trace_network.RecordedNetwork`) replaces the network by a recorded one."""
    rti = RTI()
    net = experiment.network
    on_packet = None
    if trace is not None and experiment.trace.level == "packets":
        channel_id = trace.channel(PACKET_TOPIC, PACKET_SCHEMA)

        def on_packet(event, t, flow, seq, delay, reason, link, _w=trace.write, _c=channel_id, _f=PACKET_FORMAT):
            _w(_c, t, _f % (t, event.encode(), flow.encode(), seq, delay, reason.encode(), link.encode()))

    if network_from is not None:
        from cosim.output.trace_network import TraceNetworkFederate

        network = TraceNetworkFederate(rti, network_from, on_packet)
    elif net.kind == "packet":
        network = PacketFederate(rti, build_network(experiment, STREAM_NETWORK), net.packet_size, on_packet)
    elif net.kind == "ns3":
        from cosim.federates.ns3_network import Ns3Federate

        if check_only:  # the topology and routes are checked without starting ns-3 (one simulator per process)
            from cosim.federates.ns3_network import check_routes

            check_routes(experiment)
            network = NetworkFederate(rti, on_packet)
        else:
            network = Ns3Federate(rti, experiment, on_packet)
    else:
        channel = IdealChannel() if net.kind == "ideal" else FixedChannel(net.delay, net.loss, rng(experiment.seed, STREAM_NETWORK))
        network = ChannelFederate(rti, channel, on_packet)
        network.kind = net.kind
    network_handle = rti.join(network)
    events = net.events if net.kind in PACKET_LEVEL and network_from is None else []
    breaks = event_instants(net.model_dump(), experiment.duration) if events else []
    records = []
    adaptive = []
    for i, (loop, ((plant_model, plant_ep), (controller_model, controller_ep))) in enumerate(zip(experiment.loops, pairs)):
        if net.kind in PACKET_LEVEL and network_from is None:
            sensor, control = add_loop_flows(network, experiment, i)
        else:
            plant_node = loop.plant.node or f"{loop.name}.plant"
            controller_node = loop.controller.node or f"{loop.name}.controller"
            sensor = network.add_flow(f"{loop.name}/sensor", loop.name, plant_node, controller_node)
            control = network.add_flow(f"{loop.name}/control", loop.name, controller_node, plant_node)
        if loop.sampling.policy == "adaptive":
            policy = AdaptiveSampling(loop.sampling.period, loop.sampling.min_period, loop.sampling.max_period)
            adaptive.append((i, policy, sensor, control))
        else:
            policy = FixedSampling(loop.sampling.period)
        clock = SamplingClock(policy, loop_phase(loop.sampling.phase, loop.sampling.period, experiment.seed, i))
        d = loop.plant.disturbance
        noise = WhiteNoise(d.psd, d.bursts, rng(experiment.seed, STREAM_DISTURBANCE, i)) if d is not None else None
        reference = loop_reference(experiment, plant_ep, plant_model)
        record = LoopRecord(loop.name, metrics_from=experiment.metrics_from, breaks=breaks)
        records.append(record)
        write = None
        if trace is not None:
            channel_id = trace.channel(LOOP_TOPIC.format(loop.name), LOOP_SCHEMA)

            def write(t, data, _w=trace.write, _c=channel_id):
                _w(_c, t, data)

        plant_args = (f"{loop.name}.plant", rti, network_handle, plant_model, clock, reference, noise, sensor, record, write, LOOP_FORMAT)
        controller_args = (f"{loop.name}.controller", rti, network_handle, controller_model, clock, reference, control)
        if loop.wave.enabled:
            if plant_ep.response == "probe":
                plant_port = _ProbePort()
            elif plant_ep.response == "observer":
                plant_port = _ObserverPort(plant_ep.lti)
            else:
                plant_port = _Port(plant_ep.lti)
            controller_port = _Port(controller_ep.lti)
            b = loop.wave.b
            if b == "auto":
                b = controller_port.at(loop.sampling.period)[1]
            plant = WavePlantNode(*plant_args, side=PlantSide(b, loop.wave.fill), port=plant_port,
                                  n_states=plant_ep.lti.A.shape[0] if plant_ep.response == "state" else 0)
            controller = WaveControllerNode(*controller_args, side=ControllerSide(b, loop.wave.fill), port=controller_port,
                                            n_states=controller_ep.lti.A.shape[0])
        else:
            plant, controller = PlantNode(*plant_args), ControllerNode(*controller_args, step_average=controller_ep.step_average)
        control.receiver = rti.join(plant)
        sensor.receiver = rti.join(controller)
    if events and not check_only:
        write = None
        if trace is not None:
            events_channel = trace.channel(EVENTS_TOPIC, EVENTS_SCHEMA)

            def write(t, row, _w=trace.write_json, _c=events_channel):
                _w(_c, t, row)

        network.schedule_events(network_faults(experiment, STREAM_NETWORK), net.route_detection, write)
    cross_layer = None
    if adaptive and not check_only:
        cross_layer = build_cross_layer(experiment, network, adaptive, trace)
        rti.join(cross_layer)
    monitor = None
    if not check_only:  # joins last: it reads the counters after every other federate's events at its instants
        write = None
        if trace is not None:
            windows_channel = trace.channel(WINDOWS_TOPIC, WINDOWS_SCHEMA)

            def write(t, row, _w=trace.write_json, _c=windows_channel):
                _w(_c, t, row)

        monitor = NetworkMonitor(network, window_length(experiment.duration), write)
        rti.join(monitor)
    return Scenario(experiment, rti, network, records, trace=trace, cross_layer=cross_layer, monitor=monitor)


def build_cross_layer(experiment: Experiment, network, adaptive, trace) -> CrossLayerFederate:
    """The online algorithm for the adaptive loops: utilities, and D_h from Table I's start
    (the W^l bound D^l on the model of the network that runs, ``adaptation.capacity``)."""
    from cosim.adaptation.delay_tuning import delay_lower_bound
    from cosim.adaptation.optimization import network_model
    from cosim.analysis.utilities import utilities

    utility = utilities(experiment)
    model = network_model(experiment)
    lower = None
    states = []
    for i, policy, sensor, control in adaptive:
        spec = experiment.loops[i].sampling
        if spec.delay_requirement == "optimal":
            if lower is None:
                lower = delay_lower_bound(model, utility)
            D, tune = float(lower[i]), True
        else:
            D, tune = float(spec.delay_requirement), False
        states.append(LoopState(i, experiment.loops[i].name, utility[i], policy, sensor, control, D, tune,
                                experiment.adaptation.adjustment))
    return CrossLayerFederate(experiment, network, states, utility, trace, model=model)


def run_experiment(
    experiment: Experiment,
    out: str | Path,
    source_text: str = "",
    progress: bool = True,
    plots: bool = True,
    network_from: str | Path | None = None,
    live=None,
) -> dict[str, Any]:
    """Run an experiment, write ``trace.mcap``, ``report.json``, ``report.md`` and the plots
    into ``out``; return the report. Bad input raises :class:`CosimError` before ``out`` is
    touched; a failure during the run is reported in the files and re-raised.

    ``live``: a :class:`cosim.output.live.LivePublisher` that gets every trace message as it is
    written (the caller closes it).
    ``network_from``: a trace recorded at level ``packets``, whose per-packet delays and
    losses replace the network (:mod:`cosim.output.trace_network`)."""
    out = Path(out)
    check_out_dir(out)
    recorded = None
    if network_from is not None:
        from cosim.output.trace_network import load_recorded_network

        recorded = load_recorded_network(network_from, experiment)
    from cosim.fmu.models import fit_sampling

    experiment, notes = fit_sampling(experiment)  # the loops' instants on their fixed-step FMUs' grids
    for lines in notes.values():
        for line in lines:
            print(f"cosim: warning: {line}", file=sys.stderr)
    with ExitStack() as stack:
        try:
            pairs = load_models(experiment, stack)
        except SimulationError as e:  # an isolated FMU's process died while loading or linearizing it
            _failed_before_start(experiment, out, e)
            raise
        build(experiment, pairs, None, check_only=True, network_from=recorded)  # every network error surfaces before `out` is touched
        out.parent.mkdir(parents=True, exist_ok=True)
        work = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
        os.chmod(work, 0o777 & ~umask())  # mkdtemp's 0700 would become the run directory's mode
        trace = None
        started = False
        try:
            resolved = experiment.model_dump(mode="json")
            if experiment.trace.level != "off":
                meta = {
                    # `resolved`: the experiment as run (overrides applied), for `cosim replay`
                    "experiment": {"name": experiment.name, "yaml": source_text or yaml.safe_dump(experiment.model_dump(mode="json"), sort_keys=False),
                                   "seed": str(experiment.seed), "resolved": json.dumps(resolved)},
                    "versions": package_versions(),
                }
                trace = stack.enter_context(TraceWriter(work / "trace.mcap", meta))
            if live is not None:  # every message to the viewers too (cosim.output.live)
                from cosim.output.live import Tee

                trace = Tee(trace, live) if trace is not None else Tee(live)
            scenario = build(experiment, pairs, trace, network_from=recorded)
            stack.callback(getattr(scenario.network, "close", lambda: None))  # ns-3: its simulator destroyed
            status, error, raised = "completed", None, None
            started = True
            try:
                simulate(scenario, experiment.duration, progress)
            except SimulationError as e:
                status, error, raised = "failed", str(e), e
            except KeyboardInterrupt as e:
                status, error, raised = "interrupted", "interrupted by the user", e
            simulated = scenario.rti.now[0] / 1e9 if status != "completed" else experiment.duration
            scenario.monitor.snapshot(simulated)
            stats = scenario.network.stats(simulated)
            adaptation = scenario.cross_layer.summary() if scenario.cross_layer is not None else None
            models = linear_models(experiment, pairs, notes)
            if trace is not None:  # what the report needs beyond the loops' samples (cosim replay)
                trace.write_json(trace.channel(STATS_TOPIC, STATS_SCHEMA), simulated, stats)
                done = {"t": simulated, "status": status, "error": error, "simulated": simulated, "adaptation": adaptation}
                if models:
                    done["models"] = models
                trace.write_json(trace.channel(STATUS_TOPIC, STATUS_SCHEMA), simulated, done)
                trace.close()
            report = build_report(report_header(resolved), scenario.records, stats, simulated, status, error, adaptation, models)
            timelines = Timelines(scenario.monitor.windows,
                                  {lp.name: lp.history for lp in scenario.cross_layer.loops} if scenario.cross_layer else {})
            write_report(report, scenario.records, work, plots=plots and status != "interrupted", burst=first_burst(resolved),
                         timelines=timelines)
        except BaseException:
            if trace is not None:
                trace.close()
            if started:
                _replace(work, out)  # keep what a run that got going wrote
            else:
                shutil.rmtree(work, ignore_errors=True)
            raise
        _replace(work, out)
    if raised is not None:
        raise raised
    return report


def _failed_before_start(experiment: Experiment, out: Path, error: SimulationError) -> None:
    """``out`` holds a whole failed run when an FMU died before the co-simulation started:
    ``report.json`` with the status, the error (naming the endpoint and the phase) and no loops."""
    out.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    os.chmod(work, 0o777 & ~umask())
    report = {**report_header(experiment.model_dump(mode="json")), "status": "failed", "error": str(error),
              "simulated": 0.0, "loops": []}
    (work / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    _replace(work, out)


def simulate(scenario: Scenario, duration: float, progress: bool = True) -> None:
    """Advance the RTI to ``duration`` in slices, with a progress bar after 2 s of wall time.

    SIGINT (Ctrl-C) and SIGTERM stop the RTI between two grants, so every federate, the
    trace and the metrics are left at the same consistent instant; then KeyboardInterrupt
    is raised for the caller to close and report.
    """
    rti = scenario.rti
    slices = 200
    bar = None
    if progress and sys.stderr.isatty():  # a log file gets no carriage-return animation
        from tqdm import tqdm

        bar = tqdm(total=duration, unit="s sim", delay=2.0, file=sys.stderr, leave=False,
                   bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} s simulated [{elapsed}<{remaining}]")
    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            previous[sig] = signal.signal(sig, lambda *_: rti.request_stop())
        except ValueError:  # not the main thread: leave signals alone
            pass
    end = to_ns(duration)  # the RTI's logical time is integer nanoseconds
    try:
        for i in range(1, slices + 1):
            until = end * i // slices
            rti.run(until)
            if rti.stopped:
                raise KeyboardInterrupt
            if bar is not None:
                bar.update(until / 1e9 - bar.n)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if bar is not None:
            bar.close()


def umask() -> int:
    """The process's umask, read without setting it where possible (os.umask has to set it:
    a moment in which another thread, e.g. of a Dask worker, would create files unmasked)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


RUN_FILES = {"trace.mcap", "report.json", "report.md", *PLOTS}


def check_out_dir(out: Path) -> None:
    """Refuse to replace anything but an earlier run's directory."""
    if not out.exists():
        return
    if not out.is_dir():
        raise CosimError(f"--out {out}: exists and is not a directory")
    foreign = [p.name for p in out.iterdir() if p.name not in RUN_FILES]
    if foreign:
        raise CosimError(f"--out {out}: exists and holds files that are not a cosim run's (e.g. {foreign[0]!r}); choose another directory")


def _replace(work: Path, out: Path) -> None:
    """Move the finished run directory into place, replacing an earlier run there."""
    if out.exists():
        old = out.with_name(f".{out.name}.old-{os.getpid()}")
        out.rename(old)
        work.rename(out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        work.rename(out)
