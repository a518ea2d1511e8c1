"""The batch ``p3dof assess`` / ``p3dof size`` over several recordings (issue 27, part 4): serial,
two worker processes and a Dask cluster give the same rows; a bad recording is a counted row; the
exit codes stay as documented."""

from __future__ import annotations

import json

import pytest

from p3dof.cli import main

NO_TELEMETRY, IO, ERROR = 5, 74, 1


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    """Three short recordings (2 s each) cut from the bundled session at different times."""
    from p3dof.telemetry.replay import SAMPLE_PATH, read_recording, write_recording

    d = tmp_path_factory.mktemp("rec")
    samples = read_recording(SAMPLE_PATH)[0]
    files = []
    for i, start in enumerate((0.0, 12.0, 24.0)):
        path = d / f"lap{i}.csv.gz"
        assert write_recording(path, [s for s in samples if start <= s.t < start + 2.0]) > 100
        files.append(str(path))
    return files


def _batch(capsys, argv):
    rc = main(argv)
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return rc, out, err


def _written(folder, kind):
    data = json.loads((folder / f"{kind}-batch.json").read_text())
    assert (folder / f"{kind}-batch.csv").read_text().count("\n") == len(data["recordings"]) + 1
    assert (folder / f"{kind}-summary.csv").is_file()
    return data


def test_assess_batch_serial_workers_and_dask_agree(recordings, tmp_path, capsys):
    LocalCluster = pytest.importorskip("distributed").LocalCluster
    argv = ["assess", *recordings]
    rc, out, err = _batch(capsys, [*argv, "--workers", "1", "--out", str(tmp_path / "serial")])
    assert rc == 0, err
    assert "3 recordings: 3 ran" in out and "worst cueing:" in out and "assess: 3/3 recordings" in err
    serial = _written(tmp_path / "serial", "assess")
    rc, _, err = _batch(capsys, [*argv, "--workers", "2", "--out", str(tmp_path / "procs")])
    assert rc == 0, err
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp", dashboard_address=None) as c:
        rc, _, err = _batch(capsys, [*argv, "--scheduler", c.scheduler_address, "--out", str(tmp_path / "dask")])
    assert rc == 0, err
    for name in ("procs", "dask"):
        assert _written(tmp_path / name, "assess") == serial, name  # same order, same numbers
    rows = serial["recordings"]
    assert [r["recording"] for r in rows] == recordings and all(r["status"] == "ok" for r in rows)
    assert len({r["score"] for r in rows}) == 3  # three different pieces of the session
    s = serial["summary"]
    assert s["recordings"] == s["ok"] == 3 and s["failed"] == 0 and s["samples"] == sum(r["samples"] for r in rows)
    assert s["worst"]["score"] == min(r["score"] for r in rows)
    assert s["worst"]["recording"] == min(rows, key=lambda r: r["score"])["recording"]
    # a row holds the numbers of that recording assessed alone
    rc, out, _ = _batch(capsys, ["assess", recordings[1], "--json"])
    alone = json.loads(out)
    assert rc == 0 and alone["perception"]["score"] == rows[1]["score"]
    assert alone["telemetry"]["accepted"] == rows[1]["samples"]
    assert alone["torque"]["verdict"] == rows[1]["torque_verdict"]


def test_size_batch_on_workers_equals_serial_and_the_single_runs(recordings, tmp_path, capsys):
    argv = ["size", *recordings, "--no-fix-search"]
    rc, out, err = _batch(capsys, [*argv, "--workers", "1", "--json"])
    assert rc == 0, err
    serial = json.loads(out)
    rc, out, err = _batch(capsys, [*argv, "--workers", "2", "--json"])
    assert rc == 0, err
    procs = json.loads(out)
    assert procs == serial
    rows = serial["recordings"]
    w = min(rows, key=lambda r: r["margin"])
    assert serial["summary"]["worst"]["recording"] == w["recording"]
    assert sum(serial["summary"]["verdicts"].values()) == 3
    rc, out, _ = _batch(capsys, ["size", recordings[2], "--no-fix-search", "--json"])
    alone = json.loads(out)
    assert rc == 0 and alone["verdict"] == rows[2]["verdict"]
    assert min(m["margin"] for m in alone["motors"]) == rows[2]["margin"]
    assert max(m["peak_Nm"] for m in alone["motors"]) == rows[2]["peak_Nm"]


def test_one_recording_keeps_the_single_output(recordings, capsys):
    """A glob that matches one file is one recording: today's report, not a batch table."""
    rc, by_path, _ = _batch(capsys, ["size", recordings[0], "--no-fix-search"])
    assert rc == 0 and "p3dof size: " + recordings[0] in by_path and "recordings" not in by_path
    rc, by_glob, _ = _batch(capsys, ["size", recordings[0].replace("lap0", "lap0*"), "--no-fix-search"])
    assert rc == 0 and by_glob == by_path


def test_a_bad_recording_is_a_counted_row(recordings, tmp_path, capsys):
    garbage = tmp_path / "garbage.csv"
    garbage.write_text("this is not a recording\n1,2,3\n")
    empty = tmp_path / "empty.csv"
    empty.write_text(_header() + "\n")
    nan = tmp_path / "nan.csv"  # rows that parse, every sample rejected (non-finite)
    nan.write_text(_header() + "\n" + "".join(f"{i * 0.01:g}" + ",nan" * 10 + ",0\n" for i in range(30)))
    missing = str(tmp_path / "missing.csv.gz")
    files = [recordings[0], str(garbage), str(empty), missing, str(nan)]
    argv = ["assess", *files, "--workers", "2", "--out", str(tmp_path / "o")]
    rc, out, err = _batch(capsys, argv)
    assert rc == 0, err
    assert "5 recordings: 1 ran" in out and "4 failed" in out and "FAILED" in out
    assert "4 of 5 recordings could not be run" in err
    rows = _written(tmp_path / "o", "assess")["recordings"]
    assert [r["status"] for r in rows] == ["ok", "failed", "failed", "failed", "failed"]
    assert "column" in rows[1]["error"] and "no usable telemetry sample" in rows[2]["error"]
    assert "no such recording" in rows[3]["error"] and rows[3]["score"] is None
    assert rows[4]["error"] == "no usable telemetry sample (nonfinite 30 rejected)"
    # no recording of the batch can be run: exit 5, as for one recording without a usable sample
    rc, out, err = _batch(capsys, ["size", str(garbage), str(empty), "--workers", "1"])
    assert rc == NO_TELEMETRY and "none of the 2 recordings could be run" in err


def _header() -> str:
    from p3dof.telemetry.sample import CSV_COLUMNS

    return ",".join(CSV_COLUMNS)


def test_unwritable_out_and_single_only_flags_fail_before_the_work(recordings, tmp_path, capsys):
    rc, _, err = _batch(capsys, ["assess", *recordings, "--out", "/proc/p3dof-nowhere"])
    assert rc == IO and "cannot create output folder" in err and "recordings on" not in err
    blocker = tmp_path / "file"
    blocker.write_text("x")
    rc, _, err = _batch(capsys, ["size", *recordings, "--out", str(blocker)])
    assert rc == IO and "choose another output folder" in err and err.count("\n") == 1
    rc, _, err = _batch(capsys, ["size", *recordings, "--write-fix", str(tmp_path / "fix.toml")])
    assert rc == ERROR and "--write-fix" in err and "one recording" in err
    rc, _, err = _batch(capsys, ["assess", *recordings, "--device", "loop://"])
    assert rc == ERROR and "--device" in err and "one recording" in err
    rc, _, err = _batch(capsys, ["assess", *recordings, "--scheduler", "http://nowhere"])
    assert rc == ERROR and "tcp://HOST:PORT" in err and err.count("\n") == 1


@pytest.mark.parametrize("peer", ["web server", "silent listener"])
def test_a_scheduler_address_that_is_not_dask_is_one_error(peer, monkeypatch):
    """Whatever listens at --scheduler (a web server whose reply Dask reads as a 3 EiB frame, a
    listener that never answers) ends in one ClusterError, in bounded time, no traceback."""
    import socket
    import threading

    from p3dof import parallel
    from p3dof.parallel import ClusterError

    monkeypatch.setattr(parallel, "CONNECT_TIMEOUT", 1.0)
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)
    port = srv.getsockname()[1]
    conns = []

    def serve():
        while True:
            try:
                c, _ = srv.accept()
            except OSError:
                return
            conns.append(c)
            if peer == "web server":
                c.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n" * 10)

    threading.Thread(target=serve, daemon=True).start()
    try:
        with pytest.raises(ClusterError, match="Dask scheduler"):
            parallel.run_map(abs, [1, 2], scheduler=f"tcp://127.0.0.1:{port}")
    finally:
        srv.close()
        for c in conns:
            c.close()
