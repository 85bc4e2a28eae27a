"""Claims of campaigns off the happy path: a signal stops them within seconds
and keeps what finished, a dead worker is one failed run, bad flags and
damaged campaign files give an ``error:`` line before any run."""
import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from cosim.studies.batch import run_task
from cosim.studies.campaign import (STOP_GRACE, Campaign, CampaignError, CampaignInterrupted,
                                    main, parse_seeds, perturbed_run)

T_END = 0.2


# -- run functions sent to the workers (module level: they are pickled by name)


def run_or_die(spec):
    """Seed 1's worker kills itself, as a segfault inside an FMU would."""
    if spec.seed == 1:
        os.kill(os.getpid(), signal.SIGKILL)
    return run_task(spec)


def run_forever(spec):
    """A run far longer than the grace a stop gives it; says which worker runs it."""
    Path(os.environ["CAMPAIGN_TEST_PIDS"], str(os.getpid())).touch()
    time.sleep(600)
    return run_task(spec)


# -- processes, from /proc


def _stat(pid):
    text = Path(f"/proc/{pid}/stat").read_text()
    return text.rsplit(")", 1)[1].split()  # after the command name, which may hold spaces


def _children(pid):
    out = set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if int(_stat(d.name)[1]) == pid:
                    out.add(int(d.name))
            except (OSError, IndexError):
                continue
    return out


def _descendants(pid):
    out = _children(pid)
    for child in list(out):
        out |= _descendants(child)
    return out


def _alive(pid):
    try:
        return _stat(pid)[0] != "Z"
    except OSError:
        return False


def _left(pids, wait=3.0):
    """Those of ``pids`` still alive ``wait`` s from now at the latest (a helper
    such as multiprocessing's resource tracker ends when it sees its parent gone)."""
    deadline = time.monotonic() + wait
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    return {p for p in pids if _alive(p)}


#: the figures of a run that do not depend on when or where it ran
DETERMINED = ("final_attitude_error", "pos_peak_transient", "tv_tau_total", "control_effort",
              "perturbation")


def assert_as_alone(row, t_end):
    """``row`` holds what its seed computes in a run of its own."""
    alone = run_task(perturbed_run(row["seed"], t_end=t_end))
    assert {k: row[k] for k in DETERMINED} == {k: alone[k] for k in DETERMINED}, row["seed"]
    assert row["final_attitude_error"] > 0  # a perturbed vehicle is off its reference


needs_proc = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")


# -- a dead worker


def test_worker_killed_mid_run_is_one_failed_run_and_the_campaign_goes_on(tmp_path):
    seen = []
    rows = Campaign(tmp_path, [perturbed_run(s, t_end=T_END) for s in range(4)]).run(
        workers=2, run=run_or_die, progress=lambda r: seen.append(r["seed"]))
    assert {r["seed"]: r["status"] for r in rows} == {0: "ok", 1: "failed", 2: "ok", 3: "ok"}
    assert rows[1]["error"].startswith("worker process died (signal 9, SIGKILL) while this "
                                       "run was in progress")
    assert sorted(seen) == [0, 1, 2, 3]  # each recorded once: no finished run went again
    on_disk = json.loads((tmp_path / "runs" / "seed-000001.json").read_text())
    assert on_disk["status"] == "failed" and "signal 9" in on_disk["error"]
    for r in rows:
        if r["status"] == "ok":
            assert_as_alone(r, T_END)


# -- stopped by a signal


@needs_proc
def test_sigterm_stops_runs_in_progress_after_the_grace_and_leaves_no_worker(
        tmp_path, monkeypatch):
    pids = tmp_path / "pids"
    pids.mkdir()
    monkeypatch.setenv("CAMPAIGN_TEST_PIDS", str(pids))
    camp = Campaign(tmp_path / "c", [perturbed_run(s, t_end=T_END) for s in range(3)])
    deadline = time.monotonic() + 120
    returned = threading.Event()
    sent = []

    def stop_when_running():
        while len(list(pids.iterdir())) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        if not returned.is_set():  # else the signal would end the test session
            sent.append(time.monotonic())
            os.kill(os.getpid(), signal.SIGTERM)

    handler = signal.getsignal(signal.SIGTERM)
    threading.Thread(target=stop_when_running, daemon=True).start()
    try:
        with pytest.raises(CampaignInterrupted, match="stopped by SIGTERM") as stop:
            camp.run(workers=2, run=run_forever)
    finally:
        returned.set()
    took = time.monotonic() - sent[0]
    workers = {int(p.name) for p in pids.iterdir()}
    assert stop.value.signum == signal.SIGTERM
    assert len(workers) == 2 and _left(workers, wait=0) == set()
    assert camp.rows() == [] and list((tmp_path / "c" / "runs").iterdir()) == []
    assert STOP_GRACE <= took < STOP_GRACE + 3.0  # the grace, then 1 s for SIGTERM to work
    assert signal.getsignal(signal.SIGTERM) is handler  # the caller's handler is back


#: how the signal is sent (Ctrl-C reaches the whole process group; a SIGTERM
#: from kill, timeout or a batch scheduler the campaign's own process) and where
#: the runs execute
STOPS = {"ctrl-c": (signal.SIGINT, True, []), "sigterm": (signal.SIGTERM, False, []),
         "dask-sigterm": (signal.SIGTERM, False, ["--dask", "local"])}


@needs_proc
@pytest.mark.parametrize("case", STOPS)
def test_signal_stops_the_command_within_seconds_keeping_the_finished_runs(tmp_path, case):
    signum, to_group, where = STOPS[case]
    if where:
        pytest.importorskip("dask.distributed")
    out = tmp_path / "c"
    seeds = 6
    # 0.5 s of computing per run: when the first has finished, the next two are in
    # progress (they finish within the grace) and the last two not started
    command = ["campaign", "run", "--seeds", f"0:{seeds}", "--t-end", "5", "--workers", "2",
               "--out", str(out)]
    child = subprocess.Popen([sys.executable, "-m", "cosim", *command, *where],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not list((out / "runs").glob("*.json")):
            assert child.poll() is None, child.communicate()
            assert time.monotonic() < deadline, "no run finished in 120 s"
            time.sleep(0.02)
        workers = _descendants(child.pid)
        t0 = time.monotonic()
        if to_group:
            os.killpg(child.pid, signum)
        else:
            child.send_signal(signum)
        stdout, stderr = child.communicate(timeout=60)
        took = time.monotonic() - t0
        left = _left(workers)
    finally:  # whatever the outcome, nothing of the test keeps running
        with contextlib.suppress(ProcessLookupError):
            os.killpg(child.pid, signal.SIGKILL)
    name = signal.Signals(signum).name
    assert child.returncode == 128 + signum, stderr
    assert took < STOP_GRACE + 6.0, stderr
    assert f"error: campaign stopped by {name}" in stderr
    if not where:  # (Dask's own workers log as they are shut down)
        assert "Traceback" not in stderr
    rows = [json.loads(p.read_text()) for p in sorted((out / "runs").glob("*.json"))]
    assert 1 <= len(rows) < seeds  # the runs not started were not computed
    for r in rows:
        assert r["status"] == "ok"
        assert_as_alone(r, 5.0)
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["runs"], summary["ok"], summary["asked"]) == (len(rows), len(rows), seeds)
    assert summary["stopped_by"] == name
    assert len(workers) >= 2 and left == set()
    assert not list((out / "runs").glob("*.tmp"))
    if case == "sigterm":  # the same command resumes with the runs that have no file
        assert main(command[1:]) == 0
        assert len(list((out / "runs").glob("*.json"))) == seeds


@needs_proc
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the kernel's parent-death signal")
def test_workers_die_with_a_campaign_killed_by_sigkill(tmp_path):
    out = tmp_path / "c"
    child = subprocess.Popen(
        [sys.executable, "-m", "cosim", "campaign", "run", "--seeds", "0:6", "--t-end", "5",
         "--workers", "2", "--out", str(out)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while len(_children(child.pid)) < 2:
            assert child.poll() is None and time.monotonic() < deadline
            time.sleep(0.02)
        workers = _children(child.pid)
        child.kill()
        child.wait(10)
        left = _left(workers)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(child.pid, signal.SIGKILL)
    assert len(workers) >= 2 and left == set()  # no orphan computing on


# -- bad flags and settings: exit 2 before any run


def _main(argv, out):
    return main(["run", "--seeds", "0:2", "--t-end", str(T_END), "--out", str(out), *argv])


@pytest.mark.parametrize("workers", ["-3", "0"])
def test_workers_below_one_is_refused(tmp_path, capsys, workers):
    assert _main(["--workers", workers], tmp_path / "c") == 2
    assert f"error: --workers {workers}: give a number of processes >= 1" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()


@pytest.mark.parametrize("flags, says", [
    (["--Ts", "-1"], "Ts: must be a finite number > 0, got -1.0"),
    (["--set", "foo.x=1"], "foo.x: no parameter group 'foo'"),
    (["--set", "controller.a=-5"], "a: gain must be > 0, got -5.0"),
    (["--test", "TEST9"], "TEST 'TEST9' is unknown"),
    (["--set", "nonsense"], "--set 'nonsense': expected name=value"),
])
def test_settings_that_cannot_run_are_refused_once_before_any_run(tmp_path, capsys, flags, says):
    t0 = time.monotonic()
    assert _main(["--workers", "1", *flags], tmp_path / "c") == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and says in err
    assert not (tmp_path / "c").exists()  # no folder, no pool
    assert time.monotonic() - t0 < 10


@pytest.mark.parametrize("text, says", [
    ("-5:0", "seeds are integers >= 0"),  # numpy's generators refuse them, in every run
    ("0:10000000", "10000000 runs, more than 1000000 in one campaign"),
])
def test_seeds_that_make_no_campaign_are_refused(text, says):
    with pytest.raises(CampaignError, match=says):
        parse_seeds(text)


def test_unreachable_dask_scheduler_is_an_error_within_seconds(tmp_path, capsys):
    pytest.importorskip("dask.distributed")
    t0 = time.monotonic()
    assert _main(["--dask", "tcp://127.0.0.1:1"], tmp_path / "c") == 2
    took = time.monotonic() - t0
    err = capsys.readouterr().err
    assert "error: --dask tcp://127.0.0.1:1: no Dask scheduler answered within 5s" in err
    assert took < 20  # 5 s of connecting, the rest importing dask on a busy machine


# -- damaged campaign files


def test_cut_short_run_file_is_named_ignored_and_run_again(tmp_path, capsys):
    out = tmp_path / "c"
    Campaign(out, [perturbed_run(s, t_end=T_END) for s in range(2)]).run(workers=1)
    cut = out / "runs" / "seed-000001.json"
    cut.write_text(cut.read_text()[:50])
    assert _main(["--workers", "1"], out) == 0
    err = capsys.readouterr().err
    assert f"warning: {cut}: not valid JSON, cut short or garbled" in err
    assert "ignored, its run goes again" in err
    assert json.loads(cut.read_text())["status"] == "ok"


@pytest.mark.parametrize("text", ["garbage", "[1, 2]"])
def test_damaged_campaign_json_is_named_and_refused(tmp_path, capsys, text):
    out = tmp_path / "c"
    Campaign(out, [perturbed_run(0, t_end=T_END)]).run(workers=1)
    (out / "campaign.json").write_text(text)
    before = (out / "runs" / "seed-000000.json").read_text()
    assert _main(["--workers", "1"], out) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {out / 'campaign.json'}: ")
    assert "the campaign is refused" in err and "--fresh" in err
    assert (out / "runs" / "seed-000000.json").read_text() == before
    with pytest.raises(CampaignError, match="campaign.json"):
        Campaign(out, [perturbed_run(0, t_end=T_END)]).run(workers=1)
