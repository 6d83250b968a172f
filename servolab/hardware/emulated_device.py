"""The emulated turntable as a device: its firmware over its plant, behind fault injection.

What the two transports serve: :class:`~servolab.hardware.emulator.Emulator` (real time,
over TCP or a pty) and :class:`~servolab.hardware.virtual_port.VirtualPort` (device time,
in this process). Neither has a clock of its own here: each tick is given its time.
"""

from __future__ import annotations

from servolab.data.scenario import Scenario
from servolab.hardware.emulated_firmware import Firmware
from servolab.hardware.emulated_plant import EmulatedPlant
from servolab.hardware.fault_injection import FaultInjector, Faults


class EmulatedDevice:
    """A :class:`~servolab.hardware.emulated_firmware.Firmware` driving an
    :class:`~servolab.hardware.emulated_plant.EmulatedPlant`, its telemetry through a
    :class:`~servolab.hardware.fault_injection.FaultInjector`.

    Parameters
    ----------
    scenario : Scenario
        The plant.
    period : float
        Sampling period [s].
    watchdog_ms : int, optional
        Default watchdog time [ms] (:class:`~servolab.hardware.emulated_firmware.Firmware`).
    substeps : int
        RK4 sub-steps of the plant per sample.
    faults : Faults, optional
        Fault injection (tests).
    record : bool
        Keep every TELEMETRY sent (the injector's ``sent``).
    seq_start : int
        ``seq`` of the first sample of each power-on.

    Notes
    -----
    Every HELLO (and every session start) homes the plant and holds it at the scenario's
    initial state until the device is first armed (a brake, as it were): with the load
    torque it would otherwise creep by an amount that depends on how long the host took
    to arm, and every run would start differently.
    """

    def __init__(
        self,
        scenario: Scenario,
        period: float,
        watchdog_ms: int | None = None,
        *,
        substeps: int = 10,
        faults: Faults | None = None,
        record: bool = False,
        seq_start: int = 0,
    ):
        self.scenario = scenario
        self.period = float(period)
        self.firmware = Firmware(
            self.period, 1, scenario.u_limit, watchdog_ms, seq_start=seq_start
        )  # checks the arguments before the plant compiles
        self.plant = EmulatedPlant(scenario, substeps)
        self.firmware.counts_per_rev = self.plant.counts_per_rev
        self.firmware.on_hello = self.home
        self.injector = FaultInjector(faults, record)
        self._hold = True

    @property
    def faults(self) -> Faults:
        """The faults injected (change them on the fly)."""
        return self.injector.faults

    def start_session(self) -> None:
        """A host connected: the firmware powers on, the plant is homed and held."""
        self.firmware.power_on()
        self.home()

    def home(self) -> None:
        """Back to the scenario's initial state, held there until armed."""
        self.plant.reset()
        self._hold = True

    def step_plant(self) -> None:
        """One period of the plant with the device's output held (still while held)."""
        if self.firmware.armed:
            self._hold = False
        if not self._hold:
            self.plant.step(self.firmware.output, self.period)

    def tick(self, now: float, watchdog_now: float | None = None) -> bytes:
        """The sample at device time ``now`` (the watchdog judged at ``watchdog_now``,
        :meth:`Firmware.tick <servolab.hardware.emulated_firmware.Firmware.tick>`), then one period
        of the plant; returns the TELEMETRY frame as the firmware meant it."""
        frame = self.firmware.tick(now, self.plant.count(), watchdog_now)
        self.step_plant()
        return frame

    def outgoing(self, frame: bytes) -> bytes:
        """The bytes that go on the wire for ``frame``, after fault injection."""
        return self.injector.outgoing(frame)
