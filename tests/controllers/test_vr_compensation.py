"""VR motion compensation: --pose-out oxrmc:// (OpenXR-MotionCompensation's FlyPT / SRS tracker
mappings), its signs per axis, the sequence lock, vr-monitor, vr-setup and the [vr] rig table."""

from __future__ import annotations

import csv
import json
import math
import mmap
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import p3dof
from p3dof.cli import main
from p3dof.controllers import create_pose_out
from p3dof.controllers.oxrmc import (
    FIELDS,
    MAPPING_SIZE,
    SIXDOF,
    TRACKERS,
    CentreOfRotation,
    MappingWriter,
    OxrmcPoseOut,
    oxrmc_fields,
    oxrmc_rig_pose,
    read_record,
)
from p3dof.controllers.pose_out import PoseOut
from p3dof.exceptions import OutputError
from p3dof.model.rig import Rig, template
from p3dof.model.values import Pose, rotation_zyx
from p3dof.runtime.pipeline import Pipeline
from p3dof.telemetry import open_source
from p3dof.telemetry.shm import mapping_file

ROOT = Path(__file__).resolve().parents[2]

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

# The documented sign of each field (p3dof/controllers/oxrmc.py, docs/vr.md), for a positive p3dof
# motion: surge = +x (forward), sway = -y (right), heave = +z (up), roll > 0 right side down,
# pitch > 0 nose down, yaw > 0 nose left.
DOCUMENTED = {
    "flypt": {"surge": +1, "right": +1, "heave": +1, "roll": +1, "pitch": -1, "yaw": +1},
    "srs": {"surge": +1, "right": +1, "heave": +1, "roll": -1, "pitch": +1, "yaw": +1},
}
FIELD_OF = {"surge": "surge_mm", "right": "sway_mm", "heave": "heave_mm", "roll": "roll_deg", "pitch": "pitch_deg"}
FIELD_OF["yaw"] = "yaw_deg"


def _pure(axis: str, amount: float, centre: CentreOfRotation) -> Pose:
    """The plate pose of a pure motion of the centre-of-rotation point (a rotation about it)."""
    R = {"roll": rotation_zyx(amount, 0, 0), "pitch": rotation_zyx(0, amount, 0), "yaw": rotation_zyx(0, 0, amount)}
    R0 = R.get(axis, np.eye(3))
    d = {"surge": [amount, 0, 0], "right": [0, -amount, 0], "heave": [0, 0, amount]}.get(axis, [0, 0, 0])
    point = centre.home + np.array(d, float)
    p = point - R0 @ centre.cor  # the plate centre that puts the point there
    roll, pitch, yaw = p3dof.model.values.euler_zyx(R0)
    return Pose(float(p[0]), float(p[1]), float(p[2]), roll, pitch, yaw, float(p[2]))


@pytest.mark.parametrize("tracker", ["flypt", "srs"])
@pytest.mark.parametrize("cor", [(0.0, 0.0, 0.0), (-0.15, 0.05, 0.75)])
def test_each_pure_axis_gives_one_field_with_the_documented_sign(tracker, cor):
    centre = CentreOfRotation(p3dof.Platform(), cor)
    for axis, sign in DOCUMENTED[tracker].items():
        for amount in (0.02, -0.02, 0.2, -0.2):  # 20 mm / 0.02 rad, 200 mm / 0.2 rad
            f = dict(zip(FIELDS, oxrmc_fields(*centre.motion(_pure(axis, amount, centre)), TRACKERS[tracker])))
            name = FIELD_OF[axis]
            unit = 1000.0 if name.endswith("_mm") else math.degrees(1.0)
            assert f[name] == pytest.approx(sign * amount * unit, rel=1e-9), (axis, amount, f)
            others = {k: v for k, v in f.items() if k != name}
            assert all(abs(v) < 1e-9 for v in others.values()), (axis, amount, f)


def test_a_roll_about_the_plate_centre_moves_a_head_above_it_sideways():
    centre = CentreOfRotation(p3dof.Platform(), (0.0, 0.0, 0.7))
    home = p3dof.Platform().forward(p3dof.Platform().inverse(p3dof.Target()).motor_angles).pose
    tilted = Pose(home.x, home.y, home.z, 0.1, 0.0, 0.0, 0.0)  # right side down about the plate centre
    f = dict(zip(FIELDS, oxrmc_fields(*centre.motion(tilted), TRACKERS["flypt"])))
    # the head swings right and down; along the tilted seat's own axes (OXRMC's): 700 sin(0.1) mm
    # to the right and 700 (1 - cos(0.1)) mm up
    assert f["sway_mm"] == pytest.approx(700 * math.sin(0.1), rel=1e-9)
    assert f["heave_mm"] == pytest.approx(700 * (1 - math.cos(0.1)), rel=1e-9) and abs(f["surge_mm"]) < 1e-9
    assert f["roll_deg"] == pytest.approx(math.degrees(0.1))


angles = st.floats(-0.6, 0.6)
mm = st.floats(-0.3, 0.3)


@given(angles, angles, angles, mm, mm, mm, st.sampled_from(["flypt", "srs"]))
def test_what_oxrmc_reads_back_is_the_pose_written(roll, pitch, yaw, x, y, z, tracker):
    """oxrmc_rig_pose ports OXRMC's reader (float cast, DataToPose, DirectXMath's quaternion);
    it is independent of oxrmc_fields, so this checks the signs and the order of rotations."""
    R, d = rotation_zyx(roll, pitch, yaw), np.array([x, y, z])
    R2, d2 = oxrmc_rig_pose(oxrmc_fields(R, d, TRACKERS[tracker]), TRACKERS[tracker])
    np.testing.assert_allclose(R2, R, atol=2e-7)  # float32: ~1e-7 relative
    np.testing.assert_allclose(d2, d, atol=2e-7)


def _read_as_oxrmc(path: Path) -> tuple[float, ...]:
    """``SixDofTracker::ReadSource``: memcpy of sizeof(SixDof) = 48 bytes at offset 0, each double cast to float."""
    raw = path.read_bytes()[: SIXDOF.size]
    return tuple(float(np.float32(v)) for v in SIXDOF.unpack(raw))


def _rig_file(tmp_path: Path, vr: dict[str, float]) -> Path:
    data = template().replace("cor_up_mm = 0.0", f"cor_up_mm = {vr.get('cor_up_mm', 0.0)}")
    data = data.replace("cor_forward_mm = 0.0", f"cor_forward_mm = {vr.get('cor_forward_mm', 0.0)}")
    data = data.replace("# head_up_mm = 750.0", f"head_up_mm = {vr['head_up_mm']}") if "head_up_mm" in vr else data
    p = tmp_path / "rig.toml"
    p.write_text(data)
    return p


def test_run_leaves_the_mapping_of_the_achieved_pose_of_motors_csv(tmp_path, capsys):
    """The issue's "done when": the six doubles, read as OXRMC reads them, are the forward
    kinematics of the last actual motor angles of OUT/motors.csv, at the rig's [vr] point."""
    rig = _rig_file(tmp_path, {"cor_up_mm": 700.0, "cor_forward_mm": -120.0})
    d, out = tmp_path / "map", tmp_path / "out"
    run = ["run", "--source", "sample", "--duration", "1.2", "--rig", str(rig), "--json"]
    rc = main([*run, "--pose-out", f"oxrmc://flypt?dir={d}", "--out", str(out)])
    _, err = capsys.readouterr()
    assert rc == 0, err
    path = d / "Local_motionRigPose"
    assert path.stat().st_size == MAPPING_SIZE
    got = _read_as_oxrmc(path)
    with open(out / "motors.csv") as fh:
        rows = list(csv.DictReader(fh))
    last = rows[-1]
    platform = p3dof.Platform()
    fk = platform.forward([float(last[f"actual{n}_rad"]) for n in (1, 2, 3)])
    centre = CentreOfRotation(platform, (-0.12, 0.0, 0.7))
    want = oxrmc_fields(*centre.motion(fk.pose), TRACKERS["flypt"])
    np.testing.assert_allclose(got, want, atol=2e-5)  # mm / deg; float32 and Newton's tolerance
    R, disp = oxrmc_rig_pose(got, TRACKERS["flypt"])  # and what OXRMC applies is that motion
    R0, d0 = centre.motion(fk.pose)
    np.testing.assert_allclose(R, R0, atol=1e-6)
    np.testing.assert_allclose(disp, d0, atol=1e-6)
    rec = read_record(mmap.mmap(-1, MAPPING_SIZE))  # an empty anonymous map: seq 0, zeros
    assert rec.updates == 0 and rec.fields == (0.0,) * 6
    with open(path, "rb") as fh:
        rec = read_record(fh.read())
    assert rec.consistent and rec.updates >= 2 and rec.t == pytest.approx(float(last["t_s"]))
    assert any(abs(v) > 0.05 for v in got)  # the sample moved the seat

    rc = main(["vr-monitor", str(d), "--once", "--json"])
    line, err = capsys.readouterr()
    assert rc == 0, err
    m = json.loads(line)
    assert m["tracker"] == "flypt" and m["updates"] == rec.updates
    np.testing.assert_allclose([m[k] for k in FIELDS], rec.fields)
    np.testing.assert_allclose([m["seat"][k] for k in ("x_m", "y_m", "z_m")], d0, atol=1e-6)
    rc = main(["vr-monitor", str(d), "--duration", "0.3", "--interval", "0.1"])
    text, _ = capsys.readouterr()
    assert rc == 0 and text.count("sway") >= 2 and "seat: forward" in text and "mm" in text and "deg" in text


def test_srs_in_a_live_pipeline_and_the_view_status(tmp_path):
    from p3dof.view.hub import ViewHub

    out = OxrmcPoseOut(f"oxrmc://srs?dir={tmp_path}", cor=(0.0, 0.0, 0.5))
    rows = []
    hub = ViewHub()
    hub.status_parts["pose_out"] = out.status
    pipe = Pipeline(open_source("sample"), rate=100, observers=[lambda p, r: rows.append(r), out, hub])
    pipe.run_realtime(duration=0.6)
    out.close()
    assert out.errors == 0 and out.sent + out.skipped == len(rows)
    st_ = hub.extra_status()["pose_out"]
    assert st_["tracker"] == "srs" and st_["sent"] == out.sent and set(st_["fields"]) == set(FIELDS)
    got = _read_as_oxrmc(mapping_file(tmp_path, TRACKERS["srs"].mapping))
    platform = p3dof.Platform()
    fk = platform.forward(np.array(rows[-1][7:10]))
    want = oxrmc_fields(*CentreOfRotation(platform, (0, 0, 0.5)).motion(fk.pose), TRACKERS["srs"])
    np.testing.assert_allclose(got, want, atol=2e-5)
    assert st_["fields"]["pitch_deg"] == pytest.approx(want[5], abs=1e-6)
    hub.status_parts["broken"] = lambda: 1 / 0  # a failing part is reported, never raised
    assert "ZeroDivisionError" in hub.extra_status()["broken"]["error"]


# ------------------------------------------------------------------------------ torn writes
class _Interleaving:
    """A buffer whose first payload read lets a writer store a whole new record in between
    (what a reader overlapping a write sees), deterministically."""

    def __init__(self, inner, during):
        self.inner, self.during, self.payload_reads = inner, during, 0

    def __len__(self):
        return len(self.inner)

    def __getitem__(self, sl):
        if sl.start in (0, None) and sl.stop and sl.stop <= 56:
            self.payload_reads += 1
            if self.payload_reads == 1:
                data = bytes(self.inner[sl])[:24]
                self.during()
                return data + bytes(self.inner[sl])[24:]  # half old, half new
        return self.inner[sl]


def test_a_read_overlapping_a_write_is_retried_never_half_old(tmp_path):
    w = MappingWriter(TRACKERS["flypt"], tmp_path)
    w.write((1.0,) * 6, 1.0)
    with open(mapping_file(tmp_path, TRACKERS["flypt"].mapping), "r+b") as fh:
        view = mmap.mmap(fh.fileno(), 0)
        buf = _Interleaving(view, lambda: w.write((2.0,) * 6, 2.0))
        rec = read_record(buf)
        assert rec.fields == (2.0,) * 6 and rec.t == 2.0 and rec.retries == 1 and rec.consistent
        assert rec.updates == w.updates  # the zeros at open, then 1.0, then 2.0
        # a writer that stopped mid-write (counter odd): no whole record, said so
        seq = struct.unpack("<Q", view[56:64])[0]
        view[56:64] = struct.pack("<Q", seq + 1)
        rec = read_record(view, max_retries=50)
        assert not rec.consistent and rec.retries == 51
        view.close()
    w.close()
    w.close()  # twice is harmless
    w2 = MappingWriter(TRACKERS["flypt"], tmp_path)  # a new run continues the counter, even
    assert w2.read().updates > rec.updates and w2.read().consistent and w2.read().fields == (0.0,) * 6
    w2.close()


def test_a_plain_48_byte_struct_reads_as_oxrmc_reads_it():
    rec = read_record(SIXDOF.pack(1, 2, 3, 4, 5, 6))
    assert rec.fields == (1, 2, 3, 4, 5, 6) and rec.updates is None and rec.t is None
    with pytest.raises(p3dof.InvalidInputError):
        read_record(b"\0" * 47)


WRITER = """
import sys, time
from p3dof.controllers.oxrmc import TRACKERS, MappingWriter
w = MappingWriter(TRACKERS["flypt"], sys.argv[1])
print("ready", flush=True)
k, end = 0, time.monotonic() + float(sys.argv[2])
while time.monotonic() < end:
    k += 1
    w.write((float(k),) * 6, float(k))
    if k % 50 == 0:
        time.sleep(0.0005)  # bursts of 50 back-to-back writes, then a gap: a loaded reader still gets through
w.close()
print(k, flush=True)
"""


def test_another_process_writing_as_fast_as_it_can_is_never_read_torn(tmp_path):
    """A real second process hammers the mapping; every record read is whole (all seven values
    equal), the sequence lock's retries are what it cost."""
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(tmp_path), "1.5"],
        stdout=subprocess.PIPE,
        text=True,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    with open(mapping_file(tmp_path, TRACKERS["flypt"].mapping), "rb") as fh:
        view = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
        reads = retries = 0
        seen = set()
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            rec = read_record(view)
            retries += rec.retries
            if not rec.consistent:  # the reader gave up for now (said, not returned as whole): fine
                continue
            assert len({*rec.fields, rec.t}) == 1, rec  # a record said to be whole is whole
            reads += 1
            seen.add(rec.t)
        view.close()
    written = int(proc.stdout.readline())
    proc.wait(timeout=10)
    print(f"{reads} whole reads of {len(seen)} distinct records while {written} were written; {retries} retries")
    assert len(seen) >= 2  # (how many: wall clock, not asserted beyond "it got through")


# ------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize(
    "url",
    [
        "oxrmc://",
        "oxrmc://yaw",
        "oxrmc://FlyPT",
        "oxrmc://flypt/extra",
        "oxrmc://flypt?dir=",
        "oxrmc://flypt?dir=x&cor=1",
        "tcp://1.2.3.4:5",
        "udp://:5",
        "",
    ],
)
def test_bad_pose_out_urls_are_one_line_errors(url):
    with pytest.raises(p3dof.InvalidInputError):
        create_pose_out(url)


def test_named_mapping_off_windows_and_unwritable_dirs(tmp_path):
    if sys.platform != "win32":
        with pytest.raises(p3dof.InvalidInputError, match="only on Windows"):
            create_pose_out("oxrmc://flypt")
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(OutputError):
        create_pose_out(f"oxrmc://flypt?dir={blocker}")
    assert isinstance(create_pose_out("udp://127.0.0.1:9"), PoseOut)  # the udp form is still there


def test_cli_errors_never_trace(tmp_path, capsys):
    rc = main(["run", "--source", "sample", "--duration", "0.2", "--pose-out", "oxrmc://bogus"])
    _, err = capsys.readouterr()
    assert rc == 1 and err.count("\n") == 1 and "oxrmc://flypt or oxrmc://srs" in err
    rc = main(["vr-monitor", str(tmp_path)])  # nothing written there
    _, err = capsys.readouterr()
    assert rc == 1 and "Local_motionRigPose" in err and err.count("\n") == 1
    (tmp_path / "Local_motionRigPose").write_bytes(b"\0" * 10)
    rc = main(["vr-monitor", str(tmp_path)])
    _, err = capsys.readouterr()
    assert rc == 1 and "10 bytes" in err
    rc = main(["vr-monitor", str(tmp_path / "missing")])
    _, err = capsys.readouterr()
    assert rc == 1 and "not a folder" in err


# ------------------------------------------------------------------------------ rig and setup
def test_vr_table_and_the_oxrmc_offsets_vr_setup_prints(tmp_path, capsys):
    rig = _rig_file(tmp_path, {"cor_up_mm": 100.0, "cor_forward_mm": 50.0, "head_up_mm": 750.0})
    text = rig.read_text().replace("# head_forward_mm = -150.0", "head_forward_mm = -150.0")
    rig.write_text(text)
    r = Rig.load(rig)
    assert r.vr.cor == pytest.approx((0.05, 0.0, 0.1)) and r.vr.head == pytest.approx((-0.15, 0.0, 0.75))
    assert any(line.startswith("vr: centre of rotation forward +50") for line in r.describe())
    rc = main(["vr-setup", "--rig", str(rig)])
    out, _ = capsys.readouterr()
    assert rc == 0 and "type = flypt" in out
    # the CoR is 200 mm ahead of and 650 mm below the headset: OXRMC's offsets in cm
    assert "offset_forward = 20.0" in out and "offset_down = 65.0" in out and "offset_right = 0.0" in out
    rc = main(["vr-setup", "--tracker", "srs", "--rig", str(rig)])
    assert rc == 0 and "type = srs" in capsys.readouterr()[0]
    data = tomllib.loads(template())
    data["vr"] = {"cor_up_mm": 1e9, "head_left_mm": "x", "cor_sideways_mm": 1}
    with pytest.raises(p3dof.RigError) as e:
        Rig.from_dict(data)
    assert len(e.value.problems) == 3, e.value.problems
    assert Rig().vr.cor == (0.0, 0.0, 0.0) and Rig().vr.head is None


@given(st.binary(min_size=0, max_size=200))
def test_any_bytes_read_as_a_record_or_a_clear_error(data):
    try:
        rec = read_record(data, max_retries=3)
    except p3dof.InvalidInputError:
        assert len(data) < 48
        return
    assert len(rec.fields) == 6
    try:
        R, _ = oxrmc_rig_pose(rec.fields, TRACKERS["flypt"])
    except p3dof.InvalidInputError:
        with np.errstate(over="ignore", invalid="ignore"):
            assert not np.isfinite(np.asarray(rec.fields).astype(np.float32)).all()
    else:
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-5)


def test_vr_monitor_prints_garbage_on_one_line(tmp_path, capsys):
    (tmp_path / "Local_motionRigPose").write_bytes(SIXDOF.pack(1e300, math.nan, math.inf, 1, 2, 3) + bytes(16))
    rc = main(["vr-monitor", str(tmp_path), "--once"])
    out, err = capsys.readouterr()
    assert rc == 0 and not err and "OXRMC would fail" in out and "+1.000e+300 mm" in out
    rc = main(["vr-monitor", str(tmp_path), "--once", "--json"])
    out, _ = capsys.readouterr()
    m = json.loads(out)
    assert rc == 0 and m["seat"] is None and m["surge_mm"] == "nan"


@pytest.mark.slow  # a browser start: ~30 s on a loaded machine
def test_the_live_view_shows_the_pose_being_written(tmp_path):
    """In a real browser (Debian's chromium + chromium-driver; skipped without them)."""
    import shutil
    import threading

    webdriver = pytest.importorskip("selenium.webdriver")
    chromium, driver = shutil.which("chromium") or shutil.which("chromium-browser"), shutil.which("chromedriver")
    if chromium is None or driver is None:
        pytest.skip("needs Debian's chromium and chromium-driver")
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    from p3dof.runtime.controls import Controls
    from p3dof.view.hub import ViewHub
    from p3dof.view.policy import parse_view_address
    from p3dof.view.scene import CHROMIUM_HEADLESS_FLAGS
    from p3dof.view.server import ViewServer

    out = OxrmcPoseOut(f"oxrmc://flypt?dir={tmp_path}")
    controls, hub = Controls(), ViewHub()
    hub.status_parts["pose_out"] = out.status
    pipe = Pipeline(open_source("sample"), rate=100, controls=controls, observers=[hub, out])
    hub.pipeline = pipe
    server = ViewServer(hub, controls, parse_view_address("127.0.0.1:0"), info={"mode": "live", "source": "sample"})
    url = server.start()
    run = threading.Thread(target=pipe.run_realtime, kwargs={"duration": 20.0}, daemon=True)
    run.start()
    o = Options()
    for a in CHROMIUM_HEADLESS_FLAGS:
        o.add_argument(a)
    o.binary_location = chromium
    o.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    b = webdriver.Chrome(service=Service(driver), options=o)
    try:
        b.get(url)
        end = time.monotonic() + 15
        text = ""
        while time.monotonic() < end and "pose out (VR)" not in text:
            time.sleep(0.2)
            text = b.find_element("id", "status").text
        assert "pose out (VR)" in text and "flypt" in text and "Local_motionRigPose" in text, text
        assert "pitch" in text.split("pose out (VR)")[1] and "written" in text
        assert not [e for e in b.get_log("browser") if e["level"] == "SEVERE"]
    finally:
        b.quit()
        controls.press_estop()
        pipe.stop()
        run.join(timeout=10)
        server.stop()
        out.close()


def test_parasitic_motion_is_what_a_commanded_pose_writer_misses():
    """Motors that follow exactly: the commanded pose misses the parasitic motion and nothing else."""
    from p3dof.controllers.oxrmc import parasitic_motion

    platform = p3dof.Platform()
    t = np.linspace(0, 2, 101)
    target = np.stack([0.02 * np.sin(3 * t), 0.15 * np.sin(2 * t), 0.12 * np.cos(2.5 * t)], axis=1)
    actual = np.array([platform.inverse(p3dof.Target(*tg)).motor_angles for tg in target])
    for cor in ((0.0, 0.0, 0.0), (-0.15, 0.0, 0.75)):
        r = parasitic_motion(actual, target, platform, cor)
        assert r.ticks == 101 and r.x_mm > 0.1 and r.y_mm > 0.1 and r.yaw_deg > 0.01
        assert r.commanded_mm == pytest.approx(r.parasitic_mm, rel=1e-6, abs=1e-6)
        assert r.commanded_deg[0] == pytest.approx(r.yaw_deg, rel=0.05)  # the missed rotation is the yaw
    with pytest.raises(p3dof.InvalidInputError):
        parasitic_motion(actual, target, platform, active=np.zeros(101, bool))
    assert "parasitic motion of the plate centre" in r.lines()[0] and r.as_dict()["ticks"] == 101
