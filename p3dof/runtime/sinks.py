"""Where motor commands go: the :class:`Sink` interface and its registry.

A sink is opened with the run's :class:`~p3dof.model.limits.MotorLimits` (so a hardware sink applies the
same limits as the pipeline in its own, independent safety layer), receives one command per control
tick and returns the actual motor angles if it knows them.

========================  ==========================================================
``simulated``             the stepper model (:mod:`p3dof.runtime.motor`) standing in for the rig
``csv``                   commands written to a CSV file
``device``                a p3dof motor controller over serial (:class:`p3dof.driver.DeviceSink`)
``serial-string``         FlyPT/SimTools-style output strings over serial (:mod:`p3dof.controllers.strings`)
``udp-string``            the same over UDP
``smc3``                  SMC3 boards (:mod:`p3dof.controllers.smc3`)
========================  ==========================================================

:func:`p3dof.runtime.session.open_sink` picks one by the URL's scheme (:func:`sink_for_url`).
"""

from __future__ import annotations

import abc
import csv
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any, Protocol

import numpy as np

from p3dof.latency import LatencyLog
from p3dof.model.limits import MotorLimits
from p3dof.model.rig import Rig
from p3dof.registry import Entry, Registry
from p3dof.runtime.motor import StepperBank, StepperSettings

__all__ = [
    "POSE_OUTS",
    "SINKS",
    "CsvSink",
    "PoseOutput",
    "SimulatedMotors",
    "Sink",
    "create_sink",
    "sink_for_url",
    "url_scheme",
]


class Sink(abc.ABC):
    """Base of every sink. ``write`` returns the actual angles [rad] if the sink knows them."""

    name = "sink"

    def __init__(self) -> None:
        self.limits: MotorLimits | None = None
        self.estopped = False
        self.arrival: float | None = None
        """Set by the pipeline before each :meth:`write`: when the datagram behind this command
        arrived [s, :func:`time.time`], or None (no new datagram this tick, or a replay)."""
        self.frame_latency: LatencyLog | None = None
        """A sink that writes frames on a thread of its own (the device link) measures from
        :attr:`arrival` to the frame written, here; None: the pipeline measures to :meth:`write`."""

    def open(self, limits: MotorLimits) -> None:
        """Start; ``limits`` are the run's motor limits (kept in ``self.limits``)."""
        self.limits = limits

    def close(self) -> None:  # noqa: B027 - optional hook
        """Stop (a hardware sink parks first)."""

    @abc.abstractmethod
    def write(self, t: float, commanded: np.ndarray, dt: float) -> np.ndarray | None:
        """Send the command for session time ``t`` [s] (``dt`` [s] since the previous one)."""

    def stats(self) -> dict[str, Any]:
        """Counters for the run summary (empty by default)."""
        return {}

    def estop(self) -> None:
        """E-stop pressed: stop at once. May be called from another thread than :meth:`write`: a
        sink ignores (does not send) what :meth:`write` gets from then on, until :meth:`reset_estop`
        (a write racing the press is not an error). Subclasses stop their hardware and call this."""
        self.estopped = True

    def reset_estop(self) -> None:
        """E-stop cleared: accept commands again."""
        self.estopped = False


class SimulatedMotors(Sink):
    """The stepper model (:mod:`p3dof.runtime.motor`) standing in for the hardware."""

    name = "simulated"

    def __init__(self, settings: StepperSettings | None = None) -> None:
        super().__init__()
        self.settings = settings or StepperSettings()
        self.bank = StepperBank(self.settings)

    @classmethod
    def for_rig(cls, rig: Rig) -> SimulatedMotors:
        """The model of a rig read from a file: its slowest motor's speed and acceleration, its
        steps and gear (:meth:`StepperSettings.slowest`). The built-in rig (no file) keeps the
        paper-like model, slower than the command limits (the paper's steppers could not follow
        fast motion)."""
        return cls() if rig.path is None else cls(StepperSettings.slowest(rig.actuators))

    def write(self, t: float, commanded: np.ndarray, dt: float) -> np.ndarray:
        if self.estopped:
            return self.bank.angles  # held
        return self.bank.update(commanded, dt)

    def estop(self) -> None:
        """The model stops dead (as a driver cutting the motors would)."""
        super().estop()
        self.bank.velocity = np.zeros_like(self.bank.velocity)


class CsvSink(Sink):
    """Writes ``t_s, motor1_rad, motor2_rad, motor3_rad`` rows to a file (full float64 precision)."""

    name = "csv"

    def __init__(self, path: str | Path) -> None:
        super().__init__()
        self.path = Path(path)
        self._f: IO[str] | None = None
        self._w: Any = None

    def open(self, limits: MotorLimits) -> None:
        super().open(limits)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "w", newline="")  # noqa: SIM115 - closed in close()
        self._w = csv.writer(self._f)
        self._w.writerow(["t_s", "motor1_rad", "motor2_rad", "motor3_rad"])

    def close(self) -> None:
        if self._f:
            self._f.close()
            self._f = None

    def write(self, t: float, commanded: np.ndarray, dt: float) -> None:
        self._w.writerow([repr(float(t)), *(repr(float(x)) for x in commanded)])
        return None


SINKS: Registry[type[Sink]] = Registry("sink")
"""Every sink, by name. An entry's ``schemes`` are the URL schemes that choose it
(:func:`sink_for_url`); the one entry with ``fallback=True`` takes a URL without a scheme (a serial
port: ``COM3``, ``/dev/ttyACM0``) and any scheme no entry declares (pyserial's own: ``socket://``,
``loop://``, ``rfc2217://`` ...); ``options`` are the keyword arguments it takes beyond ``url`` and
``rig`` (:func:`p3dof.runtime.session.open_sink`). The driver and the controllers are named by
``"module:Class"`` strings: this layer never imports them."""
SINKS.add("simulated", "p3dof.runtime.sinks:SimulatedMotors", help="stepper model (no hardware)")
SINKS.add("csv", "p3dof.runtime.sinks:CsvSink", help="commands to a CSV file")
SINKS.add(
    "device",
    "p3dof.driver.sink:DeviceSink",
    ("serial",),
    "p3dof controller over serial/pyserial URL",
    schemes=("socket", "loop", "rfc2217", "spy", "hwgrep", "alt", "cp2110"),
    fallback=True,
    options=("grace",),
)
SINKS.add(
    "serial-string",
    "p3dof.controllers.strings:SerialStringSink",
    ("serial",),
    "serial-string:///dev/ttyUSB0?format=<A{m1:0-1023}>...: FlyPT/SimTools-style strings over serial",
    schemes=("serial-string",),
)
SINKS.add(
    "smc3",
    "p3dof.controllers.smc3:Smc3Sink",
    ("serial",),
    "smc3://PORT: SMC3 boards ([A..][B..][C..] frames)",
    schemes=("smc3",),
)
SINKS.add(
    "udp-string",
    "p3dof.controllers.strings:UdpStringSink",
    help="udp-string://HOST:PORT?format=...: FlyPT/SimTools-style strings over UDP",
    schemes=("udp-string",),
)


class PoseOutput(Protocol):
    """A pose output (:data:`POSE_OUTS`): called after every tick like any
    :data:`p3dof.runtime.pipeline.Observer` (with the pipeline and the tick's row), with a status for
    the live view and a closing line for people."""

    def __call__(self, pipe: Any, row: tuple[float, ...]) -> None: ...

    def status(self) -> dict[str, Any]: ...

    def describe(self) -> str: ...

    def close(self) -> None: ...


POSE_OUTS: Registry[Callable[..., PoseOutput]] = Registry("pose output")
"""Where the achieved plate pose goes every tick (``--pose-out``): one factory
``(url, platform, cor) -> observer`` that picks by the URL's scheme (``oxrmc://``, ``udp://``)."""
POSE_OUTS.add(
    "pose-out",
    "p3dof.controllers:create_pose_out",
    help="oxrmc://flypt|srs[?dir=DIR] (OpenXR-MotionCompensation) or udp://HOST:PORT (p3dof's datagram)",
)


def url_scheme(url: str) -> str:
    """The scheme of a sink URL (``""`` for a plain port such as ``COM3`` or ``/dev/ttyACM0``)."""
    return url.split("://", 1)[0] if "://" in url else ""


def sink_for_url(url: str) -> Entry:
    """The :data:`SINKS` entry a sink URL chooses: the one declaring its scheme, else the fallback
    (the device driver, which hands the URL to pyserial)."""
    scheme = url_scheme(url)
    fallback = None
    for e in SINKS:
        if scheme and scheme in e.meta.get("schemes", ()):
            return e
        if e.meta.get("fallback"):
            fallback = e
    assert fallback is not None, "SINKS has no fallback entry"
    return fallback


def create_sink(name: str, *args: Any, **kwargs: Any) -> Sink:
    """Instantiate a sink by registry name (``SINKS.available()`` lists them)."""
    return SINKS.get(name)(*args, **kwargs)
