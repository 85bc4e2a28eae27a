"""A run stopped by the machine or the user keeps what it computed and says
so: SIGTERM and SIGHUP as Ctrl-C, one writer per output folder, result files
that cannot be written."""
import errno
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main as cli
from cosim.master import Observer, SimulationError
from cosim.master.result import Interrupted

from conftest import SCENARIOS, run

#: columns of TEST3.toml's record list, with time
COLUMNS = 49


def start_run(fmu_dir, out, tmpdir, *args, **extra_env):
    """``python -m cosim run TEST3.toml`` in a child with a private $TMPDIR
    (and the environment variables ``extra_env``)."""
    tmpdir.mkdir(exist_ok=True)
    env = dict(os.environ, AUV_FMU_DIR=str(fmu_dir), TMPDIR=str(tmpdir), **extra_env)
    return subprocess.Popen([sys.executable, "-m", "cosim", "run", str(SCENARIOS / "TEST3.toml"),
                             "--out", str(out), "--no-plots", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for_rows(proc, csv, timeout=120.0):
    """Until the child's CSV holds rows after the start (it is stepping), or fail."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if csv.exists() and len(csv.read_text().splitlines()) > 10:
            return
        if proc.poll() is not None:
            pytest.fail(f"the run ended before writing rows: {proc.communicate()}")
        time.sleep(0.1)
    pytest.fail("no rows in the CSV after 120 s")


def read_csv(path):
    """The CSV's rows, after checking that each has the header's number of fields."""
    lines = path.read_text().splitlines()
    fields = {len(line.split(",")) for line in lines}
    assert fields == {COLUMNS}, f"{path}: rows with {sorted(fields)} fields"
    return np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP], ids=["SIGTERM", "SIGHUP"])
def test_sigterm_and_sighup_stop_the_run_and_keep_csv_npz_and_no_temp_folders(
        fmu_dir, tmp_path, signum):
    out, tmpdir = tmp_path / "out", tmp_path / "tmp"
    proc = start_run(fmu_dir, out, tmpdir)
    wait_for_rows(proc, out / "result.csv")
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode > 0  # exited with the failure code, not killed by the signal
    m = re.search(rf"error: terminated by {signum.name} at t = ([0-9.e+-]+) s", err)
    assert m, err
    data = np.load(out / "result.npz")["data"]
    csv = read_csv(out / "result.csv")
    assert np.allclose(csv, data, rtol=1e-11, atol=1e-300)
    assert data.shape[0] > 1 and np.all(np.diff(data[:, 0]) > 0)
    # the last row is the last output point before the stop (output interval 1 ms)
    assert -1e-12 <= float(m[1]) - data[-1, 0] < 1e-3 + 1e-9
    assert sorted(p.name for p in tmpdir.iterdir()) == []  # the extracted FMUs are removed


def test_a_second_run_on_a_busy_output_folder_is_refused_and_the_first_completes(
        fmu_dir, tmp_path, monkeypatch, capsys):
    out = tmp_path / "out"
    # the Python loop (the same rows, some 2 s of stepping where the compiled
    # loop takes 0.4 s): still running when the second run, in this process,
    # asks for its folder on a loaded machine
    first = start_run(fmu_dir, out, tmp_path / "tmp", "--stop", "20", AUV_NATIVE_LOOP="0")
    wait_for_rows(first, out / "result.csv")
    monkeypatch.setenv("AUV_FMU_DIR", str(fmu_dir))
    rc = cli(["run", str(SCENARIOS / "TEST3.toml"), "--stop", "0.1", "--no-plots",
              "--out", str(out)])
    assert first.poll() is None, "the first run ended before the second tried its folder"
    err = capsys.readouterr().err
    assert rc == 2
    assert f"error: output folder {out} is in use by another run (pid {first.pid})" in err
    assert first.wait(timeout=120) == 0
    data = np.load(out / "result.npz")["data"]
    assert data.shape[0] == 20001 and np.allclose(np.diff(data[:, 0]), 1e-3)
    assert np.allclose(read_csv(out / "result.csv"), data, rtol=1e-11, atol=1e-300)


def test_a_killed_run_leaves_no_earlier_results_beside_its_rows_and_does_not_block(
        fmu_dir, tmp_path):
    """The earlier run's npz and its plots go when the next run opens the
    folder (a user's older image stays); after SIGKILL the folder holds the
    killed run's rows only, and its lock has died with it."""
    out = tmp_path / "out"
    run(fmu_dir, stop=0.005, out_dir=out)  # 6 rows: fewer than wait_for_rows waits for
    plot, own = out / "attitude.png", out / "photo.png"
    plot.write_bytes(b"plot of the earlier run")
    own.write_bytes(b"the user's")
    earlier = (out / "result.csv").stat().st_mtime
    os.utime(own, (earlier - 3600, earlier - 3600))
    proc = start_run(fmu_dir, out, tmp_path / "tmp")
    wait_for_rows(proc, out / "result.csv")
    proc.kill()
    proc.wait(timeout=60)
    assert not (out / "result.npz").exists() and not plot.exists() and own.exists()
    rows = read_csv(out / "result.csv")
    assert rows[0, 0] == 0.0 and np.all(np.diff(rows[:, 0]) > 0)
    res = run(fmu_dir, stop=0.1, out_dir=out)
    assert np.allclose(read_csv(out / "result.csv"), res.data, rtol=1e-11, atol=1e-300)
    assert np.array_equal(np.load(out / "result.npz")["data"], res.data)


def fill_after(monkeypatch, name, budget):
    """``os.write`` on the file ``name`` takes ``budget`` bytes in all, then
    raises ENOSPC, as a full disk does: the write that crosses the budget
    is cut short, the next one fails."""
    real = os.write
    taken = [0]

    def write(fd, data):
        if not os.readlink(f"/proc/self/fd/{fd}").endswith(name):
            return real(fd, data)
        room = budget - taken[0]
        if room <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        n = real(fd, bytes(data[:room]))
        taken[0] += n
        return n

    monkeypatch.setattr(os, "write", write)


def test_a_full_disk_under_the_csv_stops_the_run_with_whole_rows_and_keeps_all_in_memory(
        fmu_dir, tmp_path, monkeypatch):
    """5001 rows of about 700 bytes; the disk takes 1.5 MB of CSV."""
    fill_after(monkeypatch, "result.csv", 1_500_000)
    with pytest.raises(SimulationError) as err:
        run(fmu_dir, stop=1.0, output_interval=2e-4, out_dir=tmp_path)
    msg = str(err.value)
    m = re.fullmatch(rf"cannot write {re.escape(str(tmp_path / 'result.csv'))} at t = "
                     r"([0-9.]+) s: No space left on device \(it keeps the rows up to "
                     r"t = ([0-9.]+) s\)", msg)
    assert m, msg
    assert err.value.__context__ is None and err.value.__cause__ is None
    res = err.value.result
    t_fail, t_kept = float(m[1]), float(m[2])
    assert res.t[-1] == pytest.approx(t_fail)
    assert len(res.t) == round(t_fail / 2e-4) + 1 and np.allclose(np.diff(res.t), 2e-4)
    csv = read_csv(tmp_path / "result.csv")
    assert (tmp_path / "result.csv").stat().st_size <= 1_500_000
    assert csv[-1, 0] == pytest.approx(t_kept) and len(csv) < len(res.t)
    assert np.allclose(csv, res.data[:len(csv)], rtol=1e-11, atol=1e-300)
    assert np.array_equal(np.load(tmp_path / "result.npz")["data"], res.data)


def test_an_npz_that_cannot_be_written_leaves_the_whole_csv_and_no_partial_npz(
        fmu_dir, tmp_path, monkeypatch):
    real = np.savez

    class FullDisk:
        """The file, taking 10 kB before ENOSPC."""

        def __init__(self, f):
            self.f, self.left = f, 10_000

        def write(self, data):
            if len(data) > self.left:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            self.left -= len(data)
            return self.f.write(data)

        def __getattr__(self, name):
            return getattr(self.f, name)

    monkeypatch.setattr(np, "savez", lambda f, **arrays: real(FullDisk(f), **arrays))
    with pytest.raises(SimulationError) as err:
        run(fmu_dir, stop=0.2, out_dir=tmp_path)
    assert str(err.value) == (f"cannot write {tmp_path / 'result.npz'}: "
                              "No space left on device")
    res = err.value.result
    assert len(res.t) == 201 and "npz" not in res.paths
    assert np.allclose(read_csv(tmp_path / "result.csv"), res.data, rtol=1e-11, atol=1e-300)
    assert sorted(p.name for p in tmp_path.iterdir()) == [".lock", "result.csv"]


def fill_a_full_disk(fmu_dir, disk):
    """Run into the 2 MB file system at ``disk`` and check what is left
    (called in the child of the test below, where that file system is)."""
    with pytest.raises(SimulationError) as err:
        run(fmu_dir, stop=1.0, output_interval=2e-4, out_dir=disk)
    msg = str(err.value)
    assert re.match(rf"cannot write {re.escape(str(disk / 'result.csv'))} at t = [0-9.]+ s: "
                    r"No space left on device \(it keeps the rows up to t = ", msg), msg
    res = err.value.result
    csv = read_csv(disk / "result.csv")
    assert 0 < len(csv) < len(res.t), (len(csv), len(res.t))
    assert np.allclose(csv, res.data[:len(csv)], rtol=1e-11, atol=1e-300), "rows differ"
    if (disk / "result.npz").exists():
        assert np.array_equal(np.load(disk / "result.npz")["data"], res.data), "npz differs"
    else:
        assert f"cannot write {disk / 'result.npz'}: No space left on device" in msg, msg
    print(f"{len(csv)} whole rows of {len(res.t)} kept")


#: a private mount namespace (root), else one in a user namespace of its own
#: (no root needed where the kernel allows unprivileged user namespaces)
NAMESPACES = (["unshare", "--mount"], ["unshare", "--user", "--map-root-user", "--mount"])


def test_a_real_full_tmpfs_stops_the_run_with_whole_rows(fmu_dir, tmp_path):
    """A 2 MB tmpfs as the output folder, mounted in a mount namespace of a
    child process: the run there fills it (the tmpfs goes with the child)."""
    disk = tmp_path / "disk"
    disk.mkdir()
    probe = ["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(disk)]
    for namespace in NAMESPACES:
        if shutil.which("unshare") and subprocess.run([*namespace, *probe],
                                                      capture_output=True).returncode == 0:
            break
    else:
        pytest.skip("cannot mount a tmpfs here, even in a user namespace")
    code = (f"import sys; sys.path[:0] = [{str(Path(__file__).parent)!r}]; "
            "from test_robust_run import fill_a_full_disk; "
            "from pathlib import Path; fill_a_full_disk(Path(sys.argv[1]), Path(sys.argv[2]))")
    script = 'mount -t tmpfs -o size=2m tmpfs "$1" && exec "$2" -c "$3" "$4" "$1"'
    child = subprocess.run([*namespace, "sh", "-c", script, "sh", str(disk), sys.executable,
                            code, str(fmu_dir)], capture_output=True, text=True, timeout=600)
    assert child.returncode == 0, child.stderr
    assert re.fullmatch(r"(\d+) whole rows of (\d+) kept\n", child.stdout), child.stdout
    assert list(disk.iterdir()) == []  # the files were on the tmpfs, gone with it


class SendsSignal(Observer):
    """Sends this process ``signum`` once, after step ``at``."""

    def __init__(self, signum, at):
        self.signum, self.at = signum, at

    def step_complete(self, k, t):
        if k == self.at:
            os.kill(os.getpid(), self.signum)


def test_a_signal_stops_an_in_process_run_and_the_callers_handlers_come_back(fmu_dir):
    from conftest import scenario
    from cosim.master import Execution

    def execution(*observers):
        sc = scenario(fmu_dir, stop=0.2)
        return Execution(sc.components, sc.connections, sc.settings, sc.events,
                         observers=observers)

    caller = []

    def callers(signum, frame):
        caller.append(signum)

    previous = signal.signal(signal.SIGTERM, callers)
    try:
        with pytest.raises(Interrupted, match=r"^terminated by SIGTERM at t = 0.1 s$") as err:
            execution(SendsSignal(signal.SIGTERM, 500)).run()
        assert err.value.signum == signal.SIGTERM and err.value.result.t[-1] == pytest.approx(0.1)
        assert caller == [] and signal.getsignal(signal.SIGTERM) is callers
        os.kill(os.getpid(), signal.SIGTERM)
        assert caller == [signal.SIGTERM]  # the caller's handler is back
    finally:
        signal.signal(signal.SIGTERM, previous)
    previous = signal.signal(signal.SIGHUP, signal.SIG_IGN)  # as under nohup
    try:
        res = execution(SendsSignal(signal.SIGHUP, 500)).run()
        assert len(res.t) == 201 and signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGHUP, previous)


def test_a_run_off_the_main_thread_runs_without_signal_handlers(fmu_dir):
    results = []
    worker = threading.Thread(target=lambda: results.append(run(fmu_dir, stop=0.1)))
    worker.start()
    worker.join(timeout=120)
    assert len(results) == 1 and len(results[0].t) == 101


def test_sigterm_during_long_steps_ends_the_run_after_the_step_with_its_rows(fmu_dir,
                                                                             tmp_path):
    """Each macro step does max_substeps = 100000 rk4 substeps (a fraction of
    a second, the most one step may take): SIGTERM sent while it steps ends
    the run at the end of a step, with every row before it in the CSV and the
    .npz.  A step could once take hours (substeps = 1e9) and deaf to it."""
    out, tmpdir = tmp_path / "out", tmp_path / "tmp"
    proc = start_run(fmu_dir, out, tmpdir, "--stop", "2", "--set", "plant.solver=rk4",
                     "--set", "plant.substeps=100000", "--set",
                     "experiment.output_interval=2e-4")
    wait_for_rows(proc, out / "result.csv")
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode > 0, err
    m = re.search(r"error: terminated by SIGTERM at t = ([0-9.e+-]+) s", err)
    assert m, err
    data = np.load(out / "result.npz")["data"]
    assert 10 < data.shape[0] < 10000 and data[-1, 0] == pytest.approx(float(m[1]), abs=1e-12)
    assert np.allclose(read_csv(out / "result.csv"), data, rtol=1e-11, atol=1e-300)
