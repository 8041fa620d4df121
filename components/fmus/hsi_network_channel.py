"""FMU source: a communication channel over a network (the DelayLine's ports plus diagnostics)."""
from __future__ import annotations

from components.fmus.slave_base import HsiSlave as Fmi2Slave  # the pythonfmu loader finds "class X(Fmi2Slave):"
from components.fmus.slave_base import ParameterError, Status, Var
from components.network import DELAY_MODELS, JITTERS, LOSSES, ORDERS, TRACES, ChannelConfig, parse_trace
from components.network import NetworkChannel as ChannelModel


class NetworkChannel(Fmi2Slave):
    """A channel with time-varying delay, per-packet jitter and packet loss (components/network.py).

    Without jitter and loss it is a delay line y(t) = u(t - T(t)), interpolated
    like DelayLine (a constant T gives DelayLine's output bit for bit); with
    jitter or loss it is a packet network, one packet per communication step,
    and the receiver holds the newest packet that has arrived. In order
    (order = "in-order") nothing overtakes: the time read never goes back and a
    packet waits behind the one sent before it; "reorder" lets them overtake (an
    older packet arriving after a newer one is dropped). The random draws come
    from a generator seeded by ``seed``, part of the FMU state.

    A trace is "t: T; t: T; ..." (linear in between, held outside), or
    "file:NAME" for a two-column CSV file (time, delay) in the model library's
    ``traces`` folder, bundled in the FMU's resources.

    Feedthrough: none (y, age and the counts at t_(k+1) come from samples up to
    t_k). Initial output: y = u, the input set in Initialization Mode; age T(t0)
    for a delay line (its history before t0 is u), 0 for a packet network (u
    counts as sent at t0); all counts zero.
    """

    STRUCTURE = {"width": 6}
    model_description = "Network channel: time-varying delay, jitter and packet loss"
    STATE = ("channel",)

    @classmethod
    def interface(cls, structure: dict[str, int]) -> list[Var]:
        w = structure["width"]
        return [
            Var("width", "local", "Number of channels (structural)", type="Integer", start=w),
            Var("u", "input", "Signal sent into the channel", size=w),
            Var("y", "output", "Signal received: the newest value delivered", size=w, init_depends=("u",)),
            Var("age", "output", "Age of the value held, t - its send time (the effective delay)", "s"),
            Var("T_nominal", "output", "Nominal delay T(t) of the delay model, without jitter", "s"),
            Var("sent", "output", "Packets (samples) sent so far"),
            Var("lost", "output", "Packets lost so far"),
            Var("burst_max", "output", "Longest run of consecutive lost packets so far"),
            Var("out_of_order", "output", "Steps held back (delay line) or packets dropped as overtaken (packets)"),
            Var("T", "parameter", "Nominal delay T: the constant, the mean of the sinusoid, the walk's start",
                "s", start=0.0, min=0.0),
            Var("delay_model", "parameter", f"Delay T(t): {', '.join(DELAY_MODELS)}", type="String",
                start="constant"),
            Var("A", "parameter", "Amplitude of the sinusoidal delay T + A sin(2 pi f t), |A| <= T", "s",
                start=0.0),
            Var("f", "parameter", "Frequency of the sinusoidal delay", "1/s", start=0.0, min=0.0),
            Var("sigma", "parameter", "Random walk: standard deviation of the delay's change over 1 s "
                "(s per sqrt(s))", start=0.0, min=0.0),
            Var("T_min", "parameter", "Random walk: smallest delay (reflecting bound)", "s", start=0.0, min=0.0),
            Var("T_max", "parameter", "Random walk: largest delay (reflecting bound)", "s", start=0.0, min=0.0),
            Var("trace", "parameter", "Trace 't: T; ...' (s: s) or 'file:NAME' (a CSV of time, delay)",
                type="String", start=""),
            Var("jitter", "parameter", f"Per-packet jitter: {', '.join(JITTERS)}", type="String", start="none"),
            Var("jitter_scale", "parameter", "Jitter scale: uniform width, normal deviation, exponential mean",
                "s", start=0.0, min=0.0),
            Var("order", "parameter", f"Delivery: {', '.join(ORDERS)}", type="String", start="in-order"),
            Var("loss", "parameter", f"Packet loss: {', '.join(LOSSES)}", type="String", start="none"),
            Var("p_loss", "parameter", "Bernoulli loss probability per packet", start=0.0, min=0.0),
            Var("p_gb", "parameter", "Gilbert-Elliott: probability good -> bad per packet", start=0.0, min=0.0),
            Var("p_bg", "parameter", "Gilbert-Elliott: probability bad -> good per packet", start=1.0, min=0.0),
            Var("loss_good", "parameter", "Gilbert-Elliott: loss probability in the good state", start=0.0,
                min=0.0),
            Var("loss_bad", "parameter", "Gilbert-Elliott: loss probability in the bad state", start=1.0,
                min=0.0),
            Var("seed", "parameter", "Seed of the random generator (a whole number)", start=0.0, min=0.0),
        ]

    def configure(self) -> None:
        if self.seed != int(self.seed):
            raise ParameterError("seed", f"must be a whole number, got {self.seed:g}")
        try:
            trace = self._trace() if self.delay_model == "trace" else []
            config = ChannelConfig(
                T=self.T, delay_model=self.delay_model, A=self.A, f=self.f, sigma=self.sigma, T_min=self.T_min,
                T_max=self.T_max, trace=trace, jitter=self.jitter, jitter_scale=self.jitter_scale,
                order=self.order, loss=self.loss, p_loss=self.p_loss, p_gb=self.p_gb, p_bg=self.p_bg,
                loss_good=self.loss_good, loss_bad=self.loss_bad, seed=int(self.seed))
            self.channel = ChannelModel(config, self.u.size)
        except ValueError as exc:
            name, _, why = str(exc).partition(": ")
            raise ParameterError(name if why else "trace", why or str(exc)) from None
        if config.order == "in-order" and not config.packets and config.max_rate >= 1.0:
            rate = "unbounded: a random walk" if config.max_rate == float("inf") else f"up to {config.max_rate:.3g}"
            self.log(f"{self.instance_name}: the delay can change faster than time (dT/dt {rate}); in order, the "
                     "receiver holds its value where it would overtake (counted in out_of_order)", Status.warning)

    def _trace(self) -> list[tuple[float, float]]:
        text = self.trace.strip()
        if text.startswith("file:"):
            name = text[len("file:"):].strip()
            names = sorted(p.name for p in TRACES.glob("*.csv"))
            # a bare name among the bundled traces: never a path, so a scenario cannot make the FMU read elsewhere
            if name not in names:
                raise ValueError(f"trace: {name[:40]!r} is not one of the bundled traces ({', '.join(names)})")
            lines = [ln.split("#")[0].strip() for ln in (TRACES / name).read_text().splitlines()]
            text = "; ".join(ln.replace(",", ":", 1) for ln in lines if ln and not ln[0].isalpha())
        try:
            return parse_trace(text)
        except ValueError as exc:
            raise ValueError(f"trace: {exc}") from None

    def start(self) -> None:
        self.channel.reset(self.time, self.u)
        self.y[:] = self.u  # the initial output, also for a host that reads it only after Initialization Mode
        self._diagnostics(self.time)

    def compute_outputs(self) -> None:
        if not self.channel.buffer.times:  # Initialization Mode
            self.y[:] = self.u
            self.T_nominal = self.channel.nominal(self.time)
            self.age = 0.0 if self.channel.config.packets else self.T_nominal

    def advance(self, t: float, h: float) -> None:
        self.channel.step(t, h, self.u, self.y)
        self._diagnostics(t + h)

    def _diagnostics(self, t: float) -> None:
        ch = self.channel
        self.age, self.T_nominal = ch.age(t), ch.T_now
        self.sent, self.lost, self.burst_max = float(ch.sent), float(ch.lost), float(ch.burst_max)
        self.out_of_order = float(ch.out_of_order)
