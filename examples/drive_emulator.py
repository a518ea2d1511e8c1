"""Stream the bundled driving session into the device emulator through the full pipeline.

Run: python examples/drive_emulator.py   (starts its own emulator on a free TCP port)
"""

from p3dof.driver import DeviceSink
from p3dof.driver.emulator import Emulator
from p3dof.runtime.pipeline import Pipeline
from p3dof.telemetry import open_source


def main(duration: float = 3.0) -> None:
    with Emulator("tcp") as emu:
        print("emulator at", emu.url)
        pipe = Pipeline(open_source("sample"), DeviceSink(emu.url), rate=100)
        report = pipe.run_realtime(duration=duration)
        s = report.summary
        dev = s.device
        print(
            f"{s.samples} ticks, {dev['setpoints_sent']} setpoints sent, {dev['device_accepted']} accepted, "
            f"{dev['device_lost']} lost; limit violations {s.limit_violations}"
        )


if __name__ == "__main__":
    main()
