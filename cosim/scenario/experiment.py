"""The experiment's schema: typed pydantic models of every field, with their own checks.

Reading a file into it — safe YAML, ``--set`` overrides, ``generate:``, the semantic checks
and the budget — is :mod:`cosim.scenario.loading`; a validation error's one line is
:mod:`cosim.scenario.describe`.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, field_validator, model_validator

PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegativeFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
Probability = Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)]
UNITS = {"s": "seconds", "m": "metres", "bit/s": "bit/s", "bytes": "bytes"}


def unit(symbol: str) -> Any:
    """A field's unit, for the schema (``unit``, the description) and the error messages."""
    return Field(description=f"in {UNITS[symbol]}", json_schema_extra={"unit": symbol})


Seconds = Annotated[float, Field(gt=0, allow_inf_nan=False), unit("s")]
NonNegativeSeconds = Annotated[float, Field(ge=0, allow_inf_nan=False), unit("s")]
Metres = Annotated[float, Field(gt=0, allow_inf_nan=False), unit("m")]
BitRate = Annotated[float, Field(gt=0, allow_inf_nan=False), unit("bit/s")]
# A name that becomes a directory (runs/<name>) or part of a flow name (<loop>/sensor): one
# path component, no separators or control characters.
def _not_dots(name: str) -> str:
    if name in (".", ".."):
        raise ValueError(f"expected a name, not {name!r}")
    return name


Name = Annotated[str, Field(min_length=1, max_length=100, pattern=r"^[^/\\\x00-\x1f\x7f]+$"), AfterValidator(_not_dots)]
MSDU_MAX = 2304  # bytes: the largest 802.11 MAC service data unit (IEEE Std 802.11-2016 §9.2.4.7)


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Reference(Strict):
    """r(t) = offset + amplitude·sin(2π t / period), or per sample r[k] = … sin(2π k / samples).

    ``kind``: the reference's shape (a sine). ``period`` [s]: the sine's period in time.
    ``amplitude``: its amplitude, in the plant output's unit. ``offset``: a constant added to
    it. ``form``: ``time`` (r a function of t) or ``per_sample`` (r a function of the sample
    index k, ``samples`` samples per period, as the paper writes it).

    ``about``: what the sine is around, besides ``offset`` — each loop's plant output at its
    operating point (``operating_point``: y_op of a linearized FMU, C x0 of a built-in model)
    or ``zero``.

    The paper defines r per sample (r[k] = sin(2πk/80)); with an adaptive sampling time that
    would change the trajectory itself, so the default is time-based (see paper/NOTES.md).
    """

    kind: Literal["sine"] = "sine"
    period: Seconds = 1.0
    amplitude: FiniteFloat = 1.0
    offset: FiniteFloat = 0.0
    about: Literal["operating_point", "zero"] = "operating_point"
    form: Literal["time", "per_sample"] = "time"
    samples: Annotated[int, Field(gt=0)] = 80


class Bursts(Strict):
    """The disturbance is on during [start + k·every, start + k·every + duration).

    ``every`` [s]: the bursts' period. ``duration`` [s]: each burst's length. ``start`` [s]:
    the first burst's start."""

    every: Seconds = 15.0
    duration: Seconds = 1.0
    start: NonNegativeSeconds = 0.0

    @model_validator(mode="after")
    def _duration_fits(self) -> "Bursts":
        if self.duration > self.every:
            raise ValueError(f"duration ({self.duration:g} s) must not exceed every ({self.every:g} s)")
        return self


class Disturbance(Strict):
    """White noise of power spectral density ``psd`` on the plant's disturbance input.

    ``input``: the FMU variable the noise enters (a third-party plant; the built-in models
    have one). ``bursts``: the noise is on only in bursts (absent: all the time).
    """

    psd: NonNegativeFloat
    input: str | None = None
    bursts: Bursts | None = None


class UtilityTable(Strict):
    """A user-supplied utility U at sampling times T (instead of the model's eq. 13).

    ``periods`` [s]: the sampling times; ``values``: U at each, in (0, 1]; fitted as
    U = 1 − c·T^p.
    """

    periods: Annotated[list[Seconds], Field(min_length=2)]
    values: Annotated[list[Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)]], Field(min_length=2)]

    @model_validator(mode="after")
    def _same_length(self) -> "UtilityTable":
        if len(self.periods) != len(self.values):
            raise ValueError(f"periods ({len(self.periods)}) and values ({len(self.values)}) must have the same length")
        if len(set(self.periods)) != len(self.periods):
            raise ValueError("periods must be distinct")
        return self


class Linearization(Strict):
    """How a third-party FMU's LTI model (utility, wave variables, ``gains: auto``) is obtained.

    ``method``: ``jacobian`` — finite differences (or the FMU's directional derivatives)
    through model exchange; ``identify`` — a short random excitation (``samples`` steps of
    ``step`` s, the input ±``amplitude`` about its start value, and its mirror), fitted by
    least squares, through co-simulation (model exchange for an FMU without it); ``auto``
    (default) — the Jacobian where the FMU offers model exchange and the Jacobian says the
    output depends on the input, identification otherwise (a hybrid plant whose mode at
    the start decouples them), said in one warning line. ``model_exchange`` and
    ``identification`` are the same as ``jacobian`` and ``identify``.
    ``about``: where the model holds — the FMU's own start (its initial state and the
    inputs' start values: ``start``), the steady state it reaches with those inputs
    (``steady``, found through model exchange) or along the trajectory it follows from its
    start (``trajectory``, identified from the samples after the first quarter: a hybrid
    plant's start-up mode is left out). The model is in deviations from that point.
    ``order``: the model order identified when the states are unknown (default: found from
    the data). ``amplitude``: the excitation's size, in the input's unit. ``step`` [s] and
    ``samples``: the excitation's step and its number of steps.
    """

    method: Literal["auto", "jacobian", "identify", "model_exchange", "identification"] = "auto"
    about: Literal["start", "steady", "trajectory"] = "start"
    amplitude: PositiveFloat = 1e-3
    step: Seconds = 0.01
    samples: Annotated[int, Field(ge=20, le=100000)] = 400
    order: Annotated[int, Field(ge=1, le=8)] | None = None


class SystemComponent(Strict):
    """One FMU of a ``system:``: ``fmu`` its file (a path from the working directory),
    ``parameters`` its start values."""

    fmu: str
    parameters: dict[str, Any] = Field(default_factory=dict)


class SystemConnection(Strict):
    """``from`` an output, ``to`` an input, each ``component.variable``; the value arriving
    is ``factor``·value + ``offset`` (SSP's linear transformation)."""

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)
    from_: Annotated[str, Field(alias="from", pattern=r"^[^.]+[.].+$")]
    to: Annotated[str, Field(pattern=r"^[^.]+[.].+$")]
    factor: Annotated[float, Field(allow_inf_nan=False)] = 1.0
    offset: Annotated[float, Field(allow_inf_nan=False)] = 0.0


class System(Strict):
    """A plant (or controller) made of several FMUs, as an SSP's system is:
    ``components`` by name, ``connections`` between their variables, ``step`` [s] the
    fixed sub-step they are stepped together at (default 1 ms). The loop's ``input`` and
    ``output`` are then ``component.variable``."""

    components: Annotated[dict[Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")], SystemComponent],
                          Field(min_length=1)]
    connections: list[SystemConnection] = Field(default_factory=list)
    step: Annotated[float, Field(gt=0, allow_inf_nan=False), unit("s")] | None = None

    @model_validator(mode="after")
    def _ends_exist(self) -> "System":
        for i, c in enumerate(self.connections):
            for key, end in (("from", c.from_), ("to", c.to)):
                comp = end.split(".", 1)[0]
                if comp not in self.components:
                    raise ValueError(f"connections.{i}.{key}: {end!r} names no component (have "
                                     f"{', '.join(self.components)})")
        return self


class Endpoint(Strict):
    """A plant or a controller: a built-in model name or a path to an ``.fmu``.

    ``fmu``: ``robot_joint``, ``pi_controller``, ``lti`` (the built-in models) or a path to an
    FMU file (``~`` expanded; a relative path is taken from the working directory). ``fmi``: the FMI version of a built-in model's
    FMU (2 or 3). ``node``: the network node it sits on (packet networks). ``disturbance``:
    the plant's disturbance (plants only).

    For a third-party FMU: ``input``/``output`` name its variables (``cosim inspect``),
    ``parameters`` set start values, ``input_scale``/``output_scale`` convert between the
    loop's signals and the FMU's (FMU input = input_scale·u, y = output_scale·FMU output),
    ``states`` name the variables holding its state (needed by wave variables when the FMU
    has no model exchange), ``linearization`` how its LTI model is found; ``isolate``
    runs the FMU in a separate process, so that a crash of its native code fails the run
    with a message instead of taking the co-simulation down.

    ``output_timing`` says what a controller's output at t_k is: ``before_step`` — read
    after setting e_k and before stepping, u_k = y(t_k) (the causal zero-order hold; the
    default for a third-party FMU), or ``step_average`` — read after stepping over
    [t_k, t_k + T_k], for an FMU whose output is its step average (the IPESH output; the
    built-in controller's ``y_avg``). A plant's output is always sampled before its step.

    ``interface`` says which of the FMU's interfaces runs it: ``cs`` — co-simulation, the
    FMU's own solver (refused when the loop needs steps it cannot take), ``me`` — model
    exchange, integrated here with CVode at any step, ``auto`` — co-simulation when the FMU
    can take the loop's steps (adaptive sampling, a phase and the wave variables' black-box
    probe vary them), else model exchange when it has it, else its co-simulation stepped at
    its own fixed step with the loop's period rounded to a multiple of it.

    ``gains: auto`` (the built-in ``pi_controller`` only) designs the PI's gains from the
    plant's linear model: passive, the most integral gain that keeps 60° of phase margin and 6 dB of
    gain margin with the network's delay at the starting period (:mod:`cosim.control.design`).

    Instead of ``fmu``: ``ssp`` — an SSP archive (``.ssp``) or its ``SystemStructure.ssd``,
    several FMUs and their connections stepped together as one endpoint; or ``system`` —
    the same written here (components and connections). ``input``/``output`` then name the
    system's connectors or ``component.variable``, ``parameters`` take
    ``component.variable`` names.
    """

    fmu: str = ""
    ssp: str | None = None
    system: System | None = None
    fmi: Literal[2, 3] = 2
    parameters: dict[str, Any] = Field(default_factory=dict)
    input: str | None = None
    output: str | None = None
    input_scale: Annotated[float, Field(allow_inf_nan=False)] = 1.0
    output_scale: Annotated[float, Field(allow_inf_nan=False)] = 1.0
    states: list[str] | None = None
    linearization: Linearization = Linearization()
    node: str | None = None
    disturbance: Disturbance | None = None
    isolate: bool = False
    output_timing: Literal["auto", "before_step", "step_average"] = "auto"
    interface: Literal["auto", "cs", "me"] = "auto"
    gains: Literal["auto"] | None = None

    @model_validator(mode="before")
    @classmethod
    def _one_source(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        given = [k for k in ("fmu", "ssp", "system") if data.get(k) not in (None, "")]
        if len(given) != 1:
            raise ValueError("give one of fmu (a built-in model or an .fmu), ssp (an .ssp or .ssd system) or "
                             "system (components and connections)" + (f", not {' and '.join(given)}" if given else ""))
        if given[0] == "ssp":
            data = dict(data, fmu=str(data["ssp"]))
        return data

    @model_validator(mode="after")
    def _scales_nonzero(self) -> "Endpoint":
        for key in ("input_scale", "output_scale"):
            if getattr(self, key) == 0:
                raise ValueError(f"{key} must be nonzero")
        return self


class Sampling(Strict):
    """How the loop's sampling time T_h is chosen.

    ``fixed``: constant ``period``. ``adaptive``: the cross-layer algorithm sets T_h from
    the prices the network carries (``period`` is where it starts), under the delay
    requirement D_h: ``optimal`` (Table I's adjustment, from the W^l lower bound) or a
    fixed number of seconds (the paper's baselines 0.05 and 0.0085). T_h stays within
    [min_period, max_period]. ``phase`` offsets the loop's instants (first at t = 0, then
    φ + k·T): ``aligned`` (φ = 0, all loops sample together), ``random`` (φ uniform in
    [0, period) from the seed, as independent clocks) or φ in seconds.

    ``policy``: ``fixed`` or ``adaptive``. ``period`` [s]: T_h, or where an adaptive loop
    starts. ``delay_requirement``: D_h [s], or ``optimal``. ``min_period`` [s] and
    ``max_period`` [s]: the bounds of an adaptive T_h.
    """

    policy: Literal["fixed", "adaptive"] = "fixed"
    period: Seconds
    delay_requirement: Union[Literal["optimal"], Seconds] = "optimal"
    min_period: Seconds = 0.002
    max_period: Seconds = 0.4
    phase: Union[Literal["aligned", "random"], NonNegativeSeconds] = "aligned"

    @model_validator(mode="after")
    def _bounds(self) -> "Sampling":
        if not self.min_period <= self.period <= self.max_period and self.policy == "adaptive":
            raise ValueError(f"period {self.period:g} s must lie in [min_period {self.min_period:g} s, "
                             f"max_period {self.max_period:g} s]")
        if not isinstance(self.phase, str) and self.phase >= self.period:
            raise ValueError(f"phase {self.phase:g} s must lie in [0, period {self.period:g} s): the offset of the loop's instants")
        return self


class Wave(Strict):
    """Wave-variable transform on both sides of the network (paper Fig. 3).

    ``enabled``: the transform on (the passivity framework) or off (the samples cross as they are).

    ``b`` is the wave impedance; ``auto`` takes the controller's IPESH feedthrough D_d at
    the initial sampling time, which makes the controller side reflectionless.
    ``fill`` is what a side uses when no new wave arrived: ``energy_hold`` (the default:
    hold the last wave as far as the energy received allows, passive and it holds through
    late samples; docs/results.md), ``zero`` (passive too, the literature's dropout rule) or
    ``hold`` (plain hold: not passive, for comparison).
    """

    enabled: bool = True
    b: Union[PositiveFloat, Literal["auto"]] = "auto"
    fill: Literal["zero", "energy_hold", "hold"] = "energy_hold"


class Loop(Strict):
    """One loop; ``utility`` (a table of U at sampling times) replaces the utility function
    the adaptive policy would compute from the models (eq. 13).

    ``name``: the loop's name, one path component (its flows are ``<name>/sensor`` and
    ``<name>/control``). ``plant`` and ``controller``: the two endpoints. ``sampling``: how
    T_h is chosen. ``wave``: the wave-variable transform.
    """

    name: Name
    plant: Endpoint
    controller: Endpoint
    sampling: Sampling
    wave: Wave = Wave()
    utility: UtilityTable | None = None

    @field_validator("controller")
    @classmethod
    def _controller_has_no_disturbance(cls, v: Endpoint) -> Endpoint:
        if v.disturbance is not None:
            raise ValueError("a disturbance acts on the plant, not on the controller")
        return v


class NetworkBase(Strict):
    """``capacity`` [bit/s]: the channel's data rate. ``packet_size`` [bytes]: the payload of
    one sample's packet (the utilization is payload over capacity)."""

    capacity: BitRate = 2e6
    packet_size: Annotated[int, Field(gt=0, le=65535), unit("bytes")] = 260


class IdealNetwork(NetworkBase):
    """No delay, no loss: isolates the discretization error. ``kind``: ``ideal``."""

    kind: Literal["ideal"]


class FixedNetwork(NetworkBase):
    """Constant delay and independent (Bernoulli) loss per packet.

    ``kind``: ``fixed``. ``delay`` [s]: every packet's delay. ``loss``: the probability that
    a packet is lost."""

    kind: Literal["fixed"]
    delay: NonNegativeSeconds = 0.0
    loss: Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False)] = 0.0


class LineTopology(Strict):
    """``n`` nodes on a line, ``spacing`` [m] apart."""

    n: Annotated[int, Field(ge=2)]
    spacing: Metres


class GridTopology(Strict):
    """``rows`` × ``cols`` nodes, ``spacing`` [m] apart; n1 top left, numbered row by row."""

    rows: Annotated[int, Field(ge=1)]
    cols: Annotated[int, Field(ge=1)]
    spacing: Metres


class RandomTopology(Strict):
    """``n`` nodes placed uniformly in a square of side ``area`` [m] (or a rectangle
    [width, height]), drawn from ``seed``."""

    n: Annotated[int, Field(ge=2)]
    area: Union[Metres, tuple[Metres, Metres]]
    seed: Annotated[int, Field(ge=0)] = 0


class Topology(Strict):
    """Node positions [m]: explicit ``nodes`` or one generator (``line``, ``grid``, ``random``).

    ``nodes``: {name: [x, y]} [m].
    """

    nodes: Annotated[dict[Name, tuple[FiniteFloat, FiniteFloat]], Field(min_length=2)] | None = None
    line: LineTopology | None = None
    grid: GridTopology | None = None
    random: RandomTopology | None = None

    @model_validator(mode="after")
    def _exactly_one(self) -> "Topology":
        given = [k for k in ("nodes", "line", "grid", "random") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(f"give exactly one of nodes, line, grid, random (got {', '.join(given) or 'none'})")
        return self


class Loss(Strict):
    """Loss per transmission attempt: ``bernoulli`` (p) or ``gilbert_elliott`` bursts.

    ``model``: ``none``, ``bernoulli`` or ``gilbert_elliott``. ``p``: the Bernoulli loss
    probability. ``p_gb`` and ``p_bg``: the Gilbert–Elliott chain's probabilities of going
    from good to bad and back, per attempt. ``loss_good`` and ``loss_bad``: the loss
    probability in each state.
    """

    model: Literal["none", "bernoulli", "gilbert_elliott"] = "none"
    p: Probability = 0.0
    p_gb: Probability = 0.01
    p_bg: Probability = 0.3
    loss_good: Probability = 0.0
    loss_bad: Probability = 1.0


class DCFOptions(Strict):
    """802.11 DCF parameters (network/dcf.py, network/phy80211.py).

    Defaults are ns-2's Mac/802_11 except ``rts_threshold``: ns-2's default 0 sends RTS/CTS
    before every frame, ours (null) never does; set it to a size in bytes to use RTS/CTS
    for MAC frames above it. Retry limits count transmissions (the standard's and ns-2's
    semantics): 7 means at most 7 attempts. ``immediate_access``: a packet reaching an idle
    station on a medium idle for DIFS goes at once (the standard); false backs off every
    packet, as ns-2.35 does. ``cca_time`` [s]: how long after a frame arrives a node senses it
    (0: at once; 15e-6 is the DSSS aCCATime, under which stations that decide to send within
    it of each other collide, as on ns-3). ``capture``: false — frames that overlap at a
    receiver are both lost (the protocol model; ns-2's 10 dB capture threshold at equal
    power); true — the receiver keeps the frame it began receiving first (ns-3's DSSS
    reception decodes it through an equal-power interferer), and EIFS follows only a frame
    whose preamble a node detected (not frames that collide from their start, nor those
    from beyond the transmission range: energy only, as on ns-3).

    ``cw_min`` and ``cw_max``: the contention window's bounds, in slots. ``short_retry_limit``:
    the transmissions of a frame sent without RTS (and of an RTS); ``long_retry_limit``: of a
    DATA frame sent after a CTS.
    ``basic_rate`` [bit/s]: the rate of the control frames (ACK, RTS, CTS); the PLCP preamble
    and header go at 1 Mbit/s (192 µs) whatever the rates.
    """

    cw_min: Annotated[int, Field(ge=1, le=1023)] = 31
    cw_max: Annotated[int, Field(ge=1, le=65535)] = 1023
    short_retry_limit: Annotated[int, Field(ge=1, le=255)] = 7
    long_retry_limit: Annotated[int, Field(ge=1, le=255)] = 4
    rts_threshold: Annotated[int, Field(ge=0), unit("bytes")] | None = None
    basic_rate: BitRate = 1e6
    immediate_access: bool = True
    cca_time: Annotated[float, Field(ge=0, lt=20e-6, allow_inf_nan=False), unit("s")] = 0.0
    capture: bool = False

    @model_validator(mode="after")
    def _cw_order(self) -> "DCFOptions":
        if self.cw_max < self.cw_min:
            raise ValueError(f"cw_max ({self.cw_max}) must be >= cw_min ({self.cw_min})")
        return self


class MaxWeightOptions(Strict):
    """``weights``: what the slot schedule maximises — the links' backlogs, their congestion
    prices ν_l (eq. 31), or ``auto``: the prices when a loop adapts its sampling (the full
    scheme), the backlogs otherwise. ``retry_limit``: the retries a packet gets in later slots
    after a lost attempt before it is dropped (``channel loss``)."""

    weights: Literal["auto", "backlog", "price"] = "auto"
    retry_limit: Annotated[int, Field(ge=0, le=255)] = 7


class NetworkEvent(Strict):
    """A change of the network at ``at`` s (``network.faults``): exactly one of ``down`` /
    ``up`` (a node's radio goes off / on), ``move`` ({node: [x, y]}, m), ``loss`` (a burst of
    the loss model on ``link`` — ``a-b`` both directions, ``a->b`` one — or on every link,
    until ``until``), ``capacity`` (the data rate [bit/s] from ``at``, until ``until`` or for
    good). Routing learns of a down, up or move ``network.route_detection`` s later."""

    at: NonNegativeSeconds
    until: Seconds | None = None
    down: Name | None = None
    up: Name | None = None
    move: Annotated[dict[Name, tuple[FiniteFloat, FiniteFloat]], Field(min_length=1, max_length=1)] | None = None
    loss: Loss | None = None
    link: Annotated[str, Field(pattern=r"^[A-Za-z0-9_.]+(-|->)[A-Za-z0-9_.]+$")] | None = None
    capacity: BitRate | None = None

    @model_validator(mode="after")
    def _one_change(self) -> "NetworkEvent":
        given = [k for k in ("down", "up", "move", "loss", "capacity") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(f"give exactly one of down, up, move, loss, capacity (got {', '.join(given) or 'none'})")
        if self.loss is not None and self.until is None:
            raise ValueError("a loss burst needs until: the time it ends [s]")
        if self.until is not None and given[0] not in ("loss", "capacity"):
            raise ValueError(f"until: only a loss burst or a capacity change ends; {given[0]} lasts until another event")
        if self.until is not None and self.until <= self.at:
            raise ValueError(f"until ({self.until:g} s) must be after at ({self.at:g} s)")
        if self.link is not None and self.loss is None:
            raise ValueError("link: names the link of a loss burst")
        return self

    @property
    def kind(self) -> str:
        return next(k for k in ("down", "up", "move", "loss", "capacity") if getattr(self, k) is not None)

    def link_nodes(self) -> tuple[str, str, bool] | None:
        """(a, b, both directions) of ``link``."""
        if self.link is None:
            return None
        both = "->" not in self.link
        a, b = self.link.split("-" if both else "->")
        return a, b, both


class PacketNetwork(NetworkBase):
    """The packet-level wireless network: topology, routes, queues, a MAC, loss.

    ``capacity`` is the channel's data rate [bit/s]; ``tx_range`` and ``cs_range`` (the
    interference / carrier-sense range) are in metres. ``routes`` overrides the shortest
    path of a flow (``<loop>/sensor`` plant→controller, ``<loop>/control`` back) by its nodes.

    ``kind``: ``packet``. ``mac``: ``dcf`` (IEEE 802.11 DCF, CSMA/CA) or ``maxweight``
    (slotted max-weight scheduling over the conflict graph). ``topology``: where the nodes
    are. ``queue_limit``: packets per link interface queue (drop-tail). ``loss``: the loss
    of every transmission attempt. ``dcf`` and ``maxweight``: the options of each MAC.
    ``events``: the network's timeline of changes (nodes down, up, moved, loss bursts,
    rate changes).
    """

    kind: Literal["packet"]
    mac: Literal["dcf", "maxweight"] = "dcf"
    topology: Topology
    tx_range: Metres = 250.0
    cs_range: Metres = 250.0
    queue_limit: Annotated[int, Field(ge=1)] = 50
    loss: Loss = Loss()
    routes: dict[str, Annotated[list[str], Field(min_length=2)]] = Field(default_factory=dict)
    dcf: DCFOptions = DCFOptions()
    maxweight: MaxWeightOptions = MaxWeightOptions()
    events: list[NetworkEvent] = Field(default_factory=list)
    route_detection: NonNegativeSeconds = 1.0  # until routing learns of a node down, up or moved

    @model_validator(mode="after")
    def _ranges(self) -> "PacketNetwork":
        if self.cs_range < self.tx_range:
            raise ValueError(f"cs_range ({self.cs_range:g} m) must be >= tx_range ({self.tx_range:g} m)")
        return self

    @field_validator("packet_size")
    @classmethod
    def _fits_a_frame(cls, v: int) -> int:
        if v > MSDU_MAX:
            raise ValueError(f"a {v}-byte packet does not fit an 802.11 frame: expected at most {MSDU_MAX} bytes "
                             f"(the largest MSDU), got {v}")
        return v


class Ns3Network(PacketNetwork):
    """The same network on ns-3 (``pip install -e '.[ns3]'``): every field of ``kind: packet``,
    with ``mac: dcf`` (802.11b DCF; max-weight has no ns-3 counterpart)."""

    kind: Literal["ns3"]

    @model_validator(mode="after")
    def _dcf_only(self) -> "Ns3Network":
        if self.mac != "dcf":
            raise ValueError(f"mac {self.mac!r}: ns-3 runs IEEE 802.11 DCF; expected mac: dcf")
        return self

    @field_validator("events")
    @classmethod
    def _rates_of_80211b(cls, v: list) -> list:
        for e in v:
            if e.capacity is not None and e.capacity not in (1e6, 2e6, 5.5e6, 11e6):
                raise ValueError(f"capacity {e.capacity:g} bit/s: ns-3's 802.11b rates are 1e6, 2e6, 5.5e6 and 11e6")
        return v


Network = Annotated[Union[IdealNetwork, FixedNetwork, PacketNetwork, Ns3Network], Field(discriminator="kind")]
PACKET_LEVEL = ("packet", "ns3")  # the kinds with a topology, routes and a MAC: one network, two simulators


class Trace(Strict):
    """What goes to ``trace.mcap``: nothing, the loops' signals, or also every packet.

    ``level``: ``off``, ``signals`` (every loop's samples, the adaptation, the network's
    windows and counters) or ``packets`` (also every packet event: needed by
    ``--network-from``)."""

    level: Literal["off", "signals", "packets"] = "signals"

    @field_validator("level", mode="before")
    @classmethod
    def _yaml_off(cls, v: Any) -> Any:
        return "off" if v is False else v  # YAML 1.1 reads a bare `off` as false


class Adaptation(Strict):
    """Parameters of the cross-layer algorithm (paper Sec. V), used by adaptive loops.

    Every ``update_period`` seconds each link updates its congestion price ν_l and margin
    σ_l, each flow source its delay price μ_f, each loop its rate z_h = U_h'^{-1}(κ_h);
    ``beta`` and ``gamma`` are the dimensionless price step sizes, scaled per link and
    flow by their own size (:class:`cosim.adaptation.price_steps.RelativeStep`: a price moves by at most
    e^±beta, e^±gamma per update); links measure over the last ``window`` s. The delay
    requirements take one step of Table I (initial step ``adjustment`` s, halved at each
    decrease, at least ε/2; tolerance ``epsilon`` s; D_h kept once 0 ≤ T_h − D_h ≤ ε, while
    T_h stays near it) once a loop's
    inner loop has settled: at least ``outer_period`` s after the last step, its mean T_h
    over the last ``settle_window`` s within ±``settle_band`` of the window before.
    ``delay_model``: the link delay φ(σ) the margins use — ``profiled`` (fitted online from
    measured delays and margins, as the paper does) or ``analytic`` (L/σ, the model's).
    ``neighbour_prices``: each hop stamps into the headers the sum of the prices of its
    conflict neighbourhood (clique prices: every link keeps the price of the channel around
    it; the flows that jam a link, hidden terminals included, pay for it) and prices its
    neighbourhood's time share, instead of its own price and its own measured capacity
    (``off``); ``auto`` = ``on`` (both MACs share a channel; max-weight still schedules on
    each link's own ν_l). ``delay_statistic``: the end-to-end
    delay d_f each destination measures and echoes for μ_f — a quantile (default 0.95: the
    paper's "delay should not exceed one sampling time" for 95 % of the packets) or ``mean``
    (eq. 21 literally; at DCF's knee half the samples then miss their instant).
    ``capacity``: the link capacities of the network model (W^l, W1, W, Table I and every
    starting value) — ``nominal`` (the paper's: the PHY rate, time-shared) or
    ``calibrated`` to the MAC that runs (DCF: Bianchi's saturation throughput of the
    link's contenders; max-weight: the payload of one slot). ``start``: where the prices
    start — ``model`` (the model's price scales ν0, μ0) or ``cold`` (consistent with the
    initial sampling periods: κ_h = U_h'(z_h(0)), μ = 0); ``start_scale`` multiplies the
    start prices. Either way Table I starts at the model's W^l bound D^l.
    """

    update_period: Seconds = 0.2
    beta: PositiveFloat = 0.3   # a link's price moves by at most e^±β per update
    gamma: PositiveFloat = 0.05  # μ slower than ν: the two integrators of the cascade do not cycle
    window: Annotated[float, Field(ge=1.0, allow_inf_nan=False), unit("s")] = 1.0  # the links' estimators average over
    outer_period: Seconds = 2.0  # at least this long between Table I steps ...
    settle_window: Seconds = 2.0  # ... and only once T_h's mean over this long
    settle_band: PositiveFloat = 0.02   # moved less than this fraction from the window before
    adjustment: Seconds = 0.002
    epsilon: Seconds = 0.0005
    delay_model: Literal["analytic", "profiled"] = "profiled"
    neighbour_prices: Literal["auto", "on", "off"] = "auto"
    delay_statistic: Union[Literal["mean"], Annotated[float, Field(gt=0, lt=1)]] = 0.95
    capacity: Literal["nominal", "calibrated"] = "calibrated"
    start: Literal["model", "cold"] = "model"
    start_scale: PositiveFloat = 1.0

    @field_validator("neighbour_prices", mode="before")
    @classmethod
    def _yaml_on_off(cls, v: Any) -> Any:
        return {True: "on", False: "off"}.get(v, v) if isinstance(v, bool) else v  # YAML 1.1 reads on/off as booleans


class Metrics(Strict):
    """Where the report's metrics start: ``from`` seconds into the run (default: one period
    of the reference, the start-up left out). The tracking error averages over [from, end]."""

    model_config = ConfigDict(serialize_by_alias=True)
    from_: NonNegativeSeconds | None = Field(None, alias="from")


def metrics_from(resolved: dict) -> float:
    """The start of the metrics window of an experiment's JSON dump (``model_dump(mode="json")``)."""
    start = (resolved.get("metrics") or {}).get("from")
    return start if start is not None else resolved["reference"]["period"]


class Experiment(Strict):
    """An experiment file: loops over a network, for a simulated duration.

    ``name``: one path component (the default output folder is ``runs/<name>``).
    ``duration`` [s]: simulated time. ``seed``: drives every random stream (loss, backoff,
    noise, random phases). ``reference``: the loops' reference signal. ``loops``: the
    plant–controller pairs (or ``generate:`` for many). ``network``: what carries their
    packets, by ``kind``. ``trace``: what goes to ``trace.mcap``. ``adaptation``: the
    cross-layer algorithm's parameters (adaptive loops). ``metrics``: where the report's
    metrics start.
    """

    name: Name
    duration: Seconds
    seed: Annotated[int, Field(ge=0)] = 0
    reference: Reference = Reference()
    loops: Annotated[list[Loop], Field(min_length=1)]
    network: Network
    trace: Trace = Trace()
    adaptation: Adaptation = Adaptation()
    metrics: Metrics = Metrics()

    @property
    def metrics_from(self) -> float:
        """When the report's metrics start [s]: ``metrics.from``, else one reference period."""
        return self.metrics.from_ if self.metrics.from_ is not None else self.reference.period

    @model_validator(mode="after")
    def _adaptive_needs_packet_network(self) -> "Experiment":
        for i, loop in enumerate(self.loops):
            if loop.sampling.policy == "adaptive" and self.network.kind not in PACKET_LEVEL:
                raise ValueError(f"loops.{i}.sampling.policy: adaptive sampling needs the prices of a packet network, "
                                 f"network.kind: packet or ns3 (got {self.network.kind!r})")
        return self

    @field_validator("loops")
    @classmethod
    def _unique_names(cls, loops: list[Loop]) -> list[Loop]:
        seen: set[str] = set()
        for loop in loops:
            if loop.name in seen:
                raise ValueError(f"duplicate loop name {loop.name!r}")
            seen.add(loop.name)
        return loops


_NETWORK_KINDS = {"ideal", "fixed", "packet", "ns3"}


# ---------------------------------------------------------------- loop generator


class Generate(Strict):
    """``generate:`` — many loops placed on the packet network's topology, expanded into
    ``loops`` before validation (so ``report.json`` and replays see plain loops).

    ``count`` loops named ``<prefix>1 …``; each pair of plant and controller nodes is
    ``hops`` hops apart on the link graph (a number, or [min, max]), so every pair is
    routable; pairs are drawn from ``seed``, and a node hosts at most ``per_node`` endpoints.
    ``plant``/``controller`` are endpoint templates (their ``node`` is filled in),
    ``sampling`` and ``wave`` are every loop's; ``disturbance`` goes on every
    ``disturbed_every``-th plant (loops k, 2k, …), with its bursts' start shifted by
    ``stagger`` seconds per disturbed loop (modulo ``every``), so the bursts do not all coincide.
    """

    count: Annotated[int, Field(ge=1, le=10000)]
    hops: Union[Annotated[int, Field(ge=1)], tuple[Annotated[int, Field(ge=1)], Annotated[int, Field(ge=1)]]] = 1
    seed: Annotated[int, Field(ge=0)] = 0
    prefix: Annotated[str, Field(max_length=50, pattern=r"^[^/\\\x00-\x1f\x7f]*$")] = "loop"
    per_node: Annotated[int, Field(ge=1)] = 1
    plant: Endpoint = Endpoint(fmu="robot_joint")
    controller: Endpoint = Endpoint(fmu="pi_controller")
    sampling: Sampling
    wave: Wave = Wave()
    disturbance: Disturbance | None = None
    disturbed_every: Annotated[int, Field(ge=1)] = 1
    stagger: NonNegativeSeconds = 0.0

    @field_validator("hops")
    @classmethod
    def _hop_range(cls, v):
        if not isinstance(v, int) and v[0] > v[1]:
            raise ValueError(f"[{v[0]}, {v[1]}]: min must be <= max")
        return v

    @field_validator("plant", "controller")
    @classmethod
    def _no_node(cls, v: Endpoint) -> Endpoint:
        if v.node is not None:
            raise ValueError("node is chosen by the generator; leave it out")
        if v.disturbance is not None:
            raise ValueError("give the disturbance as generate.disturbance")
        return v


class _GeneratorInput(BaseModel):
    """What the generator reads of the file, validated first (errors name the same fields)."""

    model_config = ConfigDict(extra="ignore")
    generate: Generate
    network: Network
