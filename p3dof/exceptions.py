"""Exception tree of p3dof.

Every error raised on purpose by the library derives from :class:`P3dofError`, so a
caller can catch the whole family at once. Narrow subclasses keep the offending data
as attributes, so a program can react without parsing the message.
"""

from __future__ import annotations

from enum import IntEnum


class P3dofError(Exception):
    """Root of every p3dof error."""


class GeometryError(P3dofError, ValueError):
    """A platform geometry is invalid (bad length, or a linkage that cannot assemble).

    Attributes:
        parameter: Name of the offending parameter (e.g. ``"l2"``).
        value: Its value (SI units).
    """

    def __init__(self, parameter: str, value: object, reason: str) -> None:
        self.parameter = parameter
        self.value = value
        self.reason = reason
        super().__init__(f"invalid geometry parameter {parameter}={value!r}: {reason}")


class UnreachableError(P3dofError):
    """A target pose cannot be reached.

    Attributes:
        leg: Leg index, 1-based as in the paper (1 = front motor).
        reason: ``"rod"`` (the crank/rod pair cannot span the distance to C_n) or
            ``"motor_limit"`` (it can, but only beyond the motor limit of eq. 14).
        value: For ``"rod"``: the required reach ratio ``|K|/D`` (> 1 means out of reach);
            for ``"motor_limit"``: the required motor angle [rad].
        limit: For ``"rod"``: 1.0; for ``"motor_limit"``: the motor limit [rad].
        target: The requested target, if known.
    """

    def __init__(
        self,
        leg: int,
        reason: str,
        value: float,
        limit: float,
        target: object | None = None,
    ) -> None:
        self.leg = leg
        self.reason = reason
        self.value = value
        self.limit = limit
        self.target = target
        if reason == "rod":
            msg = (
                f"leg {leg}: rod cannot reach C_{leg} "
                f"(reach ratio {value:.4f} > {limit:.1f}; crank l1 and rod l2 cannot span it)"
            )
        else:
            msg = f"leg {leg}: motor limit exceeded (needs {_deg(value):+.3f} deg, limit +/-{_deg(limit):.1f} deg)"
        if target is not None:
            msg += f" for target {target}"
        super().__init__(msg)


class AssemblyError(P3dofError):
    """Forward kinematics found no assembly of the mechanism (or did not converge).

    Attributes:
        motor_angles: The motor angles that were asked for [rad].
        residual: Remaining constraint residual [m] when the iteration stopped.
        iterations: Newton iterations performed.
    """

    def __init__(
        self, message: str, motor_angles: object = None, residual: float = float("nan"), iterations: int = 0
    ) -> None:
        self.motor_angles = motor_angles
        self.residual = residual
        self.iterations = iterations
        super().__init__(message)


def _deg(x: float) -> float:
    import math

    return math.degrees(x)


class InvalidInputError(P3dofError, ValueError):
    """An input is malformed (non-finite, wrong shape, out of its domain).

    Attributes:
        field: Name of the offending input field (the Python parameter's name: the command line
            shows it as the flag that set it).
        value: The offending value.
        reason: What is wrong with it.
    """

    def __init__(self, field: str, value: object, reason: str = "must be finite") -> None:
        self.field = field
        self.value = value
        self.reason = reason
        super().__init__(f"{field}: {reason}" if value is None else f"{field}={value!r}: {reason}")


class DescriptionError(P3dofError):
    """A robot description (URDF) is malformed for p3dof's purposes.

    Raised for a malformed ``<constraint>`` element (unknown link, missing side, unsupported
    type), a missing joint or frame. The message lists the valid alternatives where there are any.

    Attributes:
        element: Name of the offending element (constraint, link, joint), if known.
    """

    def __init__(self, message: str, element: str | None = None) -> None:
        self.element = element
        super().__init__(message)


class SolverError(P3dofError):
    """Root of the IK-solver errors (package ``solvers``)."""


class UnknownSolverError(SolverError, ValueError):
    """No solver of that name; ``available`` lists the registered ones."""

    def __init__(self, name: str, available: list[str]) -> None:
        self.name = name
        self.available = list(available)
        super().__init__(f"unknown solver {name!r}; available: {', '.join(self.available)}")


class InvalidOptionError(SolverError, ValueError):
    """An option a solver does not know, or a bad value; ``valid`` lists the known options."""

    def __init__(self, solver: str, option: str, valid: list[str], reason: str | None = None) -> None:
        self.solver = solver
        self.option = option
        self.valid = list(valid)
        why = reason or "unknown option"
        super().__init__(f"solver {solver!r}: {why} {option!r}; valid options: {', '.join(self.valid)}")


class QPError(SolverError):
    """The QP backend failed (status and backend name kept as attributes)."""

    def __init__(self, backend: str, status: str) -> None:
        self.backend = backend
        self.status = status
        super().__init__(f"QP backend {backend} failed: {status}")


class PassiveJointError(SolverError):
    """A solution needs a knee angle or rod-end misalignment outside the configured range.

    Attributes:
        joint: e.g. ``"knee2"`` or ``"rod_end3"``.
        value: The needed angle [rad].
        lower, upper: The allowed range [rad].
    """

    def __init__(self, joint: str, value: float, lower: float, upper: float) -> None:
        self.joint = joint
        self.value = value
        self.lower = lower
        self.upper = upper
        import math

        super().__init__(
            f"{joint} would need {math.degrees(value):.2f} deg, allowed "
            f"[{math.degrees(lower):.1f}, {math.degrees(upper):.1f}] deg"
        )


class DeviceError(P3dofError):
    """The device refused a command, cannot be opened, or the link failed."""


class DeviceRefusedError(DeviceError):
    """The device answered a command with a refusal (NACK): test ``reason``, not the message.

    Attributes:
        url: The device's URL.
        command: The refused command (a :class:`p3dof.driver.protocol.MsgType`).
        reason: Why (a :class:`p3dof.driver.protocol.Refusal`: ``e.reason is Refusal.UNKNOWN_TYPE``).
    """

    def __init__(self, url: str, command: IntEnum, reason: IntEnum) -> None:
        self.url = url
        self.command = command
        self.reason = reason
        super().__init__(f"{url}: device refused {command.name}: {reason.name}")


class ProtocolMismatchError(DeviceError):
    def __init__(self, host: int, device: int, firmware: tuple[int, int, int]) -> None:
        self.host = host
        self.device = device
        super().__init__(
            f"protocol mismatch: this host speaks p3dof protocol v{host}, the device (firmware "
            f"{'.'.join(map(str, firmware))}) speaks v{device}; update the firmware or p3dof"
        )


class DeviceTimeout(DeviceError, TimeoutError):
    """The device did not answer in time (also a ``TimeoutError``)."""


class DeviceLostError(DeviceError):
    """The link stayed down past the grace period: the platform's state is unknown.

    Attributes:
        since: ``time.monotonic()`` when the link went down.
        lost_for: How long it has been down [s].
    """

    def __init__(self, url: str, since: float, lost_for: float) -> None:
        self.since = since
        self.lost_for = lost_for
        super().__init__(f"{url}: device lost for {lost_for:.1f} s; platform state unknown")


class TelemetryError(P3dofError):
    """A telemetry packet or record is malformed (kept: ``reason`` for counting)."""

    def __init__(self, reason: str, detail: str = "") -> None:
        self.reason = reason
        self.detail = detail
        """What happened, for people (the message without the counting ``reason``)."""
        super().__init__(f"{reason}: {detail}" if detail else reason)


class ProtocolError(P3dofError):
    """A frame or payload that cannot be encoded/decoded."""


class OutputError(P3dofError, OSError):
    """An output path cannot be created or written (also an ``OSError``)."""
